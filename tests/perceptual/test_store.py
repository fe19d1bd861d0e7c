"""perceptual.store: durable responses, owner-only file, exports, and every bad-input path."""

from __future__ import annotations

import sqlite3
import stat

import pandas as pd
import pytest

from perceptual.errors import StoreError
from perceptual.store import (
    CSV_COLUMNS,
    ResponseStore,
    new_participant_id,
    read_responses,
    validate_participant_id,
)
from perceptual.trials import plan_trials
from tests.perceptual.experiment_helpers import clip_specs, labels_of

FORMATS_MD_COLUMNS = (
    "participant", "session", "trial", "condition", "snr_db", "stimulus_label", "response",
    "correct", "rt_ms", "token", "stimulus_id", "role",
)  # fmt: skip


def _trials(seed=1, practice=2):
    return plan_trials(clips=clip_specs(), seed=seed, practice_trials=practice, break_every=10)


def _session(store, participant="P01", trials=None, **kw):
    return store.create_session(
        participant=participant,
        trials=trials or _trials(),
        protocol_name="tiny",
        protocol_sha256="a" * 64,
        stimuli_sha256="b" * 64,
        stimuli_path="/stimuli",
        seed=1,
        randomisation="full",
        response_labels=labels_of(),
        participant_info={"age": 30},
        **kw,
    )


def test_new_store_is_owner_only_wal_and_full_sync(tmp_path):
    path = tmp_path / "r.sqlite"
    with ResponseStore(path) as store:
        rec = _session(store)
        store.record_response(
            rec.session, 0, response="ba", rt_ms=500, input="mouse", trial_onset_utc="t"
        )
        assert store._con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        assert store._con.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
        for suffix in ("", "-wal", "-shm"):
            mode = stat.S_IMODE((tmp_path / f"r.sqlite{suffix}").stat().st_mode)
            assert mode == 0o600, (suffix, oct(mode))
        assert store.integrity_check() == "ok"


def test_response_is_committed_when_record_returns(tmp_path):
    path = tmp_path / "r.sqlite"
    store = ResponseStore(path)
    rec = _session(store)
    trial0 = store.planned_trials(rec.session)[0]
    stored = store.record_response(
        rec.session, 0, response=trial0.label, rt_ms=812.5, input="key", trial_onset_utc="t0",
        clip_onset_ms=12.0, av_offset_ms=-3.0,
    )  # fmt: skip
    assert stored.correct
    # Another connection (as another process would) sees it while the writer is still open.
    other = sqlite3.connect(path)
    row = other.execute("SELECT response, correct, rt_ms, clip_onset_ms FROM responses").fetchall()
    assert row == [(trial0.label, 1, 812.5, 12.0)]
    other.close()
    store.close()


def test_sessions_trials_and_first_unanswered_roundtrip(tmp_path):
    trials = _trials()
    with ResponseStore(tmp_path / "r.sqlite") as store:
        rec = _session(store, trials=trials)
        assert store.planned_trials(rec.session) == trials
        assert store.first_unanswered(rec.session) == 0
        for t in trials[:3]:
            store.record_response(
                rec.session, t.index, response="di", rt_ms=1, input="mouse", trial_onset_utc="t"
            )
        assert store.first_unanswered(rec.session) == 3
        assert store.answered_trials(rec.session) == [0, 1, 2]
    with ResponseStore(tmp_path / "r.sqlite", create=False) as store:
        found = store.find_session("P01")
        assert found.session == rec.session and found.participant_info == {"age": 30}
        assert found.response_labels == tuple(labels_of())
        assert store.n_answered(rec.session) == 3
        kinds = [k for _, k, _ in store.events(rec.session)]
        assert kinds == ["start"]


def test_dataframe_and_csv_export(tmp_path):
    trials = _trials()
    with ResponseStore(tmp_path / "r.sqlite") as store:
        rec = _session(store, trials=trials)
        for t in trials[:5]:
            store.record_response(
                rec.session, t.index, response=t.label if t.index % 2 else "ba",
                rt_ms=600 + t.index,
                input="mouse", trial_onset_utc="t",
            )  # fmt: skip
        frame = store.to_dataframe()
        assert tuple(frame.columns) == CSV_COLUMNS
        assert set(FORMATS_MD_COLUMNS) <= set(frame.columns)
        assert list(frame["trial"]) == [0, 1, 2, 3, 4]
        assert list(frame["role"]) == ["practice", "practice", "main", "main", "main"]
        assert list(frame["trials.thisN"].iloc[2:]) == [0, 1, 2]
        expected = [int((t.label if t.index % 2 else "ba") == t.label) for t in trials[:5]]
        assert list(frame["correct"]) == expected
        assert frame["resp.rt"].iloc[0] == pytest.approx(0.6)
        assert len(store.to_dataframe(include_unanswered=True)) == len(trials)
        assert len(store.to_dataframe(include_practice=False)) == 3
        out = store.export_csv(tmp_path / "out" / "r.csv")
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    back = pd.read_csv(out)
    assert list(back.columns) == list(CSV_COLUMNS)
    assert list(back["stimulus_label"]) == [t.label for t in trials[:5]]
    assert len(read_responses(tmp_path / "r.sqlite")) == 5


def test_participant_ids_are_pseudonymous_codes():
    assert validate_participant_id("P07") == "P07"
    assert validate_participant_id("sim-01") == "sim-01"
    ids = {new_participant_id() for _ in range(50)}
    assert len(ids) == 50
    for pid in ids:
        assert validate_participant_id(pid) == pid
    for bad in ("", "Jane Doe", "jane@example.org", "-x", "x" * 33, "P/07"):
        with pytest.raises(StoreError, match="participant id must be a pseudonymous code"):
            validate_participant_id(bad)


def test_second_session_for_same_participant_is_refused(tmp_path):
    with ResponseStore(tmp_path / "r.sqlite") as store:
        _session(store)
        with pytest.raises(StoreError, match=r"participant P01 already has a session .*0 of 50"):
            _session(store)
        assert len(store.sessions()) == 1


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"response": "zz"}, "response 'zz' is not one of the session's labels"),
        ({"trial": 99}, "has no planned trial 99"),
        ({"input": "voice"}, "input must be one of"),
        ({"rt_ms": -1.0}, "reaction time must be >= 0 ms"),
        ({"rt_ms": float("nan")}, "reaction time must be >= 0 ms"),
    ],
)
def test_bad_responses_are_refused(tmp_path, kwargs, message):
    with ResponseStore(tmp_path / "r.sqlite") as store:
        rec = _session(store)
        args = {"trial": 0, "response": "ba", "rt_ms": 10.0, "input": "mouse"} | kwargs
        trial = args.pop("trial")
        with pytest.raises(StoreError, match=message):
            store.record_response(rec.session, trial, trial_onset_utc="t", **args)
        assert store.n_answered(rec.session) == 0


def test_a_trial_cannot_be_answered_twice(tmp_path):
    with ResponseStore(tmp_path / "r.sqlite") as store:
        rec = _session(store)
        kw = {"response": "ba", "rt_ms": 1.0, "input": "mouse", "trial_onset_utc": "t"}
        store.record_response(rec.session, 0, **kw)
        with pytest.raises(StoreError, match=r"trial 0 of session .* is already answered"):
            store.record_response(rec.session, 0, **kw)
        with pytest.raises(StoreError, match="no session s-nope"):
            store.record_response("s-nope", 0, **kw)


def test_bad_sessions_are_refused(tmp_path):
    with ResponseStore(tmp_path / "r.sqlite") as store:
        with pytest.raises(StoreError, match="session kind must be one of"):
            _session(store, kind="robot")
        with pytest.raises(StoreError, match="empty trial list"):
            store.create_session(
                participant="P02", trials=[], protocol_name="x", protocol_sha256="a",
                stimuli_sha256="b", stimuli_path="/", seed=0, randomisation="full",
                response_labels=["ba"],
            )  # fmt: skip
        with pytest.raises(StoreError, match=r"correct answers that are not response labels"):
            store.create_session(
                participant="P02", trials=_trials(), protocol_name="x", protocol_sha256="a",
                stimuli_sha256="b", stimuli_path="/", seed=0, randomisation="full",
                response_labels=["ba"],
            )  # fmt: skip
        with pytest.raises(StoreError, match="status must be one of"):
            store.set_status("s-x", "paused")
        with pytest.raises(StoreError, match="no session s-x"):
            store.set_status("s-x", "completed")
        assert store.sessions() == []


def test_unusable_files_are_refused(tmp_path):
    with pytest.raises(StoreError, match="does not exist"):
        ResponseStore(tmp_path / "absent.sqlite", create=False)
    with pytest.raises(StoreError, match=r"folder .* does not exist"):
        ResponseStore(tmp_path / "no" / "such" / "r.sqlite")
    with pytest.raises(StoreError, match="is a folder, expected a file"):
        ResponseStore(tmp_path)
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not a database at all" * 100)
    with pytest.raises(StoreError, match="is not a readable avhead response store"):
        ResponseStore(junk)
    other = tmp_path / "other.sqlite"
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE x (a)")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="not an avhead response store"):
        ResponseStore(other)
    con = sqlite3.connect(other)
    con.execute("CREATE TABLE meta (key TEXT, value TEXT)")
    con.execute("INSERT INTO meta VALUES ('format', 'avhead-responses'), ('version', '99')")
    con.commit()
    con.close()
    with pytest.raises(StoreError, match="version 99 is not supported"):
        ResponseStore(other)
