#!/usr/bin/env python3
"""Draw docs/images/features_timing.png: window placement at 25/30 fps and a GRID clip's MFCCs.

AVHEAD_DATA=../shared/data python scripts/make_features_figure.py
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from avhead.corpus.grid import read_alignment
from avhead.data import data_path
from avhead.features import FeatureConfig, load_audio, mfcc_frames, window_starts

OUT = Path(__file__).resolve().parent.parent / "docs" / "images" / "features_timing.png"


def main() -> int:
    config = FeatureConfig()
    sr, length = config.sample_rate, config.window_samples
    fig, axes = plt.subplots(
        3, 1, figsize=(8, 6.2), gridspec_kw={"height_ratios": [1, 1, 2.2]}, constrained_layout=True
    )
    for ax, fps in zip(axes[:2], (25, 30), strict=True):
        n = 6
        starts = window_starts(n, sr=sr, fps=fps, length=length)
        window = config.window_function(length)
        for k in range(n):
            ax.axvspan(k / fps * 1000, (k + 1) / fps * 1000, color=f"C{k % 2}", alpha=0.12, lw=0)
            t = (starts[k] + np.arange(length)) / sr * 1000
            ax.plot(t, window, color=f"C{k % 2}", lw=1.2)
            ax.axvline((k + 0.5) / fps * 1000, color="0.4", lw=0.6, ls=":")
            ax.text((k + 0.5) / fps * 1000, 1.05, f"frame {k}", ha="center", fontsize=7)
        ax.set_xlim(-25, n / fps * 1000 + 25)
        ax.set_ylim(0, 1.2)
        ax.set_yticks([])
        hop = sr / fps
        ax.set_title(
            f"{fps} fps: hop {hop:g} samples, {length}-sample ({config.window_s * 1000:g} ms) "
            "Hamming window centred on each frame interval",
            fontsize=9,
        )
        ax.set_xlabel("time (ms); shaded: video frame intervals [k/fps, (k+1)/fps)", fontsize=8)

    clip = "bbaf2n"
    y, rate = load_audio(data_path(f"grid/s1/video/{clip}.mpg"), sample_rate=sr)
    a = mfcc_frames(y, sr=rate, fps=25, n_frames=75, config=config)
    ax = axes[2]
    image = ax.imshow(
        a.T, aspect="auto", origin="lower", cmap="magma", extent=(0, 75, 0.5, config.n_mfcc + 0.5)
    )
    for word in read_alignment(data_path(f"grid/s1/align/{clip}.align")):
        ax.axvline(word.start * 25, color="w", lw=0.8)
        ax.text(
            (word.start + word.end) / 2 * 25,
            config.n_mfcc + 0.9,
            word.word,
            ha="center",
            fontsize=8,
        )
    ax.set_xlabel("video frame (25 fps)")
    ax.set_ylabel("MFCC c1..c11")
    ax.set_title(
        f"GRID s1/{clip}: one MFCC vector per video frame, word boundaries in white",
        fontsize=9,
        pad=14,
    )
    fig.colorbar(image, ax=ax, pad=0.01)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT} ({OUT.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
