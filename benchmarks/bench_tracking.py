"""Speed of the tracker on GRID frames (360x288) and on HD video (1080p, 4K H.264), one core.

Measures, over a few GRID s1 clips: decoding alone, tracking alone (frames already decoded:
initialisation + per-frame steps) and ``track_video`` on the file (decode + track), in frames
per second, with OpenCV and the BLAS limited to one thread. Other engineers share the machine:
the load average is recorded, and figures taken under load are pessimistic.

HD: GRID clips upscaled to 1920x1080 and 3840x2160 and padded to 16:9
(``benchmarks/hd_material.py``, H.264 crf 18, made once into ``--hd-material``, outside the
repository), tracked by ``track_video`` on the file (decode included) at the working resolution
(the default ``TrackerConfig``) against today's way, tracking at the file's resolution
(``working_scale=None``), in the same run; the process is pinned to one core
(``os.sched_setaffinity``), so FFmpeg's decoder also has one thread.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/bench_tracking.py [--clips 10] \
        [--hd-clips 2] [--hd-material /tmp/avhead-hd]

Writes benchmarks/results/bench_tracking.json.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avhead._atomic import atomic_write_text  # noqa: E402
from avhead.corpus.grid import list_grid_clips  # noqa: E402
from avhead.tracking import FaceTracker, TrackerConfig, track_video  # noqa: E402
from avhead.video import decode_frames, frame_array, iter_frames  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from hd_material import make_hd_clip  # noqa: E402

HD_SIZES = {"1080p": 1080, "4K": 2160}


def bench_hd(clips, material: Path, n_clips: int, repeat: int, config: TrackerConfig) -> dict:
    """Frames per second of track_video on HD files: working resolution vs the file's."""
    today = dataclasses.replace(config, working_scale=None)
    out = {}
    for name, height in HD_SIZES.items():
        folder = material / f"{height}p"
        folder.mkdir(parents=True, exist_ok=True)
        rows = []
        for clip in clips[:n_clips]:
            path = folder / f"{clip.id}.mp4"
            if not path.is_file():
                make_hd_clip(clip.video, path, height=height)
            best = {"new": np.inf, "today": np.inf, "decode": np.inf}
            cpu = {"new": np.inf, "today": np.inf}
            result = None
            for _ in range(repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                result = track_video(path, config=config)
                best["new"] = min(best["new"], time.perf_counter() - t0)
                cpu["new"] = min(cpu["new"], time.process_time() - c0)
                size = (
                    round(result.working_factor * 1920 * height / 1080),
                    round(result.working_factor * height),
                )
                t0 = time.perf_counter()
                n_dec = 0
                for _t, frame in decode_frames(
                    path, skip_loop_filter=config.skip_loop_filter and result.working_factor <= 0.5
                ):
                    frame_array(frame, size=size, format="gray")
                    n_dec += 1
                best["decode"] = min(best["decode"], time.perf_counter() - t0)
            t0, c0 = time.perf_counter(), time.process_time()
            old = track_video(path, config=today)  # today's way, once (slow at 4K)
            best["today"] = time.perf_counter() - t0
            cpu["today"] = time.process_time() - c0
            n = result.n_frames
            rows.append(
                {
                    "clip": clip.id,
                    "frames": n,
                    "size": f"{round(height * 16 / 9 / 2) * 2}x{height}",
                    "working_factor": round(result.working_factor, 4),
                    "track_video_fps": n / best["new"],
                    "decode_reduce_fps": n_dec / best["decode"],
                    "today_fps": old.n_frames / best["today"],
                    "speedup": best["today"] / best["new"],
                    "track_video_fps_cpu": n / cpu["new"],
                    "today_fps_cpu": old.n_frames / cpu["today"],
                    "speedup_cpu": cpu["today"] / cpu["new"],
                    "file": str(path.name),
                }
            )
        out[name] = {
            "clips": rows,
            "track_video_fps": float(np.median([r["track_video_fps"] for r in rows])),
            "today_fps": float(np.median([r["today_fps"] for r in rows])),
            "decode_reduce_fps": float(np.median([r["decode_reduce_fps"] for r in rows])),
            "track_video_fps_cpu": float(np.median([r["track_video_fps_cpu"] for r in rows])),
            "today_fps_cpu": float(np.median([r["today_fps_cpu"] for r in rows])),
        }
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clips", type=int, default=10, help="number of clips (spread out)")
    parser.add_argument("--repeat", type=int, default=2, help="best of N runs per clip")
    parser.add_argument("--hd-clips", type=int, default=2, help="HD clips per size (0: none)")
    parser.add_argument(
        "--hd-material",
        type=Path,
        default=Path(tempfile.gettempdir()) / "avhead-hd-material",
        help="folder for the HD test clips (made once; never inside the repository)",
    )
    parser.add_argument("--core", type=int, default=None, help="pin to this core (default: one)")
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks" / "results" / "bench_tracking.json"
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    allowed = sorted(os.sched_getaffinity(0))
    core = args.core if args.core is not None else allowed[-1]
    os.sched_setaffinity(0, {core})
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
            t0, c0 = time.perf_counter(), time.process_time()
            track_video(clip.video, config=config)
            best["track_video"] = min(best["track_video"], time.perf_counter() - t0)
            best["track_video_cpu"] = min(
                best.get("track_video_cpu", np.inf), time.process_time() - c0
            )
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
                "track_video_fps_cpu": n / best["track_video_cpu"],
                "clip_seconds": best["track_video"],
                "mean_iterations": float(np.mean(iterations)),
            }
        )
    hd = (
        bench_hd(clips, args.hd_material, args.hd_clips, args.repeat, config)
        if args.hd_clips
        else {}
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
        for key in (
            "decode_fps",
            "track_fps",
            "step_fps",
            "init_ms",
            "track_video_fps",
            "track_video_fps_cpu",
        )
    }
    summary["clip_seconds_mean"] = float(np.mean([r["clip_seconds"] for r in rows]))
    summary["grid_250_clips_minutes_on_2_cores"] = 250 * summary["clip_seconds_mean"] / 2 / 60
    print("median:", {k: round(v, 2) for k, v in summary.items()})
    if hd:
        print(
            f"\n{'HD clip':>14} {'factor':>7} {'decode':>8} {'file':>8} {'today':>8} {'speedup':>8}"
            f" {'file/cpu':>9} {'today/cpu':>9}   (track_video frames/s incl. decode, one core;"
            " /cpu: per second of the process's CPU time)"
        )
        for name, block in hd.items():
            for r in block["clips"]:
                print(
                    f"{name + ' ' + r['clip']:>14} {r['working_factor']:7.3f} "
                    f"{r['decode_reduce_fps']:8.1f} {r['track_video_fps']:8.1f} "
                    f"{r['today_fps']:8.1f} {r['speedup']:8.1f} {r['track_video_fps_cpu']:9.1f} "
                    f"{r['today_fps_cpu']:9.1f}"
                )
    print(f"load average before {load_before}, after {load_after} (2 cores shared)")
    payload = {
        "benchmark": "tracking speed on GRID s1 frames (360x288) and HD H.264, one core",
        "summary": summary,
        "hd": hd,
        "hd_material": "GRID s1 upscaled (bicubic), edge-padded to 16:9, libx264 crf 18 "
        "(benchmarks/hd_material.py)",
        "pinned_core": core,
        "clips": rows,
        "config": config.to_dict(),
        "opencv_threads": 1,
        "load_average_before": load_before,
        "load_average_after": load_after,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "opencv": cv2.__version__, "numpy": np.__version__},
        "note": "best of --repeat runs per clip; the machine is shared, figures under load "
        "are pessimistic; *_cpu figures are per second of the process's own CPU time (it is "
        "pinned to one core), which time-slicing with other processes does not inflate",
    }  # fmt: skip
    atomic_write_text(args.output, json.dumps(payload, indent=1) + "\n")
    print("wrote", args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
