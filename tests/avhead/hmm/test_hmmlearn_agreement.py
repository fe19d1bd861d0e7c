"""(c) Per-iteration log-likelihoods equal hmmlearn's GMMHMM(covariance_type="full").

hmmlearn 0.3.3 accumulates the covariance statistics around the means of the *previous*
iteration (``centered = X - self.means_`` in the E-step), so its covariance update is
Σ_exact + (μ_new − μ_old)(μ_new − μ_old)ᵀ rather than the exact M-step avhead implements
(hmmlearn PR #516 discusses rewriting it). The comparison is therefore made (1) with stock
hmmlearn when means or covariances are held fixed, where both updates are the same formula,
and (2) with every parameter updated against hmmlearn with that one term corrected.
"""

import numpy as np
import pytest

hmm = pytest.importorskip("hmmlearn.hmm")

from avhead.hmm import AVHMM  # noqa: E402
from avhead.hmm.init import kmeans_init  # noqa: E402


class ExactGMMHMM(hmm.GMMHMM):
    """hmmlearn's GMMHMM with the covariance centred on the new means."""

    def _do_mstep(self, stats):
        old = self.means_.copy()
        super()._do_mstep(stats)
        if "c" in self.params and "m" in self.params:
            delta = self.means_ - old
            self.covars_ = self.covars_ - delta[..., :, None] * delta[..., None, :]


@pytest.fixture
def problem(make_params, sample, rng):
    true = make_params(rng, n_states=3, n_mixtures=2, n_features=3, separation=2.0)
    X, lengths = sample(true, 5, 60, seed=21)
    X = X * 3.0 + 10.0  # hmmlearn works in data units, avhead standardises internally
    start = kmeans_init(
        X, lengths, n_states=3, n_mixtures=2, covariance_type="full",
        covariance_floor=1e-3, rng=np.random.default_rng(0),
    )  # fmt: skip
    return X, lengths, start


def run_both(X, lengths, start, params, reference_cls, n_iter=8):
    ref = reference_cls(
        n_components=3, n_mix=2, covariance_type="full", n_iter=n_iter, tol=-np.inf,
        params=params, init_params="", implementation="log",
    )  # fmt: skip
    ours = AVHMM(
        3, 2, "full", n_iter=n_iter, tol=0.0, covariance_floor=1e-9, min_count=0.0,
        transition_floor=0.0, params=params, init_params="",
    )  # fmt: skip
    for model in (ref, ours):
        model.startprob_ = np.array(start.startprob)
        model.transmat_ = np.array(start.transmat)
        model.weights_ = np.array(start.weights)
        model.means_ = np.array(start.means)
        model.covars_ = np.array(start.covars)
    ref.fit(X, lengths)
    ours.fit(X, lengths)
    return np.array(ref.monitor_.history), np.array(ours.monitor_.history), ref, ours


@pytest.mark.parametrize("params", ["stcw", "stmw"])
def test_equal_to_stock_hmmlearn(problem, params):
    X, lengths, start = problem
    theirs, ours, ref, model = run_both(X, lengths, start, params, hmm.GMMHMM)
    assert len(ours) == len(theirs) == 8
    np.testing.assert_allclose(ours, theirs, rtol=1e-6)
    assert ours[-1] - ours[0] > 1.0  # the parameters did move
    np.testing.assert_allclose(model.means_, ref.means_, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(model.covars_, ref.covars_, rtol=1e-6, atol=1e-8)


def test_equal_to_exact_hmmlearn_with_every_parameter(problem):
    X, lengths, start = problem
    theirs, ours, ref, model = run_both(X, lengths, start, "stmcw", ExactGMMHMM)
    np.testing.assert_allclose(ours, theirs, rtol=1e-6)
    np.testing.assert_allclose(model.transmat_, ref.transmat_, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(model.covars_, ref.covars_, rtol=1e-6, atol=1e-8)
    # and stock hmmlearn really differs after the first M-step
    stock, *_ = run_both(X, lengths, start, "stmcw", hmm.GMMHMM)
    assert stock[0] == pytest.approx(ours[0], rel=1e-9)
    assert abs(stock[2] - ours[2]) > 1e-6 * abs(ours[2])
