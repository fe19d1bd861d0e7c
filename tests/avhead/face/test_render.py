import math

import numpy as np
import pytest

from avhead.errors import RenderError
from avhead.face.head import load_head
from avhead.face.render import (
    Camera,
    HeadRenderer,
    draw_wireframe,
    face_camera,
    head_camera,
    project,
    triangle_edges,
)

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture(scope="module")
def head(tmp_path_factory, candide):
    from tests.avhead._synthetic_heads import synthetic_head

    return load_head(synthetic_head(tmp_path_factory.mktemp("render"), candide))


def test_camera_pose_and_projection():
    cam = Camera(eye=(0.0, 0.0, 10.0), target=(0.0, 0.0, 0.0), yfov=math.radians(30))
    pose = cam.pose
    assert np.allclose(pose[:3, 3], [0, 0, 10])
    assert np.allclose(pose[:3, 2], [0, 0, 1])  # looks down -z
    px = project(np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), cam, (200, 100))
    assert np.allclose(px[0], [100, 50])
    f = 50 / math.tan(math.radians(15))
    assert np.allclose(px[1], [100 + f / 10, 50]) and np.allclose(px[2], [100, 50 - f / 10])
    with pytest.raises(RenderError, match="eye and target coincide"):
        _ = Camera(eye=(0, 0, 0), target=(0, 0, 0)).pose
    with pytest.raises(RenderError, match="up is parallel"):
        _ = Camera(eye=(0, 0, 1), target=(0, 0, 0), up=(0, 0, 1)).pose


def test_render_frames_and_update_buffers_in_place(head):
    cam = head_camera(head, aspect=4 / 3)
    with HeadRenderer(head, size=(96, 72), camera=cam) as r:
        a = r.render()
        assert a.shape == (72, 96, 3) and a.dtype == np.uint8
        background = a[0, 0].copy()
        assert np.any(np.any(a != background, axis=2))  # the head is in view
        # the projected head centre is drawn, not background
        center = project(head.vertices[head.role_mask("skin")].mean(0), cam, (96, 72))
        x, y = np.round(center).astype(int)
        assert np.any(a[y, x] != background)
        primitive = r._parts[0][1]
        buffers = list(primitive._buffers)
        moved = head.vertices + np.array([0.3, 0.0, 0.0]) * head.scale
        b = r.render(moved)
        assert not np.array_equal(a, b)
        assert primitive._buffers == buffers  # same GPU buffers, overwritten in place
        c = r.render(head.vertices)
        assert np.array_equal(a, c)


def test_render_errors(head):
    with pytest.raises(RenderError, match="render width must be an integer >= 1, got 0"):
        HeadRenderer(head, size=(0, 10))
    with (
        HeadRenderer(head, size=(32, 32)) as r,
        pytest.raises(RenderError, match="expected vertices of shape"),
    ):
        r.render(np.zeros((3, 3)))
    with pytest.raises(
        RenderError, match=r"antialias \(samples\) must be one of 0, 2, 4, 8, got 3"
    ):
        HeadRenderer(head, size=(32, 32), antialias=3)
    with pytest.raises(RenderError, match="vertex_colors must have shape"):
        HeadRenderer(head, size=(32, 32), vertex_colors=np.ones((3, 4)))


def test_wireframe_overlay(head, candide):
    from tests.avhead._synthetic_heads import true_calibration

    cal = true_calibration(head)
    cam = face_camera(cal, candide, aspect=1.0)
    image = np.zeros((64, 64, 3), np.uint8)
    from avhead.face.calibration import candide_vertices

    pts = candide_vertices(cal, candide)
    out = draw_wireframe(image, pts, triangle_edges(candide.faces), cam, dots=pts[:5])
    assert out.shape == image.shape and image.max() == 0  # a copy
    assert (out[..., 0] == 255).any()  # red dots
    assert (out[..., 2] > 200).any()  # cyan lines
    # the face camera frames Candide-3: every vertex projects inside the image
    px = project(pts, cam, (64, 64))
    assert px.min() >= 0 and px.max() <= 64


def test_closing_one_renderer_keeps_the_others_working(head):
    a = HeadRenderer(head, size=(32, 32))
    b = HeadRenderer(head, size=(32, 32))
    first = b.render()
    a.render()
    a.close()  # pyrender alone would eglTerminate the display shared with b
    assert np.array_equal(b.render(head.vertices), first)
    b.close()


def test_partial_normals_match_full_normals(head, rng):
    from avhead.face.render import _Normals

    dynamic = np.zeros(head.n_vertices, dtype=bool)
    dynamic[rng.choice(head.n_vertices, 200, replace=False)] = True
    # welded members move together
    dynamic = np.isin(head.weld, head.weld[dynamic])
    moved = head.vertices.copy()
    moved[dynamic] += rng.normal(0, 0.02 * head.scale, (dynamic.sum(), 3))
    full, partial = _Normals(head), _Normals(head, dynamic)
    assert np.allclose(partial(moved), full(moved), atol=1e-9)
    assert np.allclose(partial(head.vertices), full(head.vertices), atol=1e-9)
    with pytest.raises(RenderError, match="dynamic must be a mask"):
        HeadRenderer(head, size=(32, 32), dynamic=np.ones(3, bool))
