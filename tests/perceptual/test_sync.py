"""Mouth opening from pixels and the lag between two sequences (perceptual.sync)."""

from __future__ import annotations

import numpy as np
import pytest

from avhead.errors import ConfigError
from perceptual.sync import best_lag, mouth_opening


@pytest.mark.parametrize("shift", [-2, 0, 1, 3])
def test_best_lag_finds_the_shift(rng, shift):
    a = np.convolve(rng.standard_normal(80), np.ones(5) / 5, mode="same")
    b = np.roll(a, shift) + 0.05 * rng.standard_normal(80)
    lag, r = best_lag(a, b, max_lag=4)
    assert lag == shift and r > 0.9


def test_best_lag_bad_input():
    with pytest.raises(ConfigError, match="one length"):
        best_lag(np.zeros(10), np.zeros(11))
    with pytest.raises(ConfigError, match="too short"):
        best_lag(np.arange(5.0), np.arange(5.0), max_lag=3)
    assert np.isnan(best_lag(np.zeros(20), np.arange(20.0))[1])


def test_mouth_opening_grows_with_a_dark_mouth():
    still = np.full((40, 40, 3), 200, np.uint8)
    frames = np.repeat(still[None], 5, axis=0).copy()
    for k in range(5):
        frames[k, 26 : 26 + k * 2, 15:25] = 20  # a dark opening k*2 rows high
    opening = mouth_opening(frames, still=still)
    assert opening[0] == 0 and np.all(np.diff(opening) > 0)
    with pytest.raises(ConfigError, match="expected frames"):
        mouth_opening(frames[0], still=still)
