"""Audio-to-visual conversion with a joint AV-HMM: HMM inversion (HMMI) and two baselines.

The model's frames are o_t = [o_at; o_vt] (audio features first, the last ``n_visual``
features visual). Three estimators of the visual sequence given the audio sequence O_a:

- :func:`invert_visual` — HMMI, eq. 3 of Terissi et al. (2011) (Choi et al. 2001 for
  diagonal covariances): EM over Õ_v maximising log P(O_a, Õ_v | λ). With the precisions
  partitioned as P = [[P_aa, P_av], [P_va, P_vv]], every iteration sets

      õ_vt = [Σ_jk γ_t(j,k) P_vv,jk]⁻¹ Σ_jk γ_t(j,k) [P_vv,jk μ_v,jk − P_va,jk (o_at − μ_a,jk)]

  where γ_t(j,k) comes from forward-backward with the current Õ_v. The audio Mahalanobis
  parts (o_a − μ_a)ᵀ P_aa (o_a − μ_a) and r = P_va (o_a − μ_a) are computed once (one GEMM
  each); an iteration then costs O(T·N·M·D_v²) plus the forward-backward.
- :func:`mmse_visual` — E[o_v | O_a] under the audio-marginal HMM (state and mixture
  posteriors from the audio alone, then the Gaussian conditional means);
- :func:`viterbi_visual` — the best state path on the audio, then the conditional mean of
  that state's mixture.

All work in the standardised coordinates of the model (see :class:`avhead.hmm.emissions.Frame`)
and return visual features in the units of the model.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from avhead.errors import ConfigError
from avhead.hmm.baum_welch import frame_log_likelihood
from avhead.hmm.emissions import Frame, GaussianEmissions, QuadraticForms
from avhead.hmm.forward_backward import forward_backward, viterbi
from avhead.hmm.params import HMMParams

__all__ = [
    "invert_visual",
    "mmse_visual",
    "viterbi_visual",
    "joint_log_likelihood",
    "INIT_METHODS",
]

_log = logging.getLogger(__name__)
INIT_METHODS = ("conditional", "random")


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


@dataclass
class _Audio:
    """Audio-side quantities of every component, fixed across HMMI iterations."""

    frame: Frame
    params: HMMParams  # in frame coordinates
    n_audio: int
    const: np.ndarray  # (K,) log c_k − ½(D log 2π + log|Σ_k|)
    q_a: np.ndarray  # (T, K) (o_a − μ_a)ᵀ P_aa (o_a − μ_a)
    r: np.ndarray  # (T, K, Dv) P_va (o_a − μ_a)
    p_vv: np.ndarray  # (K, Dv, Dv)
    p_vv_mu: np.ndarray  # (K, Dv)
    mu_v: np.ndarray  # (K, Dv)


def _precompute(o_a: np.ndarray, params: HMMParams, n_audio: int) -> _Audio:
    frame = Frame.of_params(params)
    work = params.affine(frame.shift, frame.scale)
    x_a = (o_a - frame.shift[:n_audio]) / frame.scale[:n_audio]
    em = GaussianEmissions(work)
    n, m, d = work.means.shape
    k, dv = n * m, d - n_audio
    mu = work.means.reshape(k, d)
    mu_a, mu_v = mu[:, :n_audio], mu[:, n_audio:]
    const = np.log(work.weights.reshape(-1)) + em.log_norm
    if work.covariance_type == "full":
        prec = em.precisions
        p_aa, p_va, p_vv = (
            prec[:, :n_audio, :n_audio],
            prec[:, n_audio:, :n_audio],
            prec[:, n_audio:, n_audio:],
        )
        q_a = QuadraticForms(np.ascontiguousarray(p_aa), mu_a)(x_a)
        p_va_flat = p_va.reshape(k * dv, n_audio)
        r = (x_a @ p_va_flat.T).reshape(-1, k, dv) - np.einsum("kva,ka->kv", p_va, mu_a)
    else:
        prec = em.precisions  # (K, D) inverse variances; P_va = 0
        q_a = QuadraticForms(prec[:, :n_audio], mu_a)(x_a)
        r = np.zeros((len(x_a), k, dv))
        p_vv = np.zeros((k, dv, dv))
        p_vv[:, np.arange(dv), np.arange(dv)] = prec[:, n_audio:]
    p_vv_mu = np.einsum("kij,kj->ki", p_vv, mu_v)
    return _Audio(frame, work, n_audio, const, q_a, r, p_vv, p_vv_mu, mu_v)


def _e_step(audio: _Audio, x_v: np.ndarray) -> tuple[float, np.ndarray]:
    """log P(O_a, Õ_v) (frame coordinates) and the component posteriors (T, K)."""
    d_v = x_v[:, None, :] - audio.mu_v[None]
    quad = audio.q_a + 2.0 * np.einsum("tki,tki->tk", d_v, audio.r)
    quad += np.einsum("tki,kij,tkj->tk", d_v, audio.p_vv, d_v, optimize=True)
    n, m = audio.params.n_states, audio.params.n_mixtures
    log_comp = (audio.const - 0.5 * quad).reshape(-1, n, m)
    log_b = frame_log_likelihood(log_comp)
    post = forward_backward(log_b, audio.params.startprob, audio.params.transmat, need_xi=False)
    with np.errstate(under="ignore"):
        gamma = post.gamma[:, :, None] * np.exp(log_comp - log_b[:, :, None])
    return post.log_prob, gamma.reshape(len(x_v), n * m)


def _m_step(audio: _Audio, gamma: np.ndarray) -> np.ndarray:
    """Eq. 3 for every frame: solve [Σ γ P_vv] õ = Σ γ (P_vv μ_v − r)."""
    dv = audio.p_vv.shape[1]
    lhs = (gamma @ audio.p_vv.reshape(-1, dv * dv)).reshape(-1, dv, dv)
    rhs = gamma @ audio.p_vv_mu - np.einsum("tk,tkv->tv", gamma, audio.r)
    return np.linalg.solve(lhs, rhs[..., None])[..., 0]


def invert_visual(
    o_a,
    params: HMMParams,
    *,
    n_visual: int,
    init: str | np.ndarray = "conditional",
    n_iter: int = 30,
    tol: float = 1e-6,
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
        Stop when the relative change of log P(O_a, Õ_v | λ) falls below ``tol``.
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
    if not isinstance(n_iter, int | np.integer) or n_iter < 1:
        raise ConfigError(f"n_iter must be a positive integer, got {n_iter!r}")
    audio = _precompute(o_a, params, n_audio)
    frame = audio.frame
    shift_v, scale_v = frame.shift[n_audio:], frame.scale[n_audio:]
    if isinstance(init, str):
        if init == "conditional":
            x_v = (mmse_visual(o_a, params, n_visual=n_visual) - shift_v) / scale_v
        elif init == "random":
            mean, cov = audio.params.marginal(slice(n_audio, None)).moments()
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
    jacobian = len(o_a) * frame.log_jacobian()
    history: list[float] = []
    for _ in range(n_iter):
        log_prob, gamma = _e_step(audio, x_v)
        history.append(log_prob + jacobian)
        x_v = _m_step(audio, gamma)
        if len(history) > 1 and history[-1] - history[-2] < tol * abs(history[-2]):
            break
    o_v = x_v * scale_v + shift_v
    return (o_v, history) if return_history else o_v


def _conditional_means(o_a: np.ndarray, params: HMMParams, n_audio: int):
    """Audio-marginal component log-likelihoods (T, N, M) and E[o_v | o_a, j, k] (T, N, M, Dv)."""
    frame = Frame.of_params(params)
    work = params.affine(frame.shift, frame.scale)
    x_a = (o_a - frame.shift[:n_audio]) / frame.scale[:n_audio]
    audio_only = work.marginal(slice(0, n_audio))
    log_comp = GaussianEmissions(audio_only).log_likelihood(x_a)
    n, m, d = work.means.shape
    k, dv = n * m, d - n_audio
    mu = work.means.reshape(k, d)
    cov = work.full_covars.reshape(k, d, d)
    # regression matrices Σ_aa⁻¹ Σ_av, (K, Da, Dv) (zero for diagonal covariances)
    if work.covariance_type == "full":
        reg = np.linalg.solve(cov[:, :n_audio, :n_audio], cov[:, :n_audio, n_audio:])
        cm = (x_a @ reg.transpose(1, 0, 2).reshape(n_audio, k * dv)).reshape(-1, k, dv)
        cm += mu[:, n_audio:] - np.einsum("ka,kav->kv", mu[:, :n_audio], reg)
    else:
        cm = np.broadcast_to(mu[:, n_audio:], (len(x_a), k, dv))
    cm = cm.reshape(-1, n, m, dv) * frame.scale[n_audio:] + frame.shift[n_audio:]
    return log_comp, cm, work


def mmse_visual(o_a, params: HMMParams, *, n_visual: int) -> np.ndarray:
    """E[o_v | O_a, λ] under the audio-marginal HMM, shape (n_frames, n_visual)."""
    o_a, n_audio = _check(o_a, params, n_visual)
    log_comp, cm, work = _conditional_means(o_a, params, n_audio)
    log_b = frame_log_likelihood(log_comp)
    post = forward_backward(log_b, work.startprob, work.transmat, need_xi=False)
    with np.errstate(under="ignore"):
        gamma = post.gamma[:, :, None] * np.exp(log_comp - log_b[:, :, None])
    return np.einsum("tjk,tjkv->tv", gamma, cm)


def viterbi_visual(o_a, params: HMMParams, *, n_visual: int) -> np.ndarray:
    """Conditional mean along the Viterbi state path of the audio, shape (n_frames, n_visual)."""
    o_a, n_audio = _check(o_a, params, n_visual)
    log_comp, cm, work = _conditional_means(o_a, params, n_audio)
    log_b = frame_log_likelihood(log_comp)
    _, path = viterbi(log_b, work.startprob, work.transmat)
    t = np.arange(len(o_a))
    with np.errstate(under="ignore"):
        mix = np.exp(log_comp[t, path] - log_b[t, path][:, None])  # P(k | state, o_a)
    return np.einsum("tk,tkv->tv", mix, cm[t, path])


def joint_log_likelihood(o_a, o_v, params: HMMParams) -> float:
    """log P(O_a, O_v | λ) of one utterance (the objective HMMI maximises)."""
    from avhead.hmm import AVHMM

    o_v = np.asarray(o_v, dtype=np.float64)
    o_a, _ = _check(o_a, params, o_v.shape[1] if o_v.ndim == 2 else 0)
    return AVHMM.from_params(params).score(np.hstack([o_a, o_v]))
