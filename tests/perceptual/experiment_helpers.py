"""Tiny stimulus sets on disk, laid out exactly as docs/formats.md says, for the experiment tests.

Clips are a few frames of H.264 video (a moving mouth-like bar, its label's colour) with AAC
sound, written with PyAV; the manifest is the documented ``manifest.json`` (+ ``manifest.csv``),
and ``reference/noise.wav`` the reference noise.
"""

from __future__ import annotations

import csv
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import av
import numpy as np
import soundfile as sf

CONDITIONS = ("audio_only", "natural", "synthetic_audio", "synthetic_true")
ROWS = ("b", "d", "sh")
COLUMNS = ("a", "i")
DISPLAY = {"sh": "ʃ"}


def labels_of(rows: Sequence[str] = ROWS, columns: Sequence[str] = COLUMNS) -> list[str]:
    return [r + c for r in rows for c in columns]


def write_clip(
    path: Path,
    *,
    seconds: float = 0.32,
    fps: int = 25,
    size: tuple[int, int] = (64, 48),
    seed: int = 0,
    sample_rate: int = 16000,
) -> None:
    """An mp4 (H.264 + AAC) of ``seconds``: a bright bar opening and closing on grey."""
    rng = np.random.default_rng(seed)
    width, height = size
    n_frames = max(2, round(seconds * fps))
    with av.open(str(path), "w") as container:
        video = container.add_stream("libx264", rate=fps)
        video.width, video.height, video.pix_fmt = width, height, "yuv420p"
        video.options = {"preset": "ultrafast", "tune": "zerolatency"}
        audio = container.add_stream("aac", rate=sample_rate)
        audio.layout = "mono"
        hue = rng.integers(60, 255, size=3)
        for k in range(n_frames):
            img = np.full((height, width, 3), 90, np.uint8)
            opening = int((height // 3) * np.sin(np.pi * k / (n_frames - 1)))
            cy = height // 2
            img[cy - opening - 2 : cy + opening + 2, width // 4 : 3 * width // 4] = hue
            frame = av.VideoFrame.from_ndarray(img, format="rgb24")
            frame.pts = k
            for packet in video.encode(frame):
                container.mux(packet)
        for packet in video.encode():
            container.mux(packet)
        t = np.arange(int(seconds * sample_rate)) / sample_rate
        wave = 0.1 * np.sin(2 * np.pi * 300 * t) + 0.02 * rng.standard_normal(t.size)
        wave = wave.astype(np.float32)
        for start in range(0, wave.size, 1024):
            chunk = wave[None, start : start + 1024]
            frame = av.AudioFrame.from_ndarray(chunk, format="flt", layout="mono")
            frame.sample_rate = sample_rate
            frame.pts = start
            for packet in audio.encode(frame):
                container.mux(packet)
        for packet in audio.encode():
            container.mux(packet)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def make_stimulus_set(
    folder: Path,
    *,
    rows: Sequence[str] = ROWS,
    columns: Sequence[str] = COLUMNS,
    conditions: Sequence[str] = CONDITIONS,
    snrs: Sequence[float] = (-10.0, -20.0),
    n_practice: int = 2,
    clip_seconds: float = 0.32,
    protocol_text: str = "",
    protocol_name: str = "tiny",
    protocol_sha256: str = "",
) -> Path:
    """Write a stimulus set: one clip per label x condition x SNR, plus practice clips."""
    folder = Path(folder)
    (folder / "clips").mkdir(parents=True, exist_ok=True)
    (folder / "reference").mkdir(exist_ok=True)
    entries = []
    labels = labels_of(rows, columns)
    specs = [("main", lab, cond, snr) for lab in labels for cond in conditions for snr in snrs]
    specs += [("practice", labels[i % len(labels)], "natural", -5.0) for i in range(n_practice)]
    for n, (role, label, cond, snr) in enumerate(specs):
        token = f"tok{label}:{n}"
        clip_id = hashlib.sha256(f"{role}|{token}|{cond}|{snr}".encode()).hexdigest()[:16]
        rel = f"clips/{clip_id}.mp4"
        write_clip(folder / rel, seconds=clip_seconds, seed=n)
        entries.append(
            {
                "id": clip_id,
                "file": rel,
                "sha256": _sha256(folder / rel),
                "duration_s": clip_seconds,
                "role": role,
                "condition": cond,
                "snr_db": snr,
                "label": label,
                "token": token,
                "measured_snr_db": snr,
                "whole_clip_snr_db": snr - 2.0,
                "speech_level_dbfs": -26.0,
                "noise_level_dbfs": -26.0 - snr,
                "gain_db": 0.0,
                "noise_seed": n,
            }
        )
    noise = np.random.default_rng(7).standard_normal(16000).astype(np.float32) * 0.05
    sf.write(folder / "reference" / "noise.wav", noise, 16000)
    manifest = {
        "format": "avhead-stimuli",
        "version": 1,
        "protocol": {"name": protocol_name, "sha256": protocol_sha256, "text": protocol_text},
        "model_sha256": "0" * 64,
        "head": "test-head",
        "seeds": {"noise": 1},
        "created": "2026-01-01T00:00:00+00:00",
        "avhead_version": "0.1.0",
        "reference_noise": {
            "file": "reference/noise.wav",
            "sha256": _sha256(folder / "reference" / "noise.wav"),
            "level_dbfs": -26.0,
        },
        "clips": entries,
    }
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1), encoding="utf-8")
    with open(folder / "manifest.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(entries[0]))
        writer.writeheader()
        writer.writerows(entries)
    return folder


def clip_specs(
    *,
    rows: Sequence[str] = ROWS,
    columns: Sequence[str] = COLUMNS,
    conditions: Sequence[str] = CONDITIONS,
    snrs: Sequence[float] = (-10.0, -20.0),
    n_practice: int = 2,
):
    """The ClipSpecs of a stimulus set like :func:`make_stimulus_set`'s, without any file."""
    from perceptual.trials import ClipSpec

    labels = labels_of(rows, columns)
    specs = [
        ClipSpec(f"m{n:03d}", f"clips/m{n:03d}.mp4", "main", cond, snr, lab, f"tok{lab}")
        for n, (lab, cond, snr) in enumerate(
            (lab, cond, snr) for lab in labels for cond in conditions for snr in snrs
        )
    ]
    specs += [
        ClipSpec(f"p{n:03d}", f"clips/p{n:03d}.mp4", "practice", "natural", -5.0,
                 labels[n % len(labels)], f"tok{labels[n % len(labels)]}")
        for n in range(n_practice)
    ]  # fmt: skip
    return specs
