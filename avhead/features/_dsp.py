"""The few signal-processing pieces of the MFCC, in NumPy, so that features import nothing heavy.

``scipy.signal`` (≈ 1 s to import: it loads ``scipy.stats``) and librosa's effects and resampling
modules (≈ 2 s: librosa's effects import scikit-learn, its utilities compile numba ufuncs) were
imported by every command that reads speech, for a window function, a mel filter bank, a
first-order filter and a resampler. These are the same computations:

- :func:`cosine_window` is :func:`scipy.signal.get_window` for the cosine-sum windows (same
  formula, same operations, bit-identical);
- :func:`mel_filters` is :func:`librosa.filters.mel` (Slaney or HTK scale, Slaney area
  normalisation; bit-identical);
- :func:`preemphasis` is ``librosa.effects.preemphasis(y, coef=p, zi=0.0)``;
- :func:`power_to_db` is ``librosa.power_to_db(S, ref=1.0, amin=floor, top_db=None)``;
- :func:`dct_matrix` is the orthonormal DCT-II of ``librosa.feature.mfcc`` (``scipy.fft.dct``,
  which imports scipy.special) as a small matrix (equal to rounding, ~1e-15);
- :func:`resample_soxr` is ``librosa.resample(y, ..., res_type="soxr_hq")`` (soxr directly,
  with librosa's length rule).

``tests/avhead/features/test_dsp.py`` checks each against the library it replaces.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = [
    "COSINE_WINDOWS",
    "cosine_window",
    "mel_filters",
    "preemphasis",
    "power_to_db",
    "dct_matrix",
    "resample_soxr",
]

#: Window names (and scipy's aliases) computed here; the coefficients of the cosine sum.
COSINE_WINDOWS: dict[str, tuple[float, ...]] = {
    **dict.fromkeys(("hann", "han"), (0.5, 1.0 - 0.5)),
    **dict.fromkeys(("hamming", "hamm", "ham"), (0.54, 1.0 - 0.54)),
    **dict.fromkeys(("blackman", "black", "blk"), (0.42, 0.50, 0.08)),
    **dict.fromkeys(("boxcar", "box", "ones", "rect", "rectangular"), (1.0,)),
}


def cosine_window(name: str, n: int) -> np.ndarray:
    """Periodic (DFT-even) cosine-sum window of length ``n``, as ``get_window(name, n)``."""
    coefficients = COSINE_WINDOWS[name]
    if n <= 1:
        return np.ones(n)
    m = n + 1  # periodic: the symmetric window one longer, truncated
    fac = np.linspace(-np.pi, np.pi, m, dtype=np.float64)
    w = np.zeros(m, dtype=np.float64)
    for k, a in enumerate(coefficients):
        w += a * np.cos(k * fac)
    return w[:-1]


def _hz_to_mel(f: np.ndarray, htk: bool) -> np.ndarray:
    f = np.asanyarray(f, dtype=np.float64)
    if htk:
        return 2595.0 * np.log10(1.0 + f / 700.0)
    f_sp = 200.0 / 3
    mels = f / f_sp
    min_log_hz, min_log_mel, logstep = 1000.0, 1000.0 / f_sp, np.log(6.4) / 27.0
    if f.ndim:
        log_t = f >= min_log_hz
        mels[log_t] = min_log_mel + np.log(f[log_t] / min_log_hz) / logstep
    elif f >= min_log_hz:
        mels = min_log_mel + np.log(f / min_log_hz) / logstep
    return mels


def _mel_to_hz(m: np.ndarray, htk: bool) -> np.ndarray:
    m = np.asanyarray(m, dtype=np.float64)
    if htk:
        return 700.0 * (10.0 ** (m / 2595.0) - 1.0)
    f_sp = 200.0 / 3
    freqs = f_sp * m
    min_log_hz, min_log_mel, logstep = 1000.0, 1000.0 / f_sp, np.log(6.4) / 27.0
    log_t = m >= min_log_mel
    freqs[log_t] = min_log_hz * np.exp(logstep * (m[log_t] - min_log_mel))
    return freqs


@functools.lru_cache(maxsize=16)
def _mel_filters(
    sr: float, n_fft: int, n_mels: int, fmin: float, fmax: float, htk: bool
) -> np.ndarray:
    fftfreqs = np.fft.rfftfreq(n=n_fft, d=1.0 / sr)
    mel_f = _mel_to_hz(np.linspace(_hz_to_mel(fmin, htk), _hz_to_mel(fmax, htk), n_mels + 2), htk)
    fdiff = np.diff(mel_f)
    ramps = np.subtract.outer(mel_f, fftfreqs)
    weights = np.zeros((n_mels, 1 + n_fft // 2), dtype=np.float64)
    for i in range(n_mels):
        lower = -ramps[i] / fdiff[i]
        upper = ramps[i + 2] / fdiff[i + 1]
        weights[i] = np.maximum(0, np.minimum(lower, upper))
    weights *= (2.0 / (mel_f[2 : n_mels + 2] - mel_f[:n_mels]))[:, np.newaxis]
    weights.setflags(write=False)
    return weights


def mel_filters(
    *, sr: float, n_fft: int, n_mels: int, fmin: float, fmax: float, htk: bool
) -> np.ndarray:
    """Mel filter bank, shape (n_mels, 1 + n_fft // 2), float64, read-only (cached)."""
    return _mel_filters(float(sr), int(n_fft), int(n_mels), float(fmin), float(fmax), bool(htk))


def preemphasis(y: np.ndarray, *, coef: float) -> np.ndarray:
    """``y[n] - coef * y[n - 1]``, the sample before 0 taken as silence."""
    out = np.array(y, dtype=np.float64, copy=True)
    out[1:] -= coef * y[:-1]
    return out


def power_to_db(power: np.ndarray, *, amin: float) -> np.ndarray:
    """``10 log10(max(amin, power))`` relative to a reference power of 1."""
    log_spec = 10.0 * np.log10(np.maximum(amin, power))
    log_spec -= 10.0 * np.log10(np.maximum(amin, 1.0))
    return log_spec


@functools.lru_cache(maxsize=16)
def _dct_matrix(n_in: int, n_out: int) -> np.ndarray:
    k = np.arange(n_out)[:, None]
    n = np.arange(n_in)[None, :]
    basis = np.cos(np.pi * k * (2 * n + 1) / (2 * n_in)) * np.sqrt(2.0 / n_in)
    basis[0] *= np.sqrt(0.5)
    basis.setflags(write=False)
    return basis


def dct_matrix(n_in: int, n_out: int) -> np.ndarray:
    """Rows 0 .. n_out-1 of the orthonormal DCT-II of length ``n_in``: ``C @ x`` is
    ``scipy.fft.dct(x, type=2, norm="ortho")[:n_out]``; shape (n_out, n_in), read-only."""
    return _dct_matrix(int(n_in), int(n_out))


def resample_soxr(y: np.ndarray, *, orig_sr: float, target_sr: float) -> np.ndarray:
    """soxr's high-quality resampler, trimmed or zero-padded to ``ceil(n * target / orig)``."""
    import soxr

    y = np.asarray(y)
    n_out = math.ceil(y.shape[0] * (float(target_sr) / orig_sr))
    out = soxr.resample(y, orig_sr, target_sr, quality="soxr_hq")
    if out.shape[0] > n_out:
        out = out[:n_out]
    elif out.shape[0] < n_out:
        out = np.pad(out, (0, n_out - out.shape[0]))
    return np.asarray(out, dtype=y.dtype)
