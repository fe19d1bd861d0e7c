"""Feature standardisation with statistics stored alongside a model."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from avhead.errors import ConfigError
from avhead.validation import check_number

__all__ = ["Standardization"]


@dataclass(frozen=True, eq=False)
class Standardization:
    """Per-dimension affine map ``(X - mean) / scale`` and its inverse.

    Parameters
    ----------
    mean : ndarray, shape (n_dims,)
    scale : ndarray, shape (n_dims,)
        Positive; :meth:`fit` floors it for (near-)constant dimensions.
    """

    mean: np.ndarray
    scale: np.ndarray

    def __post_init__(self) -> None:
        mean = np.array(self.mean, dtype=np.float64)
        scale = np.array(self.scale, dtype=np.float64)
        if mean.ndim != 1 or mean.size == 0 or scale.shape != mean.shape:
            raise ConfigError(
                "Standardization: expected mean and scale of the same shape (n_dims,), got "
                f"{mean.shape} and {scale.shape}"
            )
        if not np.isfinite(mean).all():
            raise ConfigError("Standardization: mean must be finite")
        bad = ~(np.isfinite(scale) & (scale > 0))
        if bad.any():
            i = int(np.argmax(bad))
            raise ConfigError(
                f"Standardization: scale must be finite and positive, found {float(scale[i])!r} "
                f"at dimension {i}"
            )
        mean.flags.writeable = False
        scale.flags.writeable = False
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "scale", scale)

    @property
    def n_dims(self) -> int:
        return int(self.mean.shape[0])

    @classmethod
    def fit(cls, X: np.ndarray, *, rel_floor: float = 1e-6) -> Standardization:
        """Mean and standard deviation of the rows of ``X`` (population statistics).

        A dimension whose standard deviation is at most ``rel_floor`` times the largest one
        (or exactly zero) gets scale 1: it is only centred, never blown up.

        Parameters
        ----------
        X : ndarray, shape (n_frames, n_dims)
            Training features, all utterances concatenated.
        """
        X = _as_matrix(X, "X")
        check_number("rel_floor", rel_floor, minimum=0, below=1)
        mean = X.mean(axis=0)
        std = X.std(axis=0)
        tiny = max(float(std.max()) * rel_floor, np.finfo(np.float64).tiny)
        scale = np.where(std > tiny, std, 1.0)
        return cls(mean=mean, scale=scale)

    def _check(self, X: np.ndarray, name: str) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim == 0 or X.shape[-1] != self.n_dims:
            raise ConfigError(
                f"expected {name} with {self.n_dims} columns (the standardisation's dimension), "
                f"got shape {X.shape}"
            )
        return X

    def apply(self, X: np.ndarray) -> np.ndarray:
        """``(X - mean) / scale``; X of shape (..., n_dims)."""
        return (self._check(X, "X") - self.mean) / self.scale

    def invert(self, X: np.ndarray) -> np.ndarray:
        """``X * scale + mean``; undoes :meth:`apply`."""
        return self._check(X, "X") * self.scale + self.mean

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "scale": self.scale.tolist()}

    @classmethod
    def from_dict(cls, d: Any) -> Standardization:
        if not isinstance(d, dict):
            raise ConfigError(f"standardisation must be a mapping, got {type(d).__name__}")
        missing = [k for k in ("mean", "scale") if k not in d]
        extra = sorted(set(d) - {"mean", "scale"})
        if missing or extra:
            raise ConfigError(
                "standardisation: expected exactly the fields 'mean' and 'scale'"
                + (f"; missing {missing}" if missing else "")
                + (f"; unknown {extra}" if extra else "")
            )
        try:
            mean = np.asarray(d["mean"], dtype=np.float64)
            scale = np.asarray(d["scale"], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ConfigError(
                f"standardisation: mean and scale must be lists of numbers ({exc})"
            ) from exc
        return cls(mean=mean, scale=scale)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Standardization):
            return NotImplemented
        return np.array_equal(self.mean, other.mean) and np.array_equal(self.scale, other.scale)


def _as_matrix(X: Any, name: str) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise ConfigError(f"expected {name} of shape (n_frames >= 1, n_dims >= 1), got {X.shape}")
    if not np.isfinite(X).all():
        raise ConfigError(
            f"{name} holds {int((~np.isfinite(X)).sum())} NaN or infinite value(s): "
            "expected finite features"
        )
    return X
