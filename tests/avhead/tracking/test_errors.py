"""Bad input: wrong configuration, no face, unreadable video, bad frames."""

import numpy as np
import pytest

from avhead.errors import ConfigError, TrackerConfigError, TrackingError
from avhead.tracking import (
    FaceNotFoundError,
    FaceTracker,
    TrackerConfig,
    detect_landmarks,
    track_video,
)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"units": "AUV11"}, "sequence of animation-unit names"),
        ({"units": ("AUV11", "AUV11")}, "duplicates"),
        ({"channels": "rgb"}, "channels must be one of"),
        ({"loss": "cauchy"}, "loss must be one of"),
        ({"texture_width": 8}, r"texture_width must be an integer in \[16, 512\]"),
        ({"texture_width": 64.0}, "texture_width must be an integer"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"learning_rate": 0.0}, r"learning_rate must be a number in \(0, 1\], got 0.0"),
        ({"learning_rate": 1.5}, r"learning_rate must be a number in \(0, 1\], got 1.5"),
        ({"tolerance": float("nan")}, "tolerance must be a number > 0, got nan"),
        ({"lost_residual": -1}, "lost_residual must be a number > 0, got -1"),
        ({"min_face": 1.5}, r"min_face must be a number in \(0, 1\), got 1.5"),
        ({"smoothing": 20}, r"smoothing \(pixels\) must be a number in \[0, 10\], got 20"),
        ({"unit_bounds": (1.0, -1.0)}, "unit_bounds must have low < high"),
        ({"unit_bounds": "wide"}, "unit_bounds must be a pair"),
        ({"scale_range": (-1.0, 2.0)}, "scale_range low must be a number > 0, got -1.0"),
        (
            {"texture_top": -5.0},
            r"texture_top \(a Candide-3 height, or None\) must be a number > -0.8",
        ),
        ({"init_frames": 0}, "init_frames"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(TrackerConfigError, match=match):
        TrackerConfig(**kwargs)


def test_config_error_is_both_a_tracking_and_a_config_error():
    with pytest.raises(TrackingError):
        TrackerConfig(loss="x")
    with pytest.raises(ConfigError):
        TrackerConfig(loss="x")
    assert TrackerConfig().to_dict()["units"] == ["AUV0", "AUV11", "AUV2", "AUV14"]


def test_unknown_unit_is_reported_at_init(grid_frame, candide):
    tracker = FaceTracker(TrackerConfig(units=("AUV11", "AUV99")), candide=candide)
    with pytest.raises(TrackerConfigError, match="no animation unit 'AUV99'"):
        tracker.init(grid_frame)


def test_config_must_be_a_tracker_config():
    with pytest.raises(TrackerConfigError, match="must be a TrackerConfig"):
        FaceTracker({"units": ()})
    with pytest.raises(TrackerConfigError, match="must be a TrackerConfig"):
        track_video(np.zeros((1, 64, 64, 3), np.uint8), config={"units": ()})


def test_no_face_in_a_frame(rng):
    noise = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    with pytest.raises(FaceNotFoundError, match="no face found by the Haar cascade"):
        detect_landmarks(noise)
    with pytest.raises(TrackingError, match="expected an RGB or gray uint8 frame"):
        detect_landmarks(noise.astype(np.float32))


def test_no_face_in_a_video(rng, candide):
    frames = rng.integers(0, 256, (4, 120, 160, 3), dtype=np.uint8)
    with pytest.raises(TrackingError, match="no face found in the first 2 frames"):
        track_video(frames, config=TrackerConfig(init_frames=2), candide=candide)
    with pytest.raises(TrackingError, match="no face found in any of its 4 frames"):
        track_video(frames, config=TrackerConfig(init_frames=10), candide=candide)


@pytest.mark.parametrize(
    ("frames", "match"),
    [
        (np.zeros((0, 64, 64, 3), np.uint8), "no frames to track"),
        (np.zeros((3, 64, 64), np.uint8), r"shape \(n_frames, height, width, 3\)"),
        (np.zeros((3, 64, 64, 3), np.float32), "dtype float32"),
        ([], "no frames to track"),
        (42, "expected a video path or a sequence of RGB frames"),
    ],
)
def test_bad_frames(frames, match, candide):
    with pytest.raises(TrackingError, match=match):
        track_video(frames, candide=candide)


def test_bad_frame_for_the_tracker(grid_frame):
    with pytest.raises(TrackingError, match="expected an RGB frame"):
        FaceTracker().init(grid_frame[..., 0])
    with pytest.raises(TrackingError, match="too small"):
        FaceTracker().init(grid_frame[:16, :16])


def test_missing_and_unreadable_video(tmp_path):
    with pytest.raises(TrackingError, match="does not exist"):
        track_video(tmp_path / "nothing.mpg")
    garbage = tmp_path / "garbage.mpg"
    garbage.write_bytes(b"this is not a video" * 100)
    with pytest.raises(TrackingError, match=r"cannot track .*garbage\.mpg"):
        track_video(garbage)


def test_bad_fps_for_frames(grid_frame):
    with pytest.raises(TrackerConfigError, match="fps must be a positive number"):
        track_video(grid_frame[None], fps=0)
