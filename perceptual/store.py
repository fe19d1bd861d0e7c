"""The response store: one SQLite file per experiment that loses no answered trial.

The file is opened in WAL mode with ``synchronous=FULL``: every response is its own transaction,
committed (the write-ahead log fsync'ed) before :meth:`ResponseStore.record_response` returns,
so a response survives a crash, a SIGKILL or a power cut the moment the call returns. The
experiment only moves to the next trial after that.

Tables (``docs/experiment.md`` documents every column):

- ``meta``: key/value: ``format`` (``avhead-responses``), ``version``, ``created_utc``.
- ``sessions``: one row per participant: the pseudonymous id, the protocol's name and sha256, the
  stimulus manifest's sha256, the order seed, the response labels, the participant dialog's
  fields, the app version, the status (running / interrupted / completed).
- ``trials``: the planned trial list of each session, written once when it starts.
- ``responses``: one row per answered trial: response, correct, reaction time, trial onset, the
  measured clip onset and audio-video offset, timestamps, app version, protocol hash.
- ``events``: what happened around the trials: start, resume, breaks, interruption, completion.
- ``screening``: online screening (headphone and sound checks) per participant, passed or
  screened out; a screened-out participant has a row here and no session.
- ``presentation``: how each sitting was presented: the audio device (or that it was silent),
  the measured presentation level, the lab's own sync check (added to older files when they are
  opened; one row per key and sitting).

Version 2 added ``sessions.mode`` (``lab`` for the Qt app and simulations, ``online`` for the
browser) and the ``screening`` table; a version-1 file is upgraded in place when opened (one
transaction, its sessions get ``mode = 'lab'``).

The file is created readable and writable by its owner only (mode 0600; SQLite gives its ``-wal``
and ``-shm`` files the same mode). Participants are identified by pseudonymous ids only
(:func:`validate_participant_id`, :func:`new_participant_id`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import secrets
import sqlite3
import stat
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from avhead import __version__
from avhead._atomic import atomic_path
from avhead.validation import check_option
from perceptual.errors import StoreError
from perceptual.trials import Trial
from perceptual.vocabulary import KINDS, MODES, STORE_FORMAT, STORE_VERSION

__all__ = [
    "ResponseStore",
    "SessionRecord",
    "Response",
    "CSV_COLUMNS",
    "STATUSES",
    "validate_participant_id",
    "new_participant_id",
    "utc_now",
    "read_responses",
]

STATUSES = ("running", "interrupted", "completed")
FORMAT, VERSION = STORE_FORMAT, STORE_VERSION
INPUTS = ("mouse", "key", "simulated")

_log = logging.getLogger(__name__)

_PARTICIPANT_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,31}")
_ID_ALPHABET = "0123456789ABCDEFGHJKMNPQRSTVWXYZ"  # Crockford base32: no I, L, O, U

_SCHEMA = (
    """
CREATE TABLE meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE sessions (
    session          TEXT PRIMARY KEY,
    participant      TEXT NOT NULL UNIQUE,
    kind             TEXT NOT NULL CHECK (kind IN ('human', 'simulated')),
    protocol_name    TEXT NOT NULL,
    protocol_sha256  TEXT NOT NULL,
    stimuli_sha256   TEXT NOT NULL,
    stimuli_path     TEXT NOT NULL,
    seed             INTEGER NOT NULL,
    randomisation    TEXT NOT NULL,
    response_labels  TEXT NOT NULL,
    participant_info TEXT NOT NULL,
    app_version      TEXT NOT NULL,
    n_trials         INTEGER NOT NULL,
    created_utc      TEXT NOT NULL,
    status           TEXT NOT NULL CHECK (status IN ('running', 'interrupted', 'completed')),
    ended_utc        TEXT,
    mode             TEXT NOT NULL DEFAULT 'lab' CHECK (mode IN ('lab', 'online'))
);
CREATE TABLE trials (
    session        TEXT NOT NULL REFERENCES sessions (session),
    trial          INTEGER NOT NULL,
    role           TEXT NOT NULL CHECK (role IN ('practice', 'main')),
    main_index     INTEGER,
    block          INTEGER NOT NULL,
    repetition     INTEGER NOT NULL,
    stimulus_id    TEXT NOT NULL,
    stimulus_file  TEXT NOT NULL,
    condition      TEXT NOT NULL,
    snr_db         REAL,
    stimulus_label TEXT NOT NULL,
    token          TEXT NOT NULL,
    break_before   INTEGER NOT NULL,
    PRIMARY KEY (session, trial)
);
CREATE TABLE responses (
    session         TEXT NOT NULL,
    trial           INTEGER NOT NULL,
    participant     TEXT NOT NULL,
    stimulus_id     TEXT NOT NULL,
    response        TEXT NOT NULL,
    correct         INTEGER NOT NULL CHECK (correct IN (0, 1)),
    rt_ms           REAL NOT NULL,
    input           TEXT NOT NULL,
    trial_onset_utc TEXT NOT NULL,
    clip_onset_ms   REAL,
    av_offset_ms    REAL,
    response_utc    TEXT NOT NULL,
    app_version     TEXT NOT NULL,
    protocol_sha256 TEXT NOT NULL,
    PRIMARY KEY (session, trial),
    FOREIGN KEY (session, trial) REFERENCES trials (session, trial)
);
CREATE TABLE events (
    id      INTEGER PRIMARY KEY,
    session TEXT NOT NULL REFERENCES sessions (session),
    t_utc   TEXT NOT NULL,
    kind    TEXT NOT NULL,
    detail  TEXT NOT NULL DEFAULT ''
);
"""
    + ""
)

_SCREENING_SCHEMA = """
CREATE TABLE IF NOT EXISTS screening (
    participant      TEXT PRIMARY KEY,
    mode             TEXT NOT NULL CHECK (mode IN ('lab', 'online')),
    passed           INTEGER NOT NULL CHECK (passed IN (0, 1)),
    result           TEXT NOT NULL,
    participant_info TEXT NOT NULL,
    environment      TEXT NOT NULL,
    protocol_sha256  TEXT NOT NULL,
    stimuli_sha256   TEXT NOT NULL,
    t_utc            TEXT NOT NULL
);
"""

_PRESENTATION_SCHEMA = """
CREATE TABLE IF NOT EXISTS presentation (
    id      INTEGER PRIMARY KEY,
    session TEXT NOT NULL REFERENCES sessions (session),
    t_utc   TEXT NOT NULL,
    key     TEXT NOT NULL,
    value   TEXT NOT NULL
);
"""

#: Keys of the ``presentation`` table (values are JSON): ``audio`` (the output device, its
#: rate, channels, latency and the backend, or ``{"silent": true}``), ``level`` (the measured
#: presentation level), ``sync_check`` (``experiment sync-analyse`` of a lab recording),
#: ``monitor_sync`` (a summary of ``--record-monitor``).
PRESENTATION_KEYS = ("audio", "level", "sync_check", "monitor_sync")

#: Columns of :meth:`ResponseStore.to_dataframe` and the CSV export, in order (PsychoPy-like:
#: ``participant``, ``session``, ``date``, ``expName``, ``trials.thisN``, ``resp.keys``,
#: ``resp.corr``, ``resp.rt``, next to explicit names). ``docs/experiment.md`` defines each one.
CSV_COLUMNS: tuple[str, ...] = (
    "participant",
    "session",
    "date",
    "expName",
    "protocol_sha256",
    "avheadVersion",
    "trial",
    "trials.thisN",
    "role",
    "block",
    "repetition",
    "condition",
    "snr_db",
    "stimulus_id",
    "stimulus_file",
    "token",
    "stimulus_label",
    "response",
    "resp.keys",
    "correct",
    "resp.corr",
    "rt_ms",
    "resp.rt",
    "input",
    "trial_onset_utc",
    "clip_onset_ms",
    "av_offset_ms",
    "response_utc",
    "kind",
    "mode",
)


@dataclass(frozen=True)
class SessionRecord:
    """One row of the ``sessions`` table.

    Parameters
    ----------
    session : str
        Session id.
    participant : str
        Pseudonymous participant id (one session per participant).
    kind : str
        ``"human"`` or ``"simulated"``.
    protocol_name, protocol_sha256 : str
        Name and sha256 of the protocol.
    stimuli_sha256 : str
        sha256 of the stimulus set's ``manifest.json``.
    stimuli_path : str
        The stimulus-set folder.
    seed : int
        The participant's order seed.
    randomisation : str
        The protocol's randomisation, or ``"adaptive"``.
    response_labels : tuple of str
        The response alternatives.
    participant_info : Mapping[str, Any]
        Answers of the participant dialog.
    app_version : str
        The avhead version that created the session.
    n_trials : int
        Planned trials.
    created_utc : str
        Creation time, UTC, ISO-8601.
    status : str
        ``"running"``, ``"interrupted"`` or ``"completed"``.
    ended_utc : str or None
        When the session ended, None while it has not.
    mode : str, optional
        ``"lab"`` (default: the Qt app, simulations) or ``"online"`` (the browser).
    """

    session: str
    participant: str
    kind: str
    protocol_name: str
    protocol_sha256: str
    stimuli_sha256: str
    stimuli_path: str
    seed: int
    randomisation: str
    response_labels: tuple[str, ...]
    participant_info: Mapping[str, Any]
    app_version: str
    n_trials: int
    created_utc: str
    status: str
    ended_utc: str | None
    mode: str = "lab"


@dataclass(frozen=True)
class Response:
    """One answered trial (a row of the ``responses`` table).

    Parameters
    ----------
    session : str
        Session id.
    trial : int
        Trial index in the session's list.
    participant : str
        Participant id.
    stimulus_id : str
        Clip id presented.
    response : str
        The label chosen.
    correct : bool
        Whether it is the clip's label.
    rt_ms : float
        Reaction time in ms from the appearance of the response grid (pauses subtracted).
    input : str
        ``"mouse"``, ``"key"`` or ``"simulated"``.
    trial_onset_utc : str
        Wall-clock time the clip was started (after the fixation), UTC ISO-8601.
    clip_onset_ms : float or None
        Measured delay from the trial onset to the clip's first painted frame (None for
        simulations).
    av_offset_ms : float or None
        Measured audio-video offset, in ms (None for simulations).
    response_utc : str
        Wall-clock time of the answer, UTC ISO-8601.
    app_version : str
        The avhead version that recorded it.
    protocol_sha256 : str
        sha256 of the protocol.
    """

    session: str
    trial: int
    participant: str
    stimulus_id: str
    response: str
    correct: bool
    rt_ms: float
    input: str
    trial_onset_utc: str
    clip_onset_ms: float | None
    av_offset_ms: float | None
    response_utc: str
    app_version: str
    protocol_sha256: str


def utc_now() -> str:
    """The current time, UTC, ISO-8601 with microseconds.

    Returns
    -------
    str
        E.g. ``"2026-01-31T12:00:00.000000+00:00"``.
    """
    return datetime.now(UTC).isoformat(timespec="microseconds")


def validate_participant_id(participant: str) -> str:
    """Return ``participant`` if it is a valid pseudonymous id, else raise :class:`StoreError`.

    Ids are 1-32 characters of letters, digits, ``.``, ``_`` and ``-``, starting with a letter
    or digit: codes such as ``P07`` or ``K3X9QH``, never names or e-mail addresses.

    Parameters
    ----------
    participant : str
        The id to check.

    Returns
    -------
    str
        ``participant`` unchanged.

    Raises
    ------
    StoreError
        If ``participant`` is not a valid id.
    """
    if not isinstance(participant, str) or not _PARTICIPANT_RE.fullmatch(participant):
        raise StoreError(
            f"participant id must be a pseudonymous code of 1-32 letters, digits, '.', '_' or '-' "
            f"(e.g. P07), got {participant!r}"
        )
    return participant


def new_participant_id(prefix: str = "P-") -> str:
    """A fresh random pseudonymous id such as ``P-7K3QXM`` (30 bits of randomness).

    Parameters
    ----------
    prefix : str, optional
        Put before the 6 random Crockford base32 characters (default ``"P-"``).

    Returns
    -------
    str
        The new id.
    """
    return prefix + "".join(secrets.choice(_ID_ALPHABET) for _ in range(6))


class ResponseStore:
    """A response store file (created when absent).

    Use as a context manager, or call :meth:`close`. One process writes at a time; readers may
    open the same file concurrently (WAL).

    Parameters
    ----------
    path : str or os.PathLike
        The store file (SQLite); a new one is created owner-only.
    create : bool, optional
        Create the file and its schema when absent (default True); False: it must exist.

    Raises
    ------
    StoreError
        If ``path`` is a folder, is absent with ``create=False``, cannot be created, or is not
        a response store of this format.
    """

    def __init__(self, path: str | os.PathLike[str], *, create: bool = True) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise StoreError(f"response store {self.path} is a folder, expected a file")
        if not self.path.exists():
            if not create:
                raise StoreError(f"response store {self.path} does not exist")
            if not self.path.parent.is_dir():
                raise StoreError(
                    f"cannot create response store {self.path}: folder {self.path.parent} "
                    "does not exist"
                )
            try:  # owner-only from the first byte; SQLite gives -wal and -shm the same mode
                fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            except OSError as exc:
                raise StoreError(f"cannot create response store {self.path}: {exc}") from exc
            os.close(fd)
            os.chmod(self.path, 0o600)
        elif self.path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            _log.warning("response store %s is readable by others than its owner", self.path)
        self._con: sqlite3.Connection | None = None
        try:
            self._con = sqlite3.connect(self.path, isolation_level=None, timeout=10.0)
            self._con.row_factory = sqlite3.Row
            mode = self._con.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            self._con.execute("PRAGMA synchronous=FULL")
            self._con.execute("PRAGMA foreign_keys=ON")
            empty = self._con.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()[0] == 0
            if empty and create:
                self._create_schema()
            else:
                self._check_format()
            if create or not empty:
                self._con.executescript(_PRESENTATION_SCHEMA)
        except sqlite3.DatabaseError as exc:
            self.close()
            raise StoreError(
                f"{self.path} is not a readable avhead response store ({exc})"
            ) from exc
        except StoreError:
            self.close()
            raise
        if str(mode).lower() != "wal":
            self.close()
            raise StoreError(f"response store {self.path}: cannot switch to WAL mode (got {mode})")

    # -- file life ------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the file (SQLite checkpoints the WAL into the main file)."""
        if self._con is not None:
            self._con.close()
            self._con = None  # type: ignore[assignment]

    def __enter__(self) -> ResponseStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def integrity_check(self) -> str:
        """SQLite's ``PRAGMA integrity_check``: ``"ok"`` for an intact file."""
        rows = self._con.execute("PRAGMA integrity_check").fetchall()
        return "; ".join(str(r[0]) for r in rows)

    @contextlib.contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        self._con.execute("BEGIN IMMEDIATE")
        try:
            yield self._con
        except BaseException:
            self._con.execute("ROLLBACK")
            raise
        self._con.execute("COMMIT")

    def _create_schema(self) -> None:
        # One script, one transaction: a crash leaves either no tables or all of them.
        meta = [
            ("format", FORMAT),
            ("version", str(VERSION)),
            ("created_utc", utc_now()),
            ("created_by", f"avhead {__version__}"),
        ]
        inserts = "".join(
            f"INSERT INTO meta (key, value) VALUES ({_sql_text(k)}, {_sql_text(v)});"
            for k, v in meta
        )
        self._con.executescript(
            "BEGIN IMMEDIATE;" + _SCHEMA + _SCREENING_SCHEMA + inserts + "COMMIT;"
        )

    def _check_format(self) -> None:
        try:
            meta = dict(self._con.execute("SELECT key, value FROM meta").fetchall())
        except sqlite3.OperationalError as exc:
            raise StoreError(
                f"{self.path} is an SQLite file but not an avhead response store (no meta table)"
            ) from exc
        if meta.get("format") != FORMAT:
            raise StoreError(
                f"{self.path}: expected format {FORMAT!r}, found {meta.get('format')!r}"
            )
        if meta.get("version") == "1":
            self._upgrade_from_1()
        elif meta.get("version") != str(VERSION):
            raise StoreError(
                f"{self.path}: response store version {meta.get('version')} is not supported "
                f"(this avhead reads versions 1 and {VERSION})"
            )

    def _upgrade_from_1(self) -> None:
        """Version 1 -> 2 in one transaction: ``sessions.mode`` (all 'lab') and ``screening``."""
        _log.info("response store %s: upgrading from version 1 to %d", self.path, VERSION)
        self._con.executescript(
            "BEGIN IMMEDIATE;"
            "ALTER TABLE sessions ADD COLUMN mode TEXT NOT NULL DEFAULT 'lab' "
            "CHECK (mode IN ('lab', 'online'));"
            + _SCREENING_SCHEMA
            + f"UPDATE meta SET value = '{VERSION}' WHERE key = 'version';"
            "COMMIT;"
        )

    # -- sessions -------------------------------------------------------------------------------

    def create_session(
        self,
        *,
        participant: str,
        trials: Sequence[Trial],
        protocol_name: str,
        protocol_sha256: str,
        stimuli_sha256: str,
        stimuli_path: str,
        seed: int,
        randomisation: str,
        response_labels: Sequence[str],
        participant_info: Mapping[str, Any] | None = None,
        kind: str = "human",
        mode: str = "lab",
        created_utc: str | None = None,
    ) -> SessionRecord:
        """Create a session with its planned trial list (one transaction).

        ``mode`` is ``"lab"`` (the Qt app, simulations) or ``"online"`` (the browser);
        ``created_utc`` defaults to now (an import gives the browser's start time).
        Raises :class:`StoreError` when ``participant`` already has a session in this store.
        """
        validate_participant_id(participant)
        check_option("session kind", kind, KINDS)
        check_option("session mode", mode, MODES)
        if not trials:
            raise StoreError("cannot create a session with an empty trial list")
        labels = tuple(str(x) for x in response_labels)
        unknown = sorted({t.label for t in trials} - set(labels))
        if unknown:
            raise StoreError(
                f"planned trials have correct answers that are not response labels: {unknown}"
            )
        if [t.index for t in trials] != list(range(len(trials))):
            raise StoreError("planned trial indices must be 0, 1, 2, ... in order")
        existing = self.find_session(participant)
        if existing is not None:
            raise StoreError(
                f"participant {participant} already has a session in {self.path} "
                f"({self.n_answered(existing.session)} of {existing.n_trials} trials answered, "
                f"{existing.status})"
            )
        session = "s-" + secrets.token_hex(6)
        now = created_utc or utc_now()
        info = dict(participant_info or {})
        with self._transaction() as con:
            con.execute(
                "INSERT INTO sessions (session, participant, kind, protocol_name, protocol_sha256, "
                "stimuli_sha256, stimuli_path, seed, randomisation, response_labels, "
                "participant_info, app_version, n_trials, created_utc, status, ended_utc, mode) "
                "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    session,
                    participant,
                    kind,
                    protocol_name,
                    protocol_sha256,
                    stimuli_sha256,
                    str(stimuli_path),
                    int(seed),
                    randomisation,
                    json.dumps(list(labels)),
                    json.dumps(info, sort_keys=True, ensure_ascii=False),
                    __version__,
                    len(trials),
                    now,
                    "running",
                    None,
                    mode,
                ),
            )
            con.executemany(
                "INSERT INTO trials VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                [
                    (
                        session,
                        t.index,
                        t.role,
                        t.main_index,
                        t.block,
                        t.repetition,
                        t.stimulus_id,
                        t.stimulus_file,
                        t.condition,
                        t.snr_db,
                        t.label,
                        t.token,
                        int(t.break_before),
                    )
                    for t in trials
                ],
            )
            con.execute(
                "INSERT INTO events (session, t_utc, kind, detail) VALUES (?, ?, 'start', ?)",
                (session, now, f"avhead {__version__}"),
            )
        record = self.get_session(session)
        assert record is not None
        return record

    def get_session(self, session: str) -> SessionRecord | None:
        row = self._con.execute("SELECT * FROM sessions WHERE session = ?", (session,)).fetchone()
        return None if row is None else _session_record(row)

    def find_session(self, participant: str) -> SessionRecord | None:
        """The session of ``participant``, or ``None``."""
        row = self._con.execute(
            "SELECT * FROM sessions WHERE participant = ?", (participant,)
        ).fetchone()
        return None if row is None else _session_record(row)

    def sessions(self) -> list[SessionRecord]:
        rows = self._con.execute("SELECT * FROM sessions ORDER BY created_utc, session")
        return [_session_record(r) for r in rows]

    def participants(self) -> list[str]:
        return [s.participant for s in self.sessions()]

    def planned_trials(self, session: str) -> list[Trial]:
        rows = self._con.execute(
            "SELECT * FROM trials WHERE session = ? ORDER BY trial", (session,)
        ).fetchall()
        return [
            Trial(
                index=r["trial"],
                role=r["role"],
                main_index=r["main_index"],
                block=r["block"],
                repetition=r["repetition"],
                stimulus_id=r["stimulus_id"],
                stimulus_file=r["stimulus_file"],
                condition=r["condition"],
                snr_db=r["snr_db"],
                label=r["stimulus_label"],
                token=r["token"],
                break_before=bool(r["break_before"]),
            )
            for r in rows
        ]

    def answered_trials(self, session: str) -> list[int]:
        rows = self._con.execute(
            "SELECT trial FROM responses WHERE session = ? ORDER BY trial", (session,)
        )
        return [r[0] for r in rows]

    def answered_history(self, session: str) -> list[tuple[int, str, float | None, bool]]:
        """(trial, condition, presented SNR, correct) of the answered main trials, in order."""
        rows = self._con.execute(
            "SELECT t.trial, t.condition, t.snr_db, r.correct FROM trials t JOIN responses r "
            "ON r.session = t.session AND r.trial = t.trial "
            "WHERE t.session = ? AND t.role = 'main' ORDER BY t.trial",
            (session,),
        )
        return [(r[0], r[1], r[2], bool(r[3])) for r in rows]

    def n_answered(self, session: str) -> int:
        return self._con.execute(
            "SELECT COUNT(*) FROM responses WHERE session = ?", (session,)
        ).fetchone()[0]

    def first_unanswered(self, session: str) -> int | None:
        """Index of the first planned trial without a response (``None`` when all are done)."""
        row = self._con.execute(
            "SELECT MIN(t.trial) FROM trials t LEFT JOIN responses r "
            "ON r.session = t.session AND r.trial = t.trial "
            "WHERE t.session = ? AND r.trial IS NULL",
            (session,),
        ).fetchone()
        return row[0]

    def set_status(self, session: str, status: str, *, detail: str = "") -> None:
        """Set the session status and log it as an event (one transaction)."""
        check_option("status", status, STATUSES)
        now = utc_now()
        with self._transaction() as con:
            ended = None if status == "running" else now
            cur = con.execute(
                "UPDATE sessions SET status = ?, ended_utc = ? WHERE session = ?",
                (status, ended, session),
            )
            if cur.rowcount != 1:
                raise StoreError(f"no session {session} in {self.path}")
            kind = {"running": "resume", "interrupted": "interrupt", "completed": "complete"}
            con.execute(
                "INSERT INTO events (session, t_utc, kind, detail) VALUES (?, ?, ?, ?)",
                (session, now, kind[status], detail),
            )

    def log_event(self, session: str, kind: str, detail: str = "") -> None:
        """Append an event (``break``, ``level_check``, ...) to the session's log."""
        with self._transaction() as con:
            con.execute(
                "INSERT INTO events (session, t_utc, kind, detail) VALUES (?, ?, ?, ?)",
                (session, utc_now(), kind, detail),
            )

    def events(self, session: str) -> list[tuple[str, str, str]]:
        rows = self._con.execute(
            "SELECT t_utc, kind, detail FROM events WHERE session = ? ORDER BY id", (session,)
        )
        return [tuple(r) for r in rows]

    def set_presentation(self, session: str, key: str, value: Mapping[str, Any]) -> None:
        """Store how ``session`` is presented (``key`` in :data:`PRESENTATION_KEYS`); a later
        value of the same key (a resumed sitting) is added, :meth:`presentation` returns the
        latest."""
        if key not in PRESENTATION_KEYS:
            raise StoreError(
                f"presentation key must be one of {', '.join(PRESENTATION_KEYS)}, got {key!r}"
            )
        if self.get_session(session) is None:
            raise StoreError(f"no session {session} in {self.path}")
        text = json.dumps(dict(value), sort_keys=True, ensure_ascii=False)
        with self._transaction() as con:
            con.execute(
                "INSERT INTO presentation (session, t_utc, key, value) VALUES (?, ?, ?, ?)",
                (session, utc_now(), key, text),
            )

    def presentation(self, session: str) -> dict[str, dict]:
        """The latest value of every presentation key of ``session``."""
        rows = self._con.execute(
            "SELECT key, value FROM presentation WHERE session = ? ORDER BY id", (session,)
        )
        return {k: json.loads(v) for k, v in rows}

    # -- responses ------------------------------------------------------------------------------

    def record_response(
        self,
        session: str,
        trial: int,
        *,
        response: str,
        rt_ms: float,
        input: str,
        trial_onset_utc: str,
        clip_onset_ms: float | None = None,
        av_offset_ms: float | None = None,
        response_utc: str | None = None,
        presented: tuple[str, str, float] | None = None,
    ) -> Response:
        """Store the answer to one planned trial and commit it before returning.

        ``correct`` is computed here from the planned label. Raises :class:`StoreError` when the
        trial does not exist, is already answered, or ``response`` is not a response label.

        ``presented`` = (stimulus id, stimulus file, SNR in dB) of an adaptive trial, whose clip
        is chosen when it is presented: the planned row (stored without them) gets them in the
        same transaction as the response, so the trials table then says what was presented.
        """
        record = self.get_session(session)
        if record is None:
            raise StoreError(f"no session {session} in {self.path}")
        if response not in record.response_labels:
            raise StoreError(
                f"response {response!r} is not one of the session's labels "
                f"({', '.join(record.response_labels)})"
            )
        check_option("input", input, INPUTS)
        if not (rt_ms >= 0):  # also rejects NaN
            raise StoreError(f"reaction time must be >= 0 ms, got {rt_ms!r}")
        row = self._con.execute(
            "SELECT stimulus_id, stimulus_label FROM trials WHERE session = ? AND trial = ?",
            (session, int(trial)),
        ).fetchone()
        if row is None:
            raise StoreError(
                f"session {session} has no planned trial {trial} (0..{record.n_trials - 1})"
            )
        if presented is not None and row["stimulus_id"]:
            raise StoreError(
                f"trial {trial} of session {session} already has its clip ({row['stimulus_id']}); "
                "only a trial planned without one (adaptive) takes the presented clip"
            )
        if presented is None and not row["stimulus_id"]:
            raise StoreError(
                f"trial {trial} of session {session} is adaptive: its presented clip and SNR "
                "must be given"
            )
        values = Response(
            session=session,
            trial=int(trial),
            participant=record.participant,
            stimulus_id=presented[0] if presented is not None else row["stimulus_id"],
            response=response,
            correct=response == row["stimulus_label"],
            rt_ms=float(rt_ms),
            input=input,
            trial_onset_utc=trial_onset_utc,
            clip_onset_ms=None if clip_onset_ms is None else float(clip_onset_ms),
            av_offset_ms=None if av_offset_ms is None else float(av_offset_ms),
            response_utc=response_utc or utc_now(),
            app_version=__version__,
            protocol_sha256=record.protocol_sha256,
        )
        row_values = (
            values.session,
            values.trial,
            values.participant,
            values.stimulus_id,
            values.response,
            int(values.correct),
            values.rt_ms,
            values.input,
            values.trial_onset_utc,
            values.clip_onset_ms,
            values.av_offset_ms,
            values.response_utc,
            values.app_version,
            values.protocol_sha256,
        )
        insert = "INSERT INTO responses VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)"
        try:
            if presented is None:
                # One statement in autocommit mode = one durable transaction (WAL, FULL sync).
                self._con.execute(insert, row_values)
            else:
                with self._transaction() as con:
                    con.execute(
                        "UPDATE trials SET stimulus_id = ?, stimulus_file = ?, snr_db = ? "
                        "WHERE session = ? AND trial = ? AND stimulus_id = ''",
                        (
                            str(presented[0]),
                            str(presented[1]),
                            float(presented[2]),
                            session,
                            int(trial),
                        ),
                    )
                    con.execute(insert, row_values)
        except sqlite3.IntegrityError as exc:
            raise StoreError(
                f"trial {trial} of session {session} is already answered ({exc})"
            ) from exc
        return values

    # -- screening (online) ---------------------------------------------------------------------

    def record_screening(
        self,
        participant: str,
        *,
        passed: bool,
        result: Mapping[str, Any],
        protocol_sha256: str,
        stimuli_sha256: str,
        participant_info: Mapping[str, Any] | None = None,
        environment: Mapping[str, Any] | None = None,
        mode: str = "online",
        t_utc: str | None = None,
    ) -> None:
        """Store a participant's screening outcome (one durable transaction).

        Raises :class:`StoreError` when the participant was already screened.
        """
        validate_participant_id(participant)
        if mode not in MODES:
            raise StoreError(f"screening mode must be one of {', '.join(MODES)}, got {mode!r}")
        try:
            self._con.execute(
                "INSERT INTO screening VALUES (?,?,?,?,?,?,?,?,?)",
                (
                    participant,
                    mode,
                    int(bool(passed)),
                    json.dumps(dict(result), sort_keys=True),
                    json.dumps(dict(participant_info or {}), sort_keys=True, ensure_ascii=False),
                    json.dumps(dict(environment or {}), sort_keys=True, ensure_ascii=False),
                    protocol_sha256,
                    stimuli_sha256,
                    t_utc or utc_now(),
                ),
            )
        except sqlite3.IntegrityError as exc:
            raise StoreError(
                f"participant {participant} has already been screened in {self.path} ({exc})"
            ) from exc

    def screening(self, participant: str) -> dict[str, Any] | None:
        """The screening row of ``participant`` (``passed`` as bool, JSON fields decoded)."""
        row = self._con.execute(
            "SELECT * FROM screening WHERE participant = ?", (participant,)
        ).fetchone()
        if row is None:
            return None
        out = dict(row)
        out["passed"] = bool(out["passed"])
        for key in ("result", "participant_info", "environment"):
            out[key] = json.loads(out[key])
        return out

    def screenings(self) -> list[dict[str, Any]]:
        rows = self._con.execute("SELECT participant FROM screening ORDER BY t_utc, participant")
        return [self.screening(r[0]) for r in rows.fetchall()]

    # -- export ---------------------------------------------------------------------------------

    def to_dataframe(self, *, include_practice: bool = True, include_unanswered: bool = False):
        """One row per trial, columns :data:`CSV_COLUMNS` (a pandas DataFrame).

        By default only answered trials; ``include_unanswered`` adds the planned trials not yet
        answered (empty response columns). Rows are ordered by session start, then trial.
        """
        import pandas as pd

        join = "LEFT JOIN" if include_unanswered else "JOIN"
        where = "" if include_practice else "WHERE t.role = 'main'"
        sql = f"""
            SELECT s.participant, s.session, s.created_utc AS date, s.protocol_name AS expName,
                   s.protocol_sha256, COALESCE(r.app_version, s.app_version) AS avheadVersion,
                   t.trial, t.main_index AS "trials.thisN", t.role, t.block, t.repetition,
                   t.condition, t.snr_db, t.stimulus_id, t.stimulus_file, t.token,
                   t.stimulus_label, r.response, r.response AS "resp.keys", r.correct,
                   r.correct AS "resp.corr", r.rt_ms, r.rt_ms / 1000.0 AS "resp.rt", r.input,
                   r.trial_onset_utc, r.clip_onset_ms, r.av_offset_ms, r.response_utc, s.kind,
                   s.mode
            FROM trials t JOIN sessions s ON s.session = t.session
            {join} responses r ON r.session = t.session AND r.trial = t.trial
            {where}
            ORDER BY s.created_utc, s.session, t.trial
        """
        frame = pd.read_sql_query(sql, self._con)
        frame = frame[list(CSV_COLUMNS)]
        for col in ("trials.thisN", "correct", "resp.corr"):
            frame[col] = frame[col].astype("Int64")
        return frame

    def export_csv(
        self,
        target: str | os.PathLike[str],
        *,
        include_practice: bool = True,
        include_unanswered: bool = False,
    ) -> Path:
        """Write :meth:`to_dataframe` to ``target`` (UTF-8 CSV, atomically, mode 0600)."""
        frame = self.to_dataframe(
            include_practice=include_practice, include_unanswered=include_unanswered
        )
        target = Path(target)
        with atomic_path(target, mode=0o600) as tmp:
            frame.to_csv(tmp, index=False)
        return target


def read_responses(path: str | os.PathLike[str], **kwargs: Any):
    """The responses of a store file as a DataFrame (see :meth:`ResponseStore.to_dataframe`).

    Parameters
    ----------
    path : str or os.PathLike
        An existing store file.
    **kwargs
        Passed to :meth:`ResponseStore.to_dataframe`.

    Returns
    -------
    pandas.DataFrame
        One row per trial (by default only answered ones), columns :data:`CSV_COLUMNS`.

    Raises
    ------
    StoreError
        If the file does not exist or is not a response store.
    """
    with ResponseStore(path, create=False) as store:
        return store.to_dataframe(**kwargs)


def _sql_text(value: str) -> str:
    return "'" + value.replace("'", "''") + "'"


def _session_record(row: sqlite3.Row) -> SessionRecord:
    return SessionRecord(
        session=row["session"],
        participant=row["participant"],
        kind=row["kind"],
        protocol_name=row["protocol_name"],
        protocol_sha256=row["protocol_sha256"],
        stimuli_sha256=row["stimuli_sha256"],
        stimuli_path=row["stimuli_path"],
        seed=row["seed"],
        randomisation=row["randomisation"],
        response_labels=tuple(json.loads(row["response_labels"])),
        participant_info=json.loads(row["participant_info"]),
        app_version=row["app_version"],
        n_trials=row["n_trials"],
        created_utc=row["created_utc"],
        status=row["status"],
        ended_utc=row["ended_utc"],
        mode=row["mode"],
    )
