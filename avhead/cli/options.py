"""Option groups shared by several commands, each filling one settings object.

- :func:`add_training_options` / :func:`training_from_args` ->
  :class:`avhead.training.TrainingSettings` (``train``, ``sweep`` uses its EM part);
- :func:`add_conversion_options` / :func:`conversion_from_args` ->
  :class:`avhead.conversion.Conversion` (``invert``, ``evaluate``, ``check``, ``report model``).

The option names, choices and defaults are declared once, here; the settings objects validate
the values (a bad one is a :class:`~avhead.errors.ConfigError`, one line and exit 2).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping

__all__ = [
    "int_at_least",
    "add_training_options",
    "training_from_args",
    "add_conversion_options",
    "conversion_from_args",
]

# The choices are repeated from avhead.conversion / avhead.training so that building the parser
# imports nothing but argparse; tests check that they agree.
_METHODS = ("hmmi", "mmse", "viterbi")
_INITS = ("conditional", "random")
_COVARIANCES = ("full", "diag")


def int_at_least(minimum: int):
    """An argparse ``type`` for whole numbers >= ``minimum`` (a bad one is an argparse error)."""
    what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    return parse


_positive_int = int_at_least(1)


def add_training_options(parser: argparse.ArgumentParser, *, structure: bool = True):
    """The AV-HMM training options (``--states`` ... ``--seed``) as one group.

    ``structure=False`` leaves out N, M and the covariance type (for commands that vary them).
    """
    group = parser.add_argument_group("training (AV-HMM)")
    if structure:
        group.add_argument(
            "--states", type=_positive_int, default=28, help="HMM states N (default 28)"
        )
        group.add_argument(
            "--mixtures", type=_positive_int, default=5, help="Gaussians per state M (default 5)"
        )
        group.add_argument(
            "--covariance", choices=_COVARIANCES, default="full", help="covariance type (full)"
        )
    group.add_argument(
        "--iterations", type=_positive_int, default=30, help="maximum EM iterations (default 30)"
    )
    group.add_argument(
        "--tol",
        type=float,
        default=1e-4,
        help="stop when the relative log-likelihood change is below this (default 1e-4)",
    )
    group.add_argument(
        "--covariance-floor",
        type=float,
        default=1.0,
        help="eigenvalue floor relative to the data variance (default 1.0, chosen by "
        "cross-validation on GRID s1; smaller values over-fit minutes of speech)",
    )
    group.add_argument(
        "--transition-floor",
        type=float,
        default=1e-5,
        help="lower bound of initial and transition probabilities (default 1e-5)",
    )
    group.add_argument("--seed", type=int, default=0, help="random seed of the k-means start")
    return group


def training_from_args(args: argparse.Namespace, **overrides):
    """The :class:`~avhead.training.TrainingSettings` of parsed training options."""
    from avhead.training import TrainingSettings

    values = {
        "n_iter": args.iterations,
        "tol": args.tol,
        "covariance_floor": args.covariance_floor,
        "transition_floor": args.transition_floor,
        "random_state": args.seed,
    }
    if hasattr(args, "states"):
        values.update(n_states=args.states, n_mixtures=args.mixtures, covariance=args.covariance)
    values.update(overrides)
    return TrainingSettings(**values)


def add_conversion_options(
    parser: argparse.ArgumentParser, *, unset_defaults: bool = False, iterations: bool = True
):
    """The conversion options (``--method --init --iterations --seed --smooth``) as one group.

    With ``unset_defaults`` every option defaults to ``None``, so that
    :func:`conversion_from_args` can fall back on stored settings (``avhead check``'s
    baseline). ``iterations=False`` leaves out ``--iterations`` and ``--seed``.
    """
    group = parser.add_argument_group("conversion (speech -> visual parameters)")

    def default(value):
        return None if unset_defaults else value

    group.add_argument(
        "--method",
        choices=_METHODS,
        default=default("hmmi"),
        help="HMM inversion (hmmi, default), MMSE conditional expectation, or Viterbi mapping",
    )
    group.add_argument(
        "--init",
        choices=_INITS,
        default=default("conditional"),
        help="HMMI start: audio-only conditional mean (default) or random (the paper's)",
    )
    if iterations:
        group.add_argument(
            "--iterations",
            type=_positive_int,
            default=default(30),
            help="maximum HMMI iterations (default 30)",
        )
        group.add_argument(
            "--seed", type=int, default=default(0), help="seed of the random HMMI start (0)"
        )
    group.add_argument(
        "--smooth",
        type=float,
        default=default(0.0),
        metavar="FRAMES",
        help="smooth the estimate with a Gaussian of this many frames (default 0: none; "
        "not in the paper)",
    )
    return group


def conversion_from_args(args: argparse.Namespace, *, fallback: Mapping | None = None):
    """The :class:`~avhead.conversion.Conversion` of parsed conversion options.

    Options left unset (``None``) take their value from ``fallback`` (a
    :meth:`Conversion.to_dict`), else the :class:`~avhead.conversion.Conversion` default.
    """
    from avhead.conversion import Conversion

    given = {
        "method": args.method,
        "init": args.init,
        "n_iter": getattr(args, "iterations", None),
        "random_state": getattr(args, "seed", None),
        "smoothing": args.smooth,
    }
    values = dict(fallback or {})
    values.update({k: v for k, v in given.items() if v is not None})
    return Conversion.from_dict(values, where="conversion options")
