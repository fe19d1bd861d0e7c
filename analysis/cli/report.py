"""``avhead report``: the reports of a study, one sub-action each.

    avhead report responses RESPONSES -o REPORT/ [--manifest STIMULI/] [--labels cv27]
    avhead report model --model M.avhmm --corpus CORPUS/ -o REPORT/ [--split test]

``responses`` builds the intelligibility report (Table 1, Fig. 6, C_V, confusions, statistics)
from the GUI's response store (SQLite) or a CSV (see docs/analysis.md); ``model`` builds the
model-quality report. The spelling of earlier versions, ``avhead report RESPONSES -o REPORT``,
still works and says that it is deprecated.
"""

from __future__ import annotations

import argparse
import sys

from avhead.cli import common_options
from avhead.cli.options import add_conversion_options

__all__ = ["add_parser", "legacy_argv", "run_responses", "run_model"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 110

ACTIONS = ("responses", "model")


def legacy_argv(args: list[str]) -> list[str]:
    """``report RESPONSES ...`` (no sub-action, the old spelling) -> ``report responses ...``.

    ``args`` are the words after ``report``; a deprecation note goes to stderr.
    """
    first = next((a for a in args if not a.startswith("-")), None)
    if first is None or first in ACTIONS or any(a in ("-h", "--help") for a in args[:1]):
        return args
    print(
        "avhead: note: 'avhead report RESPONSES' is deprecated; "
        "write 'avhead report responses RESPONSES'",
        file=sys.stderr,
    )
    return ["responses", *args]


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "report",
        parents=[common_options()],
        help="reports: intelligibility (Table 1, Fig. 6, C_V, ...) or model quality",
        description=(
            "Build a report folder with one self-contained report.html. 'responses': the "
            "intelligibility report of a response store or CSV. 'model': the model-quality "
            "report of a model on a corpus split."
        ),
    )
    actions = parser.add_subparsers(dest="report_action", metavar="ACTION", required=True)
    _add_responses(actions)
    _add_model(actions)
    return parser


def _add_responses(actions) -> None:
    parser = actions.add_parser(
        "responses",
        parents=[common_options()],
        help="intelligibility report (Table 1, Fig. 6, C_V, confusions, statistics)",
        description=(
            "Build the responses report: Table 1 (C_A, C_N, C_S, C_V per SNR) as Markdown, "
            "LaTeX, CSV and HTML, Fig. 6 (PNG, PDF), C_V with BCa intervals, confusion heatmaps, "
            "information transmitted per phonetic feature, a logistic regression of correct ~ "
            "condition x SNR, and one self-contained report.html."
        ),
    )
    parser.add_argument(
        "responses",
        metavar="RESPONSES",
        help="the response store (SQLite) or a CSV with participant, condition, snr_db, "
        "stimulus_label, response",
    )
    parser.add_argument("-o", "--output", required=True, metavar="REPORT", help="report folder")
    parser.add_argument(
        "--manifest",
        metavar="M",
        help="the stimulus set's manifest.json (or its folder): protocol, clip checks",
    )
    parser.add_argument(
        "--labels",
        metavar="SET",
        help="response set: a packaged name (cv27, grid-letters) or comma-separated labels; "
        "default: from the store or manifest, else the packaged set holding every stimulus label",
    )
    parser.add_argument(
        "--kind",
        choices=("human", "simulated"),
        help="analyse only human or only simulated sessions (a store that mixes them needs it)",
    )
    parser.add_argument(
        "--confidence", type=float, default=0.95, help="bootstrap confidence level (0.95)"
    )
    parser.add_argument(
        "--resamples", type=int, default=9999, help="bootstrap resamples per interval (9999)"
    )
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (0)")
    fit = parser.add_argument_group("psychometric fits (thresholds, visual benefit in dB)")
    fit.add_argument(
        "--target",
        type=float,
        help="proportion correct the threshold is read at (default: the adaptive protocol's "
        "target from --manifest, else 0.7071)",
    )
    fit.add_argument(
        "--boot", type=int, default=400, help="parametric-bootstrap resamples per fit (400)"
    )
    fit.add_argument(
        "--psychometric-engine",
        choices=("ml", "psignifit"),
        default="ml",
        help="ml: maximum likelihood + parametric bootstrap (default); psignifit: psignifit 4 "
        "for the pooled fits (Bayesian, credible intervals; seconds per fit)",
    )
    parser.add_argument(
        "--no-expand",
        dest="expand",
        action="store_false",
        help="plain BCa intervals, without the small-sample expansion (see docs/analysis.md)",
    )
    parser.add_argument(
        "--banner",
        metavar="TEXT",
        help="head the page, every table caption and figure with TEXT (e.g. 'MODEL OBSERVER' "
        "for simulated participants answering from the model observer's posteriors)",
    )
    parser.set_defaults(func=run_responses)


def _add_model(actions) -> None:
    parser = actions.add_parser(
        "model",
        parents=[common_options()],
        help="model-quality report (AMSE/ACC, their distribution, a Fig. 5-style plot)",
        description=(
            "Build the model-quality report: AMSE/ACC per parameter and overall, their "
            "distribution over utterances and a Fig. 5-style plot of true and estimated "
            "trajectories."
        ),
    )
    parser.add_argument("--model", required=True, metavar="M", help="the model (.avhmm)")
    parser.add_argument("--corpus", required=True, metavar="C", help="the corpus folder")
    parser.add_argument("-o", "--output", required=True, metavar="REPORT", help="report folder")
    parser.add_argument("--split", default="test", help="corpus split to evaluate (test)")
    parser.add_argument(
        "--utterances",
        metavar="ID,ID",
        help="utterances of the Fig. 5 plot (default: the first ones, up to 3 and 12 s)",
    )
    add_conversion_options(parser, iterations=False)
    parser.set_defaults(func=run_model)


def run_model(args: argparse.Namespace) -> int:
    from pathlib import Path

    from analysis.model_eval import evaluate_model
    from analysis.model_report import (
        model_training_utterances,
        training_overlap,
        write_model_report,
    )
    from avhead.cli.options import conversion_from_args

    evaluation = evaluate_model(
        args.model,
        args.corpus,
        split=args.split,
        conversion=conversion_from_args(args),
        show_progress=True,
    )
    utterances = [u.strip() for u in args.utterances.split(",")] if args.utterances else None
    trained_on = model_training_utterances(args.model)
    out = write_model_report(
        evaluation, args.output, utterances=utterances, training_utterances=trained_on
    )
    print(evaluation.table())
    overlap = training_overlap(evaluation, trained_on)
    if overlap:
        print(
            f"WARNING: {len(overlap)} of the {len(evaluation.utterance_ids)} evaluated utterances "
            f"were used to train the model: {', '.join(overlap)}"
        )
    print(f"report written to {Path(out) / 'report.html'}")
    return 0


def run_responses(args: argparse.Namespace) -> int:
    import logging
    import time
    from pathlib import Path

    from analysis.manifest import load_manifest
    from analysis.report import analyse_responses, write_response_report
    from analysis.responses import load_responses

    log = logging.getLogger("avhead.report")
    start = time.perf_counter()
    manifest = load_manifest(args.manifest) if args.manifest else None
    labels = args.labels
    if labels is None and manifest is not None:
        from analysis.manifest import manifest_labels

        labels = manifest_labels(manifest)
    responses = load_responses(args.responses, labels=labels, kind=args.kind)
    from analysis.psychometric import is_adaptive_design
    from analysis.threshold_report import protocol_target

    target = args.target if args.target is not None else (protocol_target(manifest) or 0.7071)
    if is_adaptive_design(responses):
        return _run_thresholds(args, responses, target=target)
    analysis = analyse_responses(
        responses,
        manifest=manifest,
        confidence=args.confidence,
        n_resamples=args.resamples,
        seed=args.seed,
        expand=args.expand,
        target=target,
        n_boot=args.boot,
        engine=args.psychometric_engine,
    )
    banner = getattr(args, "banner", None)
    out = write_response_report(analysis, args.output, input_path=args.responses, banner=banner)
    table = analysis.scores["syllable"].table1()
    prefix = f"{banner}: " if banner else ""
    n_p, n_t = len(responses.participants), len(responses.trials)
    who = "SIMULATED participants" if responses.simulated else "participants"
    print(f"{prefix}Table 1 ({n_p} {who}, {n_t} trials)")
    print(f"{'SNR':>10} {'C_A':>7} {'C_N':>7} {'C_S':>7} {'C_V':>7}")
    for snr, row in table.iterrows():
        cells = " ".join(f"{row[c]:7.4f}" for c in ("C_A", "C_N", "C_S", "C_V"))
        print(f"{snr:>7g} dB {cells}")
    if analysis.thresholds is not None:
        _print_thresholds(analysis.thresholds.fits)
    print(f"report written to {Path(out) / 'report.html'}")
    log.info("report built in %.2f s", time.perf_counter() - start)
    return 0


def _print_thresholds(fits) -> None:
    from analysis.threshold_report import benefit_display, threshold_display

    shown = threshold_display(fits)
    print(f"Thresholds (pooled fits; target {fits.target:.3g})")
    for cond, row in shown.iterrows():
        print(f"  {cond:<32} {row.iloc[0]:<22} slope {row.iloc[2]}")
    ben = benefit_display(fits)
    if len(ben):
        print("Visual benefit (mean over participants, 95 % interval)")
        for name, row in ben.iterrows():
            print(f"  {name:<58} {row.iloc[0]:>9} {row.iloc[1]}")


def _run_thresholds(args, responses, *, target: float) -> int:
    from pathlib import Path

    from analysis.threshold_report import analyse_thresholds, write_threshold_report

    analysis = analyse_thresholds(
        responses,
        target=target,
        n_boot=args.boot,
        confidence=args.confidence,
        seed=args.seed,
        engine=args.psychometric_engine,
    )
    out = write_threshold_report(analysis, args.output, input_path=args.responses)
    print(
        f"Adaptive design: {len(responses.participants)} participants, {len(responses.trials)} "
        "trials (no Table 1: the SNRs are not fixed)"
    )
    _print_thresholds(analysis.fits)
    print(f"report written to {Path(out) / 'report.html'}")
    return 0
