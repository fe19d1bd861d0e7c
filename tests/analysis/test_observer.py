"""The model observer: recognisers, fusion, tables and the stimulus-level check (synthetic data)."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.observer.check import (
    BASELINE_FORMAT,
    checked_metrics,
    compare_stimulus_metrics,
    load_stimulus_baseline,
)
from analysis.observer.observer import ObserverSettings, TrainingToken, fit_observer
from analysis.observer.recognisers import (
    LabelHMMs,
    TemplateLDA,
    cross_validate,
    stratified_folds,
    with_deltas,
)
from analysis.observer.run import bootstrap_table1, visual_only_table
from avhead.cli import main
from avhead.errors import ConfigError
from perceptual.degrade import degrade_parameters
from perceptual.errors import StimulusError
from perceptual.observer import ObserverModel, PosteriorParticipant, load_posteriors

LABELS = ("b", "d", "f")


def _sequence(label: str, rng, n: int | None = None, noise: float = 0.15) -> np.ndarray:
    """A 2-D trajectory whose shape depends on the label (rise, fall, bump)."""
    n = n or int(rng.integers(8, 13))
    t = np.linspace(0, 1, n)
    shape = {"b": t, "d": 1 - t, "f": np.sin(np.pi * t)}[label]
    return np.stack([shape, 0.5 * shape], axis=1) + noise * rng.standard_normal((n, 2))


def _tokens(rng, per_label=8, noise=0.15):
    seqs, labels = [], []
    for label in LABELS:
        for _ in range(per_label):
            seqs.append(with_deltas(_sequence(label, rng, noise=noise)))
            labels.append(label)
    return seqs, labels


def test_with_deltas_shape_and_values():
    x = np.arange(8.0).reshape(4, 2)
    d = with_deltas(x)
    assert d.shape == (4, 4)
    np.testing.assert_allclose(d[1:-1, 2:], 2.0)  # central difference of a ramp of slope 2
    assert with_deltas(x[:1]).shape == (1, 4)


def test_stratified_folds_deal_each_label_over_the_folds():
    labels = ["a"] * 5 + ["b"] * 5
    folds = stratified_folds(labels, n_folds=5, seed=1)
    for label in "ab":
        assert sorted(folds[[i for i, x in enumerate(labels) if x == label]]) == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("make", [LabelHMMs, TemplateLDA])
def test_recognisers_separate_distinct_trajectories(make, rng):
    seqs, labels = _tokens(rng)
    folds = stratified_folds(labels, n_folds=4)
    scores, names = cross_validate(make, seqs, labels, folds)
    assert names == LABELS
    truth = np.array([names.index(x) for x in labels])
    assert np.mean(np.argmax(scores, axis=1) == truth) >= 0.9


def test_recognisers_are_at_chance_on_shuffled_labels(rng):
    seqs, labels = _tokens(rng, per_label=12)
    labels = list(rng.permutation(labels))
    folds = stratified_folds(labels, n_folds=4)
    scores, names = cross_validate(TemplateLDA, seqs, labels, folds)
    truth = np.array([names.index(x) for x in labels])
    assert np.mean(np.argmax(scores, axis=1) == truth) < 0.6


def test_unfitted_recogniser_and_bad_input_raise():
    with pytest.raises(AnalysisError, match="not fitted"):
        LabelHMMs().score([np.zeros((3, 2))])
    with pytest.raises(AnalysisError, match="one label per token"):
        TemplateLDA().fit([np.zeros((3, 2))], ["a", "b"])


def _training(rng, *, audio_noise: float, visual_noise: float) -> list[TrainingToken]:
    out = []
    for label in LABELS:
        for i in range(8):
            v = with_deltas(_sequence(label, rng, noise=visual_noise))
            a = [with_deltas(_sequence(label, rng, n=20, noise=audio_noise)) for _ in range(2)]
            out.append(TrainingToken(f"{label}{i}", label, v, {-10.0: a}))
    return out


def test_fusion_weight_follows_the_reliable_stream(rng):
    settings = ObserverSettings(n_draws=2, n_folds=4, recognisers=("lda",))
    # audio pure noise, visual clean: the weight goes to the visual stream (λ small)
    tokens = _training(rng, audio_noise=5.0, visual_noise=0.1)
    seeing = fit_observer(tokens, LABELS, settings)
    assert seeing.lambdas[-10.0] <= 0.3
    assert seeing.summary["visual"]["lda"]["cv_accuracy"] >= 0.9
    # and the other way round (λ weighs scores of different scales: compare, not absolute)
    tokens = _training(rng, audio_noise=0.1, visual_noise=5.0)
    obs = fit_observer(tokens, LABELS, settings)
    assert obs.lambdas[-10.0] > seeing.lambdas[-10.0]
    assert obs.summary["fusion"]["-10"]["cv_accuracy"] >= 0.9
    # a still mouth carries no visual evidence: equal visual scores
    fused, sv, sa = obs.scores(tokens[0].visual, tokens[0].audio[-10.0][0], -10.0, still=True)
    assert np.all(sv == 0) and np.argmax(fused) == np.argmax(sa)


def _trials(table: dict[str, list[int]], snr=-10.0) -> pd.DataFrame:
    rows = []
    for cond, hits in table.items():
        for i, ok in enumerate(hits):
            rows.append({"condition": cond, "snr_db": snr, "token": f"t{i}", "correct": bool(ok)})
    return pd.DataFrame(rows)


def test_bootstrap_table1_point_values_and_eq8():
    trials = _trials(
        {
            "audio_only": [1, 0, 0, 0],
            "natural": [1, 1, 1, 0],
            "synthetic_audio": [1, 1, 0, 0],
            "synthetic_true": [1, 1, 1, 0],
        }
    )
    t1 = bootstrap_table1(trials, n_resamples=500).iloc[0]
    assert (t1["C_A"], t1["C_N"], t1["C_S"]) == (0.25, 0.75, 0.5)
    assert t1["C_V"] == pytest.approx(1 - (0.75 - 0.5) / 0.75)
    assert t1["C_V_true"] == pytest.approx(1.0)
    assert t1["C_N_lo"] <= t1["C_N"] <= t1["C_N_hi"]


def test_a_still_mouth_scores_chance_visually():
    labels = ("b", "d", "f", "m", "p", "t")
    rows = []
    for i, lab in enumerate(labels * 2):
        rows.append(
            {
                "condition": "audio_only",
                "snr_db": -10.0,
                "label": lab,
                "token": f"t{i}",
                "visual_credit": 1 / 6,
                "visual_best": " ".join(labels),
            }
        )
        rows.append(
            {
                "condition": "natural",
                "snr_db": -10.0,
                "label": lab,
                "token": f"t{i}",
                "visual_credit": 1.0,
                "visual_best": lab,
            }
        )
    table = visual_only_table(pd.DataFrame(rows), labels, n_resamples=200)
    audio = table[(table["condition"] == "audio_only") & (table["viseme"] == "all")].iloc[0]
    assert audio["accuracy"] == pytest.approx(1 / 6)
    bil = table[(table["condition"] == "audio_only") & (table["viseme"] == "bilabial")].iloc[0]
    assert bil["viseme_accuracy"] == pytest.approx(0.5)  # 3 of the 6 labels are bilabial
    nat = table[(table["condition"] == "natural") & (table["viseme"] == "bilabial")].iloc[0]
    assert nat["accuracy"] == 1.0 and nat["n_tokens"] == 6
    assert list(table[table["condition"] == "natural"]["viseme"])[:2] == ["all", "bilabial"]


def _summary(bilabial: float, cv: float) -> dict:
    return {
        "visual_only": [
            {
                "condition": "synthetic_audio",
                "viseme": "bilabial",
                "viseme_accuracy": bilabial,
                "accuracy": bilabial,
            }
        ],
        "table1": [{"snr_db": -10.0, "C_V": cv, "C_A": 0.2}],
    }


def test_the_check_flags_a_drop_beyond_tolerance_only():
    base = checked_metrics(_summary(0.8, 0.6))
    assert base == {"visual_bilabial_synthetic_audio": 0.8, "cv_-10dB": 0.6}
    ok = compare_stimulus_metrics(base, checked_metrics(_summary(0.75, 0.62)), tolerance=0.1)
    assert not ok.regressed
    bad = compare_stimulus_metrics(base, checked_metrics(_summary(0.5, 0.62)), tolerance=0.1)
    assert bad.regressed and "REGRESSION" in bad.table()
    gone = compare_stimulus_metrics(base, {"cv_-10dB": 0.6}, tolerance=0.1)
    assert gone.regressed
    with pytest.raises(AnalysisError, match="tolerance"):
        compare_stimulus_metrics(base, base, tolerance=-1)


def test_stimulus_baseline_errors(tmp_path):
    with pytest.raises(AnalysisError, match="does not exist"):
        load_stimulus_baseline(tmp_path / "none.json")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "avhead-model-baseline"}))
    with pytest.raises(AnalysisError, match="expected a stimulus-check baseline"):
        load_stimulus_baseline(bad)
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"format": BASELINE_FORMAT, "version": 1, "checked": {}}))
    with pytest.raises(AnalysisError, match="'checked'"):
        load_stimulus_baseline(empty)


def test_check_cli_bad_input_exits_2(tmp_path, capsys):
    model = tmp_path / "m.avhmm"
    assert main(["check", "--model", str(model), "--baseline", "b.json"]) == 2
    assert "--corpus is required" in capsys.readouterr().err
    args = ["check", "--model", str(model), "--baseline", "b.json", "--corpus", "c"]
    assert main([*args, "--degrade", "frozen"]) == 2
    assert "--degrade needs --stimuli" in capsys.readouterr().err
    stim = ["check", "--stimuli", "protocols/grid-letters-check.toml", "--model", str(model)]
    assert main([*stim, "--baseline", str(tmp_path / "b.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error:") and err.count("\n") == 1


def test_observe_cli_refuses_a_folder_that_is_no_stimulus_set(tmp_path, capsys):
    assert main(["observe", str(tmp_path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error: avhead observe:") and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


NAMES = ("AUV0", "AUV11", "AUV2", "AUV14")


def test_degradations_do_what_they_say():
    t = np.linspace(0, 1, 25)
    p = np.stack([np.sin(6 * t) - 0.3, np.cos(5 * t), t, -t], axis=1)
    opened = degrade_parameters(p, kind="lips-open", names=NAMES, fps=25)
    assert opened[:, 0].min() >= np.median(p[:, 0]) and opened[:, 1].min() >= np.median(p[:, 1])
    np.testing.assert_array_equal(opened[:, 2:], p[:, 2:])
    # a token inside silence (closed rest before and after, as in every stimulus clip): the
    # lips still never close while it is spoken, nor in the silence
    word = np.r_[np.zeros(12), 0.8 * np.sin(np.linspace(0, np.pi, 8)) ** 2, np.zeros(12)]
    closure = np.r_[np.zeros(12), 0.6, 0.0, 0.0, 0.7, 0.8, 0.7, 0.5, 0.3, np.zeros(12)]
    clip = np.stack([closure, word, np.zeros_like(word), np.zeros_like(word)], axis=1)
    held = degrade_parameters(clip, kind="lips-open", names=NAMES, fps=25)
    assert held[:, 0].min() >= 0.6 and held[:, 1].min() >= 0.6
    assert np.median(clip[:, 0]) == 0.0  # what a median over the clip would have held
    late = degrade_parameters(p, kind="delay", names=NAMES, fps=25)
    np.testing.assert_array_equal(late[5:], p[:-5])  # 200 ms at 25 fps
    np.testing.assert_array_equal(late[:5], np.repeat(p[:1], 5, axis=0))
    assert not degrade_parameters(p, kind="frozen", names=NAMES, fps=25).any()
    np.testing.assert_array_equal(
        degrade_parameters(p, kind="reversed", names=NAMES, fps=25), p[::-1]
    )
    with pytest.raises(StimulusError, match="unknown degradation 'blur'"):
        degrade_parameters(p, kind="blur", names=NAMES, fps=25)
    with pytest.raises(StimulusError, match="expected parameters of shape"):
        degrade_parameters(p[:, :2], kind="frozen", names=NAMES, fps=25)


class _Trial:
    def __init__(self, sid, label):
        self.stimulus_id, self.label, self.condition, self.snr_db = sid, label, "natural", -10.0


class _Space:
    labels = LABELS


def test_posterior_participant_answers_from_the_posterior():
    model = ObserverModel(lapse=0.0)
    post = {"c1": {"b": 1.0, "d": 0.0, "f": 0.0}, "c2": {"b": 0.0, "d": 0.5, "f": 0.5}}
    who = PosteriorParticipant("p", model, 0.0, 1.0, np.random.default_rng(0), post, 1.0)
    assert {who.respond(_Trial("c1", "b"), _Space())[0] for _ in range(20)} == {"b"}
    answers = [who.respond(_Trial("c2", "d"), _Space())[0] for _ in range(400)]
    assert set(answers) == {"d", "f"} and 150 < answers.count("d") < 250
    cold = PosteriorParticipant("q", model, 0.0, 1.0, np.random.default_rng(0), post, 0.02)
    soft = {"c3": {"b": 0.4, "d": 0.3, "f": 0.3}}
    cold.posteriors = soft
    assert {cold.respond(_Trial("c3", "b"), _Space())[0] for _ in range(50)} == {"b"}


def test_load_posteriors_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_posteriors(tmp_path)
    path = tmp_path / "posteriors.csv"
    path.write_text("clip,label\nx,b\n")
    with pytest.raises(ConfigError, match="expected columns 'clip' and p_<label>"):
        load_posteriors(path)
    path.write_text("clip,p_b,p_d\nx,0.5,zz\n")
    with pytest.raises(ConfigError, match="line 2"):
        load_posteriors(path)
    path.write_text("clip,p_b,p_d\nx,0.25,0.75\n")
    assert load_posteriors(tmp_path) == {"x": {"b": 0.25, "d": 0.75}}
    assert math.isclose(sum(load_posteriors(path)["x"].values()), 1.0)
