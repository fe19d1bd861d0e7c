"""Forward-backward and Viterbi: batched NumPy for training, compiled for one sequence.

Both use the scaled recursion of Rabiner (1989) on emission probabilities normalised per
frame (``exp(log b_t − max_j log b_t(j))``), which is exact and fast. When a scale factor
underflows (below 1e-300: zero or near-zero transition probabilities into the only states
that explain a frame, see ``AVHMM(transition_floor=...)``) or a backward variable
overflows, that sequence is recomputed in the log domain.

- :func:`forward_backward_many` runs the recursions over *all* training sequences at once
  (one small matrix product per time step for the whole batch), in NumPy: training needs no
  compiler and little memory;
- :func:`forward_backward`, :func:`log_probability` and :func:`viterbi` handle one long
  sequence with the numba kernels of :mod:`avhead.hmm._compiled` (imported on first use),
  which is what inference (HMM inversion) spends its time in. Importing numba and loading
  the cached kernels costs about a second in a fresh process, more than a short utterance's
  whole inversion, so the scaled recursions of sequences of up to :data:`NUMPY_MAX_FRAMES`
  frames run as NumPy loops instead (the choice depends on the length only, so a result
  never depends on what the process did before).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avhead.errors import ModelError

__all__ = [
    "Posterior",
    "forward_backward",
    "forward_backward_many",
    "log_probability",
    "viterbi",
]

#: Below this a scale factor loses precision (subnormal); the backward variables grow like
#: 1/c_t and are checked for overflow separately.
_MIN_SCALE = 1e-300
#: Emission probabilities (relative to each frame's best state) below this are zero.
_TINY = 1e-250
#: One sequence of at most this many frames runs the scaled recursions in NumPy (a few
#: microseconds a frame, no compiler to load); longer ones use the numba kernels.
NUMPY_MAX_FRAMES = 400


def _forward_scaled_numpy(startprob, transmat, frameprob):
    """The scaled forward pass of :func:`avhead.hmm._compiled.forward_scaled`, in NumPy."""
    n_frames, n_states = frameprob.shape
    alpha = np.empty((n_frames, n_states))
    scale = np.empty(n_frames)
    a = startprob * frameprob[0]
    for t in range(n_frames):
        if t:
            a = (a @ transmat) * frameprob[t]
        total = a.sum()
        scale[t] = total
        if total > 0.0:
            a = a / total
        alpha[t] = a
    return alpha, scale


def _backward_scaled_numpy(transmat, frameprob, scale):
    """The scaled backward pass of :func:`avhead.hmm._compiled.backward_scaled`, in NumPy."""
    n_frames, n_states = frameprob.shape
    beta = np.empty((n_frames, n_states))
    beta[-1] = 1.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for t in range(n_frames - 2, -1, -1):
            beta[t] = transmat @ (frameprob[t + 1] * beta[t + 1] / scale[t + 1])
    return beta


def _scaled_kernels(n_frames: int):
    """``(forward_scaled, backward_scaled)`` for a sequence of ``n_frames``."""
    if n_frames <= NUMPY_MAX_FRAMES:
        return _forward_scaled_numpy, _backward_scaled_numpy
    from avhead.hmm import _compiled

    return _compiled.forward_scaled, _compiled.backward_scaled


@dataclass(frozen=True, eq=False)
class Posterior:
    """Result of forward-backward.

    Parameters
    ----------
    log_prob : float or ndarray, shape (n_sequences,)
        log P(O | λ) (per sequence for :func:`forward_backward_many`).
    gamma : ndarray, shape (n_frames, n_states)
        State posteriors P(q_t = j | O, λ).
    xi_sum : ndarray, shape (n_states, n_states) or None
        Σ_t P(q_t = i, q_{t+1} = j | O, λ) (the expected transition counts, summed over
        sequences).
    start : ndarray, shape (n_states,) or None
        Σ over sequences of γ_1 (the expected initial-state counts).
    """

    log_prob: float | np.ndarray
    gamma: np.ndarray
    xi_sum: np.ndarray | None
    start: np.ndarray | None = None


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


# -- log domain (fallback), NumPy ---------------------------------------------------------
def _log_domain(log_b, startprob, transmat):
    """Forward-backward of one sequence in the log domain: (log_prob, gamma, xi_sum)."""
    from scipy.special import logsumexp

    with np.errstate(divide="ignore"):
        log_start, log_trans = np.log(startprob), np.log(transmat)
    n_frames, n = log_b.shape
    la = np.empty((n_frames, n))
    lb = np.zeros((n_frames, n))
    la[0] = log_start + log_b[0]
    for t in range(1, n_frames):
        la[t] = logsumexp(la[t - 1][:, None] + log_trans, axis=0) + log_b[t]
    for t in range(n_frames - 2, -1, -1):
        lb[t] = logsumexp(log_trans + (log_b[t + 1] + lb[t + 1])[None, :], axis=1)
    log_prob = float(logsumexp(la[-1]))
    if not np.isfinite(log_prob):
        raise _impossible()
    gamma = np.exp(la + lb - log_prob)
    xi = np.zeros((n, n))
    for t in range(n_frames - 1):
        xi += np.exp(la[t][:, None] + log_trans + (log_b[t + 1] + lb[t + 1])[None, :] - log_prob)
    return log_prob, gamma, xi


# -- many sequences, NumPy ------------------------------------------------------------------
def _batches(lengths: np.ndarray) -> list[np.ndarray]:
    """Sequence indices by decreasing length, grouped so that padding at most doubles a group."""
    order = np.argsort(-lengths, kind="stable")
    groups, current = [], [order[0]]
    for s in order[1:]:
        if 2 * lengths[s] >= lengths[current[0]]:
            current.append(s)
        else:
            groups.append(np.array(current))
            current = [s]
    groups.append(np.array(current))
    return groups


def _padded_pass(frameprob, lengths, startprob, transmat, backward):
    """Scaled forward (and backward) over a padded batch sorted by decreasing length.

    The sequences active at time t are a prefix of the batch. Returns alpha, beta (or None),
    scale, each padded with zeros (alpha, beta) or ones (scale).
    """
    n_seq, max_len, _ = frameprob.shape
    active = np.searchsorted(-lengths, -np.arange(max_len), side="left")  # number with len > t
    alpha = np.zeros_like(frameprob)
    scale = np.ones((n_seq, max_len))
    a = startprob * frameprob[:, 0]
    scale[:, 0] = a.sum(axis=1)
    alpha[:, 0] = a / np.where(scale[:, 0] > 0, scale[:, 0], 1.0)[:, None]
    for t in range(1, max_len):
        k = active[t]
        a = (alpha[:k, t - 1] @ transmat) * frameprob[:k, t]
        c = a.sum(axis=1)
        scale[:k, t] = c
        alpha[:k, t] = a / np.where(c > 0, c, 1.0)[:, None]
    if not backward:
        return alpha, None, scale
    beta = np.zeros_like(frameprob)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for t in range(max_len - 1, -1, -1):
            k, k_next = active[t], (active[t + 1] if t + 1 < max_len else 0)
            beta[k_next:k, t] = 1.0
            if k_next:
                w = frameprob[:k_next, t + 1] * beta[:k_next, t + 1] / scale[:k_next, t + 1, None]
                beta[:k_next, t] = w @ transmat.T
    return alpha, beta, scale


def forward_backward_many(
    log_b: np.ndarray,
    lengths: np.ndarray,
    startprob: np.ndarray,
    transmat: np.ndarray,
    *,
    need_xi: bool = True,
    backward: bool = True,
) -> Posterior:
    """Forward-backward over many sequences at once.

    Parameters
    ----------
    log_b : ndarray, shape (n_frames, n_states)
        log b_j(o_t) of every frame, sequences concatenated.
    lengths : ndarray of int, shape (n_sequences,)
    startprob : ndarray, shape (n_states,)
    transmat : ndarray, shape (n_states, n_states)
    need_xi : bool
        Also the expected transition and initial-state counts (training).
    backward : bool
        ``False``: the forward pass only, for log-likelihoods (``gamma`` is then the filtered
        distribution P(q_t | o_1..t) and ``need_xi`` must be False).

    Returns
    -------
    Posterior
        ``log_prob`` holds one value per sequence.
    """
    log_b = _check(log_b, startprob, transmat)
    lengths = np.asarray(lengths, dtype=np.int64)
    if need_xi and not backward:
        raise ValueError("transition counts need the backward pass")
    n = log_b.shape[1]
    top = log_b.max(axis=1)
    if np.isneginf(top).any():
        raise _impossible()
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    log_prob = np.add.reduceat(top, starts)
    gamma = np.empty_like(log_b)
    xi = np.zeros((n, n)) if need_xi else None
    start = np.zeros(n) if need_xi else None
    for group in _batches(lengths):
        lens = lengths[group]
        frameprob = np.zeros((len(group), int(lens[0]), n))
        for row, s in enumerate(group):
            sl = slice(starts[s], starts[s] + lengths[s])
            frameprob[row, : lengths[s]] = np.exp(log_b[sl] - top[sl, None])
        frameprob[frameprob < _TINY] = 0.0  # no subnormals (slow arithmetic)
        alpha, beta, scale = _padded_pass(frameprob, lens, startprob, transmat, backward)
        ok = np.all(scale > _MIN_SCALE, axis=1)
        if backward:
            ok &= np.all(np.isfinite(beta), axis=(1, 2))
        post = alpha * beta if backward else alpha
        log_prob[group] += np.log(np.where(scale > 0, scale, 1.0)).sum(axis=1)
        for row, s in enumerate(group):
            sl = slice(starts[s], starts[s] + lengths[s])
            if ok[row]:
                gamma[sl] = post[row, : lengths[s]]
                continue
            lp, g, x = _log_domain(log_b[sl], startprob, transmat)  # underflow: log domain
            log_prob[s], gamma[sl] = lp, g
            if need_xi:
                xi += x
                start += g[0]
        if need_xi:
            good = np.flatnonzero(ok)
            if good.size and frameprob.shape[1] > 1:
                w = frameprob[good, 1:] * beta[good, 1:] / scale[good, 1:, None]
                xi += transmat * (alpha[good, :-1].reshape(-1, n).T @ w.reshape(-1, n))
            start += post[good, 0].sum(axis=0)
    return Posterior(log_prob, gamma, xi, start)


# -- one sequence, compiled -------------------------------------------------------------------
def forward_backward(
    log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray, *, need_xi: bool = True
) -> Posterior:
    """State posteriors and expected transition counts of one sequence (compiled).

    Parameters
    ----------
    log_b : ndarray, shape (n_frames, n_states)
        log b_j(o_t), the emission log-likelihood of each frame in each state.
    startprob : ndarray, shape (n_states,)
        Initial state probabilities.
    transmat : ndarray, shape (n_states, n_states)
        Transition probabilities (rows sum to 1).
    need_xi : bool
        Also compute the expected transition counts (training needs them, inference not).

    Returns
    -------
    Posterior
        ``log_prob`` (float), ``gamma``, and with ``need_xi`` ``xi_sum`` and ``start``.

    Raises
    ------
    ModelError
        If ``log_b`` has the wrong shape, holds NaN or +inf, or the sequence is impossible
        under the model.
    """
    log_b = _check(log_b, startprob, transmat)
    top = log_b.max(axis=1)
    if np.isneginf(top).any():
        raise _impossible()
    frameprob = np.exp(log_b - top[:, None])
    frameprob[frameprob < _TINY] = 0.0  # no subnormals (slow arithmetic)
    forward_scaled, backward_scaled = _scaled_kernels(len(log_b))
    alpha, scale = forward_scaled(startprob, transmat, frameprob)
    if np.all(scale > _MIN_SCALE):
        beta = backward_scaled(transmat, frameprob, scale)
        if np.all(np.isfinite(beta)):
            log_prob = float(np.sum(np.log(scale)) + np.sum(top))
            gamma = alpha * beta
            xi = None
            if need_xi and len(log_b) > 1:
                weighted = frameprob[1:] * beta[1:] / scale[1:, None]
                xi = transmat * (alpha[:-1].T @ weighted)
            elif need_xi:
                xi = np.zeros_like(transmat)
            return Posterior(log_prob, gamma, xi, gamma[0] if need_xi else None)
    from avhead.hmm import _compiled

    with np.errstate(divide="ignore"):
        log_start, log_trans = np.log(startprob), np.log(transmat)
    log_prob, la, lb, xi = _compiled.forward_backward_log(log_start, log_trans, log_b)
    if not np.isfinite(log_prob):
        raise _impossible()
    gamma = np.exp(la + lb - log_prob)
    return Posterior(float(log_prob), gamma, xi if need_xi else None, gamma[0] if need_xi else None)


def log_probability(log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray) -> float:
    """log P(O | λ) of one sequence (the forward pass only; -inf if impossible).

    Parameters
    ----------
    log_b : ndarray, shape (n_frames, n_states)
        log b_j(o_t), the emission log-likelihood of each frame in each state.
    startprob : ndarray, shape (n_states,)
        Initial state probabilities.
    transmat : ndarray, shape (n_states, n_states)
        Transition probabilities.

    Returns
    -------
    float
        The log-likelihood of the sequence, -inf if every state path is impossible.

    Raises
    ------
    ModelError
        If ``log_b`` has the wrong shape or holds NaN or +inf.
    """
    log_b = _check(log_b, startprob, transmat)
    top = log_b.max(axis=1)
    if np.isneginf(top).any():
        return -np.inf
    forward_scaled, _ = _scaled_kernels(len(log_b))
    _, scale = forward_scaled(startprob, transmat, np.exp(log_b - top[:, None]))
    if np.all(scale > _MIN_SCALE):
        return float(np.sum(np.log(scale)) + np.sum(top))
    from avhead.hmm import _compiled

    with np.errstate(divide="ignore"):
        log_prob, *_ = _compiled.forward_backward_log(np.log(startprob), np.log(transmat), log_b)
    return float(log_prob)


def viterbi(
    log_b: np.ndarray, startprob: np.ndarray, transmat: np.ndarray
) -> tuple[float, np.ndarray]:
    """The most likely state path of one sequence: ``(log P(O, Q* | λ), Q*)`` (compiled).

    Parameters
    ----------
    log_b : ndarray, shape (n_frames, n_states)
        log b_j(o_t), the emission log-likelihood of each frame in each state.
    startprob : ndarray, shape (n_states,)
        Initial state probabilities.
    transmat : ndarray, shape (n_states, n_states)
        Transition probabilities.

    Returns
    -------
    log_prob : float
        log P(O, Q* | λ).
    path : ndarray of int, shape (n_frames,)
        The state of each frame.

    Raises
    ------
    ModelError
        If ``log_b`` has the wrong shape, holds NaN or +inf, or the sequence is impossible.
    """
    from avhead.hmm import _compiled

    log_b = _check(log_b, startprob, transmat)
    with np.errstate(divide="ignore"):
        log_prob, path = _compiled.viterbi_log(np.log(startprob), np.log(transmat), log_b)
    if not np.isfinite(log_prob):
        raise _impossible()
    return float(log_prob), path
