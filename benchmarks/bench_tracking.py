"""Speed of the tracker on GRID frames (360x288), on one core.

Measures, over a few GRID s1 clips: decoding alone, tracking alone (frames already decoded:
initialisation + per-frame steps) and ``track_video`` on the file (decode + track), in frames
per second, with OpenCV and the BLAS limited to one thread. Other engineers share the machine:
the load average is recorded, and figures taken under load are pessimistic.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/bench_tracking.py [--clips 10]

Writes benchmarks/results/bench_tracking.json.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avhead._atomic import atomic_write_text  # noqa: E402
from avhead.corpus.grid import list_grid_clips  # noqa: E402
from avhead.tracking import FaceTracker, TrackerConfig, track_video  # noqa: E402
from avhead.video import iter_frames  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clips", type=int, default=10, help="number of clips (spread out)")
    parser.add_argument("--repeat", type=int, default=2, help="best of N runs per clip")
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks" / "results" / "bench_tracking.json"
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    config = TrackerConfig()
    all_clips = list_grid_clips()
    clips = all_clips[:: max(len(all_clips) // args.clips, 1)][: args.clips]
    load_before = os.getloadavg()
    rows = []
    for clip in clips:
        best = {"decode": np.inf, "track": np.inf, "init": np.inf, "track_video": np.inf}
        iterations = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            frames = [f for _, f in iter_frames(clip.video)]
            best["decode"] = min(best["decode"], time.perf_counter() - t0)
            tracker = FaceTracker(config)
            t0 = time.perf_counter()
            tracker.init(frames[0])
            t1 = time.perf_counter()
            states = [tracker.step(f) for f in frames[1:]]
            t2 = time.perf_counter()
            best["init"] = min(best["init"], t1 - t0)
            best["track"] = min(best["track"], t2 - t0)
            iterations = [s.iterations for s in states]
            t0 = time.perf_counter()
            track_video(clip.video, config=config)
            best["track_video"] = min(best["track_video"], time.perf_counter() - t0)
        n = len(frames)
        rows.append(
            {
                "clip": clip.id,
                "frames": n,
                "decode_fps": n / best["decode"],
                "track_fps": n / best["track"],
                "step_fps": (n - 1) / (best["track"] - best["init"]),
                "init_ms": 1000 * best["init"],
                "track_video_fps": n / best["track_video"],
                "clip_seconds": best["track_video"],
                "mean_iterations": float(np.mean(iterations)),
            }
        )
    load_after = os.getloadavg()
    print(
        f"{'clip':>8} {'decode':>8} {'track':>8} {'step':>8} {'init ms':>8} "
        f"{'file':>8} {'iters':>6}   (frames/s, one core)"
    )
    for r in rows:
        print(
            f"{r['clip']:>8} {r['decode_fps']:8.0f} {r['track_fps']:8.0f} {r['step_fps']:8.0f} "
            f"{r['init_ms']:8.1f} {r['track_video_fps']:8.0f} {r['mean_iterations']:6.2f}"
        )
    summary = {
        key: float(np.median([r[key] for r in rows]))
        for key in ("decode_fps", "track_fps", "step_fps", "init_ms", "track_video_fps")
    }
    summary["clip_seconds_mean"] = float(np.mean([r["clip_seconds"] for r in rows]))
    summary["grid_250_clips_minutes_on_2_cores"] = 250 * summary["clip_seconds_mean"] / 2 / 60
    print("median:", {k: round(v, 2) for k, v in summary.items()})
    print(f"load average before {load_before}, after {load_after} (2 cores shared)")
    payload = {
        "benchmark": "tracking speed on GRID s1 frames (360x288), one core",
        "summary": summary,
        "clips": rows,
        "config": config.to_dict(),
        "opencv_threads": 1,
        "load_average_before": load_before,
        "load_average_after": load_after,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "opencv": cv2.__version__, "numpy": np.__version__},
        "note": "best of --repeat runs per clip; the machine is shared, figures under load "
        "are pessimistic",
    }  # fmt: skip
    atomic_write_text(args.output, json.dumps(payload, indent=1) + "\n")
    print("wrote", args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
