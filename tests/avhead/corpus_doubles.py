"""A stand-in face tracker and tiny synthetic talking-face clips for the corpus-builder tests.

The fake tracker reads the clip's frames and derives deterministic "units" from their colours;
frames painted bright red are reported lost. It is a module-level function so that worker
processes can unpickle it. ``AVHEAD_TEST_TRACK_DELAY`` (seconds per clip) slows it down, to kill
a build midway.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from avhead.candide import MOUTH_UNITS
from avhead.errors import TrackingError, VideoError

FPS = 25.0
SIZE = 32
SAMPLE_RATE = 16000
LOST_RED = 250  # a frame whose red mean exceeds 200 is "lost"


@dataclass(frozen=True)
class FakeConfig:
    units: tuple[str, ...] = (*MOUTH_UNITS, "AUV3")

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class FakePerson:
    """The colour of a reference clip's first frame: subtracted from every unit value."""

    offset: tuple[float, ...]
    source: str = ""

    def save(self, path) -> None:
        np.savez(path, offset=np.array(self.offset))


@dataclass(frozen=True)
class FakeTrack:
    times: np.ndarray
    pose: np.ndarray
    units: np.ndarray
    unit_names: tuple[str, ...]
    residual: np.ndarray
    lost: np.ndarray
    shape_params: np.ndarray
    shape_names: tuple[str, ...]
    fps: float
    person: FakePerson | None = None


def fake_track(path, *, config=None, progress=False, person=None) -> FakeTrack:
    from avhead.video import read_video

    config = config if config is not None else FakeConfig()
    try:
        frames, times, fps = read_video(path)
    except VideoError as exc:
        raise TrackingError(f"cannot track {path}: {exc}") from exc
    time.sleep(float(os.environ.get("AVHEAD_TEST_TRACK_DELAY", "0")))
    rgb = frames.reshape(frames.shape[0], -1, 3).mean(axis=1) / 255.0  # (T, 3)
    lost = rgb[:, 0] > 200 / 255.0
    units = np.column_stack(
        [rgb[:, 0], rgb[:, 1], rgb[:, 2], rgb.mean(axis=1), rgb[:, 1] - rgb[:, 2]][
            : len(config.units)
        ]
    )
    if person is None:
        person = FakePerson(offset=tuple(float(v) for v in units[0]), source=str(path))
    else:
        units = units - np.array(person.offset)
    n = frames.shape[0]
    pose = np.column_stack([np.zeros((n, 3)), np.ones(n), rgb[:, :2] * 10])
    return FakeTrack(
        times=times,
        pose=pose,
        units=units,
        unit_names=tuple(config.units),
        residual=np.where(lost, 2.0, 0.1),
        lost=lost,
        shape_params=np.array([0.1, -0.2]),
        shape_names=("SU0", "SU1"),
        fps=fps,
        person=person,
    )


def write_clip(path, *, n_frames: int, seed: int, lost=(), audio_s: float | None = None) -> None:
    """A small H.264 + AAC clip: slowly changing colours, frames in ``lost`` painted red."""
    from avhead.video import write_video

    rng = np.random.default_rng(seed)
    base = rng.uniform(40, 160, size=3)
    frames = []
    for k in range(n_frames):
        colour = base + 30 * np.sin(0.3 * k + np.arange(3))
        if k in lost:
            colour = np.array([LOST_RED, 20, 20])
        frames.append(np.full((SIZE, SIZE, 3), np.clip(colour, 0, 255), dtype=np.uint8))
    seconds = n_frames / FPS if audio_s is None else audio_s
    t = np.arange(round(seconds * SAMPLE_RATE)) / SAMPLE_RATE
    audio = (0.3 * np.sin(2 * np.pi * (200 + 50 * seed) * t)).astype(np.float32)
    write_video(path, frames, fps=FPS, audio=audio, sample_rate=SAMPLE_RATE)


def make_clips(folder: Path, n: int = 6) -> list[str]:
    """``clip0..clip{n-1}.mp4`` in ``folder``; clip1 has 2 lost frames, clip2 is mostly lost."""
    folder.mkdir(parents=True, exist_ok=True)
    ids = []
    for i in range(n):
        lost = {1: (3, 4), 2: tuple(range(2, 11))}.get(i, ())
        write_clip(
            folder / f"clip{i}.mp4",
            n_frames=12 + i,
            seed=i,
            lost=lost,
            audio_s=(12 + i) / FPS - 0.03 if i % 2 else None,
        )
        ids.append(f"clip{i}")
    return ids


def build(videos: str, output: str, jobs: int = 1, config: FakeConfig | None = None, person="auto"):
    """Build ``output`` from the videos folder with the fake tracker (used in a subprocess)."""
    from avhead.corpus.build import build_corpus
    from avhead.corpus.sources import video_sources

    return build_corpus(
        video_sources(videos),
        output,
        tracker=fake_track,
        tracker_config=config or FakeConfig(),
        jobs=jobs,
        person=person,
        description={"kind": "videos", "input": str(Path(videos).resolve())},
    )
