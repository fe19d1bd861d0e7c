"""Speech activity in a clean recording: levels, noise floor, SNR, and the speech's onset/offset.

Used by ``avhead recordings check`` (the recording's own noise floor and SNR) and by the
stimulus generator's token trimming (``[tokens] trim``: each token cut to its speech plus
margins).

Levels are the RMS of short frames (``frame_s`` 10 ms, every ``hop_s`` 2.5 ms) in dB re full
scale (a full-scale sine is −3 dBFS). The *noise floor* is their 10th percentile (the quietest
tenth of a take is its background; digital silence, exact zeros, is left out), the *speech level*
their 98th percentile, the SNR the difference. Speech is where the level exceeds
``max(floor + rise_db, peak − range_db)``:

- ``method="energy"``: those frames;
- ``method="vad"``: the frames Google's WebRTC voice activity detector (``webrtcvad``, 10 ms
  frames at 16 kHz, aggressiveness 2) calls speech, whose edges are then refined to the
  energy frames (2.5 ms) within 30 ms of them — it ignores loud non-speech (a door, a click).

Runs of speech closer than ``min_gap_s`` are joined, runs shorter than ``min_speech_s``
dropped, and :func:`speech_span` returns the loudest run (the syllable of a take, not the
breath before it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from avhead.errors import AudioError, ConfigError

__all__ = [
    "ACTIVITY_METHODS",
    "Levels",
    "frame_levels",
    "speech_segments",
    "speech_span",
]

ACTIVITY_METHODS = ("energy", "vad")
_SILENCE_DB = -120.0


@dataclass(frozen=True)
class Levels:
    """Frame levels of a waveform (:func:`frame_levels`).

    Parameters
    ----------
    times : ndarray, shape (n_frames,)
        Frame centres, seconds.
    db : ndarray, shape (n_frames,)
        RMS level of each frame, dBFS.
    hop_s, frame_s : float
        Frame step and length, seconds.
    """

    times: np.ndarray
    db: np.ndarray
    hop_s: float
    frame_s: float

    @property
    def floor_db(self) -> float:
        """The noise floor: the 10th percentile of the frame levels, digital silence (exact
        zeros, e.g. padding added by an editor) left out when anything else is there."""
        live = self.db[self.db > _SILENCE_DB + 1.0]
        return float(np.percentile(live if live.size else self.db, 10))

    @property
    def speech_db(self) -> float:
        """The speech level: the 98th percentile of the frame levels."""
        return float(np.percentile(self.db, 98))

    @property
    def peak_db(self) -> float:
        return float(self.db.max())

    @property
    def snr_db(self) -> float:
        return self.speech_db - self.floor_db


def _check(y: np.ndarray, sample_rate: int) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    if y.ndim == 2:
        y = y.mean(axis=1)
    if y.ndim != 1 or y.size == 0:
        raise AudioError(f"expected a mono waveform (n_samples,), got shape {y.shape}")
    if isinstance(sample_rate, bool) or not isinstance(sample_rate, int) or sample_rate < 1000:
        raise ConfigError(f"sample_rate must be an integer >= 1000 Hz, got {sample_rate!r}")
    return y


def frame_levels(
    y: np.ndarray, *, sample_rate: int, frame_s: float = 0.010, hop_s: float = 0.0025
) -> Levels:
    """RMS level (dBFS, a full-scale sine at −3) of frames of ``frame_s`` every ``hop_s``.

    Parameters
    ----------
    y : ndarray, shape (n_samples,) or (n_samples, channels)
        The waveform (channels are averaged).
    sample_rate : int
        Its rate, Hz.
    frame_s, hop_s : float
        Frame length and step, seconds.

    Returns
    -------
    Levels
        The frame times and levels.
    """
    y = _check(y, sample_rate)
    frame = max(1, round(frame_s * sample_rate))
    hop = max(1, round(hop_s * sample_rate))
    n = max(1, 1 + (y.size - frame) // hop) if y.size >= frame else 1
    padded = np.pad(y, (0, max(0, (n - 1) * hop + frame - y.size)))
    csum = np.concatenate([[0.0], np.cumsum(padded**2)])
    starts = np.arange(n) * hop
    power = (csum[starts + frame] - csum[starts]) / frame
    db = np.maximum(10 * np.log10(np.maximum(power, 1e-30)), _SILENCE_DB)
    times = (starts + frame / 2) / sample_rate
    return Levels(times=times, db=db, hop_s=hop / sample_rate, frame_s=frame / sample_rate)


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def _vad_flags(y: np.ndarray, sample_rate: int, levels: Levels, aggressiveness: int):
    import webrtcvad
    from scipy.signal import resample_poly

    rate = 16000
    g = math.gcd(int(sample_rate), rate)
    x = resample_poly(y, rate // g, int(sample_rate) // g) if sample_rate != rate else y
    pcm = (np.clip(x, -1, 1) * 32767).astype("<i2")
    step = rate // 100  # 10 ms
    vad = webrtcvad.Vad(aggressiveness)
    speech = np.array(
        [
            vad.is_speech(pcm[i : i + step].tobytes(), rate)
            for i in range(0, pcm.size - step + 1, step)
        ],
        dtype=bool,
    )
    # on the level frames' time grid
    idx = np.minimum((levels.times / 0.01).astype(int), max(speech.size - 1, 0))
    return speech[idx] if speech.size else np.zeros(levels.times.size, dtype=bool)


def speech_segments(
    y: np.ndarray,
    *,
    sample_rate: int,
    method: str = "energy",
    rise_db: float = 15.0,
    range_db: float = 35.0,
    min_gap_s: float = 0.2,
    min_speech_s: float = 0.05,
    aggressiveness: int = 2,
) -> list[tuple[float, float, float]]:
    """Runs of speech ``(onset_s, offset_s, energy)`` in a clean recording, in time order.

    ``energy`` is the run's summed power (to pick the loudest). See the module docstring.

    Parameters
    ----------
    y : ndarray, shape (n_samples,) or (n_samples, channels)
        The waveform.
    sample_rate : int
        Its rate, Hz.
    method : {"energy", "vad"}
        Frame levels alone, or the WebRTC detector refined by them.
    rise_db, range_db : float
        Speech is above ``max(floor + rise_db, peak - range_db)``.
    min_gap_s, min_speech_s : float
        Runs closer than ``min_gap_s`` are joined; shorter than ``min_speech_s`` dropped.
    aggressiveness : int
        Of the WebRTC detector, 0-3.

    Returns
    -------
    list of tuple
        ``(onset_s, offset_s, energy)`` per run.
    """
    if method not in ACTIVITY_METHODS:
        raise ConfigError(
            f"speech activity method must be one of {ACTIVITY_METHODS}, got {method!r}"
        )
    y = _check(y, sample_rate)
    levels = frame_levels(y, sample_rate=sample_rate)
    threshold = max(levels.floor_db + rise_db, levels.peak_db - range_db)
    loud = levels.db > threshold
    if method == "vad":
        voiced = _vad_flags(y, sample_rate, levels, aggressiveness)
        # VAD runs, their edges moved to the loud frames within 30 ms
        reach = max(1, round(0.03 / levels.hop_s))
        flags = np.zeros_like(loud)
        for a, b in _runs(voiced):
            lo, hi = max(0, a - reach), min(loud.size, b + reach)
            inside = np.flatnonzero(loud[lo:hi])
            if inside.size:
                flags[lo + inside[0] : lo + inside[-1] + 1] = True
    else:
        flags = loud
    runs = _runs(flags)
    gap = round(min_gap_s / levels.hop_s)
    merged: list[list[int]] = []
    for a, b in runs:
        if merged and a - merged[-1][1] <= gap:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    power = 10 ** (levels.db / 10)
    out = []
    for a, b in merged:
        # the centres of the first and last loud frames (a sudden onset is placed within
        # half a frame, 5 ms, of where it is)
        onset, offset = levels.times[a], levels.times[b - 1]
        if offset - onset >= min_speech_s:
            out.append((max(0.0, float(onset)), float(offset), float(power[a:b].sum())))
    return out


def speech_span(y: np.ndarray, *, sample_rate: int, method: str = "energy", **kwargs):
    """``(onset_s, offset_s)`` of the loudest run of speech, or ``None`` when there is none.

    Parameters
    ----------
    y : ndarray, shape (n_samples,) or (n_samples, channels)
        The waveform.
    sample_rate : int
        Its rate, Hz.
    method : {"energy", "vad"}
        See :func:`speech_segments`.
    **kwargs
        Passed to :func:`speech_segments`.

    Returns
    -------
    tuple of float or None
        Onset and offset in seconds.
    """
    segments = speech_segments(y, sample_rate=sample_rate, method=method, **kwargs)
    if not segments:
        return None
    onset, offset, _ = max(segments, key=lambda s: s[2])
    return onset, offset
