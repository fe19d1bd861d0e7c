"""``avhead check``: the model-quality regression check.

    avhead check --model M --corpus C --baseline B.json [--tolerance 0.01]
                 [--parameter-tolerance T] [--update-baseline] [--split S] [--method hmmi]
    avhead check --stimuli PROTOCOL --model M --baseline B.json [--work DIR] [--tolerance 0.1]
                 [--degrade KIND] [--update-baseline]

The second form is the perceptual regression check (analysis.observer.check): a small stimulus
set built with the model and head, scored by the model observer.

Recomputes AMSE and ACC on the held-out split, compares them with the baseline and prints a
table. Exit status: 0 within tolerance (or baseline written), 1 regression beyond tolerance,
2 bad input (missing or malformed model, corpus or baseline; settings that differ from the
baseline's).
"""

from __future__ import annotations

import argparse

from avhead.cli import common_options
from avhead.cli.options import add_conversion_options, conversion_from_args

__all__ = ["add_parser", "run"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 120


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "check",
        parents=[common_options()],
        help="regression check of a model's AMSE/ACC against a baseline (exit 1 on regression)",
        description=(
            "Recompute AMSE (eq. 6) and ACC (eq. 7) of a model on a corpus's held-out split, "
            "compare them with a baseline JSON and print a table. Exit status 0 when within "
            "tolerance, 1 when AMSE rose or ACC fell by more than the tolerance, 2 on bad input. "
            "--update-baseline writes the current values as the new baseline."
        ),
    )
    parser.add_argument("--model", required=True, metavar="M", help="the model (.avhmm)")
    parser.add_argument("--corpus", metavar="C", help="the corpus folder (model-quality check)")
    stim = parser.add_argument_group("stimulus-level check (the model observer)")
    stim.add_argument(
        "--stimuli",
        metavar="PROTOCOL",
        help="check at the stimulus level: build PROTOCOL's set with --model, score it with the "
        "model observer, compare visual-only bilabial accuracy and C_V with the baseline",
    )
    stim.add_argument(
        "--work",
        metavar="DIR",
        default=".cache/stimulus-check",
        help="where the set, the observer's cache and its output go (%(default)s)",
    )
    stim.add_argument("--head", metavar="HEAD", help="head (overrides the protocol's)")
    stim.add_argument(
        "--degrade",
        choices=("lips-open", "delay", "frozen", "reversed"),
        help="check a deliberately broken synthesis instead (it must fail)",
    )
    stim.add_argument(
        "--draws", type=int, default=3, help="noise samples per training token and SNR (3)"
    )
    parser.add_argument("--baseline", required=True, metavar="B.json", help="the baseline file")
    parser.add_argument(
        "--tolerance",
        type=float,
        default=None,
        help="allowed worsening, absolute: of the overall AMSE and ACC (default 0.01), of each "
        "stimulus-level figure (default 0.1)",
    )
    parser.add_argument(
        "--parameter-tolerance",
        type=float,
        default=None,
        help="also check each parameter with this tolerance (default: shown, not checked)",
    )
    parser.add_argument(
        "--update-baseline",
        action="store_true",
        help="write the current values as the baseline (exit 0)",
    )
    parser.add_argument(
        "--split", default=None, help="corpus split (default: the baseline's, else 'test')"
    )
    # Unset options take the baseline's settings (else the defaults).
    add_conversion_options(parser, unset_defaults=True)
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from analysis.check import baseline_from_evaluation, compare, load_baseline, write_baseline
    from analysis.errors import AnalysisError
    from analysis.model_eval import evaluate_model
    from analysis.model_report import _sha256, model_training_utterances, training_overlap

    if args.stimuli:
        return _run_stimuli(args)
    if not args.corpus:
        raise AnalysisError("avhead check: --corpus is required (or --stimuli PROTOCOL)")
    if args.degrade:
        raise AnalysisError("avhead check: --degrade needs --stimuli")
    if args.tolerance is None:
        args.tolerance = 0.01
    if args.tolerance < 0 or (
        args.parameter_tolerance is not None and args.parameter_tolerance < 0
    ):
        raise AnalysisError("tolerances must be >= 0")
    baseline_path = Path(args.baseline)
    baseline = None
    if baseline_path.exists() or not args.update_baseline:
        try:
            baseline = load_baseline(baseline_path)
        except AnalysisError:
            if not args.update_baseline:
                raise
    split = args.split or (baseline or {}).get("split") or "test"
    stored = {k: (baseline or {})[k] for k in ("method", "init") if (baseline or {}).get(k)}
    conversion = conversion_from_args(args, fallback=stored)
    evaluation = evaluate_model(
        args.model, args.corpus, split=split, conversion=conversion, show_progress=True
    )
    print(
        f"{conversion.method} on split {split!r} of {args.corpus}: "
        f"{len(evaluation.utterance_ids)} utterances, {evaluation.n_frames} frames"
    )
    overlap = training_overlap(evaluation, model_training_utterances(args.model))
    if overlap:
        print(
            f"WARNING: {len(overlap)} evaluated utterances were used to train the model "
            f"({', '.join(overlap[:5])}{' ...' if len(overlap) > 5 else ''}): not held-out scores"
        )
    if args.update_baseline:
        if baseline is not None:
            try:
                print(compare(evaluation, baseline, tolerance=args.tolerance).table())
            except AnalysisError as exc:
                print(f"(previous baseline not comparable: {exc})")
        new = baseline_from_evaluation(evaluation, model_sha256=_sha256(args.model))
        new["training_overlap"] = overlap
        write_baseline(baseline_path, new)
        print(f"baseline written to {baseline_path}: AMSE {new['amse']:.4f}, ACC {new['acc']:.4f}")
        return 0
    result = compare(
        evaluation,
        baseline,
        tolerance=args.tolerance,
        parameter_tolerance=args.parameter_tolerance,
    )
    print(result.table())
    if result.regressed:
        bad = [f"{r.metric} {r.parameter}" for r in result.rows if r.status == "REGRESSION"]
        print(f"REGRESSION beyond tolerance: {', '.join(bad)}")
        return 1
    improved = [r for r in result.rows if r.status == "improved"]
    if improved:
        print("improved beyond tolerance; consider --update-baseline")
    print("OK")
    return 0


def _run_stimuli(args: argparse.Namespace) -> int:
    from analysis.errors import AnalysisError
    from analysis.observer.check import run_stimulus_check
    from analysis.observer.observer import ObserverSettings

    if args.corpus:
        raise AnalysisError("avhead check: --corpus is not used with --stimuli")
    if args.draws < 1:
        raise AnalysisError(f"--draws must be >= 1, got {args.draws}")
    return run_stimulus_check(
        protocol=args.stimuli,
        model=args.model,
        baseline=args.baseline,
        work=args.work,
        tolerance=0.1 if args.tolerance is None else args.tolerance,
        update=args.update_baseline,
        head=args.head,
        degrade=args.degrade,
        settings=ObserverSettings(n_draws=args.draws, curve_snrs=()),
    )
