import itertools

import numpy as np
import pytest

from avhead.errors import ConfigError, ModelError
from avhead.hmm import AVHMM
from avhead.hmm.init import kmeans_init


def per_frame(model, X, lengths):
    return model.score(X, lengths) / len(X)


@pytest.mark.parametrize("cov_type", ["full", "diag"])
def test_recovers_known_model(make_params, sample, rng, cov_type):
    """(a) Held-out log-likelihood of the fitted model is close to the true model's."""
    true = make_params(rng, n_states=3, n_mixtures=2, n_features=4, covariance_type=cov_type)
    X, lengths = sample(true, 20, 200, seed=1)
    X_test, lengths_test = sample(true, 10, 200, seed=1000)
    model = AVHMM(3, 2, cov_type, n_iter=100, tol=1e-7, random_state=0).fit(X, lengths)
    reference = AVHMM.from_params(true)
    gap = per_frame(reference, X_test, lengths_test) - per_frame(model, X_test, lengths_test)
    assert abs(gap) < 0.05  # nats per frame; the training set is 4,000 frames
    # the fitted states are the true ones up to a permutation: Viterbi paths agree
    _, true_states = AVHMM.from_params(true).decode(X_test, lengths_test)
    fitted_states = model.predict(X_test, lengths_test)
    agree = max(
        np.mean(true_states == perm[fitted_states])
        for perm in map(np.array, itertools.permutations(range(3)))
    )
    assert agree > 0.95


@pytest.mark.parametrize("cov_type", ["full", "diag"])
def test_log_likelihood_never_decreases(make_params, sample, rng, cov_type):
    """(b) EM is monotone, also when the covariance floor is active."""
    true = make_params(rng, n_states=4, n_mixtures=3, n_features=5, covariance_type=cov_type)
    X, lengths = sample(true, 8, 100, seed=7)
    X[:, 4] = X[:, 0] - X[:, 1] + 1e-4 * rng.normal(size=len(X))  # near-singular: floor binds
    model = AVHMM(4, 3, cov_type, n_iter=60, tol=0.0, random_state=3).fit(X, lengths)
    history = np.array(model.monitor_.history)
    assert model.monitor_.reseeded == []
    assert len(history) > 10
    assert np.all(np.diff(history) >= -1e-9 * np.abs(history[:-1]))
    assert history[-1] > history[0]


def test_monitor_and_convergence(make_params, sample, rng):
    X, lengths = sample(make_params(rng), 5, 100, seed=2)
    model = AVHMM(3, 2, n_iter=200, tol=1e-5, random_state=0).fit(X, lengths)
    mon = model.monitor_
    assert mon.converged and mon.iter < 200
    assert 0 <= mon.relative_change < 1e-5
    assert len(mon.times) == mon.iter and all(t > 0 for t in mon.times)
    assert mon.to_dict()["history"] == mon.history
    capped = AVHMM(3, 2, n_iter=2, tol=0.0, random_state=0).fit(X, lengths)
    assert capped.monitor_.iter == 2 and not capped.monitor_.converged


def test_same_seed_same_model(make_params, sample, rng):
    X, lengths = sample(make_params(rng), 4, 80, seed=3)
    a = AVHMM(3, 2, n_iter=5, random_state=11).fit(X, lengths)
    b = AVHMM(3, 2, n_iter=5, random_state=11).fit(X, lengths)
    assert a.params_.allclose(b.params_, rtol=0.0)


def test_learned_attributes_are_in_data_units(make_params, sample, rng):
    true = make_params(rng)
    X, lengths = sample(true, 10, 150, seed=4)
    X = X * 1000.0 + 5e4  # far from standardised
    model = AVHMM(3, 2, n_iter=50, random_state=0).fit(X, lengths)
    assert np.all(np.isfinite(model.means_))
    assert model.means_.min() > 4e4
    assert model.covars_.shape == (3, 2, 4, 4)
    np.testing.assert_allclose(model.weights_.sum(axis=1), 1.0)
    np.testing.assert_allclose(model.transmat_.sum(axis=1), 1.0)
    # same fit in standardised units, up to the affine map
    Xs = (X - 5e4) / 1000.0
    ref = AVHMM(3, 2, n_iter=50, random_state=0).fit(Xs, lengths)
    assert model.score(X, lengths) == pytest.approx(
        ref.score(Xs, lengths) - len(X) * 4 * np.log(1000.0), rel=1e-6
    )


def test_sample_follows_the_model(make_params, rng):
    params = make_params(rng, n_states=2, n_mixtures=1, n_features=2, stay=0.9)
    model = AVHMM.from_params(params)
    X, states = model.sample(20000, random_state=0)
    assert X.shape == (20000, 2) and states.shape == (20000,)
    for j in range(2):
        np.testing.assert_allclose(X[states == j].mean(axis=0), params.means[j, 0], atol=0.05)
        np.testing.assert_allclose(np.cov(X[states == j].T), params.covars[j, 0], atol=0.08)
    stays = np.mean(states[1:] == states[:-1])
    assert stays == pytest.approx(0.9, abs=0.01)


def test_predict_proba_and_decode(make_params, sample, rng):
    params = make_params(rng, separation=5.0)
    X, lengths = sample(params, 3, 50, seed=5)
    model = AVHMM.from_params(params)
    post = model.predict_proba(X, lengths)
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    logprob, states = model.decode(X, lengths)
    assert logprob <= model.score(X, lengths)
    assert np.mean(post.argmax(axis=1) == states) > 0.9


def test_reseeds_starved_components(sample, make_params, rng):
    """A component initialised far from every frame gets no data and is re-seeded."""
    params = make_params(rng, n_states=2, n_mixtures=2, n_features=3)
    X, lengths = sample(params, 4, 100, seed=6)
    start = kmeans_init(
        X, lengths, n_states=2, n_mixtures=2, covariance_type="full",
        covariance_floor=1e-3, rng=np.random.default_rng(0),
    )  # fmt: skip
    means = np.array(start.means)
    means[1, 1] = 1e3  # starved
    model = AVHMM(2, 2, n_iter=10, tol=0.0, init_params="", random_state=0)
    model.startprob_, model.transmat_, model.weights_ = (
        start.startprob,
        start.transmat,
        start.weights,
    )
    model.means_, model.covars_ = means, start.covars
    model.fit(X, lengths)
    assert model.monitor_.reseeded and model.monitor_.reseeded[0] == 0
    assert np.abs(model.means_).max() < 100
    assert np.all(np.isfinite(model.covars_))


# --- (d) degenerate data ---------------------------------------------------------------


def assert_finite_model(model, X, lengths):
    for name in ("startprob_", "transmat_", "weights_", "means_", "covars_"):
        assert np.all(np.isfinite(getattr(model, name))), name
    np.linalg.cholesky(model.covars_)
    assert np.isfinite(model.score(X, lengths))
    assert np.all(np.isfinite(model.monitor_.history))


def test_constant_visual_channel(make_params, sample, rng):
    X, lengths = sample(make_params(rng), 6, 100, seed=8)
    X[:, -1] = 0.25  # e.g. a mouth parameter the tracker never moved
    model = AVHMM(3, 2, n_iter=20, random_state=0).fit(X, lengths)
    assert_finite_model(model, X, lengths)
    # the constant channel is modelled with (floored) tiny variance at the right place
    np.testing.assert_allclose(model.means_[..., -1], 0.25, atol=1e-6)
    assert model.covars_[..., -1, -1].max() <= 1e-3 * 1.0 + 1e-12


def test_sequences_shorter_than_the_context(make_params, sample, rng):
    X, _ = sample(make_params(rng), 1, 300, seed=9)
    lengths = np.array([1, 2, 3, 294])
    model = AVHMM(3, 2, n_iter=10, random_state=0).fit(X, lengths)
    assert_finite_model(model, X, lengths)
    assert np.isfinite(model.score(X[:1]))


def test_fewer_frames_than_components_is_a_clear_error(rng):
    with pytest.raises(ConfigError, match=r"28 states x 5 mixtures = 140 Gaussians to 100 frames"):
        AVHMM(28, 5).fit(rng.normal(size=(100, 3)))


def test_duplicated_frames(rng):
    distinct = rng.normal(size=(15, 4))
    X = np.repeat(distinct, 20, axis=0)[rng.permutation(300)]
    model = AVHMM(4, 3, n_iter=15, random_state=0).fit(X, [150, 150])
    assert_finite_model(model, X, [150, 150])
    one_frame = np.tile(distinct[0], (50, 1))  # no spread at all
    model = AVHMM(2, 2, n_iter=5, random_state=0).fit(one_frame)
    assert_finite_model(model, one_frame, None)


# --- bad input -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_states": 0}, "n_states must be a positive integer"),
        ({"n_mixtures": 2.5}, "n_mixtures must be a positive integer"),
        ({"covariance": "spherical"}, "covariance must be one of"),
        ({"covariance_floor": 0.0}, "covariance_floor must be a positive number"),
        ({"tol": -1.0}, "tol must be >= 0"),
        ({"params": "stx"}, "params may hold only the letters"),
    ],
)
def test_bad_hyper_parameters(rng, kwargs, match):
    args = {"n_states": 2, "n_mixtures": 1} | kwargs
    with pytest.raises(ConfigError, match=match):
        AVHMM(**args).fit(rng.normal(size=(50, 2)))


@pytest.mark.parametrize(
    ("X", "lengths", "match"),
    [
        (np.full((10, 2), np.nan), None, "NaN or infinite values in 10 frame"),
        (np.zeros((10,)), None, r"expected X of shape \(n_frames >= 1, n_features >= 1\)"),
        (np.zeros((10, 2)), [4, 4], "lengths sum to 8 but X has 10 frames"),
        (np.zeros((10, 2)), [0, 10], "at least 1 frame"),
        (np.zeros((10, 2)), [5.0, 5.0], "1-D sequence of integers"),
    ],
)
def test_bad_data(X, lengths, match):
    with pytest.raises(ConfigError, match=match):
        AVHMM(2, 1).fit(X, lengths)


def test_missing_initial_parameters(rng):
    with pytest.raises(ConfigError, match="leaves startprob_ to the caller"):
        AVHMM(2, 1, init_params="").fit(rng.normal(size=(20, 2)))


def test_unfitted_and_mismatched_use(make_params, rng):
    with pytest.raises(ModelError, match="not fitted"):
        AVHMM(2, 1).score(np.zeros((3, 2)))
    model = AVHMM.from_params(make_params(rng))
    with pytest.raises(ConfigError, match="expected X with 4 features"):
        model.score(np.zeros((3, 2)))
    with pytest.raises(ConfigError, match="n_samples must be a positive integer"):
        model.sample(0)


def test_floor_probabilities_is_the_constrained_maximum(rng):
    from scipy.optimize import minimize

    from avhead.hmm.baum_welch import floor_probabilities

    counts = np.array([[50.0, 3.0, 0.0, 1e-9, 20.0], [0.0, 0.0, 0.0, 0.0, 1.0]])
    got = floor_probabilities(counts, 0.01)
    np.testing.assert_allclose(got.sum(axis=1), 1.0)
    assert got.min() >= 0.01 - 1e-15
    np.testing.assert_allclose(got[1], [0.01, 0.01, 0.01, 0.01, 0.96])
    for row, p in zip(counts, got, strict=True):  # no feasible point is better
        best = minimize(
            lambda q, row=row: -np.sum(row * np.log(q)),
            np.full(5, 0.2),
            bounds=[(0.01, 1.0)] * 5,
            constraints=[{"type": "eq", "fun": lambda q: q.sum() - 1.0}],
        ).x
        assert np.sum(row * np.log(p)) >= np.sum(row * np.log(best)) - 1e-6
    np.testing.assert_allclose(floor_probabilities(counts[:1], 0.0), counts[:1] / counts[0].sum())


def test_transition_floor(make_params, sample, rng):
    X, lengths = sample(make_params(rng, stay=0.999), 6, 100, seed=12)
    model = AVHMM(3, 2, n_iter=30, tol=0.0, transition_floor=1e-3, random_state=0).fit(X, lengths)
    assert model.transmat_.min() >= 1e-3 - 1e-12 and model.startprob_.min() >= 1e-3 - 1e-12
    history = np.array(model.monitor_.history)
    assert np.all(np.diff(history) >= -1e-9 * np.abs(history[:-1]))
    plain = AVHMM(3, 2, n_iter=30, tol=0.0, transition_floor=0.0, random_state=0).fit(X, lengths)
    assert plain.transmat_.min() < 1e-3
    with pytest.raises(ConfigError, match=r"transition_floor must be in \[0, 1/n_states\)"):
        AVHMM(3, 2, transition_floor=0.5).fit(X, lengths)
