"""Forward-backward and Viterbi over one sequence, compiled with numba.

The recursions over time are sequential, so they are compiled loops (O(T·N²) each). The
default is the scaled recursion of Rabiner (1989) on emission probabilities normalised per
frame (``exp(log b_t − max_j log b_t(j))``), which is exact and fast; when a scale factor
comes close to underflow (below 1e-200: near-zero transition probabilities into the only
states that explain a frame) or a backward variable overflows, the same quantities are
computed in the log domain instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from avhead.errors import ModelError

__all__ = ["Posterior", "forward_backward", "viterbi", "log_probability"]

#: Below this a scale factor risks overflowing the backward variables (they grow like 1/c_t).
_MIN_SCALE = 1e-200


@dataclass(frozen=True, eq=False)
class Posterior:
    """Result of forward-backward on one sequence.

    Attributes
    ----------
    log_prob : float
        log P(O | λ).
    gamma : ndarray, shape (n_frames, n_states)
        State posteriors P(q_t = j | O, λ).
    xi_sum : ndarray, shape (n_states, n_states) or None
        Σ_t P(q_t = i, q_{t+1} = j | O, λ) (the expected transition counts).
    """

    log_prob: float
    gamma: np.ndarray
    xi_sum: np.ndarray | None


@numba.njit(cache=True)
def _forward_scaled(startprob, transmat, frameprob):  # pragma: no cover - compiled
    n_frames, n_states = frameprob.shape
    alpha = np.empty((n_frames, n_states))
    scale = np.empty(n_frames)
    total = 0.0
    for j in range(n_states):
        alpha[0, j] = startprob[j] * frameprob[0, j]
        total += alpha[0, j]
    scale[0] = total
    if total > 0.0:
        for j in range(n_states):
            alpha[0, j] /= total
    for t in range(1, n_frames):
        total = 0.0
        for j in range(n_states):
            acc = 0.0
            for i in range(n_states):
                acc += alpha[t - 1, i] * transmat[i, j]
            alpha[t, j] = acc * frameprob[t, j]
            total += alpha[t, j]
        scale[t] = total
        if total > 0.0:
            for j in range(n_states):
                alpha[t, j] /= total
    return alpha, scale


@numba.njit(cache=True)
def _backward_scaled(transmat, frameprob, scale):  # pragma: no cover - compiled
    n_frames, n_states = frameprob.shape
    beta = np.empty((n_frames, n_states))
    tmp = np.empty(n_states)
    for i in range(n_states):
        beta[n_frames - 1, i] = 1.0
    for t in range(n_frames - 2, -1, -1):
        for j in range(n_states):
            tmp[j] = frameprob[t + 1, j] * beta[t + 1, j] / scale[t + 1]
        for i in range(n_states):
            acc = 0.0
            for j in range(n_states):
                acc += transmat[i, j] * tmp[j]
            beta[t, i] = acc
    return beta


@numba.njit(cache=True)
def _logsumexp(a):  # pragma: no cover - compiled
    top = -np.inf
    for v in a:
        if v > top:
            top = v
    if top == -np.inf:
        return -np.inf
    acc = 0.0
    for v in a:
        acc += np.exp(v - top)
    return top + np.log(acc)


@numba.njit(cache=True)
def _forward_backward_log(log_startprob, log_transmat, log_b):  # pragma: no cover - compiled
    n_frames, n_states = log_b.shape
    la = np.empty((n_frames, n_states))
    lb = np.empty((n_frames, n_states))
    work = np.empty(n_states)
    for j in range(n_states):
        la[0, j] = log_startprob[j] + log_b[0, j]
    for t in range(1, n_frames):
        for j in range(n_states):
            for i in range(n_states):
                work[i] = la[t - 1, i] + log_transmat[i, j]
            la[t, j] = _logsumexp(work) + log_b[t, j]
    for i in range(n_states):
        lb[n_frames - 1, i] = 0.0
    for t in range(n_frames - 2, -1, -1):
        for i in range(n_states):
            for j in range(n_states):
                work[j] = log_transmat[i, j] + log_b[t + 1, j] + lb[t + 1, j]
            lb[t, i] = _logsumexp(work)
    log_prob = _logsumexp(la[n_frames - 1])
    xi = np.zeros((n_states, n_states))
    for t in range(n_frames - 1):
        for i in range(n_states):
            for j in range(n_states):
                v = la[t, i] + log_transmat[i, j] + log_b[t + 1, j] + lb[t + 1, j] - log_prob
                xi[i, j] += np.exp(v)
    return log_prob, la, lb, xi


@numba.njit(cache=True)
def _viterbi(log_startprob, log_transmat, log_b):  # pragma: no cover - compiled
    n_frames, n_states = log_b.shape
    delta = np.empty((n_frames, n_states))
    back = np.zeros((n_frames, n_states), dtype=np.int64)
    for j in range(n_states):
        delta[0, j] = log_startprob[j] + log_b[0, j]
    for t in range(1, n_frames):
        for j in range(n_states):
            best = -np.inf
            arg = 0
            for i in range(n_states):
                v = delta[t - 1, i] + log_transmat[i, j]
                if v > best:
                    best = v
                    arg = i
            delta[t, j] = best + log_b[t, j]
            back[t, j] = arg
    path = np.empty(n_frames, dtype=np.int64)
    best = -np.inf
    arg = 0
    for j in range(n_states):
        if delta[n_frames - 1, j] > best:
            best = delta[n_frames - 1, j]
            arg = j
    path[n_frames - 1] = arg
    for t in range(n_frames - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return best, path


def _check(log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray) -> np.ndarray:
    log_b = np.ascontiguousarray(log_b, dtype=np.float64)
    if log_b.ndim != 2 or log_b.shape[0] == 0 or log_b.shape[1] != startprob.shape[0]:
        raise ModelError(
            f"expected frame log-likelihoods of shape (n_frames >= 1, {startprob.shape[0]}), "
            f"got {log_b.shape}"
        )
    if np.isnan(log_b).any() or np.isposinf(log_b).any():
        raise ModelError("frame log-likelihoods hold NaN or +inf values")
    return log_b


def _impossible() -> ModelError:
    return ModelError(
        "the sequence has zero probability under the model (every state path is impossible)"
    )


def forward_backward(
    log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray, *, need_xi: bool = True
) -> Posterior:
    """State posteriors and expected transition counts of one sequence.

    Parameters
    ----------
    log_b : ndarray, shape (n_frames, n_states)
        log b_j(o_t), the emission log-likelihood of each frame in each state.
    startprob : ndarray, shape (n_states,)
    transmat : ndarray, shape (n_states, n_states)
    need_xi : bool
        Also compute the expected transition counts (training needs them, inference not).
    """
    log_b = _check(log_b, startprob, transmat)
    top = log_b.max(axis=1)
    if np.isneginf(top).any():
        raise _impossible()
    frameprob = np.exp(log_b - top[:, None])
    alpha, scale = _forward_scaled(startprob, transmat, frameprob)
    if np.all(scale > _MIN_SCALE):
        beta = _backward_scaled(transmat, frameprob, scale)
        if np.all(np.isfinite(beta)):
            log_prob = float(np.sum(np.log(scale)) + np.sum(top))
            gamma = alpha * beta
            xi = None
            if need_xi and len(log_b) > 1:
                weighted = frameprob[1:] * beta[1:] / scale[1:, None]
                xi = transmat * (alpha[:-1].T @ weighted)
            elif need_xi:
                xi = np.zeros_like(transmat)
            return Posterior(log_prob, gamma, xi)
    with np.errstate(divide="ignore"):
        log_start, log_trans = np.log(startprob), np.log(transmat)
    log_prob, la, lb, xi = _forward_backward_log(log_start, log_trans, log_b)
    if not np.isfinite(log_prob):
        raise _impossible()
    gamma = np.exp(la + lb - log_prob)
    return Posterior(float(log_prob), gamma, xi if need_xi else None)


def log_probability(log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray) -> float:
    """log P(O | λ) of one sequence (the forward pass only)."""
    log_b = _check(log_b, startprob, transmat)
    top = log_b.max(axis=1)
    if np.isneginf(top).any():
        return -np.inf
    _, scale = _forward_scaled(startprob, transmat, np.exp(log_b - top[:, None]))
    if np.all(scale > _MIN_SCALE):
        return float(np.sum(np.log(scale)) + np.sum(top))
    with np.errstate(divide="ignore"):
        log_prob, *_ = _forward_backward_log(np.log(startprob), np.log(transmat), log_b)
    return float(log_prob)


def viterbi(
    log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray
) -> tuple[float, np.ndarray]:
    """The most likely state path of one sequence: ``(log P(O, Q* | λ), Q*)``."""
    log_b = _check(log_b, startprob, transmat)
    with np.errstate(divide="ignore"):
        log_prob, path = _viterbi(np.log(startprob), np.log(transmat), log_b)
    if not np.isfinite(log_prob):
        raise _impossible()
    return float(log_prob), path
