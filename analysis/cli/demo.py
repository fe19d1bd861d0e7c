"""``avhead demo``: the whole study end to end (what ``make demo`` runs)."""

from __future__ import annotations

import argparse
from pathlib import Path

from avhead.cli import common_options

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 160


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "demo",
        parents=[common_options()],
        help="run the whole pipeline end to end on the reference data (what 'make demo' runs)",
        description=(
            "Build the GRID s1 corpus (face tracking), train the AV-HMM (N=28, M=5, t_c=3), "
            "evaluate AMSE/ACC on the held-out split, animate both reference heads from a "
            "held-out sentence, build the grid-letters stimulus set, run simulated "
            "participants through the real trial logic and response store, and write the "
            "model and Table-1 reports. Finished stages are cached in the output folder, so a "
            "second run takes a fraction of the first; an interrupted run continues. Needs the "
            "reference data (AVHEAD_DATA, or 'avhead data fetch' when online)."
        ),
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=Path("demo-output"),
        help="output folder (default ./demo-output)",
    )
    parser.add_argument(
        "--small",
        action="store_true",
        help="a reduced run: 11 clips, a 4-state model, 3 letters at one SNR, "
        "2 participants (about a minute; what the test suite runs)",
    )
    parser.add_argument("--participants", type=int, help="simulated participants (default 20)")
    parser.add_argument(
        "-j",
        "--jobs",
        type=int,
        help="worker processes for tracking and rendering (default: the cores)",
    )
    parser.add_argument(
        "--protocol",
        type=Path,
        help="protocol of the stimulus set (default protocols/grid-letters.toml)",
    )
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from analysis.demo import config_from_args, run_demo
    from avhead.errors import ConfigError

    if args.jobs is not None and args.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {args.jobs}")
    if args.participants is not None and args.participants < 1:
        raise ConfigError(f"--participants must be >= 1, got {args.participants}")
    config = config_from_args(
        args.output,
        small=args.small,
        participants=args.participants,
        jobs=args.jobs,
        protocol=args.protocol,
        quiet=args.quiet,
    )
    run_demo(config)
    return 0
