"""Logistic regression of correct ~ condition x SNR with participant and item effects.

Both fits share one mean structure: treatment coding with references ``audio_only`` and the
highest SNR, SNR a categorical factor as in the design, and the full condition x SNR interaction.
Coefficients are population-averaged log-odds (with every participant seeing every item in every
cell, the fitted cell probabilities are the cell proportions). What differs is how the
dependence between trials enters the standard errors:

``cluster_logit`` (primary)
    Logistic GLM whose covariance is two-way cluster-robust over participants *and* items
    (Cameron, Gelbach & Miller 2011; statsmodels ``cov_type="cluster"`` with two groups, small-
    sample corrected). Participants and items are crossed random factors; the two-way sandwich
    lets both vary without assuming a distribution for their effects, so the inference reaches
    new participants and new items. Tests use an F (and intervals a t) reference with
    min(participants, items) - 1 degrees of freedom.

``gee_logit`` (check)
    Logistic GEE with participants as clusters, an exchangeable working correlation and the
    Mancl-DeRouen bias-reduced sandwich (few clusters), F/t with (participants - 1) df. Items are
    treated as fixed: it is a statement about this item set, like the bootstrap intervals of
    :mod:`analysis.intelligibility`.

Why not a likelihood GLMM: statsmodels has no maximum-likelihood GLMM for crossed binomial random
effects. Its ``BinomialBayesMixedGLM`` offers a joint posterior mode (``fit_map``), which is not
well defined for variance components (the joint density grows without bound as a component's SD
goes to 0 with its effects; on a 20 x 27 design the participant x condition SD collapsed to
1e-35 and the Laplace step failed), and a mean-field variational fit (``fit_vb``), which
underestimated the fixed-effect standard errors by factors of two to six. A repeated-measures
ANOVA on proportions treats bounded, heteroscedastic scores as normal and statsmodels' ``AnovaRM``
has no sphericity correction.

Term tests (condition, SNR, condition x SNR) are Wald tests of cell contrasts that do not depend on
the coding: the condition effect averaged over SNRs, the SNR effect averaged over conditions and
the interaction contrasts. Pairwise condition contrasts per SNR are reported as odds ratios.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import stats

from analysis.errors import AnalysisError
from analysis.intelligibility import SCORINGS
from analysis.responses import Responses
from avhead._threads import single_threaded

__all__ = ["RegressionResult", "cluster_logit", "gee_logit", "CONTRASTS"]

_log = logging.getLogger(__name__)

#: Pairwise condition contrasts reported per SNR (first minus second, on the log-odds scale).
CONTRASTS: tuple[tuple[str, str], ...] = (
    ("natural", "audio_only"),
    ("synthetic_audio", "audio_only"),
    ("synthetic_true", "audio_only"),
    ("natural", "synthetic_audio"),
    ("natural", "synthetic_true"),
    ("synthetic_true", "synthetic_audio"),
)


@dataclass(frozen=True)
class RegressionResult:
    """A fitted logistic model of correct ~ condition x SNR.

    Parameters
    ----------
    method : str
        One-line description of the model and fit.
    coefficients : pandas.DataFrame
        Columns ``term, estimate, se, ci_low, ci_high, z, p`` (log-odds; treatment coding;
        t reference when ``test`` is F).
    terms : pandas.DataFrame
        Columns ``term, df, statistic, p`` (Wald chi² or F, see ``test``).
    contrasts : pandas.DataFrame
        Columns ``snr_db, contrast, log_odds, se, odds_ratio, ci_low, ci_high, p`` (interval on
        the odds-ratio scale).
    test : {"chi2", "F"}
        The reference distribution of the tests.
    n_obs, n_participants, n_items : int
        Numbers of trials, participants and items.
    converged : bool
        Whether the optimiser reported success.
    notes : tuple of str, optional
        Warnings collected during the fit.
    """

    method: str
    coefficients: pd.DataFrame
    terms: pd.DataFrame
    contrasts: pd.DataFrame
    test: str
    n_obs: int
    n_participants: int
    n_items: int
    converged: bool
    notes: tuple[str, ...] = field(default=())


def _snr_name(snr: float) -> str:
    return f"SNR {snr:g} dB"


def _design(responses: Responses, scoring: str):
    if scoring not in SCORINGS:
        raise AnalysisError(f"scoring must be one of {', '.join(SCORINGS)}, got {scoring!r}")
    trials = responses.trials
    column = "correct" if scoring == "syllable" else "correct_consonant"
    if column not in trials.columns:
        raise AnalysisError(
            f"consonant-only scoring needs labels that split into consonant + vowel "
            f"({responses.source})"
        )
    conditions = list(responses.conditions)
    snrs = list(responses.snrs_db)
    if len(conditions) < 2:
        raise AnalysisError(
            f"{responses.source}: the regression needs at least two conditions, got "
            f"{', '.join(conditions)}"
        )
    ref_c = "audio_only" if "audio_only" in conditions else conditions[0]
    ref_s = snrs[0]
    others_c = [c for c in conditions if c != ref_c]
    others_s = snrs[1:]
    names = ["Intercept", *others_c, *(_snr_name(s) for s in others_s)]
    names += [f"{c} x {_snr_name(s)}" for c in others_c for s in others_s]

    def rows(cond: np.ndarray, snr: np.ndarray) -> np.ndarray:
        cols = [np.ones(len(cond))]
        cols += [(cond == c).astype(float) for c in others_c]
        cols += [(snr == s).astype(float) for s in others_s]
        cols += [((cond == c) & (snr == s)).astype(float) for c in others_c for s in others_s]
        return np.column_stack(cols)

    cond = trials["condition"].astype(str).to_numpy()
    snr = trials["snr_db"].to_numpy()
    X = rows(cond, snr)
    cells = [(c, s) for c in conditions for s in snrs]
    X_cell = rows(np.array([c for c, _ in cells]), np.array([s for _, s in cells]))
    y = trials[column].to_numpy().astype(float)
    return y, X, names, conditions, snrs, ref_c, ref_s, X_cell, cells


def _term_contrasts(conditions, snrs, ref_c, ref_s, X_cell, cells):
    index = {cell: i for i, cell in enumerate(cells)}
    terms = {}

    def vec(weights: dict) -> np.ndarray:
        out = np.zeros(X_cell.shape[1])
        for cell, w in weights.items():
            out += w * X_cell[index[cell]]
        return out

    others_c = [c for c in conditions if c != ref_c]
    others_s = [s for s in snrs if s != ref_s]
    if others_c:
        terms["condition"] = np.array(
            [
                vec(
                    {
                        **{(c, s): 1 / len(snrs) for s in snrs},
                        **{(ref_c, s): -1 / len(snrs) for s in snrs},
                    }
                )
                for c in others_c
            ]
        )
    if others_s:
        terms["SNR"] = np.array(
            [
                vec(
                    {
                        **{(c, s): 1 / len(conditions) for c in conditions},
                        **{(c, ref_s): -1 / len(conditions) for c in conditions},
                    }
                )
                for s in others_s
            ]
        )
    if others_c and others_s:
        terms["condition x SNR"] = np.array(
            [
                vec({(c, s): 1.0, (ref_c, s): -1.0, (c, ref_s): -1.0, (ref_c, ref_s): 1.0})
                for c in others_c
                for s in others_s
            ]
        )
    pairs = {}
    for s in snrs:
        for a, b in CONTRASTS:
            if a in conditions and b in conditions:
                pairs[(s, f"{a} vs {b}")] = vec({(a, s): 1.0, (b, s): -1.0})
    return terms, pairs


def _tables(beta, cov, names, terms, pairs, *, test: str, df_denominator: int | None):
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    z = beta / np.where(se > 0, se, np.nan)
    ref = stats.t(df_denominator) if df_denominator else stats.norm()
    zq = ref.ppf(0.975)
    coefficients = pd.DataFrame(
        {
            "term": names,
            "estimate": beta,
            "se": se,
            "ci_low": beta - zq * se,
            "ci_high": beta + zq * se,
            "z": z,
            "p": 2 * ref.sf(np.abs(z)),
        }
    )
    term_rows = []
    for term, L in terms.items():
        est = L @ beta
        V = L @ cov @ L.T
        rank = int(np.linalg.matrix_rank(V))
        chi2 = float(est @ np.linalg.pinv(V) @ est)
        if test == "F":
            statistic = chi2 / rank
            p = float(stats.f.sf(statistic, rank, df_denominator))
        else:
            statistic = chi2
            p = float(stats.chi2.sf(chi2, rank))
        term_rows.append({"term": term, "df": rank, "statistic": statistic, "p": p})
    contrast_rows = []
    for (snr, name), L in pairs.items():
        est = float(L @ beta)
        s = float(np.sqrt(max(L @ cov @ L, 0.0)))
        contrast_rows.append(
            {
                "snr_db": snr,
                "contrast": name,
                "log_odds": est,
                "se": s,
                "odds_ratio": float(np.exp(est)),
                "ci_low": float(np.exp(est - zq * s)),
                "ci_high": float(np.exp(est + zq * s)),
                "p": float(2 * ref.sf(abs(est) / s)) if s > 0 else float("nan"),
            }
        )
    return coefficients, pd.DataFrame(term_rows), pd.DataFrame(contrast_rows)


@single_threaded  # per-cluster solves: BLAS threads only add hand-off stalls
def cluster_logit(responses: Responses, *, scoring: str = "syllable") -> RegressionResult:
    """Logistic GLM with two-way (participant, item) cluster-robust covariance.

    See the module docstring.

    Parameters
    ----------
    responses : Responses
        Validated responses.
    scoring : {"syllable", "consonant"}, optional
        Whole label (default) or its consonant only.

    Returns
    -------
    RegressionResult
        The fitted model, its Wald tests and the condition contrasts per SNR.

    Raises
    ------
    AnalysisError
        If ``scoring`` is invalid for these responses, there are fewer than two conditions, or
        fewer than 3 participants or items.
    """
    from statsmodels.genmod import families
    from statsmodels.genmod.generalized_linear_model import GLM

    y, X, names, conditions, snrs, ref_c, ref_s, X_cell, cells = _design(responses, scoring)
    trials = responses.trials
    g_participant = pd.factorize(trials["participant"])[0]
    g_item = pd.factorize(trials["item"])[0]
    n_p, n_i = int(g_participant.max() + 1), int(g_item.max() + 1)
    if min(n_p, n_i) < 3:
        raise AnalysisError(
            f"{responses.source}: cluster-robust errors need at least 3 participants and 3 items, "
            f"got {n_p} and {n_i}"
        )
    model = GLM(y, X, family=families.Binomial())
    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = model.fit(
            cov_type="cluster",
            cov_kwds={"groups": np.column_stack([g_participant, g_item]), "use_correction": True},
        )
    notes += sorted({str(w.message).splitlines()[0] for w in caught})
    converged = bool(result.converged)
    beta = np.asarray(result.params)
    cov = np.asarray(result.cov_params())
    eigen = np.linalg.eigvalsh((cov + cov.T) / 2)
    if eigen.min() < -1e-10 * max(eigen.max(), 1e-300):
        notes.append(
            "the two-way cluster covariance is not positive semi-definite; its negative "
            "eigenvalues were clipped"
        )
        w, v = np.linalg.eigh((cov + cov.T) / 2)
        cov = (v * np.clip(w, 0, None)) @ v.T
    df_den = min(n_p, n_i) - 1
    terms, pairs = _term_contrasts(conditions, snrs, ref_c, ref_s, X_cell, cells)
    coefficients, term_table, contrasts = _tables(
        beta, cov, names, terms, pairs, test="F", df_denominator=df_den
    )
    return RegressionResult(
        method=(
            f"logistic regression, {scoring} scoring: correct ~ condition x SNR; standard errors "
            f"two-way cluster-robust over participants ({n_p}) and items ({n_i}) "
            f"(Cameron-Gelbach-Miller, small-sample corrected); F tests with {df_den} "
            "denominator df"
        ),
        coefficients=coefficients,
        terms=term_table,
        contrasts=contrasts,
        test="F",
        n_obs=len(y),
        n_participants=n_p,
        n_items=n_i,
        converged=converged,
        notes=tuple(notes),
    )


@single_threaded
def gee_logit(responses: Responses, *, scoring: str = "syllable") -> RegressionResult:
    """Population-averaged logistic GEE clustered on participants; see the module docstring.

    Parameters
    ----------
    responses : Responses
        Validated responses.
    scoring : {"syllable", "consonant"}, optional
        Whole label (default) or its consonant only.

    Returns
    -------
    RegressionResult
        The fitted model, its Wald tests and the condition contrasts per SNR.

    Raises
    ------
    AnalysisError
        If ``scoring`` is invalid for these responses, there are fewer than two conditions, or
        fewer than 3 participants.
    """
    from statsmodels.genmod import cov_struct, families
    from statsmodels.genmod.generalized_estimating_equations import GEE

    y, X, names, conditions, snrs, ref_c, ref_s, X_cell, cells = _design(responses, scoring)
    trials = responses.trials
    groups = pd.factorize(trials["participant"])[0]
    n_clusters = int(groups.max() + 1)
    if n_clusters < 3:
        raise AnalysisError(
            f"{responses.source}: the GEE needs at least 3 participants, got {n_clusters}"
        )
    model = GEE(
        y, X, groups=groups, family=families.Binomial(), cov_struct=cov_struct.Exchangeable()
    )
    notes = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = model.fit(cov_type="bias_reduced", maxiter=100)
    notes += sorted({str(w.message).splitlines()[0] for w in caught})
    converged = not any("converge" in n.lower() for n in notes)
    beta = np.asarray(result.params)
    cov = np.asarray(result.cov_params())
    terms, pairs = _term_contrasts(conditions, snrs, ref_c, ref_s, X_cell, cells)
    coefficients, term_table, contrasts = _tables(
        beta, cov, names, terms, pairs, test="F", df_denominator=n_clusters - 1
    )
    return RegressionResult(
        method=(
            f"logistic GEE, {scoring} scoring: correct ~ condition x SNR, clusters = "
            f"participants ({n_clusters}), exchangeable working correlation, bias-reduced "
            "(Mancl-DeRouen) sandwich covariance, F tests with clusters - 1 df"
        ),
        coefficients=coefficients,
        terms=term_table,
        contrasts=contrasts,
        test="F",
        n_obs=len(y),
        n_participants=n_clusters,
        n_items=int(trials["item"].nunique()),
        converged=converged,
        notes=tuple(notes),
    )
