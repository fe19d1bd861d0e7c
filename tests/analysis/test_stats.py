import numpy as np
import pytest
from scipy.special import logit

from analysis.errors import AnalysisError
from analysis.responses import responses_from_frame
from analysis.simulate import simulate_responses
from analysis.stats import cluster_logit, gee_logit


@pytest.mark.parametrize("fit", [cluster_logit, gee_logit])
def test_cells_are_reproduced(responses, fit):
    result = fit(responses)
    assert result.converged
    coef = result.coefficients.set_index("term")["estimate"]
    p = responses.trials.groupby(["condition", "snr_db"], observed=True)["correct"].mean()
    assert coef["Intercept"] == pytest.approx(logit(p[("audio_only", -10.0)]), abs=1e-6)
    nat = coef["Intercept"] + coef["natural"] + coef["SNR -20 dB"] + coef["natural x SNR -20 dB"]
    assert nat == pytest.approx(logit(p[("natural", -20.0)]), abs=1e-6)
    assert list(result.terms["term"]) == ["condition", "SNR", "condition x SNR"]
    assert list(result.terms["df"]) == [3, 2, 6]
    assert result.n_obs == 6480 and result.n_participants == 20
    # vision helps a lot in the simulated truth
    c = result.contrasts.set_index(["snr_db", "contrast"])
    row = c.loc[(-15.0, "natural vs audio_only")]
    assert row["odds_ratio"] > 2 and row["p"] < 1e-4
    assert row["ci_low"] < row["odds_ratio"] < row["ci_high"]
    assert (result.coefficients["se"] > 0).all()


def test_no_condition_effect_when_there_is_none():
    scores = {snr: {"audio_only": 0.5, "natural": 0.5} for snr in (-10.0, -20.0)}
    frame, _ = simulate_responses(
        n_participants=20, scores=scores, conditions=("audio_only", "natural"), rng=4
    )
    result = cluster_logit(responses_from_frame(frame))
    terms = result.terms.set_index("term")
    assert terms.loc["condition", "p"] > 0.01
    assert terms.loc["condition x SNR", "p"] > 0.01


def test_cluster_errors_are_wider_than_naive(responses):
    import statsmodels.api as sm

    from analysis.stats import _design

    y, X, *_ = _design(responses, "syllable")
    naive = np.asarray(sm.GLM(y, X, family=sm.families.Binomial()).fit().bse)
    robust = cluster_logit(responses).coefficients["se"].to_numpy()
    # participants and items vary (logit sds 0.5 + 0.3 and 0.5 in the simulation), so the error
    # of a cell level must grow; within-participant contrasts need not (the shifts cancel)
    assert robust[0] > 1.3 * naive[0]


def test_needs_two_conditions():
    frame, _ = simulate_responses(
        n_participants=5, scores={-10.0: {"natural": 0.6}}, conditions=("natural",), rng=1
    )
    with pytest.raises(AnalysisError, match="at least two conditions"):
        cluster_logit(responses_from_frame(frame, source="one.csv"))


def test_needs_participants():
    frame, _ = simulate_responses(n_participants=2, rng=1)
    r = responses_from_frame(frame, source="two.csv")
    with pytest.raises(AnalysisError, match="at least 3 participants"):
        gee_logit(r)
    with pytest.raises(AnalysisError, match="at least 3 participants and 3 items"):
        cluster_logit(r)


def test_bad_scoring(responses):
    with pytest.raises(AnalysisError, match="scoring must be one of"):
        cluster_logit(responses, scoring="vowel")


def test_consonant_scoring(responses):
    result = gee_logit(responses, scoring="consonant")
    p = responses.trials.groupby(["condition", "snr_db"], observed=True)["correct_consonant"].mean()
    coef = result.coefficients.set_index("term")["estimate"]
    assert coef["Intercept"] == pytest.approx(logit(p[("audio_only", -10.0)]), abs=1e-6)
