"""Frame-synchronous MFCCs, context stacking and the full audio feature extraction.

Timing convention (the corpus's, ``avhead/corpus/format.py``): sample 0 is the start of video
frame 0 and video frame ``k`` covers ``[k / fps, (k + 1) / fps)``. Feature frame ``k`` is one
analysis window centred on that interval, at ``t_k = (k + 0.5) / fps``; its first sample is
``round(t_k * sr - L / 2)`` for a window of ``L`` samples, so the hop is fractional
(11025 / 30 = 367.5 samples) and the placement error is at most half a sample, never
accumulating. Samples before 0 or past the end read as zeros.
"""

from __future__ import annotations

import math

import numpy as np

from avhead.errors import AudioError, ConfigError
from avhead.features import _dsp
from avhead.features.config import FeatureConfig
from avhead.features.io import resample, validate_waveform
from avhead.validation import check_int, check_number

__all__ = [
    "n_video_frames",
    "frame_times",
    "window_starts",
    "mfcc_frames",
    "stack_context",
    "audio_features",
]

DEFAULT_CONFIG = FeatureConfig()
_CHUNK_FRAMES = 2048  # frames per batch: bounds memory to ~chunk * n_fft floats


def _check_rate(name: str, value) -> float:
    return check_number(name, value, above=0)


def _check_config(config) -> None:
    if not isinstance(config, FeatureConfig):
        raise ConfigError(f"config must be a FeatureConfig, got {type(config).__name__}")


def n_video_frames(n_samples: int, *, sr: float, fps: float) -> int:
    """Number of whole video frames that ``n_samples`` of audio span: floor(n fps / sr).

    Parameters
    ----------
    n_samples : int
        Number of audio samples.
    sr : float
        Audio sample rate, in Hz.
    fps : float
        Video frame rate, in frames per second.

    Returns
    -------
    int
        The number of whole video frames.

    Raises
    ------
    ConfigError
        If ``sr`` or ``fps`` is not a positive finite number.
    """
    sr, fps = _check_rate("sr", sr), _check_rate("fps", fps)
    # A tolerance of 1e-6 frame absorbs the rounding of n * fps / sr (75.0 must not be 74.999).
    return math.floor(n_samples * fps / sr + 1e-6)


def frame_times(n_frames: int, *, fps: float) -> np.ndarray:
    """Centres of the video frames' intervals, ``(k + 0.5) / fps`` seconds, shape (n_frames,).

    Parameters
    ----------
    n_frames : int
        Number of video frames.
    fps : float
        Video frame rate, in frames per second.

    Returns
    -------
    ndarray, shape (n_frames,)
        The centre time of each frame, in seconds.

    Raises
    ------
    ConfigError
        If ``fps`` is not a positive finite number.
    """
    fps = _check_rate("fps", fps)
    return (np.arange(n_frames) + 0.5) / fps


def window_starts(n_frames: int, *, sr: float, fps: float, length: int) -> np.ndarray:
    """First sample of each frame's analysis window (may be negative), shape (n_frames,).

    Parameters
    ----------
    n_frames : int
        Number of video frames.
    sr : float
        Audio sample rate, in Hz.
    fps : float
        Video frame rate, in frames per second.
    length : int
        Length of the analysis window, in samples (centred on the frame's centre).

    Returns
    -------
    ndarray of int64, shape (n_frames,)
        The index of each window's first sample.

    Raises
    ------
    ConfigError
        If ``sr`` or ``fps`` is not a positive finite number.
    """
    sr, fps = _check_rate("sr", sr), _check_rate("fps", fps)
    centres = (np.arange(n_frames) + 0.5) * (sr / fps)
    return np.floor(centres - length / 2 + 0.5).astype(np.int64)


def _check_n_frames(n_frames, y: np.ndarray, sr: float, fps: float) -> int:
    if n_frames is None:
        n = n_video_frames(y.shape[0], sr=sr, fps=fps)
        if n < 1:
            raise AudioError(
                f"audio of {y.shape[0]} samples ({y.shape[0] / sr:.4f} s at {sr:g} Hz) spans no "
                f"whole video frame at {fps:g} fps: expected at least {1 / fps:.4f} s"
            )
        return n
    return check_int("n_frames (or None)", n_frames, minimum=1)


def mfcc_frames(
    y: np.ndarray,
    *,
    sr: float,
    fps: float,
    n_frames: int | None = None,
    config: FeatureConfig = DEFAULT_CONFIG,
) -> np.ndarray:
    """MFCCs synchronous with video frames, at the audio's own sample rate.

    Parameters
    ----------
    y : ndarray, shape (n_samples,)
        Mono waveform; sample 0 is the start of video frame 0.
    sr : float
        Sample rate of ``y`` in Hz (use :func:`audio_features` to resample first).
    fps : float
        Video frame rate (any, e.g. 25, 30, 29.97).
    n_frames : int, optional
        Number of frames to compute; default: the whole video frames ``y`` spans. Windows past
        the end of ``y`` see zeros.
    config : FeatureConfig
        Window, mel and cepstral settings (``config.sample_rate`` is not used here).

    Returns
    -------
    a : ndarray, shape (n_frames, config.n_mfcc)
        Cepstral coefficients c1 ... c_n_mfcc of each frame (c0 dropped), float64.
    """
    _check_config(config)
    y = validate_waveform(y)
    sr, fps = _check_rate("sr", sr), _check_rate("fps", fps)
    n_frames = _check_n_frames(n_frames, y, sr, fps)
    fmax = config.fmax if config.fmax is not None else sr / 2
    if fmax > sr / 2 + 1e-9:
        raise ConfigError(
            f"config.fmax={fmax} Hz exceeds the Nyquist frequency of sr={sr:g} Hz; "
            "resample first (audio_features does)"
        )
    length = config.window_length(sr)
    n_fft = config.fft_size(sr)
    window = config.window_function(length)
    mel_basis = _dsp.mel_filters(
        sr=sr, n_fft=n_fft, n_mels=config.n_mels, fmin=config.fmin, fmax=fmax, htk=config.htk
    )
    if config.preemphasis > 0:  # the sample before 0 is silence, as in the zero padding
        y = _dsp.preemphasis(y, coef=config.preemphasis)

    starts = window_starts(n_frames, sr=sr, fps=fps, length=length)
    # Zero-pad so that every window lies inside the padded signal.
    pad_left = max(0, -int(starts[0]))
    pad_right = max(0, int(starts[-1]) + length - y.shape[0])
    padded = np.pad(y, (pad_left, pad_right))
    offsets = np.arange(length)
    mel = np.empty((config.n_mels, n_frames))
    for lo in range(0, n_frames, _CHUNK_FRAMES):
        hi = min(lo + _CHUNK_FRAMES, n_frames)
        frames = padded[(starts[lo:hi, None] + pad_left) + offsets]
        power = np.abs(np.fft.rfft(frames * window, n=n_fft, axis=1)) ** 2
        mel[:, lo:hi] = mel_basis @ power.T
    log_mel = _dsp.power_to_db(mel, amin=config.log_floor)
    # librosa.feature.mfcc(S=log_mel, n_mfcc=n_mfcc + 1, dct_type=2, norm="ortho", lifter=...)
    cepstra = _dsp.dct_matrix(config.n_mels, config.n_mfcc + 1) @ log_mel
    if config.lifter > 0:
        n = config.n_mfcc + 1
        cepstra *= (1 + (config.lifter / 2) * np.sin(np.pi * np.arange(1, 1 + n) / config.lifter))[
            :, None
        ]
    return np.ascontiguousarray(cepstra[1:].T)


def stack_context(a: np.ndarray, *, context: int) -> np.ndarray:
    """Stack ±``context`` neighbouring frames: row t = [a_{t-c}, ..., a_t, ..., a_{t+c}].

    Frames beyond either end repeat the first or last frame.

    Parameters
    ----------
    a : ndarray, shape (n_frames, n_coef)
    context : int
        t_c >= 0.

    Returns
    -------
    o : ndarray, shape (n_frames, n_coef * (2 * context + 1))
    """
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[0] == 0:
        raise ConfigError(f"expected a of shape (n_frames >= 1, n_coef), got shape {a.shape}")
    context = check_int("context", context, minimum=0)
    if context == 0:
        return a.copy()
    padded = np.pad(a, ((context, context), (0, 0)), mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * context + 1, axis=0)
    # windows: (n_frames, n_coef, 2c+1) -> (n_frames, 2c+1, n_coef) -> flat, oldest frame first
    return np.ascontiguousarray(windows.transpose(0, 2, 1)).reshape(a.shape[0], -1)


def audio_features(
    y: np.ndarray,
    *,
    sr: float,
    fps: float,
    n_frames: int | None = None,
    config: FeatureConfig = DEFAULT_CONFIG,
) -> np.ndarray:
    """The audio observations o_a: resample to ``config.sample_rate``, MFCC, context.

    Parameters
    ----------
    y : ndarray, shape (n_samples,)
        Mono waveform at ``sr``; sample 0 is the start of video frame 0.
    sr : float
        Its sample rate.
    fps : float
        Video frame rate.
    n_frames : int, optional
        Default: the whole video frames that ``y`` spans (computed at the original rate).
    config : FeatureConfig

    Returns
    -------
    o_a : ndarray, shape (n_frames, config.n_audio)
        Unstandardised features (see :class:`~avhead.features.Standardization`).
    """
    _check_config(config)
    y = validate_waveform(y)
    sr, fps = _check_rate("sr", sr), _check_rate("fps", fps)
    n_frames = _check_n_frames(n_frames, y, sr, fps)
    if sr != config.sample_rate:
        y = resample(y, orig_sr=sr, target_sr=config.sample_rate)
    a = mfcc_frames(y, sr=config.sample_rate, fps=fps, n_frames=n_frames, config=config)
    return stack_context(a, context=config.context)
