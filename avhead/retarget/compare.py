"""Measurements of a rig: rigid-motion invariance, and agreement with an artist's blendshape.

* :func:`rigid_motion_error` moves Candide-3 rigidly and measures how far the retargeted head is
  from the rigidly moved head (the paper claims its rule "takes into account rigid rotations
  and translations");
* :func:`jaw_open_fit` compares the retargeted Candide-3 jaw drop with ICT-FaceKit's artist-made
  ``jawOpen`` blendshape: the best scalar multiple ``s`` of the retargeted displacement, and the
  residual ``|s R - J| / |J|`` over the face's vertices (OBJ vertices 0-9408), 0 for a perfect
  match up to scale and 1 for no motion at all.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from avhead.candide import rotation_matrix
from avhead.errors import DataError

__all__ = ["rigid_motion_error", "jaw_open_fit", "displacement_fit", "ICT_FACE_VERTICES"]

#: ICT-FaceKit's "Face" geometry: OBJ vertices 0-9408 (its README).
ICT_FACE_VERTICES = range(9409)


def rigid_motion_error(
    rig, *, rotation=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0), roles=("skin",)
) -> dict:
    """Distance between ``rig.deform(moved Candide-3)`` and the rigidly moved head.

    The rotation (radians, about Candide-3's centroid) and translation (head units) move
    Candide-3; errors are in Candide-3 face heights, over the vertices of parts with ``roles``.

    Parameters
    ----------
    rig : Rig
        The retargeting rig.
    rotation : sequence of float
        ``(rx, ry, rz)``, in radians; default none.
    translation : sequence of float
        ``(tx, ty, tz)``, in head units; default none.
    roles : sequence of str
        Roles of the parts whose vertices are compared; default ``("skin",)``.

    Returns
    -------
    dict
        ``{"max", "rms"}``: the largest and RMS vertex error, in Candide-3 face heights.
    """
    center = rig.candide_rest.mean(0)
    rot = rotation_matrix(*rotation)

    def move(p):
        return (p - center) @ rot.T + center + np.asarray(translation, dtype=float)

    got = rig.deform(move(rig.candide_rest))
    want = move(rig.rest)
    mask = rig.head.role_mask(*roles)
    err = np.linalg.norm(got - want, axis=1)[mask]
    face = float(np.ptp(rig.candide_rest[:, 1]))
    return {"max": float(err.max()) / face, "rms": float(np.sqrt(np.mean(err**2))) / face}


def jaw_open_fit(
    rig,
    deltas_path: str | Path,
    *,
    unit: str = "AUV11",
    value: float = 1.0,
    face_vertices=ICT_FACE_VERTICES,
    blendshape: str = "jawOpen",
) -> dict:
    """Best scalar fit of the retargeted ``unit`` displacement to an ICT-FaceKit blendshape.

    The head must be ICT-FaceKit's neutral mesh (vertices are matched to the deltas'
    ``neutral`` by position).

    Parameters
    ----------
    rig : Rig
        The retargeting rig (of ICT-FaceKit's head).
    deltas_path : str or Path
        ICT-FaceKit's blendshape deltas ``.npz``.
    unit : str
        The Candide-3 unit; default ``"AUV11"`` (jaw drop).
    value : float
        Its value; default 1.
    face_vertices : sequence of int
        ICT-FaceKit vertex indices compared; default the face region.
    blendshape : str
        The blendshape fitted to; default ``"jawOpen"``.

    Returns
    -------
    dict
        ``{"scale", "relative_error", "correlation", "n_vertices"}``.

    Raises
    ------
    DataError
        If the deltas cannot be read, lack ``blendshape``, or do not fit the rig's head.
    """
    from scipy.spatial import cKDTree

    path = Path(deltas_path)
    try:
        with np.load(path) as data:
            neutral = np.asarray(data["neutral"], dtype=float)
            names = [str(n) for n in data["expression_names"]]
            if blendshape not in names:
                raise DataError(f"{path}: no blendshape {blendshape!r} (has {', '.join(names)})")
            target = np.asarray(data["expression_deltas"][names.index(blendshape)], dtype=float)
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"cannot read blendshape deltas {path}: {exc}") from exc
    dist, welded = cKDTree(rig.head.welded_vertices).query(neutral)
    extent = float(np.ptp(neutral, axis=0).max())
    if np.max(dist) > 1e-4 * extent:
        raise DataError(
            f"{path}: the rig's head is not this model's neutral mesh (a vertex is "
            f"{np.max(dist):.3g} away from the nearest head vertex)"
        )
    values = np.zeros(1)
    values[0] = value
    d = rig.displacement(values, [unit])
    first = np.zeros(rig.head.n_welded, dtype=int)
    first[rig.head.weld[::-1]] = np.arange(rig.head.n_vertices)[::-1]
    idx = np.asarray(list(face_vertices))
    r = d[first[welded[idx]]].ravel()
    j = target[idx].ravel()
    denom = float(r @ r)
    scale = float(r @ j) / denom if denom > 0 else 0.0
    error = float(np.linalg.norm(scale * r - j) / np.linalg.norm(j))
    corr = float(np.corrcoef(r, j)[0, 1]) if denom > 0 else 0.0
    return {"scale": scale, "relative_error": error, "correlation": corr, "n_vertices": len(idx)}


def displacement_fit(displacement: np.ndarray, target: np.ndarray, mask: np.ndarray) -> dict:
    """Best scalar fit ``s`` of a head displacement to a target displacement (a blendshape).

    Over the vertices in ``mask``; as :func:`jaw_open_fit`, for any drive of any head whose
    blendshape is known on its own vertices.

    Parameters
    ----------
    displacement : ndarray, shape (n, 3)
        The head displacement d.
    target : ndarray, shape (n, 3)
        The target displacement t (an artist's blendshape).
    mask : ndarray of bool, shape (n,)
        The vertices compared.

    Returns
    -------
    dict
        ``{"scale", "relative_error": |s d - t| / |t|, "correlation", "n_vertices"}``.
    """
    r = np.asarray(displacement, dtype=float)[mask].ravel()
    j = np.asarray(target, dtype=float)[mask].ravel()
    denom = float(r @ r)
    scale = float(r @ j) / denom if denom > 0 else 0.0
    error = float(np.linalg.norm(scale * r - j) / np.linalg.norm(j))
    corr = float(np.corrcoef(r, j)[0, 1]) if denom > 0 else 0.0
    return {
        "scale": scale,
        "relative_error": error,
        "correlation": corr,
        "n_vertices": int(np.count_nonzero(mask)),
    }
