"""Does the model observer notice broken syntheses? (docs/observer.md, "Sensitivity").

Builds the stimulus set of a protocol with a model, and the same set four more times with a
deliberately broken synthesis (``avhead stimuli build --degrade``: lips that never close,
parameters 200 ms late, frozen at rest, time-reversed), scores every set with ``avhead
observe`` (one shared cache: the natural and audio-only clips are the same bytes in every set
and are tracked once), and tabulates, for each synthesis, the visual-only accuracy of both
synthetic conditions and C_S / C_V, with the paired bootstrap interval (over tokens) of the
drop from the real synthesis. Also: natural against synthetic-from-audio visual-only accuracy,
audio-only visual accuracy against chance, and the audio recogniser's accuracy against SNR.

    AVHEAD_DATA=... python benchmarks/observer_sensitivity.py --model MODEL \\
        [--protocol protocols/grid-letters.toml] [--real STIMULI] --work DIR

Writes ``benchmarks/results/observer_sensitivity.json`` and prints the tables (markdown).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
VARIANTS = ("real", "lips-open", "delay", "frozen", "reversed")
SYNTHETIC = ("synthetic_audio", "synthetic_true")


def _avhead(*args: str) -> None:
    cmd = [sys.executable, "-m", "avhead", "-q", *args]
    print("$", " ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True)


def _per_token(post: pd.DataFrame, condition: str, column: str) -> pd.Series:
    sub = post[post["condition"] == condition]
    return sub.groupby("token")[column].mean()


def _paired(real: pd.Series, other: pd.Series, *, rng, n=4000) -> tuple[float, float, float]:
    """Mean drop real - other over tokens, with a 95 % percentile bootstrap interval."""
    tokens = sorted(set(real.index) & set(other.index))
    d = real.loc[tokens].to_numpy(float) - other.loc[tokens].to_numpy(float)
    boot = d[rng.integers(0, d.size, size=(n, d.size))].mean(axis=1)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    return float(d.mean()), float(lo), float(hi)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", required=True)
    parser.add_argument("--protocol", default=str(REPO / "protocols" / "grid-letters.toml"))
    parser.add_argument("--real", help="an already built set of the protocol with the model")
    parser.add_argument("--work", required=True)
    parser.add_argument(
        "--output", default=str(REPO / "benchmarks/results/observer_sensitivity.json")
    )
    args = parser.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    cache = work / "observer-cache"
    started = time.perf_counter()
    posts, summaries = {}, {}
    for variant in VARIANTS:
        stimuli = Path(args.real) if variant == "real" and args.real else work / f"sets/{variant}"
        if not (stimuli / "manifest.json").is_file():
            extra = [] if variant == "real" else ["--degrade", variant]
            _avhead(
                "stimuli", "build", args.protocol, "--model", args.model, "-o", str(stimuli), *extra
            )
        out = work / f"observe/{variant}"
        if not (out / "summary.json").is_file():
            _avhead("observe", str(stimuli), "-o", str(out), "--cache", str(cache), "--no-report")
        posts[variant] = pd.read_csv(out / "posteriors.csv")
        summaries[variant] = json.loads((out / "summary.json").read_text())
    rng = np.random.default_rng(0)
    rows = []
    real = posts["real"]
    real["correct"] = real["decision"] == real["label"]
    for variant in VARIANTS:
        post = posts[variant]
        post["correct"] = post["decision"] == post["label"]
        for cond in SYNTHETIC:
            row = {"synthesis": variant, "condition": cond}
            vis = _per_token(post, cond, "visual_credit")
            row["visual_accuracy"] = float(vis.mean())
            acc = _per_token(post, cond, "correct")
            row["av_accuracy"] = float(acc.mean())
            if variant != "real":
                row["visual_drop"] = _paired(_per_token(real, cond, "visual_credit"), vis, rng=rng)
                row["av_drop"] = _paired(_per_token(real, cond, "correct"), acc, rng=rng)
            rows.append(row)
    t1 = {v: summaries[v]["table1"] for v in VARIANTS}
    nat = _per_token(real, "natural", "visual_credit")
    syn = _per_token(real, "synthetic_audio", "visual_credit")
    aud = _per_token(real, "audio_only", "visual_credit")
    checks = {
        "natural_minus_synthetic_audio_visual": _paired(nat, syn, rng=rng),
        "audio_only_visual_accuracy": float(aud.mean()),
        "chance": 1.0 / len(summaries["real"]["recognisers"]["training_tokens_per_label"]),
        "audio_cv_by_snr": {
            k: v for k, v in summaries["real"]["recognisers"]["audio"].items() if k != "chosen"
        },
        "audio_on_clips": summaries["real"]["audio"],
        "recognisers": summaries["real"]["recognisers"],
    }
    result = {
        "benchmark": "observer_sensitivity",
        "protocol": os.path.relpath(args.protocol, REPO),
        "model": os.path.basename(args.model),
        "rows": rows,
        "table1": t1,
        "checks": checks,
        "seconds": round(time.perf_counter() - started, 1),
        "load_average": os.getloadavg(),
        "cpu_count": os.cpu_count(),
    }
    Path(args.output).write_text(json.dumps(result, indent=1, default=str) + "\n")

    def iv(t):
        return f"{t[0]:+.3f} [{t[1]:+.2f}, {t[2]:+.2f}]"

    print(
        "\n| synthesis | condition | visual-only accuracy | drop (paired 95 % CI) "
        "| AV accuracy (all SNRs) | drop (paired 95 % CI) |"
    )
    print("|:--|:--|--:|--:|--:|--:|")
    for r in rows:
        vd = iv(r["visual_drop"]) if "visual_drop" in r else "–"
        ad = iv(r["av_drop"]) if "av_drop" in r else "–"
        print(
            f"| {r['synthesis']} | {r['condition']} | {r['visual_accuracy']:.3f} | {vd} "
            f"| {r['av_accuracy']:.3f} | {ad} |"
        )
    print("\n| synthesis | SNR | C_S | C_V | C_S (true) | C_V (true) |")
    print("|:--|--:|--:|--:|--:|--:|")
    for v in VARIANTS:
        for r in t1[v]:
            cells = [
                f"{r[k]:.3f} [{r[k + '_lo']:.2f}, {r[k + '_hi']:.2f}]"
                for k in ("C_S", "C_V", "C_S_true", "C_V_true")
            ]
            print(f"| {v} | {r['snr_db']:g} dB | " + " | ".join(cells) + " |")
    diff = iv(checks["natural_minus_synthetic_audio_visual"])
    print(f"\nnatural - synthetic_audio visual accuracy: {diff}")
    aud_v, chance = checks["audio_only_visual_accuracy"], checks["chance"]
    print(f"audio-only visual accuracy {aud_v:.3f} (chance {chance:.3f})")
    print("audio recogniser, cross-validated accuracy by SNR:", checks["audio_cv_by_snr"])
    print(f"wrote {args.output} in {result['seconds']} s (load average {result['load_average']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
