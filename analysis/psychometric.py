"""Psychometric functions in SNR: maximum-likelihood fits with bootstrap intervals, thresholds.

The function is

    ψ(x) = γ + (1 − γ − λ) F(x),   F(x) = 1 / (1 + exp(−(x − α) / β))

with x the SNR in dB, the guess rate γ fixed at 1 / K (K response labels), the lapse rate λ
free within [0, ``lapse_max``] (0.1) or fixed, α the midpoint of F and β > 0 its spread (dB).
Reported per fit:

* ``threshold`` — the SNR where ψ equals the target proportion correct (the adaptive protocol's
  target, default 0.7071), and ``threshold_50`` — where ψ is 50 % of the way from chance to
  perfect, ψ = γ + (1 − γ) / 2 (the "50 % above chance" speech reception threshold);
* ``slope`` — dψ/dx at α, in proportion correct per dB, (1 − γ − λ) / (4β); ``lapse`` λ;
* 95 % intervals of each from a parametric bootstrap (``n_boot`` data sets drawn from the fitted
  function at the presented SNRs and refitted; percentile intervals);
* goodness of fit: the deviance and its bootstrap p-value (Wichmann & Hill 2001, the share of
  bootstrap deviances at least as large).

The fit is Fisher scoring (Newton's method with the expected information) with a step-halving
line search and the bounds enforced by projection, started from the best point of a coarse grid.
It is vectorised over fits: a whole report's fits and their bootstrap refits are one batch
(:func:`fit_batch`), which is what makes the 500-replication coverage benchmark feasible.
``engine="psignifit"`` fits with psignifit 4 (Schütt et al. 2016) instead — the Bayesian toolbox
labs cite — for the pooled fits (seconds per fit; its credible intervals, its β-binomial model).

:func:`fit_conditions` fits every condition pooled over participants and per participant;
:func:`visual_benefit` turns the per-participant thresholds into SRT_A − SRT_N, SRT_A − SRT_S
and their ratio, per participant and overall.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError

__all__ = [
    "psi",
    "inverse_psi",
    "fit_batch",
    "PsychometricFit",
    "fit_psychometric",
    "fit_conditions",
    "ConditionFits",
    "visual_benefit",
    "tracks",
    "DEFAULT_TARGET",
]

DEFAULT_TARGET = 0.7071
_BETA_BOUNDS = (0.05, 60.0)


def psi(
    x: np.ndarray, *, alpha: np.ndarray, beta: np.ndarray, guess: float, lapse: np.ndarray
) -> np.ndarray:
    """ψ(x) on broadcasting arrays.

    Parameters
    ----------
    x : numpy.ndarray
        SNRs, in dB.
    alpha : numpy.ndarray
        Midpoint α of F, in dB.
    beta : numpy.ndarray
        Spread β of F, in dB (positive).
    guess : float
        Guess rate γ.
    lapse : numpy.ndarray
        Lapse rate λ.

    Returns
    -------
    numpy.ndarray
        Proportion correct ψ(x), the broadcast shape.
    """
    z = np.clip((np.asarray(x, float) - alpha) / beta, -60, 60)
    return guess + (1.0 - guess - lapse) / (1.0 + np.exp(-z))


def inverse_psi(
    p: float, *, alpha: np.ndarray, beta: np.ndarray, guess: float, lapse: np.ndarray
) -> np.ndarray:
    """The SNR where ψ = ``p`` (NaN where ψ never reaches it).

    Parameters
    ----------
    p : float
        Proportion correct.
    alpha : numpy.ndarray
        Midpoint α of F, in dB.
    beta : numpy.ndarray
        Spread β of F, in dB (positive).
    guess : float
        Guess rate γ.
    lapse : numpy.ndarray
        Lapse rate λ.

    Returns
    -------
    numpy.ndarray
        The SNRs in dB, the broadcast shape of the parameters.
    """
    f = (p - guess) / (1.0 - guess - np.asarray(lapse, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.asarray(alpha, float) + np.asarray(beta, float) * np.log(f / (1.0 - f))
    return np.where((f > 0) & (f < 1), x, np.nan)


def _loglik(k, n, p):
    p = np.clip(p, 1e-12, 1 - 1e-12)
    return np.sum(k * np.log(p) + (n - k) * np.log1p(-p), axis=-1)


def fit_batch(
    x: np.ndarray,
    k: np.ndarray,
    n: np.ndarray,
    *,
    guess: float,
    lapse: float | np.ndarray | None = None,
    lapse_max: float = 0.1,
    beta: float | np.ndarray | None = None,
    n_iter: int = 40,
) -> dict[str, np.ndarray]:
    """Maximum-likelihood fits of many data sets at once.

    Parameters
    ----------
    x, k, n : ndarray, shape (n_fits, n_levels)
        SNR (dB), correct answers and trials per level (levels with n = 0 are ignored).
    guess : float
        γ, fixed.
    lapse : float or ndarray (n_fits,), optional
        Fix λ at this value (per fit); default free within [0, ``lapse_max``].
    lapse_max : float, optional
        Upper bound of a free λ (default 0.1).
    beta : float or ndarray (n_fits,), optional
        Fix the spread β (per fit), e.g. at a condition's pooled estimate; default free.
    n_iter : int, optional
        Fisher-scoring iterations (default 40).

    Returns
    -------
    dict of ndarray, shape (n_fits,)
        ``alpha``, ``beta``, ``lapse``, ``loglik``.
    """
    x = np.atleast_2d(np.asarray(x, float))
    k = np.atleast_2d(np.asarray(k, float))
    n = np.atleast_2d(np.asarray(n, float))
    x, k, n = np.broadcast_arrays(x, k, n)
    b = x.shape[0]
    used = n > 0
    big = np.where(used, x, np.nan)
    lo = np.nanmin(big, axis=1)
    hi = np.nanmax(big, axis=1)
    span = np.maximum(hi - lo, 1.0)
    a_bounds = (lo - 1.0 * span - 10.0, hi + 1.0 * span + 10.0)
    fixed = lapse is not None
    lam_fixed = np.broadcast_to(np.asarray(lapse if fixed else min(0.02, lapse_max), float), (b,))
    lam0 = lam_fixed[:, None]
    beta_fixed = None if beta is None else np.broadcast_to(np.asarray(beta, float), (b,))
    free = [0] + ([1] if beta_fixed is None else []) + ([] if fixed else [2])

    # Start: the best point of a coarse grid over (α, β).
    ga = lo[:, None] + (np.linspace(-0.5, 1.5, 21))[None, :] * span[:, None]
    gb = (
        [np.full((b, 1), v) for v in (0.5, 1.0, 2.0, 4.0, 8.0, 16.0)]
        if beta_fixed is None
        else [beta_fixed[:, None]]
    )
    lam0 = lam0[:, :, None]
    best_ll = np.full(b, -np.inf)
    alpha = np.zeros(b)
    beta = np.ones(b)
    for bj in gb:
        bj = bj[:, :, None]
        p = psi(x[:, None, :], alpha=ga[:, :, None], beta=bj, guess=guess, lapse=lam0)
        ll = _loglik(k[:, None, :], n[:, None, :], p)
        j = np.argmax(ll, axis=1)
        val = ll[np.arange(b), j]
        better = val > best_ll
        alpha = np.where(better, ga[np.arange(b), j], alpha)
        beta = np.where(better, bj[:, 0, 0], beta)
        best_ll = np.maximum(best_ll, val)
    theta = np.stack([alpha, np.log(beta), lam_fixed.copy()], axis=1)
    npar = len(free)

    def unpack(th):
        return th[:, 0], np.exp(th[:, 1]), th[:, 2]

    def project(th, rows):
        th = th.copy()
        th[:, 0] = np.clip(th[:, 0], a_bounds[0][rows], a_bounds[1][rows])
        if beta_fixed is None:
            th[:, 1] = np.clip(th[:, 1], math.log(_BETA_BOUNDS[0]), math.log(_BETA_BOUNDS[1]))
        else:
            th[:, 1] = np.log(beta_fixed[rows])
        th[:, 2] = lam_fixed[rows] if fixed else np.clip(th[:, 2], 0.0, lapse_max)
        return th

    a, bt, lm = unpack(theta)
    ll = _loglik(k, n, psi(x, alpha=a[:, None], beta=bt[:, None], guess=guess, lapse=lm[:, None]))
    active = np.arange(b)
    for _ in range(n_iter):
        if active.size == 0:
            break
        th, xa, ka, na, lla = theta[active], x[active], k[active], n[active], ll[active]
        a, bt, lm = unpack(th)
        z = np.clip((xa - a[:, None]) / bt[:, None], -60, 60)
        f = 1.0 / (1.0 + np.exp(-z))
        amp = (1.0 - guess - lm)[:, None]
        p = np.clip(guess + amp * f, 1e-9, 1 - 1e-9)
        dfz = f * (1.0 - f)
        grads = [-amp * dfz / bt[:, None], -amp * dfz * z, -f]  # dψ/d(α, log β, λ)
        g = np.stack([grads[i] for i in free], axis=-1)  # (b, m, npar)
        w = na / (p * (1.0 - p))
        resid = (ka - na * p) / (p * (1.0 - p))
        score = np.einsum("bm,bmi->bi", resid, g)
        info = np.einsum("bm,bmi,bmj->bij", w, g, g)
        if not fixed:
            # λ on a bound with the score pushing outwards: hold it there.
            j = free.index(2)
            hold = ((lm <= 0.0) & (score[:, j] < 0)) | ((lm >= lapse_max) & (score[:, j] > 0))
            score[hold, j] = 0.0
            info[hold, j, :] = 0.0
            info[hold, :, j] = 0.0
            info[hold, j, j] = 1.0
        ridge = 1e-9 * (1.0 + np.abs(np.einsum("bii->b", info)))
        info += np.eye(npar)[None] * ridge[:, None, None]
        step = np.linalg.solve(info, score[..., None])[..., 0]
        full = np.zeros_like(th)
        full[:, free] = step
        new_th, new_ll = th.copy(), lla.copy()
        todo = np.arange(active.size)
        for scale in (1.0, 0.5, 0.25, 0.1, 0.03, 0.01):
            cand = project(th[todo] + scale * full[todo], active[todo])
            ca, cb, cl = unpack(cand)
            cp = psi(xa[todo], alpha=ca[:, None], beta=cb[:, None], guess=guess, lapse=cl[:, None])
            cll = _loglik(ka[todo], na[todo], cp)
            take = cll >= lla[todo] - 1e-12
            new_th[todo[take]] = cand[take]
            new_ll[todo[take]] = cll[take]
            todo = todo[~take]
            if todo.size == 0:
                break
        change = np.abs(new_ll - lla)
        theta[active], ll[active] = new_th, new_ll
        active = active[change >= 1e-7]
    a, bt, lm = unpack(theta)
    return {"alpha": a, "beta": bt, "lapse": lm, "loglik": ll}


def _deviance(k, n, p):
    p = np.clip(p, 1e-12, 1 - 1e-12)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.where(k > 0, k * np.log(k / (n * p)), 0.0)
        t2 = np.where(n - k > 0, (n - k) * np.log((n - k) / (n * (1 - p))), 0.0)
    return 2.0 * np.sum(np.where(n > 0, t1 + t2, 0.0), axis=-1)


@dataclass(frozen=True)
class PsychometricFit:
    """One fitted psychometric function (see the module docstring for the quantities).

    Parameters
    ----------
    condition : str
        The condition fitted.
    participant : str or None
        The participant, None for a fit pooled over participants.
    guess : float
        Guess rate γ (fixed).
    target : float
        Proportion correct of ``threshold``.
    alpha, beta, lapse : float
        Fitted α (dB), β (dB) and λ.
    threshold : float
        SNR where ψ equals ``target``, in dB.
    threshold_50 : float
        SNR where ψ is halfway from chance to perfect, in dB.
    slope : float
        dψ/dx at α, per dB.
    ci : dict of str to tuple of float
        Quantity name -> (low, high) interval.
    deviance : float
        Deviance of the fit.
    p_deviance : float
        Bootstrap p-value of the deviance (NaN without bootstrap).
    n_trials : int
        Trials fitted.
    x, k, n : numpy.ndarray, shape (n_levels,)
        SNR levels (dB), correct answers and trials at each.
    boot_threshold, boot_threshold_50 : numpy.ndarray, optional
        Bootstrap replicates of the thresholds (empty without bootstrap).
    engine : str, optional
        ``"ml"`` (default) or ``"psignifit"``.
    confidence : float, optional
        Level of the intervals (default 0.95).
    """

    condition: str
    participant: str | None  # None: pooled over participants
    guess: float
    target: float
    alpha: float
    beta: float
    lapse: float
    threshold: float
    threshold_50: float
    slope: float
    ci: dict[str, tuple[float, float]]
    deviance: float
    p_deviance: float
    n_trials: int
    x: np.ndarray = field(repr=False)
    k: np.ndarray = field(repr=False)
    n: np.ndarray = field(repr=False)
    boot_threshold: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    boot_threshold_50: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    engine: str = "ml"
    confidence: float = 0.95

    def curve(self, x: np.ndarray) -> np.ndarray:
        return psi(x, alpha=self.alpha, beta=self.beta, guess=self.guess, lapse=self.lapse)

    def row(self) -> dict[str, object]:
        out: dict[str, object] = {
            "condition": self.condition,
            "participant": self.participant or "pooled",
            "n_trials": self.n_trials,
            "n_levels": int(np.sum(self.n > 0)),
            "guess": self.guess,
            "target": self.target,
        }
        for name in ("threshold", "threshold_50", "slope", "lapse", "alpha", "beta"):
            out[name] = getattr(self, name)
            lo, hi = self.ci.get(name, (np.nan, np.nan))
            out[f"{name}_low"], out[f"{name}_high"] = lo, hi
        out["deviance"] = self.deviance
        out["p_deviance"] = self.p_deviance
        out["engine"] = self.engine
        return out


def _aggregate(snr: np.ndarray, correct: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    levels, inv = np.unique(np.asarray(snr, float), return_inverse=True)
    n = np.bincount(inv, minlength=levels.size).astype(float)
    k = np.bincount(inv, weights=np.asarray(correct, float), minlength=levels.size)
    return levels, k, n


def _derived(fit: dict[str, np.ndarray], *, guess: float, target: float) -> dict[str, np.ndarray]:
    a, b, lam = fit["alpha"], fit["beta"], fit["lapse"]
    return {
        "alpha": a,
        "beta": b,
        "lapse": lam,
        "threshold": inverse_psi(target, alpha=a, beta=b, guess=guess, lapse=lam),
        "threshold_50": inverse_psi(
            guess + 0.5 * (1 - guess), alpha=a, beta=b, guess=guess, lapse=lam
        ),
        "slope": (1.0 - guess - lam) / (4.0 * b),
    }


def fit_many(
    datasets: Sequence[tuple[str, str | None, np.ndarray, np.ndarray, np.ndarray]],
    *,
    guess: float,
    target: float = DEFAULT_TARGET,
    n_boot: int = 500,
    confidence: float = 0.95,
    lapse: float | None = None,
    seed: int = 0,
) -> list[PsychometricFit]:
    """Fit (condition, participant, x, k, n) data sets, with parametric-bootstrap intervals."""
    if not datasets:
        return []
    m = max(len(d[2]) for d in datasets)
    X = np.zeros((len(datasets), m))
    K = np.zeros_like(X)
    N = np.zeros_like(X)
    for i, (_, _, x, k, n) in enumerate(datasets):
        X[i, : len(x)], K[i, : len(x)], N[i, : len(x)] = x, k, n
        X[i, len(x) :] = x[-1] if len(x) else 0.0
    fit = fit_batch(X, K, N, guess=guess, lapse=lapse)
    est = _derived(fit, guess=guess, target=target)
    p_hat = psi(
        X,
        alpha=fit["alpha"][:, None],
        beta=fit["beta"][:, None],
        guess=guess,
        lapse=fit["lapse"][:, None],
    )
    dev = _deviance(K, N, p_hat)
    rng = np.random.default_rng(seed)
    boots = None
    if n_boot:
        Kb = rng.binomial(
            N[:, None, :].astype(int), p_hat[:, None, :], size=(len(datasets), n_boot, m)
        )
        Xb = np.repeat(X[:, None, :], n_boot, axis=1).reshape(-1, m)
        Nb = np.repeat(N[:, None, :], n_boot, axis=1).reshape(-1, m)
        fb = fit_batch(Xb, Kb.reshape(-1, m), Nb, guess=guess, lapse=lapse)
        boots = {
            k2: v.reshape(len(datasets), n_boot)
            for k2, v in _derived(fb, guess=guess, target=target).items()
        }
        pb = psi(
            Xb,
            alpha=fb["alpha"][:, None],
            beta=fb["beta"][:, None],
            guess=guess,
            lapse=fb["lapse"][:, None],
        )
        dev_b = _deviance(Kb.reshape(-1, m), Nb, pb).reshape(len(datasets), n_boot)
    q = (100 * (1 - confidence) / 2, 100 * (1 + confidence) / 2)
    out = []
    for i, (cond, part, x, k, n) in enumerate(datasets):
        ci: dict[str, tuple[float, float]] = {}
        p_dev = float("nan")
        bt = bt50 = np.empty(0)
        if boots is not None:
            for name, values in boots.items():
                v = values[i][np.isfinite(values[i])]
                ci[name] = (
                    (float(np.percentile(v, q[0])), float(np.percentile(v, q[1])))
                    if v.size
                    else (np.nan, np.nan)
                )
            p_dev = float(np.mean(dev_b[i] >= dev[i]))
            bt, bt50 = boots["threshold"][i], boots["threshold_50"][i]
        out.append(
            PsychometricFit(
                condition=cond,
                participant=part,
                guess=guess,
                target=target,
                alpha=float(est["alpha"][i]),
                beta=float(est["beta"][i]),
                lapse=float(est["lapse"][i]),
                threshold=float(est["threshold"][i]),
                threshold_50=float(est["threshold_50"][i]),
                slope=float(est["slope"][i]),
                ci=ci,
                deviance=float(dev[i]),
                p_deviance=p_dev,
                n_trials=int(np.sum(n)),
                x=np.asarray(x, float),
                k=np.asarray(k, float),
                n=np.asarray(n, float),
                boot_threshold=bt,
                boot_threshold_50=bt50,
                confidence=confidence,
            )
        )
    return out


def fit_psychometric(
    snr_db: Sequence[float],
    correct: Sequence[bool],
    *,
    guess: float,
    target: float = DEFAULT_TARGET,
    n_boot: int = 500,
    confidence: float = 0.95,
    lapse: float | None = None,
    seed: int = 0,
    condition: str = "",
    participant: str | None = None,
    engine: str = "ml",
) -> PsychometricFit:
    """Fit one data set of trials (SNR, correct) — see the module docstring.

    Parameters
    ----------
    snr_db : sequence of float
        SNR of each trial, in dB (finite).
    correct : sequence of bool
        Whether each trial was answered correctly.
    guess : float
        Guess rate γ (1 / K).
    target : float, optional
        Proportion correct of the threshold (default 0.7071).
    n_boot : int, optional
        Parametric-bootstrap data sets (default 500; 0: no intervals).
    confidence : float, optional
        Level of the intervals (default 0.95).
    lapse : float or None, optional
        Fix λ at this value; None: free within [0, 0.1].
    seed : int, optional
        Seed of the bootstrap (default 0).
    condition : str, optional
        Condition name, recorded and used in messages.
    participant : str or None, optional
        Participant id, recorded (None: pooled).
    engine : {"ml", "psignifit"}, optional
        Maximum likelihood (default) or psignifit 4.

    Returns
    -------
    PsychometricFit
        The fit.

    Raises
    ------
    AnalysisError
        If the arrays are empty or of different lengths, an SNR is not finite, not
        0 < guess < target < 1, or ``engine`` is unknown.
    """
    snr = np.asarray(snr_db, float)
    ok = np.asarray(correct, bool)
    if snr.size == 0 or snr.shape != ok.shape:
        raise AnalysisError(
            f"psychometric fit of {condition or 'the data'}: expected equal, non-empty SNR and "
            f"correct arrays, got {snr.size} and {ok.size} values"
        )
    if not np.all(np.isfinite(snr)):
        raise AnalysisError(
            f"psychometric fit of {condition or 'the data'}: every SNR must be finite (a clean "
            "clip has no place on an SNR axis)"
        )
    if not 0.0 < guess < 1.0 or not guess < target < 1.0:
        raise AnalysisError(
            f"psychometric fit: expected 0 < guess ({guess:.3f}) < target ({target:g}) < 1"
        )
    x, k, n = _aggregate(snr, ok)
    if engine == "psignifit":
        return _fit_psignifit(
            x,
            k,
            n,
            guess=guess,
            target=target,
            confidence=confidence,
            condition=condition,
            participant=participant,
        )
    if engine != "ml":
        raise AnalysisError(f"psychometric engine must be 'ml' or 'psignifit', got {engine!r}")
    return fit_many(
        [(condition, participant, x, k, n)],
        guess=guess,
        target=target,
        n_boot=n_boot,
        confidence=confidence,
        lapse=lapse,
        seed=seed,
    )[0]


def _fit_psignifit(x, k, n, *, guess, target, confidence, condition, participant):
    import psignifit as ps

    data = np.c_[x, k, n]
    res = ps.psignifit(
        data,
        sigmoid="logistic",
        experiment_type="nAFC",
        experiment_choices=round(1 / guess),
        confP=(confidence,),
    )
    est = res.parameter_estimate
    # psignifit's logistic: threshold at F = 0.5, width = distance between F = 0.05 and 0.95.
    scale = 2.0 * math.log(19.0)
    d = _derived(
        {
            "alpha": np.array([est["threshold"]]),
            "beta": np.array([est["width"] / scale]),
            "lapse": np.array([est["lambda"]]),
        },
        guess=guess,
        target=target,
    )
    ci = {}
    key = str(confidence) if str(confidence) in res.confidence_intervals["threshold"] else None
    key = key or next(iter(res.confidence_intervals["threshold"]))
    t_lo, t_hi = res.confidence_intervals["threshold"][key]
    w_lo, w_hi = res.confidence_intervals["width"][key]
    ci["alpha"] = (float(t_lo), float(t_hi))
    ci["beta"] = (float(w_lo / scale), float(w_hi / scale))
    ci["lapse"] = tuple(float(v) for v in res.confidence_intervals["lambda"][key])
    p = psi(x, alpha=d["alpha"][0], beta=d["beta"][0], guess=guess, lapse=d["lapse"][0])
    return PsychometricFit(
        condition=condition,
        participant=participant,
        guess=guess,
        target=target,
        alpha=float(d["alpha"][0]),
        beta=float(d["beta"][0]),
        lapse=float(d["lapse"][0]),
        threshold=float(d["threshold"][0]),
        threshold_50=float(d["threshold_50"][0]),
        slope=float(d["slope"][0]),
        ci=ci,
        deviance=float(_deviance(k, n, p)),
        p_deviance=float("nan"),
        n_trials=int(n.sum()),
        x=x,
        k=k,
        n=n,
        engine="psignifit",
        confidence=confidence,
    )


# ----------------------------------------------------------------------------------------------
# Responses -> fits per condition, visual benefit


@dataclass(frozen=True)
class ConditionFits:
    """Pooled and per-participant fits of every condition, and the visual benefit.

    Parameters
    ----------
    pooled : dict of str to PsychometricFit
        Condition -> fit pooled over participants.
    per_participant : dict of (str, str) to PsychometricFit
        (condition, participant) -> fit.
    guess : float
        Guess rate γ of the fits.
    target : float
        Proportion correct of the thresholds.
    benefit : pandas.DataFrame
        Overall visual benefit (:func:`visual_benefit`).
    benefit_participants : pandas.DataFrame
        Visual benefit per participant.
    """

    pooled: dict[str, PsychometricFit]
    per_participant: dict[tuple[str, str], PsychometricFit]
    guess: float
    target: float
    benefit: pd.DataFrame
    benefit_participants: pd.DataFrame

    def table(self) -> pd.DataFrame:
        """One row per fit (pooled first), the columns of :meth:`PsychometricFit.row`."""
        rows = [f.row() for f in self.pooled.values()]
        rows += [f.row() for f in self.per_participant.values()]
        return pd.DataFrame(rows)

    def threshold_table(self) -> pd.DataFrame:
        """The report's threshold table: per condition, pooled fit and the participants' mean."""
        rows = []
        for cond, fit in self.pooled.items():
            own = [f for (c, _), f in self.per_participant.items() if c == cond]
            thr = np.array([f.threshold for f in own])
            rows.append(
                {
                    "condition": cond,
                    "threshold": fit.threshold,
                    "threshold_low": fit.ci.get("threshold", (np.nan,) * 2)[0],
                    "threshold_high": fit.ci.get("threshold", (np.nan,) * 2)[1],
                    "threshold_50": fit.threshold_50,
                    "threshold_50_low": fit.ci.get("threshold_50", (np.nan,) * 2)[0],
                    "threshold_50_high": fit.ci.get("threshold_50", (np.nan,) * 2)[1],
                    "slope": fit.slope,
                    "slope_low": fit.ci.get("slope", (np.nan,) * 2)[0],
                    "slope_high": fit.ci.get("slope", (np.nan,) * 2)[1],
                    "lapse": fit.lapse,
                    "lapse_low": fit.ci.get("lapse", (np.nan,) * 2)[0],
                    "lapse_high": fit.ci.get("lapse", (np.nan,) * 2)[1],
                    "p_deviance": fit.p_deviance,
                    "participants_mean_threshold": float(np.nanmean(thr)) if thr.size else np.nan,
                    "participants_sd_threshold": float(np.nanstd(thr, ddof=1))
                    if thr.size > 1
                    else np.nan,
                    "n_participants": len(own),
                    "n_trials": fit.n_trials,
                }
            )
        return pd.DataFrame(rows)


def _group_interval(values: np.ndarray, *, confidence: float, seed: int) -> tuple[float, float]:
    """Expanded BCa bootstrap interval of the mean over participants (as the C_V intervals)."""
    from scipy import stats

    from analysis.intelligibility import expanded_level

    v = values[np.isfinite(values)]
    if v.size < 3 or np.ptp(v) == 0:
        return (np.nan, np.nan)
    level = expanded_level(confidence, v.size)
    res = stats.bootstrap(
        (v,),
        np.mean,
        confidence_level=level,
        n_resamples=1999,
        method="BCa",
        random_state=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


_VARIANT = {"synthetic_audio": "from audio", "synthetic_true": "true parameters"}
_CONTRASTS = (
    ("natural", "SRT_A - SRT_N"),
    ("synthetic_audio", "SRT_A - SRT_S (from audio)"),
    ("synthetic_true", "SRT_A - SRT_S (true parameters)"),
)


def visual_benefit(
    per_participant: dict[tuple[str, str], PsychometricFit],
    *,
    confidence: float = 0.95,
    seed: int = 0,
    which: str = "threshold",
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """SRT_A − SRT_N, SRT_A − SRT_S (both synthetic variants) and their ratio.

    Returns (overall, per participant). Per participant the interval comes from the two fits'
    bootstrap thresholds (independent data); overall it is the mean over participants with an
    expanded BCa bootstrap over participants. ``ratio`` = (SRT_A − SRT_S) / (SRT_A − SRT_N), the
    share of the natural face's benefit the synthetic head gives (the threshold analogue of C_V).

    Parameters
    ----------
    per_participant : dict of (str, str) to PsychometricFit
        (condition, participant) -> fit.
    confidence : float, optional
        Level of the intervals (default 0.95).
    seed : int, optional
        Seed of the bootstraps (default 0).
    which : {"threshold", "threshold_50"}, optional
        Which threshold the benefit is computed on (default ``"threshold"``).

    Returns
    -------
    overall : pandas.DataFrame
        Columns ``contrast, condition, benefit_db, low, high, sd, n_participants`` (the ratio
        rows hold the ratio in ``benefit_db``).
    per_participant : pandas.DataFrame
        Columns ``participant, contrast, condition, benefit_db, low, high``.
    """
    q = (100 * (1 - confidence) / 2, 100 * (1 + confidence) / 2)
    participants = sorted({p for (_, p) in per_participant})
    rows = []
    boot_name = "boot_threshold" if which == "threshold" else "boot_threshold_50"
    for part in participants:
        audio = per_participant.get(("audio_only", part))
        if audio is None:
            continue
        for cond, name in _CONTRASTS:
            fit = per_participant.get((cond, part))
            if fit is None:
                continue
            value = getattr(audio, which) - getattr(fit, which)
            a_b, c_b = getattr(audio, boot_name), getattr(fit, boot_name)
            lo = hi = np.nan
            if a_b.size and c_b.size:
                d = a_b - c_b
                d = d[np.isfinite(d)]
                if d.size:
                    lo, hi = np.percentile(d, q)
            rows.append(
                {
                    "participant": part,
                    "contrast": name,
                    "condition": cond,
                    "benefit_db": value,
                    "low": lo,
                    "high": hi,
                }
            )
    per = pd.DataFrame(
        rows, columns=["participant", "contrast", "condition", "benefit_db", "low", "high"]
    )
    overall = []
    for cond, name in _CONTRASTS:
        cell = per[per["condition"] == cond]
        if cell.empty:
            continue
        v = cell["benefit_db"].to_numpy(float)
        lo, hi = _group_interval(v, confidence=confidence, seed=seed)
        overall.append(
            {
                "contrast": name,
                "condition": cond,
                "benefit_db": float(np.nanmean(v)),
                "low": lo,
                "high": hi,
                "sd": float(np.nanstd(v, ddof=1)) if v.size > 1 else np.nan,
                "n_participants": int(np.isfinite(v).sum()),
            }
        )
    nat = per[per["condition"] == "natural"].set_index("participant")["benefit_db"]
    for cond in ("synthetic_audio", "synthetic_true"):
        syn = per[per["condition"] == cond].set_index("participant")["benefit_db"]
        both = pd.concat([nat, syn], axis=1, keys=["n", "s"]).dropna()
        if len(both) < 3:
            continue
        n_v, s_v = both["n"].to_numpy(), both["s"].to_numpy()
        ratio = float(np.mean(s_v) / np.mean(n_v)) if np.mean(n_v) != 0 else np.nan
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, len(both), size=(4999, len(both)))
        with np.errstate(divide="ignore", invalid="ignore"):
            rb = s_v[idx].mean(axis=1) / n_v[idx].mean(axis=1)
        rb = rb[np.isfinite(rb)]
        lo, hi = np.percentile(rb, q) if rb.size else (np.nan, np.nan)
        overall.append(
            {
                "contrast": f"ratio ({_VARIANT[cond]}) = (SRT_A - SRT_S) / (SRT_A - SRT_N)",
                "condition": cond,
                "benefit_db": ratio,
                "low": lo,
                "high": hi,
                "sd": np.nan,
                "n_participants": len(both),
            }
        )
    return pd.DataFrame(overall), per


def fit_conditions(
    responses,
    *,
    target: float = DEFAULT_TARGET,
    n_boot: int = 500,
    confidence: float = 0.95,
    seed: int = 0,
    lapse: float | None = None,
    engine: str = "ml",
) -> ConditionFits:
    """Fit every condition of :class:`analysis.responses.Responses`, pooled and per participant.

    Trials without noise (``snr_db`` infinite) are left out (they have no place on the axis).

    Parameters
    ----------
    responses : Responses
        Validated responses.
    target : float, optional
        Proportion correct of the thresholds (default 0.7071).
    n_boot : int, optional
        Parametric-bootstrap data sets per fit (default 500).
    confidence : float, optional
        Level of the intervals (default 0.95).
    seed : int, optional
        Seed of the bootstraps (default 0).
    lapse : float or None, optional
        Fix λ at this value; None: free.
    engine : {"ml", "psignifit"}, optional
        Engine of the pooled fits (the per-participant fits are always ``"ml"``).

    Returns
    -------
    ConditionFits
        The fits and the visual benefit; the guess rate is 1 / number of labels.

    Raises
    ------
    AnalysisError
        If no trial has a finite SNR, or ``engine`` is unknown.
    """
    trials = responses.trials
    trials = trials[np.isfinite(trials["snr_db"].to_numpy(float))]
    if trials.empty:
        raise AnalysisError(f"{responses.source}: no trial with a finite SNR to fit")
    guess = 1.0 / len(responses.labels.labels)
    datasets = []
    for cond in responses.conditions:
        cell = trials[trials["condition"].astype(str) == cond]
        if cell.empty:
            continue
        x, k, n = _aggregate(cell["snr_db"].to_numpy(float), cell["correct"].to_numpy(bool))
        datasets.append((cond, None, x, k, n))
        for part, sub in cell.groupby("participant", sort=True):
            x, k, n = _aggregate(sub["snr_db"].to_numpy(float), sub["correct"].to_numpy(bool))
            datasets.append((cond, str(part), x, k, n))
    fits = fit_many(
        datasets,
        guess=guess,
        target=target,
        n_boot=n_boot,
        confidence=confidence,
        lapse=lapse,
        seed=seed,
    )
    pooled = {f.condition: f for f in fits if f.participant is None}
    if engine == "psignifit":
        for cond, (c, _, x, k, n) in zip(
            pooled, [d for d in datasets if d[1] is None], strict=True
        ):
            pooled[cond] = _fit_psignifit(
                x,
                k,
                n,
                guess=guess,
                target=target,
                confidence=confidence,
                condition=c,
                participant=None,
            )
    elif engine != "ml":
        raise AnalysisError(f"psychometric engine must be 'ml' or 'psignifit', got {engine!r}")
    per = {(f.condition, f.participant): f for f in fits if f.participant is not None}
    overall, per_part = visual_benefit(per, confidence=confidence, seed=seed)
    return ConditionFits(
        pooled=pooled,
        per_participant=per,
        guess=guess,
        target=target,
        benefit=overall,
        benefit_participants=per_part,
    )


def tracks(responses) -> pd.DataFrame:
    """Each participant's trials per condition in presentation order, reversals marked.

    Columns ``participant, condition, step`` (0-based within the track), ``snr_db``, ``correct``,
    ``reversal`` (the SNR changed direction at this trial: the previous change went the other
    way).

    Parameters
    ----------
    responses : Responses
        Validated responses (ordered by ``trial`` when that column is present).

    Returns
    -------
    pandas.DataFrame
        One row per trial, the columns above; empty when there are no trials.
    """
    t = responses.trials
    order = "trial" if "trial" in t.columns else None
    rows = []
    for (part, cond), sub in t.groupby(["participant", "condition"], observed=True, sort=True):
        sub = sub.sort_values(order) if order else sub
        snr = sub["snr_db"].to_numpy(float)
        rev = np.zeros(snr.size, bool)
        last = 0.0
        for i in range(1, snr.size):
            d = np.sign(snr[i] - snr[i - 1])
            if d != 0:
                if last != 0 and d != last:
                    rev[i - 1] = True
                last = d
        rows.append(
            pd.DataFrame(
                {
                    "participant": part,
                    "condition": str(cond),
                    "step": np.arange(snr.size),
                    "snr_db": snr,
                    "correct": sub["correct"].to_numpy(bool),
                    "reversal": rev,
                }
            )
        )
    return pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()


def is_adaptive_design(responses) -> bool:
    """True when the trials were not presented at a fixed set of SNRs for everyone.

    A fixed design gives every participant the same SNRs in every condition; adaptive tracks
    give each participant and condition their own.
    """
    t = responses.trials
    sets = t.groupby(["participant", "condition"], observed=True)["snr_db"].agg(
        lambda s: tuple(sorted(set(s.tolist())))
    )
    return sets.nunique() > 1 or t["snr_db"].nunique() > 8
