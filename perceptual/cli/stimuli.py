"""``avhead stimuli build PROTOCOL -o STIMULI/`` and ``avhead stimuli verify STIMULI/``."""

from __future__ import annotations

import argparse

from avhead.validation import check_int

__all__ = ["add_parser", "run_build", "run_verify"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 140


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from avhead.cli import common_options

    parser = subparsers.add_parser(
        "stimuli",
        parents=[common_options()],
        help="build and verify stimulus sets",
        description="Build the blinded clips of an experiment protocol and check them "
        "(docs/stimuli.md).",
    )
    sub = parser.add_subparsers(dest="stimuli_command", metavar="ACTION", required=True)
    build = sub.add_parser(
        "build",
        parents=[common_options()],
        help="render one clip per token x condition x SNR, and the manifest",
        description=(
            "Render the stimulus set of PROTOCOL into a folder: clips/<opaque id>.mp4, "
            "manifest.json and manifest.csv (kept apart from the clips), reference/noise.wav. "
            "Re-running completes an interrupted build (finished clips are kept)."
        ),
    )
    build.add_argument("protocol", metavar="PROTOCOL", help="protocol TOML file")
    build.add_argument("-o", "--output", required=True, metavar="STIMULI", help="output folder")
    build.add_argument("--model", metavar="FILE", help="AV-HMM file (overrides [model] path)")
    build.add_argument("--head", metavar="HEAD", help="head name or file (overrides [head] name)")
    build.add_argument(
        "--degrade",
        choices=("lips-open", "delay", "frozen", "reversed"),
        default=None,
        help="diagnostics only: render the synthetic conditions from a deliberately broken "
        "parameter track (lips never close, 200 ms late, frozen at rest, time-reversed)",
    )
    build.add_argument(
        "-j",
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="worker processes (default: the number of cores)",
    )
    build.set_defaults(func=run_build)
    verify = sub.add_parser(
        "verify",
        parents=[common_options()],
        help="check a stimulus set: its seal, its clips against the protocol, every file",
        description="Check the manifest's seal, every clip against the protocol's plan "
        "(conditions, SNRs, one clip per token x condition x SNR, practice clips) and report "
        "missing, altered and unexpected files (exit code 1 when anything is wrong).",
    )
    verify.add_argument("folder", metavar="STIMULI", help="stimulus-set folder")
    verify.add_argument(
        "--fast",
        action="store_true",
        help="files: compare sizes only, no sha256 (the seal and the plan are still checked)",
    )
    verify.set_defaults(func=run_verify)
    return parser


def run_build(args: argparse.Namespace) -> int:
    from perceptual.stimuli import build_stimuli

    if args.jobs is not None:
        check_int("--jobs", args.jobs, minimum=1)
    result = build_stimuli(
        args.protocol,
        args.output,
        model=args.model,
        head=args.head,
        jobs=args.jobs,
        degrade=args.degrade,
    )
    print(
        f"{result.root}: {result.n_clips} clips ({result.n_rendered} rendered, "
        f"{result.n_skipped} already there); gain {result.gain_db:+.2f} dB"
    )
    return 0


def run_verify(args: argparse.Namespace) -> int:
    from perceptual.stimulus_set import load_stimulus_set

    stim = load_stimulus_set(args.folder, check_files=False, check_seal=False)
    report = stim.verify(hashes=not args.fast)
    print(report.summary())
    return 0 if report.ok else 1
