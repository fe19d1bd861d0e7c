"""Rendering an animation by rectangles (HeadRenderer.render_sequence) gives the full frames."""

import numpy as np
import pytest

from avhead.candide import MOUTH_UNITS
from avhead.errors import RenderError
from avhead.face.head import load_head

pytestmark = pytest.mark.render


@pytest.fixture(scope="module")
def rig(tmp_path_factory, data_dir):
    from avhead.candide import load_candide
    from avhead.retarget import build_rig
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    candide = load_candide(data_dir / "candide3/candide3.wfm")
    head = load_head(synthetic_head(tmp_path_factory.mktemp("seq"), candide))
    return build_rig(head, true_calibration(head), candide=candide)


def _params(n, rng):
    """Mouth movements from closed to wide open and back, with jitter (a frame repeats)."""
    t = np.linspace(0, 2 * np.pi, n)
    p = np.stack(
        [0.3 * np.sin(t), 0.6 * (1 - np.cos(t)) / 2, 0.3 * np.sin(2 * t), 0.2 * t / t[-1]], 1
    )
    p += rng.normal(0, 0.02, p.shape)
    p[5] = p[4]
    return p


@pytest.mark.parametrize("antialias", [0, 4])
def test_sequence_frames_equal_full_renders(rig, rng, antialias):
    from avhead.face.animation import TalkingHead

    params = _params(12, rng)
    with TalkingHead(rig, size=(160, 120), antialias=antialias) as th:
        basis = rig.unit_basis(list(MOUTH_UNITS))
        full = [th.renderer.render(rig.rest + rig.operator @ (basis @ p)) for p in params]
        fast = list(th.frames(params))
        assert th.renderer._box_vertices is not None  # the rectangles were used
    assert len(fast) == len(full)
    for k, (a, b) in enumerate(zip(fast, full, strict=True)):
        assert a.shape == (120, 160, 3) and a.dtype == np.uint8
        assert np.array_equal(a, b), f"frame {k}: {np.count_nonzero((a != b).any(2))} pixels differ"
    assert not np.array_equal(full[0], full[6])  # the mouth moved: the test can fail
    assert len({id(a) for a in fast}) == len(fast)  # every frame is its own array


def test_sequence_without_dynamic_vertices_renders_full_frames(rig):
    from avhead.face.render import HeadRenderer, face_camera

    cam = face_camera(rig.calibration, rig.candide, aspect=4 / 3)
    moved = rig.rest.copy()
    moved[:, 0] += 0.05 * rig.head.scale  # the whole head moves: nothing may be kept
    with HeadRenderer(rig.head, size=(96, 72), camera=cam) as r:
        assert r._box_vertices is None
        frames = list(r.render_sequence([rig.rest, moved, rig.rest]))
        assert np.array_equal(frames[0], r.render(rig.rest))
        assert np.array_equal(frames[1], r.render(moved))
        assert np.array_equal(frames[0], frames[2]) and not np.array_equal(frames[0], frames[1])
        with pytest.raises(RenderError, match="expected vertices of shape"):
            list(r.render_sequence([rig.rest[:10]]))


def test_box_is_clipped_to_the_image(rig):
    from avhead.face.render import BOX_MARGIN, HeadRenderer, face_camera

    cam = face_camera(rig.calibration, rig.candide, aspect=4 / 3)
    with HeadRenderer(rig.head, size=(96, 72), camera=cam) as r:
        assert r._box(np.array([[10.2, 5.5], [20.7, 30.1]])) == (
            10 - BOX_MARGIN,
            72 - (31 + BOX_MARGIN + 1),
            (21 + BOX_MARGIN + 1) - (10 - BOX_MARGIN),
            (31 + BOX_MARGIN + 1) - (5 - BOX_MARGIN),
        )
        assert r._box(np.array([[-50.0, -50.0], [500.0, 500.0]])) == (0, 0, 96, 72)
        assert r._box(np.array([[-50.0, 10.0], [-20.0, 20.0]])) is None  # left of the image
        assert r._box(np.array([[np.nan, 1.0]])) == (0, 0, 96, 72)
        assert r._box(np.zeros((0, 2))) is None


def test_mouth_shading_is_cached_on_disk(rig, tmp_path, monkeypatch):
    from avhead.face import animation
    from avhead.face.shading import mouth_shading

    monkeypatch.setenv("AVHEAD_CACHE", str(tmp_path))
    monkeypatch.setattr(animation, "_MEMORY", {})
    expected = mouth_shading(rig)
    first = animation.cached_mouth_shading(rig)
    np.testing.assert_array_equal(first, expected)
    files = list((tmp_path / "shading").glob("*.npy"))
    assert len(files) == 1
    monkeypatch.setattr(animation, "_MEMORY", {})  # a new process: read from the disk
    monkeypatch.setattr(
        "avhead.face.shading.mouth_shading", lambda rig: pytest.fail("recomputed the shading")
    )
    np.testing.assert_array_equal(animation.cached_mouth_shading(rig), expected)
    files[0].write_bytes(b"not an array")  # a damaged cache file is recomputed, not fatal
    monkeypatch.setattr(animation, "_MEMORY", {})
    monkeypatch.setattr("avhead.face.shading.mouth_shading", lambda rig: expected)
    np.testing.assert_array_equal(animation.cached_mouth_shading(rig), expected)


def test_a_moved_static_vertex_makes_a_whole_frame(rig):
    from avhead.face.render import HeadRenderer, face_camera

    cam = face_camera(rig.calibration, rig.candide, aspect=4 / 3)
    dynamic = np.zeros(rig.head.n_vertices, dtype=bool)
    dynamic[:10] = True
    moved = rig.rest.copy()
    moved[:, 0] += 0.05 * rig.head.scale  # breaks the promise of ``dynamic``
    with HeadRenderer(rig.head, size=(96, 72), camera=cam, dynamic=dynamic) as r:
        frames = list(r.render_sequence([rig.rest, moved]))
        assert np.array_equal(frames[1], r.render(moved))
