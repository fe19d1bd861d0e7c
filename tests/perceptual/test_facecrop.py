"""Stable face crop for the natural condition (perceptual.facecrop)."""

from __future__ import annotations

import numpy as np
import pytest

from perceptual.facecrop import CropBox, crop_frames, stable_face_box


def test_no_face_uses_whole_frame_with_aspect(rng):
    frames = rng.integers(0, 255, size=(5, 90, 160, 3), dtype=np.uint8)
    box = stable_face_box(frames, aspect=1.0)
    assert not box.detected
    assert box.w == box.h == 90 and 0 <= box.x <= 160 - 90 and box.y == 0
    wide = stable_face_box(frames, aspect=16 / 9)
    assert (wide.w, wide.h) == (160, 90)


def test_crop_frames_size_and_content():
    frames = np.zeros((3, 100, 100, 3), np.uint8)
    frames[:, 40:60, 40:60] = 255
    out = crop_frames(frames, CropBox(30, 30, 40, 40), size=(80, 80))
    assert out.shape == (3, 80, 80, 3)
    assert out[:, 40, 40].min() == 255 and out[:, 2, 2].max() == 0


@pytest.mark.realdata
def test_grid_face_found_and_stable(data_dir):
    from avhead.video import read_video

    frames, _, _ = read_video(data_dir / "grid" / "s1" / "video" / "bbaf2n.mpg", max_frames=40)
    box = stable_face_box(frames, aspect=1.0, margin=0.35)
    assert box.detected
    # GRID s1: the face is in the upper middle of the 360x288 frame, about 100-150 px wide
    assert 150 < box.w < 288 and box.w == box.h
    cx, cy = box.x + box.w / 2, box.y + box.h / 2
    assert 120 < cx < 240 and 100 < cy < 220
    # the same box for every probe count (median of detections)
    again = stable_face_box(frames, aspect=1.0, margin=0.35, n_probe=9)
    assert abs(again.x - box.x) < 8 and abs(again.w - box.w) < 12
