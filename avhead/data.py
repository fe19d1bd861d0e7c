"""Where avhead finds its reference data.

The data folder is the environment variable ``AVHEAD_DATA`` (a folder laid out like the
project's ``shared/data``), else a per-user cache (``~/.cache/avhead/data`` on Linux).
"""

from __future__ import annotations

import os
from pathlib import Path

from avhead.errors import DataError

__all__ = ["DATA_ENV", "data_dir", "data_path"]

DATA_ENV = "AVHEAD_DATA"


def data_dir() -> Path:
    """The data folder: ``$AVHEAD_DATA`` if set, else the per-user cache folder."""
    env = os.environ.get(DATA_ENV)
    if env:
        return Path(env).expanduser().resolve()
    import pooch

    return Path(pooch.os_cache("avhead")) / "data"


def data_path(relpath: str, *, must_exist: bool = True) -> Path:
    """Absolute path of a reference file given its path relative to the data folder."""
    path = data_dir() / relpath
    if must_exist and not path.exists():
        raise DataError(
            f"reference file {relpath!r} not found in the data folder {data_dir()} "
            f"(set {DATA_ENV} to a folder laid out like shared/data, or run 'avhead data fetch')"
        )
    return path
