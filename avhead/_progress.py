"""Progress bars that the CLI's ``--quiet`` switches off (tqdm on stderr)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

__all__ = ["progress", "set_quiet", "is_quiet"]

T = TypeVar("T")
_QUIET = False


def set_quiet(quiet: bool) -> None:
    global _QUIET
    _QUIET = bool(quiet)


def is_quiet() -> bool:
    return _QUIET


def progress(
    iterable: Iterable[T] | None = None,
    *,
    desc: str = "",
    total: int | None = None,
    unit: str = "it",
    unit_scale: bool = False,
    leave: bool = True,
) -> Iterator[T]:
    """Wrap ``iterable`` in a tqdm bar unless progress output is disabled.

    Without ``iterable`` it returns a bar to ``update()`` by hand (a disabled one when quiet).
    ``unit_scale`` shows large counts with SI prefixes (e.g. ``unit="B"`` gives kB, MB).
    """
    from tqdm.auto import tqdm

    return tqdm(
        iterable,
        desc=desc,
        total=total,
        unit=unit,
        unit_scale=unit_scale,
        leave=leave,
        disable=_QUIET,
        dynamic_ncols=True,
    )
