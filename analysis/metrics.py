"""Objective quality of estimated visual parameters: AMSE (eq. 6) and ACC (eq. 7).

For one utterance with true parameters o_{r,t} and estimates õ_{r,t} (r = 1…R, t = 1…T),

    AMSE  ε = 1/(R T) Σ_r σ_r⁻² Σ_t (õ_{r,t} − o_{r,t})²
    ACC   ρ = 1/(R T) Σ_r Σ_t (o_{r,t} − μ_r)(õ_{r,t} − μ̃_r) / (σ_r σ̃_r)

with μ_r, σ_r² (μ̃_r, σ̃_r²) the mean and *population* variance of the true (estimated)
r-th parameter over [1, T] — so ρ is the mean over parameters of the Pearson correlation.
The paper uses R = 4 mouth parameters; any R works here.

Over a held-out set of utterances two aggregations are offered and always named:

- ``"mean"`` — the mean over utterances of the per-utterance values (each utterance
  normalised by its own σ_r, as eqs. 6-7 are written; the default);
- ``"pooled"`` — eqs. 6-7 evaluated once on all frames of the set concatenated (statistics
  over the whole set, so long utterances weigh more and between-utterance variation counts).

A parameter whose true trajectory is constant (σ_r = 0; for ACC also σ̃_r = 0) has no
defined value: it is NaN in per-parameter results and left out of the means (with a logged
warning); a result with no defined value at all is NaN.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence

import numpy as np

from analysis.errors import AnalysisError

__all__ = ["amse", "acc", "utterance_scores", "AGGREGATIONS"]

_log = logging.getLogger(__name__)
AGGREGATIONS = ("mean", "pooled")


def _pair(true, estimated, where: str = "") -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(true, dtype=np.float64)
    e = np.asarray(estimated, dtype=np.float64)
    if t.ndim == 1:
        t = t[:, None]
    if e.ndim == 1:
        e = e[:, None]
    if t.ndim != 2 or t.shape != e.shape or t.shape[0] < 2:
        raise AnalysisError(
            f"{where}expected true and estimated parameters of the same shape (n_frames >= 2, "
            f"n_params), got {np.shape(true)} and {np.shape(estimated)}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(e))):
        raise AnalysisError(f"{where}true or estimated parameters hold NaN or infinite values")
    return t, e


def _per_parameter(t: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-parameter (AMSE_r, ACC_r) of one utterance, NaN where undefined."""
    var_t = t.var(axis=0)
    var_e = e.var(axis=0)
    tiny = 1e-24 * np.maximum(1.0, np.abs(t).max(axis=0)) ** 2
    defined_t = var_t > tiny
    defined_e = var_e > 1e-24 * np.maximum(1.0, np.abs(e).max(axis=0)) ** 2
    mse = np.mean((e - t) ** 2, axis=0)
    amse_r = np.where(defined_t, mse / np.where(defined_t, var_t, 1.0), np.nan)
    cov = np.mean((t - t.mean(axis=0)) * (e - e.mean(axis=0)), axis=0)
    both = defined_t & defined_e
    acc_r = np.where(both, cov / np.sqrt(np.where(both, var_t * var_e, 1.0)), np.nan)
    return amse_r, acc_r


def utterance_scores(true, estimated) -> tuple[np.ndarray, np.ndarray]:
    """Per-parameter AMSE and ACC of one utterance.

    Parameters
    ----------
    true, estimated : ndarray, shape (n_frames, n_params)

    Returns
    -------
    amse_r, acc_r : ndarray, shape (n_params,)
        σ_r⁻² · mean_t (õ − o)² and the Pearson correlation, NaN where undefined.
    """
    return _per_parameter(*_pair(true, estimated))


def _is_set(true) -> bool:
    return (
        isinstance(true, Sequence)
        and not isinstance(true, np.ndarray)
        and len(true) > 0
        and np.ndim(true[0]) == 2
    )


def _nanmean(a: np.ndarray, axis=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices stay NaN
        return np.nanmean(a, axis=axis)


def _score(true, estimated, which: int, per_parameter: bool, aggregate: str):
    if aggregate not in AGGREGATIONS:
        raise AnalysisError(f"aggregate must be one of {AGGREGATIONS}, got {aggregate!r}")
    if _is_set(true):
        if not _is_set(estimated) or len(true) != len(estimated):
            raise AnalysisError(
                f"expected as many estimated as true utterances, got {len(estimated)} "
                f"and {len(true)}"
            )
        pairs = [
            _pair(t, e, f"utterance {i}: ")
            for i, (t, e) in enumerate(zip(true, estimated, strict=True))
        ]
        if aggregate == "pooled":
            values = _per_parameter(
                np.concatenate([p[0] for p in pairs]), np.concatenate([p[1] for p in pairs])
            )[which]
        else:
            values = _nanmean(np.stack([_per_parameter(t, e)[which] for t, e in pairs]), axis=0)
    else:
        values = _per_parameter(*_pair(true, estimated))[which]
    if np.isnan(values).any():
        _log.warning(
            "%s undefined for %d parameter(s) (constant trajectory)",
            ("AMSE", "ACC")[which],
            int(np.isnan(values).sum()),
        )
    return values if per_parameter else float(_nanmean(values))


def amse(true, estimated, *, per_parameter: bool = False, aggregate: str = "mean"):
    """Average mean square error normalised by the true variance (eq. 6).

    Parameters
    ----------
    true, estimated : ndarray, shape (n_frames, n_params), or sequences of such arrays
        One utterance, or a held-out set (one array per utterance).
    per_parameter : bool
        Return the value of each parameter (shape (n_params,)) instead of their mean.
    aggregate : {"mean", "pooled"}
        For a set: mean over utterances of per-utterance values, or pooled over all frames.

    Returns
    -------
    float or ndarray, shape (n_params,)
    """
    return _score(true, estimated, 0, per_parameter, aggregate)


def acc(true, estimated, *, per_parameter: bool = False, aggregate: str = "mean"):
    """Average correlation coefficient between true and estimated trajectories (eq. 7).

    Same parameters as :func:`amse`.

    Parameters
    ----------
    true, estimated : ndarray, shape (n_frames, n_params), or sequences of such arrays
        One utterance, or a held-out set (one array per utterance).
    per_parameter : bool
        Return the value of each parameter (shape (n_params,)) instead of their mean.
    aggregate : {"mean", "pooled"}
        For a set: mean over utterances of per-utterance values, or pooled over all frames.

    Returns
    -------
    float or ndarray, shape (n_params,)
        The Pearson correlation (NaN where a trajectory is constant; the mean ignores NaN).

    Raises
    ------
    AnalysisError
        If ``aggregate`` is unknown or the arrays do not pair up.
    """
    return _score(true, estimated, 1, per_parameter, aggregate)
