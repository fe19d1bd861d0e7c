import numpy as np
import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.intelligibility import (
    bootstrap_ci,
    intelligibility_scores,
    proportion_correct,
    visual_contribution,
)
from analysis.responses import responses_from_frame
from analysis.simulate import simulate_responses

# The paper's Table 1 (section 6.2): C_A, C_N, C_S and its printed C_V column.
PAPER = np.array(
    [
        [0.5704, 0.8426, 0.7071, 0.7407],
        [0.4852, 0.7944, 0.6431, 0.6796],
        [0.3704, 0.7389, 0.5919, 0.5963],
    ]
)


def test_eq8_on_the_papers_scores():
    # eq. (8) from the printed C_A, C_N, C_S, computed by hand:
    # 1 - (0.8426 - 0.7071) / (1 - 0.5704) = 1 - 0.1355 / 0.4296 = 0.684590...
    cv = visual_contribution(c_a=PAPER[:, 0], c_n=PAPER[:, 1], c_s=PAPER[:, 2])
    np.testing.assert_allclose(cv, [0.684590, 0.706099, 0.766518], atol=1e-6)


def test_papers_printed_cv_column_is_not_eq8_of_its_scores():
    # Documented discrepancy (docs/analysis.md): the paper's C_V column (0.7407, 0.6796,
    # 0.5963) cannot be obtained from its own C_A, C_N, C_S with eq. (8); its values are exact
    # multiples of 1/540 (20 participants x 27 syllables), like C_A and C_N.
    cv = visual_contribution(c_a=PAPER[:, 0], c_n=PAPER[:, 1], c_s=PAPER[:, 2])
    assert np.all(np.abs(cv - PAPER[:, 3]) > 0.02)
    np.testing.assert_allclose(PAPER[:, 3] * 540, np.round(PAPER[:, 3] * 540), atol=0.03)
    np.testing.assert_allclose(PAPER[:, 0] * 540, np.round(PAPER[:, 0] * 540), atol=0.03)


def test_eq8_recovers_the_printed_cv_from_consistent_scores():
    # the inverse: with C_S chosen by eq. (8), the printed C_V comes back to 1e-4
    c_a, c_n, c_v = PAPER[:, 0], PAPER[:, 1], PAPER[:, 3]
    c_s = c_n - (1 - c_v) * (1 - c_a)
    np.testing.assert_allclose(visual_contribution(c_a=c_a, c_n=c_n, c_s=c_s), c_v, atol=1e-4)


def test_eq8_edge_cases():
    assert visual_contribution(c_a=0.5, c_n=0.8, c_s=0.8) == pytest.approx(1.0)
    assert visual_contribution(c_a=0.5, c_n=0.8, c_s=0.5) == pytest.approx(0.4)
    assert np.isnan(visual_contribution(c_a=1.0, c_n=1.0, c_s=1.0))
    assert isinstance(visual_contribution(c_a=0.2, c_n=0.5, c_s=0.4), float)


def _frame(rows):
    return pd.DataFrame(
        rows, columns=["participant", "condition", "snr_db", "stimulus_label", "response"]
    )


def test_proportion_correct_counts():
    r = responses_from_frame(
        _frame(
            [
                ("p1", "natural", -10, "ba", "ba"),
                ("p1", "natural", -10, "bi", "ba"),
                ("p1", "natural", -10, "da", "da"),
                ("p1", "natural", -15, "da", "ta"),
                ("p2", "natural", -10, "ba", "bu"),
            ]
        )
    )
    table = proportion_correct(r).set_index(["participant", "snr_db"])
    assert table.loc[("p1", -10.0), "n_trials"] == 3
    assert table.loc[("p1", -10.0), "p_correct"] == pytest.approx(2 / 3)
    assert table.loc[("p1", -15.0), "p_correct"] == 0
    cons = proportion_correct(r, scoring="consonant").set_index(["participant", "snr_db"])
    assert cons.loc[("p1", -10.0), "p_correct"] == 1.0  # "bi" answered "ba": consonant right
    assert cons.loc[("p2", -10.0), "p_correct"] == 1.0


def test_scores_summary_and_table1(responses):
    scores = intelligibility_scores(responses, n_resamples=999)
    per = scores.per_participant
    cell = per[(per["condition"] == "natural") & (per["snr_db"] == -15)]
    row = scores.summary.query("condition == 'natural' and snr_db == -15").iloc[0]
    assert row["mean"] == pytest.approx(cell["p_correct"].mean())
    assert row["sd"] == pytest.approx(cell["p_correct"].std(ddof=1))
    assert row["ci_low"] < row["mean"] < row["ci_high"]
    t1 = scores.table1()
    assert list(t1.columns) == ["C_A", "C_N", "C_S", "C_V"]
    assert list(t1.index) == [-10.0, -15.0, -20.0]
    expected = visual_contribution(c_a=t1["C_A"], c_n=t1["C_N"], c_s=t1["C_S"])
    np.testing.assert_allclose(t1["C_V"], expected)
    t1_true = scores.table1(synthetic="synthetic_true")
    assert not np.allclose(t1_true["C_S"], t1["C_S"])
    cvp = scores.cv_participants
    assert len(cvp) == 20 * 3 * 2
    row = cvp.iloc[0]
    assert row["cv"] == pytest.approx(1 - (row["c_n"] - row["c_s"]) / (1 - row["c_a"]))


def test_consonant_scores_are_higher(responses):
    syl = intelligibility_scores(responses, n_resamples=200).summary["mean"].to_numpy()
    con = intelligibility_scores(responses, scoring="consonant", n_resamples=200).summary
    assert np.all(con["mean"].to_numpy() >= syl)


def test_known_truth_is_recovered():
    # 200 participants: intervals are narrow; the truth must lie inside every 99 % interval.
    frame, truth = simulate_responses(n_participants=200, rng=11)
    scores = intelligibility_scores(
        responses_from_frame(frame), confidence=0.99, n_resamples=2000, seed=3
    )
    for _, row in scores.summary.iterrows():
        true = truth.scores.loc[row["snr_db"], row["condition"]]
        assert row["ci_low"] <= true <= row["ci_high"], (row["snr_db"], row["condition"])
        assert abs(row["mean"] - true) < 0.03
    for _, row in scores.cv.iterrows():
        true = truth.cv.loc[row["snr_db"], row["synthetic"]]
        assert row["ci_low"] <= true <= row["ci_high"], (row["snr_db"], row["synthetic"])
        assert abs(row["cv"] - true) < 0.08


def test_intervals_are_reproducible(responses):
    a = intelligibility_scores(responses, n_resamples=500, seed=5).cv
    b = intelligibility_scores(responses, n_resamples=500, seed=5).cv
    pd.testing.assert_frame_equal(a, b)


def test_degenerate_bootstrap_gives_nan():
    low, high = bootstrap_ci((np.ones(10),), lambda x, axis=-1: x.mean(axis=axis))
    assert np.isnan(low) and np.isnan(high)
    low, high = bootstrap_ci((np.array([0.1, 0.2]),), lambda x, axis=-1: x.mean(axis=axis))
    assert np.isnan(low)


def test_perfect_audio_gives_undefined_participant_cv():
    rows = []
    for p in ("p1", "p2", "p3", "p4"):
        for label, resp_a, resp_n, resp_s in (("ba", "ba", "ba", "da"), ("da", "ba", "da", "da")):
            rows.append((p, "audio_only", -10, label, label if p == "p1" else resp_a))
            rows.append((p, "natural", -10, label, resp_n))
            rows.append((p, "synthetic_audio", -10, label, resp_s))
    scores = intelligibility_scores(responses_from_frame(_frame(rows)), n_resamples=200)
    cv = scores.cv.iloc[0]
    assert cv["n_undefined"] == 1
    assert cv["n_participants"] == 4
    assert np.isfinite(cv["cv"])


def test_missing_condition_has_no_cv():
    r = responses_from_frame(
        _frame([("p1", "natural", -10, "ba", "ba"), ("p1", "audio_only", -10, "ba", "da")])
    )
    scores = intelligibility_scores(r, n_resamples=200)
    assert scores.cv.empty
    assert np.isnan(scores.table1()["C_V"]).all()


def test_bad_arguments(responses):
    with pytest.raises(AnalysisError, match="scoring must be one of"):
        intelligibility_scores(responses, scoring="word")
    with pytest.raises(AnalysisError, match="confidence must be in"):
        intelligibility_scores(responses, confidence=95)
    with pytest.raises(AnalysisError, match="n_resamples must be at least 100"):
        intelligibility_scores(responses, n_resamples=10)
    with pytest.raises(AnalysisError, match="synthetic must be one of"):
        intelligibility_scores(responses, n_resamples=100).table1(synthetic="natural")


def test_consonant_scoring_needs_splitting_labels():
    r = responses_from_frame(_frame([("p1", "natural", -10, "yes", "hello")]), labels="yes,hello")
    with pytest.raises(AnalysisError, match="consonant-only scoring needs labels"):
        proportion_correct(r, scoring="consonant")


def test_expanded_level():
    from analysis.intelligibility import expanded_level

    # sqrt(20/19) * t_19(0.975) = 1.02598 * 2.09302 = 2.14739; 1 - 2 Phi(-2.14739) = 0.96824
    assert expanded_level(0.95, 20) == pytest.approx(0.96824, abs=1e-5)
    assert expanded_level(0.95, 10) > expanded_level(0.95, 20) > expanded_level(0.95, 40) > 0.95
    assert expanded_level(0.95, 100000) == pytest.approx(0.95, abs=1e-4)


def test_expansion_widens_intervals(responses):
    plain = intelligibility_scores(responses, n_resamples=999, expand=False)
    wide = intelligibility_scores(responses, n_resamples=999, expand=True)
    assert wide.expanded and not plain.expanded
    w_plain = (plain.cv["ci_high"] - plain.cv["ci_low"]).to_numpy()
    w_wide = (wide.cv["ci_high"] - wide.cv["ci_low"]).to_numpy()
    assert np.all(w_wide > w_plain)
    np.testing.assert_allclose(wide.cv["cv"], plain.cv["cv"])
