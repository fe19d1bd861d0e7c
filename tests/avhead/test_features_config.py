"""FeatureConfig and Standardization: defaults, validation, serialisation."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from avhead.errors import ConfigError
from avhead.features import FeatureConfig, Standardization


def test_defaults_are_the_papers():
    config = FeatureConfig()
    assert (config.sample_rate, config.n_mfcc, config.context) == (11025, 11, 3)
    assert config.n_audio == 77
    assert config.window_samples == 441
    assert config.fft_size(11025) == 512
    assert FeatureConfig(context=0).n_audio == 11
    assert FeatureConfig(n_mfcc=13, context=5).n_audio == 143
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.context = 4


def test_round_trip_through_json():
    config = FeatureConfig(context=5, n_mels=30, fmax=5000.0, htk=True, lifter=22.0)
    d = json.loads(json.dumps(config.to_dict()))
    assert FeatureConfig.from_dict(d) == config
    assert set(d) == {f.name for f in dataclasses.fields(FeatureConfig)}


def test_from_dict_fills_defaults_and_rejects_unknown_fields():
    assert FeatureConfig.from_dict({"context": 2}) == FeatureConfig(context=2)
    assert FeatureConfig.from_dict({}) == FeatureConfig()
    with pytest.raises(ConfigError, match=r"unknown feature configuration field.*'n_ceps'"):
        FeatureConfig.from_dict({"n_ceps": 12})
    with pytest.raises(ConfigError, match="must be a mapping, got list"):
        FeatureConfig.from_dict([1, 2])


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"n_mfcc": 0}, r"n_mfcc must be an integer >= 1, got 0"),
        ({"n_mfcc": 11.0}, r"n_mfcc must be an integer >= 1, got 11.0"),
        ({"context": -1}, r"context must be an integer >= 0, got -1"),
        ({"context": "3"}, r"context must be an integer >= 0, got '3'"),
        ({"context": True}, r"context must be an integer >= 0, got True"),
        ({"sample_rate": 0}, r"sample_rate must be an integer >= 1000, got 0"),
        ({"n_mfcc": 26, "n_mels": 26}, r"n_mfcc \+ 1 .* must be <= n_mels=26, got n_mfcc=26"),
        ({"window_s": 0.0}, r"window_s must be a number > 0, got 0.0"),
        ({"window_s": 0.001}, r"window_s=0.001 s is 11 samples at 11025 Hz; expected at least 16"),
        ({"window_s": float("nan")}, r"window_s must be a number > 0, got nan"),
        ({"n_fft": 256}, r"n_fft=256 is shorter than the window \(441 samples\)"),
        ({"window": "nope"}, r"window='nope' is not a window scipy knows"),
        ({"fmax": 6000.0}, r"fmax=6000.0 Hz exceeds the Nyquist frequency 5512.5 Hz"),
        ({"fmin": 3000.0, "fmax": 2000.0}, r"fmin=3000.0 Hz must be below fmax \(2000.0 Hz\)"),
        ({"preemphasis": 1.0}, r"preemphasis must be a number in \[0, 1\), got 1.0"),
        ({"preemphasis": -0.5}, r"preemphasis must be a number in \[0, 1\), got -0.5"),
        ({"htk": "yes"}, r"htk must be true or false, got 'yes'"),
        ({"log_floor": 0}, r"log_floor must be a number > 0, got 0"),
    ],
)
def test_invalid_configurations_are_named(fields, message):
    with pytest.raises(ConfigError, match=message):
        FeatureConfig(**fields)
    with pytest.raises(ConfigError, match=message):
        FeatureConfig.from_dict(fields)


# --------------------------------------------------------------------------- Standardization


def test_standardization_fit_apply_invert(rng):
    X = rng.normal(loc=[1.0, -5.0, 100.0], scale=[0.5, 2.0, 30.0], size=(500, 3))
    std = Standardization.fit(X)
    Z = std.apply(X)
    np.testing.assert_allclose(Z.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(Z.std(axis=0), 1.0, rtol=1e-12)
    np.testing.assert_allclose(std.invert(Z), X, rtol=1e-12)
    # broadcasting over leading axes
    assert std.apply(X.reshape(5, 100, 3)).shape == (5, 100, 3)
    assert std.n_dims == 3


def test_zero_variance_dimensions_get_a_floor(rng):
    X = np.column_stack(
        [rng.normal(size=200), np.full(200, 7.0), 3.0 + 1e-13 * rng.normal(size=200)]
    )
    std = Standardization.fit(X)
    np.testing.assert_array_equal(std.scale[1:], [1.0, 1.0])
    Z = std.apply(X)
    assert np.isfinite(Z).all()
    np.testing.assert_allclose(Z[:, 1], 0.0)
    assert np.abs(Z[:, 2]).max() < 1e-9
    one_row = Standardization.fit(X[:1])  # a single frame: every std is 0
    np.testing.assert_array_equal(one_row.scale, 1.0)


def test_standardization_round_trips_through_json(rng):
    std = Standardization.fit(rng.normal(size=(50, 4)))
    again = Standardization.from_dict(json.loads(json.dumps(std.to_dict())))
    assert again == std
    np.testing.assert_array_equal(again.mean, std.mean)
    with pytest.raises(ValueError, match="read-only"):
        std.mean[0] = 1.0


@pytest.mark.parametrize(
    ("d", "message"),
    [
        (
            {"mean": [0.0, 1.0]},
            r"expected exactly the fields 'mean' and 'scale'; missing \['scale'\]",
        ),
        ({"mean": [0.0], "scale": [1.0], "std": [1]}, r"unknown \['std'\]"),
        (
            {"mean": [0.0, 1.0], "scale": [1.0]},
            r"mean and scale of the same shape .* \(2,\) and \(1,\)",
        ),
        (
            {"mean": [0.0, 1.0], "scale": [1.0, -2.0]},
            r"scale must be finite and positive, found -2.0 at dimension 1",
        ),
        ({"mean": [0.0], "scale": [0.0]}, r"found 0.0 at dimension 0"),
        ({"mean": [float("nan")], "scale": [1.0]}, r"mean must be finite"),
        ({"mean": ["a"], "scale": [1.0]}, r"mean and scale must be lists of numbers"),
        ({"mean": [], "scale": []}, r"same shape \(n_dims,\)"),
        ("mean", r"standardisation must be a mapping, got str"),
    ],
)
def test_standardization_from_dict_validates(d, message):
    with pytest.raises(ConfigError, match=message):
        Standardization.from_dict(d)


def test_standardization_bad_data(rng):
    std = Standardization.fit(rng.normal(size=(10, 3)))
    with pytest.raises(ConfigError, match=r"expected X with 3 columns .* got shape \(10, 4\)"):
        std.apply(rng.normal(size=(10, 4)))
    with pytest.raises(ConfigError, match=r"expected X with 3 columns"):
        std.invert(np.float64(1.0))
    with pytest.raises(
        ConfigError, match=r"expected X of shape \(n_frames >= 1, n_dims >= 1\), got \(10,\)"
    ):
        Standardization.fit(np.zeros(10))
    with pytest.raises(ConfigError, match=r"got \(0, 3\)"):
        Standardization.fit(np.zeros((0, 3)))
    X = rng.normal(size=(10, 3))
    X[4, 1] = np.nan
    with pytest.raises(ConfigError, match="X holds 1 NaN or infinite value"):
        Standardization.fit(X)
    with pytest.raises(ConfigError, match=r"rel_floor must be a number in \[0, 1\), got 2"):
        Standardization.fit(rng.normal(size=(10, 3)), rel_floor=2)
