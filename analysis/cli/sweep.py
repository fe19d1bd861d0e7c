"""``avhead sweep --corpus C --states 8,16,28,40 --mixtures 2,5 --context 0,3,5 -o SWEEP/``."""

from __future__ import annotations

import argparse

from avhead.cli import common_options

__all__ = ["add_parser", "run"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 80


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")
    return values


def _name_list(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return values


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "sweep",
        parents=[common_options()],
        help="train and evaluate a grid of AV-HMM hyper-parameters on a Dask cluster",
        description="Train a model for every combination of N (states), M (mixtures), context "
        "t_c and covariance type on the corpus's train split, evaluate each on its test split "
        "(AMSE, ACC per method) and write results.csv and heatmap.png. Runs on a local Dask "
        "cluster (127.0.0.1) unless --scheduler names one; re-running the same command "
        "resumes an interrupted sweep. See docs/sweep.md.",
    )
    parser.add_argument("--corpus", required=True, metavar="CORPUS", help="corpus folder")
    parser.add_argument("-o", "--output", required=True, metavar="SWEEP", help="output folder")
    parser.add_argument(
        "--states", type=_int_list, default=[8, 16, 28, 40], metavar="N,...", help="N values"
    )
    parser.add_argument(
        "--mixtures", type=_int_list, default=[2, 5], metavar="M,...", help="M values"
    )
    parser.add_argument(
        "--context", type=_int_list, default=[0, 3, 5], metavar="TC,...", help="t_c values"
    )
    parser.add_argument(
        "--covariance",
        type=_name_list,
        default=["full"],
        metavar="full[,diag]",
        help="covariance types (default full)",
    )
    parser.add_argument(
        "--methods",
        type=_name_list,
        default=["hmmi", "mmse", "viterbi"],
        metavar="M,...",
        help="conversion methods evaluated (default hmmi,mmse,viterbi)",
    )
    parser.add_argument(
        "--init",
        default="conditional",
        help="HMMI starting sequence: conditional (default) or random (the paper's)",
    )
    parser.add_argument("--n-iter", type=int, default=30, help="EM iterations at most (30)")
    parser.add_argument("--seed", type=int, default=0, help="random state of training (0)")
    parser.add_argument(
        "--covariance-floor",
        type=float,
        default=None,
        metavar="F",
        help="covariance eigenvalue floor relative to the data variance "
        "(default: avhead train's, 1.0)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        default=None,
        help="an existing Dask scheduler (default: start a local cluster on 127.0.0.1)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local cluster: worker processes, one thread each (default: the number of cores)",
    )
    parser.add_argument(
        "--save-models", action="store_true", help="keep every trained model in SWEEP/models/"
    )
    parser.set_defaults(func=run)
    return parser


def run(args) -> int:
    import logging
    import sys

    import distributed  # noqa: F401  (configures its loggers on import: quieten them after)

    from analysis.sweep import SweepSettings, run_sweep, sweep_grid
    from avhead.errors import ConfigError

    level = logging.DEBUG if getattr(args, "verbose", 0) >= 2 else logging.WARNING
    logging.getLogger("distributed").setLevel(level)

    if args.scheduler is not None and args.workers is not None:
        raise ConfigError("--workers sizes the local cluster; it cannot be used with --scheduler")
    points = sweep_grid(args.states, args.mixtures, args.context, args.covariance)
    floor = {} if args.covariance_floor is None else {"covariance_floor": args.covariance_floor}
    settings = SweepSettings(
        methods=tuple(args.methods),
        init=args.init,
        n_iter=args.n_iter,
        random_state=args.seed,
        **floor,
    )
    report = run_sweep(
        args.corpus,
        points,
        args.output,
        settings=settings,
        scheduler=args.scheduler,
        n_workers=args.workers,
        save_models=args.save_models,
    )
    print(report.summary())
    for key, error in sorted(report.failed.items()):
        print(f"avhead: warning: {key} failed: {error}", file=sys.stderr)
    return 1 if report.failed else 0
