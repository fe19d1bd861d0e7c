"""Confusion matrices, information transmitted per phonetic feature, viseme-class accuracy.

Confusion matrices count stimulus (rows) against response (columns), pooled over participants, per
condition x SNR. Information transmitted follows Miller & Nicely (1955): the consonant confusion
matrix is collapsed onto the classes of a feature (voicing, place, manner, viseme) and

    T(x; y) = sum_ij p_ij log2(p_ij / (p_i p_j)),    relative transmission = T(x; y) / H(x),

with x the stimulus class, y the response class and H(x) the stimulus-class entropy (the most that
can be transmitted). The estimates are the plug-in (maximum-likelihood) ones Miller & Nicely used;
they are biased upwards by about (r - 1)(c - 1) / (2 n ln 2) bits for an r x c matrix of n trials,
which ``bias_bits`` reports so that small cells can be judged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from analysis.responses import CONDITIONS, Responses
from perceptual.phonetics import FEATURES, phonetic_table

__all__ = [
    "LEVELS",
    "confusion_matrix",
    "confusion_matrices",
    "transmitted_information",
    "feature_scores",
]

#: What a confusion matrix can be built over.
LEVELS: tuple[str, ...] = ("syllable", "consonant", "vowel", *FEATURES)


def transmitted_information(counts) -> tuple[float, float, float]:
    """Information transmitted by a confusion matrix (Miller & Nicely 1955).

    Parameters
    ----------
    counts : array_like, shape (n_stimulus_classes, n_response_classes)
        Non-negative counts, stimulus classes in rows.

    Returns
    -------
    t_bits : float
        Mutual information between stimulus and response, in bits.
    h_bits : float
        Entropy of the stimulus classes, in bits.
    relative : float
        ``t_bits / h_bits`` (NaN when only one stimulus class occurs).
    """
    counts = np.asarray(counts, dtype=float)
    if counts.ndim != 2:
        raise AnalysisError(f"counts must be a 2-D matrix, got shape {counts.shape}")
    if (counts < 0).any() or not np.isfinite(counts).all():
        raise AnalysisError("counts must be finite and non-negative")
    n = counts.sum()
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    p = counts / n
    px = p.sum(axis=1)
    py = p.sum(axis=0)
    nz = p > 0
    t = float(np.sum(p[nz] * np.log2(p[nz] / np.outer(px, py)[nz])))
    h = float(-np.sum(px[px > 0] * np.log2(px[px > 0])))
    t = max(t, 0.0)  # rounding can give -1e-17
    relative = t / h if h > 0 else float("nan")
    return t, h, relative


def _level_columns(responses: Responses, level: str) -> tuple[pd.Series, pd.Series, list[str]]:
    trials = responses.trials
    labels = responses.labels
    if level not in LEVELS:
        raise AnalysisError(f"level must be one of {', '.join(LEVELS)}, got {level!r}")
    if level == "syllable":
        return trials["stimulus_label"], trials["response"], list(labels.labels)
    if not labels.splits:
        raise AnalysisError(
            f"confusions by {level} need labels that split into consonant + vowel; the response "
            f"set of {responses.source} does not"
        )
    if level == "vowel":
        if not labels.has_vowels:
            raise AnalysisError(f"the response set of {responses.source} has no vowels")
        return trials["stimulus_vowel"], trials["response_vowel"], list(labels.vowels)
    stim, resp = trials["stimulus_consonant"], trials["response_consonant"]
    if level == "consonant":
        return stim, resp, list(labels.consonants)
    mapping = labels.feature_of(level)
    classes = [v for v in phonetic_table().features[level] if v in set(mapping.values())]
    return stim.map(mapping), resp.map(mapping), classes


def confusion_matrix(
    responses: Responses,
    *,
    level: str = "consonant",
    condition: str | None = None,
    snr_db: float | None = None,
) -> pd.DataFrame:
    """Counts of stimulus (rows) x response (columns) at ``level``, pooled over participants.

    ``condition`` and ``snr_db`` select trials (None: all). Rows and columns list every class of
    the response set in its order, including classes never presented or never answered.

    Parameters
    ----------
    responses : Responses
        Validated responses.
    level : str, optional
        One of :data:`LEVELS` (default ``"consonant"``).
    condition : str or None, optional
        Only trials of this condition.
    snr_db : float or None, optional
        Only trials at this SNR, in dB.

    Returns
    -------
    pandas.DataFrame
        Integer counts, index ``stimulus`` and columns ``response``, both the classes of
        ``level``.

    Raises
    ------
    AnalysisError
        If ``level`` or ``condition`` is unknown, or ``level`` needs labels that split into
        consonant + vowel (or have vowels) and these do not.
    """
    stim, resp, classes = _level_columns(responses, level)
    mask = np.ones(len(stim), dtype=bool)
    trials = responses.trials
    if condition is not None:
        if condition not in CONDITIONS:
            raise AnalysisError(f"unknown condition {condition!r}; expected one of {CONDITIONS}")
        mask &= (trials["condition"] == condition).to_numpy()
    if snr_db is not None:
        mask &= (trials["snr_db"] == float(snr_db)).to_numpy()
    index = {c: i for i, c in enumerate(classes)}
    si = stim[mask].map(index).to_numpy(dtype=int)
    ri = resp[mask].map(index).to_numpy(dtype=int)
    counts = np.zeros((len(classes), len(classes)), dtype=int)
    np.add.at(counts, (si, ri), 1)
    return pd.DataFrame(
        counts,
        index=pd.Index(classes, name="stimulus"),
        columns=pd.Index(classes, name="response"),
    )


def confusion_matrices(
    responses: Responses, *, level: str = "consonant"
) -> dict[tuple[str, float], pd.DataFrame]:
    """:func:`confusion_matrix` for every condition x SNR present, keyed ``(condition, snr_db)``.

    Parameters
    ----------
    responses : Responses
        Validated responses.
    level : str, optional
        One of :data:`LEVELS` (default ``"consonant"``).

    Returns
    -------
    dict
        ``(condition, snr_db)`` -> counts as :func:`confusion_matrix`.

    Raises
    ------
    AnalysisError
        As :func:`confusion_matrix`.
    """
    return {
        (condition, snr): confusion_matrix(responses, level=level, condition=condition, snr_db=snr)
        for condition in responses.conditions
        for snr in responses.snrs_db
    }


def feature_scores(responses: Responses, *, levels: Sequence[str] | None = None) -> pd.DataFrame:
    """Accuracy and information transmitted per condition x SNR x level.

    ``levels`` defaults to consonant, vowel (when the labels have vowels) and the features
    voicing, place, manner, viseme.

    Parameters
    ----------
    responses : Responses
        Validated responses whose labels split into consonant + vowel.
    levels : sequence of str or None, optional
        Levels of :data:`LEVELS` to score; None: the default above.

    Returns
    -------
    DataFrame
        Columns ``condition``, ``snr_db``, ``level``, ``n_trials``, ``accuracy``, ``chance``,
        ``t_bits``, ``h_bits``, ``relative``, ``bias_bits``. ``accuracy`` is the proportion of
        trials whose response falls in the stimulus's class (for ``viseme``: viseme-class
        accuracy); ``chance`` is the accuracy of a guesser who answers uniformly over the
        response set.

    Raises
    ------
    AnalysisError
        If the labels do not split into consonant + vowel, or a level is invalid.
    """
    if not responses.labels.splits:
        raise AnalysisError(
            f"feature scores need labels that split into consonant + vowel; the response set of "
            f"{responses.source} does not"
        )
    if levels is None:
        levels = ("consonant", *(("vowel",) if responses.labels.has_vowels else ()), *FEATURES)
    rows = []
    for level in levels:
        # Chance: probability that a uniformly random label falls in the stimulus's class,
        # averaged over the presented stimuli.
        _, _, classes = _level_columns(responses, level)
        class_of_label = _class_of_labels(responses, level)
        share = pd.Series(list(class_of_label.values())).value_counts(normalize=True)
        for condition in responses.conditions:
            for snr in responses.snrs_db:
                counts = confusion_matrix(responses, level=level, condition=condition, snr_db=snr)
                values = counts.to_numpy()
                n = int(values.sum())
                if n == 0:
                    continue
                t, h, rel = transmitted_information(values)
                presented = values.sum(axis=1)
                chance = float(np.sum(presented * share.reindex(classes).fillna(0).to_numpy()) / n)
                r_used = int((values.sum(axis=1) > 0).sum())
                c_used = int((values.sum(axis=0) > 0).sum())
                rows.append(
                    {
                        "condition": condition,
                        "snr_db": snr,
                        "level": level,
                        "n_trials": n,
                        "accuracy": float(np.trace(values) / n),
                        "chance": chance,
                        "t_bits": t,
                        "h_bits": h,
                        "relative": rel,
                        "bias_bits": (r_used - 1) * (c_used - 1) / (2 * n * np.log(2)),
                    }
                )
    return pd.DataFrame(rows)


def _class_of_labels(responses: Responses, level: str) -> dict[str, str]:
    labels = responses.labels
    if level == "syllable":
        return {x: x for x in labels.labels}
    if level == "consonant":
        return {x: labels.consonant[x] for x in labels.labels}
    if level == "vowel":
        return {x: labels.vowel[x] for x in labels.labels}
    mapping = labels.feature_of(level)
    return {x: mapping[labels.consonant[x]] for x in labels.labels}
