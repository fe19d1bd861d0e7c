"""Gaussian emission log-likelihoods and moment statistics for all components at once.

For every component k (an (state, mixture) pair) the Mahalanobis form expands as

    (x − μ_k)ᵀ P_k (x − μ_k) = Σ_{i≤j} c_ij P_k,ij x_i x_j − 2 (P_k μ_k)ᵀ x + μ_kᵀ P_k μ_k,

with c_ii = 1 and c_ij = 2 (i < j). With the *feature map* z(x) = [x_i x_j (i ≤ j) | x | 1] of
length D(D+1)/2 + D + 1, the log-likelihoods of all frames under all N·M components are ONE
matrix product ``Z @ W`` (frames × features times features × components), and the M-step's
zeroth, first and second moments are ONE product ``γᵀ @ Z``. Memory stays
O(T·N·M + chunk·D²/2): the map is built for a bounded chunk of frames at a time, never
O(T·N·M·D²).

The expansion loses accuracy when ‖x‖ and ‖μ‖ are large compared with the spread of the
component, so callers work in standardised coordinates (data centred and scaled per feature,
see :class:`Frame`), where the rounding error is ~1e-12 of the result;
:meth:`GaussianEmissions.exact_log_likelihood` evaluates the same quantity by triangular
solves against the Cholesky factors, for verification.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avhead._threads import blas_single_thread
from avhead.errors import ModelError
from avhead.hmm.params import HMMParams

__all__ = [
    "Frame",
    "pair_indices",
    "feature_map",
    "QuadraticForms",
    "GaussianEmissions",
    "moment_statistics",
    "unpack_symmetric",
    "LOG_2PI",
]

LOG_2PI = float(np.log(2.0 * np.pi))
_CHUNK_BYTES = 24 * 2**20  # size of one chunk of the feature map


@dataclass(frozen=True, eq=False)
class Frame:
    """Per-feature affine coordinates ``x' = (x - shift) / scale`` used for the computations.

    Parameters
    ----------
    shift : ndarray, shape (n_features,)
        Subtracted from each feature.
    scale : ndarray, shape (n_features,)
        Positive divisor of each shifted feature.
    """

    shift: np.ndarray
    scale: np.ndarray

    @classmethod
    def identity(cls, n_features: int) -> Frame:
        return cls(np.zeros(n_features), np.ones(n_features))

    @classmethod
    def of_data(cls, X: np.ndarray) -> Frame:
        """Centre and scale of data; features with (numerically) zero spread get scale 1."""
        shift = X.mean(axis=0)
        scale = X.std(axis=0)
        tiny = 1e-12 * np.maximum(1.0, np.abs(shift))
        return cls(shift, np.where(scale > tiny, scale, 1.0))

    @classmethod
    def of_params(cls, params: HMMParams) -> Frame:
        """The mean and standard deviation of the frames the model describes."""
        mean, cov = params.moments()
        std = np.sqrt(np.maximum(np.diag(cov), 0.0))
        return cls(mean, np.where(std > 0, std, 1.0))

    def apply(self, X: np.ndarray) -> np.ndarray:
        return (X - self.shift) / self.scale

    def log_jacobian(self) -> float:
        """``log |dx'/dx|``: add it to a log-density computed in frame coordinates."""
        return -float(np.sum(np.log(self.scale)))


def pair_indices(n_features: int, covariance_type: str) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) of the second-order part of the feature map (i ≤ j, row-major).

    Parameters
    ----------
    n_features : int
        D, the number of features.
    covariance_type : {"full", "diag"}
        ``"full"``: all pairs i ≤ j; ``"diag"``: the pairs (i, i) only.

    Returns
    -------
    rows, cols : ndarray of int, shape (n_pairs,)
        The indices i and j; ``n_pairs`` is D(D+1)/2 for ``"full"`` and D for ``"diag"``.
    """
    if covariance_type == "full":
        return np.triu_indices(n_features)
    idx = np.arange(n_features)
    return idx, idx


def feature_map(
    X: np.ndarray, covariance_type: str, *, out: np.ndarray | None = None
) -> np.ndarray:
    """z(x) = [x_i x_j for the pairs | x | 1] for every row of ``X``.

    Parameters
    ----------
    X : ndarray, shape (n_frames, n_features)
    covariance_type : {"full", "diag"}
    out : ndarray, shape (n_map, >= n_frames), optional
        Buffer to fill (its first ``n_frames`` columns), reused across chunks.

    Returns
    -------
    Z : ndarray, shape (n_frames, n_map)
        ``n_map = n_pairs + n_features + 1`` with ``n_pairs`` D(D+1)/2 for ``"full"`` and D
        for ``"diag"``. A transposed view: the map is built one contiguous block per i.
    """
    t, d = X.shape
    n_pairs = d * (d + 1) // 2 if covariance_type == "full" else d
    XT = np.ascontiguousarray(X.T)
    ZT = np.empty((n_pairs + d + 1, t)) if out is None else out[:, :t]
    if covariance_type == "full":
        off = 0
        for i in range(d):
            np.multiply(XT[i:], XT[i], out=ZT[off : off + d - i])
            off += d - i
    else:
        np.multiply(XT, XT, out=ZT[:d])
    ZT[n_pairs : n_pairs + d] = XT
    ZT[-1] = 1.0
    return ZT.T


def _chunks(n_frames: int, width: int) -> tuple[list[slice], np.ndarray]:
    """Frame slices of a bounded feature-map size, and one buffer to build them in."""
    step = min(n_frames, max(64, _CHUNK_BYTES // (8 * width)))
    slices = [slice(s, min(s + step, n_frames)) for s in range(0, n_frames, step)]
    return slices, np.empty((width, step))


class QuadraticForms:
    """``offset_k + factor · (x − μ_k)ᵀ Q_k (x − μ_k)`` for all k, via the feature map.

    Parameters
    ----------
    matrices : ndarray, shape (K, D, D) or (K, D)
        Symmetric matrices Q_k (``"full"``) or their diagonals (``"diag"``).
    centres : ndarray, shape (K, D)
    offsets : ndarray, shape (K,), optional
    factor : float
    """

    def __init__(self, matrices, centres, offsets=None, *, factor: float = 1.0):
        centres = np.asarray(centres, dtype=np.float64)
        d = centres.shape[1]
        self.covariance_type = "full" if np.ndim(matrices) == 3 else "diag"
        self.n_features = d
        rows, cols = pair_indices(d, self.covariance_type)
        if self.covariance_type == "full":
            coef = np.where(rows == cols, 1.0, 2.0)
            second = matrices[:, rows, cols] * coef
            q_mu = np.einsum("kij,kj->ki", matrices, centres)
        else:
            second = np.asarray(matrices, dtype=np.float64)
            q_mu = second * centres
        const = np.einsum("ki,ki->k", q_mu, centres)
        W = np.concatenate([second, -2.0 * q_mu, const[:, None]], axis=1).T * factor
        if offsets is not None:
            W[-1] += offsets
        self.weights = np.ascontiguousarray(W)  # (n_map, K)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Values for every frame, shape (n_frames, K)."""
        out = np.empty((X.shape[0], self.weights.shape[1]))
        slices, buf = _chunks(X.shape[0], self.weights.shape[0])
        for sl in slices:
            Z = feature_map(X[sl], self.covariance_type, out=buf)
            np.matmul(Z, self.weights, out=out[sl])
        return out


class GaussianEmissions:
    """Weighted component log-densities log c_jk + log N(x; μ_jk, Σ_jk) of an HMM.

    Built for parameters expressed in the coordinates the data will be given in (see
    :class:`Frame`); Cholesky factors, log-determinants and precisions are computed once.

    Parameters
    ----------
    params : HMMParams
        The model's parameters, in the data's coordinates.
    """

    def __init__(self, params: HMMParams):
        with blas_single_thread():
            self._build(params)

    def _build(self, params: HMMParams) -> None:
        self.params = params
        n, m, d = params.means.shape
        self.shape = (n, m)
        mu = params.means.reshape(n * m, d)
        with np.errstate(divide="ignore"):
            log_w = np.log(params.weights.reshape(-1))
        if params.covariance_type == "full":
            cov = params.covars.reshape(n * m, d, d)
            try:
                chol = np.linalg.cholesky(cov)
            except np.linalg.LinAlgError as exc:
                raise ModelError("a covariance matrix is not positive definite") from exc
            # numpy's batched inverse of the triangular factors: equal to scipy's triangular
            # solves within 1e-16 (relative) on the README's model, and it spares every fresh
            # `avhead invert` / `animate` scipy.linalg's import (0.25-0.35 s)
            inv_chol = np.linalg.inv(chol)
            prec = np.matmul(np.swapaxes(inv_chol, 1, 2), inv_chol)
            prec = 0.5 * (prec + np.swapaxes(prec, 1, 2))
            logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2)), axis=1)
            self.cholesky = chol
        else:
            var = params.covars.reshape(n * m, d)
            prec = 1.0 / var
            logdet = np.sum(np.log(var), axis=1)
            self.cholesky = np.sqrt(var)
        self.precisions = prec
        self.log_norm = -0.5 * (d * LOG_2PI + logdet)
        self.forms = QuadraticForms(prec, mu, log_w + self.log_norm, factor=-0.5)

    def log_likelihood(self, X: np.ndarray) -> np.ndarray:
        """log c_jk N(x_t; μ_jk, Σ_jk) for all frames, shape (n_frames, n_states, n_mixtures)."""
        return self.forms(X).reshape(X.shape[0], *self.shape)

    def exact_log_likelihood(self, X: np.ndarray) -> np.ndarray:
        """The same values by triangular solves (O(T·N·M·D²) time; for verification)."""
        from scipy import linalg

        n, m = self.shape
        mu = self.params.means.reshape(n * m, -1)
        with np.errstate(divide="ignore"):
            log_w = np.log(self.params.weights.reshape(-1))
        out = np.empty((X.shape[0], n * m))
        for k in range(n * m):
            diff = X - mu[k]
            if self.params.covariance_type == "full":
                y = linalg.solve_triangular(self.cholesky[k], diff.T, lower=True)
                out[:, k] = -0.5 * np.sum(y * y, axis=0)
            else:
                out[:, k] = -0.5 * np.sum((diff / self.cholesky[k]) ** 2, axis=1)
        return (out + log_w + self.log_norm).reshape(X.shape[0], n, m)


def moment_statistics(
    X: np.ndarray, posteriors: np.ndarray, covariance_type: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zeroth, first and second posterior-weighted moments of the frames per component.

    Parameters
    ----------
    X : ndarray, shape (n_frames, n_features)
    posteriors : ndarray, shape (n_frames, K)
    covariance_type : {"full", "diag"}

    Returns
    -------
    counts : ndarray, shape (K,)
        Σ_t γ_tk.
    first : ndarray, shape (K, n_features)
        Σ_t γ_tk x_t.
    second : ndarray, shape (K, n_pairs)
        Σ_t γ_tk x_ti x_tj for the pairs of :func:`pair_indices`.
    """
    d = X.shape[1]
    n_pairs = d * (d + 1) // 2 if covariance_type == "full" else d
    acc = np.zeros((posteriors.shape[1], n_pairs + d + 1))
    slices, buf = _chunks(X.shape[0], n_pairs + d + 1)
    for sl in slices:
        acc += posteriors[sl].T @ feature_map(X[sl], covariance_type, out=buf)
    return acc[:, -1], acc[:, n_pairs:-1], acc[:, :n_pairs]


def unpack_symmetric(packed: np.ndarray, n_features: int) -> np.ndarray:
    """Symmetric matrices (K, D, D) from their packed upper triangles (K, D(D+1)/2).

    Parameters
    ----------
    packed : ndarray, shape (n_matrices, n_features * (n_features + 1) // 2)
        Upper triangles, row-major (the order of :func:`pair_indices`).
    n_features : int
        D, the size of each matrix.

    Returns
    -------
    ndarray, shape (n_matrices, n_features, n_features)
        The symmetric matrices.
    """
    rows, cols = pair_indices(n_features, "full")
    out = np.empty((packed.shape[0], n_features, n_features))
    out[:, rows, cols] = packed
    out[:, cols, rows] = packed
    return out
