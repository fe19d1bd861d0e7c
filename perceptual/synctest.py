"""Audio-video synchronisation: flash-and-click clips, onset detection, offset analysis.

Sign convention everywhere (the store's ``av_offset_ms``, ``sync-analyse``, the benchmark):
**offset = picture time − sound time**, in ms; positive when the picture comes late (the sound
leads), negative when the sound comes late. ITU-R BT.1359 finds sound leading by more than ~45 ms
or lagging by more than ~125 ms noticeable; EBU R37 tolerates sound +40 ms early / −60 ms late.

- :func:`write_sync_clip` writes a sync-test clip: dark frames, one white frame at
  ``flash_s`` and a click (a 2 ms burst) at the same instant of the clip's timeline.
- :func:`first_onset` finds the first onset in a signal (a threshold crossing, with sub-sample
  interpolation), relative to the signal's own noise floor.
- :func:`analyse_recording` reads a lab's two-channel recording (photodiode on one channel,
  microphone on the other) and pairs every flash with its click.
- :func:`audio_lag` finds where a clip's own audio track starts in a recording of what the
  sound device played (cross-correlation): the measurement behind ``--record-monitor``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avhead.errors import ConfigError

__all__ = [
    "write_sync_clip",
    "first_onset",
    "onsets",
    "SyncAnalysis",
    "analyse_recording",
    "read_recording",
    "audio_lag",
]


def _click(rate: int, *, amplitude: float = 0.8, ms: float = 2.0) -> np.ndarray:
    n = max(2, round(rate * ms / 1000))
    t = np.arange(n) / rate
    return (amplitude * np.sin(2 * np.pi * 3000 * t) * np.hanning(n + 2)[1:-1] ** 0.25).astype(
        np.float32
    )


def write_sync_clip(
    path: str | Path,
    *,
    fps: int = 25,
    seconds: float = 0.6,
    flash_s: float = 0.2,
    size: tuple[int, int] = (160, 120),
    sample_rate: int = 48000,
) -> float:
    """Write a flash-and-click clip (H.264 + AAC mp4).

    The flash is one white frame at ``flash_s`` (rounded to a frame); the click starts at the
    same time of the clip's timeline. Everything else is dark grey and silent.

    Parameters
    ----------
    path : str or Path
        The mp4 to write.
    fps : int, optional
        Frame rate.
    seconds : float, optional
        Clip duration.
    flash_s : float, optional
        Time of the flash (and the click) in the clip.
    size : (int, int), optional
        Frame width and height.
    sample_rate : int, optional
        Audio sample rate, Hz.

    Returns
    -------
    float
        The flash time in s (``flash_s`` rounded to a frame).
    """
    from avhead.video import write_video

    n_frames = max(2, round(seconds * fps))
    k = round(flash_s * fps)
    if not 0 <= k < n_frames:
        raise ConfigError(f"flash at {flash_s} s is outside the {seconds} s clip")
    width, height = size
    frames = np.full((n_frames, height, width, 3), 20, np.uint8)
    frames[k] = 255
    audio = np.zeros(round(n_frames / fps * sample_rate), np.float32)
    start = round(k / fps * sample_rate)
    click = _click(sample_rate)
    audio[start : start + click.size] = click[: audio.size - start]
    write_video(
        path, list(frames), fps=fps, audio=audio, sample_rate=sample_rate, preset="ultrafast"
    )
    return k / fps


def onsets(
    signal: np.ndarray,
    rate: float,
    *,
    threshold: float = 0.5,
    min_gap_s: float = 0.2,
    floor_quantile: float = 0.5,
) -> np.ndarray:
    """Onset times (s) of the events in ``signal``.

    Onsets are rising crossings of a level between the floor (the ``floor_quantile`` of
    ``|signal - median|``) and the peak, ``threshold`` of the way up, linearly interpolated
    between samples; events closer than ``min_gap_s`` to the previous one are part of it.

    Parameters
    ----------
    signal : ndarray, shape (n_samples,)
        One channel.
    rate : float
        Its sample rate, Hz.
    threshold : float, optional
        Fraction of the way from floor to peak.
    min_gap_s : float, optional
        Shortest time between two events.
    floor_quantile : float, optional
        Quantile of the magnitude taken as the floor.

    Returns
    -------
    ndarray
        Onset times in s (empty for a flat signal).
    """
    x = np.asarray(signal, dtype=np.float64).ravel()
    if x.size < 3:
        raise ConfigError(f"expected a signal of at least 3 samples, got {x.size}")
    x = np.abs(x - np.median(x))
    floor = float(np.quantile(x, floor_quantile))
    peak = float(x.max())
    if not peak > floor:
        return np.zeros(0)
    level = floor + threshold * (peak - floor)
    above = x >= level
    rising = np.flatnonzero(above[1:] & ~above[:-1]) + 1
    if above[0]:
        rising = np.concatenate([[0], rising])
    out: list[float] = []
    for i in rising:
        if i == 0:
            t = 0.0
        else:
            a, b = x[i - 1], x[i]
            t = (i - 1 + (level - a) / (b - a)) / rate if b > a else i / rate
        if out and t - out[-1] < min_gap_s:
            continue
        out.append(t)
    return np.asarray(out)


def first_onset(signal: np.ndarray, rate: float, **kwargs) -> float | None:
    """The first onset of :func:`onsets`.

    Parameters
    ----------
    signal : ndarray, shape (n_samples,)
        One channel.
    rate : float
        Its sample rate, Hz.
    **kwargs
        Options of :func:`onsets`.

    Returns
    -------
    float or None
        The time in s, or ``None`` if the signal is flat.
    """
    found = onsets(signal, rate, **kwargs)
    return float(found[0]) if found.size else None


@dataclass(frozen=True)
class SyncAnalysis:
    """Flash and click times (s) in a recording and their offsets (ms, picture − sound).

    Parameters
    ----------
    flashes_s : tuple of float
        Flash onsets on the photodiode channel.
    clicks_s : tuple of float
        Click onsets on the microphone channel.
    offsets_ms : tuple of float
        Flash − nearest click, for every flash with a click within the window.
    unmatched : int
        Flashes without a click within the window.
    """

    flashes_s: tuple[float, ...]
    clicks_s: tuple[float, ...]
    offsets_ms: tuple[float, ...]
    unmatched: int

    @property
    def median_ms(self) -> float:
        return float(np.median(self.offsets_ms)) if self.offsets_ms else float("nan")

    @property
    def spread_ms(self) -> float:
        """Standard deviation of the offsets (ddof = 1; 0 for a single pair)."""
        if len(self.offsets_ms) < 2:
            return 0.0
        return float(np.std(self.offsets_ms, ddof=1))

    def summary(self) -> dict:
        o = np.asarray(self.offsets_ms)
        return {
            "n": len(o),
            "median_ms": self.median_ms,
            "sd_ms": self.spread_ms,
            "min_ms": float(o.min()) if o.size else None,
            "max_ms": float(o.max()) if o.size else None,
            "unmatched": self.unmatched,
            "offsets_ms": [round(float(v), 3) for v in o],
            "convention": "picture time - sound time; positive = sound first",
        }


def read_recording(path: str | Path) -> tuple[np.ndarray, int]:
    """Read a WAV/FLAC recording.

    Parameters
    ----------
    path : str or Path
        The recording.

    Returns
    -------
    samples : ndarray, shape (n_samples, n_channels)
        Float samples.
    rate : int
        Sample rate, Hz.
    """
    import soundfile as sf

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"recording {path} does not exist")
    try:
        data, rate = sf.read(str(path), always_2d=True, dtype="float64")
    except (RuntimeError, sf.LibsndfileError) as exc:
        raise ConfigError(f"cannot read the recording {path}: {exc}") from exc
    return data, int(rate)


def analyse_recording(
    data: np.ndarray,
    rate: int,
    *,
    photodiode: int = 0,
    microphone: int = 1,
    max_offset_ms: float = 200.0,
    source: str = "recording",
) -> SyncAnalysis:
    """Pair each flash (photodiode channel) with the click (microphone channel) nearest to it.

    A flash with no click within ``max_offset_ms`` is counted in ``unmatched``.

    Parameters
    ----------
    data : ndarray, shape (n_samples, n_channels)
        The recording.
    rate : int
        Its sample rate, Hz.
    photodiode, microphone : int, optional
        The two channels.
    max_offset_ms : float, optional
        Largest flash-to-click distance that pairs them.
    source : str, optional
        Name of the recording in messages.

    Returns
    -------
    SyncAnalysis
        Flashes, clicks and offsets.

    Raises
    ------
    ConfigError
        For a recording without two channels, or without a flash or a click.
    """
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or data.shape[1] < 2:
        raise ConfigError(
            f"{source}: expected a two-channel recording (photodiode and microphone), got "
            f"{data.shape[1] if data.ndim == 2 else 1} channel(s)"
        )
    for name, ch in (("photodiode", photodiode), ("microphone", microphone)):
        if not 0 <= ch < data.shape[1]:
            raise ConfigError(
                f"{source}: {name} channel {ch} does not exist (0..{data.shape[1] - 1})"
            )
    if photodiode == microphone:
        raise ConfigError(f"{source}: the photodiode and microphone channels must differ")
    flashes = onsets(data[:, photodiode], rate, threshold=0.2)
    clicks = onsets(data[:, microphone], rate, threshold=0.3, floor_quantile=0.9)
    if flashes.size == 0:
        raise ConfigError(f"{source}: no flash found on the photodiode channel {photodiode}")
    if clicks.size == 0:
        raise ConfigError(f"{source}: no click found on the microphone channel {microphone}")
    offsets, unmatched = [], 0
    for f in flashes:
        j = int(np.argmin(np.abs(clicks - f)))
        d = (f - clicks[j]) * 1000.0
        if abs(d) <= max_offset_ms:
            offsets.append(d)
        else:
            unmatched += 1
    return SyncAnalysis(
        flashes_s=tuple(float(v) for v in flashes),
        clicks_s=tuple(float(v) for v in clicks),
        offsets_ms=tuple(float(v) for v in offsets),
        unmatched=unmatched,
    )


def audio_lag(reference: np.ndarray, recording: np.ndarray) -> tuple[float, float]:
    """Where ``reference`` (a clip's mono audio) starts in ``recording`` (mono, same rate).

    Parameters
    ----------
    reference : ndarray, shape (n,)
        The clip's audio.
    recording : ndarray, shape (m,)
        The recording, ``m >= n``.

    Returns
    -------
    lag : float
        Samples from the recording's start, refined by a parabola through the peak.
    correlation : float
        Normalised peak correlation; well below 1 means the recording does not hold the clip.
    """
    ref = np.asarray(reference, dtype=np.float64).ravel()
    rec = np.asarray(recording, dtype=np.float64).ravel()
    if ref.size == 0 or rec.size < ref.size:
        raise ConfigError(
            f"recording of {rec.size} samples is shorter than the clip audio ({ref.size})"
        )
    n = 1 << int(np.ceil(np.log2(rec.size + ref.size)))
    corr = np.fft.irfft(np.fft.rfft(rec, n) * np.conj(np.fft.rfft(ref, n)), n)[
        : rec.size - ref.size + 1
    ]
    energy = np.concatenate([[0.0], np.cumsum(rec**2)])
    window = energy[ref.size :] - energy[: rec.size - ref.size + 1]
    norm = np.sqrt(np.maximum(window, 1e-20) * max(float(ref @ ref), 1e-20))
    score = corr / norm
    k = int(np.argmax(score))
    lag = float(k)
    if 0 < k < score.size - 1:
        a, b, c = score[k - 1], score[k], score[k + 1]
        denom = a - 2 * b + c
        if denom < 0:
            lag += 0.5 * (a - c) / denom
    return lag, float(score[k])
