"""Interpolation (section 5.2) and the rules for everything the face triangles do not cover.

Every head vertex gets a row of weights over the Candide-3 vertices; the head's displacement is
``d = W @ D`` for Candide-3 displacements ``D`` (n_candide, 3). The rows come from:

**Inside the face region** (a skin vertex whose 2D parameter lies in a Candide-3 triangle formed
by the control points' parameters, see :func:`locate`):

* ``paper`` (eqs. 4-5): ``v = Z γ`` with ``γ = Z⁻¹ v``, Z the 3x3 matrix whose columns are the
  triangle's three control points in head coordinates; the displacement is ``Σ γ_j d_j``. It
  reproduces rotations about the head's origin, but not translations unless ``Σ γ = 1``, and
  it is ill-conditioned where a triangle's plane passes near the origin.
* ``barycentric``: the displacements are interpolated with the UV barycentric weights ``b``:
  exact at control points, continuous across triangle edges, exact for translations; with
  ``rigid_compensation`` (default) the residual of the skull's rigid motion is interpolated
  instead, ``d(x) = A(x) + Σ b_j (d_j - A(c_j))``, where ``A`` is the affine motion of four
  Candide-3 vertices no animation unit moves (forehead, nose, jaw angles): rigid motions of
  Candide-3 are then reproduced exactly, and animation units (which leave A = 0) are unchanged.

A 2D parameter inside a triangle counts only if the vertex is near the triangle in 3D (within
half its longest side of the barycentric point), on the surface (geodesically within 1.5 of its
longest side from one of its control points) and faces the same way (normals less than 90
degrees apart): this rejects other UV islands, the back of the head in a frontal projection,
inner lips and the inside of the mouth; a vertex on the edge of a horizontal slit (a lip at a
closed mouth) is only inside triangles on its own side.

**Outside** (neck, back of head, inner lips, UV seams, the mouth cavity): a skin vertex takes the
row of the nearest inside vertex along the surface (multi-source Dijkstra), times
``fade(g / R)``, ``g`` the geodesic distance, ``R = fade_radius`` x Candide-3's face height,
``fade(t) = 1 - 3t² + 2t³`` on [0, 1] and 0 beyond (smooth at both ends). Skin that no path
reaches uses the nearest reached vertex in 3D and the 3D distance.

**Other parts** (all interpolation rules):

* ``eyes``, ``upper_teeth``: rigid with the skull, ``d(x) = A(x)``;
* ``lower_teeth``, ``tongue``: follow the jaw, ``d(x) = A(x) + f(x) Σ w_j (d_j - A(c_j))`` over
  the Candide-3 vertices the jaw unit (AUV11) moves, ``w_j ∝ 1 / (|x - c_j|² + h²)`` normalised,
  ``h`` = 0.1 face heights (the jaw's translation near the vertex); ``f`` is 1 in front (the
  incisors) and falls linearly to 0 at the depth of the jaw's angle (Candide-3 vertices 30 and
  63), as a jaw turning about its hinge moves the molars less;
* ``other``: the row of the nearest skin vertex (eyelashes follow the lids, a beard the jaw).
"""

from __future__ import annotations

import itertools
import logging

import numpy as np

from avhead.errors import CalibrationError
from avhead.face.head import Head

__all__ = ["affine_frame", "affine_rows", "locate", "triangle_uvs", "fade", "idw_rows"]

_log = logging.getLogger(__name__)


def fade(t: np.ndarray) -> np.ndarray:
    """1 at 0, 0 from 1 on, smooth (zero slope) at both ends: ``1 - 3t² + 2t³``.

    Parameters
    ----------
    t : array_like
        Normalised distance.

    Returns
    -------
    ndarray
        The fade factor in [0, 1], same shape as ``t``.
    """
    t = np.clip(np.asarray(t, dtype=float), 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)


def affine_frame(points: np.ndarray, still: np.ndarray) -> np.ndarray:
    """Four of the ``still`` Candide-3 vertices spanning the largest tetrahedron (greedy).

    Parameters
    ----------
    points : ndarray, shape (n_candide, 3)
        Candide-3 vertices.
    still : ndarray of int
        Indices of the vertices no animation unit moves (:func:`still_vertices`).

    Returns
    -------
    ndarray of int, shape (4,)
        The chosen vertex indices.

    Raises
    ------
    CalibrationError
        If there are fewer than 4 still vertices or they are coplanar.
    """
    p = points[still]
    if len(still) < 4:
        raise CalibrationError(
            f"need at least 4 Candide-3 vertices that no animation unit moves, got {len(still)}"
        )
    d = np.linalg.norm(p[:, None] - p[None], axis=2)
    i, j = np.unravel_index(np.argmax(d), d.shape)
    line = p[j] - p[i]
    off = p - p[i]
    k = int(np.argmax(np.linalg.norm(np.cross(off, line), axis=1)))
    normal = np.cross(line, p[k] - p[i])
    m = int(np.argmax(np.abs(off @ normal)))
    chosen = still[[i, j, k, m]]
    vol = abs(np.linalg.det(np.stack([p[j] - p[i], p[k] - p[i], p[m] - p[i]])))
    if vol < 1e-12 * float(np.ptp(p)) ** 3:
        raise CalibrationError("the still Candide-3 vertices are coplanar: no affine frame")
    return chosen


def affine_rows(x: np.ndarray, points: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Weights over the four ``frame`` vertices of the affine map they define, at points ``x``.

    For any affine motion of the frame vertices (displacements ``D[frame]``), ``rows @
    D[frame]`` is that motion's displacement at ``x``. Shape ``(len(x), 4)``.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        The points.
    points : ndarray, shape (n_candide, 3)
        Candide-3 vertices.
    frame : ndarray of int, shape (4,)
        The frame vertices (:func:`affine_frame`).

    Returns
    -------
    ndarray, shape (n, 4)
        The weights (each row sums to 1).
    """
    c = np.concatenate([points[frame], np.ones((4, 1))], axis=1)  # (4, 4)
    xh = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    return np.linalg.solve(c.T, xh.T).T


def idw_rows(x: np.ndarray, anchors: np.ndarray, h: float) -> np.ndarray:
    """Normalised inverse-square-distance weights of ``anchors`` at ``x``, ``(len(x), k)``.

    Parameters
    ----------
    x : ndarray, shape (n, 3)
        The points.
    anchors : ndarray, shape (k, 3)
        The anchor positions.
    h : float
        Smoothing length added to the distances (weights ``1 / (d² + h²)``), in head units.

    Returns
    -------
    ndarray, shape (n, k)
        The weights (each row sums to 1).
    """
    d2 = ((x[:, None, :] - anchors[None]) ** 2).sum(-1)
    w = 1.0 / (d2 + h * h)
    return w / w.sum(1, keepdims=True)


def triangle_uvs(
    head: Head, control: np.ndarray, faces: np.ndarray, uv: np.ndarray, reference: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Parameters of each Candide-3 triangle's control points, and whether it can interpolate.

    A control point on a UV seam has one parameter per side; each triangle takes the
    combination with the smallest UV perimeter. A triangle is dropped if its parameters are
    degenerate, folded (its orientation relative to the same triangle in ``reference``,
    Candide-3's own frontal (x, y) coordinates, differs from the majority's: Candide-3's
    triangles are not consistently oriented), or stretched more than 4x (either way) relative to
    the median parameter-to-3D scale (it spans a seam).

    Parameters
    ----------
    head : Head
        The head.
    control : ndarray of int, shape (n_candide,)
        Welded head vertex of each Candide-3 vertex.
    faces : ndarray of int, shape (n_faces, 3)
        Candide-3's triangles.
    uv : ndarray, shape (n_vertices, 2)
        Per stacked vertex 2D parameter (NaN where none).
    reference : ndarray, shape (n_candide, 2)
        Candide-3's own frontal (x, y) coordinates.

    Returns
    -------
    tri_uv : ndarray, shape (n_faces, 3, 2)
        The parameters of each triangle's corners (NaN where unknown).
    tri_ok : ndarray of bool, shape (n_faces,)
        Whether each triangle can interpolate.

    Raises
    ------
    CalibrationError
        If no triangle has a usable parameterisation.
    """
    members: dict[int, list[np.ndarray]] = {}
    ok_uv = np.isfinite(uv[:, 0])
    for i in np.nonzero(ok_uv)[0]:
        members.setdefault(int(head.weld[i]), []).append(uv[i])
    out = np.full((len(faces), 3, 2), np.nan)
    valid = np.zeros(len(faces), dtype=bool)
    for f, tri in enumerate(faces):
        opts = [members.get(int(control[v]), []) for v in tri]
        if any(len(o) == 0 for o in opts):
            continue
        best, best_p = None, np.inf
        for combo in itertools.product(*[_unique_rows(o) for o in opts]):
            c = np.array(combo)
            per = sum(np.linalg.norm(c[a] - c[(a + 1) % 3]) for a in range(3))
            if per < best_p:
                best, best_p = c, per
        out[f] = best
        valid[f] = True
    pos = head.welded_vertices
    p3 = pos[control[faces]]
    area3 = 0.5 * np.linalg.norm(np.cross(p3[:, 1] - p3[:, 0], p3[:, 2] - p3[:, 0]), axis=1)
    e1, e2 = out[:, 1] - out[:, 0], out[:, 2] - out[:, 0]
    area2 = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    good = valid & (np.abs(area2) > 1e-14) & (area3 > 0)
    if not good.any():
        raise CalibrationError("no Candide-3 triangle has a usable 2D parameterisation on the head")
    r = reference[faces]
    r1, r2 = r[:, 1] - r[:, 0], r[:, 2] - r[:, 0]
    ref_area = 0.5 * (r1[:, 0] * r2[:, 1] - r1[:, 1] * r2[:, 0])
    relative = np.sign(area2) * np.sign(ref_area)
    sign = np.sign(np.median(relative[good]))
    scale = np.sqrt(np.abs(area2) / np.maximum(area3, 1e-30))
    med = np.median(scale[good & (relative == sign)])
    good &= (relative == sign) & (scale < 4 * med) & (scale > med / 4)
    return out, good


def _unique_rows(rows: list[np.ndarray]) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for r in rows:
        if not any(np.allclose(r, o, atol=1e-9) for o in out):
            out.append(r)
    return out


def locate(
    head: Head,
    uv: np.ndarray,
    tri_uv: np.ndarray,
    tri_ok: np.ndarray,
    tri_xyz: np.ndarray,
    control_geodesic: np.ndarray,
    face_control_rows: np.ndarray,
    *,
    candidates: np.ndarray,
    normals: np.ndarray | None = None,
    forward: np.ndarray | None = None,
    side: np.ndarray | None = None,
    up: np.ndarray | None = None,
    chunk: int = 4096,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Candide-3 triangle holding each welded skin vertex, with barycentric weights.

    Parameters
    ----------
    head : Head
        The head.
    uv : ndarray, shape (n_vertices, 2)
        Per stacked vertex 2D parameter (NaN where none).
    tri_uv : ndarray, shape (n_faces, 3, 2)
        The triangles' corner parameters, from :func:`triangle_uvs`.
    tri_ok : ndarray of bool, shape (n_faces,)
        The usable triangles, from :func:`triangle_uvs`.
    tri_xyz : ndarray, shape (n_faces, 3, 3)
        The triangles' control points in head coordinates.
    control_geodesic : ndarray, shape (n_active, n_welded)
        Geodesic distances from each control point (rows as ``face_control_rows``).
    face_control_rows : ndarray, shape (n_faces, 3)
        Row of ``control_geodesic`` for each triangle corner.
    candidates : ndarray of bool, shape (n_vertices,)
        Stacked vertices that may be inside (skin with a parameter).
    normals : ndarray, shape (n_welded, 3), optional
        Head normals; with ``forward``, a vertex facing away from the triangle (normals at more
        than 90 degrees: inner lips, the inside of the mouth) is not inside it.
    forward : ndarray, shape (3,), optional
        Candide-3's facing direction, which orients the triangles' normals.
    side : ndarray, shape (n_welded,), optional
        For vertices on a horizontal slit's edge (touching lips share their 2D parameters),
        +1 if the vertex's own triangles lie above it along ``up``, -1 below, 0 elsewhere: such
        a vertex is only inside triangles on its own side.
    up : ndarray, shape (3,), optional
        The up direction of ``side``.
    chunk : int
        Vertices processed at a time (bounds the memory); default 4096.

    Returns
    -------
    face : ndarray, shape (n_welded,)
        The triangle holding each welded vertex, -1 where outside.
    bary : ndarray, shape (n_welded, 3)
        Barycentric weights in that triangle.
    distance : ndarray, shape (n_welded,)
        3D distance to the barycentric point.
    """
    n_w = head.n_welded
    face_of = np.full(n_w, -1, dtype=np.int64)
    bary_of = np.zeros((n_w, 3))
    dist_of = np.full(n_w, np.inf)
    tris = np.nonzero(tri_ok)[0]
    if len(tris) == 0:
        return face_of, bary_of, dist_of
    a = tri_uv[tris, 0]
    v0 = tri_uv[tris, 1] - a
    v1 = tri_uv[tris, 2] - a
    det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    xyz = tri_xyz[tris]
    longest = np.max(np.linalg.norm(xyz - np.roll(xyz, 1, axis=1), axis=2), axis=1)  # (T,)
    tri_n = np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0])
    if forward is not None:
        tri_n = np.where((tri_n @ np.asarray(forward))[:, None] < 0, -tri_n, tri_n)
    tri_n /= np.maximum(np.linalg.norm(tri_n, axis=1, keepdims=True), 1e-20)
    idx = np.nonzero(candidates)[0]
    pos = head.vertices
    weld = head.weld
    for start in range(0, len(idx), chunk):
        sel = idx[start : start + chunk]
        p = uv[sel][:, None, :] - a[None]  # (n, T, 2)
        b1 = (p[..., 0] * v1[None, :, 1] - p[..., 1] * v1[None, :, 0]) / det[None]
        b2 = (v0[None, :, 0] * p[..., 1] - v0[None, :, 1] * p[..., 0]) / det[None]
        b0 = 1.0 - b1 - b2
        inside = (b0 >= -1e-9) & (b1 >= -1e-9) & (b2 >= -1e-9)
        rows, cols = np.nonzero(inside)
        if len(rows) == 0:
            continue
        bb = np.stack([b0[rows, cols], b1[rows, cols], b2[rows, cols]], 1)
        point = np.einsum("kj,kjc->kc", bb, xyz[cols])
        d3 = np.linalg.norm(pos[sel[rows]] - point, axis=1)
        w = weld[sel[rows]]
        geo = np.min(control_geodesic[face_control_rows[tris[cols]], w[:, None]], axis=1)
        ok = (d3 <= 0.5 * longest[cols]) & (geo <= 1.5 * longest[cols])
        if normals is not None and forward is not None:
            ok &= np.einsum("kc,kc->k", normals[w], tri_n[cols]) > 0.0
        if side is not None and up is not None:
            s_w = side[w]
            rel = (xyz[cols].mean(1) - pos[sel[rows]]) @ np.asarray(up)
            ok &= (s_w == 0) | (np.sign(rel) == s_w)
        rows, cols, bb, d3, w = rows[ok], cols[ok], bb[ok], d3[ok], w[ok]
        # keep, per welded vertex, the closest candidate (over triangles and stacked members)
        order = np.lexsort((d3, w))
        w_s, first = np.unique(w[order], return_index=True)
        pick = order[first]
        better = d3[pick] < dist_of[w_s]
        tgt = w_s[better]
        face_of[tgt] = tris[cols[pick[better]]]
        bary_of[tgt] = np.clip(bb[pick[better]], 0.0, 1.0)
        bary_of[tgt] /= bary_of[tgt].sum(1, keepdims=True)
        dist_of[tgt] = d3[pick[better]]
    return face_of, bary_of, dist_of
