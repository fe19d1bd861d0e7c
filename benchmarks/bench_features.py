#!/usr/bin/env python3
"""Speed of the audio feature extraction (real-time factor), printed as a table and saved as JSON.

    python benchmarks/bench_features.py [--seconds 60] [--repeats 5] [--json OUT]

Real-time factor = seconds of speech processed per second of compute (higher is faster), for
``audio_features`` (resample + MFCC + context) from 44.1 kHz and from 11025 Hz input, at 25 and
30 fps, and for ``load_audio`` + ``audio_features`` of a FLAC file. Best of ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf

from avhead.features import FeatureConfig, audio_features, load_audio

OUT = Path(__file__).resolve().parent / "results" / "bench_features.json"


def best_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="length of the test signal")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, default=OUT, help=f"output JSON (default {OUT})")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    config = FeatureConfig()
    rows = []
    for sr in (44100, 11025):
        y = (0.1 * rng.standard_normal(round(args.seconds * sr))).astype(np.float32)
        for fps in (25, 30):
            t = best_time(
                lambda y=y, sr=sr, fps=fps: audio_features(y, sr=sr, fps=fps), args.repeats
            )
            rows.append(
                {
                    "case": f"audio_features {sr} Hz, {fps} fps",
                    "seconds": t,
                    "realtime_factor": args.seconds / t,
                }
            )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "speech.flac"
        y = (0.1 * rng.standard_normal(round(args.seconds * 44100))).astype(np.float32)
        sf.write(path, y, 44100)

        def load_and_extract():
            x, sr = load_audio(path)
            audio_features(x, sr=sr, fps=25, config=config)

        t = best_time(load_and_extract, args.repeats)
        rows.append(
            {
                "case": "load_audio (FLAC 44.1 kHz) + audio_features, 25 fps",
                "seconds": t,
                "realtime_factor": args.seconds / t,
            }
        )

    width = max(len(r["case"]) for r in rows)
    print(f"{'case':<{width}}  {'seconds':>8}  {'x real time':>11}")
    for r in rows:
        print(f"{r['case']:<{width}}  {r['seconds']:8.4f}  {r['realtime_factor']:11.0f}")
    result = {
        "signal_seconds": args.seconds,
        "repeats": args.repeats,
        "config": config.to_dict(),
        "cases": rows,
        "features_realtime_factor_44k_25fps": rows[0]["realtime_factor"],
        "features_realtime_factor_11k_25fps": rows[2]["realtime_factor"],
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
