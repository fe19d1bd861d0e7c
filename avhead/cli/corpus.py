"""``avhead corpus build grid|videos ...`` and ``avhead corpus info CORPUS``."""

from __future__ import annotations

import argparse

from avhead.cli import common_options

__all__ = ["add_parser", "run_build", "run_info"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 40


def _build_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", required=True, metavar="CORPUS", help="corpus folder")
    parser.add_argument(
        "--jobs",
        "-j",
        type=int,
        default=None,
        metavar="N",
        help="worker processes (default: the number of cores; 1 = no worker processes)",
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--test-fraction",
        type=float,
        default=0.2,
        metavar="F",
        help="share of test utterances, chosen by hashing each id (default 0.2)",
    )
    group.add_argument(
        "--test-list",
        metavar="FILE",
        default=None,
        help="text file naming the test utterances, one id per line (# comments)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the id hash of the split (default 0)"
    )
    parser.add_argument(
        "--split-method",
        choices=("rank", "hash"),
        default="rank",
        help="rank (default): exactly round(F x clips) test utterances, those of smallest id "
        "hash; hash: each id whose hash is below F (about F, never moved by adding clips)",
    )
    parser.add_argument(
        "--max-lost",
        type=float,
        default=None,
        metavar="F",
        help="utterances with a larger fraction of lost frames go to the split 'excluded' "
        "(default 0.2)",
    )
    parser.add_argument(
        "--sample-rate",
        type=int,
        default=None,
        metavar="HZ",
        help="resample the stored audio (default: keep each clip's rate)",
    )
    parser.add_argument(
        "--tracker-config",
        metavar="JSON",
        default=None,
        help="face-tracker settings: a JSON file or inline JSON object of TrackerConfig fields",
    )
    parser.add_argument(
        "--person",
        default="auto",
        metavar="auto|none|FILE",
        help="one person model (Candide-3 shape + neutral texture) for every clip: 'auto' "
        "(default) derives it from the reference clip, FILE is one saved by 'avhead track "
        "--save-person', 'none' tracks every clip on its own (several speakers)",
    )
    parser.add_argument(
        "--person-clip",
        metavar="ID",
        default=None,
        help="reference clip of --person auto, with a neutral first frame (default: the first "
        "id that tracks)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="track on an existing Dask scheduler (tcp://HOST:PORT; one task per clip; the "
        "workers must see the clips at the same paths) instead of local worker processes",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit with code 1 when any clip failed (the others are still built)",
    )


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "corpus",
        parents=[common_options()],
        help="build audio-visual training corpora (GRID or your own videos) and describe them",
        description="Build an audio-visual corpus by tracking the face in every clip, or "
        "summarise one. See docs/corpus.md.",
    )
    actions = parser.add_subparsers(dest="corpus_command", metavar="ACTION", required=True)

    build = actions.add_parser(
        "build",
        parents=[common_options()],
        help="track clips into a corpus (parallel, resumable)",
        description="Track every clip, store its audio and visual parameters and a "
        "deterministic train/test split. Re-running the same command continues an "
        "interrupted build.",
    )
    kinds = build.add_subparsers(dest="build_kind", metavar="SOURCE", required=True)

    grid = kinds.add_parser(
        "grid",
        parents=[common_options()],
        help="the GRID corpus (one speaker)",
        description="Build a corpus from one GRID speaker's clips and word alignments "
        "(<grid>/<speaker>/video/*.mpg, <grid>/<speaker>/align/*.align).",
    )
    grid.add_argument("--speaker", default="s1", help="GRID speaker folder (default s1)")
    grid.add_argument(
        "--grid-root",
        metavar="DIR",
        default=None,
        help="the GRID folder (default: grid/ of the reference data, AVHEAD_DATA)",
    )
    _build_options(grid)
    grid.set_defaults(func=run_build)

    videos = kinds.add_parser(
        "videos",
        parents=[common_options()],
        help="a folder of your own talking-face videos",
        description="Build a corpus from every video in DIR (any container FFmpeg reads, with "
        "an audio track; all of one frame rate). Utterance ids are the file names without "
        "suffix. Optional transcripts per clip: <id>.align (GRID format), <id>.csv "
        "(start,end,word in seconds) or <id>.txt (plain text).",
    )
    videos.add_argument("folder", metavar="DIR", help="folder of videos")
    videos.add_argument(
        "--transcripts",
        metavar="DIR",
        default=None,
        help="folder of transcripts <id>.align|.csv|.txt (default: next to each video)",
    )
    videos.add_argument("--recursive", action="store_true", help="also scan sub-folders")
    videos.add_argument(
        "--suffix",
        action="append",
        default=None,
        metavar=".EXT",
        help="video file suffixes to take (repeatable; default: common video suffixes)",
    )
    _build_options(videos)
    videos.set_defaults(func=run_build)

    info = actions.add_parser(
        "info",
        parents=[common_options()],
        help="counts per split, duration, lost frames, visual parameter ranges",
        description="Summarise a corpus: utterances, frames and duration per split, "
        "lost-frame rate, transcripts, failed clips and the range of each visual parameter.",
    )
    info.add_argument("corpus", metavar="CORPUS", help="corpus folder")
    info.add_argument("--json", action="store_true", help="print the summary as JSON")
    info.set_defaults(func=run_info)
    return parser


def _tracker_config(text: str | None):
    if text is None:
        return None
    import dataclasses
    import json
    from pathlib import Path

    from avhead.errors import ConfigError
    from avhead.tracking import TrackerConfig

    source = text
    if not text.lstrip().startswith("{"):
        path = Path(text)
        if not path.is_file():
            raise ConfigError(
                f"--tracker-config {text}: no such file (expected a JSON file or object)"
            )
        source = path.read_text(encoding="utf-8")
    try:
        fields = json.loads(source)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"--tracker-config {text}: not valid JSON ({exc})") from exc
    if not isinstance(fields, dict):
        raise ConfigError(f"--tracker-config {text}: expected a JSON object of settings")
    known = {f.name for f in dataclasses.fields(TrackerConfig)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(
            f"--tracker-config: unknown setting(s) {unknown} (known: {', '.join(sorted(known))})"
        )
    return TrackerConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})


def run_build(args) -> int:
    import logging
    import sys
    from pathlib import Path

    from avhead.corpus.build import DEFAULT_MAX_LOST, build_corpus
    from avhead.corpus.sources import VIDEO_SUFFIXES, grid_sources, video_sources
    from avhead.corpus.split import SplitSpec, read_id_list

    if args.scheduler is not None and args.jobs is not None:
        from avhead.errors import ConfigError

        raise ConfigError("--jobs sizes the local worker pool; it cannot be used with --scheduler")
    if args.scheduler is not None:
        import distributed  # noqa: F401  (configures its loggers on import: quieten them after)

        level = logging.DEBUG if getattr(args, "verbose", 0) >= 2 else logging.WARNING
        logging.getLogger("distributed").setLevel(level)
    if args.test_list is not None:
        split = SplitSpec(
            seed=args.seed, test_ids=read_id_list(args.test_list), test_list=str(args.test_list)
        )
    else:
        split = SplitSpec(test_fraction=args.test_fraction, seed=args.seed, rule=args.split_method)
    if args.build_kind == "grid":
        if args.grid_root is None:
            from avhead.data import data_path

            grid_root = Path(data_path("grid"))
        else:
            grid_root = Path(args.grid_root)
        sources = grid_sources(grid_root, speaker=args.speaker)
        description = {
            "kind": "grid",
            "input": str((grid_root / args.speaker).resolve()),
            "speaker": args.speaker,
        }
    else:
        sources = video_sources(
            args.folder,
            transcripts=args.transcripts,
            recursive=args.recursive,
            suffixes=tuple(args.suffix) if args.suffix else VIDEO_SUFFIXES,
        )
        description = {"kind": "videos", "input": str(Path(args.folder).resolve())}
    if args.person == "none":
        person = None
    elif args.person == "auto":
        person = "auto"
    else:
        from avhead.tracking import PersonModel

        person = PersonModel.load(args.person)
    report = build_corpus(
        sources,
        args.output,
        tracker_config=_tracker_config(args.tracker_config),
        person=person,
        person_clip=args.person_clip,
        jobs=args.jobs,
        split=split,
        max_lost=DEFAULT_MAX_LOST if args.max_lost is None else args.max_lost,
        sample_rate=args.sample_rate,
        description=description,
        scheduler=args.scheduler,
    )
    logging.getLogger(__name__).info("corpus build: %s", report)
    print(report.summary())
    for clip_id, error in sorted(report.failed.items()):
        print(f"avhead: warning: skipped {clip_id}: {error}", file=sys.stderr)
    return 1 if args.strict and report.failed else 0


def run_info(args) -> int:
    import json

    from avhead.corpus.format import Corpus
    from avhead.corpus.info import corpus_info, format_info

    info = corpus_info(Corpus.open(args.corpus))
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0
