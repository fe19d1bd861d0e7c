import itertools

import numpy as np
import pytest
from scipy.special import logsumexp

from avhead.errors import ModelError
from avhead.hmm.forward_backward import (
    forward_backward,
    forward_backward_many,
    log_probability,
    viterbi,
)


def brute_force(log_b, startprob, transmat):
    """Enumerate every state path (tiny problems only)."""
    t, n = log_b.shape
    with np.errstate(divide="ignore"):
        ls, lt = np.log(startprob), np.log(transmat)
    paths = list(itertools.product(range(n), repeat=t))
    scores = np.array(
        [
            ls[p[0]]
            + sum(lt[a, b] for a, b in itertools.pairwise(p))
            + log_b[np.arange(t), p].sum()
            for p in paths
        ]
    )
    total = logsumexp(scores)
    gamma = np.zeros((t, n))
    xi = np.zeros((n, n))
    for p, s in zip(paths, scores, strict=True):
        w = np.exp(s - total)
        gamma[np.arange(t), p] += w
        for a, b in itertools.pairwise(p):
            xi[a, b] += w
    best = paths[int(np.argmax(scores))]
    return total, gamma, xi, np.max(scores), np.array(best)


def random_chain(rng, n):
    a = rng.uniform(size=(n, n))
    s = rng.uniform(size=n)
    return s / s.sum(), a / a.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("t", [1, 2, 5])
def test_against_enumeration(rng, t):
    start, trans = random_chain(rng, 3)
    log_b = rng.normal(size=(t, 3)) * 5
    total, gamma, xi, best_score, best = brute_force(log_b, start, trans)
    post = forward_backward(log_b, start, trans)
    assert post.log_prob == pytest.approx(total, rel=1e-12)
    np.testing.assert_allclose(post.gamma, gamma, atol=1e-12)
    np.testing.assert_allclose(post.xi_sum, xi, atol=1e-12)
    assert log_probability(log_b, start, trans) == pytest.approx(total, rel=1e-12)
    score, path = viterbi(log_b, start, trans)
    assert score == pytest.approx(best_score, rel=1e-12)
    np.testing.assert_array_equal(path, best)
    many = forward_backward_many(log_b, [t], start, trans)
    assert many.log_prob[0] == pytest.approx(total, rel=1e-12)
    np.testing.assert_allclose(many.gamma, gamma, atol=1e-12)
    np.testing.assert_allclose(many.xi_sum, xi, atol=1e-12)
    np.testing.assert_allclose(many.start, gamma[0], atol=1e-12)


def test_many_sequences_equal_one_at_a_time(rng):
    """Batches of unequal lengths (several padding groups) give the per-sequence results."""
    start, trans = random_chain(rng, 4)
    lengths = np.array([7, 1, 30, 3, 30, 2, 12, 5])
    log_b = rng.normal(size=(lengths.sum(), 4)) * 3
    many = forward_backward_many(log_b, lengths, start, trans)
    xi, first, offset = np.zeros((4, 4)), np.zeros(4), 0
    for i, n in enumerate(lengths):
        one = forward_backward(log_b[offset : offset + n], start, trans)
        assert many.log_prob[i] == pytest.approx(one.log_prob, rel=1e-12)
        np.testing.assert_allclose(many.gamma[offset : offset + n], one.gamma, atol=1e-12)
        xi += one.xi_sum
        first += one.gamma[0]
        offset += n
    np.testing.assert_allclose(many.xi_sum, xi, atol=1e-11)
    np.testing.assert_allclose(many.start, first, atol=1e-12)
    fwd = forward_backward_many(log_b, lengths, start, trans, need_xi=False, backward=False)
    np.testing.assert_allclose(fwd.log_prob, many.log_prob, rtol=1e-12)


def test_log_domain_fallback_with_zero_transitions(rng):
    """Structural zeros plus emissions 1000 nats apart underflow the scaled recursion."""
    start = np.array([1.0, 0.0, 0.0])
    trans = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    log_b = np.array(
        [[0.0, -1.0, -2.0], [-1000.0, 0.0, -1.0], [-3.0, -2000.0, 0.0], [0.0, 0.0, 0.0]]
    )
    log_b[1, 1] = -1500.0  # the only possible path has a very unlikely frame
    total, gamma, xi, _, _ = brute_force(log_b, start, trans)
    for post in (
        forward_backward(log_b, start, trans),
        forward_backward_many(np.vstack([log_b, log_b[:2]]), [4, 2], start, trans),
    ):
        lp = np.atleast_1d(post.log_prob)[0]
        assert np.isfinite(lp)
        assert lp == pytest.approx(total, rel=1e-12)
        np.testing.assert_allclose(post.gamma[:4], gamma, atol=1e-12)
    np.testing.assert_allclose(forward_backward(log_b, start, trans).xi_sum, xi, atol=1e-12)
    alone = forward_backward_many(log_b, [4], start, trans)
    np.testing.assert_allclose(alone.xi_sum, xi, atol=1e-12)


def test_impossible_sequence_is_a_clear_error():
    start = np.array([1.0, 0.0])
    trans = np.array([[1.0, 0.0], [0.0, 1.0]])
    log_b = np.array([[0.0, 0.0], [-np.inf, 0.0]])
    with pytest.raises(ModelError, match="zero probability"):
        forward_backward(log_b, start, trans)
    with pytest.raises(ModelError, match="zero probability"):
        forward_backward_many(log_b, [2], start, trans)
    assert log_probability(log_b, start, trans) == -np.inf
    with pytest.raises(ModelError, match="zero probability"):
        viterbi(log_b, start, trans)


@pytest.mark.parametrize(
    ("log_b", "match"),
    [
        (np.zeros((0, 2)), "n_frames >= 1"),
        (np.zeros((3, 5)), r"\(n_frames >= 1, 2\)"),
        (np.full((2, 2), np.nan), "NaN"),
    ],
)
def test_bad_input(log_b, match):
    with pytest.raises(ModelError, match=match):
        forward_backward(log_b, np.array([0.5, 0.5]), np.full((2, 2), 0.5))


def test_numpy_recursions_equal_the_compiled_ones(rng):
    """Short sequences run the scaled recursions in NumPy, long ones compiled: same numbers."""
    from avhead.hmm import _compiled
    from avhead.hmm import forward_backward as fb

    start, trans = random_chain(rng, 28)
    frameprob = np.exp(rng.normal(size=(300, 28)) * 3)
    frameprob[5, :] = 0.0  # an impossible frame: zero scale, as in the compiled kernel
    alpha, scale = fb._forward_scaled_numpy(start, trans, frameprob)
    alpha_c, scale_c = _compiled.forward_scaled(start, trans, frameprob)
    np.testing.assert_allclose(alpha, alpha_c, rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(scale, scale_c, rtol=1e-12)
    good = np.where(scale > 0, scale, 1.0)
    beta = fb._backward_scaled_numpy(trans, frameprob, good)
    np.testing.assert_allclose(beta, _compiled.backward_scaled(trans, frameprob, good), rtol=1e-12)


def test_the_kernel_depends_on_the_length_only(rng, monkeypatch):
    from avhead.hmm import forward_backward as fb

    start, trans = random_chain(rng, 6)
    log_b = rng.normal(size=(50, 6)) * 4
    short = forward_backward(log_b, start, trans)
    assert fb._scaled_kernels(fb.NUMPY_MAX_FRAMES)[0] is fb._forward_scaled_numpy
    assert fb._scaled_kernels(fb.NUMPY_MAX_FRAMES + 1)[0] is not fb._forward_scaled_numpy
    monkeypatch.setattr(fb, "NUMPY_MAX_FRAMES", 10)  # the same sequence through numba
    long = forward_backward(log_b, start, trans)
    assert short.log_prob == pytest.approx(long.log_prob, rel=1e-13)
    np.testing.assert_allclose(short.gamma, long.gamma, atol=1e-13)
    np.testing.assert_allclose(short.xi_sum, long.xi_sum, atol=1e-12)
    assert log_probability(log_b, start, trans) == pytest.approx(long.log_prob, rel=1e-13)
