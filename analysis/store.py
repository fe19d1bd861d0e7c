"""Reading the GUI's response store (SQLite) by its documented schema, read-only.

The store (``perceptual.store``, ``docs/experiment.md``) has the tables ``meta`` (``format`` =
``avhead-responses``, ``version`` = 1 or 2), ``sessions`` (one per participant: protocol name and
hash, response labels as a JSON list, ``kind`` human / simulated, ``mode`` lab / online from
version 2, status), ``trials`` (the planned
trials: role, condition, snr_db, stimulus_id, stimulus_label, token) and ``responses`` (one per
answered trial: response, correct, rt_ms, clip_onset_ms). Analysis reads the file with
:mod:`sqlite3` in read-only mode (``mode=ro``): it never writes to, locks or imports the GUI's
code, so a report can
be built while an experiment is running.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pandas as pd

from analysis.errors import AnalysisError
from avhead.validation import check_option
from perceptual.phonetics import LabelSet
from perceptual.vocabulary import KINDS, STORE_FORMAT, STORE_READABLE_VERSIONS, STORE_VERSION

__all__ = [
    "read_store",
    "read_presentation",
    "presentation_rows",
    "STORE_FORMAT",
    "STORE_VERSION",
    "KINDS",
]


_SQL = """
SELECT s.participant, s.session, s.kind, s.stimuli_sha256, t.trial, t.role, t.condition, t.snr_db,
       t.stimulus_id, t.token, t.stimulus_label, r.response, r.correct, r.rt_ms,
       r.clip_onset_ms, {mode} AS mode
FROM trials t
JOIN sessions s ON s.session = t.session
JOIN responses r ON r.session = t.session AND r.trial = t.trial
ORDER BY s.created_utc, s.session, t.trial
"""


def _connect(path: Path) -> sqlite3.Connection:
    try:
        con = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        con.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
    except sqlite3.Error as exc:
        raise AnalysisError(f"response store {path} cannot be opened read-only ({exc})") from None
    return con


def read_store(
    path: str | Path, *, kind: str | None = None
) -> tuple[pd.DataFrame, list[str], LabelSet | None]:
    """Answered trials of a response store.

    Parameters
    ----------
    path : the ``.sqlite`` store
    kind : keep only ``"human"`` or ``"simulated"`` sessions; None keeps all, but refuses a store
        that mixes both (a report should not average people and simulated observers)

    Returns
    -------
    frame : DataFrame, the columns of :data:`analysis.responses.REQUIRED_COLUMNS` plus
        ``session, trial, role, stimulus_id, token, correct, rt_ms, clip_onset_ms, mode``
        (``mode``: ``lab`` or ``online``; ``lab`` for every session of a version-1 store)
    where : list of str, each row's name for error messages (``session S trial N``)
    labels : the sessions' response set (None when the store has no sessions)

    Raises
    ------
    AnalysisError
        when the file is not a version-1 avhead response store, the sessions disagree on the
        protocol or response labels, or it mixes human and simulated sessions.
    """
    path = Path(path)
    if kind is not None:
        check_option("kind", kind, KINDS)
    con = _connect(path)
    try:
        try:
            meta = dict(con.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.Error:
            raise AnalysisError(
                f"{path} is an SQLite file but not an avhead response store (no meta table)"
            ) from None
        if meta.get("format") != STORE_FORMAT:
            raise AnalysisError(
                f"{path}: expected a store of format {STORE_FORMAT!r}, found {meta.get('format')!r}"
            )
        if meta.get("version") not in {str(v) for v in STORE_READABLE_VERSIONS}:
            raise AnalysisError(
                f"{path}: response store version {meta.get('version')!r} is not supported "
                f"(analysis reads versions {', '.join(map(str, STORE_READABLE_VERSIONS))})"
            )
        mode = "s.mode" if meta.get("version") != "1" else "'lab'"
        try:
            sessions = pd.read_sql_query(
                "SELECT session, participant, kind, protocol_name, protocol_sha256, "
                "response_labels FROM sessions",
                con,
            )
            frame = pd.read_sql_query(_SQL.format(mode=mode), con)
        except (sqlite3.Error, pd.errors.DatabaseError) as exc:
            raise AnalysisError(
                f"{path}: the store's tables are not as documented ({exc})"
            ) from None
    finally:
        con.close()

    if kind is not None:
        sessions = sessions[sessions["kind"] == kind]
        frame = frame[frame["kind"] == kind]
        if sessions.empty:
            raise AnalysisError(f"{path}: no {kind} sessions")
    elif sessions["kind"].nunique() > 1:
        counts = sessions["kind"].value_counts().to_dict()
        raise AnalysisError(
            f"{path} mixes human and simulated sessions ({counts}); choose one with --kind "
            "human or --kind simulated"
        )
    if sessions.empty:
        raise AnalysisError(f"{path}: the store holds no sessions yet")
    protocols = sessions.drop_duplicates("protocol_sha256")
    if len(protocols) > 1:
        listed = ", ".join(
            f"{r.protocol_name} ({r.protocol_sha256[:8]}) in session {r.session}"
            for r in protocols.itertuples()
        )
        raise AnalysisError(f"{path}: the sessions use different protocols: {listed}")
    label_lists = {tuple(json.loads(x)) for x in sessions["response_labels"]}
    if len(label_lists) > 1:
        raise AnalysisError(f"{path}: the sessions use different response labels")
    labels = LabelSet.from_labels(
        next(iter(label_lists)), name=str(protocols["protocol_name"].iloc[0])
    )
    if frame.empty:
        raise AnalysisError(f"{path}: no answered trials yet")
    where = [
        f"session {s} trial {t}" for s, t in zip(frame["session"], frame["trial"], strict=True)
    ]
    frame = frame.reset_index(drop=True)  # "kind" stays: a simulated report says so
    return frame, where, labels


def read_presentation(path: str | Path) -> dict[str, dict[str, dict]]:
    """The store's ``presentation`` table, per participant (the latest value of each key).

    Parameters
    ----------
    path : str or Path
        The ``.sqlite`` response store (opened read-only).

    Returns
    -------
    dict
        ``{participant: {key: value}}``: audio output or silent, presentation level, sync
        checks; empty for a store made before the table existed.
    """
    path = Path(path)
    con = _connect(path)
    try:
        try:
            rows = con.execute(
                "SELECT s.participant, p.key, p.value FROM presentation p "
                "JOIN sessions s ON s.session = p.session ORDER BY p.id"
            ).fetchall()
        except sqlite3.OperationalError:
            return {}
    finally:
        con.close()
    out: dict[str, dict[str, dict]] = {}
    for participant, key, value in rows:
        out.setdefault(participant, {})[key] = json.loads(value)
    return out


def presentation_rows(presentation: dict[str, dict[str, dict]]) -> pd.DataFrame:
    """One methods-table row per participant: audio output, level, measured sync.

    Parameters
    ----------
    presentation : dict
        What :func:`read_presentation` returns.

    Returns
    -------
    DataFrame
        Columns ``participant``, ``audio output``, ``presentation level``,
        ``audio-video offset`` (texts for the report).
    """
    rows = []
    for participant, keys in presentation.items():
        audio = keys.get("audio", {})
        level = keys.get("level", {})
        if audio.get("silent"):
            output = "SILENT: no audio device (--allow-silent)"
        else:
            output = audio.get("name", "not recorded")
            if audio.get("sample_rate"):
                output += f" ({audio['sample_rate']} Hz, {audio.get('channels')} ch"
                if audio.get("latency_ms") is not None:
                    output += f", latency {audio['latency_ms']:.0f} ms"
                output += ")"
        if level.get("calibrated"):
            lvl = f"{level['db_spl']:.1f} dB SPL ({level.get('weighting', '?')}-weighted)"
        else:
            lvl = "level not calibrated"
        sync = keys.get("sync_check") or keys.get("monitor_sync")
        if sync and sync.get("n"):
            median = sync.get("median_ms", sync.get("av_offset_median_ms"))
            how = "photodiode + microphone" if "sync_check" in keys else "sink monitor"
            sync_text = f"median {median:.1f} ms over {sync['n']} ({how})"
        else:
            sync_text = "not measured"
        rows.append(
            {"participant": participant, "audio output": output, "presentation level": lvl,
             "audio-video offset": sync_text}
        )  # fmt: skip
    return pd.DataFrame(rows)
