"""The parsed meshes of a head file, cached: :func:`avhead.face.head.load_head` then neither
imports trimesh for the file (0.65 s here) nor parses it again (0.1 s for a GLB, 0.8 s for
ict-facekit's OBJ, whose teeth are also split again).

An entry is keyed by the head file's SHA-256, the name, size and modification time of every
other file in its folder (an OBJ's MTL and texture images, a glTF's buffers), the format
version and avhead's version; any change there makes a new entry. Entries are versioned
``.npz`` archives (:mod:`avhead._npzfile`, no pickling) written atomically, so an interrupted
write or a damaged entry is ignored and parsed anew, never read half.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from avhead.errors import HeadError

__all__ = ["cached_parts", "cache_dir", "CACHE_ENV"]

_log = logging.getLogger(__name__)

CACHE_ENV = "AVHEAD_CACHE"
FORMAT = "avhead-head-parts"
VERSION = 1
_OPTIONAL = ("uv", "texture", "weld")


def cache_dir() -> Path:
    """Where avhead caches derived data: ``$AVHEAD_CACHE`` or the user cache folder.

    Returns
    -------
    Path
        The folder (not created here).
    """
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    import platformdirs  # what pooch.os_cache uses (pooch itself takes 0.2 s to import)

    return Path(platformdirs.user_cache_dir("avhead"))


def _key(path: Path, sha256: str, variant) -> str:
    from avhead import __version__

    siblings = []
    for other in sorted(path.parent.iterdir()):
        if other == path or not other.is_file():
            continue
        stat = other.stat()
        siblings.append((other.name, stat.st_size, stat.st_mtime_ns))
    text = json.dumps([FORMAT, VERSION, __version__, path.name, sha256, siblings, variant])
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def cached_parts(
    path: Path,
    sha256: str,
    parse: Callable[[Path], list],
    *,
    part_type: type,
    variant: object = None,
) -> list:
    """The parts ``parse(path)`` returns, from the cache when an entry for this file exists.

    Parameters
    ----------
    path : Path
        The head file.
    sha256 : str
        Its SHA-256 (hex).
    parse : callable
        ``parse(path) -> list of Part``, called when there is no usable entry; its result is
        stored.
    part_type : type
        The part class (:class:`avhead.face.head.Part`) an entry is read back into.
    variant : JSON-serialisable, optional
        Whatever else ``parse`` depends on (roles, the up axis): part of the key.

    Returns
    -------
    list of Part
        The parts, equal to what ``parse`` returns.
    """
    from avhead._npzfile import read_npz

    entry = cache_dir() / "heads" / f"{_key(path, sha256, variant)}.npz"
    if entry.is_file():
        try:
            header, arrays = read_npz(
                entry, fmt=FORMAT, version=VERSION, error=HeadError, what="cached head"
            )
            return _parts_from(header, arrays, part_type)
        except (HeadError, KeyError, ValueError, OSError) as exc:
            _log.info("ignoring the cached head %s: %s", entry, exc)
    parts = parse(path)
    try:
        _store(entry, parts)
    except OSError as exc:  # a read-only cache still animates, only slower
        _log.info("cannot cache the parsed head in %s: %s", entry, exc)
    return parts


def _store(entry: Path, parts: list) -> None:
    from avhead._npzfile import write_npz

    meta, arrays = [], {}
    for i, p in enumerate(parts):
        meta.append(
            {
                "name": p.name,
                "role": p.role,
                "color": list(p.color),
                "material": p.material,
                "present": [k for k in _OPTIONAL if getattr(p, k) is not None],
            }
        )
        for key in ("vertices", "faces", "normals", *_OPTIONAL):
            value = getattr(p, key)
            if value is not None:
                arrays[f"{i}_{key}"] = value
    write_npz(entry, fmt=FORMAT, version=VERSION, header={"parts": meta}, arrays=arrays)


def _parts_from(header: dict, arrays: dict, part_type: type) -> list:
    parts = []
    for i, m in enumerate(header["parts"]):
        optional = {k: (arrays[f"{i}_{k}"] if k in m["present"] else None) for k in _OPTIONAL}
        parts.append(
            part_type(
                name=str(m["name"]),
                role=str(m["role"]),
                vertices=np.asarray(arrays[f"{i}_vertices"], dtype=float),
                faces=np.asarray(arrays[f"{i}_faces"], dtype=np.int64),
                normals=np.asarray(arrays[f"{i}_normals"], dtype=float),
                color=tuple(float(c) for c in m["color"]),
                material=m["material"],
                **optional,
            )
        )
    return parts
