"""Tiny synthetic recordings for the token and stimulus tests (video with sound)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from avhead.video import write_video

RATE = 16000
FPS = 25.0


def syllable_audio(n_frames: int, *, f0: float, rng: np.random.Generator) -> np.ndarray:
    """A harmonic 'vowel' with a smooth envelope, preceded by a short noise burst."""
    n = round(n_frames / FPS * RATE)
    t = np.arange(n) / RATE
    body = sum(np.sin(2 * np.pi * f0 * k * t) / k for k in range(1, 12))
    env = np.sin(np.pi * np.clip((t - 0.1) / (t[-1] - 0.15), 0, 1)) ** 2
    x = 0.15 * body * env
    x[: n // 10] += 0.05 * rng.standard_normal(n // 10)
    return x.astype(np.float32)


def write_recording(
    path: Path, *, n_frames: int = 15, size: int = 64, f0: float = 130.0, seed: int = 0
) -> Path:
    """An mp4 whose frames carry a moving bright bar (so frames differ) and a syllable."""
    rng = np.random.default_rng(seed)
    frames = np.zeros((n_frames, size, size, 3), np.uint8)
    frames[:] = (40, 60, 80)
    for k in range(n_frames):
        y = 8 + (k * 3) % (size - 16)
        frames[k, y : y + 6, 8:-8] = (230, 200, 170)
    write_video(
        path, frames, fps=FPS, audio=syllable_audio(n_frames, f0=f0, rng=rng), sample_rate=RATE
    )
    return path


def recordings_folder(folder: Path, labels=("ba", "da"), per_label: int = 2) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    seed = 0
    for label in labels:
        for k in range(per_label):
            write_recording(
                folder / f"{label}_{k + 1:02d}.mp4",
                f0=110 + 15 * seed,
                seed=seed,
                n_frames=12 + seed % 3,
            )
            seed += 1
    return folder


def tiny_protocol(*, snrs_db=(-5.0, -15.0), noise_type: str | None = None) -> str:
    """The protocol of the tiny folder-token project: labels ba/da, audio-only and natural,
    one practice trial, 48x48 clips at 16 kHz, two tokens per label from ``rec/``."""
    snrs = ", ".join(f"{float(s)!r}" for s in snrs_db)
    noise_line = f'type = "{noise_type}"\n' if noise_type else ""
    return f"""
name = "tiny"
seed = 3
conditions = ["audio_only", "natural"]
snrs_db = [{snrs}]
[response]
labels = ["ba", "da"]
[practice]
trials = 1
[noise]
lead_s = 0.12
lag_s = 0.12
ramp_s = 0.04
{noise_line}[output]
width = 48
height = 48
sample_rate = 16000
[tokens]
source = "folder"
path = "rec"
max_per_label = 2
"""


def write_tiny_project(root: Path, protocol: str) -> Path:
    """``root`` with ``rec/`` (three recordings per label) and ``tiny.toml`` (``protocol``)."""
    recordings_folder(root / "rec", per_label=3)
    (root / "tiny.toml").write_text(protocol, encoding="utf-8")
    return root
