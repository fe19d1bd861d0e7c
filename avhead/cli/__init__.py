"""The ``avhead`` command: one entry point, one sub-command per task.

The command is assembled from entry points: every package of the distribution registers its
own sub-commands in the ``avhead.commands`` entry-point group (``pyproject.toml``), each naming a
command module. avhead's own commands are listed here as well, so that the synthesis commands work
even from a source tree that was never installed; avhead never names the packages built on it.

Every command module defines ``add_parser(subparsers) -> argparse.ArgumentParser``, sets a
``func`` default that takes the parsed namespace and returns an exit code (or ``None`` for 0),
and may set ``HELP_ORDER`` (an int; ``avhead --help`` lists commands by it, in data-flow order)
and ``legacy_argv(args) -> args`` (rewrites a deprecated spelling of its arguments before
parsing, saying so on stderr).
Command modules keep their top-level imports light (argparse only) and import numerics inside
``run``. Errors derived from :class:`avhead.errors.AvheadError` become one line on stderr and
exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import sys
from collections.abc import Sequence

from avhead import __version__
from avhead._progress import set_quiet
from avhead.errors import AvheadError

__all__ = [
    "main",
    "build_parser",
    "commands",
    "CORE_COMMANDS",
    "ENTRY_POINT_GROUP",
    "common_options",
]

ENTRY_POINT_GROUP = "avhead.commands"

# avhead's own commands (name, module); the other packages' come from the entry points.
CORE_COMMANDS: tuple[tuple[str, str], ...] = (
    ("data", "avhead.cli.data"),
    ("features", "avhead.cli.features"),
    ("track", "avhead.cli.track"),
    ("recordings", "avhead.cli.recordings"),
    ("corpus", "avhead.cli.corpus"),
    ("train", "avhead.cli.train"),
    ("invert", "avhead.cli.invert"),
    ("fit", "avhead.cli.fit"),
    ("animate", "avhead.cli.animate"),
)


def commands() -> tuple[tuple[str, str], ...]:
    """Every sub-command as ``(name, module)``: avhead's own, then the registered ones.

    A registered name that repeats one of avhead's own is ignored (the core command wins).
    """
    from importlib.metadata import entry_points

    found = dict(CORE_COMMANDS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
    return tuple(found.items())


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


def _modules() -> dict[str, object]:
    return {name: importlib.import_module(module) for name, module in commands()}


def _rewrite_legacy(argv: list[str], modules: dict[str, object]) -> list[str]:
    """Let the command named in ``argv`` rewrite its deprecated spellings (``legacy_argv``)."""
    for i, word in enumerate(argv):
        if word.startswith("-"):
            continue  # a global option (-v, -q) before the command
        rewrite = getattr(modules.get(word), "legacy_argv", None)
        return argv[: i + 1] + list(rewrite(argv[i + 1 :])) if rewrite else argv
    return argv


def build_parser(modules: dict[str, object] | None = None) -> argparse.ArgumentParser:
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
    modules = _modules() if modules is None else modules
    # sorted() is stable: commands without an order keep their registration order, at the end.
    for module in sorted(modules.values(), key=lambda m: getattr(m, "HELP_ORDER", 1000)):
        module.add_parser(subparsers)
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
    modules = _modules()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(modules).parse_args(_rewrite_legacy(argv, modules))
    _configure_logging(args.verbose, args.quiet)
    set_quiet(args.quiet)
    try:
        code = args.func(args)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
    except BrokenPipeError:
        return _broken_pipe()
    except AvheadError as exc:
        return _error(" ".join(str(exc).split()))  # one line, whatever the exception text holds
    except OSError as exc:  # e.g. a read-only output folder, a full disk
        return _error(_os_error_text(exc))
    except KeyboardInterrupt:
        _finish_progress_bars()
        print("avhead: interrupted", file=sys.stderr)
        return 130
    return 0 if code is None else int(code)


def _error(message: str) -> int:
    _finish_progress_bars()
    print(f"avhead: error: {message}", file=sys.stderr)
    _log.debug("traceback", exc_info=True)
    return 2


def _os_error_text(exc: OSError) -> str:
    """One line for an operating-system error: what failed, on which path."""
    reason = exc.strerror or type(exc).__name__
    paths = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
    if not paths:
        return " ".join(f"{reason}: {exc}".split())
    hint = ""
    if isinstance(exc, PermissionError):
        hint = " (the folder or file is not writable by this user)"
    return f"{reason}: {' -> '.join(paths)}{hint}"


def _broken_pipe() -> int:
    """The reader of our output went away (``avhead ... | head``): stop quietly, like Unix tools."""
    import os

    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's final flush must not fail
    return 141  # 128 + SIGPIPE, what a shell reports for a tool killed by a closed pipe


def _finish_progress_bars() -> None:
    """Close open progress bars so that a message starts on a line of its own."""
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover - a dependency
        return
    for bar in list(getattr(tqdm, "_instances", ())):
        with contextlib.suppress(Exception):
            bar.close()  # ends the bar's line (or clears it when leave=False)
