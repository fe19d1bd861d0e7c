"""numba-compiled recursions over time for one sequence (imported lazily by inference).

The scaled forward and backward passes of Rabiner (1989), their log-domain counterparts and
Viterbi; O(T·N²) each. Training does not need them (it runs the batched NumPy recursions of
:mod:`avhead.hmm.forward_backward` over all sequences at once); they make inference on one
long utterance (HMM inversion, decoding) fast. Compiled functions are cached on disk.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["forward_scaled", "backward_scaled", "forward_backward_log", "viterbi_log"]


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


forward_scaled = _forward_scaled
backward_scaled = _backward_scaled
forward_backward_log = _forward_backward_log
viterbi_log = _viterbi
