import numpy as np
import pytest
from scipy.stats import multivariate_normal

from avhead.errors import ConfigError
from avhead.hmm import AVHMM, HMMParams
from avhead.hmm.emissions import GaussianEmissions
from avhead.hmm.inversion import (
    invert_visual,
    joint_log_likelihood,
    mmse_visual,
    smooth_trajectory,
    viterbi_visual,
)

N_AUDIO, N_VISUAL = 6, 2


def coupled_params(rng, *, n_states=4, n_mixtures=2, noise=0.02, covariance_type="full"):
    """An AV-HMM whose visual part is, per component, a linear function of the audio part."""
    d = N_AUDIO + N_VISUAL
    means = rng.normal(size=(n_states, n_mixtures, d)) * 2.0
    covars = np.empty((n_states, n_mixtures, d, d))
    for j in range(n_states):
        for k in range(n_mixtures):
            a = rng.normal(size=(N_AUDIO, N_AUDIO)) * 0.5
            s_aa = a @ a.T + 0.3 * np.eye(N_AUDIO)
            w = rng.normal(size=(N_VISUAL, N_AUDIO)) * 0.5
            covars[j, k, :N_AUDIO, :N_AUDIO] = s_aa
            covars[j, k, N_AUDIO:, :N_AUDIO] = w @ s_aa
            covars[j, k, :N_AUDIO, N_AUDIO:] = (w @ s_aa).T
            covars[j, k, N_AUDIO:, N_AUDIO:] = w @ s_aa @ w.T + noise * np.eye(N_VISUAL)
    if covariance_type == "diag":
        covars = np.diagonal(covars, axis1=2, axis2=3).copy()
    off = 0.2 / max(n_states - 1, 1)
    trans = np.full((n_states, n_states), off) + np.eye(n_states) * (0.8 - off)
    trans /= trans.sum(axis=1, keepdims=True)
    weights = rng.uniform(0.5, 1.5, size=(n_states, n_mixtures))
    return HMMParams(
        np.full(n_states, 1.0 / n_states),
        trans,
        weights / weights.sum(axis=1, keepdims=True),
        means,
        covars,
        covariance_type,
    )


def draw(params, n_frames, seed):
    X, _ = AVHMM.from_params(params).sample(n_frames, random_state=seed)
    return X[:, :N_AUDIO], X[:, N_AUDIO:]


def correlations(a, b):
    return np.array([np.corrcoef(a[:, i], b[:, i])[0, 1] for i in range(a.shape[1])])


def test_single_gaussian_gives_the_conditional_mean(rng):
    params = coupled_params(rng, n_states=1, n_mixtures=1, noise=0.5)
    o_a, _ = draw(params, 40, seed=1)
    mu, cov = params.means[0, 0], params.covars[0, 0]
    a, v = slice(0, N_AUDIO), slice(N_AUDIO, None)
    expected = mu[v] + (o_a - mu[a]) @ np.linalg.solve(cov[a, a], cov[a, v])
    est, history = invert_visual(
        o_a, params, n_visual=N_VISUAL, init="random", random_state=0, return_history=True
    )
    np.testing.assert_allclose(est, expected, rtol=1e-9, atol=1e-9)
    assert len(history) == 2 and history[1] > history[0]  # the 2nd update changes nothing
    one = invert_visual(o_a, params, n_visual=N_VISUAL, init="random", random_state=0, n_iter=1)
    np.testing.assert_allclose(one, expected, rtol=1e-9, atol=1e-9)  # one update is enough
    np.testing.assert_allclose(mmse_visual(o_a, params, n_visual=N_VISUAL), expected, atol=1e-9)
    np.testing.assert_allclose(viterbi_visual(o_a, params, n_visual=N_VISUAL), expected, atol=1e-9)


def test_update_is_eq3_with_full_covariances(rng):
    """One iteration against a direct, per-frame evaluation of eq. 3."""
    params = coupled_params(rng, n_states=3, n_mixtures=2, noise=0.3)
    o_a, _ = draw(params, 25, seed=2)
    x0 = rng.normal(size=(25, N_VISUAL))
    got = invert_visual(o_a, params, n_visual=N_VISUAL, init=x0, n_iter=1)
    joint = np.hstack([o_a, x0])
    state_post = AVHMM.from_params(params).predict_proba(joint)
    log_comp = GaussianEmissions(params).exact_log_likelihood(joint)
    mix = np.exp(log_comp - np.logaddexp.reduce(log_comp, axis=2, keepdims=True))
    gamma = state_post[:, :, None] * mix
    a, v = slice(0, N_AUDIO), slice(N_AUDIO, None)
    expected = np.empty_like(x0)
    for t in range(25):
        lhs, rhs = np.zeros((N_VISUAL, N_VISUAL)), np.zeros(N_VISUAL)
        for j in range(3):
            for k in range(2):
                P = np.linalg.inv(params.covars[j, k])
                mu = params.means[j, k]
                lhs += gamma[t, j, k] * P[v, v]
                rhs += gamma[t, j, k] * (P[v, v] @ mu[v] - P[v, a] @ (o_a[t] - mu[a]))
        expected[t] = np.linalg.solve(lhs, rhs)
    np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-8)


def test_diagonal_covariances_give_choi_et_al(rng):
    """With diagonal Σ, P_va = 0 and eq. 3 is Choi et al.'s weighted mean of the means."""
    hmm = pytest.importorskip("hmmlearn.hmm")
    params = coupled_params(rng, n_states=3, n_mixtures=2, covariance_type="diag")
    o_a, _ = draw(params, 30, seed=3)
    x0 = rng.normal(size=(30, N_VISUAL))
    got = invert_visual(o_a, params, n_visual=N_VISUAL, init=x0, n_iter=1)
    # posteriors from hmmlearn, an independent implementation
    ref = hmm.GMMHMM(3, 2, covariance_type="diag", init_params="", params="")
    ref.startprob_, ref.transmat_, ref.weights_ = params.startprob, params.transmat, params.weights
    ref.means_, ref.covars_ = params.means, params.covars
    joint = np.hstack([o_a, x0])
    state_post = ref.predict_proba(joint)
    dens = np.stack(
        [
            [
                params.weights[j, k]
                * multivariate_normal(params.means[j, k], np.diag(params.covars[j, k])).pdf(joint)
                for k in range(2)
            ]
            for j in range(3)
        ]
    ).transpose(2, 0, 1)
    gamma = state_post[:, :, None] * dens / dens.sum(axis=2, keepdims=True)
    mu_v, var_v = params.means[..., N_AUDIO:], params.covars[..., N_AUDIO:]
    choi = np.einsum("tjk,jkv->tv", gamma, mu_v / var_v) / np.einsum(
        "tjk,jkv->tv", gamma, 1 / var_v
    )
    np.testing.assert_allclose(got, choi, rtol=1e-8)
    # the full-covariance code path with diagonal matrices agrees
    as_full = HMMParams(
        params.startprob, params.transmat, params.weights, params.means, params.full_covars, "full"
    )
    np.testing.assert_allclose(
        invert_visual(o_a, as_full, n_visual=N_VISUAL, init=x0, n_iter=1), got, rtol=1e-8
    )


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
@pytest.mark.parametrize("init", ["conditional", "random"])
def test_objective_never_decreases(rng, covariance_type, init):
    params = coupled_params(rng, covariance_type=covariance_type, noise=0.3)
    o_a, _ = draw(params, 300, seed=4)
    est, history = invert_visual(
        o_a, params, n_visual=N_VISUAL, init=init, n_iter=50, tol=0.0, random_state=1,
        return_history=True,
    )  # fmt: skip
    history = np.array(history)
    assert len(history) >= 2
    assert np.all(np.diff(history) >= -1e-9 * np.abs(history[:-1]))
    # the history is log P(O_a, Õ_v | λ) of the iterates; the result is at least as good
    assert joint_log_likelihood(o_a, est, params) >= history[-1] - 1e-9 * abs(history[-1])


def test_history_starts_at_the_initial_sequence(rng):
    params = coupled_params(rng, noise=0.3)
    o_a, _ = draw(params, 50, seed=5)
    start = mmse_visual(o_a, params, n_visual=N_VISUAL)
    _, history = invert_visual(o_a, params, n_visual=N_VISUAL, return_history=True)
    assert history[0] == pytest.approx(joint_log_likelihood(o_a, start, params), rel=1e-10)


def test_strongly_correlated_data_is_recovered(rng):
    params = coupled_params(rng)
    o_a, o_v = draw(params, 1000, seed=6)
    for name, est in [
        ("hmmi", invert_visual(o_a, params, n_visual=N_VISUAL)),
        ("mmse", mmse_visual(o_a, params, n_visual=N_VISUAL)),
        ("viterbi", viterbi_visual(o_a, params, n_visual=N_VISUAL)),
    ]:
        acc = correlations(est, o_v).mean()
        assert acc >= 0.9, name


def test_model_units_are_preserved(rng):
    """Inversion is equivariant under an affine change of units of the features."""
    params = coupled_params(rng, noise=0.3)
    o_a, _ = draw(params, 60, seed=7)
    shift = rng.normal(size=N_AUDIO + N_VISUAL) * 100
    scale = rng.uniform(0.01, 100, size=N_AUDIO + N_VISUAL)
    moved = params.affine(shift, scale)
    base = invert_visual(o_a, params, n_visual=N_VISUAL)
    there = invert_visual((o_a - shift[:N_AUDIO]) / scale[:N_AUDIO], moved, n_visual=N_VISUAL)
    np.testing.assert_allclose(
        there, (base - shift[N_AUDIO:]) / scale[N_AUDIO:], rtol=1e-6, atol=1e-8
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_visual": 0}, r"n_visual must be an integer in \[1, 7\]"),
        ({"n_visual": 8}, r"n_visual must be an integer in \[1, 7\]"),
        ({"n_visual": 3}, r"expected audio features of shape \(n_frames >= 1, 5\)"),
        ({"init": "zeros"}, "init must be one of"),
        ({"init": np.zeros((3, 2))}, r"explicit init must be a finite array of shape \(10, 2\)"),
        ({"n_iter": 0}, "n_iter must be an integer >= 1"),
    ],
)
def test_bad_arguments(rng, kwargs, match):
    params = coupled_params(rng, noise=0.3)
    o_a = rng.normal(size=(10, N_AUDIO))
    args = {"n_visual": N_VISUAL} | kwargs
    with pytest.raises(ConfigError, match=match):
        invert_visual(o_a, params, **args)


def test_bad_audio(rng):
    params = coupled_params(rng, noise=0.3)
    with pytest.raises(ConfigError, match="NaN or infinite"):
        mmse_visual(np.full((4, N_AUDIO), np.nan), params, n_visual=N_VISUAL)
    with pytest.raises(ConfigError, match="expected audio features of shape"):
        viterbi_visual(np.zeros((0, N_AUDIO)), params, n_visual=N_VISUAL)


def test_smoothing_a_trajectory(rng):
    x = np.zeros((60, 2))
    x[30:, 0] = 1.0  # a step
    x[:, 1] = 0.5  # a constant
    y = smooth_trajectory(x, sigma=2.0)
    assert y.shape == x.shape
    np.testing.assert_allclose(y[:, 1], 0.5)
    assert np.all(np.diff(y[:, 0]) >= -1e-15)  # still monotone, now gradual
    assert 0.0 < y[29, 0] < 0.5 < y[30, 0] < 1.0
    np.testing.assert_allclose(y[[0, -1], 0], [0.0, 1.0], atol=1e-6)  # edges repeat
    noise = rng.normal(size=(400, 2))
    assert smooth_trajectory(noise, sigma=1.0).std() < 0.7 * noise.std()
    same = smooth_trajectory(x, sigma=0)
    np.testing.assert_array_equal(same, x)
    assert same is not x


@pytest.mark.parametrize(
    ("x", "sigma", "match"),
    [
        (np.zeros((5, 2)), -1.0, "smoothing must be a number of frames >= 0, got -1.0"),
        (np.zeros((5, 2)), float("nan"), "smoothing must be a number of frames >= 0"),
        (np.zeros((5, 2)), "2", "smoothing must be a number of frames >= 0, got '2'"),
        (np.zeros((5, 2)), True, "smoothing must be a number"),
        (np.zeros(5), 1.0, r"expected visual trajectories of shape \(n_frames >= 1, n_visual\)"),
        (np.zeros((0, 2)), 1.0, "expected visual trajectories"),
    ],
)
def test_smoothing_bad_arguments(x, sigma, match):
    with pytest.raises(ConfigError, match=match):
        smooth_trajectory(x, sigma=sigma)
