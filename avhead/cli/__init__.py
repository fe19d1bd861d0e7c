"""The ``avhead`` command: one entry point, one sub-command per task.

This module is the composition root of the three import packages: it knows each command's
module *by name* and imports it only to build the parser, so the library modules of
:mod:`avhead` never import :mod:`perceptual` or :mod:`analysis`. Command modules keep their
top-level imports light (argparse only) and import numerics inside ``run``.

Every command module defines ``add_parser(subparsers) -> argparse.ArgumentParser`` and sets a
``func`` default that takes the parsed namespace and returns an exit code (or ``None`` for 0).
Errors derived from :class:`avhead.errors.AvheadError` become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from avhead import __version__
from avhead._progress import set_quiet
from avhead.errors import AvheadError

__all__ = ["main", "build_parser", "COMMANDS", "common_options"]

# (sub-command, module) in the order ``avhead --help`` lists them.
COMMANDS: tuple[tuple[str, str], ...] = (
    ("data", "avhead.cli.data"),
    ("features", "avhead.cli.features"),
    ("track", "avhead.cli.track"),
    ("corpus", "avhead.cli.corpus"),
    ("train", "avhead.cli.train"),
    ("invert", "avhead.cli.invert"),
    ("evaluate", "analysis.cli.evaluate"),
    ("sweep", "analysis.cli.sweep"),
    ("fit", "avhead.cli.fit"),
    ("animate", "avhead.cli.animate"),
    ("report", "analysis.cli.report"),
    ("check", "analysis.cli.check"),
    ("observe", "analysis.cli.observe"),
    ("protocol", "perceptual.cli.protocol"),
    ("stimuli", "perceptual.cli.stimuli"),
    ("experiment", "perceptual.cli.experiment"),
    ("demo", "analysis.cli.demo"),
)

_log = logging.getLogger("avhead")


def common_options() -> argparse.ArgumentParser:
    """Options every sub-command accepts after its name too (``avhead train -v ...``)."""
    parent = argparse.ArgumentParser(add_help=False)
    group = parent.add_argument_group("output")
    group.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=argparse.SUPPRESS,
        help="more log output (-vv for debug)",
    )
    group.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        default=argparse.SUPPRESS,
        help="only errors; no progress bars",
    )
    return parent


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="avhead",
        description=(
            "Speech-driven animation of generic 3D heads and the tools to test their "
            "intelligibility (Terissi et al., ICME 2011)."
        ),
        epilog="Run 'avhead COMMAND --help' for the options of a command.",
    )
    parser.add_argument("--version", action="version", version=f"avhead {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)"
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true", default=False, help="only errors; no progress bars"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for _name, module_name in COMMANDS:
        importlib.import_module(module_name).add_parser(subparsers)
    return parser


def _configure_logging(verbose: int, quiet: bool) -> None:
    level = (
        logging.ERROR if quiet else (logging.WARNING, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    )
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    # Third-party libraries stay quiet unless -vv.
    for noisy in ("numba", "matplotlib", "PIL", "trimesh", "distributed", "asyncio", "urllib3"):
        logging.getLogger(noisy).setLevel(logging.DEBUG if verbose >= 2 else logging.WARNING)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``avhead`` command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _configure_logging(args.verbose, args.quiet)
    set_quiet(args.quiet)
    try:
        code = args.func(args)
    except AvheadError as exc:
        message = " ".join(str(exc).split())  # one line, whatever the exception text holds
        print(f"avhead: error: {message}", file=sys.stderr)
        _log.debug("traceback", exc_info=True)
        return 2
    except KeyboardInterrupt:
        print("avhead: interrupted", file=sys.stderr)
        return 130
    return 0 if code is None else int(code)
