"""Synthetic validation of the tracker: known pose and mouth-unit trajectories.

A GRID s1 first frame gives the face texture; Candide-3 carrying it is moved by random smooth
trajectories (rotations up to ±8/±10/±5 degrees, scale ±5 %, translation ±10/±6 pixels, the four
mouth units; jaw drop 0..0.5) and rendered with Gaussian noise (σ = 3 grey levels) and a
brightness drift (gain 1 -> 0.8, offset 0 -> +15). Reports, per seed and on average, the ACC
(Pearson correlation) of tracked vs true units, the regression slope, and the rotation error.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/validate_tracking_synthetic.py

Writes benchmarks/results/tracking_synthetic.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avhead._atomic import atomic_write_text  # noqa: E402
from avhead.corpus.grid import list_grid_clips  # noqa: E402
from avhead.tracking import TrackerConfig, track_video  # noqa: E402
from avhead.tracking.synthetic import render_sequence, smooth_trajectories  # noqa: E402
from avhead.video import read_video  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--frames", type=int, default=75)
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks" / "results" / "tracking_synthetic.json"
    )
    args = parser.parse_args(argv)
    clips = list_grid_clips()
    config = TrackerConfig()
    rows = []
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        clip = clips[(seed * 37) % len(clips)]
        source = read_video(clip.video, max_frames=1)[0][0]
        n = args.frames
        pose = smooth_trajectories(
            n, rng=rng, amplitudes=[np.radians(8), np.radians(10), np.radians(5), 0.05, 10, 6]
        )
        units = smooth_trajectories(n, rng=rng, amplitudes=[0.3, 0.5, 0.4, 0.3], max_frequency=3)
        units[:, 1] = np.abs(units[:, 1])
        seq = render_sequence(
            source, pose, units, noise=3.0, gain=np.linspace(1, 0.8, n),
            bias=np.linspace(0, 15, n), rng=rng,
        )  # fmt: skip
        result = track_video(seq.frames, config=config)
        row = {"seed": seed, "texture_from": clip.id, "lost": int(result.lost.sum())}
        for j, name in enumerate(seq.unit_names):
            tracked = result.visual([name])[:, 0]
            row[f"acc_{name}"] = float(np.corrcoef(tracked, seq.units[:, j])[0, 1])
            row[f"slope_{name}"] = float(np.polyfit(seq.units[:, j], tracked, 1)[0])
        err = np.degrees(np.abs(result.pose[:, :3] - seq.pose[:, :3]))
        row["rotation_error_deg"] = float(err.mean())
        row["rotation_error_deg_xyz"] = err.mean(axis=0).tolist()
        row["translation_error_px"] = float(np.abs(result.pose[:, 4:] - seq.pose[:, 4:]).mean())
        rows.append(row)
        print(
            f"seed {seed} ({clip.id}): "
            + " ".join(f"{n} {row[f'acc_{n}']:.3f}" for n in seq.unit_names)
            + f"  rotation error {row['rotation_error_deg']:.2f} deg, lost {row['lost']}"
        )
    keys = [k for k in rows[0] if k.startswith(("acc_", "slope_")) or k.endswith("_error_deg")]
    summary = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    summary["min_acc_AUV11"] = float(min(r["acc_AUV11"] for r in rows))
    summary["min_acc_AUV2"] = float(min(r["acc_AUV2"] for r in rows))
    summary["max_rotation_error_deg"] = float(max(r["rotation_error_deg"] for r in rows))
    print("mean:", {k: round(v, 3) for k, v in summary.items()})
    payload = {"summary": summary, "seeds": rows, "frames": args.frames,
               "config": config.to_dict()}  # fmt: skip
    atomic_write_text(args.output, json.dumps(payload, indent=1) + "\n")
    print("wrote", args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
