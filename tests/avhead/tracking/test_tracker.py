"""Synthetic validation: a real face texture moved by known pose and mouth-unit trajectories."""

import numpy as np
import pytest

from avhead.errors import TrackingError
from avhead.tracking import FaceTracker, TrackerConfig, track_video
from avhead.tracking.synthetic import render_sequence


def _acc(a, b):
    return float(np.corrcoef(a, b)[0, 1])


@pytest.fixture(scope="module")
def tracked(synthetic, candide):
    return track_video(synthetic.frames, config=TrackerConfig(), candide=candide, fps=25)


def test_tracked_mouth_units_follow_the_truth(tracked, synthetic):
    for name in ("AUV11", "AUV2"):
        j = synthetic.unit_names.index(name)
        acc = _acc(tracked.visual([name])[:, 0], synthetic.units[:, j])
        assert acc >= 0.9, f"{name}: ACC {acc:.3f}"
    # Jaw drop keeps its sign and scale: it increases when the mouth opens.
    slope = np.polyfit(synthetic.units[:, 1], tracked.visual(["AUV11"])[:, 0], 1)[0]
    assert 0.8 < slope < 1.25


def test_tracked_pose_follows_the_truth(tracked, synthetic):
    error = np.degrees(np.abs(tracked.pose[:, :3] - synthetic.pose[:, :3]))
    assert error.mean() < 2.0, f"mean rotation error {error.mean(axis=0)} degrees"
    np.testing.assert_allclose(tracked.pose[:, 4:], synthetic.pose[:, 4:], atol=3.0)
    np.testing.assert_allclose(tracked.pose[:, 3] / synthetic.pose[:, 3], 1.0, atol=0.05)
    assert not tracked.lost.any()
    assert tracked.residual.max() < TrackerConfig().lost_residual


def test_result_shapes_and_names(tracked, synthetic):
    n = synthetic.frames.shape[0]
    assert tracked.pose.shape == (n, 6) and tracked.units.shape == (n, 4)
    assert tracked.unit_names == ("AUV0", "AUV11", "AUV2", "AUV14")
    np.testing.assert_allclose(tracked.times, np.arange(n) / 25)
    assert tracked.shape_params.shape == (len(tracked.shape_names),)
    assert tracked.person is not None
    with pytest.raises(TrackingError, match="were not tracked"):
        tracked.visual(["AUV6"])


def test_person_model_fits_a_first_frame_that_is_not_neutral(synthetic, grid_frame, candide):
    """With the person model of a neutral clip, a clip starting mouth-open is fitted, not
    assumed neutral."""
    rng = np.random.default_rng(3)
    n = 3
    units = np.tile([0.0, 0.4, 0.2, 0.0], (n, 1))
    opened = render_sequence(grid_frame, np.zeros((n, 6)), units, candide=candide, rng=rng)
    neutral = FaceTracker(TrackerConfig(), candide=candide)
    neutral.init(synthetic.frames[0])
    tracker = FaceTracker(TrackerConfig(), candide=candide)
    state = tracker.init(opened.frames[0], person=neutral.person_)
    assert state.units[1] == pytest.approx(0.4, abs=0.1)
    assert state.units[2] == pytest.approx(0.2, abs=0.15)
    assert not state.lost
    # Without it the open mouth is taken as neutral.
    naive = FaceTracker(TrackerConfig(), candide=candide).init(opened.frames[0])
    assert naive.units[1] == 0.0


def test_tracker_flags_a_lost_face_and_recovers(synthetic, candide, rng):
    frames = synthetic.frames[:12].copy()
    frames[6] = rng.integers(0, 256, frames[6].shape, dtype=np.uint8)  # a corrupt frame
    result = track_video(frames, config=TrackerConfig(), candide=candide)
    assert result.lost[6]
    assert not result.lost[:6].any() and not result.lost[8:].any()
    assert result.residual[6] > result.residual[5]


def test_step_before_init_is_an_error(synthetic):
    with pytest.raises(TrackingError, match="not initialised"):
        FaceTracker().step(synthetic.frames[0])


def test_leading_frames_without_a_face_are_lost(synthetic, candide, rng):
    frames = synthetic.frames[:8].copy()
    frames[:2] = rng.integers(0, 256, frames[:2].shape, dtype=np.uint8)
    indices = []
    result = track_video(
        frames, candide=candide, on_frame=lambda f, s: indices.append(s.frame_index)
    )
    assert result.lost.tolist() == [True, True] + [False] * 6
    assert indices == list(range(8))
    np.testing.assert_allclose(result.units[0], result.units[2])  # filled with the first fit
