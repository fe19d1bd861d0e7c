"""The tracker figures of docs/tracking.md, from one GRID s1 clip.

    AVHEAD_DATA=../shared/data python benchmarks/tracking_figures.py [--clip pbai4n]

Writes docs/images/tracking_overlay.png (whole face, three frames), tracking_mouth.png (mouth
close-ups through the sentence) and tracking_units.png (the four mouth units against time,
with the word alignment and the bilabial closures).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avhead.corpus.grid import list_grid_clips  # noqa: E402
from avhead.tracking import FaceTracker, TrackerConfig, draw_overlay  # noqa: E402
from avhead.video import read_video  # noqa: E402

BILABIAL = ("bin", "place", "blue", "by", "please", "b", "p")


def _label(image, text):
    for colour, width in (((0, 0, 0), 3), ((255, 255, 0), 1)):
        cv2.putText(
            image, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, colour, width, cv2.LINE_AA
        )
    return image


def _save(path: Path, rgb: np.ndarray) -> None:
    """A palette PNG (256 colours): photographs stay well under 300 KB."""
    from PIL import Image

    Image.fromarray(rgb).quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
        path, optimize=True
    )


def _word_at(words, t):
    for w in words:
        if w.start <= t < w.end:
            return w.word
    return "(silence)"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clip", default="pbai4n")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    args = parser.parse_args(argv)
    clip = {c.id: c for c in list_grid_clips()}[args.clip]
    frames, times, fps = read_video(clip.video)
    tracker = FaceTracker(TrackerConfig())
    states = [tracker.init(frames[0])] + [tracker.step(f) for f in frames[1:]]
    units = np.array([s.units for s in states])
    names = states[0].unit_names
    jaw = units[:, names.index("AUV11")]
    args.out.mkdir(parents=True, exist_ok=True)

    # 1. Whole face: neutral first frame, a bilabial closure, the most open frame.
    closure_word = next(w for w in clip.words if w.word in BILABIAL)
    k_closure = int(np.floor(closure_word.start * fps))
    k_open = int(np.argmax(jaw))
    panels = []
    open_word = _word_at(clip.words, times[k_open])
    for k, what in (
        (0, "frame 0 (neutral)"),
        (k_closure, f"'{closure_word.word}' closure"),
        (k_open, f"'{open_word}' most open"),
    ):
        s = states[k]
        image = draw_overlay(frames[k], s, scale=2, text=False)
        c = s.points.mean(axis=0) * 2
        x0, y0 = int(c[0] - 170), int(c[1] - 210)
        crop = np.ascontiguousarray(image[max(y0, 0) : y0 + 400, max(x0, 0) : x0 + 340])
        panels.append(_label(crop, f"{what}, jaw {s.units[names.index('AUV11')]:+.2f}"))
    h = min(p.shape[0] for p in panels)
    w = min(p.shape[1] for p in panels)
    overlay = np.hstack([p[:h, :w] for p in panels])
    _save(args.out / "tracking_overlay.png", overlay)

    # 2. Mouth close-ups every few frames through the words.
    start = int(np.floor(clip.words[0].start * fps)) - 2
    end = int(np.ceil(clip.words[-1].end * fps))
    picks = np.linspace(start, end, 12).round().astype(int)
    tiles = []
    for k in picks:
        s = states[k]
        image = draw_overlay(frames[k], s, scale=3, text=False)
        c = s.points[[7, 8]].mean(axis=0) * 3
        x0, y0 = int(c[0] - 110), int(c[1] - 75)
        tile = np.ascontiguousarray(image[y0 : y0 + 150, x0 : x0 + 220])
        word = _word_at(clip.words, times[k])
        tiles.append(_label(tile, f"{k} {word} j{s.units[names.index('AUV11')]:+.2f}"))
    mouth = np.vstack([np.hstack(tiles[i : i + 4]) for i in range(0, 12, 4)])
    _save(args.out / "tracking_mouth.png", mouth)

    # 3. The units against time.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(names), 1, figsize=(8, 1.5 * len(names) + 0.6), sharex=True)
    for ax, j in zip(np.atleast_1d(axes), range(len(names)), strict=True):
        ax.plot(times, units[:, j], color="C0", lw=1.5)
        ax.axhline(0, color="0.6", lw=0.6)
        ax.set_ylabel(names[j])
        for word in clip.words:
            ax.axvline(word.start, color="0.8", lw=0.6)
            if word.word in BILABIAL:
                ax.axvspan(word.start - 1 / fps, word.start + 2 / fps, color="C3", alpha=0.15)
    top = np.atleast_1d(axes)[0]
    for word in clip.words:
        top.text((word.start + word.end) / 2, 1.02, word.word, transform=top.get_xaxis_transform(),
                 ha="center", va="bottom", fontsize=9)  # fmt: skip
    np.atleast_1d(axes)[-1].set_xlabel("time (s)")
    fig.suptitle(f"GRID s1 {clip.id}: tracked mouth units (red: bilabial closures)", y=0.995)
    fig.tight_layout()
    fig.savefig(args.out / "tracking_units.png", dpi=80)
    for name in ("tracking_overlay.png", "tracking_mouth.png", "tracking_units.png"):
        path = args.out / name
        print(f"wrote {path} ({path.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
