"""Build a demo stimulus set for the experiment benchmark and the documentation screenshots.

The set has the paper's response grid (27 CV syllables, {b d f k m p s t sh} x {a i u}) and
real talking-face video: each clip is a word of a GRID s1 sentence (the reference data in
``AVHEAD_DATA``), cropped to the face and mixed with white noise at the clip's SNR; audio-only
clips show a grey frame. Without the reference data the clips are synthetic. It is laid out as
docs/formats.md says (manifest.json, manifest.csv, clips/, reference/noise.wav), with its
protocol TOML next to it. It is not an intelligibility test (the words are not the syllables):
it exercises the experiment software with realistic clips.

    python benchmarks/experiment_demo_set.py /tmp/demo-set [--conditions natural audio_only]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.perceptual.experiment_helpers import make_stimulus_set, write_clip  # noqa: E402

PAPER_ROWS = ("b", "d", "f", "k", "m", "p", "s", "t", "sh")
PAPER_COLUMNS = ("a", "i", "u")


class GridClips:
    """Cuts words (with margins) out of GRID s1 videos, face-cropped to a square."""

    def __init__(self, data: Path, *, size: int = 320, margin_s: float = 0.35) -> None:
        self.videos = sorted((data / "grid" / "s1" / "video").glob("*.mpg"))
        self.align = data / "grid" / "s1" / "align"
        self.size, self.margin = size, margin_s
        self._cache: dict[Path, tuple] = {}

    def __bool__(self) -> bool:
        return bool(self.videos)

    def _clip(self, path: Path):
        if path not in self._cache:
            from avhead.video import read_clip

            self._cache = {path: read_clip(path)}
        return self._cache[path]

    def __call__(self, out: Path, n: int, *, role, label, condition, snr_db) -> None:
        import cv2

        from avhead.video import write_video

        path = self.videos[(n // 4) % len(self.videos)]
        words = [
            line.split()
            for line in (self.align / f"{path.stem}.align").read_text().splitlines()
            if line.strip()
        ]
        words = [(int(a) / 25000, int(b) / 25000) for a, b, w in words if w not in ("sil", "sp")]
        start, end = words[n % len(words)]
        clip = self._clip(path)
        first = max(0, int((start - self.margin) * clip.fps))
        last = min(clip.n_frames, int(np.ceil((end + self.margin) * clip.fps)))
        frames = []
        for frame in clip.frames[first:last]:
            face = frame[24:264, 30:270]  # 240 x 240 around the speaker's face
            face = cv2.resize(face, (self.size, self.size), interpolation=cv2.INTER_AREA)
            if condition == "audio_only":
                face = np.full_like(face, 128)
            frames.append(face)
        rate = clip.sample_rate
        a0, a1 = round(first / clip.fps * rate), round(last / clip.fps * rate)
        speech = clip.audio[a0:a1].mean(axis=1)
        rng = np.random.default_rng(n)
        rms = np.sqrt(np.mean(speech**2)) + 1e-9
        noise = rng.standard_normal(speech.size) * rms * 10 ** (-float(snr_db or 40.0) / 20)
        mix = speech + noise
        mix = (mix / max(1.0, np.abs(mix).max() / 0.9)).astype(np.float32)
        write_video(out, frames, fps=clip.fps, audio=mix, sample_rate=rate, preset="veryfast")


def build(
    folder: Path,
    *,
    conditions=("audio_only", "natural", "synthetic_audio", "synthetic_true"),
    snrs=(-10.0,),
    practice: int = 4,
    break_every: int = 54,
) -> tuple[Path, Path]:
    """Write the demo set into ``folder``; returns (stimulus folder, protocol path)."""
    data = Path(os.environ.get("AVHEAD_DATA", "")).expanduser()
    writer = GridClips(data) if data.is_dir() else None
    if writer is not None and not writer:
        writer = None
    kwargs = {}
    if writer is None:
        print("AVHEAD_DATA not set: synthetic clips", file=sys.stderr)

        def synthetic(out, n, **_):
            write_clip(out, seconds=1.2, size=(320, 320), seed=n)

        kwargs["clip_writer"] = synthetic
    else:
        kwargs["clip_writer"] = writer
    return make_stimulus_set(
        Path(folder),
        name="demo",
        rows=PAPER_ROWS,
        columns=PAPER_COLUMNS,
        conditions=conditions,
        snrs=snrs,
        practice=practice,
        break_every=break_every,
        **kwargs,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--conditions", nargs="+", default=["audio_only", "natural"])
    parser.add_argument("--snrs", nargs="+", type=float, default=[-10.0])
    parser.add_argument("--practice", type=int, default=4)
    parser.add_argument("--break-every", type=int, default=54, help="main trials per break")
    args = parser.parse_args()
    folder, protocol = build(
        args.folder, conditions=args.conditions, snrs=args.snrs, practice=args.practice,
        break_every=args.break_every,
    )  # fmt: skip
    print(f"{folder}  (protocol {protocol})")


if __name__ == "__main__":
    main()
