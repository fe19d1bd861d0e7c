#!/usr/bin/env python3
"""Coverage of the C_V confidence intervals, measured by simulation; prints a table, writes JSON.

    python benchmarks/cv_coverage.py [--replications 1000] [--resamples 1999] [--json OUT]

Each replication simulates a full perceptual test with a known truth (``analysis.simulate``: a
logistic mixed model with participant, participant x condition and item effects, tuned so that
the expected C_A, C_N, C_S are the paper's Table 1), computes C_V = 1 - (C_N - C_S)/(1 - C_A) from
the participant means per SNR and its bootstrap interval over participants exactly as the report
does (:func:`analysis.intelligibility.bootstrap_ci` on the per-participant proportions), and
checks whether the interval holds the true C_V. Reported per scenario and SNR: coverage of the
nominal 95 % intervals — BCa, expanded BCa (xBCa, the report's default: Hesterberg's small-sample
expansion, :func:`analysis.intelligibility.expanded_level`) and percentile — with the Monte-Carlo
standard error of a coverage near 0.95, the mean interval widths and the bias of the estimate.

Scenarios: 10, 20 (the paper's design) and 40 participants; 20 participants with twice the
participant variability; and 20 participants with *new items every replication* judged against the
item-population truth, which shows what the participant bootstrap does not cover.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from analysis.intelligibility import _cv_of_means, bootstrap_ci
from analysis.simulate import simulate_responses
from perceptual.phonetics import named_label_set

OUT = Path(__file__).resolve().parent / "results" / "cv_coverage.json"

SCENARIOS = (
    {"name": "10 participants", "n_participants": 10},
    {"name": "20 participants (paper)", "n_participants": 20},
    {"name": "40 participants", "n_participants": 40},
    {"name": "20 participants, participant sd x2", "n_participants": 20, "sd_participant": 1.0},
    {"name": "20 participants, new items each time", "n_participants": 20, "item_population": True},
)


def per_participant(frame, snr: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cell = frame[frame["snr_db"] == snr]
    p = cell.groupby(["participant", "condition"])["correct"].mean().unstack()
    return tuple(p[c].to_numpy() for c in ("audio_only", "natural", "synthetic_audio"))


def run_scenario(spec: dict, *, replications: int, resamples: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    labels = named_label_set("cv27")
    item_population = spec.get("item_population", False)
    kwargs = {
        "n_participants": spec["n_participants"],
        "sd_participant": spec.get("sd_participant", 0.5),
        "conditions": ("audio_only", "natural", "synthetic_audio"),
        "labels": labels,
    }
    fixed_items = None
    if not item_population:
        # one item set for the whole scenario: the truth is conditional on these items
        fixed_items = dict(zip(labels.labels, rng.normal(0, 0.5, len(labels.labels)), strict=True))
    hits = {}
    for r in range(replications):
        frame, truth = simulate_responses(
            **kwargs,
            item_effects=fixed_items,
            item_population=item_population,
            rng=rng,
        )
        for snr in truth.cv.index:
            a, n, s = per_participant(frame, snr)
            true = float(truth.cv.loc[snr, "synthetic_audio"])
            estimate = float(_cv_of_means(a, n, s))
            entry = hits.setdefault(
                snr, {"true": true, "est": [], "bca": [], "xbca": [], "pct": []}
            )
            entry["est"].append(estimate)
            for method, expand, key in (
                ("BCa", False, "bca"),
                ("BCa", True, "xbca"),
                ("percentile", False, "pct"),
            ):
                low, high = bootstrap_ci(
                    (a, n, s),
                    _cv_of_means,
                    n_resamples=resamples,
                    method=method,
                    expand=expand,
                    rng=seed + r,
                )
                entry[key].append((low, high))
    rows = []
    for snr, entry in sorted(hits.items(), reverse=True):
        row = {
            "scenario": spec["name"],
            "snr_db": snr,
            "true_cv": entry["true"],
            "bias": float(np.mean(entry["est"]) - entry["true"]),
        }
        for key in ("bca", "xbca", "pct"):
            ci = np.array(entry[key])
            ok = np.isfinite(ci).all(axis=1)
            covered = (ci[ok, 0] <= entry["true"]) & (entry["true"] <= ci[ok, 1])
            cov = float(covered.mean())
            row[f"coverage_{key}"] = cov
            row[f"mc_se_{key}"] = float(np.sqrt(cov * (1 - cov) / ok.sum()))
            row[f"width_{key}"] = float(np.mean(ci[ok, 1] - ci[ok, 0]))
            row[f"undefined_{key}"] = int((~ok).sum())
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--replications", type=int, default=1000)
    parser.add_argument("--resamples", type=int, default=1999)
    parser.add_argument("--seed", type=int, default=20110711)
    parser.add_argument("--json", type=Path, default=OUT, help=f"output JSON (default {OUT})")
    args = parser.parse_args(argv)

    rows = []
    start = time.perf_counter()
    for k, spec in enumerate(SCENARIOS):
        t0 = time.perf_counter()
        rows += run_scenario(
            spec, replications=args.replications, resamples=args.resamples, seed=args.seed + k
        )
        print(f"# {spec['name']}: {time.perf_counter() - t0:.0f} s", flush=True)
    print()
    header = (
        f"{'scenario':38s} {'SNR':>5s} {'true':>6s} {'bias':>7s} "
        f"{'BCa':>6s} {'width':>6s} {'xBCa':>6s} {'width':>6s} {'pct':>6s} {'width':>6s} "
        f"{'±se':>6s}"
    )
    print(header)
    print("-" * len(header))
    for row in rows:
        print(
            f"{row['scenario']:38s} {row['snr_db']:5g} {row['true_cv']:6.3f} {row['bias']:+7.3f} "
            f"{row['coverage_bca']:6.3f} {row['width_bca']:6.3f} "
            f"{row['coverage_xbca']:6.3f} {row['width_xbca']:6.3f} "
            f"{row['coverage_pct']:6.3f} {row['width_pct']:6.3f} {row['mc_se_bca']:6.3f}"
        )
    result = {
        "benchmark": "cv_coverage",
        "nominal": 0.95,
        "replications": args.replications,
        "resamples": args.resamples,
        "seed": args.seed,
        "seconds": time.perf_counter() - start,
        "machine": platform.platform(),
        "rows": rows,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwritten to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
