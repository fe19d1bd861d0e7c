"""AMSE and ACC against values computed by hand (see the comments)."""

import logging

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.metrics import acc, amse, utterance_scores

# utterance 1, parameter 1: true 0 1 2 3 (mean 1.5, population variance 1.25),
#   estimate 0 1 2 5 (errors 0 0 0 2, MSE 1) -> AMSE 1 / 1.25 = 0.8;
#   centred true -1.5 -0.5 0.5 1.5, centred estimate -2 -1 0 3 -> covariance 8/4 = 2,
#   estimate variance 14/4 = 3.5 -> ACC 2 / sqrt(1.25 * 3.5)
# utterance 1, parameter 2: true 1 -1 1 -1 (variance 1), estimate half of it:
#   MSE 0.25 -> AMSE 0.25; perfectly correlated -> ACC 1
U1_TRUE = np.array([[0, 1], [1, -1], [2, 1], [3, -1]], dtype=float)
U1_EST = np.array([[0, 0.5], [1, -0.5], [2, 0.5], [5, -0.5]])
U1_ACC_1 = 2 / np.sqrt(1.25 * 3.5)
# utterance 2, parameter 1: true 1 1 3 3 (variance 1), constant estimate 2: MSE 1 -> AMSE 1,
#   ACC undefined (the estimate has no variance); parameter 2 exact: AMSE 0, ACC 1
U2_TRUE = np.array([[1, 0], [1, 2], [3, 0], [3, 2]], dtype=float)
U2_EST = np.array([[2, 0], [2, 2], [2, 0], [2, 2]], dtype=float)


def test_one_utterance():
    assert amse(U1_TRUE, U1_EST) == pytest.approx((0.8 + 0.25) / 2)
    assert acc(U1_TRUE, U1_EST) == pytest.approx((U1_ACC_1 + 1.0) / 2)
    np.testing.assert_allclose(amse(U1_TRUE, U1_EST, per_parameter=True), [0.8, 0.25])
    np.testing.assert_allclose(acc(U1_TRUE, U1_EST, per_parameter=True), [U1_ACC_1, 1.0])
    a, c = utterance_scores(U1_TRUE, U1_EST)
    np.testing.assert_allclose(a, [0.8, 0.25])
    np.testing.assert_allclose(c, [U1_ACC_1, 1.0])


def test_perfect_estimate_and_a_single_parameter():
    assert amse(U1_TRUE, U1_TRUE) == 0.0
    assert acc(U1_TRUE, U1_TRUE) == pytest.approx(1.0)
    assert amse(U1_TRUE[:, 0], U1_EST[:, 0]) == pytest.approx(0.8)  # 1-D input: one parameter
    assert acc(U1_TRUE[:, 0], -U1_TRUE[:, 0]) == pytest.approx(-1.0)


def test_mean_over_utterances():
    # per parameter: AMSE (0.8 + 1) / 2 and (0.25 + 0) / 2; ACC: the undefined value is skipped
    np.testing.assert_allclose(
        amse([U1_TRUE, U2_TRUE], [U1_EST, U2_EST], per_parameter=True), [0.9, 0.125]
    )
    assert amse([U1_TRUE, U2_TRUE], [U1_EST, U2_EST]) == pytest.approx((0.9 + 0.125) / 2)
    np.testing.assert_allclose(
        acc([U1_TRUE, U2_TRUE], [U1_EST, U2_EST], per_parameter=True), [U1_ACC_1, 1.0]
    )


def test_pooled_over_frames():
    # parameter 1 pooled: true 0 1 2 3 1 1 3 3 (mean 1.75, variance 34/8 - 1.75² = 1.1875),
    #   squared errors 0 0 0 4 1 1 1 1 (MSE 1) -> AMSE 1 / 1.1875;
    #   estimate 0 1 2 5 2 2 2 2 (mean 2, variance 14/8), covariance 8/8 = 1
    # parameter 2 pooled: true 1 -1 1 -1 0 2 0 2 (mean 0.5, variance 1.25), MSE 1/8 -> 0.1;
    #   estimate mean 0.5, variance 7/8, covariance 1
    p1_amse, p2_amse = 1 / 1.1875, 0.125 / 1.25
    p1_acc, p2_acc = 1 / np.sqrt(1.1875 * 1.75), 1 / np.sqrt(1.25 * 0.875)
    pooled = {"aggregate": "pooled"}
    np.testing.assert_allclose(
        amse([U1_TRUE, U2_TRUE], [U1_EST, U2_EST], per_parameter=True, **pooled),
        [p1_amse, p2_amse],
    )
    assert acc([U1_TRUE, U2_TRUE], [U1_EST, U2_EST], **pooled) == pytest.approx(
        (p1_acc + p2_acc) / 2
    )


def test_constant_true_trajectory_is_undefined(caplog):
    caplog.set_level(logging.WARNING, logger="analysis.metrics")
    true = np.column_stack([np.ones(5), np.arange(5.0)])
    est = np.column_stack([np.arange(5.0), np.arange(5.0)])
    values = amse(true, est, per_parameter=True)
    assert np.isnan(values[0]) and values[1] == 0.0
    assert amse(true, est) == 0.0  # the mean skips the undefined parameter
    assert "AMSE undefined for 1 parameter" in caplog.text
    assert np.isnan(acc(np.ones((4, 1)), np.arange(4.0)[:, None]))


def test_invariances(rng):
    true = rng.normal(size=(50, 4))
    est = true + 0.3 * rng.normal(size=(50, 4))
    # ACC ignores offsets and positive scales of the estimate; AMSE is in units of σ_r
    assert acc(true, 3 * est + 7) == pytest.approx(acc(true, est))
    scale = np.array([1.0, 10.0, 0.1, 5.0])
    assert amse(true * scale, est * scale) == pytest.approx(amse(true, est))
    np.testing.assert_allclose(
        acc(true, est, per_parameter=True),
        [np.corrcoef(true[:, r], est[:, r])[0, 1] for r in range(4)],
    )


@pytest.mark.parametrize(
    ("true", "est", "match"),
    [
        (np.zeros((5, 4)), np.zeros((5, 3)), r"same shape .* got \(5, 4\) and \(5, 3\)"),
        (np.zeros((1, 4)), np.zeros((1, 4)), r"n_frames >= 2"),
        (np.full((5, 2), np.nan), np.zeros((5, 2)), "NaN or infinite"),
        ([np.zeros((5, 2))], [np.zeros((5, 2))] * 2, "as many estimated as true utterances"),
        (
            [np.zeros((5, 2)), np.zeros((4, 2))],
            [np.zeros((5, 2)), np.zeros((5, 2))],
            "utterance 1:",
        ),
    ],
)
def test_bad_input(true, est, match):
    with pytest.raises(AnalysisError, match=match):
        amse(true, est)


def test_bad_aggregate():
    with pytest.raises(AnalysisError, match="aggregate must be one of"):
        acc(U1_TRUE, U1_EST, aggregate="median")
