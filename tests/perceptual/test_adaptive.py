"""Adaptive protocols: schema, the up-down and QUEST+ tracks, planning, sessions, store, resume."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perceptual.adaptive import (
    AdaptiveSpec,
    ClipIndex,
    QuestPlusTrack,
    Tracks,
    UpDownState,
    UpDownTrack,
    p_correct_logistic,
    plan_adaptive_trials,
    updown_threshold,
    updown_update,
)
from perceptual.errors import ProtocolError, StimulusError, StoreError
from perceptual.protocol import load_protocol, parse_protocol
from tests.perceptual.experiment_helpers import make_stimulus_set, protocol_text

ROOT = Path(__file__).resolve().parents[2]
TINY = {
    "min_snr_db": -12.0,
    "max_snr_db": 0.0,
    "snr_step_db": 4.0,
    "start_snr_db": 0.0,
    "max_trials": 6,
    "step_db": 4.0,
    "initial_step_db": 8.0,
    "target": 0.75,
    "down": 1,
    "threshold_reversals": 2,
}


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory):
    from perceptual.experiment import load_experiment

    root = tmp_path_factory.mktemp("adaptive")
    folder, proto = make_stimulus_set(
        root / "set",
        rows=("b", "d"),
        columns=("a", "i"),
        conditions=("audio_only", "natural"),
        practice=1,
        clip_seconds=0.12,
        clip_size=(32, 32),
        adaptive=TINY,
    )
    return load_experiment(folder, proto)


# -- schema --------------------------------------------------------------------------------


def test_the_shipped_adaptive_protocol_is_valid_and_its_snrs_are_the_grid():
    p = load_protocol(ROOT / "protocols" / "adaptive-grid-letters.toml")
    assert p.is_adaptive and p.adaptive.method == "updown"
    assert p.snrs_db == tuple(float(x) for x in range(-30, 7, 2))
    assert p.n_main_trials == 4 * p.adaptive.max_trials
    assert p.adaptive.up_ratio == pytest.approx(1.0, abs=1e-3)  # Levitt's 1-up-2-down


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"target": 0.15}, r"adaptive.target must lie well above the guess rate 1/4"),
        ({"max_snr_db": 1.0}, r"must be a whole number of adaptive.snr_step_db"),
        ({"initial_step_db": 2.0}, r"initial_step_db \(2\) must be >= adaptive.step_db"),
        ({"start_snr_db": 9.0}, r"start_snr_db must be within \[-12, 0\] dB, got 9"),
        ({"method": "pest"}, r"adaptive.method must be one of updown, quest_plus, got 'pest'"),
        ({"stop_reversals": 1, "initial_reversals": 2}, r"stop_reversals \(1\) must exceed"),
        ({"threshold_reversals": 3}, r"threshold_reversals must be an even number"),
        ({"step": 2.0}, r"unknown key 'step' in \[adaptive\] \(did you mean 'step_db'\?\)"),
        ({"min_snr_db": 0.0}, r"min_snr_db \(0\) must be below adaptive.max_snr_db"),
    ],
)
def test_bad_adaptive_tables_are_refused_with_the_field_named(extra, message):
    text = protocol_text(rows=("b", "d"), columns=("a", "i"), adaptive={**TINY, **extra})
    with pytest.raises(ProtocolError, match=message):
        parse_protocol(text)


def test_snrs_db_with_an_adaptive_procedure_and_adaptive_without_it_are_refused():
    text = protocol_text(adaptive=TINY).replace(
        'procedure = "adaptive"', 'procedure = "adaptive"\nsnrs_db = [-10.0]'
    )
    with pytest.raises(ProtocolError, match='snrs_db must not be given when procedure = "adap'):
        parse_protocol(text)
    fixed = protocol_text() + '\n[adaptive]\nmethod = "updown"\n'
    with pytest.raises(ProtocolError, match=r'\[adaptive\] is given but procedure is not "adap'):
        parse_protocol(fixed)


# -- the up-down rule -----------------------------------------------------------------------


def test_steps_are_larger_before_the_first_reversals_and_up_steps_follow_the_target():
    spec = AdaptiveSpec(
        target=0.75,
        down=1,
        step_db=1.0,
        initial_step_db=3.0,
        initial_reversals=2,
        min_snr_db=-30,
        max_snr_db=10,
        snr_step_db=1.0,
        start_snr_db=0.0,
        max_trials=50,
    )
    assert spec.up_ratio == pytest.approx(3.0)  # Kaernbach: p / (1 - p)
    track = UpDownTrack(condition="natural", spec=spec, n_labels=9)
    levels = []
    for ok in (True, True, False, True, False, True, True):
        levels.append(track.next_snr())
        track.update(levels[-1], ok)
    # down 3, down 3, up 9 (reversal 1), down 3 (reversal 2), then up 3, down 1 ...
    assert levels == [0.0, -3.0, -6.0, 3.0, 0.0, 3.0, 2.0]
    assert track.reversals == [False, False, True, True, True, True, False]


def test_the_vectorised_track_converges_on_its_target(rng):
    for spec in (
        AdaptiveSpec(
            target=0.7071, down=2, step_db=1.0, initial_step_db=4.0, snr_step_db=1.0, max_trials=120
        ),
        AdaptiveSpec(
            target=0.75, down=1, step_db=1.0, initial_step_db=3.0, snr_step_db=1.0, max_trials=120
        ),
    ):
        state = UpDownState.start(3000, spec=spec)
        hits, total = 0, 0
        for t in range(spec.max_trials):
            snr = state.presented(spec=spec)
            p = p_correct_logistic(snr, threshold_db=-10.0, spread_db=3.0, guess=1 / 9, lapse=0.0)
            ok = rng.random(3000) < p
            if t >= 40:
                hits, total = hits + ok.sum(), total + ok.size
            state, _ = updown_update(state, ok, spec=spec)
        assert hits / total == pytest.approx(spec.target, abs=0.025)


def test_the_threshold_of_a_track_is_the_mean_of_its_last_even_reversals():
    spec = AdaptiveSpec(initial_reversals=2, threshold_reversals=4)
    snrs = [0, -4, -8, -4, -6, -4, -8, -6, -2]
    revs = [False, False, True, True, True, True, True, False, True]
    # reversals at -8, -4 (initial, dropped), -6, -4, -8, -2: the last four
    assert updown_threshold(snrs, revs, spec=spec) == pytest.approx((-6 - 4 - 8 - 2) / 4)
    assert np.isnan(updown_threshold(snrs[:3], revs[:3], spec=spec))


def test_quest_plus_places_trials_near_a_known_threshold(rng):
    spec = AdaptiveSpec(
        method="quest_plus",
        target=0.75,
        min_snr_db=-30,
        max_snr_db=6,
        snr_step_db=2.0,
        max_trials=30,
        quest_spreads_db=(1.5, 3.0, 6.0),
    )
    track = QuestPlusTrack(condition="audio_only", spec=spec, n_labels=9)
    for _ in range(spec.max_trials):
        snr = track.next_snr()
        assert snr in spec.grid
        p = p_correct_logistic(snr, threshold_db=-12.0, spread_db=2.0, guess=1 / 9, lapse=0.02)
        track.update(snr, bool(rng.random() < p))
    assert track.finished
    truth = -12.0 + 2.0 * np.log((0.75 - 1 / 9) / (1 - 1 / 9 - 0.02 - (0.75 - 1 / 9)))
    assert abs(track.threshold() - truth) < 3.0
    # Replaying the same answers gives the same track (the state is recomputable).
    again = Tracks(spec, ["audio_only"], n_labels=9).replay(
        list(zip(["audio_only"] * 30, track.snrs, track.correct, strict=True))
    )
    assert again["audio_only"].next_snr() == track.next_snr()


# -- planning and clips ---------------------------------------------------------------------


def test_plans_interleave_every_track_and_balance_the_tokens():
    spec = AdaptiveSpec(max_trials=12)
    tokens = {c: {"t1": "b", "t2": "d", "t3": "b"} for c in ("audio_only", "natural")}
    plan = plan_adaptive_trials(
        tokens=tokens, conditions=list(tokens), spec=spec, seed=7, break_every=10
    )
    assert len(plan) == 24 and all(t.snr_db is None and t.stimulus_id == "" for t in plan)
    for c in tokens:
        own = [t for t in plan if t.condition == c]
        assert len(own) == 12 and [t.repetition for t in own] == list(range(12))
        assert {t.token: sum(x.token == t.token for x in own) for t in own} == dict.fromkeys(
            ("t1", "t2", "t3"), 4
        )
    assert [t.break_before for t in plan].count(True) == 2
    again = plan_adaptive_trials(tokens=tokens, conditions=list(tokens), spec=spec, seed=7)
    other = plan_adaptive_trials(tokens=tokens, conditions=list(tokens), spec=spec, seed=8)
    assert [t.condition for t in again] == [t.condition for t in plan]
    assert [t.condition for t in other] != [t.condition for t in plan]


def test_a_set_that_misses_a_grid_snr_or_mismeasures_one_is_refused(tiny_set):
    spec = tiny_set.protocol.adaptive
    clips = [c for c in tiny_set.stimulus_set.clips if not (c.snr_db == -8.0 and c.label == "ba")]
    with pytest.raises(StimulusError, match=r"does not cover the adaptive SNR grid .* missing"):
        ClipIndex(clips, spec=spec)
    from dataclasses import replace

    bad = [
        replace(c, measured_snr_db=c.snr_db + 0.3) if c.snr_db == -4.0 else c
        for c in tiny_set.stimulus_set.clips
    ]
    with pytest.raises(StimulusError, match=r"measured SNR .* differs from its nominal -4 dB"):
        ClipIndex(bad, spec=spec)


# -- sessions, store, resume ----------------------------------------------------------------


def _answer_all(session, rng, limit=None):
    done = 0
    while session.current is not None and (limit is None or done < limit):
        trial = session.current
        label = trial.label if rng.random() < 0.6 else session.response_labels[0]
        session.record(label, rt_ms=500.0, input="simulated")
        done += 1
    return done


def _check_tracks(frame, spec, conditions):
    """Every stored SNR is what a fresh track fed with the earlier stored answers asks for."""
    tracks = Tracks(spec, conditions, n_labels=4)
    for row in frame[frame["role"] == "main"].itertuples():
        assert row.snr_db == tracks[row.condition].next_snr()
        tracks[row.condition].update(row.snr_db, bool(row.correct))
    return tracks


def test_sessions_store_the_presented_clip_and_resume_the_tracks(tiny_set, tmp_path, rng):
    from perceptual.session import open_session, resume_session
    from perceptual.store import ResponseStore

    exp = tiny_set
    spec = exp.protocol.adaptive
    by_id = {c.id: c for c in exp.stimulus_set.clips}
    with ResponseStore(tmp_path / "r.sqlite") as store:
        s = open_session(
            store, protocol=exp.protocol, stimulus_set=exp.stimulus_set, participant="P01"
        )
        assert store.get_session(s.session_id).randomisation == "adaptive"
        assert _answer_all(s, rng, limit=5) == 5
        nxt = s.current
        # A new process (no protocol or set given): the set is read from the session's folder.
        resumed = resume_session(store, "P01")
        assert (resumed.current.index, resumed.current.snr_db) == (nxt.index, nxt.snr_db)
        _answer_all(resumed, rng)
        assert resumed.finished and store.find_session("P01").status == "completed"
        frame = store.to_dataframe()
        assert len(frame) == 1 + 2 * spec.max_trials
        tracks = _check_tracks(frame, spec, exp.protocol.conditions)
        assert tracks.finished
        for row in frame.itertuples():
            clip = by_id[row.stimulus_id]
            assert (clip.condition, clip.snr_db, clip.label, clip.file) == (
                row.condition,
                row.snr_db,
                row.stimulus_label,
                row.stimulus_file,
            )
        csv = tmp_path / "r.csv"
        store.export_csv(csv)
        assert "snr_db" in csv.read_text().splitlines()[0]


def test_upcoming_guesses_a_correct_answer_when_the_next_trial_is_of_the_same_track(
    tiny_set, tmp_path, rng
):
    from perceptual.session import open_session
    from perceptual.store import ResponseStore

    exp = tiny_set
    with ResponseStore(tmp_path / "r.sqlite") as store:
        s = open_session(
            store, protocol=exp.protocol, stimulus_set=exp.stimulus_set, participant="P05"
        )
        seen_same = seen_other = 0
        while s.current is not None:
            trial, upcoming = s.current, s.upcoming()
            ok = rng.random() < 0.5
            s.record(trial.label if ok else s.response_labels[0], rt_ms=1.0, input="simulated")
            nxt = s.current
            if nxt is None or upcoming is None:
                continue
            assert upcoming.index == nxt.index
            if trial.role == "main" and nxt.condition == trial.condition:
                seen_same += 1
                if trial.label == (trial.label if ok else s.response_labels[0]):
                    assert upcoming.snr_db == nxt.snr_db  # guessed right: the same clip
            else:
                seen_other += 1
                assert (upcoming.snr_db, upcoming.stimulus_id) == (nxt.snr_db, nxt.stimulus_id)
        assert seen_same and seen_other


def test_a_track_that_stops_by_reversals_leaves_its_planned_trials_out(tmp_path, rng):
    from perceptual.experiment import load_experiment
    from perceptual.session import open_session
    from perceptual.store import ResponseStore

    folder, proto = make_stimulus_set(
        tmp_path / "set",
        rows=("b", "d"),
        columns=("a", "i"),
        conditions=("natural",),
        practice=0,
        clip_seconds=0.12,
        clip_size=(32, 32),
        adaptive={**TINY, "max_trials": 40, "stop_reversals": 3},
    )
    exp = load_experiment(folder, proto)
    with ResponseStore(tmp_path / "r.sqlite") as store:
        s = open_session(
            store, protocol=exp.protocol, stimulus_set=exp.stimulus_set, participant="P02"
        )
        n = _answer_all(s, rng)
        assert s.finished and n < 40
        assert sum(s.tracks["natural"].reversals) == 3
        assert s.progress() == (n, n)
        assert store.find_session("P02").status == "completed"


def test_the_store_refuses_an_adaptive_answer_without_its_clip_and_a_fixed_one_with_one(
    tiny_set, tmp_path
):
    from perceptual.session import open_session
    from perceptual.store import ResponseStore

    exp = tiny_set
    with ResponseStore(tmp_path / "r.sqlite") as store:
        s = open_session(
            store, protocol=exp.protocol, stimulus_set=exp.stimulus_set, participant="P03"
        )
        s.record(s.current.label, rt_ms=1.0, input="simulated")  # practice: a fixed clip
        main = s.current
        with pytest.raises(StoreError, match=r"is adaptive: its presented clip and SNR must be"):
            store.record_response(
                s.session_id,
                main.index,
                response=main.label,
                rt_ms=1.0,
                input="key",
                trial_onset_utc="t",
            )
        with pytest.raises(StoreError, match=r"trial 0 of session .* already has its clip"):
            store.record_response(
                s.session_id,
                0,
                response=main.label,
                rt_ms=1.0,
                input="key",
                trial_onset_utc="t",
                presented=("x", "y", 0.0),
            )


def test_simulated_participants_run_adaptive_sessions_from_the_cli(tiny_set, tmp_path, capsys):
    from avhead.cli import main

    out = tmp_path / "sim.sqlite"
    root = str(tiny_set.stimulus_set.root)
    code = main(
        [
            "experiment",
            "simulate",
            root,
            "--participants",
            "3",
            "-o",
            str(out),
            "--curve",
            "audio_only=-6,2",
            "--curve",
            "natural=-10,2",
            "-q",
        ]
    )
    assert code in (0, None)
    from perceptual.store import read_responses

    frame = read_responses(out)
    assert frame["participant"].nunique() == 3 and frame["snr_db"].notna().all()
    info = __import__("json").loads(
        __import__("sqlite3")
        .connect(out)
        .execute("SELECT participant_info FROM sessions")
        .fetchone()[0]
    )
    assert info["observer_model"]["curves"]["natural"] == {"threshold_db": -10.0, "spread_db": 2.0}
    csv = tmp_path / "sim.csv"
    assert main(["experiment", "export", str(out), "-o", str(csv), "--include-unanswered"]) in (
        0,
        None,
    )
    import pandas as pd

    exported = pd.read_csv(csv)
    answered = exported[exported["response"].notna()]
    assert len(answered) == len(frame) and answered["snr_db"].notna().all()
    assert set(answered.loc[answered["role"] == "main", "snr_db"]) <= set(tiny_set.protocol.snrs_db)
    code = main(
        ["experiment", "simulate", root, "-o", str(tmp_path / "x.sqlite"), "--curve", "natural=-10"]
    )
    assert code == 2
    assert "--curve expects CONDITION=THRESHOLD,SPREAD" in capsys.readouterr().err


def test_a_quest_plus_session_resumes_with_the_same_next_snr(tmp_path, rng):
    from perceptual.experiment import load_experiment
    from perceptual.session import open_session, resume_session
    from perceptual.store import ResponseStore

    folder, proto = make_stimulus_set(
        tmp_path / "set",
        rows=("b", "d"),
        columns=("a", "i"),
        conditions=("audio_only", "natural"),
        practice=0,
        clip_seconds=0.12,
        clip_size=(32, 32),
        adaptive={**TINY, "method": "quest_plus", "quest_spreads_db": [2.0, 4.0]},
    )
    exp = load_experiment(folder, proto)
    with ResponseStore(tmp_path / "r.sqlite") as store:
        s = open_session(
            store, protocol=exp.protocol, stimulus_set=exp.stimulus_set, participant="P04"
        )
        _answer_all(s, rng, limit=5)
        nxt = s.current
        again = resume_session(store, "P04")
        assert (again.current.index, again.current.snr_db) == (nxt.index, nxt.snr_db)
        _answer_all(again, rng)
        frame = store.to_dataframe()
        assert len(frame) == 2 * TINY["max_trials"]
        assert set(frame["snr_db"]) <= set(exp.protocol.snrs_db)
        _check_tracks(frame, exp.protocol.adaptive, exp.protocol.conditions)
