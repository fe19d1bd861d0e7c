"""``avhead evaluate``: AMSE and ACC of a model on a corpus split."""

from __future__ import annotations

import argparse

from avhead.cli import common_options
from avhead.cli.options import add_conversion_options, conversion_from_args

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 70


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
    add_conversion_options(p)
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

    conversion = conversion_from_args(args)
    if args.json and Path(args.json).is_dir():
        raise ConfigError(f"--json {args.json} is a folder: expected a file name")
    model = load_model(args.model)
    corpus = Corpus.open(args.corpus)
    result = evaluate_model(
        model,
        corpus,
        split=args.split,
        conversion=conversion,
        show_progress=True,
    )
    print(result.table())
    if args.json:
        doc = result.to_dict() | {"model": str(args.model)}
        atomic_write_text(args.json, json.dumps(doc, indent=1) + "\n")
    return 0
