"""HD video tracked at the working resolution (avhead.tracking.working, track_video)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from avhead.errors import TrackerConfigError, TrackingError
from avhead.tracking import FaceTracker, TrackerConfig, track_video
from avhead.tracking.working import REDUCE_BELOW, SourceFrame, WorkingFrame, choose_factor


def test_working_frame_maps_back_to_the_original_pixels():
    work = WorkingFrame.of(1920, 1080, 0.25)
    assert work.size == (480, 270) and work.reduced and work.factor == pytest.approx(0.25)
    assert not WorkingFrame.of(640, 480, 1.0).reduced
    assert choose_factor(300.0, 80.0) == pytest.approx(80 / 300)
    assert choose_factor(90.0, 80.0) == 1.0  # 0.89 >= REDUCE_BELOW: not worth reducing
    assert choose_factor(80 / REDUCE_BELOW + 1, 80.0) < REDUCE_BELOW
    assert choose_factor(300.0, None) == 1.0
    frame = SourceFrame(np.zeros((1080, 1920, 3), np.uint8))
    assert frame.array(work.size).shape == (270, 480, 3)
    assert frame.array(work.size, "gray").shape == (270, 480)


def test_config_checks():
    with pytest.raises(
        TrackerConfigError, match=r"working_scale \(.*\) must be a number in \[20, 1000\], got 5"
    ):
        TrackerConfig(working_scale=5)
    with pytest.raises(TrackerConfigError, match=r"skip_loop_filter must be true or false"):
        TrackerConfig(skip_loop_filter="yes")


def test_gray_frames_only_for_gray_tracking(synthetic, candide):
    tracker = FaceTracker(TrackerConfig(), candide=candide)
    tracker.init(synthetic.frames[0])
    gray = cv2.cvtColor(synthetic.frames[1], cv2.COLOR_RGB2GRAY)
    state = tracker.step(gray)
    assert not state.lost
    red = FaceTracker(TrackerConfig(channels="gray+redness"), candide=candide)
    red.init(synthetic.frames[0])
    with pytest.raises(TrackingError, match=r"expected an RGB frame"):
        red.step(gray)


@pytest.fixture(scope="module")
def upscaled(synthetic):
    """The synthetic sequence 3.5 times larger (GRID's face at 1080p-like size)."""
    h, w = synthetic.frames.shape[1:3]
    size = (round(w * 3.5), round(h * 3.5))
    return np.stack([cv2.resize(f, size, interpolation=cv2.INTER_CUBIC) for f in synthetic.frames])


def test_large_frames_tracked_at_the_face_size(synthetic, upscaled, candide):
    small = track_video(synthetic.frames, config=TrackerConfig(), candide=candide)
    big = track_video(upscaled, config=TrackerConfig(), candide=candide)
    assert big.working_factor == pytest.approx(80 / (3.5 * small.pose[0, 3]), rel=0.1)
    assert not big.lost.any()
    for j in range(4):
        assert np.corrcoef(small.units[:, j], big.units[:, j])[0, 1] > 0.97
    assert np.abs(small.units - big.units).mean() < 0.05
    # the pose is in the large frames' own pixels
    np.testing.assert_allclose(big.pose[:, 3], 3.5 * small.pose[:, 3], rtol=0.04)
    np.testing.assert_allclose(big.pose[:, 4:], (small.pose[:, 4:] + 0.5) * 3.5 - 0.5, atol=4)
    full = track_video(
        upscaled[:3], config=dataclasses.replace(TrackerConfig(), working_scale=None),
        candide=candide,
    )  # fmt: skip
    assert full.working_factor == 1.0


def test_hd_file_and_overlay_in_original_pixels(synthetic, upscaled, candide, tmp_path):
    from avhead.video import write_video

    path = tmp_path / "hd.mp4"
    write_video(path, upscaled[:20], fps=30)
    seen = []
    result = track_video(
        path, config=TrackerConfig(), candide=candide,
        on_frame=lambda frame, state: seen.append((frame.shape, state.points.max(axis=0))),
    )  # fmt: skip
    assert result.working_factor < 0.5 and result.fps == pytest.approx(30)  # deblocking skipped
    assert not result.lost.any()
    assert seen[0][0] == upscaled.shape[1:]  # on_frame sees the file's own frames
    assert seen[0][1][0] > 0.5 * upscaled.shape[2]  # and the mesh in their pixels
    reference = track_video(upscaled[:20], config=TrackerConfig(), candide=candide)
    assert np.abs(result.units - reference.units).mean() < 0.05
    assert track_video(path, config=TrackerConfig(), candide=candide, max_frames=5).n_frames == 5
