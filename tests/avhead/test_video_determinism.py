"""The mp4 writer gives the same bytes for the same frames, whatever the frame size."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from avhead.video import VideoWriter, read_video


@pytest.mark.parametrize("size", [48, 50, 64, 88])
def test_same_frames_same_bytes(tmp_path, size):
    # smooth content with motion: the case where uninitialised plane padding used to leak in
    y, x = np.mgrid[0:size, 0:size]
    frames = np.stack(
        [
            np.dstack([(x * 3 + k * 5) % 256, (y * 2 + k) % 256, ((x + y) * k) % 256]).astype(
                np.uint8
            )
            for k in range(12)
        ]
    )
    digests = set()
    for i in range(6):
        path = tmp_path / f"{i}.mp4"
        with VideoWriter(path, fps=25, size=(size, size)) as w:
            for f in frames:
                w.write(f)
        digests.add(hashlib.sha256(path.read_bytes()).hexdigest())
    assert len(digests) == 1
    decoded, _, _ = read_video(tmp_path / "0.mp4")
    assert decoded.shape == frames.shape
    assert np.abs(decoded.astype(int) - frames).mean() < 12
