"""Time a full corpus build of GRID speaker s1 (tracking every clip) and count lost frames.

Run (nice'd: the machine is shared; the build uses every core it is given)::

    AVHEAD_DATA=../shared/data nice -n 10 python benchmarks/bench_corpus_build.py \\
        --output corpus-s1 [--jobs 2] [--limit N]

The output folder must not hold a corpus yet (a continued build would not time the tracking).
Prints a table and writes benchmarks/results/corpus_build.json (unless --no-write). The load
average before and after is recorded: other processes on the machine make the time pessimistic.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from avhead._atomic import atomic_write_text  # noqa: E402
from avhead.corpus import Corpus  # noqa: E402
from avhead.corpus.build import build_corpus, default_jobs  # noqa: E402
from avhead.corpus.info import corpus_info  # noqa: E402
from avhead.corpus.sources import grid_sources  # noqa: E402
from avhead.data import data_path  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", required=True, help="new corpus folder")
    parser.add_argument("--speaker", default="s1")
    parser.add_argument("--jobs", type=int, default=None, help="default: the number of cores")
    parser.add_argument("--limit", type=int, default=None, help="only the first N clips")
    parser.add_argument("--no-write", action="store_true", help="do not write the JSON result")
    args = parser.parse_args(argv)

    output = Path(args.output)
    if (output / "corpus.json").exists():
        parser.error(f"{output} already holds a corpus: give a new folder to time a full build")
    grid_root = Path(data_path("grid"))
    sources = grid_sources(grid_root, speaker=args.speaker)
    if args.limit:
        sources = sources[: args.limit]
    jobs = args.jobs or default_jobs()
    load_before = os.getloadavg()
    tic = time.perf_counter()
    cpu0 = os.times()
    report = build_corpus(
        sources,
        output,
        jobs=jobs,
        description={
            "kind": "grid",
            "input": str((grid_root / args.speaker).resolve()),
            "speaker": args.speaker,
        },
    )
    wall = time.perf_counter() - tic
    cpu1 = os.times()
    load_after = os.getloadavg()
    info = corpus_info(Corpus.open(output))
    cpu_children = (cpu1.children_user + cpu1.children_system) - (
        cpu0.children_user + cpu0.children_system
    )
    cpu_self = (cpu1.user + cpu1.system) - (cpu0.user + cpu0.system)
    lost_per_utt = sorted(
        (u.info.get("lost_fraction", 0.0), u.id) for u in Corpus.open(output).utterances
    )
    result = {
        "benchmark": f"corpus build of GRID {args.speaker} (track every clip, audio, split)",
        "command": " ".join(["python", "benchmarks/bench_corpus_build.py", *sys.argv[1:]]),
        "machine": {
            "cores_available": default_jobs(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "load_average_before": [round(v, 2) for v in load_before],
            "load_average_after": [round(v, 2) for v in load_after],
            "note": "shared machine: other processes ran during the build, times are pessimistic",
        },
        "jobs": report.jobs,
        "clips": len(sources),
        "utterances": report.n_utterances,
        "failed": report.failed,
        "frames": info["total"]["frames"],
        "wall_seconds": round(wall, 1),
        "wall_minutes": round(wall / 60, 2),
        "cpu_seconds": round(cpu_self + cpu_children, 1),
        "clips_per_minute": round(len(sources) / (wall / 60), 1),
        "frames_per_second": round(info["total"]["frames"] / wall, 1),
        "lost_frames": info["total"]["lost_frames"],
        "lost_fraction": info["total"]["lost_fraction"],
        "utterances_with_lost_frames": sum(1 for f, _ in lost_per_utt if f > 0),
        "worst_utterances": [
            {"id": i, "lost_fraction": round(f, 4)} for f, i in reversed(lost_per_utt[-5:])
        ],
        "splits": info["splits"],
        "visual": info["visual"],
    }
    rows = [
        ("clips", f"{len(sources)} ({len(report.failed)} failed)"),
        ("jobs", str(report.jobs)),
        ("wall time", f"{wall:.1f} s ({wall / 60:.2f} min)"),
        ("CPU time", f"{cpu_self + cpu_children:.1f} s"),
        ("throughput", f"{result['frames_per_second']:.1f} frames/s"),
        (
            "lost frames",
            f"{info['total']['lost_frames']} of {info['total']['frames']} "
            f"({100 * info['total']['lost_fraction']:.2f} %)",
        ),
        ("splits", ", ".join(f"{k} {v['utterances']}" for k, v in info["splits"].items())),
        ("load average", f"{load_before[0]:.2f} before, {load_after[0]:.2f} after"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    if not args.no_write:
        target = ROOT / "benchmarks" / "results" / "corpus_build.json"
        atomic_write_text(target, json.dumps(result, indent=1) + "\n")
        print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
