"""Reading speech: sound files through soundfile, the audio track of videos through avhead.video."""

from __future__ import annotations

import logging
import struct
from pathlib import Path

import numpy as np

from avhead.errors import AudioError, ConfigError, VideoError

__all__ = ["load_audio", "validate_waveform", "resample"]

_log = logging.getLogger(__name__)
_WARNED_UPSAMPLING: set[tuple[float, float]] = set()  # warned once per process and rate pair

# libsndfile error codes (sndfile.h)
_SF_ERR_UNRECOGNISED_FORMAT = 1


def load_audio(path: str | Path, *, sample_rate: int | None = None) -> tuple[np.ndarray, int]:
    """Read a sound file or a video's audio track as one mono waveform.

    WAV, FLAC, OGG, MP3... are read with soundfile (libsndfile); any other file is handed to
    :func:`avhead.video.read_audio` (PyAV), whose sample 0 is the start of the first video
    frame. Stereo is averaged to mono.

    Parameters
    ----------
    path : path
        The file.
    sample_rate : int, optional
        Resample to this rate (soxr, high quality); default: the file's own rate.

    Returns
    -------
    y : ndarray, shape (n_samples,), float32
        The waveform, nominally in [-1, 1].
    sr : int
        Its sample rate.

    Raises
    ------
    AudioError
        The file does not exist, is empty, is not audio, is truncated or corrupted, has no
        samples, has other than 1 or 2 channels, or holds NaN/infinite samples. The message
        names the file, what was expected and what was found.
    """
    path = Path(path)
    if not path.exists():
        raise AudioError(f"audio file {path} does not exist")
    if not path.is_file():
        raise AudioError(f"{path} is not a file: expected an audio file or a video")
    if path.stat().st_size == 0:
        raise AudioError(
            f"{path} is empty (0 bytes): expected a sound file (WAV, FLAC, OGG...) "
            "or a video with an audio track"
        )
    data, sr = _read_soundfile(path)
    if data is None:
        data, sr = _read_video_audio(path)
    y = _to_mono(data, path)
    if sample_rate is not None and sample_rate != sr:
        y = resample(y, orig_sr=sr, target_sr=sample_rate)
        sr = int(sample_rate)
    return y, int(sr)


def _read_soundfile(path: Path) -> tuple[np.ndarray | None, int]:
    """``(samples (n, ch), sr)``, or ``(None, 0)`` when libsndfile does not know the format."""
    import soundfile as sf

    try:
        with sf.SoundFile(path) as fh:
            declared = fh.frames
            sr = fh.samplerate
            fmt = fh.format
            data = fh.read(dtype="float32", always_2d=True)
    except sf.LibsndfileError as exc:
        if exc.code == _SF_ERR_UNRECOGNISED_FORMAT:
            return None, 0
        reason = exc.error_string.strip().removeprefix("Error :").strip().rstrip(".")
        raise AudioError(
            f"{path} is truncated or corrupted: expected a readable sound file, "
            f"libsndfile says '{reason}'"
        ) from exc
    except (RuntimeError, OSError) as exc:
        raise AudioError(f"cannot read audio from {path}: {exc}") from exc
    if data.shape[0] < declared:
        raise AudioError(
            f"{path} is truncated: its header declares {declared} frames, "
            f"only {data.shape[0]} could be read"
        )
    if fmt == "WAV":
        _check_wav_length(path)
    return data, int(sr)


def _check_wav_length(path: Path) -> None:
    """Compare the RIFF ``data`` chunk's declared size with the bytes present.

    libsndfile silently shortens a truncated WAV to what is there; this catches it.
    """
    size = path.stat().st_size
    with open(path, "rb") as fh:
        header = fh.read(12)
        if len(header) < 12 or header[:4] != b"RIFF" or header[8:12] != b"WAVE":
            return  # RIFX, RF64, W64...: trust libsndfile
        offset = 12
        while offset + 8 <= size:
            fh.seek(offset)
            chunk_id, chunk_size = struct.unpack("<4sI", fh.read(8))
            if chunk_id == b"data":
                available = size - offset - 8
                if chunk_size not in (0, 0xFFFFFFFF) and chunk_size > available:
                    raise AudioError(
                        f"{path} is truncated: its header declares {chunk_size} bytes of "
                        f"audio data, the file holds {available}"
                    )
                return
            offset += 8 + chunk_size + (chunk_size & 1)


def _read_video_audio(path: Path) -> tuple[np.ndarray, int]:
    from avhead.video import probe, read_audio

    not_audio = (
        f"{path} is not audio: expected a sound file (WAV, FLAC, OGG...) or a video with an "
        "audio track"
    )
    try:
        return read_audio(path)
    except VideoError as exc:
        detail = str(exc)
        if "cannot open" in detail:
            raise AudioError(f"{not_audio}; neither libsndfile nor FFmpeg recognises it") from exc
        if "expected an audio stream" not in detail:
            raise AudioError(f"cannot read the audio track of {path}: {detail}") from exc
        try:
            info = probe(path)
        except VideoError:
            raise AudioError(f"{not_audio}; FFmpeg finds no audio stream in it") from exc
        raise AudioError(
            f"{path} has no audio track: expected a video with audio, found only "
            f"{info.width}x{info.height} video"
        ) from exc


def _to_mono(data: np.ndarray, path: Path) -> np.ndarray:
    n_samples, n_channels = data.shape
    if n_channels not in (1, 2):
        raise AudioError(f"expected audio of 1 or 2 channels, got {n_channels} in {path}")
    if n_samples == 0:
        raise AudioError(f"{path} holds no audio samples: expected at least one")
    bad = ~np.isfinite(data)
    if bad.any():
        first = int(np.argmax(bad.any(axis=1)))
        raise AudioError(
            f"{path}: expected finite samples, found {int(bad.sum())} NaN or infinite "
            f"value(s), the first at sample {first}"
        )
    return data.mean(axis=1, dtype=np.float32) if n_channels == 2 else data[:, 0].copy()


def validate_waveform(y, *, name: str = "y") -> np.ndarray:
    """Check that ``y`` is a non-empty, finite, 1-D waveform; return it as float64.

    Parameters
    ----------
    y : array_like, shape (n_samples,)
        Mono audio samples.
    name : str
        Name of the waveform in error messages; default ``"y"``.

    Returns
    -------
    ndarray of float64, shape (n_samples,)
        The waveform (not copied when already float64).

    Raises
    ------
    AudioError
        If ``y`` is not 1-D, is empty, is not real-valued, or holds NaN or infinite samples.
    """
    y = np.asarray(y)
    if y.ndim != 1:
        raise AudioError(
            f"expected a mono waveform {name} of shape (n_samples,), got shape {y.shape} "
            "(downmix first, e.g. y.mean(axis=1))"
        )
    if y.size == 0:
        raise AudioError(f"waveform {name} is empty: expected at least one sample")
    if not np.issubdtype(y.dtype, np.number) or np.iscomplexobj(y):
        raise AudioError(f"waveform {name} must be real numbers, got dtype {y.dtype}")
    y = y.astype(np.float64, copy=False)
    bad = ~np.isfinite(y)
    if bad.any():
        raise AudioError(
            f"waveform {name}: expected finite samples, found {int(bad.sum())} NaN or "
            f"infinite value(s), the first at sample {int(np.argmax(bad))}"
        )
    return y


def resample(y: np.ndarray, *, orig_sr: float, target_sr: float) -> np.ndarray:
    """Resample with soxr (high quality, linear phase: sample 0 keeps its time).

    Parameters
    ----------
    y : ndarray, shape (n_samples,)
        Waveform.
    orig_sr : float
        Its sample rate, in Hz.
    target_sr : float
        The wanted sample rate, in Hz.

    Returns
    -------
    ndarray, shape (n_resampled,)
        The resampled waveform, same dtype as ``y`` (``y`` itself when the rates are equal).

    Raises
    ------
    ConfigError
        If a sample rate is not a positive finite number.
    """
    from avhead.features._dsp import resample_soxr

    for label, value in (("orig_sr", orig_sr), ("target_sr", target_sr)):
        if not np.isfinite(value) or value <= 0:
            raise ConfigError(f"{label} must be a positive sample rate, got {value!r}")
    if orig_sr == target_sr:
        return y
    if orig_sr < target_sr and (orig_sr, target_sr) not in _WARNED_UPSAMPLING:
        _WARNED_UPSAMPLING.add((orig_sr, target_sr))
        _log.warning(
            "audio at %g Hz is upsampled to %g Hz: the band above %g Hz is missing from the "
            "recording, so its features differ from those of full-band speech",
            orig_sr,
            target_sr,
            orig_sr / 2,
        )
    return resample_soxr(np.asarray(y), orig_sr=orig_sr, target_sr=target_sr)
