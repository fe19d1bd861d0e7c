"""The AV-HMM estimator: an ergodic GMM-HMM trained by Baum-Welch, shaped like hmmlearn's.

>>> model = AVHMM(n_states=28, n_mixtures=5, random_state=0).fit(X, lengths)  # doctest: +SKIP
>>> model.monitor_.history  # log-likelihood per iteration                     # doctest: +SKIP

EM runs in standardised coordinates (training frames centred and scaled per feature); the
learned attributes are in the units of the data.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from avhead._progress import progress
from avhead.errors import ConfigError, ModelError
from avhead.hmm.baum_welch import (
    e_step,
    floor_probabilities,
    frame_log_likelihood,
    m_step,
    score_sequences,
)
from avhead.hmm.emissions import Frame, GaussianEmissions
from avhead.hmm.forward_backward import forward_backward_many, viterbi
from avhead.hmm.init import kmeans_init
from avhead.hmm.monitor import ConvergenceMonitor
from avhead.hmm.params import COVARIANCE_TYPES, HMMParams

__all__ = ["AVHMM", "check_sequences"]

_log = logging.getLogger(__name__)
_LETTERS = "stmcw"


def check_sequences(X, lengths=None, *, n_features: int | None = None):
    """Validate ``(X, lengths)``; returns float64 ``X`` and an int array of lengths.

    Parameters
    ----------
    X : array_like, shape (n_frames, n_features)
        Concatenated sequences.
    lengths : array_like of int, shape (n_sequences,), optional
        Number of frames of each sequence; default one sequence of all frames.
    n_features : int, optional
        Required number of features (the model's); not checked when None.

    Returns
    -------
    X : ndarray of float64, shape (n_frames, n_features)
        The frames.
    lengths : ndarray of int64, shape (n_sequences,)
        The sequence lengths.

    Raises
    ------
    ConfigError
        If ``X`` is not a non-empty 2-D finite array with ``n_features`` columns, or
        ``lengths`` are not positive integers summing to ``n_frames``.
    """
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise ConfigError(f"expected X of shape (n_frames >= 1, n_features >= 1), got {X.shape}")
    if n_features is not None and X.shape[1] != n_features:
        raise ConfigError(f"expected X with {n_features} features (the model's), got {X.shape[1]}")
    if not np.all(np.isfinite(X)):
        bad = int(np.count_nonzero(~np.isfinite(X).all(axis=1)))
        raise ConfigError(f"X holds NaN or infinite values in {bad} frame(s)")
    if lengths is None:
        lengths = np.array([X.shape[0]])
    lengths = np.asarray(lengths)
    if lengths.ndim != 1 or lengths.size == 0 or not np.issubdtype(lengths.dtype, np.integer):
        raise ConfigError(f"lengths must be a 1-D sequence of integers, got {lengths!r}")
    if np.any(lengths < 1):
        raise ConfigError(f"every sequence needs at least 1 frame, got lengths {lengths.tolist()}")
    if int(lengths.sum()) != X.shape[0]:
        raise ConfigError(f"lengths sum to {int(lengths.sum())} but X has {X.shape[0]} frames")
    return X, lengths.astype(np.int64)


class AVHMM:
    """Ergodic HMM with Gaussian-mixture emissions (full or diagonal covariances).

    Parameters
    ----------
    n_states : int
        N, the number of hidden states.
    n_mixtures : int
        M, the number of Gaussians per state.
    covariance : {"full", "diag"}
    n_iter : int
        Maximum number of EM iterations.
    tol : float
        Stop when the relative log-likelihood change falls below ``tol``.
    covariance_floor : float
        Covariances are kept ⪰ ``covariance_floor`` × the data variance of each feature
        (eigenvalues in standardised coordinates); must be > 0.
    min_count : float
        Components whose expected number of frames falls below this are re-seeded.
    transition_floor : float
        Initial and transition probabilities are kept ≥ this (a constrained M-step, so EM
        stays monotone). Every state path stays possible, which keeps inference on unseen
        audio finite and fast; 0 gives plain Baum-Welch. Must be < 1 / n_states.
    params, init_params : str
        hmmlearn's letters: which parameters EM updates, and which :meth:`fit` initialises by
        k-means (the others must be set as attributes before ``fit``): ``s`` start
        probabilities, ``t`` transitions, ``m`` means, ``c`` covariances, ``w`` weights.
    random_state : int, numpy.random.Generator or None
    verbose : bool
        Show a progress bar with the log-likelihood per iteration.

    Attributes
    ----------
    startprob_, transmat_, weights_, means_, covars_ : ndarray
        The learned parameters (shapes as in :class:`avhead.hmm.HMMParams`).
    monitor_ : ConvergenceMonitor
    n_features_in_ : int
    """

    def __init__(
        self,
        n_states: int = 28,
        n_mixtures: int = 5,
        covariance: str = "full",
        *,
        n_iter: int = 30,
        tol: float = 1e-4,
        covariance_floor: float = 1e-3,
        min_count: float = 1.0,
        transition_floor: float = 1e-5,
        params: str = _LETTERS,
        init_params: str = _LETTERS,
        random_state=None,
        verbose: bool = False,
    ):
        self.n_states = n_states
        self.n_mixtures = n_mixtures
        self.covariance = covariance
        self.n_iter = n_iter
        self.tol = tol
        self.covariance_floor = covariance_floor
        self.min_count = min_count
        self.transition_floor = transition_floor
        self.params = params
        self.init_params = init_params
        self.random_state = random_state
        self.verbose = verbose

    # -- construction from / to parameter sets -------------------------------------------
    @classmethod
    def from_params(cls, params: HMMParams, **kwargs) -> AVHMM:
        """An estimator holding ``params`` as if it had been fitted."""
        model = cls(params.n_states, params.n_mixtures, params.covariance_type, **kwargs)
        model._set(params)
        return model

    @property
    def params_(self) -> HMMParams:
        """The learned parameters as an immutable :class:`HMMParams`."""
        self._check_fitted()
        return HMMParams(
            self.startprob_,
            self.transmat_,
            self.weights_,
            self.means_,
            self.covars_,
            covariance_type=self.covariance,
        )

    def _set(self, params: HMMParams) -> None:
        self.startprob_ = np.array(params.startprob)
        self.transmat_ = np.array(params.transmat)
        self.weights_ = np.array(params.weights)
        self.means_ = np.array(params.means)
        self.covars_ = np.array(params.covars)
        self.n_features_in_ = params.n_features

    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise ModelError("this AVHMM is not fitted yet: call fit() first")

    def _validate(self) -> None:
        for name in ("n_states", "n_mixtures", "n_iter"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if self.covariance not in COVARIANCE_TYPES:
            raise ConfigError(
                f"covariance must be one of {COVARIANCE_TYPES}, got {self.covariance!r}"
            )
        if not (self.covariance_floor > 0 and np.isfinite(self.covariance_floor)):
            raise ConfigError(
                f"covariance_floor must be a positive number, got {self.covariance_floor!r}"
            )
        if not 0 <= self.transition_floor < 1.0 / self.n_states:
            raise ConfigError(
                f"transition_floor must be in [0, 1/n_states) = [0, {1.0 / self.n_states:.3g}), "
                f"got {self.transition_floor!r}"
            )
        if not self.tol >= 0:
            raise ConfigError(f"tol must be >= 0, got {self.tol!r}")
        for name in ("params", "init_params"):
            bad = set(getattr(self, name)) - set(_LETTERS)
            if bad:
                raise ConfigError(f"{name} may hold only the letters {_LETTERS!r}, got {bad}")

    # -- training -------------------------------------------------------------------------
    def fit(self, X, lengths=None) -> AVHMM:
        """Estimate the parameters by Baum-Welch from one or many sequences.

        Parameters
        ----------
        X : array-like, shape (n_frames, n_features)
            The sequences, concatenated.
        lengths : array-like of int, shape (n_sequences,), optional
            Their lengths (default: one sequence).
        """
        self._validate()
        X, lengths = check_sequences(X, lengths)
        n_comp = self.n_states * self.n_mixtures
        if X.shape[0] < n_comp and self.init_params:
            raise ConfigError(
                f"cannot fit {self.n_states} states x {self.n_mixtures} mixtures = {n_comp} "
                f"Gaussians to {X.shape[0]} frames: need at least {n_comp} frames"
            )
        rng = np.random.default_rng(self.random_state)
        frame = Frame.of_data(X)
        Xs = frame.apply(X)
        params = self._initial(Xs, lengths, frame, rng)
        if self.transition_floor > 0:  # start inside the constraint set (monotone EM)
            params = HMMParams(
                floor_probabilities(params.startprob[None], self.transition_floor)[0],
                floor_probabilities(params.transmat, self.transition_floor),
                params.weights,
                params.means,
                params.covars,
                covariance_type=params.covariance_type,
            )
        monitor = ConvergenceMonitor(tol=self.tol, n_iter=self.n_iter, n_frames=X.shape[0])
        jacobian = X.shape[0] * frame.log_jacobian()
        bar = progress(total=self.n_iter, desc="EM", unit="iter") if self.verbose else None
        for it in range(self.n_iter):
            tic = time.perf_counter()
            stats = e_step(params, Xs, lengths)
            params, n_reseeded = m_step(
                stats,
                params,
                params=self.params,
                covariance_floor=self.covariance_floor,
                min_count=self.min_count,
                transition_floor=self.transition_floor,
            )
            monitor.report(stats.log_prob + jacobian, time.perf_counter() - tic)
            if n_reseeded:
                monitor.mark_reseeded()
            _log.info(
                "EM iteration %d: log-likelihood %.6f per frame (%.2f s)",
                it + 1,
                monitor.history[-1] / X.shape[0],
                monitor.times[-1],
            )
            if bar is not None:
                bar.set_postfix(loglik=f"{monitor.history[-1] / X.shape[0]:.4f}/frame")
                bar.update()
            if monitor.converged:
                break
        if bar is not None:
            bar.close()
        # back to data units: x = x' * scale + shift
        self._set(params.affine(-frame.shift / frame.scale, 1.0 / frame.scale))
        self.monitor_ = monitor
        return self

    def _initial(self, Xs, lengths, frame: Frame, rng) -> HMMParams:
        init = self.init_params
        fresh = None
        if init:
            fresh = kmeans_init(
                Xs,
                lengths,
                n_states=self.n_states,
                n_mixtures=self.n_mixtures,
                covariance_type=self.covariance,
                covariance_floor=self.covariance_floor,
                rng=rng,
            )
        if set(_LETTERS) <= set(init):
            return fresh
        names = {"s": "startprob", "t": "transmat", "m": "means", "c": "covars", "w": "weights"}
        given = {}
        for letter, name in names.items():
            if letter in init:
                given[name] = getattr(fresh, name)
                continue
            if not hasattr(self, name + "_"):
                raise ConfigError(
                    f"init_params={init!r} leaves {name}_ to the caller, but it is not set"
                )
            given[name] = getattr(self, name + "_")
        user = HMMParams(**given, covariance_type=self.covariance)
        if user.n_features != Xs.shape[1]:
            raise ConfigError(
                f"the given means_ have {user.n_features} features, X has {Xs.shape[1]}"
            )
        if not set("mc") & set(init):
            user = user.affine(frame.shift, frame.scale)
        elif {"m", "c"} & set(init) != {"m", "c"}:
            raise ConfigError("init_params must initialise means and covariances together")
        return user

    # -- inference ------------------------------------------------------------------------
    def _frame_log_b(self, X, lengths):
        self._check_fitted()
        X, lengths = check_sequences(X, lengths, n_features=self.n_features_in_)
        params = self.params_
        frame = Frame.of_params(params)
        work = params.affine(frame.shift, frame.scale)
        log_b = frame_log_likelihood(GaussianEmissions(work).log_likelihood(frame.apply(X)))
        return log_b + frame.log_jacobian(), work, lengths

    def score(self, X, lengths=None) -> float:
        """log P(X | λ), summed over the sequences."""
        self._check_fitted()
        X, lengths = check_sequences(X, lengths, n_features=self.n_features_in_)
        params = self.params_
        frame = Frame.of_params(params)
        work = params.affine(frame.shift, frame.scale)
        per_seq = score_sequences(work, frame.apply(X), lengths)
        return float(per_seq.sum() + X.shape[0] * frame.log_jacobian())

    def predict_proba(self, X, lengths=None) -> np.ndarray:
        """State posteriors P(q_t = j | X, λ), shape (n_frames, n_states)."""
        log_b, work, lengths = self._frame_log_b(X, lengths)
        post = forward_backward_many(log_b, lengths, work.startprob, work.transmat, need_xi=False)
        return post.gamma

    def decode(self, X, lengths=None) -> tuple[float, np.ndarray]:
        """Viterbi: ``(log P(X, Q* | λ), Q*)`` with Q* of shape (n_frames,)."""
        log_b, work, lengths = self._frame_log_b(X, lengths)
        total, paths, start = 0.0, [], 0
        for n in lengths:
            lp, path = viterbi(log_b[start : start + n], work.startprob, work.transmat)
            total += lp
            paths.append(path)
            start += n
        return total, np.concatenate(paths)

    def predict(self, X, lengths=None) -> np.ndarray:
        """The Viterbi state sequence, shape (n_frames,)."""
        return self.decode(X, lengths)[1]

    def sample(self, n_samples: int = 1, *, random_state=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw one sequence: ``(X (n_samples, n_features), states (n_samples,))``."""
        self._check_fitted()
        if not isinstance(n_samples, int | np.integer) or n_samples < 1:
            raise ConfigError(f"n_samples must be a positive integer, got {n_samples!r}")
        rng = np.random.default_rng(random_state)
        p = self.params_
        states = np.empty(n_samples, dtype=np.int64)
        states[0] = rng.choice(p.n_states, p=p.startprob)
        cum = np.cumsum(p.transmat, axis=1)
        u = rng.random(n_samples)
        for t in range(1, n_samples):
            states[t] = min(int(np.searchsorted(cum[states[t - 1]], u[t])), p.n_states - 1)
        cumw = np.cumsum(p.weights, axis=1)
        mix = np.minimum(
            (rng.random(n_samples)[:, None] > cumw[states]).sum(axis=1), p.n_mixtures - 1
        )
        z = rng.standard_normal((n_samples, p.n_features))
        if p.covariance_type == "full":
            chol = np.linalg.cholesky(p.covars)[states, mix]
            noise = np.einsum("tij,tj->ti", chol, z)
        else:
            noise = np.sqrt(p.covars[states, mix]) * z
        return p.means[states, mix] + noise, states
