"""Tiny stimulus sets on disk, laid out exactly as docs/formats.md says, for the experiment tests.

Clips are a few frames of H.264 video (a moving mouth-like bar) with AAC sound, written with
:func:`avhead.video.write_video`; the manifest (``manifest.json`` + ``manifest.csv``) is
written by :class:`perceptual.stimulus_set.StimulusSetWriter`, and ``reference/noise.wav`` is the
reference noise.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import soundfile as sf

CONDITIONS = ("audio_only", "natural", "synthetic_audio", "synthetic_true")
ROWS = ("b", "d", "sh")
COLUMNS = ("a", "i")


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
    from avhead.video import write_video

    rng = np.random.default_rng(seed)
    width, height = size
    n_frames = max(2, round(seconds * fps))
    hue = rng.integers(60, 255, size=3).astype(np.uint8)
    frames = []
    for k in range(n_frames):
        img = np.full((height, width, 3), 90, np.uint8)
        opening = int((height // 3) * np.sin(np.pi * k / (n_frames - 1)))
        cy = height // 2
        img[cy - opening - 2 : cy + opening + 2, width // 4 : 3 * width // 4] = hue
        frames.append(img)
    t = np.arange(round(n_frames / fps * sample_rate)) / sample_rate
    wave = 0.1 * np.sin(2 * np.pi * 300 * t) + 0.02 * rng.standard_normal(t.size)
    write_video(
        path, frames, fps=fps, audio=wave.astype(np.float32), sample_rate=sample_rate,
        preset="ultrafast",
    )  # fmt: skip


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def protocol_text(
    *,
    name: str = "tiny",
    rows: Sequence[str] = ROWS,
    columns: Sequence[str] = COLUMNS,
    conditions: Sequence[str] = CONDITIONS,
    snrs: Sequence[float] = (-10.0, -20.0),
    practice: int = 2,
    feedback: bool = True,
    break_every: int = 10,
    randomisation: str = "full",
    seed: int = 5,
    adaptive: dict | None = None,
) -> str:
    """A valid protocol TOML (docs/protocols.md) for a tiny stimulus set.

    ``adaptive``: the keys of an ``[adaptive]`` table (``procedure = "adaptive"``; no
    ``snrs_db`` or ``randomisation`` then).
    """

    def toml_list(items):
        return "[" + ", ".join(json.dumps(x) for x in items) + "]"

    display = '[response.display]\nsh = "ʃ"\n' if "sh" in rows else ""
    if adaptive is None:
        design = (
            f'snrs_db = {toml_list([float(x) for x in snrs])}\nrandomisation = "{randomisation}"'
        )
        adaptive_table = ""
    else:
        design = 'procedure = "adaptive"'
        adaptive_table = "[adaptive]\n" + "".join(
            f"{k} = {json.dumps(v)}\n" for k, v in adaptive.items()
        )

    return f"""version = 1
name = "{name}"
seed = {seed}
conditions = {toml_list(conditions)}
{design}
instructions = "You will see and hear a syllable in noise. Click the syllable you perceived."

[response]
rows = {toml_list(rows)}
columns = {toml_list(columns)}

{display}
[practice]
trials = {practice}
feedback = {str(feedback).lower()}
condition = "natural"
snr_db = -5.0

[breaks]
every = {break_every}

[[participant_fields]]
name = "age"
label = "Age (years)"
kind = "int"

[[participant_fields]]
name = "hearing"
label = "Normal hearing?"
kind = "choice"
choices = ["yes", "no"]
required = false

{adaptive_table}
[tokens]
source = "folder"
path = "tokens"

[model]
path = "model.avhmm"

[head]
name = "lee-perry-smith"
"""


def make_stimulus_set(
    folder: Path,
    *,
    clip_seconds: float = 0.32,
    clip_size: tuple[int, int] = (64, 48),
    clip_writer=None,
    **protocol_options,
) -> tuple[Path, Path]:
    """Write ``folder`` (a stimulus set) and ``folder.parent/<name>.toml`` (its protocol).

    One clip per label x condition x SNR, plus the protocol's practice clips. ``clip_writer``,
    if given, writes each clip: ``clip_writer(path, n, role=, label=, condition=, snr_db=)``
    (default: :func:`write_clip`). Returns (stimulus folder, protocol path).
    """
    from avhead.video import probe
    from perceptual.protocol import load_protocol
    from perceptual.stimulus_set import StimulusSetWriter

    folder = Path(folder)
    text = protocol_text(**protocol_options)
    protocol_path = folder.parent / f"{protocol_options.get('name', 'tiny')}.toml"
    protocol_path.parent.mkdir(parents=True, exist_ok=True)
    protocol_path.write_bytes(text.encode("utf-8"))
    protocol = load_protocol(protocol_path)
    (folder / "clips").mkdir(parents=True, exist_ok=True)
    (folder / "reference").mkdir(exist_ok=True)
    labels = list(protocol.response.labels)
    specs = [
        ("main", lab, cond, snr)
        for lab in labels
        for cond in protocol.conditions
        for snr in protocol.snrs_db
    ]
    specs += [
        ("practice", labels[i % len(labels)], protocol.practice_condition, protocol.practice_snr_db)
        for i in range(protocol.practice_trials)
    ]
    entries = []
    fps = 25
    for n, (role, label, cond, snr) in enumerate(specs):
        # Adaptive sets: one token per label, rendered at every SNR of the grid.
        token = f"tok{label}" if protocol.is_adaptive and role == "main" else f"tok{label}:{n}"
        clip_id = hashlib.sha256(f"{role}|{token}|{cond}|{snr}".encode()).hexdigest()[:16]
        rel = f"clips/{clip_id}.mp4"
        if clip_writer is None:
            write_clip(folder / rel, seconds=clip_seconds, seed=n, size=clip_size, fps=fps)
        else:
            clip_writer(folder / rel, n, role=role, label=label, condition=cond, snr_db=snr)
        info = probe(folder / rel)
        entries.append(
            {
                "id": clip_id,
                "file": rel,
                "sha256": _sha256(folder / rel),
                "size_bytes": (folder / rel).stat().st_size,
                "duration_s": round(info.duration, 4),
                "n_frames": info.n_frames,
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
    StimulusSetWriter(
        folder,
        {
            "protocol": {"name": protocol.name, "sha256": protocol.sha256, "text": text},
            "model_sha256": "0" * 64,
            "head": "test-head",
            "seeds": {"noise": 1},
            "created": "2026-01-01T00:00:00+00:00",
            "avhead_version": "0.1.0",
            "plan": {
                "n_main": sum(e["role"] == "main" for e in entries),
                "n_practice": sum(e["role"] == "practice" for e in entries),
            },
            "reference_noise": {
                "file": "reference/noise.wav",
                "sha256": _sha256(folder / "reference" / "noise.wav"),
                "level_dbfs": -26.0,
            },
        },
    ).write(entries)
    return folder, protocol_path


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
