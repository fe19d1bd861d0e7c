import numpy as np
import pytest
from scipy.stats import multivariate_normal

from avhead.hmm import HMMParams
from avhead.hmm.emissions import (
    Frame,
    GaussianEmissions,
    QuadraticForms,
    feature_map,
    moment_statistics,
    pair_indices,
    unpack_symmetric,
)


def test_feature_map_layout(rng):
    X = rng.normal(size=(5, 3))
    Z = feature_map(X, "full")
    rows, cols = pair_indices(3, "full")
    assert Z.shape == (5, 6 + 3 + 1)
    np.testing.assert_allclose(Z[:, :6], X[:, rows] * X[:, cols])
    np.testing.assert_allclose(Z[:, 6:9], X)
    np.testing.assert_array_equal(Z[:, -1], 1.0)
    Zd = feature_map(X, "diag")
    np.testing.assert_allclose(Zd, np.hstack([X**2, X, np.ones((5, 1))]))


def test_quadratic_forms_equal_direct_evaluation(rng):
    k, d = 7, 5
    a = rng.normal(size=(k, d, d))
    Q = a + np.swapaxes(a, 1, 2)  # symmetric, indefinite is fine
    mu = rng.normal(size=(k, d))
    X = rng.normal(size=(300, d))
    got = QuadraticForms(Q, mu, np.arange(k), factor=-0.5)(X)
    diff = X[:, None, :] - mu[None]
    want = np.arange(k) - 0.5 * np.einsum("tki,kij,tkj->tk", diff, Q, diff)
    np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-10)


@pytest.mark.parametrize("cov_type", ["full", "diag"])
def test_log_likelihood_matches_scipy(make_params, rng, cov_type):
    params = make_params(rng, n_features=6, covariance_type=cov_type)
    X = rng.normal(size=(50, 6)) * 3
    got = GaussianEmissions(params).log_likelihood(X)
    for j in range(params.n_states):
        for k in range(params.n_mixtures):
            ref = multivariate_normal(params.means[j, k], params.full_covars[j, k]).logpdf(X)
            np.testing.assert_allclose(got[:, j, k], np.log(params.weights[j, k]) + ref, rtol=1e-10)


def test_gemm_expansion_is_as_accurate_as_cholesky_solves(make_params, rng):
    """The one-GEMM expansion against triangular solves, at the production size D = 81.

    In standardised coordinates (data and means of unit scale), with components much narrower
    than the data (eigenvalues down to the 1e-3 floor), the difference stays below 1e-8 nats
    while the values span thousands of nats.
    """
    params = make_params(rng, n_states=4, n_mixtures=3, n_features=81, separation=1.0)
    covars = params.covars * 0.05 + 1e-3 * np.eye(81)  # narrow components
    narrow = HMMParams(params.startprob, params.transmat, params.weights, params.means, covars)
    X = rng.normal(size=(400, 81))
    X[:100] = narrow.means[0, 0] + 0.01 * rng.normal(size=(100, 81))  # frames at a component
    em = GaussianEmissions(narrow)
    fast, exact = em.log_likelihood(X), em.exact_log_likelihood(X)
    assert np.ptp(exact) > 1e3
    np.testing.assert_allclose(fast, exact, rtol=1e-10, atol=1e-8)


@pytest.mark.parametrize("cov_type", ["full", "diag"])
def test_moment_statistics(rng, cov_type):
    X = rng.normal(size=(2000, 4))
    g = rng.uniform(size=(2000, 3))
    counts, first, second = moment_statistics(X, g, cov_type)
    np.testing.assert_allclose(counts, g.sum(axis=0))
    np.testing.assert_allclose(first, g.T @ X)
    full = np.einsum("tk,ti,tj->kij", g, X, X)
    if cov_type == "full":
        np.testing.assert_allclose(unpack_symmetric(second, 4), full)
    else:
        np.testing.assert_allclose(second, np.diagonal(full, axis1=1, axis2=2))


def test_chunked_evaluation_covers_every_frame(rng, monkeypatch):
    import avhead.hmm.emissions as em

    monkeypatch.setattr(em, "_CHUNK_BYTES", 1)  # 64-frame chunks
    X = rng.normal(size=(333, 3))
    g = rng.uniform(size=(333, 2))
    counts, first, _ = moment_statistics(X, g, "full")
    np.testing.assert_allclose(counts, g.sum(axis=0))
    np.testing.assert_allclose(first, g.T @ X)
    Q = np.stack([np.eye(3), 2 * np.eye(3)])
    got = QuadraticForms(Q, np.zeros((2, 3)))(X)
    np.testing.assert_allclose(got, np.stack([(X**2).sum(1), 2 * (X**2).sum(1)], axis=1))


def test_frame_of_data_handles_constant_features(rng):
    X = np.column_stack([rng.normal(5, 2, size=100), np.full(100, 3.0)])
    frame = Frame.of_data(X)
    np.testing.assert_allclose(frame.scale, [X[:, 0].std(), 1.0])
    Xs = frame.apply(X)
    assert np.all(np.isfinite(Xs)) and np.allclose(Xs[:, 1], 0.0)
