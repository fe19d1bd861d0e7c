"""perceptual.session: start, record, interrupt and resume; refusing a second session per id."""

from __future__ import annotations

import pytest

from perceptual.errors import StoreError
from perceptual.session import Session, resume_session, start_session
from perceptual.store import ResponseStore
from perceptual.trials import participant_seed, plan_trials
from tests.perceptual.experiment_helpers import clip_specs, labels_of


def _start(store, participant="P01", *, resume=False, protocol_sha256="a" * 64, stimuli="b" * 64):
    seed = participant_seed(11, participant)
    trials = plan_trials(clips=clip_specs(), seed=seed, practice_trials=2, break_every=8)
    return start_session(
        store,
        participant=participant,
        trials=trials,
        protocol_name="tiny",
        protocol_sha256=protocol_sha256,
        stimuli_sha256=stimuli,
        stimuli_path="/stimuli",
        seed=seed,
        randomisation="full",
        response_labels=labels_of(),
        resume=resume,
    )


def _answer(session: Session, n: int) -> None:
    for _ in range(n):
        session.record(session.current.label, rt_ms=700.0, input="mouse")


def test_record_advances_and_completes(tmp_path):
    with ResponseStore(tmp_path / "r.sqlite") as store:
        session = _start(store)
        assert session.current.index == 0 and session.current.role == "practice"
        assert session.progress("practice") == (0, 2)
        _answer(session, 3)
        assert session.current.index == 3
        assert session.progress() == (1, 48)
        assert len(session.commit_ms) == 3
        _answer(session, len(session.trials) - 3)
        assert session.finished and session.current is None
        assert session.info.status == "completed"
        with pytest.raises(StoreError, match="is complete: no trial left to answer"):
            session.record("ba", rt_ms=1.0, input="mouse")
        assert [k for _, k, _ in store.events(session.session_id)] == ["start", "complete"]


def test_resume_continues_at_the_first_unanswered_trial(tmp_path):
    path = tmp_path / "r.sqlite"
    with ResponseStore(path) as store:
        first = _start(store)
        order = [t.stimulus_id for t in first.trials]
        _answer(first, 7)
        first.interrupt("escape")
        assert store.find_session("P01").status == "interrupted"
    with ResponseStore(path) as store:
        again = _start(store, resume=True)
        assert again.session_id == first.session_id
        assert again.current.index == 7
        assert [t.stimulus_id for t in again.trials] == order
        assert store.find_session("P01").status == "running"
        events = [k for _, k, _ in store.events(again.session_id)]
        assert events == ["start", "interrupt", "resume"]


def test_existing_participant_is_refused_unless_resuming(tmp_path):
    with ResponseStore(tmp_path / "r.sqlite") as store:
        session = _start(store)
        _answer(session, 4)
        with pytest.raises(StoreError, match=r"P01 already has a session .*4 of 50.*--resume"):
            _start(store)
        with pytest.raises(StoreError, match="cannot resume: participant P02 has no session"):
            _start(store, "P02", resume=True)
        with pytest.raises(StoreError, match="started with another protocol"):
            _start(store, resume=True, protocol_sha256="c" * 64)
        with pytest.raises(StoreError, match="started with another stimulus set"):
            _start(store, resume=True, stimuli="d" * 64)
        _answer(session, len(session.trials) - 4)
        with pytest.raises(StoreError, match=r"already has a session .*choose another participant"):
            _start(store)
        with pytest.raises(StoreError, match="has already completed the session"):
            _start(store, resume=True)
        with pytest.raises(StoreError, match="has already completed the session"):
            resume_session(store, "P01")
        with pytest.raises(StoreError, match="has no session"):
            resume_session(store, "P09")
        assert store.participants() == ["P01"]
