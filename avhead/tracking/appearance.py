"""The online appearance model and the robust loss of the tracker.

Following Dornaika & Davoine (2006), every pixel of the shape-free texture has a Gaussian
appearance ``N(μ_i, σ_i²)`` that is updated recursively after each tracked frame,

    μ ← (1 − a) μ + a x,        σ² ← (1 − a) σ² + a (x − μ)²,

with ``a = max(rate, 1 / (n + 1))`` (a running average over the first ``1/rate`` frames, then an
exponential forgetting with memory ``≈ 1/rate`` frames). Pixels judged outliers by the robust
weights are updated less, so that an occlusion does not become the model.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AppearanceModel", "robust_weights", "robust_cost", "ROBUST_LOSSES"]

ROBUST_LOSSES = ("huber", "geman-mcclure", "none")


def robust_weights(r: np.ndarray, *, loss: str, c: float) -> np.ndarray:
    """IRLS weights ``ρ'(r)/r`` of the normalised residuals ``r``.

    Parameters
    ----------
    r : ndarray
        Residuals, normalised by their standard deviations.
    loss : {"huber", "geman-mcclure", "none"}
        The robust loss ρ (any other value: least squares).
    c : float
        Scale of the loss, in standard deviations.

    Returns
    -------
    ndarray
        The weights, same shape as ``r``.
    """
    if loss == "huber":
        a = np.abs(r)
        return np.where(a <= c, 1.0, c / np.maximum(a, 1e-12))
    if loss == "geman-mcclure":
        return c**4 / (c**2 + r**2) ** 2
    return np.ones_like(r)


def robust_cost(r: np.ndarray, *, loss: str, c: float) -> float:
    """``Σ ρ(r)`` with ρ(r) ≈ r²/2 near 0 for every loss.

    Parameters
    ----------
    r : ndarray
        Residuals, normalised by their standard deviations.
    loss : {"huber", "geman-mcclure", "none"}
        The robust loss ρ (any other value: least squares).
    c : float
        Scale of the loss, in standard deviations.

    Returns
    -------
    float
        The total cost.
    """
    if loss == "huber":
        a = np.abs(r)
        return float(np.sum(np.where(a <= c, 0.5 * r**2, c * a - 0.5 * c**2)))
    if loss == "geman-mcclure":
        return float(np.sum(0.5 * c**2 * r**2 / (c**2 + r**2)))
    return float(0.5 * np.sum(r**2))


class AppearanceModel:
    """Per-pixel running mean and variance of the shape-free texture.

    Parameters
    ----------
    rate : float
        Forgetting rate ``a`` once the first ``1/rate`` frames are averaged.
    variance_init : float
        Variance of every pixel before any update (the first texture sets the mean).
    variance_floor : float
        Lower bound of every pixel's variance.
    """

    def __init__(self, *, rate: float, variance_init: float, variance_floor: float):
        self.rate = float(rate)
        self.variance_init = float(variance_init)
        self.variance_floor = float(variance_floor)
        self.mean_: np.ndarray | None = None
        self.var_: np.ndarray | None = None
        self.n_updates_ = 0

    def start(self, texture: np.ndarray) -> None:
        """Reset the model to ``texture`` (n_pixels,) with the initial variance."""
        self.mean_ = np.array(texture, dtype=np.float64)
        self.var_ = np.full_like(self.mean_, max(self.variance_init, self.variance_floor))
        self.n_updates_ = 1

    @property
    def std_(self) -> np.ndarray:
        return np.sqrt(self.var_)

    def update(self, texture: np.ndarray, weights: np.ndarray | None = None) -> None:
        """Blend one tracked texture in; ``weights`` (0-1 per pixel) scale the update."""
        a = max(self.rate, 1.0 / (self.n_updates_ + 1))
        a = a if weights is None else a * np.asarray(weights)
        diff = np.asarray(texture, dtype=np.float64) - self.mean_
        self.mean_ = self.mean_ + a * diff
        self.var_ = np.maximum((1.0 - a) * self.var_ + a * diff**2, self.variance_floor)
        self.n_updates_ += 1
