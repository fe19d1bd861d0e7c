"""Fixtures of the tracker tests: Candide-3, a GRID frame and a synthetic sequence from it."""

from __future__ import annotations

import numpy as np
import pytest

from avhead.candide import load_candide


@pytest.fixture(scope="session")
def candide(data_dir):
    return load_candide(data_dir / "candide3" / "candide3.wfm")


@pytest.fixture(scope="session")
def grid_clip(data_dir):
    path = data_dir / "grid" / "s1" / "video" / "bbaf2n.mpg"
    if not path.is_file():
        pytest.skip(f"GRID clip {path} not in the data folder")
    return path


@pytest.fixture(scope="session")
def grid_frame(grid_clip):
    from avhead.video import read_video

    frames, _, _ = read_video(grid_clip, max_frames=1)
    return frames[0]


@pytest.fixture(scope="session")
def synthetic(grid_frame, candide):
    """40 frames of a GRID face texture on Candide-3 under known motion, noise, drift."""
    from avhead.tracking.synthetic import render_sequence, smooth_trajectories

    rng = np.random.default_rng(20110711)
    n = 40
    pose = smooth_trajectories(
        n, rng=rng, amplitudes=[np.radians(6), np.radians(8), np.radians(5), 0.05, 8, 5]
    )
    units = smooth_trajectories(n, rng=rng, amplitudes=[0.3, 0.5, 0.4, 0.3], max_frequency=3)
    units[:, 1] = np.abs(units[:, 1])  # the jaw only opens
    return render_sequence(
        grid_frame,
        pose,
        units,
        candide=candide,
        noise=3.0,
        gain=np.linspace(1.0, 0.8, n),
        bias=np.linspace(0.0, 15.0, n),
        rng=rng,
    )
