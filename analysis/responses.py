"""Reading and validating perceptual-test responses (a plain CSV or the GUI's SQLite store).

One trial per row. Required columns: ``participant, condition, snr_db, stimulus_label, response``;
optional: ``session, trial, rt_ms, token, stimulus_id, role, correct, mode, clip_onset_ms`` (the
columns of the store's CSV export, see ``docs/formats.md``). Conditions are ``audio_only,
natural, synthetic_audio, synthetic_true``. Rows whose ``role`` is ``practice`` are dropped;
correctness is recomputed from the labels (a stored ``correct`` that disagrees is logged). Every
problem raises :class:`~analysis.errors.AnalysisError` naming the file, the column and the row (CSV:
the line number in the file, header = line 1).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from perceptual.phonetics import LabelSet, label_set_names, named_label_set
from perceptual.vocabulary import CONDITIONS

__all__ = [
    "CONDITIONS",
    "REQUIRED_COLUMNS",
    "OPTIONAL_COLUMNS",
    "Responses",
    "load_responses",
    "responses_from_frame",
    "resolve_label_set",
]

_log = logging.getLogger(__name__)

#: The four conditions of the paper's protocol, in display order.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "participant",
    "condition",
    "snr_db",
    "stimulus_label",
    "response",
)
OPTIONAL_COLUMNS: tuple[str, ...] = (
    "session",
    "trial",
    "rt_ms",
    "token",
    "stimulus_id",
    "role",
    "correct",
)
_ROLES = ("main", "practice")
_MAX_LISTED = 5


@dataclass(frozen=True)
class Responses:
    """Validated main-trial responses.

    Parameters
    ----------
    trials : DataFrame
        One row per main trial with the columns ``participant`` (str), ``condition`` (categorical,
        :data:`CONDITIONS` order), ``snr_db`` (float), ``stimulus_label``, ``response`` (str),
        ``item`` (the token if given, else the stimulus label), ``correct`` (bool) and, when the
        labels split into consonant + vowel, ``stimulus_consonant``, ``response_consonant``,
        ``correct_consonant``, ``stimulus_vowel``, ``response_vowel``; plus any optional column
        present in the input (``trial``, ``rt_ms``...).
    labels : LabelSet
        The response set the responses were checked against.
    source : str
        Where the responses came from (a file name).
    n_practice : int
        Practice rows dropped.
    """

    trials: pd.DataFrame
    labels: LabelSet
    source: str
    n_practice: int = 0

    @property
    def participants(self) -> tuple[str, ...]:
        return tuple(sorted(self.trials["participant"].unique()))

    @property
    def conditions(self) -> tuple[str, ...]:
        present = set(self.trials["condition"].astype(str))
        return tuple(c for c in CONDITIONS if c in present)

    @property
    def snrs_db(self) -> tuple[float, ...]:
        """The SNRs present, from the highest (easiest) to the lowest."""
        return tuple(sorted(self.trials["snr_db"].unique().tolist(), reverse=True))


def _where(source: str, rows: Sequence[str], column: str | None = None) -> str:
    listed = ", ".join(rows[:_MAX_LISTED])
    more = f" and {len(rows) - _MAX_LISTED} more" if len(rows) > _MAX_LISTED else ""
    col = f", column {column!r}" if column else ""
    return f"{source}{col}: {listed}{more}"


def resolve_label_set(
    labels: LabelSet | str | Iterable[str] | None, *, stimulus_labels: Iterable[str] = ()
) -> LabelSet:
    """Turn ``labels`` into a :class:`LabelSet`.

    ``labels`` may be a LabelSet, an object with a ``labels`` attribute (a protocol's response set),
    a packaged set's name (``"cv27"``), a comma-separated string or an iterable of labels. ``None``
    picks the first packaged set that holds every stimulus label.

    Parameters
    ----------
    labels : LabelSet, str, iterable of str or None
        The response set, in one of the forms above.
    stimulus_labels : iterable of str, optional
        The stimulus labels, used to pick a packaged set when ``labels`` is None.

    Returns
    -------
    LabelSet
        The response set.

    Raises
    ------
    AnalysisError
        If ``labels`` is None and no packaged set holds every stimulus label.
    VocabularyError
        If a name is not a packaged set, or the labels are empty or repeated.
    """
    if isinstance(labels, LabelSet):
        return labels
    if labels is None:
        wanted = set(stimulus_labels)
        for name in label_set_names():
            candidate = named_label_set(name)
            if wanted <= set(candidate.labels):
                return candidate
        shown = ", ".join(sorted(wanted)[:10])
        raise AnalysisError(
            f"cannot infer the response set: the stimulus labels ({shown}) are not all in any "
            f"packaged set ({', '.join(label_set_names())}); give the response set explicitly "
            "(--labels, or --manifest with the stimulus set's manifest)"
        )
    if isinstance(labels, str):
        if "," in labels:
            return LabelSet.from_labels([x.strip() for x in labels.split(",") if x.strip()])
        return named_label_set(labels)
    inner = getattr(labels, "labels", None)
    if inner is not None:
        return LabelSet.from_labels(inner, name=str(getattr(labels, "name", "")))
    return LabelSet.from_labels(labels)


def _is_sqlite(path: Path) -> bool:
    with open(path, "rb") as fh:
        return fh.read(16) == b"SQLite format 3\x00"


def _read_csv(path: Path) -> tuple[pd.DataFrame, list[str]]:
    try:
        frame = pd.read_csv(
            path,
            dtype=str,
            keep_default_na=False,
            encoding="utf-8-sig",
            skipinitialspace=True,
        )
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"{path}: not a readable CSV file ({exc})") from None
    except pd.errors.EmptyDataError:
        raise AnalysisError(f"{path}: empty file, expected a CSV with a header row") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    where = [f"line {i + 2}" for i in range(len(frame))]
    return frame, where


def load_responses(
    path: str | os.PathLike[str],
    *,
    labels: LabelSet | str | Iterable[str] | None = None,
    kind: str | None = None,
) -> Responses:
    """Read responses from a CSV file or the GUI's SQLite response store and validate them.

    Parameters
    ----------
    path : path of a ``.csv`` file or of a response store (recognised by its SQLite header)
    labels : the response set (see :func:`resolve_label_set`); by default the store's protocol, or
        the packaged set that holds every stimulus label
    kind : for a store, keep only ``"human"`` or ``"simulated"`` sessions (see
        :func:`analysis.store.read_store`); for a CSV, filters on a ``kind`` column if present

    Raises
    ------
    AnalysisError
        on a missing file, missing columns, unknown conditions, non-numeric SNRs, empty cells or
        responses outside the response set; the message names the file, column and rows.

    Returns
    -------
    Responses
        The validated main trials (practice rows dropped).
    """
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"responses file {path} does not exist")
    if _is_sqlite(path):
        from analysis.store import read_store

        frame, where, store_labels = read_store(path, kind=kind)
        if labels is None and store_labels is not None:
            labels = store_labels
    else:
        frame, where = _read_csv(path)
        if kind is not None:
            if "kind" not in frame.columns:
                raise AnalysisError(f"{path}: --kind {kind} given but the file has no kind column")
            keep = (frame["kind"].astype(str).str.strip() == kind).to_numpy()
            if not keep.any():
                raise AnalysisError(f"{path}: no rows of kind {kind!r}")
            frame = frame.loc[keep].reset_index(drop=True)
            where = [w for w, k in zip(where, keep, strict=True) if k]
    return responses_from_frame(frame, labels=labels, source=str(path), where=where)


def _require_text(frame: pd.DataFrame, column: str, where: Sequence[str], source: str) -> pd.Series:
    values = frame[column].astype("string").str.strip()
    empty = values.isna() | (values == "")
    if empty.any():
        rows = [where[i] for i in np.flatnonzero(empty.to_numpy())]
        raise AnalysisError(f"empty {column} in {_where(source, rows, column)}")
    return values.astype(str)


def _to_float(
    frame: pd.DataFrame, column: str, where: Sequence[str], source: str, *, allow_empty: bool
) -> pd.Series:
    raw = frame[column]
    text = raw.astype("string").str.strip() if not pd.api.types.is_numeric_dtype(raw) else None
    if text is not None:
        empty = text.isna() | (text == "")
        values = pd.to_numeric(text.where(~empty), errors="coerce")
        bad = values.isna() & ~empty
    else:
        values = raw.astype(float)
        empty = values.isna()
        bad = pd.Series(False, index=raw.index)
    if bad.any():
        rows = [f"{where[i]} ({raw.iloc[i]!r})" for i in np.flatnonzero(bad.to_numpy())]
        raise AnalysisError(f"expected a number in {_where(source, rows, column)}")
    if empty.any() and not allow_empty:
        rows = [where[i] for i in np.flatnonzero(empty.to_numpy())]
        raise AnalysisError(f"empty {column} in {_where(source, rows, column)}")
    return values.astype(float)


def responses_from_frame(
    frame: pd.DataFrame,
    *,
    labels: LabelSet | str | Iterable[str] | None = None,
    source: str = "<responses>",
    where: Sequence[str] | None = None,
) -> Responses:
    """Validate a table of responses (one trial per row) and add the derived columns.

    ``where`` names each row in error messages (defaults to ``row 1, row 2...``).

    Parameters
    ----------
    frame : pandas.DataFrame
        One trial per row, with at least the columns :data:`REQUIRED_COLUMNS`.
    labels : LabelSet, str, iterable of str or None, optional
        The response set (see :func:`resolve_label_set`).
    source : str, optional
        Where the table came from, for messages.
    where : sequence of str or None, optional
        A name per row, for messages.

    Returns
    -------
    Responses
        The validated main trials (practice rows dropped).

    Raises
    ------
    AnalysisError
        On missing columns, no (main) trials, unknown roles or conditions, non-numeric SNRs,
        empty cells, or labels outside the response set.
    """
    frame = frame.reset_index(drop=True)
    if where is None:
        where = [f"row {i + 1}" for i in range(len(frame))]
    missing = [c for c in REQUIRED_COLUMNS if c not in frame.columns]
    if missing:
        raise AnalysisError(
            f"{source}: missing column(s) {', '.join(missing)}; expected at least "
            f"{', '.join(REQUIRED_COLUMNS)} (found {', '.join(map(str, frame.columns)) or 'none'})"
        )
    if len(frame) == 0:
        raise AnalysisError(f"{source}: no trials (the table has a header but no rows)")

    n_practice = 0
    keep = np.ones(len(frame), dtype=bool)
    if "role" in frame.columns:
        role = frame["role"].astype("string").str.strip().fillna("").replace("", "main")
        bad = ~role.isin(_ROLES)
        if bad.any():
            rows = [f"{where[i]} ({role.iloc[i]!r})" for i in np.flatnonzero(bad.to_numpy())]
            raise AnalysisError(f"expected role main or practice in {_where(source, rows, 'role')}")
        keep = (role == "main").to_numpy()
        n_practice = int((~keep).sum())
        if not keep.any():
            raise AnalysisError(f"{source}: only practice trials, no main trials to analyse")
    frame = frame.loc[keep].reset_index(drop=True)
    where = [w for w, k in zip(where, keep, strict=True) if k]
    out = pd.DataFrame(index=frame.index)

    out["participant"] = _require_text(frame, "participant", where, source)
    condition = _require_text(frame, "condition", where, source)
    unknown = ~condition.isin(CONDITIONS)
    if unknown.any():
        rows = [f"{where[i]} ({condition.iloc[i]!r})" for i in np.flatnonzero(unknown.to_numpy())]
        raise AnalysisError(
            f"unknown condition in {_where(source, rows, 'condition')}; expected one of "
            f"{', '.join(CONDITIONS)}"
        )
    out["condition"] = pd.Categorical(condition, categories=CONDITIONS)
    out["snr_db"] = _to_float(frame, "snr_db", where, source, allow_empty=False)
    stim = _require_text(frame, "stimulus_label", where, source)
    resp = _require_text(frame, "response", where, source)
    out["stimulus_label"] = stim
    out["response"] = resp

    label_set = resolve_label_set(labels, stimulus_labels=stim.unique())
    for column, values in (("stimulus_label", stim), ("response", resp)):
        outside = ~values.isin(label_set.labels)
        if outside.any():
            rows = [f"{where[i]} ({values.iloc[i]!r})" for i in np.flatnonzero(outside.to_numpy())]
            shown = ", ".join(label_set.labels[:12]) + (
                " ..." if len(label_set.labels) > 12 else ""
            )
            raise AnalysisError(
                f"{column} outside the response set {label_set.name or ''} ({shown}) in "
                f"{_where(source, rows, column)}"
            )

    for column in ("session", "token", "stimulus_id", "mode"):
        if column in frame.columns:
            out[column] = frame[column].astype("string").str.strip().fillna("").astype(str)
    for column in ("trial", "rt_ms", "clip_onset_ms"):
        if column in frame.columns:
            out[column] = _to_float(frame, column, where, source, allow_empty=True)
    if "token" in out.columns and (out["token"] != "").all():
        out["item"] = out["token"]
    else:
        out["item"] = out["stimulus_label"]

    out["correct"] = (out["stimulus_label"] == out["response"]).to_numpy()
    if "correct" in frame.columns:
        stored = frame["correct"].astype("string").str.strip().str.lower()
        stored_bool = stored.map({"1": True, "true": True, "0": False, "false": False})
        differs = stored_bool.notna() & (stored_bool != out["correct"])
        if differs.any():
            _log.warning(
                "%s: the stored 'correct' disagrees with response == stimulus_label in %d rows "
                "(first: %s); using the labels",
                source,
                int(differs.sum()),
                where[int(np.flatnonzero(differs.to_numpy())[0])],
            )

    if label_set.splits:
        out["stimulus_consonant"] = stim.map(label_set.consonant).astype(str)
        out["response_consonant"] = resp.map(label_set.consonant).astype(str)
        out["correct_consonant"] = (
            out["stimulus_consonant"] == out["response_consonant"]
        ).to_numpy()
        if label_set.has_vowels:
            out["stimulus_vowel"] = stim.map(label_set.vowel).astype(str)
            out["response_vowel"] = resp.map(label_set.vowel).astype(str)

    return Responses(trials=out, labels=label_set, source=source, n_practice=n_practice)
