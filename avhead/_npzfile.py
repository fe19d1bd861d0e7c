"""Versioned array files: an ``.npz`` archive whose ``header`` entry is a JSON document.

The header names the format and its version, so a reader can tell a foreign, a newer or a
corrupted file from a good one and say which it is. Arrays are stored without pickling and
read with ``allow_pickle=False``. Writes are atomic (see :mod:`avhead._atomic`).
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from avhead._atomic import atomic_open
from avhead.errors import AvheadError

__all__ = ["write_npz", "read_npz"]

HEADER_KEY = "header"


def write_npz(
    path: str | Path, *, fmt: str, version: int, header: Mapping[str, Any], arrays: Mapping
) -> None:
    """Write ``arrays`` and a JSON ``header`` (with ``format`` and ``version``) atomically."""
    doc = {"format": fmt, "version": int(version), **header}
    text = json.dumps(doc, sort_keys=True, allow_nan=False)
    payload = {HEADER_KEY: np.array(text)}
    for key, value in arrays.items():
        if key == HEADER_KEY:
            raise ValueError(f"array name {HEADER_KEY!r} is reserved")
        payload[key] = np.asarray(value)
    with atomic_open(path, "wb") as fh:
        np.savez(fh, **payload)


def read_npz(
    path: str | Path,
    *,
    fmt: str,
    version: int,
    error: type[AvheadError],
    what: str,
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a file written by :func:`write_npz`; returns ``(header, arrays)``.

    Raises ``error`` naming the file when it is missing, not an npz archive, truncated, of
    another format or of another version.
    """
    path = Path(path)
    if path.is_dir():
        raise error(f"{what} file {path} is a folder, not a {what} file")
    if not path.is_file():
        raise error(f"{what} file {path} does not exist")
    try:
        npz = np.load(path, allow_pickle=False)
        if not hasattr(npz, "files"):  # a bare .npy array, not an archive
            arrays = None
        else:
            with npz:
                arrays = {key: npz[key] for key in npz.files}
    except ValueError as exc:
        if "pickle" in str(exc):  # numpy suggests allow_pickle=True: never for a user's file
            raise error(
                f"{path} is not a readable {what} file: not a numpy archive (avhead never "
                "loads pickled data)"
            ) from None
        raise error(f"{path} is not a readable {what} file ({type(exc).__name__}: {exc})") from exc
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise error(f"{path} is not a readable {what} file ({type(exc).__name__}: {exc})") from exc
    if arrays is None:
        raise error(f"{path} is not a {what} file: it holds a single numpy array")
    raw = arrays.pop(HEADER_KEY, None)
    if raw is None or raw.dtype.kind != "U" or raw.shape != ():
        raise error(f"{path} is not a {what} file: it has no JSON header")
    try:
        header = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise error(f"{path}: the {what} header is not valid JSON ({exc})") from exc
    if not isinstance(header, dict) or header.get("format") != fmt:
        found = header.get("format") if isinstance(header, dict) else header
        raise error(f"{path}: expected a file of format {fmt!r}, found {found!r}")
    if header.get("version") != version:
        raise error(
            f"{path}: expected {what} format version {version}, found {header.get('version')!r}"
            " (written by another avhead version; retrain or convert it)"
        )
    return header, arrays
