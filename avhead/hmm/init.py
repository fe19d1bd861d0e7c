"""k-means initialisation of a GMM-HMM (scikit-learn's KMeans).

Frames, averaged over a short window (±1 frame), are clustered into one cluster per state: a
state lasts several frames while its mixtures alternate, so the local average finds states
rather than isolated Gaussians. Each state's (raw) frames are clustered again into its
mixtures. Covariances are the within-component sample covariances shrunk towards the
global covariance (weight D + 1 frames) and floored; weights, initial and transition
probabilities come from the cluster counts and the label sequence, with one pseudo-count so
that the initial model is ergodic.
"""

from __future__ import annotations

import warnings

import numpy as np

from avhead.hmm.baum_welch import floor_covariances
from avhead.hmm.params import HMMParams

__all__ = ["kmeans_init"]


def _kmeans(X: np.ndarray, k: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Labels and centres of k clusters; tolerates fewer distinct points than clusters."""
    from sklearn.cluster import KMeans
    from sklearn.exceptions import ConvergenceWarning

    if k == 1 or len(X) <= k:
        labels = np.arange(len(X)) % k
        centres = np.array(
            [X[labels == c].mean(axis=0) if np.any(labels == c) else X[0] for c in range(k)]
        )
        return labels, centres
    seed = int(rng.integers(2**31 - 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # duplicated frames
        km = KMeans(n_clusters=k, n_init=3, random_state=seed).fit(X)
    return km.labels_, km.cluster_centers_


SMOOTH = 2


def _smooth(X: np.ndarray, lengths: np.ndarray, half: int) -> np.ndarray:
    """Moving average over ±half frames within each sequence (edges: shorter windows)."""
    if half == 0:
        return X
    out = np.empty_like(X)
    start = 0
    for n in lengths:
        seq = X[start : start + n]
        csum = np.vstack([np.zeros((1, X.shape[1])), np.cumsum(seq, axis=0)])
        lo = np.maximum(np.arange(n) - half, 0)
        hi = np.minimum(np.arange(n) + half + 1, n)
        out[start : start + n] = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
        start += n
    return out


def kmeans_init(
    X: np.ndarray,
    lengths: np.ndarray,
    *,
    n_states: int,
    n_mixtures: int,
    covariance_type: str,
    covariance_floor: float,
    rng: np.random.Generator,
    smoothing: int = 1,
) -> HMMParams:
    """Initial parameters from (standardised) training frames.

    Parameters
    ----------
    X : ndarray, shape (n_frames, n_features)
        Concatenated sequences, in the coordinates EM works in.
    lengths : ndarray of int, shape (n_sequences,)
    n_states, n_mixtures : int
    covariance_type : {"full", "diag"}
    covariance_floor : float
        Eigenvalue (variance) floor of every covariance.
    rng : numpy.random.Generator
    smoothing : int
        States are clustered on frames averaged over ±``smoothing`` neighbours: a state's
        mixtures alternate frame by frame, their local average identifies the state.

    Returns
    -------
    HMMParams
        The initial parameters, in the coordinates of ``X``.
    """
    t, d = X.shape
    state_labels, _ = _kmeans(_smooth(X, lengths, smoothing), n_states, rng)
    glob = np.cov(X, rowvar=False, bias=True).reshape(d, d)
    if covariance_type == "diag":
        glob = np.diag(np.diag(glob))
    prior = d + 1.0
    means = np.empty((n_states, n_mixtures, d))
    covars = np.empty((n_states, n_mixtures, d, d))
    counts = np.zeros((n_states, n_mixtures))
    for j in range(n_states):
        Xj = X[state_labels == j]
        if len(Xj) == 0:  # k-means found fewer distinct clusters: borrow random frames
            Xj = X[rng.choice(t, size=min(t, n_mixtures), replace=False)]
        mix_labels, centres = _kmeans(Xj, n_mixtures, rng)
        for k in range(n_mixtures):
            pts = Xj[mix_labels == k]
            counts[j, k] = len(pts)
            if len(pts):
                mu = pts.mean(axis=0)
                scatter = (pts - mu).T @ (pts - mu)
            else:
                mu = centres[k] + np.sqrt(covariance_floor) * rng.standard_normal(d)
                scatter = np.zeros((d, d))
            if covariance_type == "diag":
                scatter = np.diag(np.diag(scatter))
            means[j, k] = mu
            covars[j, k] = (scatter + prior * glob) / (len(pts) + prior)
    covars = floor_covariances(covars, covariance_floor, "full")
    if covariance_type == "diag":
        covars = np.diagonal(covars, axis1=2, axis2=3).copy()
    weights = (counts + 1.0) / (counts + 1.0).sum(axis=1, keepdims=True)
    start = np.ones(n_states)
    trans = np.ones((n_states, n_states))
    ends = np.cumsum(lengths)
    for end, n in zip(ends, lengths, strict=True):
        seq = state_labels[end - n : end]
        start[seq[0]] += 1.0
        np.add.at(trans, (seq[:-1], seq[1:]), 1.0)
    return HMMParams(
        startprob=start / start.sum(),
        transmat=trans / trans.sum(axis=1, keepdims=True),
        weights=weights,
        means=means,
        covars=covars,
        covariance_type=covariance_type,
    )
