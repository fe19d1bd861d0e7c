"""``avhead observe STIMULI -o DIR``: score a stimulus set with the model observer.

The model observer recognises each clip from its noisy sound (MFCCs) and from the mouth the
project's tracker measures on the clip's own frames, with recognisers trained on natural tokens
outside the set (docs/observer.md). It is an instrument for regression checks and pilots, not a
model of human listeners: everything it writes is marked MODEL OBSERVER.
"""

from __future__ import annotations

import argparse

from avhead.cli import common_options

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "observe",
        parents=[common_options()],
        help="score a stimulus set with the model observer (objective C_A, C_N, C_S, C_V)",
        description=(
            "Train audio and visual recognisers on natural tokens outside the stimulus set, "
            "track the mouth on every clip's frames, and write per-trial posteriors, an "
            "objective Table 1 with bootstrap intervals over tokens, visual-only accuracy per "
            "condition and viseme class, confusions and a report, all marked MODEL OBSERVER."
        ),
    )
    parser.add_argument("stimuli", metavar="STIMULI", help="the stimulus-set folder")
    parser.add_argument("-o", "--output", required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="where tracked clips and training features are kept (default STIMULI/observer-cache)",
    )
    parser.add_argument(
        "--draws", type=int, default=6, help="noise samples per training token and SNR (6)"
    )
    parser.add_argument("--folds", type=int, default=5, help="cross-validation folds (5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of noise and bootstrap (0)")
    parser.add_argument(
        "--audio-curve",
        default="30,0,-5",
        metavar="DB,DB",
        help="extra SNRs where only the audio recogniser's cross-validated accuracy is measured "
        "(default 30,0,-5; empty for none)",
    )
    parser.add_argument(
        "--training",
        choices=("auto", "held-out", "cross-validation"),
        default="auto",
        help="held-out: recognisers trained on natural tokens outside the set; "
        "cross-validation: by token, on the protocol's own tokens (a lab's recordings); "
        "auto: held-out when every label has 2 such tokens (default)",
    )
    parser.add_argument(
        "--visual-normalisation",
        choices=("face-mean", "none"),
        default="face-mean",
        help="face-mean: subtract each face's mean mouth units (training tokens, natural clips, "
        "head clips) before visual recognition (default); none: the tracked units as they are",
    )
    parser.add_argument("--no-report", action="store_true", help="skip the HTML report folder")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from analysis.errors import AnalysisError
    from analysis.observer.observer import ObserverSettings
    from analysis.observer.run import observe_stimuli

    try:
        curve = tuple(float(s) for s in args.audio_curve.split(",") if s.strip())
    except ValueError:
        raise AnalysisError(
            f"--audio-curve: expected comma-separated SNRs in dB, got {args.audio_curve!r}"
        ) from None
    settings = ObserverSettings(
        n_draws=args.draws,
        n_folds=args.folds,
        seed=args.seed,
        curve_snrs=curve,
        training=args.training,
        visual_normalisation=args.visual_normalisation,
    )
    result = observe_stimuli(
        args.stimuli, args.output, cache=args.cache, settings=settings, report=not args.no_report
    )
    print((result.out_dir / "observer.md").read_text(encoding="utf-8").rstrip())
    print(f"\nMODEL OBSERVER output -> {result.out_dir}")
    return 0
