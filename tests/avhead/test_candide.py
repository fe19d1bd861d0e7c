import numpy as np
import pytest

from avhead.candide import (
    MOUTH_UNITS,
    Pose,
    load_candide,
    parse_wfm,
    pinhole,
    rotation_matrix,
    weak_perspective,
)
from avhead.errors import ConfigError, DataError

TINY = """# a tiny model
# VERTEX LIST:
3
0 0 0
1 0 0
0 1 0

# FACE LIST:
1
0 1 2

# ANIMATION UNITS LIST:
1

# AUV11 Jaw drop (AU26/27)
1
2 0.0 -0.5 0.1

# SHAPE UNITS LIST:
1

# Head height
2
0 0 0.1 0
2 0 0.2 0

# ANIMATION PARAMETERS:
0

# GLOBAL MOTION:
0 0 0
1 1 1
0 0 0

# END OF FILE
"""


@pytest.fixture(scope="module")
def candide(data_dir):
    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.mark.realdata
def test_reference_file_counts(candide):
    assert candide.n_vertices == 113
    assert candide.faces.shape == (184, 3)
    assert len(candide.animation_units) == 65
    assert len(candide.shape_units) == 14
    assert set(MOUTH_UNITS) <= set(candide.animation_names)
    assert candide.animation_units[0].description == "Upper lip raiser (AU10)"
    assert "Mouth width" in candide.shape_names
    assert candide.animation_units[candide.unit_index("FAP3")].fapu == "MNS"


@pytest.mark.realdata
def test_jaw_drop_moves_chin_as_in_the_file(candide):
    alpha = 0.7
    moved = candide.shape(animation={"AUV11": alpha})
    np.testing.assert_allclose(moved[9] - candide.vertices[9], alpha * np.array([0, -0.26, -0.10]))
    untouched = np.setdiff1d(np.arange(113), candide.animation_units[1].vertices)
    np.testing.assert_array_equal(moved[untouched], candide.vertices[untouched])


@pytest.mark.realdata
def test_shape_and_animation_are_linear(candide, rng):
    sigma = rng.normal(size=14)
    alpha = rng.normal(size=65)
    g = candide.shape(shape_params=sigma, animation=alpha)
    expected = candide.vertices + candide.S @ sigma + candide.A @ alpha
    np.testing.assert_allclose(g, expected)
    params = rng.normal(size=(5, 4))
    frames = candide.animate(params)
    np.testing.assert_allclose(
        frames[3], candide.shape(animation=dict(zip(MOUTH_UNITS, params[3], strict=True)))
    )


def test_tiny_model():
    model = parse_wfm(TINY)
    assert model.n_vertices == 3 and model.animation_names == ("AUV11",)
    assert model.shape_names == ("Head height",)
    np.testing.assert_allclose(model.shape(animation={"AUV11": 2.0})[2], [0, 0, 0.2])
    np.testing.assert_allclose(model.shape(shape_params=[1.0])[2], [0, 1.2, 0])


@pytest.mark.parametrize(
    ("broken", "message"),
    [
        (TINY.replace("3\n0 0 0", "three\n0 0 0"), r"line 3: expected the number of vertices"),
        (TINY.replace("1 0 0\n", "1 0\n"), r"line 5: expected a vertex 'x y z' \(3 numbers\)"),
        (TINY.replace("0 1 2", "0 1 7"), r"line 10: face vertices must be integers in 0-2"),
        (
            TINY.replace("2 0.0 -0.5 0.1", "5 0.0 -0.5 0.1"),
            r"line 17: animation unit 'AUV11' moves vertex 5, but the model has 3 vertices",
        ),
        (
            TINY.replace("# SHAPE UNITS LIST:", "# SHAPE UNITZ LIST:"),
            r"line 19: unknown section 'SHAPE UNITZ LIST'",
        ),
        (TINY.split("# SHAPE UNITS LIST:")[0], r"missing section '# SHAPE UNITS LIST:'"),
        (
            TINY.replace("2\n0 0 0.1 0\n2 0 0.2 0", "2\n0 0 0.1 0"),
            r"unexpected end of file|expected 'vertex dx dy dz'",
        ),
        (
            TINY.replace("# AUV11 Jaw drop (AU26/27)\n", ""),
            r"line 15: expected the '# NAME' line of animation unit 1 of 1",
        ),
        ("0 0 0\n", r"line 1: expected a section header"),
    ],
)
def test_malformed_files_name_the_line(broken, message):
    with pytest.raises(DataError, match=message):
        parse_wfm(broken, source="broken.wfm")


def test_unknown_unit_and_wrong_shapes():
    model = parse_wfm(TINY)
    with pytest.raises(ConfigError, match="no animation unit 'AUV99'"):
        model.shape(animation={"AUV99": 1.0})
    with pytest.raises(ConfigError, match=r"expected 1 shape parameters .* shape \(2,\)"):
        model.shape(shape_params=[1.0, 2.0])
    with pytest.raises(ConfigError, match="expected parameters with 4 columns"):
        model.animate(np.zeros((3, 2)), names=("AUV11",) * 4)


def test_missing_file(tmp_path):
    with pytest.raises(DataError, match="cannot read Candide model"):
        load_candide(tmp_path / "none.wfm")


def test_rotation_is_orthonormal_and_ordered(rng):
    r = rotation_matrix(*rng.normal(size=3))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation_matrix(0, np.pi / 2, 0) @ [0, 0, 1], [1, 0, 0], atol=1e-12)


def test_weak_perspective_flips_y():
    uv = weak_perspective(
        np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 5.0]]), scale=10, translation=(100, 50)
    )
    np.testing.assert_allclose(uv, [[100, 40], [110, 50]])


def test_pinhole_matches_weak_perspective_far_away(rng):
    points = rng.normal(scale=0.1, size=(20, 3))
    pose = Pose(translation=(0.0, 0.0, -1000.0))
    uv = pinhole(points, focal=1000.0 * 50, center=(160, 120), pose=pose)
    np.testing.assert_allclose(
        uv, weak_perspective(points, scale=50, translation=(160, 120)), atol=0.1
    )
    with pytest.raises(ConfigError, match="behind the camera"):
        pinhole(points, focal=10.0, center=(0, 0))
