"""Simulated perceptual-test responses with a known truth (for tests, power and coverage studies).

The generative model is a logistic mixed model: for participant p, item i, condition c and SNR s,

    logit P(correct) = beta[c, s] + u_p + w_pc + v_i,   u_p ~ N(0, sd_participant²),
                       w_pc ~ N(0, sd_participant_condition²),  v_i ~ N(0, sd_item²).

``beta`` is solved so that the *expected* score of every cell (the mean over the drawn items of
the participant-population average of P(correct), integrated by Gauss-Hermite quadrature) equals
the requested score. So the truth of a simulation is exact: ``truth.scores`` are the population
means C_A, C_N, C_S for this item set and ``truth.cv`` their eq. (8) values. Wrong answers are drawn
among the other labels with weights that grow with the phonetic features they share with the
stimulus (and, in the visual conditions, with its viseme class), and mostly change the consonant,
so confusion matrices look like speech confusions rather than noise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import optimize, special

from analysis.errors import AnalysisError
from analysis.intelligibility import SYNTHETIC_CONDITIONS, visual_contribution
from analysis.responses import CONDITIONS
from perceptual.phonetics import LabelSet, named_label_set, phonetic_table

__all__ = ["PAPER_TABLE1", "SimulationTruth", "simulate_responses"]

#: The paper's Table 1 scores (C_A, C_N, C_S) by SNR; synthetic_true is set equal to C_S
#: ("almost indistinguishable", section 6.2).
PAPER_TABLE1: Mapping[float, Mapping[str, float]] = {
    -10.0: {
        "audio_only": 0.5704,
        "natural": 0.8426,
        "synthetic_audio": 0.7071,
        "synthetic_true": 0.7071,
    },
    -15.0: {
        "audio_only": 0.4852,
        "natural": 0.7944,
        "synthetic_audio": 0.6431,
        "synthetic_true": 0.6431,
    },
    -20.0: {
        "audio_only": 0.3704,
        "natural": 0.7389,
        "synthetic_audio": 0.5919,
        "synthetic_true": 0.5919,
    },
}

_GH_X, _GH_W = np.polynomial.hermite_e.hermegauss(40)
_GH_W = _GH_W / _GH_W.sum()


@dataclass(frozen=True)
class SimulationTruth:
    """The truth behind a simulation.

    Parameters
    ----------
    scores : DataFrame, index snr_db, columns conditions
        Expected proportion correct (population of participants; over this item set, or over the
        population of items with ``item_population=True``).
    cv : DataFrame, index snr_db, columns synthetic conditions
        eq. (8) of ``scores``.
    beta : DataFrame, index snr_db, columns conditions
        Cell logits of the generative model.
    item_effects : Mapping[str, float]
        Label -> its item effect v_i (logit scale).
    participant_effects : Mapping[str, float]
        Participant -> its effect u_p (logit scale).
    """

    scores: pd.DataFrame
    cv: pd.DataFrame
    beta: pd.DataFrame
    item_effects: Mapping[str, float]
    participant_effects: Mapping[str, float]


def _expected_score(beta: float, item_effects: np.ndarray, sd_total: float) -> float:
    eta = beta + item_effects[:, None] + sd_total * _GH_X[None, :]
    return float((special.expit(eta) @ _GH_W).mean())


def _solve_beta(target: float, item_effects: np.ndarray, sd_total: float) -> float:
    if not 0 < target < 1:
        raise AnalysisError(f"simulated scores must be in (0, 1), got {target}")
    return float(
        optimize.brentq(
            lambda b: _expected_score(b, item_effects, sd_total) - target, -30, 30, xtol=1e-12
        )
    )


#: Of the wrong answers to a CV syllable: how many change only the consonant, only the vowel,
#: both (vowels survive noise far better than consonants).
_ERROR_TYPES = {"consonant": 0.8, "vowel": 0.1, "both": 0.1}


def _confusion_weights(labels: LabelSet, visual: bool, sharpness: float) -> np.ndarray:
    """Row-stochastic matrix over labels for *wrong* answers (zero diagonal).

    A wrong consonant is drawn with weight exp(sharpness x (shared voicing/place/manner + 2 if
    the viseme class is shared and the face is visible)); a wrong vowel uniformly. Labels that do
    not split into consonant + vowel are confused uniformly.
    """
    table = phonetic_table()
    n = len(labels.labels)
    if not labels.splits:
        weights = np.ones((n, n)) - np.eye(n)
        return weights / weights.sum(axis=1, keepdims=True)
    consonants, vowels = labels.consonant, labels.vowel
    weights = np.zeros((n, n))
    for i, a in enumerate(labels.labels):
        fa = table.consonants[consonants[a]]
        raw = {}
        for j, b in enumerate(labels.labels):
            if i == j:
                continue
            cons_changed = consonants[a] != consonants[b]
            vowel_changed = vowels[a] != vowels[b]
            kind = (
                "both"
                if cons_changed and vowel_changed
                else ("consonant" if cons_changed else "vowel")
            )
            w = 1.0
            if cons_changed:
                fb = table.consonants[consonants[b]]
                score = sum(fa[f] == fb[f] for f in ("voicing", "place", "manner"))
                if visual and fa["viseme"] == fb["viseme"]:
                    score += 2.0
                w = float(np.exp(sharpness * score))
            raw[j] = (kind, w)
        totals = {k: sum(w for kind, w in raw.values() if kind == k) for k in _ERROR_TYPES}
        present = {k: p for k, p in _ERROR_TYPES.items() if totals[k] > 0}
        norm = sum(present.values())
        for j, (kind, w) in raw.items():
            weights[i, j] = present[kind] / norm * w / totals[kind]
    return weights


def simulate_responses(
    *,
    n_participants: int = 20,
    labels: LabelSet | None = None,
    scores: Mapping[float, Mapping[str, float]] = PAPER_TABLE1,
    conditions: Sequence[str] = CONDITIONS,
    repetitions: int = 1,
    sd_participant: float = 0.5,
    sd_participant_condition: float = 0.3,
    sd_item: float = 0.5,
    item_effects: Mapping[str, float] | None = None,
    sharpness: float = 1.0,
    item_population: bool = False,
    rng: np.random.Generator | int | None = None,
) -> tuple[pd.DataFrame, SimulationTruth]:
    """Simulate a full perceptual test (every participant sees every label x condition x SNR).

    Parameters
    ----------
    n_participants : number of simulated participants
    labels : response set (default: the paper's 27 syllables)
    scores : mapping SNR -> condition -> expected proportion correct (default: the paper's Table 1)
    conditions : conditions to simulate (each must be in ``scores``)
    repetitions : presentations of each label per condition x SNR
    sd_participant, sd_participant_condition, sd_item : random-effect SDs on the logit scale
    item_effects : fixed item effects (label -> logit shift) instead of drawing them
    sharpness : how strongly wrong answers prefer phonetically similar labels (0 = uniform)
    item_population : if True, ``scores`` are the expected scores over the *population* of items
        (v_i ~ N(0, sd_item²)) rather than over the drawn items, and ``truth.scores`` are those
        population values (use it to ask whether an analysis generalises to new items)
    rng : seed or generator

    Returns
    -------
    trials : DataFrame with the CSV columns (``participant``, ``session``, ``trial``,
        ``condition``, ``snr_db``, ``stimulus_label``, ``response``, ``correct``, ``rt_ms``,
        ``token``, ``stimulus_id``, ``role``), in presentation order
    truth : :class:`SimulationTruth`
    """
    if n_participants < 1 or repetitions < 1:
        raise AnalysisError(
            f"n_participants and repetitions must be >= 1, got {n_participants} and {repetitions}"
        )
    rng = np.random.default_rng(rng)
    labels = labels or named_label_set("cv27")
    snrs = sorted(scores, reverse=True)
    for snr in snrs:
        for c in conditions:
            if c not in CONDITIONS:
                raise AnalysisError(f"unknown condition {c!r}; expected one of {CONDITIONS}")
            if c not in scores[snr]:
                raise AnalysisError(f"scores[{snr}] has no {c!r}")
    n_items = len(labels.labels)
    if item_effects is None:
        v = rng.normal(0.0, sd_item, n_items)
    else:
        v = np.array([float(item_effects[x]) for x in labels.labels])
    sd_total = float(np.hypot(sd_participant, sd_participant_condition))
    if item_population:
        # u + w + v is normal: the population expectation is a single quadrature with the total SD
        zero, sd_solve = np.zeros(1), float(np.hypot(sd_total, sd_item))
    else:
        zero, sd_solve = v, sd_total
    beta = pd.DataFrame(
        {c: [_solve_beta(scores[s][c], zero, sd_solve) for s in snrs] for c in conditions},
        index=pd.Index([float(s) for s in snrs], name="snr_db"),
    )
    truth_scores = pd.DataFrame(
        {c: [float(scores[s][c]) for s in snrs] for c in conditions}, index=beta.index
    )
    cv = pd.DataFrame(index=beta.index)
    for synthetic in SYNTHETIC_CONDITIONS:
        if {"audio_only", "natural", synthetic} <= set(conditions):
            cv[synthetic] = visual_contribution(
                c_a=truth_scores["audio_only"],
                c_n=truth_scores["natural"],
                c_s=truth_scores[synthetic],
            )
    participants = [f"P{k + 1:02d}" for k in range(n_participants)]
    u = rng.normal(0.0, sd_participant, n_participants)
    w = rng.normal(0.0, sd_participant_condition, (n_participants, len(conditions)))

    # The full design, one row per presentation, shuffled per participant.
    grid = np.array(
        np.meshgrid(
            np.arange(len(conditions)),
            np.arange(len(snrs)),
            np.arange(n_items),
            np.arange(repetitions),
            indexing="ij",
        )
    ).reshape(4, -1)
    n_design = grid.shape[1]
    order = np.argsort(rng.random((n_participants, n_design)), axis=1)
    design = grid[:, order]  # (4, P, n_design)
    ci, si, ii = design[0], design[1], design[2]
    pi = np.repeat(np.arange(n_participants)[:, None], n_design, axis=1)
    eta = beta.to_numpy()[si, ci] + u[pi] + w[pi, ci] + v[ii]
    correct = rng.random(eta.shape) < special.expit(eta)

    visual = np.array([c != "audio_only" for c in conditions])
    wrong = {
        flag: np.cumsum(_confusion_weights(labels, flag, sharpness), axis=1)
        for flag in (False, True)
    }
    response_idx = ii.copy()
    draws = rng.random(eta.shape)
    for flag in (False, True):
        mask = (~correct) & (visual[ci] == flag)
        cum = wrong[flag][ii[mask]]
        response_idx[mask] = (cum < draws[mask][:, None]).sum(axis=1).clip(max=n_items - 1)
    label_arr = np.array(labels.labels, dtype=object)
    cond_arr = np.array(conditions, dtype=object)
    snr_arr = np.array([float(s) for s in snrs])
    rt = rng.lognormal(np.log(1400.0), 0.35, eta.shape)
    frame = pd.DataFrame(
        {
            "participant": np.array(participants, dtype=object)[pi].ravel(),
            "session": "1",
            "trial": np.tile(np.arange(1, n_design + 1), n_participants),
            "condition": cond_arr[ci].ravel(),
            "snr_db": snr_arr[si].ravel(),
            "stimulus_label": label_arr[ii].ravel(),
            "response": label_arr[response_idx].ravel(),
            "correct": (ii == response_idx).ravel().astype(int),
            "rt_ms": np.round(rt.ravel(), 1),
            "token": label_arr[ii].ravel(),
            "stimulus_id": [
                f"{c}_{int(s)}_{lab}"
                for c, s, lab in zip(
                    cond_arr[ci].ravel(), snr_arr[si].ravel(), label_arr[ii].ravel(), strict=True
                )
            ],
            "role": "main",
        }
    )
    truth = SimulationTruth(
        scores=truth_scores,
        cv=cv,
        beta=beta,
        item_effects=dict(zip(labels.labels, v.tolist(), strict=True)),
        participant_effects=dict(zip(participants, u.tolist(), strict=True)),
    )
    return frame, truth
