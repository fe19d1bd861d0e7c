"""The calibration being edited in ``avhead fit`` (the paper's Fig. 3), without Qt.

The window itself is :mod:`avhead.face.fit_window`; this module holds what it edits and shows,
so that it can be tested and reused without a display: the slider layout (pose offsets around
an anchor pose, scale, the 14 shape units), the edit itself (:class:`CalibrationEdit`) and the
fast unique nearest-vertex projection the window redraws on every slider move.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from avhead.candide import Candide, Pose
from avhead.face.calibration import Calibration

__all__ = ["CalibrationEdit", "fast_projection", "POSE_SLIDERS", "SHAPE_RANGE", "SLIDER_STEPS"]

SLIDER_STEPS = 1000
# name, label, range (min, max) of the offset or value
POSE_SLIDERS = (
    ("rx", "pitch (deg)", (-45.0, 45.0)),
    ("ry", "yaw (deg)", (-45.0, 45.0)),
    ("rz", "roll (deg)", (-45.0, 45.0)),
    ("scale", "scale (log2)", (-1.0, 1.0)),
    ("tx", "x (face heights)", (-0.5, 0.5)),
    ("ty", "y (face heights)", (-0.5, 0.5)),
    ("tz", "z (face heights)", (-0.5, 0.5)),
)
SHAPE_RANGE = (-2.0, 2.0)


def fast_projection(head, points: np.ndarray, used: np.ndarray, *, candidates: int = 8):
    """Optimal unique nearest-vertex assignment of ``points[used]`` to skin vertices.

    No geodesic repair: fast enough to redraw on every slider move.

    Parameters
    ----------
    head : Head
        The head.
    points : ndarray, shape (n_candide, 3)
        Candide-3 vertices in head coordinates.
    used : ndarray of int, shape (k,)
        The vertices to assign.
    candidates : int
        Nearest skin vertices considered for each; default 8.

    Returns
    -------
    ndarray, shape (k, 3)
        The positions of the assigned skin vertices.
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial import cKDTree

    skin = np.unique(head.welded_faces[head.role_mask("skin")[head.faces].all(1)])
    pos = head.welded_vertices[skin]
    k = min(candidates, len(skin))
    dist, idx = cKDTree(pos).query(points[used], k=k)
    dist = dist.reshape(len(used), k)
    idx = idx.reshape(len(used), k)
    cols, inverse = np.unique(idx, return_inverse=True)
    cost = np.full((len(used), len(cols)), 1e9)
    cost[np.repeat(np.arange(len(used)), k), inverse.ravel()] = dist.ravel()
    r, c = linear_sum_assignment(cost)
    out = np.empty((len(used), 3))
    out[r] = pos[cols[c]]
    return out


class CalibrationEdit:
    """The calibration being edited: an anchor pose plus slider offsets, and shape units.

    Parameters
    ----------
    calibration : Calibration
        The calibration to edit (its pose is the anchor).
    candide : Candide
        The face model.
    """

    def __init__(self, calibration: Calibration, candide: Candide):
        self.candide = candide
        self.set_calibration(calibration)

    def set_calibration(self, calibration: Calibration) -> None:
        self.calibration = calibration
        self.loaded = calibration
        self.anchor = calibration.pose
        self.offsets = {name: 0.0 for name, _l, _r in POSE_SLIDERS}

    @property
    def face_height(self) -> float:
        return self.anchor.scale * float(np.ptp(self.candide.vertices[:, 1]))

    def pose(self) -> Pose:
        o = self.offsets
        if not any(o.values()):
            return self.anchor
        rot = np.radians([o["rx"], o["ry"], o["rz"]])
        rotation = tuple(float(a + b) for a, b in zip(self.anchor.rotation, rot, strict=True))
        h = self.face_height
        translation = tuple(
            float(t + h * o[k])
            for t, k in zip(self.anchor.translation, ("tx", "ty", "tz"), strict=True)
        )
        return Pose(
            rotation=rotation, scale=self.anchor.scale * 2.0 ** o["scale"], translation=translation
        )

    def current(self) -> Calibration:
        """The edited calibration (the loaded one, untouched, if nothing was changed)."""
        if not any(self.offsets.values()) and self.calibration is self.loaded:
            return self.loaded
        fit = {k: v for k, v in self.calibration.fit.items() if k == "landmarks"}
        fit["method"] = "manual"
        return replace(self.calibration, pose=self.pose(), fit=fit)
