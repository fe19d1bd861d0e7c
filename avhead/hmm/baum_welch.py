"""One Baum-Welch iteration: E-step statistics over many sequences, M-step, regularisation.

All computations happen in standardised coordinates (see :class:`avhead.hmm.emissions.Frame`);
the covariance floor is therefore relative to the data variance of each feature.

Regularisation keeps EM monotone: the M-step maximises Baum's auxiliary function over
covariances constrained to Σ ⪰ f·I (f = ``covariance_floor``), whose solution is the sample
covariance with its eigenvalues clipped at f; the previous Σ satisfies the same constraint,
so the auxiliary function, hence the log-likelihood, cannot decrease. Re-seeding a starved
component (splitting the heaviest component of its state along its principal axis, as HTK's
mixture splitting does) is the one step that may lower it; the monitor records it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from avhead._threads import blas_single_thread
from avhead.errors import ConvergenceError
from avhead.hmm.emissions import GaussianEmissions, moment_statistics, unpack_symmetric
from avhead.hmm.forward_backward import forward_backward_many
from avhead.hmm.params import HMMParams

__all__ = [
    "Statistics",
    "frame_log_likelihood",
    "e_step",
    "score_sequences",
    "m_step",
    "floor_covariances",
]

_log = logging.getLogger(__name__)
_TINY = 1e-250  # probabilities below this are flushed to zero (no subnormals)
_SPLIT_OFFSET = 0.2  # standard deviations along the principal axis (HTK HHEd "MU")


@dataclass
class Statistics:
    """Sufficient statistics of one E-step, summed over sequences.

    Parameters
    ----------
    log_prob : float
        Total log P(O | λ) of the sequences.
    start : ndarray, shape (n_states,)
        Σ_seq γ_1(j), the expected initial-state counts.
    trans : ndarray, shape (n_states, n_states)
        Σ_seq Σ_t ξ_t(i, j), the expected transition counts.
    counts : ndarray, shape (n_states, n_mixtures)
        Σ_t γ_t(j, k), the expected frame count of each component.
    first : ndarray, shape (n_states, n_mixtures, n_features)
        Σ_t γ_t(j, k) x_t.
    second : ndarray, shape (n_states, n_mixtures, n_pairs)
        Σ_t γ_t(j, k) x_ti x_tj for the packed pairs of :func:`avhead.hmm.emissions.pair_indices`.
    n_sequences : int
        Number of sequences summed.
    """

    log_prob: float
    start: np.ndarray  # (N,) Σ_seq γ_1(j)
    trans: np.ndarray  # (N, N) Σ_seq Σ_t ξ_t(i, j)
    counts: np.ndarray  # (N, M) Σ_t γ_t(j, k)
    first: np.ndarray  # (N, M, D) Σ_t γ_t(j, k) x_t
    second: np.ndarray  # (N, M, P) Σ_t γ_t(j, k) x_ti x_tj for the packed pairs
    n_sequences: int


def frame_log_likelihood(log_comp: np.ndarray) -> np.ndarray:
    """log b_j(o_t) = logsumexp_k log c_jk N_jk(o_t): (T, N, M) -> (T, N).

    Parameters
    ----------
    log_comp : ndarray, shape (n_frames, n_states, n_mixtures)
        Weighted component log-likelihoods log c_jk + log N_jk(o_t).

    Returns
    -------
    ndarray, shape (n_frames, n_states)
        The state emission log-likelihoods.
    """
    return mixture_posteriors(log_comp)[0]


def mixture_posteriors(log_comp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(log b_j(o_t), P(m_t = k | q_t = j, o_t))`` from (T, N, M) component log-likelihoods.

    One exponential pass serves both: shapes (T, N) and (T, N, M). Responsibilities below
    1e-250 are set to zero: they carry no weight, and subnormal numbers would slow every
    product that follows (the M-step's moment GEMM) by an order of magnitude.
    """
    top = log_comp.max(axis=2)
    safe = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(under="ignore"):
        resp = np.exp(log_comp - safe[:, :, None])
    resp[resp < _TINY] = 0.0
    total = resp.sum(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        resp /= total[:, :, None]
        return safe + np.log(total), resp


def e_step(params: HMMParams, X: np.ndarray, lengths: np.ndarray) -> Statistics:
    """Forward-backward on every sequence and the posterior-weighted moments.

    Parameters
    ----------
    params : HMMParams
        Current parameters, in the coordinates of ``X``.
    X : ndarray, shape (n_frames, n_features)
        All sequences, concatenated.
    lengths : ndarray of int, shape (n_sequences,)
        Number of frames of each sequence.

    Returns
    -------
    Statistics
        The sufficient statistics summed over the sequences.
    """
    n, m, d = params.means.shape
    log_comp = GaussianEmissions(params).log_likelihood(X)
    log_b, resp = mixture_posteriors(log_comp)
    del log_comp
    post = forward_backward_many(log_b, lengths, params.startprob, params.transmat)
    resp *= post.gamma[:, :, None]  # now the component posteriors γ_t(j, k)
    resp[resp < _TINY] = 0.0
    counts, first, second = moment_statistics(
        X, resp.reshape(len(X), n * m), params.covariance_type
    )
    return Statistics(
        log_prob=float(np.sum(post.log_prob)),
        start=post.start,
        trans=post.xi_sum,
        counts=counts.reshape(n, m),
        first=first.reshape(n, m, d),
        second=second.reshape(n, m, -1),
        n_sequences=len(lengths),
    )


def score_sequences(params: HMMParams, X: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """log P(O_s | λ) of every sequence s.

    Parameters
    ----------
    params : HMMParams
        Parameters, in the coordinates of ``X``.
    X : ndarray, shape (n_frames, n_features)
        All sequences, concatenated.
    lengths : ndarray of int, shape (n_sequences,)
        Number of frames of each sequence.

    Returns
    -------
    ndarray, shape (n_sequences,)
        The log-likelihood of each sequence (forward pass only).
    """
    log_b = frame_log_likelihood(GaussianEmissions(params).log_likelihood(X))
    post = forward_backward_many(
        log_b, lengths, params.startprob, params.transmat, need_xi=False, backward=False
    )
    return post.log_prob


def floor_covariances(covars: np.ndarray, floor: float, covariance_type: str) -> np.ndarray:
    """Symmetrise and clip the eigenvalues (variances for ``"diag"``) at ``floor``.

    This is the maximiser of the Gaussian auxiliary function over covariances ⪰ floor·I.

    Parameters
    ----------
    covars : ndarray, shape (..., n_features, n_features) or (..., n_features)
        Full covariance matrices, or variances for ``"diag"``.
    floor : float
        Eigenvalue (variance) floor.
    covariance_type : {"full", "diag"}
        Form of ``covars``.

    Returns
    -------
    ndarray
        The floored covariances, same shape as ``covars``.

    Raises
    ------
    ConvergenceError
        If a full covariance matrix holds NaN or infinite values.
    """
    if covariance_type == "diag":
        return np.maximum(covars, floor)
    with blas_single_thread():
        return _floor_full(covars, floor)


def _floor_full(covars: np.ndarray, floor: float) -> np.ndarray:
    covars = 0.5 * (covars + np.swapaxes(covars, -1, -2))
    flat = covars.reshape(-1, *covars.shape[-2:])
    eye = np.eye(flat.shape[-1])
    try:
        np.linalg.cholesky(flat - floor * eye)
        return covars  # every matrix already satisfies Σ ⪰ floor·I
    except np.linalg.LinAlgError:
        pass
    if not np.all(np.isfinite(flat)):
        raise ConvergenceError("a covariance matrix became NaN or infinite during training")
    vals, vecs = np.linalg.eigh(flat)
    low = vals.min(axis=1) < floor
    clipped = np.maximum(vals[low], floor)
    out = flat.copy()
    out[low] = np.matmul(vecs[low] * clipped[:, None, :], np.swapaxes(vecs[low], 1, 2))
    out[low] = 0.5 * (out[low] + np.swapaxes(out[low], 1, 2))
    return out.reshape(covars.shape)


def floor_probabilities(counts: np.ndarray, floor: float) -> np.ndarray:
    """Rows p maximising Σ_j c_j log p_j subject to p_j ≥ floor and Σ_j p_j = 1.

    The KKT solution is p_j = max(c_j / λ, floor), with λ such that the row sums to 1: the
    entries below the floor are clamped to it and the others share the rest in proportion
    to their counts. ``floor = 0`` gives the plain normalisation c / Σ c.

    Parameters
    ----------
    counts : ndarray, shape (n_rows, n), non-negative with positive row sums
    floor : float
        In [0, 1/n).
    """
    counts = np.asarray(counts, dtype=np.float64)
    if floor <= 0:
        return counts / counts.sum(axis=1, keepdims=True)
    clamped = np.zeros(counts.shape, dtype=bool)
    for _ in range(counts.shape[1]):
        free_mass = 1.0 - floor * clamped.sum(axis=1, keepdims=True)
        total = np.where(clamped, 0.0, counts).sum(axis=1, keepdims=True)
        p = np.where(clamped, floor, counts * free_mass / np.where(total > 0, total, 1.0))
        newly = ~clamped & (p < floor)
        if not newly.any():
            return p
        clamped |= newly
    return p


def _covariances(stats: Statistics, means: np.ndarray, covariance_type: str) -> np.ndarray:
    """E[(x − μ)(x − μ)ᵀ] per component for the given means (new or kept)."""
    n, m, d = means.shape
    counts = np.maximum(stats.counts, 1e-300)[..., None]
    sample_mean = stats.first / counts
    if covariance_type == "diag":
        ex2 = stats.second / counts
        return ex2 - 2.0 * sample_mean * means + means**2
    ex2 = unpack_symmetric(stats.second.reshape(n * m, -1) / counts.reshape(n * m, 1), d)
    sm = sample_mean.reshape(n * m, d)
    mu = means.reshape(n * m, d)
    cov = ex2 - np.einsum("ki,kj->kij", sm, mu) - np.einsum("ki,kj->kij", mu, sm)
    cov += np.einsum("ki,kj->kij", mu, mu)
    return cov.reshape(n, m, d, d)


def m_step(
    stats: Statistics,
    old: HMMParams,
    *,
    params: str = "stmcw",
    covariance_floor: float,
    min_count: float,
    transition_floor: float = 0.0,
) -> tuple[HMMParams, int]:
    """Re-estimate the parameters named in ``params`` (hmmlearn's letters: s, t, m, c, w).

    Initial and transition probabilities are kept ≥ ``transition_floor`` (the exact
    constrained maximiser, :func:`floor_probabilities`).

    Components with fewer than ``min_count`` expected frames keep their parameters and, when
    means, covariances and weights are all re-estimated, are re-seeded.

    Parameters
    ----------
    stats : Statistics
        E-step statistics computed with ``old``.
    old : HMMParams
        Current parameters; those not re-estimated are kept.
    params : str
        Letters of the parameters to re-estimate: s(tart), t(ransitions), m(eans),
        c(ovariances), w(eights); default all.
    covariance_floor : float
        Eigenvalue (variance) floor of the re-estimated covariances.
    min_count : float
        Minimum expected frame count of a component for it to be re-estimated.
    transition_floor : float
        Lower bound of the initial and transition probabilities, in [0, 1/n_states); default 0.

    Returns
    -------
    new : HMMParams
        The re-estimated parameters.
    n_reseeded : int
        Number of re-seeded components.

    Raises
    ------
    ConvergenceError
        If a covariance matrix became NaN or infinite.
    """
    cov_type = old.covariance_type
    startprob, transmat = old.startprob, old.transmat
    weights, means, covars = old.weights, old.means, old.covars
    if "s" in params:
        startprob = floor_probabilities(stats.start[None], transition_floor)[0]
    if "t" in params:
        seen = stats.trans.sum(axis=1) > 0
        transmat = np.array(transmat)
        transmat[seen] = floor_probabilities(stats.trans[seen], transition_floor)
    state_counts = stats.counts.sum(axis=1, keepdims=True)
    if "w" in params:
        weights = np.where(
            state_counts > 0, stats.counts / np.where(state_counts > 0, state_counts, 1.0), weights
        )
    ok = stats.counts >= min_count
    if "m" in params:
        means = np.array(means)
        means[ok] = stats.first[ok] / stats.counts[ok][:, None]
    if "c" in params:
        covars = np.array(covars)
        if ok.any():
            covars[ok] = floor_covariances(
                _covariances(stats, means, cov_type)[ok], covariance_floor, cov_type
            )
    n_reseeded = 0
    if {"m", "c", "w"} <= set(params) and not ok.all():
        weights, means, covars, n_reseeded = _reseed(
            ok, stats.counts.copy(), np.array(weights), means, covars, cov_type
        )
    return (
        HMMParams(startprob, transmat, weights, means, covars, covariance_type=cov_type),
        n_reseeded,
    )


def _reseed(ok, counts, weights, means, covars, cov_type):
    """Split the heaviest component of each state into every starved one of that state."""
    n_reseeded = 0
    for j, k in zip(*np.nonzero(~ok), strict=True):
        live = np.nonzero(ok[j])[0]
        if live.size == 0:
            continue  # the whole state lost its data: nothing to split
        big = live[np.argmax(counts[j, live])]
        if cov_type == "full":
            vals, vecs = np.linalg.eigh(covars[j, big])
            offset = _SPLIT_OFFSET * np.sqrt(vals[-1]) * vecs[:, -1]
        else:
            offset = _SPLIT_OFFSET * np.sqrt(covars[j, big])
        centre = means[j, big].copy()
        means[j, big] = centre - offset
        means[j, k] = centre + offset
        covars[j, k] = covars[j, big]
        share = 0.5 * (weights[j, big] + weights[j, k])
        weights[j, big] = weights[j, k] = share
        counts[j, big] = counts[j, k] = 0.5 * counts[j, big]
        n_reseeded += 1
    if n_reseeded:
        weights /= weights.sum(axis=1, keepdims=True)
        _log.info("re-seeded %d starved mixture component(s)", n_reseeded)
    return weights, means, covars, n_reseeded
