"""track_video on a real GRID clip: CSV output, overlay drawing, the sign of the jaw drop."""

import csv

import numpy as np

from avhead.tracking import TrackerConfig, draw_overlay, track_video


def test_grid_clip(grid_clip, tmp_path):
    seen = []
    calls = []
    result = track_video(
        grid_clip,
        config=TrackerConfig(),
        on_frame=lambda frame, state: seen.append((frame.shape, state.frame_index)),
        progress=lambda done, total: calls.append(done),
    )
    assert result.n_frames == 75 and result.fps == 25.0
    assert len(seen) == 75 and calls[-1] == 75
    assert result.source == str(grid_clip)
    assert not result.lost.any()
    # "bin blue at f two now": the mouth is open (jaw drop up) in the words, not in the
    # leading silence (which ends at 0.95 s).
    jaw = result.visual(["AUV11"])[:, 0]
    speech = (result.times > 1.0) & (result.times < 2.1)
    assert jaw[speech].max() > 0.25
    assert jaw[speech].max() > jaw[:5].max() + 0.2
    path = tmp_path / "out" / "params.csv"
    result.to_csv(path)
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == [
        "time", "rx", "ry", "rz", "scale", "tx", "ty",
        "AUV0", "AUV11", "AUV2", "AUV14", "residual", "lost",
    ]  # fmt: skip
    assert len(rows) == 76
    np.testing.assert_allclose([float(r[8]) for r in rows[1:]], jaw, atol=1e-6)


def test_draw_overlay(synthetic, candide):
    from avhead.tracking import FaceTracker

    tracker = FaceTracker(candide=candide)
    state = tracker.init(synthetic.frames[0])
    frame = synthetic.frames[0]
    out = draw_overlay(frame, state, scale=2)
    assert out.shape == (2 * frame.shape[0], 2 * frame.shape[1], 3) and out.dtype == np.uint8
    plain = draw_overlay(frame, state, text=False)
    assert plain.shape == frame.shape and not np.array_equal(plain, frame)
    assert np.array_equal(frame, synthetic.frames[0])  # the input is not drawn on


def test_a_face_three_times_larger(grid_clip):
    """The texture stays 64 pixels wide: a large face is blurred, not aliased, and tracks."""
    import cv2

    from avhead.video import read_video

    frames, _, _ = read_video(grid_clip, max_frames=30)
    small = track_video(frames)
    big = np.stack([cv2.resize(f, None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC) for f in frames])
    large = track_video(big)
    assert not large.lost.any()
    np.testing.assert_allclose(large.pose[:, 3], 3 * small.pose[:, 3], rtol=0.05)
    jaw_small, jaw_large = small.visual(["AUV11"])[:, 0], large.visual(["AUV11"])[:, 0]
    assert np.corrcoef(jaw_small, jaw_large)[0, 1] > 0.9
