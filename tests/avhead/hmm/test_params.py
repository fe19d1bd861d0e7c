import zipfile

import numpy as np
import pytest

from avhead._npzfile import write_npz
from avhead.errors import ModelError
from avhead.hmm import HMMParams


def test_save_load_round_trip(make_params, rng, tmp_path):
    for cov_type in ("full", "diag"):
        params = make_params(rng, covariance_type=cov_type)
        path = tmp_path / f"{cov_type}.npz"
        params.save(path)
        back = HMMParams.load(path)
        assert back.covariance_type == cov_type
        assert back.allclose(params, rtol=0.0)
        assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def test_arrays_are_read_only_copies(make_params, rng):
    params = make_params(rng)
    means = np.array(params.means)
    p2 = HMMParams(params.startprob, params.transmat, params.weights, means, params.covars)
    means[:] = 0.0
    assert np.abs(p2.means).sum() > 0
    with pytest.raises(ValueError, match="read-only"):
        p2.means[0, 0, 0] = 1.0


def test_marginal_and_affine(make_params, rng):
    params = make_params(rng, n_features=5)
    sub = params.marginal(slice(0, 3))
    np.testing.assert_array_equal(sub.means, params.means[..., :3])
    np.testing.assert_array_equal(sub.covars, params.covars[..., :3, :3])
    shift, scale = rng.normal(size=5), rng.uniform(0.5, 2, size=5)
    there = params.affine(shift, scale)
    back = there.affine(-shift / scale, 1.0 / scale)
    assert back.allclose(params, rtol=1e-12, atol=1e-12)


def test_moments_of_a_single_gaussian(make_params, rng):
    params = make_params(rng, n_states=1, n_mixtures=1)
    mean, cov = params.moments()
    np.testing.assert_allclose(mean, params.means[0, 0])
    np.testing.assert_allclose(cov, params.covars[0, 0])


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            {"startprob": np.array([0.5, 0.6, -0.1])},
            "'startprob' must be non-negative and sum to 1",
        ),
        ({"transmat": np.ones((3, 3))}, "'transmat' must be non-negative and sum to 1"),
        ({"weights": np.ones((3, 3)) / 3}, r"'weights': expected shape \(3, 2\)"),
        ({"means": np.zeros((3, 2))}, "means must have shape"),
        ({"covars": -np.ones((3, 2, 4, 4))}, "positive definite"),
        ({"covars": np.full((3, 2, 4, 4), np.nan)}, "NaN or infinite"),
        ({"covariance_type": "tied"}, "covariance_type must be one of"),
    ],
)
def test_invalid_parameters(make_params, rng, change, match):
    params = make_params(rng)
    fields = {
        "startprob": params.startprob,
        "transmat": params.transmat,
        "weights": params.weights,
        "means": params.means,
        "covars": params.covars,
        "covariance_type": "full",
    } | change
    with pytest.raises(ModelError, match=match):
        HMMParams(**fields)


def test_asymmetric_covariance_rejected(make_params, rng):
    params = make_params(rng)
    cov = np.array(params.covars)
    cov[0, 0, 0, 1] += 1.0
    with pytest.raises(ModelError, match="symmetric"):
        HMMParams(params.startprob, params.transmat, params.weights, params.means, cov)


def test_bad_files(make_params, rng, tmp_path):
    with pytest.raises(ModelError, match="does not exist"):
        HMMParams.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip archive")
    with pytest.raises(ModelError, match="is not a readable HMM parameter file"):
        HMMParams.load(junk)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(ModelError, match="has no JSON header"):
        HMMParams.load(foreign)
    other = tmp_path / "other.npz"
    write_npz(other, fmt="something-else", version=1, header={}, arrays={})
    with pytest.raises(ModelError, match="expected a file of format 'avhead-hmm'"):
        HMMParams.load(other)
    newer = tmp_path / "newer.npz"
    write_npz(newer, fmt="avhead-hmm", version=99, header={}, arrays={})
    with pytest.raises(ModelError, match="expected HMM parameter format version 1, found 99"):
        HMMParams.load(newer)
    good = tmp_path / "good.npz"
    make_params(rng).save(good)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ModelError, match="is not a readable HMM parameter file"):
        HMMParams.load(truncated)
    incomplete = tmp_path / "incomplete.npz"
    arrays = make_params(rng).to_arrays()
    del arrays["covars"]
    write_npz(
        incomplete, fmt="avhead-hmm", version=1, header={"covariance_type": "full"}, arrays=arrays
    )
    with pytest.raises(ModelError, match=r"missing HMM arrays \['covars'\]"):
        HMMParams.load(incomplete)
    assert zipfile.is_zipfile(good)
