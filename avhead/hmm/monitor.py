"""Convergence monitor of Baum-Welch: the full log-likelihood history instead of prints."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

__all__ = ["ConvergenceMonitor"]

_log = logging.getLogger(__name__)

#: A decrease of the log-likelihood smaller than this (relative) is rounding, not a bug.
ROUNDING = 1e-9


@dataclass
class ConvergenceMonitor:
    """History of one EM run.

    Parameters
    ----------
    tol : float
        Convergence threshold on the relative log-likelihood change
        ``(L_i − L_{i−1}) / |L_{i−1}|``.
    n_iter : int
        Maximum number of iterations.
    n_frames : int
        Number of training frames (for per-frame figures).
    history : list of float
        ``history[i]`` is the training log-likelihood of the parameters at the start of
        iteration ``i`` (the E-step's value, as hmmlearn reports it).
    times : list of float
        Wall-clock seconds of each iteration (E-step and M-step).
    reseeded : list of int
        Iterations whose M-step re-seeded starved components (the one step allowed to lower
        the log-likelihood; no convergence test is made right after it).
    """

    tol: float
    n_iter: int
    n_frames: int = 0
    history: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    reseeded: list[int] = field(default_factory=list)

    def report(self, log_prob: float, seconds: float) -> None:
        """Record the log-likelihood of the current iteration's E-step."""
        if self.history and not self._after_reseed():
            prev = self.history[-1]
            if log_prob - prev < -ROUNDING * max(1.0, abs(prev)):
                _log.warning(
                    "log-likelihood decreased from %.10g to %.10g at iteration %d",
                    prev,
                    log_prob,
                    len(self.history),
                )
        self.history.append(float(log_prob))
        self.times.append(float(seconds))

    def mark_reseeded(self) -> None:
        """Note that the M-step after the last reported E-step re-seeded components."""
        self.reseeded.append(len(self.history) - 1)

    def _after_reseed(self) -> bool:
        return bool(self.reseeded) and self.reseeded[-1] == len(self.history) - 1

    @property
    def iter(self) -> int:
        """Number of iterations run."""
        return len(self.history)

    @property
    def relative_change(self) -> float:
        """Relative change of the log-likelihood over the last iteration (inf if unknown)."""
        if len(self.history) < 2:
            return float("inf")
        prev = self.history[-2]
        return (self.history[-1] - prev) / max(abs(prev), 1e-300)

    @property
    def converged(self) -> bool:
        """True once the relative change fell below ``tol`` (not right after a re-seed)."""
        if len(self.history) < 2:
            return False
        if self.reseeded and self.reseeded[-1] == len(self.history) - 2:
            return False
        return self.relative_change < self.tol

    def to_dict(self) -> dict:
        return {
            "tol": self.tol,
            "n_iter": self.n_iter,
            "n_frames": self.n_frames,
            "history": list(self.history),
            "times": list(self.times),
            "reseeded": list(self.reseeded),
            "converged": self.converged,
        }
