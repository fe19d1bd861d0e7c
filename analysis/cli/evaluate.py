"""``avhead evaluate``: AMSE and ACC of a model on a corpus split."""

from __future__ import annotations

import argparse

from avhead.cli import common_options
from avhead.validation import check_int


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "evaluate",
        parents=[common_options()],
        help="AMSE and ACC of a speech-to-visual model on a corpus split",
        description=(
            "Convert every utterance of a corpus split from its audio with the model and "
            "compare with its visual parameters: AMSE (eq. 6) and ACC (eq. 7) per parameter "
            "and overall, as the mean over utterances of per-utterance values and pooled over "
            "all frames."
        ),
    )
    p.add_argument("--model", required=True, metavar="MODEL", help="model file (.avhmm)")
    p.add_argument("--corpus", required=True, metavar="DIR", help="corpus folder")
    p.add_argument("--split", default="test", help="corpus split (default test; 'all')")
    p.add_argument("--method", choices=("hmmi", "mmse", "viterbi"), default="hmmi")
    p.add_argument("--init", choices=("conditional", "random"), default="conditional")
    p.add_argument("--iterations", type=int, default=30, help="maximum HMMI iterations")
    p.add_argument("--seed", type=int, default=0, help="seed of the random HMMI start")
    p.add_argument(
        "--smooth",
        type=float,
        default=0.0,
        metavar="FRAMES",
        help="smooth the estimate with a Gaussian of this many frames (default 0: none; "
        "not in the paper)",
    )
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from analysis.model_eval import evaluate_model
    from avhead._atomic import atomic_write_text
    from avhead.corpus.format import Corpus
    from avhead.errors import ConfigError
    from avhead.model import load_model

    check_int("--iterations", args.iterations, minimum=1)
    if args.json and Path(args.json).is_dir():
        raise ConfigError(f"--json {args.json} is a folder: expected a file name")
    model = load_model(args.model)
    corpus = Corpus.open(args.corpus)
    result = evaluate_model(
        model,
        corpus,
        split=args.split,
        method=args.method,
        init=args.init,
        n_iter=args.iterations,
        random_state=args.seed,
        smoothing=args.smooth,
        show_progress=True,
    )
    print(result.table())
    if args.json:
        doc = result.to_dict() | {"model": str(args.model)}
        atomic_write_text(args.json, json.dumps(doc, indent=1) + "\n")
    return 0
