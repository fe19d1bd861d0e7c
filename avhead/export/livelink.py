"""ARKit weights per frame as a Live Link Face CSV (Epic's iOS app's recordings) and as JSON.

The CSV has Live Link Face's 63 columns::

    Timecode,BlendShapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,HeadPitch,HeadRoll,
    LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll

``Timecode`` is ``HH:MM:SS:FF.fff`` (FF the frame within the second at the export frame rate,
.fff the fraction of a frame, always .000 here), ``BlendShapeCount`` is 61 (the value columns
that follow), the 52 blendshapes are ARKit's (:data:`avhead.retarget.arkit.ARKIT_NAMES`, in
PascalCase, values 0-1), head angles are radians (0 when not known), the eye angles 0.

The JSON (``format`` "avhead-arkit-weights", version 1) holds the frame rate, the 52 names in
camelCase, the weights ``(n_frames, 52)``, the head angles and the solver's report.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from avhead._atomic import atomic_path
from avhead.errors import ConfigError
from avhead.retarget.arkit import ARKIT_NAMES

__all__ = [
    "LIVE_LINK_FACE_COLUMNS",
    "HEAD_ANGLES",
    "EYE_ANGLES",
    "WEIGHTS_FORMAT",
    "full_weights",
    "timecode",
    "write_live_link_csv",
    "read_live_link_csv",
    "write_weights_json",
    "read_weights_json",
]

HEAD_ANGLES = ("HeadYaw", "HeadPitch", "HeadRoll")
EYE_ANGLES = (
    "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll"
)  # fmt: skip
#: Live Link Face's CSV header.
LIVE_LINK_FACE_COLUMNS: tuple[str, ...] = (
    "Timecode",
    "BlendShapeCount",
    *(n[0].upper() + n[1:] for n in ARKIT_NAMES),
    *HEAD_ANGLES,
    *EYE_ANGLES,
)
WEIGHTS_FORMAT = "avhead-arkit-weights"
WEIGHTS_VERSION = 1


def full_weights(weights: np.ndarray, names) -> np.ndarray:
    """``(n_frames, 52)`` in ARKit order from weights of some of the names (others 0).

    Parameters
    ----------
    weights : ndarray, shape (n_frames, len(names))
        Weights of the named blendshapes.
    names : sequence of str
        ARKit blendshape names of the columns.

    Returns
    -------
    ndarray, shape (n_frames, 52)
        The weights in ARKit order.

    Raises
    ------
    ConfigError
        If the shape is wrong or a name is not an ARKit name.
    """
    weights = np.asarray(weights, dtype=float)
    names = list(names)
    if weights.ndim != 2 or weights.shape[1] != len(names):
        raise ConfigError(
            f"expected weights of shape (n_frames, {len(names)}), got {weights.shape}"
        )
    unknown = [n for n in names if n not in ARKIT_NAMES]
    if unknown:
        raise ConfigError(f"not ARKit blendshape names: {', '.join(unknown)}")
    out = np.zeros((len(weights), len(ARKIT_NAMES)))
    for j, n in enumerate(names):
        out[:, ARKIT_NAMES.index(n)] = weights[:, j]
    return out


def timecode(frame: int, fps: float) -> str:
    """Live Link Face's ``HH:MM:SS:FF.fff`` for frame ``frame`` at ``fps``.

    Parameters
    ----------
    frame : int
        Frame index.
    fps : float
        Frame rate, in frames per second.

    Returns
    -------
    str
        The timecode.
    """
    t = frame / fps
    seconds = math.floor(t + 1e-9)
    f = (t - seconds) * fps
    ff = math.floor(f + 1e-6)
    frac = max(0, round((f - ff) * 1000))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h:02d}:{m:02d}:{s:02d}:{ff:02d}.{frac:03d}"


def _check(weights, fps, head_rotation):
    weights = np.asarray(weights, dtype=float)
    if weights.ndim != 2 or weights.shape[1] != len(ARKIT_NAMES) or not len(weights):
        raise ConfigError(
            f"expected weights of shape (n_frames, {len(ARKIT_NAMES)}), got {weights.shape}"
        )
    if not (np.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps must be a positive number, got {fps!r}")
    if head_rotation is None:
        head_rotation = np.zeros((len(weights), 3))
    head_rotation = np.asarray(head_rotation, dtype=float)
    if head_rotation.shape != (len(weights), 3):
        raise ConfigError(
            f"expected head angles of shape ({len(weights)}, 3) (yaw, pitch, roll), "
            f"got {head_rotation.shape}"
        )
    return weights, head_rotation


def write_live_link_csv(path, weights, *, fps: float, head_rotation=None) -> Path:
    """Write ``weights`` ``(n_frames, 52)`` (ARKit order) as a Live Link Face CSV, atomically.

    ``head_rotation`` is ``(n_frames, 3)``: yaw, pitch, roll in radians (default 0).

    Parameters
    ----------
    path : str or Path
        The CSV file.
    weights : ndarray, shape (n_frames, 52)
        Blendshape weights, ARKit order (clipped to [0, 1] on writing).
    fps : float
        Frame rate, in frames per second.
    head_rotation : ndarray, shape (n_frames, 3), optional
        Yaw, pitch, roll in radians; default 0.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ConfigError
        If ``weights`` is not (n_frames >= 1, 52), ``fps`` is not positive, or
        ``head_rotation`` has the wrong shape.
    """
    weights, head_rotation = _check(weights, fps, head_rotation)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(LIVE_LINK_FACE_COLUMNS)
    count = len(ARKIT_NAMES) + len(HEAD_ANGLES) + len(EYE_ANGLES)
    for k, (w, r) in enumerate(zip(weights, head_rotation, strict=True)):
        writer.writerow(
            [timecode(k, fps), count]
            + [f"{x:.6f}" for x in np.clip(w, 0, 1)]
            + [f"{x:.6f}" for x in r]
            + ["0.000000"] * len(EYE_ANGLES)
        )
    path = Path(path)
    with atomic_path(path, suffix=".csv") as tmp:
        Path(tmp).write_text(buf.getvalue(), encoding="utf-8")
    return path


def read_live_link_csv(path) -> dict:
    """Read a Live Link Face CSV; the header must hold the 52 ARKit names.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    dict
        ``{"timecode": [...], "weights": (n, 52) ARKit order, "head_rotation": (n, 3),
        "columns": header}``.

    Raises
    ------
    ConfigError
        If the file cannot be read, its header lacks columns, or a row is malformed.
    """
    path = Path(path)
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read Live Link Face CSV {path}: {exc}") from exc
    if len(rows) < 2:
        raise ConfigError(f"{path}: expected a header and at least one frame")
    header = [h.strip() for h in rows[0]]
    if header[:2] != ["Timecode", "BlendShapeCount"]:
        raise ConfigError(
            f"{path}: expected the header to start with Timecode,BlendShapeCount, got "
            f"{','.join(header[:2])}"
        )
    missing = [c for c in LIVE_LINK_FACE_COLUMNS if c not in header]
    if missing:
        raise ConfigError(f"{path}: the header lacks {', '.join(missing)}")
    cols = [header.index(c) for c in LIVE_LINK_FACE_COLUMNS[2 : 2 + len(ARKIT_NAMES)]]
    hcols = [header.index(c) for c in HEAD_ANGLES]
    times, weights, head = [], [], []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ConfigError(
                f"{path}, line {line}: expected {len(header)} fields, found {len(row)}"
            )
        try:
            weights.append([float(row[c]) for c in cols])
            head.append([float(row[c]) for c in hcols])
        except ValueError:
            raise ConfigError(f"{path}, line {line}: expected numbers") from None
        times.append(row[0])
    return {
        "timecode": times,
        "weights": np.asarray(weights),
        "head_rotation": np.asarray(head),
        "columns": header,
    }


def write_weights_json(
    path, weights, *, fps: float, head_rotation=None, report: dict | None = None
) -> Path:
    """Write the weights ``(n_frames, 52)`` as JSON (see the module docstring), atomically.

    Parameters
    ----------
    path : str or Path
        The JSON file.
    weights : ndarray, shape (n_frames, 52)
        Blendshape weights, ARKit order (clipped to [0, 1] on writing).
    fps : float
        Frame rate, in frames per second.
    head_rotation : ndarray, shape (n_frames, 3), optional
        Yaw, pitch, roll in radians; default 0.
    report : dict, optional
        The solver's report, stored as ``solver``.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ConfigError
        If ``weights`` is not (n_frames >= 1, 52), ``fps`` is not positive, or
        ``head_rotation`` has the wrong shape.
    """
    weights, head_rotation = _check(weights, fps, head_rotation)
    doc = {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "fps": float(fps),
        "n_frames": len(weights),
        "names": list(ARKIT_NAMES),
        "weights": [[round(float(x), 6) for x in w] for w in np.clip(weights, 0, 1)],
        "head_rotation": {
            "names": ["yaw", "pitch", "roll"],
            "units": "radians",
            "values": [[round(float(x), 6) for x in r] for r in head_rotation],
        },
        "solver": report or {},
    }
    path = Path(path)
    with atomic_path(path, suffix=".json") as tmp:
        Path(tmp).write_text(json.dumps(doc) + "\n", encoding="utf-8")
    return path


def read_weights_json(path) -> dict:
    """Read :func:`write_weights_json`'s file: the document with ``weights`` as an array.

    Parameters
    ----------
    path : str or Path
        The JSON file.

    Returns
    -------
    dict
        The document (``fps``, ``names``, ``weights`` as an ndarray of shape (n_frames, 52),
        ``head_rotation``, ``solver``...).

    Raises
    ------
    ConfigError
        If the file cannot be read or has another format or version.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read ARKit weights {path}: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != WEIGHTS_FORMAT:
        raise ConfigError(f"{path}: expected format {WEIGHTS_FORMAT!r}")
    if doc.get("version") != WEIGHTS_VERSION:
        raise ConfigError(
            f"{path}: version {doc.get('version')!r} is not supported (expected {WEIGHTS_VERSION})"
        )
    doc["weights"] = np.asarray(doc["weights"], dtype=float)
    return doc
