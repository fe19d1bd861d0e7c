import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.responses import CONDITIONS, responses_from_frame
from analysis.simulate import PAPER_TABLE1, simulate_responses
from perceptual.phonetics import named_label_set


def test_design_and_columns():
    frame, truth = simulate_responses(n_participants=3, repetitions=2, rng=1)
    assert len(frame) == 3 * 27 * 4 * 3 * 2
    assert set(frame.columns) >= {
        "participant",
        "session",
        "trial",
        "condition",
        "snr_db",
        "stimulus_label",
        "response",
        "correct",
        "rt_ms",
        "token",
        "stimulus_id",
        "role",
    }
    counts = frame.groupby(["participant", "condition", "snr_db", "stimulus_label"]).size()
    assert (counts == 2).all()
    assert (frame["correct"] == (frame["response"] == frame["stimulus_label"])).all()
    assert (
        frame.groupby("participant")["trial"]
        .apply(lambda t: sorted(t) == list(range(1, 649)))
        .all()
    )
    assert list(truth.scores.columns) == list(CONDITIONS)
    responses_from_frame(frame)  # valid input


def test_truth_matches_large_sample():
    frame, truth = simulate_responses(n_participants=400, rng=2, sd_item=0.8)
    means = frame.groupby(["snr_db", "condition"])["correct"].mean()
    for snr in truth.scores.index:
        for condition in truth.scores.columns:
            assert means[(snr, condition)] == pytest.approx(
                truth.scores.loc[snr, condition], abs=0.02
            )
    assert truth.scores.loc[-10.0, "audio_only"] == PAPER_TABLE1[-10.0]["audio_only"]
    np.testing.assert_allclose(
        truth.cv["synthetic_audio"], [0.684590, 0.706099, 0.766518], atol=1e-6
    )


def test_wrong_answers_prefer_similar_labels():
    frame, _ = simulate_responses(n_participants=30, rng=3, sharpness=2.0)
    wrong = frame[frame["correct"] == 0]
    same_vowel = (wrong["stimulus_label"].str[-1] == wrong["response"].str[-1]).mean()
    assert same_vowel == pytest.approx(0.8, abs=0.03)  # uniform guessing would give 8/26
    trials = responses_from_frame(frame).trials
    wrong = trials[~trials["correct_consonant"]]
    bilabial = {"b", "p", "m"}
    stim_b = wrong["stimulus_consonant"].isin(bilabial)
    resp_b = wrong["response_consonant"].isin(bilabial)
    audio = wrong["condition"] == "audio_only"
    # with the face visible, a wrong answer to a bilabial stays bilabial more often
    assert resp_b[stim_b & ~audio].mean() > resp_b[stim_b & audio].mean() + 0.1


def test_fixed_item_effects_and_seed():
    effects = dict.fromkeys(named_label_set("cv27").labels, 0.0)
    a, ta = simulate_responses(n_participants=2, item_effects=effects, rng=5)
    b, _ = simulate_responses(n_participants=2, item_effects=effects, rng=5)
    assert a.equals(b)
    assert set(ta.item_effects.values()) == {0.0}


def test_bad_arguments():
    with pytest.raises(AnalysisError, match="must be >= 1"):
        simulate_responses(n_participants=0)
    with pytest.raises(AnalysisError, match="scores must be in"):
        simulate_responses(scores={-10.0: dict.fromkeys(CONDITIONS, 1.0)})
    with pytest.raises(AnalysisError, match="has no 'natural'"):
        simulate_responses(scores={-10.0: {"audio_only": 0.5}})
    with pytest.raises(AnalysisError, match="unknown condition"):
        simulate_responses(conditions=("video",))


def test_item_population_truth():
    # averaged over many simulated experiments (new items each time), the scores hit the truth
    means = []
    for seed in range(30):
        frame, truth = simulate_responses(
            n_participants=20, item_population=True, sd_item=1.0, rng=seed
        )
        means.append(frame.groupby(["snr_db", "condition"])["correct"].mean())
    mean = sum(means) / len(means)
    for (snr, condition), value in mean.items():
        assert value == pytest.approx(truth.scores.loc[snr, condition], abs=0.02)
