"""Accuracy of HD tracking: GRID clips upscaled to 1080p (or 4K) and padded to 16:9.

Every k-th GRID s1 clip is scaled up (bicubic) and padded to 16:9 with its edge pixels
(``benchmarks/hd_material.py``), encoded as H.264 into a folder outside the repository, and
tracked with the default configuration: at the working resolution (the face reduced to
``TrackerConfig.working_scale`` pixels per unit while decoding, the pose reported in the HD
pixels). The units must agree with tracking the original clip: per unit, the Pearson correlation
over all frames (and the worst clip's), the mean absolute difference; the pose is compared after
mapping the original's into the HD frame; and the bilabial-closure check of
``validate_tracking_grid.py`` is run on both.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/validate_tracking_hd.py \
        --every 10 --material /tmp/hd1080 [--height 2160]

Writes benchmarks/results/tracking_hd_<height>.json (unless --no-write).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from hd_material import make_hd_clip  # noqa: E402
from validate_tracking_grid import closure_checks  # noqa: E402

from avhead._atomic import atomic_write_text  # noqa: E402
from avhead.corpus.grid import list_grid_clips  # noqa: E402
from avhead.tracking import TrackerConfig, track_video  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--height", type=int, default=1080)
    parser.add_argument("--every", type=int, default=10, help="every k-th GRID s1 clip")
    parser.add_argument("--limit", type=int, default=None)
    parser.add_argument("--material", type=Path, required=True, help="folder for the HD clips")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    config = TrackerConfig()
    clips = list_grid_clips()[:: args.every][: args.limit]
    args.material.mkdir(parents=True, exist_ok=True)
    orig_units, hd_units, per_clip, checks_orig, checks_hd = [], [], [], [], []
    pose_err = []
    seconds = {"orig": 0.0, "hd": 0.0}
    frames = 0
    for i, clip in enumerate(clips):
        hd_path = args.material / f"{clip.id}.mp4"
        if not hd_path.is_file():
            make_hd_clip(clip.video, hd_path, height=args.height)
        t0 = time.perf_counter()
        a = track_video(clip.video, config=config)
        t1 = time.perf_counter()
        b = track_video(hd_path, config=config)
        t2 = time.perf_counter()
        seconds["orig"] += t1 - t0
        seconds["hd"] += t2 - t1
        frames += a.n_frames
        n = min(a.n_frames, b.n_frames)
        orig_units.append(a.units[:n])
        hd_units.append(b.units[:n])
        # the original's pose in HD pixels: scaled by height / 288, shifted by the padding
        k = args.height / 288
        pad = (round(args.height * 16 / 9 / 2) * 2 - round(360 * k / 2) * 2) // 2
        mapped = np.column_stack(
            [
                (a.pose[:n, 4] + 0.5) * k - 0.5 + pad,
                (a.pose[:n, 5] + 0.5) * k - 0.5,
                a.pose[:n, 3] * k,
            ]
        )
        pose_err.append(np.abs(mapped - b.pose[:n][:, [4, 5, 3]]) / [1, 1, 1])
        ca = closure_checks(a, clip.words, a.fps)
        cb = closure_checks(b, clip.words, b.fps)
        checks_orig += ca
        checks_hd += cb
        per_clip.append(
            {
                "id": clip.id,
                "frames": n,
                "working_factor": round(b.working_factor, 4),
                "lost_orig": int(a.lost.sum()),
                "lost_hd": int(b.lost.sum()),
                "r": [
                    round(float(np.corrcoef(a.units[:n, j], b.units[:n, j])[0, 1]), 4)
                    for j in range(len(a.unit_names))
                ],
                "mad": np.abs(a.units[:n] - b.units[:n]).mean(axis=0).round(4).tolist(),
            }
        )
        print(f"[{i + 1}/{len(clips)}] {clip.id} r={per_clip[-1]['r']}", flush=True)
    ua, ub = np.vstack(orig_units), np.vstack(hd_units)
    names = list(config.units)
    pe = np.vstack(pose_err)
    summary = {
        "height": args.height,
        "clips": len(clips),
        "frames": frames,
        "unit_names": names,
        "correlation": {
            n: round(float(np.corrcoef(ua[:, j], ub[:, j])[0, 1]), 4) for j, n in enumerate(names)
        },
        "worst_clip_correlation": {
            n: min(c["r"][j] for c in per_clip) for j, n in enumerate(names)
        },
        "mean_abs_difference": {
            n: round(float(np.abs(ua[:, j] - ub[:, j]).mean()), 4) for j, n in enumerate(names)
        },
        "unit_std_orig": {n: round(float(ua[:, j].std()), 4) for j, n in enumerate(names)},
        "pose_mean_abs_difference_hd_px": {
            "tx": round(float(pe[:, 0].mean()), 2),
            "ty": round(float(pe[:, 1].mean()), 2),
            "scale": round(float(pe[:, 2].mean()), 2),
        },
        "closures": len(checks_hd),
        "closure_smaller_than_vowel_orig": float(np.mean([c["ok"] for c in checks_orig])),
        "closure_smaller_than_vowel_hd": float(np.mean([c["ok"] for c in checks_hd])),
        "lost_frames_orig": sum(c["lost_orig"] for c in per_clip),
        "lost_frames_hd": sum(c["lost_hd"] for c in per_clip),
        "frames_per_second_orig": round(frames / seconds["orig"], 1),
        "frames_per_second_hd": round(frames / seconds["hd"], 1),
        "load_average": os.getloadavg(),
        "cpus": os.cpu_count(),
    }
    for key, value in summary.items():
        print(f"{key:>34}: {value}")
    if not args.no_write:
        out = args.output or ROOT / "benchmarks" / "results" / f"tracking_hd_{args.height}.json"
        payload = {
            "benchmark": f"GRID s1 clips upscaled to {args.height}p, padded to 16:9, H.264: "
            "units tracked at the working resolution vs tracked on the original clips",
            "summary": summary,
            "config": config.to_dict(),
            "material": "benchmarks/hd_material.py (bicubic, edge padding, libx264 crf 18)",
            "clips": per_clip,
        }
        atomic_write_text(out, json.dumps(payload, indent=1) + "\n")
        print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
