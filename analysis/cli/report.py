"""``avhead report``: the responses report (Table 1, Fig. 6, C_V, confusions, statistics), or
the model-quality report.

    avhead report RESPONSES -o REPORT/ [--manifest STIMULI/manifest.json] [--labels cv27]
    avhead report model --model M.avhmm --corpus CORPUS/ -o REPORT/ [--split test]

RESPONSES is the GUI's response store (SQLite) or a CSV (see docs/analysis.md). A responses file
literally named ``model`` must be given as ``./model``.
"""

from __future__ import annotations

import argparse

from avhead.cli import common_options

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "report",
        parents=[common_options()],
        help="intelligibility report (Table 1, Fig. 6, C_V, confusions, statistics)",
        usage=(
            "avhead report RESPONSES -o REPORT [options]\n"
            "       avhead report model --model M --corpus C -o REPORT [--split S] [--method X]"
        ),
        description=(
            "Build the responses report: Table 1 (C_A, C_N, C_S, C_V per SNR) as Markdown, "
            "LaTeX, CSV and HTML, Fig. 6 (PNG, PDF), C_V with BCa intervals, confusion heatmaps, "
            "information transmitted per phonetic feature, a logistic regression of correct ~ "
            "condition x SNR, and one self-contained report.html. 'avhead report model --model M "
            "--corpus C' builds the model-quality report instead: AMSE/ACC per parameter and "
            "overall, their distribution over utterances and a Fig. 5-style plot."
        ),
    )
    parser.add_argument(
        "responses",
        metavar="RESPONSES",
        help="the response store (SQLite) or a CSV with participant, condition, snr_db, "
        "stimulus_label, response; or the word 'model' for the model report",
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
    parser.add_argument(
        "--no-expand",
        dest="expand",
        action="store_false",
        help="plain BCa intervals, without the small-sample expansion (see docs/analysis.md)",
    )
    parser.add_argument(
        "--banner",
        metavar="TEXT",
        help="head the page and every table caption with TEXT (e.g. 'MODEL OBSERVER' for "
        "simulated participants answering from the model observer's posteriors)",
    )
    model = parser.add_argument_group("model report ('avhead report model')")
    model.add_argument("--model", metavar="M", help="the model (.avhmm)")
    model.add_argument("--corpus", metavar="C", help="the corpus folder")
    model.add_argument("--split", default="test", help="corpus split to evaluate (test)")
    model.add_argument(
        "--method", default="hmmi", choices=("hmmi", "mmse", "viterbi"), help="conversion (hmmi)"
    )
    model.add_argument(
        "--init", default="conditional", choices=("conditional", "random"), help="HMMI start"
    )
    model.add_argument(
        "--utterances",
        metavar="ID,ID",
        help="utterances of the Fig. 5 plot (default: the first ones, up to 3 and 12 s)",
    )
    parser.set_defaults(func=run)
    return parser


def _is_model_mode(args: argparse.Namespace) -> bool:
    from pathlib import Path

    from avhead.errors import ConfigError

    model_options = args.model is not None or args.corpus is not None
    if args.responses == "model" and (model_options or not Path("model").exists()):
        if args.model is None or args.corpus is None:
            raise ConfigError("'avhead report model' needs --model M and --corpus C")
        return True
    if model_options:
        raise ConfigError(
            "--model and --corpus belong to the model report: 'avhead report model --model M "
            "--corpus C -o REPORT'"
        )
    return False


def run_model(args: argparse.Namespace) -> int:
    from pathlib import Path

    from analysis.model_eval import evaluate_model
    from analysis.model_report import (
        model_training_utterances,
        training_overlap,
        write_model_report,
    )

    evaluation = evaluate_model(
        args.model,
        args.corpus,
        split=args.split,
        method=args.method,
        init=args.init,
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


def run(args: argparse.Namespace) -> int:
    import logging
    import time
    from pathlib import Path

    from analysis.manifest import load_manifest
    from analysis.report import analyse_responses, write_response_report
    from analysis.responses import load_responses

    if _is_model_mode(args):
        return run_model(args)
    log = logging.getLogger("avhead.report")
    start = time.perf_counter()
    manifest = load_manifest(args.manifest) if args.manifest else None
    labels = args.labels
    if labels is None and manifest is not None:
        from analysis.manifest import manifest_labels

        labels = manifest_labels(manifest)
    responses = load_responses(args.responses, labels=labels, kind=args.kind)
    analysis = analyse_responses(
        responses,
        manifest=manifest,
        confidence=args.confidence,
        n_resamples=args.resamples,
        seed=args.seed,
        expand=args.expand,
    )
    banner = getattr(args, "banner", None)
    out = write_response_report(analysis, args.output, input_path=args.responses, banner=banner)
    table = analysis.scores["syllable"].table1()
    prefix = f"{banner}: " if banner else ""
    n_p, n_t = len(responses.participants), len(responses.trials)
    print(f"{prefix}Table 1 ({n_p} participants, {n_t} trials)")
    print(f"{'SNR':>10} {'C_A':>7} {'C_N':>7} {'C_S':>7} {'C_V':>7}")
    for snr, row in table.iterrows():
        cells = " ".join(f"{row[c]:7.4f}" for c in ("C_A", "C_N", "C_S", "C_V"))
        print(f"{snr:>7g} dB {cells}")
    print(f"report written to {Path(out) / 'report.html'}")
    log.info("report built in %.2f s", time.perf_counter() - start)
    return 0
