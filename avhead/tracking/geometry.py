"""The tracked Candide-3 geometry: state vector -> projected vertices, with analytic Jacobian.

The state is ``b = (rx, ry, rz, scale, tx, ty, α_1 … α_k)``: rotations in radians (the
convention of :func:`avhead.candide.rotation_matrix`), scale in pixels per model unit,
translation in pixels (the image position of the model origin) and the values of the tracked
animation units. Vertices are ``g = ḡ + Sσ + A_k α`` with the person's shape parameters σ
fixed, projected by weak perspective (:func:`avhead.candide.weak_perspective`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from avhead.candide import Candide, rotation_matrix

__all__ = ["N_POSE", "POSE_NAMES", "FaceGeometry", "rotation_derivatives"]

POSE_NAMES: tuple[str, ...] = ("rx", "ry", "rz", "scale", "tx", "ty")
N_POSE = len(POSE_NAMES)


def rotation_derivatives(rx: float, ry: float, rz: float) -> tuple[np.ndarray, ...]:
    """``R`` and its partial derivatives ``dR/drx, dR/dry, dR/drz`` (each (3, 3)).

    Parameters
    ----------
    rx, ry, rz : float
        Rotation angles about x, y and z, in radians (R = Rz Ry Rx).

    Returns
    -------
    R, dR_drx, dR_dry, dR_drz : ndarray, shape (3, 3)
        The rotation matrix and its three partial derivatives.
    """
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    r_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    r_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    d_x = np.array([[0, 0, 0], [0, -sx, -cx], [0, cx, -sx]])
    d_y = np.array([[-sy, 0, cy], [0, 0, 0], [-cy, 0, -sy]])
    d_z = np.array([[-sz, -cz, 0], [cz, -sz, 0], [0, 0, 0]])
    return r_z @ r_y @ r_x, r_z @ r_y @ d_x, r_z @ d_y @ r_x, d_z @ r_y @ r_x


class FaceGeometry:
    """Candide-3 with fixed shape parameters and a chosen set of animation units.

    Parameters
    ----------
    candide : Candide
    unit_names : sequence of str
        The animation units in the state (after the 6 pose parameters).
    shape_params : ndarray, shape (n_shape_units,), optional
        The person's shape parameters σ (default zeros).
    """

    def __init__(
        self,
        candide: Candide,
        unit_names: Sequence[str],
        shape_params: np.ndarray | None = None,
    ):
        self.candide = candide
        self.unit_names = tuple(unit_names)
        n_shape = len(candide.shape_units)
        self.shape_params = (
            np.zeros(n_shape) if shape_params is None else np.asarray(shape_params, float)
        )
        self.base = candide.shape(shape_params=self.shape_params)  # (V, 3)
        self.basis = candide.basis(self.unit_names)  # (V, 3, k)

    @property
    def n_params(self) -> int:
        return N_POSE + len(self.unit_names)

    def vertices(self, b: np.ndarray) -> np.ndarray:
        """Model-space vertices ``ḡ + Sσ + A_k α``, shape (n_vertices, 3)."""
        return self.base + self.basis @ np.asarray(b[N_POSE:], dtype=float)

    def project(self, b: np.ndarray) -> np.ndarray:
        """Image positions of the vertices, shape (n_vertices, 2)."""
        b = np.asarray(b, dtype=float)
        rotated = self.vertices(b) @ rotation_matrix(*b[:3]).T
        out = np.empty((rotated.shape[0], 2))
        out[:, 0] = b[4] + b[3] * rotated[:, 0]
        out[:, 1] = b[5] - b[3] * rotated[:, 1]
        return out

    def depth(self, b: np.ndarray) -> np.ndarray:
        """z of the rotated vertices (larger is nearer the camera), shape (n_vertices,)."""
        b = np.asarray(b, dtype=float)
        return self.vertices(b) @ rotation_matrix(*b[:3])[2]

    def project_jacobian(self, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Projected vertices (V, 2) and their Jacobian ``d(u, v)/db``, shape (V, 2, n_params)."""
        b = np.asarray(b, dtype=float)
        g = self.vertices(b)
        rot, d_rx, d_ry, d_rz = rotation_derivatives(*b[:3])
        s = b[3]
        rotated = g @ rot.T
        n_v = g.shape[0]
        jac = np.zeros((n_v, 2, self.n_params))
        for i, d_rot in enumerate((d_rx, d_ry, d_rz)):
            dg = g @ d_rot.T
            jac[:, 0, i] = s * dg[:, 0]
            jac[:, 1, i] = -s * dg[:, 1]
        jac[:, 0, 3] = rotated[:, 0]
        jac[:, 1, 3] = -rotated[:, 1]
        jac[:, 0, 4] = 1.0
        jac[:, 1, 5] = 1.0
        if self.unit_names:
            moved = np.einsum("ij,vjk->vik", rot, self.basis)  # (V, 3, k)
            jac[:, 0, N_POSE:] = s * moved[:, 0]
            jac[:, 1, N_POSE:] = -s * moved[:, 1]
        uv = np.empty((n_v, 2))
        uv[:, 0] = b[4] + s * rotated[:, 0]
        uv[:, 1] = b[5] - s * rotated[:, 1]
        return uv, jac
