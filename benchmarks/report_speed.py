#!/usr/bin/env python3
"""Time to build the responses report for the paper's design; prints a table, writes JSON.

    PYTHONPATH=. python benchmarks/report_speed.py [--participants 20] [--repeats 3] [--json OUT]

Simulates ``--participants`` x 324 trials (27 syllables x 4 conditions x 3 SNRs), writes them as a
CSV, and times ``avhead report responses.csv -o REPORT`` end to end in a fresh interpreter (what
a user waits for, imports included), plus the in-process split: reading and validating, analysis
(scores, 36 BCa intervals of 9999 resamples, confusions, both regressions) and writing (tables,
8 figures, the HTML page). Target: <= 10 s for 20 participants.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "report_speed.json"
ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, default=OUT, help=f"output JSON (default {OUT})")
    args = parser.parse_args(argv)

    from analysis.report import analyse_responses, write_response_report
    from analysis.responses import load_responses
    from analysis.simulate import simulate_responses

    frame, _ = simulate_responses(n_participants=args.participants, rng=0)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "responses.csv"
        frame.to_csv(csv, index=False)
        end_to_end, split = [], []
        for k in range(args.repeats):
            out = Path(tmp) / f"report{k}"
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "avhead",
                    "report",
                    "responses",
                    str(csv),
                    "-o",
                    str(out),
                    "-q",
                ],
                check=True,
                env=env,
                stdout=subprocess.DEVNULL,
            )
            end_to_end.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            responses = load_responses(csv)
            t1 = time.perf_counter()
            analysis = analyse_responses(responses)
            t2 = time.perf_counter()
            write_response_report(analysis, Path(tmp) / f"inproc{k}")
            t3 = time.perf_counter()
            split.append((t1 - t0, t2 - t1, t3 - t2))
    rows.append({"case": "avhead report responses (fresh interpreter)", "seconds": end_to_end})
    for i, name in enumerate(("read + validate", "analyse", "write report")):
        rows.append({"case": f"in process: {name}", "seconds": [s[i] for s in split]})
    print(f"{args.participants} participants x 324 trials = {len(frame)} trials\n")
    print(f"{'case':40s} {'best':>7s} {'median':>7s}")
    for row in rows:
        row["best"] = min(row["seconds"])
        row["median"] = statistics.median(row["seconds"])
        print(f"{row['case']:40s} {row['best']:7.2f} {row['median']:7.2f}")
    result = {
        "benchmark": "report_speed",
        "participants": args.participants,
        "trials": len(frame),
        "repeats": args.repeats,
        "target_seconds": 10.0,
        "machine": platform.platform(),
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
        "rows": rows,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwritten to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
