#!/usr/bin/env python3
"""Time a full stimulus-set build (default: protocols/grid-letters.toml), table + JSON.

    AVHEAD_DATA=../shared/data python benchmarks/bench_stimuli.py [--protocol P] [--model M]
        [--jobs 2] [--conditions audio_only,natural] [--out DIR] [--json OUT]

Builds into a fresh folder (a temporary one unless --out), reports the wall time, clips per
condition, the measured-SNR error and the machine's load average when the build started (the
machine is shared: a high load makes the figure pessimistic). ``--conditions`` builds a copy of
the protocol restricted to those conditions.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "bench_stimuli.json"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--protocol", type=Path, default=ROOT / "protocols" / "grid-letters.toml")
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--conditions", default="", help="comma-separated subset of conditions")
    parser.add_argument("--out", type=Path, default=None, help="build folder (must not exist)")
    parser.add_argument("--json", type=Path, default=OUT, help=f"output JSON (default {OUT})")
    args = parser.parse_args(argv)

    from avhead._progress import set_quiet
    from perceptual.stimuli import build_stimuli, load_stimulus_set

    set_quiet(True)
    protocol = args.protocol.resolve()
    with tempfile.TemporaryDirectory() as tmp:
        if args.conditions:
            conds = [c.strip() for c in args.conditions.split(",") if c.strip()]
            text = protocol.read_text(encoding="utf-8")
            text = re.sub(
                r"^conditions = \[.*\]$",
                "conditions = [" + ", ".join(f'"{c}"' for c in conds) + "]",
                text,
                count=1,
                flags=re.M,
            )
            if "synthetic_audio" not in conds:
                text = re.sub(r"^\[model\]\npath = .*$", "[model]", text, flags=re.M)
            copy = protocol.with_name(f".bench-{os.getpid()}-{protocol.name}")
            copy.write_text(text, encoding="utf-8")
            protocol_used = copy
        else:
            protocol_used = protocol
        out = args.out or Path(tmp) / "set"
        load = os.getloadavg()
        t0 = time.perf_counter()
        try:
            result = build_stimuli(protocol_used, out, model=args.model, jobs=args.jobs)
        finally:
            if protocol_used != protocol:
                protocol_used.unlink()
        wall = time.perf_counter() - t0
        stim = load_stimulus_set(out)
        per_condition = Counter(c.condition for c in stim)
        err = max(abs(c.measured_snr_db - c.snr_db) for c in stim)
        size_mb = sum(c.size_bytes for c in stim) / 1e6
    record = {
        "protocol": str(
            args.protocol.relative_to(ROOT) if args.protocol.is_relative_to(ROOT) else args.protocol
        ),
        "conditions": sorted(per_condition),
        "clips": result.n_clips,
        "clips_per_condition": dict(sorted(per_condition.items())),
        "jobs": args.jobs,
        "cores": os.cpu_count(),
        "wall_seconds": round(wall, 1),
        "seconds_per_clip": round(wall / result.n_clips, 3),
        "max_measured_snr_error_db": round(err, 4),
        "set_size_mb": round(size_mb, 1),
        "load_average_at_start": [round(x, 2) for x in load],
        "gain_db": result.gain_db,
    }
    print(f"{'protocol':<28}{record['protocol']}")
    for key in (
        "conditions",
        "clips",
        "clips_per_condition",
        "jobs",
        "wall_seconds",
        "seconds_per_clip",
        "max_measured_snr_error_db",
        "set_size_mb",
        "load_average_at_start",
    ):
        print(f"{key:<28}{record[key]}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
