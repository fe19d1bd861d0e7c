"""Audio-to-visual conversion with a joint AV-HMM: HMM inversion (HMMI) and two baselines.

The model's frames are o_t = [o_at; o_vt] (audio features first, the last ``n_visual``
features visual). Three estimators of the visual sequence given the audio sequence O_a:

- :func:`invert_visual` — HMMI, eq. 3 of Terissi et al. (2011) (Choi et al. 2001 for
  diagonal covariances): EM over Õ_v maximising log P(O_a, Õ_v | λ). With the precisions
  partitioned as P = [[P_aa, P_av], [P_va, P_vv]], every iteration sets

      õ_vt = [Σ_jk γ_t(j,k) P_vv,jk]⁻¹ Σ_jk γ_t(j,k) [P_vv,jk μ_v,jk − P_va,jk (o_at − μ_a,jk)]

  where γ_t(j,k) comes from forward-backward with the current Õ_v. Everything that depends
  on the audio alone is computed once per utterance, through the factorisation
  N(o; μ, Σ) = N(o_a; μ_a, Σ_aa) · N(o_v; m(o_a), S) with m(o_a) = μ_v + B (o_a − μ_a),
  B = Σ_va Σ_aa⁻¹, S = Σ_vv − B Σ_av = P_vv⁻¹ (so −P_va (o_a − μ_a) = P_vv B (o_a − μ_a)):
  the audio Mahalanobis parts in one GEMM (see :mod:`avhead.hmm.emissions`) and the
  regressions m(o_a) in another; an iteration then costs O(T·N·M·D_v²) plus a compiled
  forward-backward pass.
- :func:`mmse_visual` — E[o_v | O_a] under the audio-marginal HMM (state and mixture
  posteriors from the audio alone, then the Gaussian conditional means);
- :func:`viterbi_visual` — the best state path on the audio, then the conditional mean of
  that state's mixture.

All work in the standardised coordinates of the model (see :class:`avhead.hmm.emissions.Frame`)
and return visual features in the units of the model.
"""

from __future__ import annotations

import logging
import weakref
from dataclasses import dataclass

import numpy as np

from avhead._threads import blas_single_thread, single_threaded
from avhead.conversion import INIT_METHODS
from avhead.errors import ConfigError
from avhead.hmm.baum_welch import mixture_posteriors
from avhead.hmm.emissions import LOG_2PI, Frame, GaussianEmissions, QuadraticForms
from avhead.hmm.forward_backward import forward_backward, viterbi
from avhead.hmm.params import HMMParams
from avhead.validation import check_int

__all__ = [
    "invert_visual",
    "mmse_visual",
    "viterbi_visual",
    "joint_log_likelihood",
    "smooth_trajectory",
    "INIT_METHODS",
]

_log = logging.getLogger(__name__)


def _check(o_a, params: HMMParams, n_visual) -> tuple[np.ndarray, int]:
    if not isinstance(n_visual, int | np.integer) or not 1 <= n_visual < params.n_features:
        raise ConfigError(
            f"n_visual must be an integer in [1, {params.n_features - 1}] for a model of "
            f"{params.n_features} features, got {n_visual!r}"
        )
    n_audio = params.n_features - int(n_visual)
    o_a = np.asarray(o_a, dtype=np.float64)
    if o_a.ndim != 2 or o_a.shape[0] == 0 or o_a.shape[1] != n_audio:
        raise ConfigError(
            f"expected audio features of shape (n_frames >= 1, {n_audio}) for this model "
            f"({params.n_features} features, {n_visual} visual), got {o_a.shape}"
        )
    if not np.all(np.isfinite(o_a)):
        raise ConfigError("audio features hold NaN or infinite values")
    return o_a, n_audio


@dataclass(eq=False)
class _Prepared:
    """Per-model quantities (computed once per parameter set and audio/visual split).

    Every component factorises as N(o; μ, Σ) = N(o_a; μ_a, Σ_aa) · N(o_v; m(o_a), S) with the
    regression m(o_a) = μ_v + B (o_a − μ_a), B = Σ_va Σ_aa⁻¹, and S = Σ_vv − B Σ_av the
    conditional covariance; then P_vv = S⁻¹ and P_va = −S⁻¹ B, so eq. 3's
    P_vv μ_v − P_va (o_a − μ_a) is P_vv m(o_a).
    """

    frame: Frame
    params: HMMParams  # in frame coordinates
    n_audio: int
    audio: GaussianEmissions  # the audio-marginal mixture components (log c_jk included)
    regression: np.ndarray  # (Da, K·Dv): B_kᵀ side by side
    offset: np.ndarray  # (K, Dv): μ_v − B μ_a
    p_vv: np.ndarray  # (K, Dv, Dv) = S⁻¹
    visual_forms: QuadraticForms  # x_vᵀ P_vv x_v (second-order part only)
    log_norm_v: np.ndarray  # (K,) −½ (Dv log 2π + log |S|)


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _prepare(params: HMMParams, n_audio: int) -> _Prepared:
    per_params = _CACHE.setdefault(params, {})
    if n_audio not in per_params:
        with blas_single_thread():
            per_params[n_audio] = _build(params, n_audio)
    return per_params[n_audio]


def _build(params: HMMParams, n_audio: int) -> _Prepared:
    frame = Frame.of_params(params)
    work = params.affine(frame.shift, frame.scale)
    n, m, d = work.means.shape
    k, dv = n * m, d - n_audio
    mu = work.means.reshape(k, d)
    cov = work.full_covars.reshape(k, d, d)
    if work.covariance_type == "full":
        s_aa, s_av, s_vv = (
            cov[:, :n_audio, :n_audio],
            cov[:, :n_audio, n_audio:],
            cov[:, n_audio:, n_audio:],
        )
        coef = np.linalg.solve(s_aa, s_av)  # Σ_aa⁻¹ Σ_av = Bᵀ, (K, Da, Dv)
        cond = s_vv - np.matmul(np.swapaxes(s_av, 1, 2), coef)
        cond = 0.5 * (cond + np.swapaxes(cond, 1, 2))
    else:
        coef = np.zeros((k, n_audio, dv))
        cond = cov[:, n_audio:, n_audio:]
    chol = np.linalg.cholesky(cond)
    inv_chol = np.linalg.inv(chol)
    p_vv = np.matmul(np.swapaxes(inv_chol, 1, 2), inv_chol)
    p_vv = 0.5 * (p_vv + np.swapaxes(p_vv, 1, 2))
    offset = mu[:, n_audio:] - np.einsum("kad,ka->kd", coef, mu[:, :n_audio])
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    return _Prepared(
        frame=frame,
        params=work,
        n_audio=n_audio,
        audio=GaussianEmissions(work.marginal(slice(0, n_audio))),
        regression=np.ascontiguousarray(coef.transpose(1, 0, 2).reshape(n_audio, k * dv)),
        offset=offset,
        p_vv=p_vv,
        visual_forms=QuadraticForms(p_vv, np.zeros((k, dv)), factor=-0.5),
        log_norm_v=-0.5 * (dv * LOG_2PI + logdet),
    )


@dataclass(eq=False)
class _AudioTerms:
    """Per-utterance quantities that do not change across HMMI iterations."""

    log_audio: np.ndarray  # (T, N, M) log c_jk + log N(o_a; μ_a, Σ_aa)
    cond_mean: np.ndarray  # (T, K, Dv) m_jk(o_at), frame coordinates
    p_mean: np.ndarray  # (T, K, Dv) P_vv m
    const: np.ndarray  # (T, K) log_audio + log_norm_v − ½ mᵀ P_vv m


def _audio_terms(prep: _Prepared, o_a: np.ndarray) -> _AudioTerms:
    x_a = (o_a - prep.frame.shift[: prep.n_audio]) / prep.frame.scale[: prep.n_audio]
    log_audio = prep.audio.log_likelihood(x_a)
    k, dv = prep.offset.shape
    cond = (x_a @ prep.regression).reshape(len(x_a), k, dv) + prep.offset
    p_mean = np.einsum("kij,tkj->tki", prep.p_vv, cond, optimize=True)
    quad = np.einsum("tki,tki->tk", cond, p_mean)
    const = log_audio.reshape(len(x_a), k) + prep.log_norm_v - 0.5 * quad
    return _AudioTerms(log_audio, cond, p_mean, const)


def _e_step(prep: _Prepared, terms: _AudioTerms, x_v: np.ndarray) -> tuple[float, np.ndarray]:
    """log P(O_a, Õ_v) (frame coordinates) and the component posteriors γ, shape (T, K)."""
    n, m = prep.params.n_states, prep.params.n_mixtures
    log_comp = terms.const + np.matmul(terms.p_mean, x_v[:, :, None])[:, :, 0]
    log_comp += prep.visual_forms(x_v)
    log_b, resp = mixture_posteriors(log_comp.reshape(-1, n, m))
    post = forward_backward(log_b, prep.params.startprob, prep.params.transmat, need_xi=False)
    resp *= post.gamma[:, :, None]
    return post.log_prob, resp.reshape(len(x_v), n * m)


def _m_step(prep: _Prepared, terms: _AudioTerms, gamma: np.ndarray) -> np.ndarray:
    """Eq. 3 for every frame: solve [Σ γ P_vv] õ = Σ γ P_vv m."""
    dv = prep.p_vv.shape[1]
    lhs = (gamma @ prep.p_vv.reshape(-1, dv * dv)).reshape(-1, dv, dv)
    rhs = _weighted(gamma, terms.p_mean)
    return np.linalg.solve(lhs, rhs[..., None])[..., 0]


def _audio_posteriors(prep: _Prepared, terms: _AudioTerms) -> np.ndarray:
    """P(q_t = j, m_t = k | O_a) under the audio-marginal HMM, shape (T, K)."""
    log_b, resp = mixture_posteriors(terms.log_audio)
    post = forward_backward(log_b, prep.params.startprob, prep.params.transmat, need_xi=False)
    resp *= post.gamma[:, :, None]
    return resp.reshape(len(log_b), -1)


def _weighted(weights: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Σ_k w_tk v_tk for every t: (T, K) and (T, K, Dv) -> (T, Dv) (batched matmul)."""
    return np.matmul(weights[:, None, :], vectors)[:, 0, :]


def _to_units(prep: _Prepared, x_v: np.ndarray) -> np.ndarray:
    n_audio = prep.n_audio
    return x_v * prep.frame.scale[n_audio:] + prep.frame.shift[n_audio:]


@single_threaded
def invert_visual(
    o_a,
    params: HMMParams,
    *,
    n_visual: int,
    init: str | np.ndarray = "conditional",
    n_iter: int = 30,
    tol: float = 1e-3,
    random_state=None,
    return_history: bool = False,
):
    """Estimate the visual sequence from audio by HMM inversion (eq. 3).

    Parameters
    ----------
    o_a : ndarray, shape (n_frames, n_audio)
        Audio features of one utterance, in the model's units.
    params : HMMParams
        The joint AV-HMM over ``n_audio + n_visual`` features (audio first).
    n_visual : int
        Number of visual features (the last ones of the model).
    init : {"conditional", "random"} or ndarray, shape (n_frames, n_visual)
        Starting sequence: ``"conditional"`` the audio-only conditional mean
        (:func:`mmse_visual`), ``"random"`` draws from the model's overall visual
        distribution (the paper's choice), or an explicit array.
    n_iter : int
        Maximum number of EM iterations.
    tol : float
        Stop when no visual parameter changes by more than ``tol`` (in units of the model's
        standard deviation of that parameter) in an iteration: Õ_v stopped changing.
    random_state : int, numpy.random.Generator or None
        For ``init="random"``.
    return_history : bool
        Also return log P(O_a, Õ_v | λ) at every iteration (non-decreasing).

    Returns
    -------
    o_v : ndarray, shape (n_frames, n_visual)
    history : list of float
        Only with ``return_history=True``.
    """
    o_a, n_audio = _check(o_a, params, n_visual)
    check_int("n_iter", n_iter, minimum=1)
    prep = _prepare(params, n_audio)
    terms = _audio_terms(prep, o_a)
    shift_v, scale_v = prep.frame.shift[n_audio:], prep.frame.scale[n_audio:]
    if isinstance(init, str):
        if init == "conditional":
            x_v = _weighted(_audio_posteriors(prep, terms), terms.cond_mean)
        elif init == "random":
            mean, cov = prep.params.marginal(slice(n_audio, None)).moments()
            rng = np.random.default_rng(random_state)
            x_v = rng.multivariate_normal(mean, cov, size=len(o_a))
        else:
            raise ConfigError(f"init must be one of {INIT_METHODS} or an array, got {init!r}")
    else:
        start = np.asarray(init, dtype=np.float64)
        if start.shape != (len(o_a), n_visual) or not np.all(np.isfinite(start)):
            raise ConfigError(
                f"an explicit init must be a finite array of shape {(len(o_a), n_visual)}, "
                f"got {start.shape}"
            )
        x_v = (start - shift_v) / scale_v
    jacobian = len(o_a) * prep.frame.log_jacobian()
    history: list[float] = []
    for _ in range(n_iter):
        log_prob, gamma = _e_step(prep, terms, x_v)
        history.append(log_prob + jacobian)
        new = _m_step(prep, terms, gamma)
        change = float(np.max(np.abs(new - x_v)))
        x_v = new
        if change < tol:
            break
    o_v = _to_units(prep, x_v)
    return (o_v, history) if return_history else o_v


@single_threaded
def mmse_visual(o_a, params: HMMParams, *, n_visual: int) -> np.ndarray:
    """E[o_v | O_a, λ] under the audio-marginal HMM, shape (n_frames, n_visual).

    Parameters
    ----------
    o_a : ndarray, shape (n_frames, n_audio)
        Audio features of one utterance, in the model's units.
    params : HMMParams
        The joint AV-HMM over ``n_audio + n_visual`` features (audio first).
    n_visual : int
        Number of visual features (the last ones of the model).

    Returns
    -------
    ndarray, shape (n_frames, n_visual)
        The estimated visual features, in the model's units.

    Raises
    ------
    ConfigError
        If ``n_visual`` is not in [1, n_features - 1] or ``o_a`` is not a finite array of
        shape (n_frames >= 1, n_audio).
    """
    o_a, n_audio = _check(o_a, params, n_visual)
    prep = _prepare(params, n_audio)
    terms = _audio_terms(prep, o_a)
    gamma = _audio_posteriors(prep, terms)
    return _to_units(prep, _weighted(gamma, terms.cond_mean))


@single_threaded
def viterbi_visual(o_a, params: HMMParams, *, n_visual: int) -> np.ndarray:
    """Conditional mean along the Viterbi state path of the audio, shape (n_frames, n_visual).

    Parameters
    ----------
    o_a : ndarray, shape (n_frames, n_audio)
        Audio features of one utterance, in the model's units.
    params : HMMParams
        The joint AV-HMM over ``n_audio + n_visual`` features (audio first).
    n_visual : int
        Number of visual features (the last ones of the model).

    Returns
    -------
    ndarray, shape (n_frames, n_visual)
        The estimated visual features, in the model's units.

    Raises
    ------
    ConfigError
        If ``n_visual`` is not in [1, n_features - 1] or ``o_a`` is not a finite array of
        shape (n_frames >= 1, n_audio).
    """
    o_a, n_audio = _check(o_a, params, n_visual)
    prep = _prepare(params, n_audio)
    terms = _audio_terms(prep, o_a)
    log_b, resp = mixture_posteriors(terms.log_audio)
    _, path = viterbi(log_b, prep.params.startprob, prep.params.transmat)
    t = np.arange(len(o_a))
    mix = resp[t, path]  # P(k | state, o_a)
    n, m = prep.params.n_states, prep.params.n_mixtures
    cond = terms.cond_mean.reshape(len(o_a), n, m, -1)[t, path]
    return _to_units(prep, _weighted(mix, cond))


def joint_log_likelihood(o_a, o_v, params: HMMParams) -> float:
    """log P(O_a, O_v | λ) of one utterance (the objective HMMI maximises).

    Parameters
    ----------
    o_a : ndarray, shape (n_frames, n_audio)
        Audio features, in the model's units.
    o_v : ndarray, shape (n_frames, n_visual)
        Visual features, in the model's units.
    params : HMMParams
        The joint AV-HMM (audio features first).

    Returns
    -------
    float
        The joint log-likelihood.

    Raises
    ------
    ConfigError
        If the shapes do not match the model or ``o_a`` is not finite.
    """
    from avhead.hmm import AVHMM

    o_v = np.asarray(o_v, dtype=np.float64)
    o_a, _ = _check(o_a, params, o_v.shape[1] if o_v.ndim == 2 else 0)
    return AVHMM.from_params(params).score(np.hstack([o_a, o_v]))


def smooth_trajectory(o_v, *, sigma: float) -> np.ndarray:
    """Smooth estimated visual trajectories along time with a Gaussian of ``sigma`` frames.

    A post-processing step, not part of the paper's method: the estimators decide every
    frame from the state posteriors, and when those switch abruptly the trajectory jumps.
    Edges repeat the first and last frame (``scipy.ndimage.gaussian_filter1d``, truncated at
    4 σ). ``sigma = 0`` returns a copy.

    Parameters
    ----------
    o_v : ndarray, shape (n_frames, n_visual)
    sigma : float
        Standard deviation of the Gaussian, in frames (>= 0).

    Returns
    -------
    ndarray, shape (n_frames, n_visual)
    """
    if isinstance(sigma, bool) or not isinstance(sigma, int | float | np.number):
        raise ConfigError(f"smoothing must be a number of frames >= 0, got {sigma!r}")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ConfigError(f"smoothing must be a number of frames >= 0, got {sigma!r}")
    o_v = np.asarray(o_v, dtype=np.float64)
    if o_v.ndim != 2 or o_v.shape[0] == 0:
        raise ConfigError(
            f"expected visual trajectories of shape (n_frames >= 1, n_visual), got {o_v.shape}"
        )
    if sigma == 0:
        return o_v.copy()
    from scipy.ndimage import gaussian_filter1d  # only when smoothing: 0.2 s to import

    return gaussian_filter1d(o_v, float(sigma), axis=0, mode="nearest")
