"""``avhead check``: the model-quality regression check.

    avhead check --model M --corpus C --baseline B.json [--tolerance 0.01]
                 [--parameter-tolerance T] [--update-baseline] [--split S] [--method hmmi]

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
    parser.add_argument("--corpus", required=True, metavar="C", help="the corpus folder")
    parser.add_argument("--baseline", required=True, metavar="B.json", help="the baseline file")
    parser.add_argument(
        "--tolerance",
        type=float,
        default=0.01,
        help="allowed worsening of the overall AMSE and ACC, absolute (default 0.01)",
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
