"""The parameters of a GMM-HMM as a small frozen dataclass, with versioned save/load.

:class:`HMMParams` is what the estimator learns, what inversion consumes and what model files
store: initial-state probabilities π, the transition matrix A, mixture weights c, means μ and
covariances Σ (``"full"``: one ``(D, D)`` matrix per component; ``"diag"``: one variance vector).
Arrays are copied and made read-only, so a parameter set cannot change under its users.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from avhead._npzfile import read_npz, write_npz
from avhead._threads import blas_single_thread
from avhead.errors import ModelError

__all__ = ["HMMParams", "COVARIANCE_TYPES", "HMM_FORMAT", "HMM_VERSION"]

COVARIANCE_TYPES = ("full", "diag")
HMM_FORMAT = "avhead-hmm"
HMM_VERSION = 1
_FIELDS = ("startprob", "transmat", "weights", "means", "covars")
_PROB_TOL = 1e-6


def _frozen(a: Any, name: str) -> np.ndarray:
    arr = np.array(a, dtype=np.float64, copy=True)
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"HMM parameter {name!r} holds NaN or infinite values")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class HMMParams:
    """Parameters of an N-state, M-mixture Gaussian-mixture HMM over D-dimensional frames.

    Parameters
    ----------
    startprob : ndarray, shape (n_states,)
    transmat : ndarray, shape (n_states, n_states)
        Row-stochastic: ``transmat[i, j] = P(q_{t+1} = j | q_t = i)``.
    weights : ndarray, shape (n_states, n_mixtures)
        Mixture weights, each row sums to 1.
    means : ndarray, shape (n_states, n_mixtures, n_features)
    covars : ndarray, shape (n_states, n_mixtures, n_features, n_features) or (..., n_features)
        Full covariance matrices (``covariance_type="full"``) or variances (``"diag"``).
    covariance_type : {"full", "diag"}
    """

    startprob: np.ndarray
    transmat: np.ndarray
    weights: np.ndarray
    means: np.ndarray
    covars: np.ndarray
    covariance_type: str = "full"

    def __post_init__(self) -> None:
        for name in _FIELDS:
            object.__setattr__(self, name, _frozen(getattr(self, name), name))
        if self.covariance_type not in COVARIANCE_TYPES:
            raise ModelError(
                f"covariance_type must be one of {COVARIANCE_TYPES}, got {self.covariance_type!r}"
            )
        if self.means.ndim != 3:
            raise ModelError(
                f"means must have shape (n_states, n_mixtures, n_features), got {self.means.shape}"
            )
        n, m, d = self.means.shape
        expected = {
            "startprob": (n,),
            "transmat": (n, n),
            "weights": (n, m),
            "covars": (n, m, d, d) if self.covariance_type == "full" else (n, m, d),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape:
                raise ModelError(
                    f"HMM parameter {name!r}: expected shape {shape} for {n} states, {m} "
                    f"mixtures and {d} features, got {getattr(self, name).shape}"
                )
        for name, arr in (
            ("startprob", self.startprob),
            ("transmat", self.transmat),
            ("weights", self.weights),
        ):
            if np.any(arr < 0) or np.any(np.abs(arr.sum(axis=-1) - 1.0) > _PROB_TOL):
                raise ModelError(f"HMM parameter {name!r} must be non-negative and sum to 1")
        if self.covariance_type == "full":
            if np.max(np.abs(self.covars - np.swapaxes(self.covars, -1, -2))) > 1e-8 * max(
                1.0, float(np.max(np.abs(self.covars)))
            ):
                raise ModelError("HMM covariance matrices must be symmetric")
            try:
                with blas_single_thread():
                    np.linalg.cholesky(self.covars)
            except np.linalg.LinAlgError as exc:
                raise ModelError("HMM covariance matrices must be positive definite") from exc
        elif np.any(self.covars <= 0):
            raise ModelError("HMM variances (diagonal covariances) must be positive")

    # -- shapes ---------------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return int(self.means.shape[0])

    @property
    def n_mixtures(self) -> int:
        return int(self.means.shape[1])

    @property
    def n_features(self) -> int:
        return int(self.means.shape[2])

    @cached_property
    def full_covars(self) -> np.ndarray:
        """Covariances as full matrices, shape (n_states, n_mixtures, D, D) (read-only)."""
        if self.covariance_type == "full":
            return self.covars
        out = np.zeros((*self.covars.shape, self.n_features))
        idx = np.arange(self.n_features)
        out[..., idx, idx] = self.covars
        out.setflags(write=False)
        return out

    def moments(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and covariance of the model's frames as one mixture of all its components.

        Each component is weighted by its mixture weight times the long-run occupancy of its
        state (:meth:`stationary_distribution`). Returns ``(mean (D,), covariance (D, D))``.
        """
        occ = self.stationary_distribution()
        w = (occ[:, None] * self.weights).reshape(-1)
        mu = self.means.reshape(-1, self.n_features)
        mean = w @ mu
        cov = np.einsum("k,kij->ij", w, self.full_covars.reshape(-1, *self.full_covars.shape[2:]))
        centred = mu - mean
        cov = cov + (centred * w[:, None]).T @ centred
        return mean, cov

    def stationary_distribution(self) -> np.ndarray:
        """State occupancy of the chain in the long run (uniform mixing for reducible chains)."""
        a = 0.5 * (self.transmat + np.eye(self.n_states))  # lazy chain: aperiodic, same fixpoint
        p = np.full(self.n_states, 1.0 / self.n_states)
        for _ in range(500):
            nxt = p @ a
            if np.max(np.abs(nxt - p)) < 1e-12:
                break
            p = nxt
        return p / p.sum()

    # -- derived parameter sets -----------------------------------------------------------
    def marginal(self, dims: slice | np.ndarray | list[int]) -> HMMParams:
        """The same HMM with emissions marginalised onto the features ``dims``."""
        idx = np.arange(self.n_features)[dims]
        if idx.size == 0:
            raise ModelError("cannot marginalise an HMM onto an empty set of features")
        covars = (
            self.covars[..., idx[:, None], idx[None, :]]
            if self.covariance_type == "full"
            else self.covars[..., idx]
        )
        return HMMParams(
            startprob=self.startprob,
            transmat=self.transmat,
            weights=self.weights,
            means=self.means[..., idx],
            covars=covars,
            covariance_type=self.covariance_type,
        )

    def affine(self, shift: np.ndarray, scale: np.ndarray) -> HMMParams:
        """Parameters for the transformed data ``(x - shift) / scale`` (per feature)."""
        shift = np.asarray(shift, dtype=np.float64)
        scale = np.asarray(scale, dtype=np.float64)
        if self.covariance_type == "full":
            covars = self.covars / np.multiply.outer(scale, scale)
        else:
            covars = self.covars / scale**2
        return HMMParams(
            startprob=self.startprob,
            transmat=self.transmat,
            weights=self.weights,
            means=(self.means - shift) / scale,
            covars=covars,
            covariance_type=self.covariance_type,
        )

    # -- storage --------------------------------------------------------------------------
    def to_arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The arrays of this parameter set, keyed ``prefix + field``."""
        return {prefix + name: getattr(self, name) for name in _FIELDS}

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], covariance_type: str, prefix: str = "", where: str = ""
    ) -> HMMParams:
        """Inverse of :meth:`to_arrays`; ``where`` names the source in error messages."""
        missing = [prefix + n for n in _FIELDS if prefix + n not in arrays]
        if missing:
            raise ModelError(f"{where}: missing HMM arrays {missing}")
        try:
            return cls(
                **{name: arrays[prefix + name] for name in _FIELDS},
                covariance_type=covariance_type,
            )
        except ModelError as exc:
            raise ModelError(f"{where}: {exc}") from exc

    def save(self, path: str | Path) -> None:
        """Write the parameters to ``path`` (npz + JSON header, format ``avhead-hmm`` v1)."""
        write_npz(
            path,
            fmt=HMM_FORMAT,
            version=HMM_VERSION,
            header={"covariance_type": self.covariance_type},
            arrays=self.to_arrays(),
        )

    @classmethod
    def load(cls, path: str | Path) -> HMMParams:
        """Read parameters written by :meth:`save`; raises :class:`ModelError` on a bad file."""
        header, arrays = read_npz(
            path, fmt=HMM_FORMAT, version=HMM_VERSION, error=ModelError, what="HMM parameter"
        )
        return cls.from_arrays(arrays, str(header.get("covariance_type")), where=str(path))

    def allclose(self, other: HMMParams, *, rtol: float = 1e-7, atol: float = 0.0) -> bool:
        """Whether two parameter sets are equal up to tolerance."""
        return self.covariance_type == other.covariance_type and all(
            getattr(self, n).shape == getattr(other, n).shape
            and np.allclose(getattr(self, n), getattr(other, n), rtol=rtol, atol=atol)
            for n in _FIELDS
        )
