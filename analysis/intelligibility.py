"""Intelligibility scores C_A, C_N, C_S and the relative visual contribution C_V (section 6.2).

Scores are proportions correct per participant x condition x SNR; C_A, C_N and C_S are their
means over participants (with the sample standard deviation, ddof = 1), as in the paper. C_V is
eq. (8), C_V = 1 - (C_N - C_S) / (1 - C_A) (Ouni et al. 2007), computed from the participant means
(as the paper does) and, as a check, per participant. Confidence intervals resample participants
(paired: a participant's conditions stay together) with the BCa bootstrap of
:func:`scipy.stats.bootstrap`, by default with Hesterberg's small-sample expansion
(:func:`expanded_level`); they describe the participant population for *this* item set.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from analysis.errors import AnalysisError
from analysis.responses import CONDITIONS, Responses

__all__ = [
    "SCORINGS",
    "SYNTHETIC_CONDITIONS",
    "proportion_correct",
    "visual_contribution",
    "bootstrap_ci",
    "expanded_level",
    "IntelligibilityScores",
    "intelligibility_scores",
]

_log = logging.getLogger(__name__)

#: ``syllable``: the whole label must match; ``consonant``: only its consonant.
SCORINGS: tuple[str, ...] = ("syllable", "consonant")
SYNTHETIC_CONDITIONS: tuple[str, ...] = ("synthetic_audio", "synthetic_true")
#: Table-1 symbol of each condition.
SYMBOLS = {
    "audio_only": "C_A",
    "natural": "C_N",
    "synthetic_audio": "C_S",
    "synthetic_true": "C_S(true)",
}


def _correct_column(responses: Responses, scoring: str) -> str:
    if scoring not in SCORINGS:
        raise AnalysisError(f"scoring must be one of {', '.join(SCORINGS)}, got {scoring!r}")
    if scoring == "consonant":
        if "correct_consonant" not in responses.trials.columns:
            raise AnalysisError(
                f"consonant-only scoring needs labels that split into consonant + vowel; the "
                f"response set of {responses.source} does not (labels "
                f"{', '.join(responses.labels.labels[:6])}...)"
            )
        return "correct_consonant"
    return "correct"


def proportion_correct(responses: Responses, *, scoring: str = "syllable") -> pd.DataFrame:
    """Proportion correct per participant x condition x SNR.

    Parameters
    ----------
    responses : Responses
        Validated responses (:func:`analysis.responses.load_responses`).
    scoring : {"syllable", "consonant"}, optional
        Whole label (default) or its consonant only.

    Returns
    -------
    pandas.DataFrame
        Columns ``participant, condition, snr_db, n_trials, n_correct, p_correct``, one row per
        observed cell.

    Raises
    ------
    AnalysisError
        If ``scoring`` is unknown, or is ``"consonant"`` for labels that do not split.
    """
    column = _correct_column(responses, scoring)
    grouped = responses.trials.groupby(
        ["participant", "condition", "snr_db"], observed=True, sort=True
    )[column]
    table = grouped.agg(n_trials="size", n_correct="sum").reset_index()
    table["n_correct"] = table["n_correct"].astype(int)
    table["p_correct"] = table["n_correct"] / table["n_trials"]
    table["condition"] = table["condition"].astype(str)
    return table


def visual_contribution(*, c_a, c_n, c_s):
    """Relative visual contribution, eq. (8): ``C_V = 1 - (C_N - C_S) / (1 - C_A)``.

    Parameters
    ----------
    c_a, c_n, c_s : float or ndarray (broadcastable)
        Audio-only, natural audio-visual and synthetic audio-visual scores (proportions).

    Returns
    -------
    float or ndarray; NaN where ``C_A == 1`` (no room for a visual contribution).
    """
    c_a, c_n, c_s = (np.asarray(x, dtype=float) for x in (c_a, c_n, c_s))
    with np.errstate(divide="ignore", invalid="ignore"):
        denominator = 1.0 - c_a
        cv = np.where(
            denominator > 0, 1.0 - (c_n - c_s) / np.where(denominator > 0, denominator, 1), np.nan
        )
    return cv[()] if cv.ndim == 0 else cv


def _cv_of_means(a, n, s, axis=-1):
    return visual_contribution(
        c_a=np.mean(a, axis=axis), c_n=np.mean(n, axis=axis), c_s=np.mean(s, axis=axis)
    )


def _mean(x, axis=-1):
    return np.mean(x, axis=axis)


def bootstrap_ci(
    samples: tuple[np.ndarray, ...],
    statistic,
    *,
    confidence: float = 0.95,
    n_resamples: int = 9999,
    method: str = "BCa",
    expand: bool = False,
    rng: np.random.Generator | int | None = 0,
) -> tuple[float, float]:
    """Paired bootstrap interval of ``statistic(*samples, axis=-1)`` over participants.

    ``expand`` widens the interval for small samples (Hesterberg's expanded interval): the
    nominal level 1 - α is replaced by 1 - 2 Φ(-sqrt(n / (n - 1)) t_{n-1, 1-α/2}), which undoes
    the bootstrap's narrowness bias (its variance divides by n, not n - 1) and uses t rather
    than normal quantiles; see :func:`expanded_level`.

    Returns ``(nan, nan)`` when the interval is undefined (fewer than 3 participants, or a
    degenerate bootstrap distribution, e.g. every participant scored 1).

    Parameters
    ----------
    samples : tuple of numpy.ndarray, each shape (n_participants,)
        Paired samples (one value per participant each).
    statistic : callable
        ``statistic(*samples, axis=-1)``, vectorised over the last axis.
    confidence : float, optional
        Confidence level (default 0.95).
    n_resamples : int, optional
        Bootstrap resamples (default 9999).
    method : str, optional
        Interval method of :func:`scipy.stats.bootstrap` (default ``"BCa"``).
    expand : bool, optional
        Apply the small-sample expansion (default False).
    rng : numpy.random.Generator, int or None, optional
        Seed or generator of the resampling (default 0: reproducible).

    Returns
    -------
    low, high : float
        The interval bounds, or NaN.
    """
    n = len(samples[0])
    if n < 3:
        return float("nan"), float("nan")
    if expand:
        confidence = expanded_level(confidence, n)
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.bootstrap(
            samples,
            statistic,
            paired=True,
            vectorized=True,
            n_resamples=n_resamples,
            confidence_level=confidence,
            method=method,
            rng=np.random.default_rng(rng),
        )
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    if not (np.isfinite(low) and np.isfinite(high)):
        return float("nan"), float("nan")
    return low, high


def expanded_level(confidence: float, n: int) -> float:
    """The bootstrap level that gives an expanded ``confidence`` interval for ``n`` participants.

    1 - 2 Φ(-sqrt(n / (n - 1)) t_{n-1}(1 - α/2)) with α = 1 - confidence (Hesterberg 2015,
    "What teachers should know about the bootstrap", The American Statistician 69(4)). For 20
    participants a 95 % interval is read at the 96.8 % level.

    Parameters
    ----------
    confidence : float
        The nominal confidence level, in (0, 1).
    n : int
        Number of participants (at least 2).

    Returns
    -------
    float
        The level at which to read the bootstrap interval.
    """
    alpha = 1.0 - confidence
    z = np.sqrt(n / (n - 1)) * stats.t.ppf(1 - alpha / 2, n - 1)
    return float(1 - 2 * stats.norm.sf(z))


@dataclass(frozen=True)
class IntelligibilityScores:
    """Scores of one scoring rule.

    Parameters
    ----------
    scoring : {"syllable", "consonant"}
        The scoring rule.
    per_participant : DataFrame
        :func:`proportion_correct`'s table.
    summary : DataFrame
        One row per SNR x condition: ``snr_db, condition, symbol, n_participants, mean, sd,
        ci_low, ci_high`` (BCa over participants).
    cv : DataFrame
        One row per SNR x synthetic condition: ``snr_db, synthetic, cv`` (eq. 8 from the means),
        ``ci_low, ci_high`` (BCa over participants with all three cells), ``n_participants``,
        ``cv_participant_mean, cv_participant_median, cv_participant_sd`` and ``n_undefined``
        (participants with C_A = 1, whose C_V is undefined).
    cv_participants : DataFrame
        C_V per participant: ``participant, snr_db, synthetic, c_a, c_n, c_s, cv``.
    confidence : float
        Confidence level of the intervals.
    n_resamples : int
        Bootstrap resamples per interval.
    seed : int
        Seed of the bootstrap.
    expanded : bool
        Whether the intervals carry the small-sample expansion (:func:`expanded_level`).
    """

    scoring: str
    per_participant: pd.DataFrame
    summary: pd.DataFrame
    cv: pd.DataFrame
    cv_participants: pd.DataFrame
    confidence: float
    n_resamples: int
    seed: int
    expanded: bool = True

    @property
    def snrs_db(self) -> tuple[float, ...]:
        return tuple(sorted(self.summary["snr_db"].unique().tolist(), reverse=True))

    def table1(self, *, synthetic: str = "synthetic_audio") -> pd.DataFrame:
        """The paper's Table 1: rows SNR (dB), columns C_A, C_N, C_S, C_V (means over participants).

        Missing conditions give NaN columns.
        """
        if synthetic not in SYNTHETIC_CONDITIONS:
            raise AnalysisError(
                f"synthetic must be one of {', '.join(SYNTHETIC_CONDITIONS)}, got {synthetic!r}"
            )
        means = self.summary.pivot(index="snr_db", columns="condition", values="mean")
        table = pd.DataFrame(index=pd.Index(self.snrs_db, name="snr_db"))
        for condition, symbol in (("audio_only", "C_A"), ("natural", "C_N"), (synthetic, "C_S")):
            table[symbol] = means[condition] if condition in means.columns else np.nan
        cv = self.cv[self.cv["synthetic"] == synthetic].set_index("snr_db")["cv"]
        table["C_V"] = cv.reindex(table.index).astype(float)
        return table


def intelligibility_scores(
    responses: Responses,
    *,
    scoring: str = "syllable",
    confidence: float = 0.95,
    n_resamples: int = 9999,
    seed: int = 0,
    expand: bool = True,
) -> IntelligibilityScores:
    """C_A, C_N, C_S (means, sds, BCa intervals) and C_V per SNR (see the module docstring).

    Parameters
    ----------
    responses : validated responses (:func:`analysis.responses.load_responses`)
    scoring : ``"syllable"`` (whole label) or ``"consonant"`` (consonant part only)
    confidence : confidence level of the bootstrap intervals
    n_resamples : bootstrap resamples per interval
    seed : seed of the bootstrap (the intervals are reproducible)
    expand : widen the BCa intervals for the number of participants (:func:`expanded_level`);
        without it, 95 % BCa intervals of C_V cover 93 % with 20 participants and 90 % with 10
        (``benchmarks/cv_coverage.py``)

    Returns
    -------
    IntelligibilityScores
        Per-participant scores, the per-SNR summary and C_V.

    Raises
    ------
    AnalysisError
        If ``confidence`` is not in (0, 1), ``n_resamples`` is below 100, or ``scoring`` is
        invalid for these responses.
    """
    if not 0 < confidence < 1:
        raise AnalysisError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 100:
        raise AnalysisError(f"n_resamples must be at least 100, got {n_resamples}")
    per = proportion_correct(responses, scoring=scoring)
    wide = per.pivot_table(
        index=["snr_db", "participant"], columns="condition", values="p_correct", observed=True
    )
    rows = []
    for (snr, condition), cell in per.groupby(["snr_db", "condition"], sort=False):
        p = cell["p_correct"].to_numpy()
        low, high = bootstrap_ci(
            (p,), _mean, confidence=confidence, n_resamples=n_resamples, expand=expand, rng=seed
        )
        rows.append(
            {
                "snr_db": snr,
                "condition": condition,
                "symbol": SYMBOLS[condition],
                "n_participants": len(p),
                "mean": float(p.mean()),
                "sd": float(p.std(ddof=1)) if len(p) > 1 else float("nan"),
                "ci_low": low,
                "ci_high": high,
            }
        )
    summary = pd.DataFrame(rows)
    order = {c: i for i, c in enumerate(CONDITIONS)}
    summary = summary.sort_values(
        ["snr_db", "condition"], key=lambda s: s.map(order) if s.name == "condition" else -s
    ).reset_index(drop=True)

    cv_rows, cvp_rows = [], []
    snrs = sorted(per["snr_db"].unique().tolist(), reverse=True)
    for snr in snrs:
        cell = wide.loc[snr]
        for synthetic in SYNTHETIC_CONDITIONS:
            needed = ["audio_only", "natural", synthetic]
            if not all(c in cell.columns for c in needed):
                continue
            complete = cell[needed].dropna()
            if len(complete) < len(cell[needed].dropna(how="all")):
                _log.info(
                    "SNR %g dB, %s: %d participant(s) lack a cell and are left out of C_V",
                    snr,
                    synthetic,
                    len(cell) - len(complete),
                )
            if complete.empty:
                continue
            a, n, s = (complete[c].to_numpy() for c in needed)
            cv = float(_cv_of_means(a, n, s))
            low, high = bootstrap_ci(
                (a, n, s),
                _cv_of_means,
                confidence=confidence,
                n_resamples=n_resamples,
                expand=expand,
                rng=seed,
            )
            cv_p = visual_contribution(c_a=a, c_n=n, c_s=s)
            defined = cv_p[np.isfinite(cv_p)]
            cv_rows.append(
                {
                    "snr_db": snr,
                    "synthetic": synthetic,
                    "cv": cv,
                    "ci_low": low,
                    "ci_high": high,
                    "n_participants": len(complete),
                    "cv_participant_mean": float(defined.mean()) if len(defined) else np.nan,
                    "cv_participant_median": float(np.median(defined)) if len(defined) else np.nan,
                    "cv_participant_sd": float(defined.std(ddof=1)) if len(defined) > 1 else np.nan,
                    "n_undefined": int(len(cv_p) - len(defined)),
                }
            )
            for participant, ai, ni, si, ci in zip(complete.index, a, n, s, cv_p, strict=True):
                cvp_rows.append(
                    {
                        "participant": participant,
                        "snr_db": snr,
                        "synthetic": synthetic,
                        "c_a": ai,
                        "c_n": ni,
                        "c_s": si,
                        "cv": float(ci),
                    }
                )
    cv_columns = [
        "snr_db",
        "synthetic",
        "cv",
        "ci_low",
        "ci_high",
        "n_participants",
        "cv_participant_mean",
        "cv_participant_median",
        "cv_participant_sd",
        "n_undefined",
    ]
    return IntelligibilityScores(
        scoring=scoring,
        per_participant=per,
        summary=summary,
        cv=pd.DataFrame(cv_rows, columns=cv_columns),
        cv_participants=pd.DataFrame(
            cvp_rows, columns=["participant", "snr_db", "synthetic", "c_a", "c_n", "c_s", "cv"]
        ),
        confidence=confidence,
        n_resamples=n_resamples,
        seed=seed,
        expanded=expand,
    )
