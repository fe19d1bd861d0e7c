import numpy as np
import pytest

from avhead.candide import weak_perspective
from avhead.tracking.geometry import FaceGeometry, rotation_derivatives

UNITS = ("AUV0", "AUV11", "AUV2", "AUV14")


def test_projection_matches_candide_weak_perspective(candide, rng):
    sigma = rng.normal(0, 0.5, len(candide.shape_units))
    geo = FaceGeometry(candide, UNITS, sigma)
    b = np.array([0.1, -0.2, 0.05, 80.0, 160.0, 140.0, 0.2, 0.5, -0.1, 0.3])
    expected = weak_perspective(
        candide.shape(shape_params=sigma, animation=dict(zip(UNITS, b[6:], strict=True))),
        rotation=b[:3],
        scale=b[3],
        translation=b[4:6],
    )
    np.testing.assert_allclose(geo.project(b), expected, atol=1e-12)


def test_jaw_drop_moves_the_lower_lip_down_the_image(candide):
    geo = FaceGeometry(candide, UNITS)
    closed = geo.project(np.array([0, 0, 0, 80.0, 160, 140, 0, 0, 0, 0]))
    opened = geo.project(np.array([0, 0, 0, 80.0, 160, 140, 0, 0.5, 0, 0]))
    # Vertex 40 (inner lower lip) moves 0.5 * 0.26 model units down = 10.4 pixels down.
    assert opened[40, 1] - closed[40, 1] == pytest.approx(80 * 0.5 * 0.26)
    assert opened[87, 1] == pytest.approx(closed[87, 1])  # the upper lip stays


def test_analytic_jacobian_matches_finite_differences(candide, rng):
    geo = FaceGeometry(candide, UNITS, rng.normal(0, 0.3, len(candide.shape_units)))
    b = np.array([0.15, -0.1, 0.2, 75.0, 150.0, 130.0, 0.1, 0.3, -0.2, 0.1])
    uv, jac = geo.project_jacobian(b)
    np.testing.assert_allclose(uv, geo.project(b))
    eps = 1e-6
    for i in range(b.size):
        step = np.zeros_like(b)
        step[i] = eps
        numeric = (geo.project(b + step) - geo.project(b - step)) / (2 * eps)
        np.testing.assert_allclose(jac[:, :, i], numeric, atol=1e-5, err_msg=f"param {i}")


def test_rotation_derivatives():
    angles = np.array([0.3, -0.4, 0.7])
    r, *ds = rotation_derivatives(*angles)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    for i, d in enumerate(ds):
        step = np.zeros(3)
        step[i] = 1e-6
        numeric = (
            rotation_derivatives(*(angles + step))[0] - rotation_derivatives(*(angles - step))[0]
        ) / 2e-6
        np.testing.assert_allclose(d, numeric, atol=1e-8)


def test_depth_is_larger_for_the_nose_tip(candide):
    geo = FaceGeometry(candide, UNITS)
    z = geo.depth(np.array([0, 0, 0, 80.0, 0, 0, 0, 0, 0, 0]))
    assert z[5] == z.max()  # vertex 5 is the nose tip
