#!/usr/bin/env python3
"""Speed of retargeting and rendering, printed as a table and saved as JSON.

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/bench_render.py [--repeats 3]

Measured for both reference heads (Lee Perry-Smith, ICT-FaceKit), from a calibration made once
(the automatic calibration is timed separately):

* rig set-up: ``build_rig`` (mouth preparation, projection, interpolation, operator);
* per-frame deformation: one sparse product for the four mouth units (mean over 2000 frames);
* rendering: frames per second of ``HeadRenderer.render(vertices)`` (buffer update + draw +
  read-back) at 320x240 and 640x480 for a jaw-drop sequence, no anti-aliasing (median of
  per-frame times over 60 frames, after 5 warm-up frames);
* params -> mp4: ``write_talking_head`` for 3 s (75 frames at 25 fps, 640x480) with a 3 s
  waveform, with a cached rig: what ``avhead animate --params`` costs besides reading the CSV;
* speech -> mp4: ``avhead animate SPEECH --model M --head lee-perry-smith`` in-process, end to
  end (audio loading, features, HMMI, rig from the cache, rendering, encoding) for GRID s1
  ``pbai4n`` (a 3 s sentence) with ``--model``, or else with a model trained here on the
  synthetic talker (N = 28, M = 5, 15 EM iterations: the model's size is what HMMI's cost
  depends on, not what it was trained on).

Timings are best (set-up) or median (per frame) of ``--repeats`` runs; the machine is shared
(2 cores, several other jobs): the load average is recorded with the results.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from avhead.data import portable_path

ROOT = Path(__file__).resolve().parents[1]

OUT = Path(__file__).resolve().parent / "results" / "bench_render.json"


def _jaw(n: int) -> np.ndarray:
    p = np.zeros((n, 4))
    t = np.arange(n) / 25.0
    p[:, 1] = 0.8 * np.clip(np.sin(2 * np.pi * 2.5 * t), 0, None)
    p[:, 2] = 0.3 * np.clip(np.sin(2 * np.pi * 1.5 * t), 0, None)
    return p


def bench_head(name: str, repeats: int, candide) -> dict:
    from avhead.face.calibration import auto_calibrate
    from avhead.face.head import load_head
    from avhead.face.render import HeadRenderer, face_camera
    from avhead.retarget import build_rig

    head = load_head(name)
    t0 = time.perf_counter()
    cal = auto_calibrate(head, candide=candide)
    t_cal = time.perf_counter() - t0
    setups = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rig = build_rig(head, cal, candide=candide)
        setups.append(time.perf_counter() - t0)
    params = _jaw(2000)
    basis = rig.unit_basis()
    t0 = time.perf_counter()
    for row in params:
        rig.rest + rig.operator @ (basis @ row)
    t_frame = (time.perf_counter() - t0) / len(params)
    fps = {}
    for size in ((320, 240), (640, 480)):
        cam = face_camera(cal, candide, aspect=size[0] / size[1], fill=0.72)
        per_run = []
        with HeadRenderer(rig.head, size=size, camera=cam) as renderer:
            for _ in range(repeats):
                frames = [rig.deform_units(p) for p in _jaw(65)]
                for v in frames[:5]:
                    renderer.render(v)
                times = []
                for v in frames[5:]:
                    t0 = time.perf_counter()
                    renderer.render(v)
                    times.append(time.perf_counter() - t0)
                per_run.append(statistics.median(times))
        fps[f"{size[0]}x{size[1]}"] = 1.0 / min(per_run)
    return {
        "head": name,
        "vertices": int(rig.head.n_vertices),
        "operator_nnz": int(rig.operator.nnz),
        "auto_calibration_s": t_cal,
        "rig_setup_s": min(setups),
        "deformation_ms": 1000 * t_frame,
        "render_fps": fps,
        "rig": rig,
    }


def bench_video(rig, repeats: int) -> float:
    from avhead.face.animation import write_talking_head

    rate = 16000
    audio = 0.1 * np.sin(2 * np.pi * 150 * np.arange(3 * rate) / rate)
    best = np.inf
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            t0 = time.perf_counter()
            write_talking_head(
                Path(tmp) / "talk.mp4",
                _jaw(75),
                rig=rig,
                fps=25,
                size=(640, 480),
                audio=audio,
                sample_rate=rate,
            )
            best = min(best, time.perf_counter() - t0)
    return best


def bench_model(model: Path | None, speech: Path, head: str, repeats: int) -> float:
    from avhead.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        if model is None:
            from avhead.synthetic import make_synthetic_corpus
            from avhead.training import TrainingSettings, train_model

            corpus = make_synthetic_corpus(Path(tmp) / "corpus", n_utterances=24)
            model = Path(tmp) / "synthetic.avhmm"
            train_model(corpus, settings=TrainingSettings(n_iter=15)).save(model)
        argv = ["animate", str(speech), "--model", str(model), "--head", head, "-q", "-o"]
        cli([*argv, str(Path(tmp) / "warm.mp4")])  # fills the rig cache
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            code = cli([*argv, str(Path(tmp) / "talk.mp4")])
            if code:
                raise SystemExit(f"avhead animate failed with exit code {code}")
            best = min(best, time.perf_counter() - t0)
        return best


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, default=OUT, help=f"output JSON (default {OUT})")
    parser.add_argument("--model", type=Path, help="speech-to-visual model for the end-to-end run")
    parser.add_argument("--speech", type=Path, help="a ~3 s sentence (default GRID s1 pbai4n.mpg)")
    args = parser.parse_args(argv)
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from avhead.candide import load_candide

    candide = load_candide()
    load_before = os.getloadavg()
    results = [
        bench_head(name, args.repeats, candide) for name in ("lee-perry-smith", "ict-facekit")
    ]
    video = {r["head"]: bench_video(r.pop("rig"), args.repeats) for r in results}
    from avhead.data import data_path

    speech = args.speech or data_path("grid/s1/video/pbai4n.mpg")
    end_to_end = bench_model(args.model, speech, "lee-perry-smith", args.repeats)
    print(
        f"{'head':16} {'vertices':>8} {'auto cal s':>10} {'rig s':>6} {'deform ms':>9} "
        f"{'fps 320x240':>11} {'fps 640x480':>11} {'3 s mp4 s':>9}"
    )
    for r in results:
        print(
            f"{r['head']:16} {r['vertices']:8d} {r['auto_calibration_s']:10.2f} "
            f"{r['rig_setup_s']:6.2f} {r['deformation_ms']:9.3f} "
            f"{r['render_fps']['320x240']:11.1f} {r['render_fps']['640x480']:11.1f} "
            f"{video[r['head']]:9.2f}"
        )
        r["params_to_mp4_3s_640x480_s"] = video[r["head"]]
    print(f"avhead animate SPEECH --model (3 s sentence, lee-perry-smith): {end_to_end:.2f} s")
    out = {
        "benchmark": "bench_render",
        "repeats": args.repeats,
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpu_count": os.cpu_count(),
        "results": results,
        "animate_with_model_s": end_to_end,
        "animate_with_model": {
            "speech": portable_path(speech, base=ROOT),
            "model": portable_path(args.model, base=ROOT)
            if args.model
            else "synthetic talker, N=28, M=5",
        },
        "targets": {
            "rig_setup_s_ict": 5.0,
            "deformation_ms": 1.0,
            "render_fps_320x240_lps": 25.0,
            "render_fps_640x480_lps": 12.0,
            "audio_to_mp4_3s_s": 10.0,
        },
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
