"""``avhead recordings check DIR``: are a lab's own recordings fit to track and to test?"""

from __future__ import annotations

import argparse

from avhead.cli import common_options

# Position in 'avhead --help' (data-flow order; see avhead.cli): between track and corpus.
HELP_ORDER = 35

__all__ = ["add_parser", "run_check"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "recordings",
        parents=[common_options()],
        help="check a folder of your own recordings before tracking them",
        description="Check recordings before a corpus or a stimulus set is made of them.",
    )
    actions = parser.add_subparsers(dest="recordings_command", metavar="ACTION", required=True)
    check = actions.add_parser(
        "check",
        parents=[common_options()],
        help="per clip: format, frame rate, audio level, clipping, SNR, face, pose, lighting",
        description="Report per clip: container and codecs, resolution, frame rate (and "
        "whether all clips share it), duration, audio rate and channels, peak and clipping, "
        "the recording's noise floor and SNR, the face in the first frames and its size "
        "against the tracker's minimum, the head-pose range (the first --max-seconds are "
        "tracked), lighting (clipped highlights, side shadows) and whether the clip starts "
        "at rest with the mouth closed; each problem with the README's recording advice. "
        "Exit code 1 when any clip is unusable. See docs/corpus.md.",
    )
    check.add_argument("folder", metavar="DIR", help="folder of recordings")
    check.add_argument("--recursive", action="store_true", help="also scan sub-folders")
    check.add_argument(
        "--suffix",
        action="append",
        default=None,
        metavar=".EXT",
        help="video file suffixes to take (repeatable; default: common video suffixes)",
    )
    check.add_argument(
        "--max-seconds",
        type=float,
        default=10.0,
        metavar="S",
        help="track at most the first S seconds of each clip for the pose range (default 10)",
    )
    check.add_argument(
        "--no-track",
        action="store_true",
        help="skip the face, pose, lighting and start checks (format and audio only)",
    )
    check.add_argument(
        "--tracker-config",
        metavar="JSON",
        default=None,
        help="face-tracker settings, as for 'corpus build' (a JSON file or inline object)",
    )
    check.add_argument("--json", action="store_true", help="print the report as JSON")
    check.set_defaults(func=run_check)
    return parser


def run_check(args) -> int:
    import json
    import sys

    from avhead.cli.corpus import _tracker_config
    from avhead.corpus.sources import VIDEO_SUFFIXES, video_sources
    from avhead.errors import ConfigError
    from avhead.recordings import check_recordings, format_table

    if not args.max_seconds > 0:
        raise ConfigError(
            f"--max-seconds must be a positive number of seconds, got {args.max_seconds}"
        )
    sources = video_sources(
        args.folder,
        recursive=args.recursive,
        suffixes=tuple(args.suffix) if args.suffix else VIDEO_SUFFIXES,
    )
    config = _tracker_config(args.tracker_config)
    from avhead._progress import progress

    bar = progress(total=len(sources), desc="checking", unit="clip")
    try:
        checks = check_recordings(
            [s.path for s in sources],
            max_seconds=args.max_seconds,
            tracker_config=config,
            track=not args.no_track,
            progress=lambda done, total: bar.update(done - bar.n),
        )
    finally:
        bar.close()
    if args.json:
        payload = {
            "folder": str(args.folder),
            "clips": [c.to_dict() for c in checks],
            "usable": sum(c.usable for c in checks),
            "unusable": [c.path.name for c in checks if not c.usable],
        }
        print(json.dumps(payload, indent=1))
    else:
        print(format_table(checks))
    bad = [c.path.name for c in checks if not c.usable]
    if bad and not args.json:
        print(f"avhead: {len(bad)} unusable clip(s): {', '.join(bad[:8])}", file=sys.stderr)
    return 1 if bad else 0
