"""Checks that a synthetic clip moves in step with the parameters that drove it.

:func:`mouth_opening` measures how open a rendered mouth is, frame by frame, from the pixels
(the dark mouth interior under the lips); :func:`best_lag` finds the shift between two
sequences that maximises their correlation. Applied to the tracked jaw drop of a token and the
decoded frames of its ``synthetic_true`` clip, the lag is 0 when the clip is in step with the
natural video (``benchmarks/bench_stimuli_sync.py``).
"""

from __future__ import annotations

import numpy as np

from avhead.errors import ConfigError

__all__ = ["mouth_opening", "best_lag"]


def _luma(frames: np.ndarray) -> np.ndarray:
    f = np.asarray(frames, dtype=np.float64)
    return 0.299 * f[..., 0] + 0.587 * f[..., 1] + 0.114 * f[..., 2]


def mouth_opening(
    frames: np.ndarray,
    *,
    still: np.ndarray,
    region: tuple[float, float, float, float] = (0.5, 0.9, 0.3, 0.7),
    darkness: float = 0.45,
) -> np.ndarray:
    """Fraction of dark pixels in the mouth region of each frame.

    Parameters
    ----------
    frames : ndarray, shape (n_frames, height, width, 3)
        Rendered head frames (uint8 RGB).
    still : ndarray, shape (height, width, 3)
        The neutral head with the mouth closed, same framing.
    region : (top, bottom, left, right)
        The mouth region as fractions of the frame height and width.
    darkness : float
        A pixel is "mouth interior" when its luminance is below this fraction of the median
        luminance of the region in ``still``.

    Returns
    -------
    ndarray, shape (n_frames,)
    """
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or still.shape != frames.shape[1:]:
        raise ConfigError(
            f"expected frames (n, h, w, 3) and a still (h, w, 3), got {frames.shape} and "
            f"{np.shape(still)}"
        )
    h, w = frames.shape[1:3]
    top, bottom, left, right = region
    rows = slice(int(top * h), max(int(top * h) + 1, int(bottom * h)))
    cols = slice(int(left * w), max(int(left * w) + 1, int(right * w)))
    threshold = darkness * float(np.median(_luma(still[rows, cols])))
    dark = _luma(frames[:, rows, cols]) < threshold
    return dark.reshape(dark.shape[0], -1).mean(axis=1)


def best_lag(reference: np.ndarray, moving: np.ndarray, *, max_lag: int = 3) -> tuple[int, float]:
    """The shift of ``moving`` against ``reference`` with the highest Pearson correlation.

    A positive lag means ``moving`` is late: ``moving[t + lag]`` matches ``reference[t]``.

    Parameters
    ----------
    reference : numpy.ndarray, shape (n,)
        The reference sequence.
    moving : numpy.ndarray, shape (n,)
        The sequence whose shift is sought (same length).
    max_lag : int, optional
        Lags from ``-max_lag`` to ``max_lag`` are tried (default 3).

    Returns
    -------
    lag : int
        The best lag (0 when no lag gives a correlation).
    correlation : float
        The correlation at that lag (NaN if either sequence is constant).

    Raises
    ------
    ConfigError
        If the sequences are not 1-D of one length, or shorter than ``2 * max_lag + 3``.
    """
    a = np.asarray(reference, dtype=np.float64)
    b = np.asarray(moving, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ConfigError(f"expected two 1-D sequences of one length, got {a.shape}, {b.shape}")
    if a.size < 2 * max_lag + 3:
        raise ConfigError(f"sequences of {a.size} frames are too short for lags up to {max_lag}")
    best = (0, -np.inf)
    for lag in range(-max_lag, max_lag + 1):
        x = a[max(0, -lag) : a.size - max(0, lag)]
        y = b[max(0, lag) : b.size - max(0, -lag)]
        if x.std() == 0 or y.std() == 0:
            continue
        r = float(np.corrcoef(x, y)[0, 1])
        if r > best[1] + 1e-12:
            best = (lag, r)
    if not np.isfinite(best[1]):
        return 0, float("nan")
    return best
