"""``avhead train``: fit a speech-to-visual model (AV-HMM) on a corpus's train split."""

from __future__ import annotations

import argparse

from avhead.cli import common_options
from avhead.cli.options import add_training_options, int_at_least, training_from_args

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 50


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "train",
        parents=[common_options()],
        help="train a speech-to-visual model (AV-HMM) on a corpus",
        description=(
            "Fit the joint audio-visual HMM on the utterances of one split of a corpus "
            "(audio features at the corpus frame rate, standardised with training statistics) "
            "and save it as an .avhmm model file. Shows progress per EM iteration."
        ),
    )
    p.add_argument("--corpus", required=True, metavar="DIR", help="corpus folder (corpus.json)")
    p.add_argument("-o", "--output", required=True, metavar="MODEL", help="model file (.avhmm)")
    p.add_argument(
        "--context",
        type=int_at_least(0),
        default=3,
        help="audio context t_c in frames on each side (default 3)",
    )
    p.add_argument("--split", default="train", help="corpus split to train on (default train)")
    add_training_options(p)
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from avhead.corpus.format import Corpus
    from avhead.errors import ConfigError, ModelError
    from avhead.features import FeatureConfig
    from avhead.model import SUFFIX
    from avhead.training import train_model

    out = Path(args.output)
    if out.suffix != SUFFIX:
        out = out.with_name(out.name + SUFFIX)
    if out.is_dir():
        raise ConfigError(f"output {out} is a folder: expected a model file name ending in .avhmm")
    if out.parent.exists() and not out.parent.is_dir():
        raise ConfigError(f"cannot write {out}: {out.parent} is not a folder")
    corpus = Corpus.open(args.corpus)
    model = train_model(
        corpus,
        settings=training_from_args(args),
        config=FeatureConfig(context=args.context),
        split=args.split,
        verbose=True,
    )
    try:
        path = model.save(out)
    except OSError as exc:
        raise ModelError(f"cannot write the model to {out}: {exc}") from exc
    meta, em = model.metadata, model.metadata["em"]
    state = "converged" if em["converged"] else "not converged"
    print(
        f"wrote {path}: N={args.states} states x M={args.mixtures} {args.covariance}-covariance "
        f"Gaussians over {model.n_audio} audio + {model.n_visual} visual features; "
        f"{len(meta['utterances'])} utterances, {meta['n_frames']} frames; "
        f"{len(em['history'])} EM iterations ({state}), "
        f"log-likelihood {meta['train_log_likelihood_per_frame']:.3f} per frame"
    )
    return 0
