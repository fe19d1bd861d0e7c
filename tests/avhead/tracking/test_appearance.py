import numpy as np
import pytest

from avhead.tracking.appearance import AppearanceModel, robust_cost, robust_weights


@pytest.mark.parametrize("loss", ["huber", "geman-mcclure", "none"])
def test_losses_are_quadratic_near_zero_and_weights_bounded(loss):
    r = np.linspace(-0.01, 0.01, 11)
    assert robust_cost(r, loss=loss, c=2.0) == pytest.approx(0.5 * np.sum(r**2), rel=1e-3)
    w = robust_weights(np.linspace(-10, 10, 101), loss=loss, c=2.0)
    assert np.all((w > 0) & (w <= 1 + 1e-12))


def test_robust_losses_downweight_outliers():
    big = np.array([20.0])
    assert robust_weights(big, loss="huber", c=2.0)[0] == pytest.approx(0.1)
    assert robust_weights(big, loss="geman-mcclure", c=2.0)[0] < 0.001
    assert robust_cost(big, loss="huber", c=2.0) == pytest.approx(2 * 20 - 2)


def test_running_average_then_forgetting(rng):
    model = AppearanceModel(rate=0.25, variance_init=0.04, variance_floor=1e-4)
    x = rng.normal(size=(6, 5))
    model.start(x[0])
    np.testing.assert_allclose(model.var_, 0.04)
    model.update(x[1])
    model.update(x[2])
    model.update(x[3])
    # The first 1/rate = 4 textures are averaged exactly.
    np.testing.assert_allclose(model.mean_, x[:4].mean(axis=0))
    before = model.mean_.copy()
    model.update(x[4])
    np.testing.assert_allclose(model.mean_, 0.75 * before + 0.25 * x[4])


def test_variance_floor_and_weighted_update():
    model = AppearanceModel(rate=0.5, variance_init=0.01, variance_floor=0.005)
    model.start(np.zeros(3))
    for _ in range(20):
        model.update(np.zeros(3))
    np.testing.assert_allclose(model.var_, 0.005)
    model.update(np.ones(3), weights=np.array([1.0, 0.0, 0.5]))
    assert model.mean_[0] > model.mean_[2] > model.mean_[1] == 0.0
