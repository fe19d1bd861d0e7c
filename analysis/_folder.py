"""Writing a whole folder atomically: build it next to the target, then swap it in.

An interrupted or failed report leaves the previous report (or nothing) in place, never a
half-written one. An existing folder is only replaced when it holds the marker file a previous
report wrote (so ``-o ~`` cannot delete a home folder) or is empty.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from analysis.errors import AnalysisError

__all__ = ["atomic_folder"]


@contextlib.contextmanager
def atomic_folder(target: str | os.PathLike[str], *, marker: str) -> Iterator[Path]:
    """Yield an empty temporary folder; on success it replaces ``target``.

    Parameters
    ----------
    target : the folder to create or replace
    marker : a file name that every folder written this way contains (checked before replacing)
    """
    target = Path(target)
    if target.exists():
        if not target.is_dir():
            raise AnalysisError(f"output {target} exists and is not a folder")
        if any(target.iterdir()) and not (target / marker).is_file():
            raise AnalysisError(
                f"output folder {target} is not empty and holds no {marker}, so it is not a "
                "report this command wrote; choose another folder or empty it"
            )
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    try:
        yield tmp
        _publish_modes(tmp)
        if not (tmp / marker).is_file():
            raise AnalysisError(f"internal: the new folder for {target} lacks {marker}")
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            old.rmdir()
            os.replace(target, old)
        try:
            os.replace(tmp, target)
        except BaseException:
            if old is not None:
                os.replace(old, target)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _publish_modes(folder: Path) -> None:
    """Give the new folder and its files the modes a plain ``mkdir`` / ``open`` would (umask)."""
    umask = os.umask(0)
    os.umask(umask)
    folder.chmod(0o777 & ~umask)
    for path in folder.rglob("*"):
        path.chmod((0o777 if path.is_dir() else 0o666) & ~umask)
