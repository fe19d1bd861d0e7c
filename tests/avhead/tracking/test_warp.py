import cv2
import numpy as np
import pytest

from avhead.errors import ConfigError
from avhead.tracking.warp import build_texture_map, rasterize, triangle_ids

SQUARE = np.array([[1.0, 1.0], [30.0, 1.0], [30.0, 20.0], [1.0, 20.0]])
FACES = np.array([[0, 1, 2], [0, 2, 3]])


def test_texture_map_pixels_know_their_triangle_and_position():
    tmap = build_texture_map(SQUARE, FACES, width=32, height=22)
    assert tmap.n_pixels == pytest.approx(30 * 20, rel=0.1)
    np.testing.assert_allclose(tmap.bary.sum(axis=1), 1.0)
    assert np.all(tmap.bary >= 0)
    # Placing the mesh where it was drawn maps every pixel onto itself.
    xy = tmap.weights @ SQUARE
    np.testing.assert_allclose(xy[:, 0], tmap.cols, atol=1e-9)
    np.testing.assert_allclose(xy[:, 1], tmap.rows, atol=1e-9)
    assert set(np.unique(tmap.face_index)) == {0, 1}


def test_sampling_follows_an_affine_placement():
    tmap = build_texture_map(SQUARE, FACES, width=32, height=22)
    yy, xx = np.mgrid[0:100, 0:120].astype(np.float32)
    image = xx + 2 * yy  # a linear image: bilinear sampling is exact
    a = np.array([[1.5, 0.3], [-0.2, 1.2]])
    placed = SQUARE @ a.T + np.array([20.0, 15.0])
    values = tmap.sample(image, placed)
    expected_xy = np.stack([tmap.cols, tmap.rows], 1) @ a.T + np.array([20.0, 15.0])
    # cv2.remap interpolates with 1/32-pixel fixed-point weights: 3 * 1/32 at most here.
    np.testing.assert_allclose(values, expected_xy[:, 0] + 2 * expected_xy[:, 1], atol=0.1)
    image3 = np.dstack([image, -image, image * 0 + 7])
    assert tmap.sample(image3, placed).shape == (tmap.n_pixels, 3)


def test_to_image_lays_values_out():
    tmap = build_texture_map(SQUARE, FACES, width=32, height=22)
    img = tmap.to_image(np.ones(tmap.n_pixels), fill=-1.0)
    assert img.shape == (22, 32)
    assert (img == 1).sum() == tmap.n_pixels and img[0, 0] == -1


def test_degenerate_triangles_cover_nothing_and_depth_orders():
    points = np.array([[2.0, 2.0], [20.0, 2.0], [2.0, 20.0], [11.0, 2.0]])
    faces = np.array([[0, 1, 2], [0, 3, 1]])  # the second one has zero area
    ids = triangle_ids(points, faces, None, (24, 24))
    assert set(np.unique(ids)) == {-1, 0}
    overlapping = np.array([[0, 1, 2], [0, 1, 2]])
    near_second = triangle_ids(points, overlapping, np.array([0.0, 0.0, 0.0, 0.0]), (24, 24))
    assert set(np.unique(near_second)) == {-1, 1}  # equal depth: the later one is drawn last


def test_rasterize_translates_an_image():
    rng = np.random.default_rng(0)
    source = cv2.GaussianBlur(rng.uniform(0, 255, (40, 50)).astype(np.float32), (0, 0), 2)
    moved = SQUARE + np.array([5.0, 3.0])
    out, covered = rasterize(source, SQUARE, moved, FACES, shape=(40, 50))
    assert covered.sum() > 500
    rows, cols = np.nonzero(covered)
    np.testing.assert_allclose(out[rows, cols], source[rows - 3, cols - 5], atol=1e-2)
    background = np.full((40, 50), 9.0, np.float32)
    out2, covered2 = rasterize(source, SQUARE, moved, FACES, shape=(40, 50), background=background)
    assert np.all(out2[~covered2] == 9.0)


def test_texture_map_rejects_bad_sizes():
    with pytest.raises(ConfigError, match="at least 4x4"):
        build_texture_map(SQUARE, FACES, width=2, height=22)
    with pytest.raises(ConfigError, match="covers no pixel"):
        build_texture_map(SQUARE + 1000, FACES, width=32, height=22)
