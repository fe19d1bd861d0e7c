"""perceptual.observer: psychometric accuracy, viseme confusions, reaction times, known truth."""

from __future__ import annotations

import numpy as np
import pytest

from avhead.errors import ConfigError
from perceptual.observer import (
    LabelSpace,
    ObserverModel,
    PsychometricCurve,
    make_panel,
    run_simulated_session,
)
from perceptual.session import start_session
from perceptual.store import ResponseStore
from perceptual.trials import Trial, plan_trials
from tests.perceptual.experiment_helpers import clip_specs, labels_of

PAPER_ROWS = ("b", "d", "f", "k", "m", "p", "s", "t", "sh")
PAPER_COLS = ("a", "i", "u")
PAPER_LABELS = labels_of(PAPER_ROWS, PAPER_COLS)
PAPER_SPACE = LabelSpace(
    PAPER_LABELS,
    rows=PAPER_ROWS,
    columns=PAPER_COLS,
    grid=[[r + c for c in PAPER_COLS] for r in PAPER_ROWS],
)
TABLE_1 = {  # Terissi et al. 2011, Table 1: C_A, C_N, C_S
    -10.0: (0.5704, 0.8426, 0.7071),
    -15.0: (0.4852, 0.7944, 0.6431),
    -20.0: (0.3704, 0.7389, 0.5919),
}


def _trial(label, condition, snr):
    return Trial(0, "main", 0, 1, 0, "x", "clips/x.mp4", condition, snr, label, "tok")


def test_default_curves_reproduce_the_papers_table_1():
    model = ObserverModel()
    for snr, (c_a, c_n, c_s) in TABLE_1.items():
        got = [
            model.expected_accuracy(c, snr, n_labels=27)
            for c in ("audio_only", "natural", "synthetic_audio")
        ]
        np.testing.assert_allclose(got, [c_a, c_n, c_s], atol=0.02)


def test_psychometric_curve_limits_and_monotonicity():
    model = ObserverModel(lapse=0.04)
    values = [model.p_correct("natural", s, n_labels=27) for s in np.linspace(-80, 40, 25)]
    assert np.all(np.diff(values) > 0)
    assert model.p_correct("natural", -300.0, n_labels=27) == pytest.approx(1 / 27)
    assert model.p_correct("natural", 300.0, n_labels=27) == pytest.approx(0.96)
    assert model.p_correct("natural", None, n_labels=27) == pytest.approx(1 - 0.04 * 26 / 27)
    shifted = model.p_correct("natural", -20.0, n_labels=27, shift_db=3.0)
    assert shifted < model.p_correct("natural", -20.0, n_labels=27)


def test_simulated_accuracy_recovers_the_known_truth():
    (obs,) = make_panel(1, seed=4)
    for condition in ("audio_only", "natural", "synthetic_true"):
        for snr in (-10.0, -20.0):
            n = 1500
            hits = sum(
                obs.respond(_trial(PAPER_LABELS[i % 27], condition, snr), PAPER_SPACE)[0]
                == PAPER_LABELS[i % 27]
                for i in range(n)
            )
            p = obs.p_correct(condition, snr, n_labels=27)
            assert abs(hits / n - p) < 4 * np.sqrt(p * (1 - p) / n), (condition, snr)


def _within_class_share(condition, n=3000):
    model = ObserverModel()
    (obs,) = make_panel(1, model=model, seed=9)
    inside = errors = 0
    for i in range(n):
        label = PAPER_LABELS[i % 27]
        answer, _ = obs.respond(_trial(label, condition, -30.0), PAPER_SPACE)
        true_c, answer_c = PAPER_SPACE.parts[label][0], PAPER_SPACE.parts[answer][0]
        if answer_c != true_c:
            errors += 1
            cls = model.viseme_classes
            inside += cls[true_c] == cls[answer_c]
    return inside / errors


def test_confusions_stay_mostly_within_viseme_classes_when_the_face_is_visible():
    # f and sh have no class-mate among the paper's consonants: their errors leave the class.
    classes = ObserverModel().viseme_classes
    with_mates = np.mean(
        [sum(classes[c] == classes[o] for o in PAPER_ROWS) > 1 for c in PAPER_ROWS]
    )
    assert with_mates == pytest.approx(7 / 9)
    assert _within_class_share("natural") == pytest.approx(0.85 * with_mates, abs=0.04)
    assert _within_class_share("audio_only") == pytest.approx(0.3 * with_mates, abs=0.04)


def test_vowel_errors_keep_the_consonant():
    model = ObserverModel(vowel_error=0.5)
    (obs,) = make_panel(1, model=model, seed=2)
    kinds = []
    for i in range(2000):
        label = PAPER_LABELS[i % 27]
        answer, _ = obs.respond(_trial(label, "audio_only", -40.0), PAPER_SPACE)
        if answer != label:
            c0, v0 = PAPER_SPACE.parts[label]
            c1, v1 = PAPER_SPACE.parts[answer]
            assert (c0 == c1) != (v0 == v1)  # exactly one part is wrong
            kinds.append(c0 == c1)
    assert np.mean(kinds) == pytest.approx(0.5, abs=0.05)


def test_plain_lists_are_confused_uniformly():
    space = LabelSpace(list("abcdef"))
    assert not space.is_grid
    (obs,) = make_panel(1, seed=1)
    answers = [obs.respond(_trial("a", "audio_only", -60.0), space)[0] for _ in range(3000)]
    counts = np.array([answers.count(x) for x in "bcdef"])
    assert counts.min() > 0.8 * counts.mean()


def test_reaction_times_are_slower_for_hard_trials_and_errors():
    (obs,) = make_panel(1, model=ObserverModel(speed_sd=0.0), seed=3)
    easy = [obs.respond(_trial("ba", "natural", 20.0), PAPER_SPACE) for _ in range(800)]
    hard = [obs.respond(_trial("ba", "audio_only", -30.0), PAPER_SPACE) for _ in range(800)]
    rt_easy = np.array([rt for _, rt in easy])
    rt_hard = np.array([rt for _, rt in hard])
    assert rt_easy.min() >= 150.0
    assert rt_hard.mean() > rt_easy.mean() + 200
    wrong = [rt for a, rt in hard if a != "ba"]
    right = [rt for a, rt in hard if a == "ba"]
    assert np.mean(wrong) > np.mean(right)


def test_panel_is_seeded_and_individual():
    a = make_panel(20, seed=5)
    b = make_panel(20, seed=5)
    assert [p.participant for p in a] == [f"sim-{i:02d}" for i in range(1, 21)]
    assert [p.shift_db for p in a] == [p.shift_db for p in b]
    assert np.std([p.shift_db for p in a]) > 0.5
    assert [p.participant for p in make_panel(120, seed=0)][:2] == ["sim-001", "sim-002"]


def test_simulated_session_goes_through_the_real_store(tmp_path):
    (obs,) = make_panel(1, seed=6)
    trials = plan_trials(clips=clip_specs(), seed=1, practice_trials=2)
    space = LabelSpace(labels_of(), rows=("b", "d", "sh"), columns=("a", "i"),
                       grid=[["ba", "bi"], ["da", "di"], ["sha", "shi"]])  # fmt: skip
    with ResponseStore(tmp_path / "r.sqlite") as store:
        session = start_session(
            store, participant=obs.participant, trials=trials, protocol_name="tiny",
            protocol_sha256="a", stimuli_sha256="b", stimuli_path="/", seed=1,
            randomisation="full", response_labels=labels_of(), kind="simulated",
        )  # fmt: skip
        assert run_simulated_session(session, obs, space, limit=10) == 10
        assert session.current.index == 10
        assert run_simulated_session(session, obs, space) == len(trials) - 10
        frame = store.to_dataframe()
    assert len(frame) == len(trials)
    assert set(frame["input"]) == {"simulated"} and set(frame["kind"]) == {"simulated"}
    assert frame["rt_ms"].min() >= 150.0


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: PsychometricCurve(-10.0, 0.0), "spread_db must be a positive number"),
        (lambda: PsychometricCurve(float("nan"), 3.0), "threshold_db must be finite"),
        (lambda: ObserverModel(lapse=1.0), r"lapse must be in \[0, 1\)"),
        (lambda: ObserverModel(vowel_error=-0.1), r"vowel_error must be in \[0, 1\)"),
        (lambda: ObserverModel(within_class={"natural": 1.5}), r"within_class\['natural'\]"),
        (lambda: ObserverModel(rt_tau_ms=-5), "rt_tau_ms must be >= 0"),
        (lambda: ObserverModel().curve("whispered"), "no psychometric curve for condition"),
        (lambda: ObserverModel().p_correct("natural", 0.0, n_labels=1), "n_labels must be >= 2"),
        (lambda: make_panel(0), "number of simulated participants must be >= 1"),
        (lambda: LabelSpace(["ba"]), "at least 2 labels"),
    ],
)
def test_bad_observer_parameters_are_refused(make, message):
    with pytest.raises(ConfigError, match=message):
        make()


def test_simulated_experiment_stores_a_truth_that_analysis_can_recover(tmp_path):
    from perceptual.experiment import load_experiment
    from perceptual.observer import simulate_experiment
    from tests.perceptual.experiment_helpers import make_stimulus_set

    folder, protocol = make_stimulus_set(tmp_path / "set", snrs=(-10.0, -25.0), clip_seconds=0.1)
    exp = load_experiment(folder, protocol)
    model = ObserverModel()
    with ResponseStore(tmp_path / "r.sqlite") as store:
        ids = simulate_experiment(
            store, protocol=exp.protocol, stimulus_set=exp.stimulus_set, n_participants=12,
            model=model, seed=8,
        )  # fmt: skip
        frame = store.to_dataframe(include_practice=False)
        shifts = {s.participant: s.participant_info["threshold_shift_db"] for s in store.sessions()}
    assert ids == [f"sim-{i:02d}" for i in range(1, 13)]
    n_labels = len(exp.protocol.response.labels)
    for (condition, snr), group in frame.groupby(["condition", "snr_db"]):
        truth = np.mean(
            [model.p_correct(condition, snr, n_labels=n_labels, shift_db=shifts[p])
             for p in group["participant"]]
        )  # fmt: skip
        se = np.sqrt(truth * (1 - truth) / len(group))
        assert abs(group["correct"].mean() - truth) < 4 * se + 1e-9, (condition, snr)


def test_simulated_confusions_use_the_shared_viseme_classes():
    # One vocabulary: the observer's classes are the phonetic table's (analysis scores with it).
    from perceptual.observer import default_viseme_classes
    from perceptual.phonetics import phonetic_table

    table = phonetic_table()
    classes = default_viseme_classes()
    for cid, row in table.consonants.items():
        assert classes[cid] == row["viseme"]
        assert classes[row["ipa"]] == row["viseme"]
    assert classes["j"] == "postalveolar" and classes["t"] == "alveolar_velar"
