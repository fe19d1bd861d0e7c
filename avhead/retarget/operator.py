"""Assembling the sparse operator from Candide-3 displacements to head displacements.

See :mod:`avhead.retarget.weights` for the rules; this module applies them to a prepared head
and returns a ``scipy.sparse.csr_matrix`` of shape ``(head.n_vertices, candide.n_vertices)``.
Rows are computed once per welded vertex and copied to its stacked members, so vertices split
by UV seams or parts always move together.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from avhead.candide import Candide
from avhead.errors import CalibrationError
from avhead.face.calibration import Calibration, candide_vertices
from avhead.face.head import Head
from avhead.face.mouth import surface_graph
from avhead.retarget.projection import project_candide
from avhead.retarget.weights import (
    affine_frame,
    affine_rows,
    fade,
    idw_rows,
    locate,
    triangle_uvs,
)

__all__ = [
    "build_operator",
    "parameterisation",
    "still_vertices",
    "jaw_vertices",
    "REGION_STILL",
    "REGION_FACE",
    "REGION_FADED",
    "REGION_PART",
]

#: Per welded vertex, which rule drives it (``Rig.region``): skin beyond the fade radius
#: (rigid with the skull), skin inside a Candide-3 triangle, skin outside the triangles with a
#: faded displacement, a vertex of a non-skin part.
REGION_STILL, REGION_FACE, REGION_FADED, REGION_PART = 0, 1, 2, 3

_log = logging.getLogger(__name__)


def still_vertices(candide: Candide) -> np.ndarray:
    """Candide-3 vertices used by a triangle that no animation unit moves.

    Parameters
    ----------
    candide : Candide
        The face model.

    Returns
    -------
    ndarray of int
        The vertex indices, sorted.
    """
    moved = np.zeros(candide.n_vertices, dtype=bool)
    for unit in candide.animation_units:
        moved[unit.vertices[np.abs(unit.deltas).sum(1) > 0]] = True
    used = np.zeros(candide.n_vertices, dtype=bool)
    used[candide.faces.ravel()] = True
    return np.nonzero(used & ~moved)[0]


def hinge_factor(x: np.ndarray, points: np.ndarray, jaw: np.ndarray, calibration) -> np.ndarray:
    """How much of the jaw's motion a point behind the lips takes: 1 from the jaw vertices'
    mean depth forwards, falling linearly to 0 at the depth of the jaw's angle (Candide-3's
    outline vertices 30 and 63, about where the jaw turns up towards its hinge)."""
    forward = calibration.pose.matrix[:, 2]
    front = float(np.mean(points[jaw] @ forward))
    back = float(np.mean(points[[30, 63]] @ forward))
    if front - back <= 0:
        return np.ones(len(x))
    return np.clip((x @ forward - back) / (front - back), 0.0, 1.0)


def jaw_vertices(candide: Candide, unit: str = "AUV11") -> np.ndarray:
    """Candide-3 vertices moved by the jaw-drop unit.

    Parameters
    ----------
    candide : Candide
        The face model.
    unit : str
        The jaw-drop unit; default ``"AUV11"``.

    Returns
    -------
    ndarray of int
        The vertex indices, sorted.

    Raises
    ------
    ConfigError
        If Candide-3 has no unit ``unit``.
    """
    u = candide.animation_units[candide.unit_index(unit)]
    return np.unique(u.vertices[np.abs(u.deltas).sum(1) > 0])


def _driven_mask(head: Head) -> np.ndarray:
    """Stacked vertices of skin parts from the file (not generated)."""
    mask = np.zeros(head.n_vertices, dtype=bool)
    for k, p in enumerate(head.parts):
        if p.role == "skin" and p.material != "generated":
            mask[head.offsets[k] : head.offsets[k + 1]] = True
    return mask


def parameterisation(
    head: Head, calibration: Calibration, candide: Candide
) -> tuple[np.ndarray, str]:
    """Per stacked vertex 2D parameter (NaN where none) and the source used.

    ``texture``: the texture coordinates of the skin parts. ``frontal`` (heads without UVs):
    the first two coordinates in Candide-3's frame, ``R^T (x - t) / s``, i.e. a projection
    onto Candide-3's image plane.

    Parameters
    ----------
    head : Head
        The head.
    calibration : Calibration
        Its ``options["uv_source"]`` is ``"texture"``, ``"frontal"`` or ``"auto"``.
    candide : Candide
        The face model.

    Returns
    -------
    uv : ndarray, shape (n_vertices, 2)
        The parameter of every stacked vertex (NaN off the driven skin).
    source : {"texture", "frontal"}
        The source used.

    Raises
    ------
    CalibrationError
        If ``uv_source`` is ``"texture"`` and a skin part has no UVs.
    """
    source = str(calibration.options["uv_source"])
    driven = _driven_mask(head)
    has_uv = all(
        p.uv is not None for p in head.parts if p.role == "skin" and p.material != "generated"
    )
    if source == "auto":
        source = "texture" if has_uv else "frontal"
    uv = np.full((head.n_vertices, 2), np.nan)
    if source == "texture":
        if not has_uv:
            missing = [p.name for p in head.parts if p.role == "skin" and p.uv is None]
            raise CalibrationError(
                f"{head.source}: uv_source 'texture' needs UVs, but skin parts "
                f"{', '.join(map(repr, missing))} have none (use 'frontal' or 'auto')"
            )
        for k, p in enumerate(head.parts):
            if p.role == "skin" and p.uv is not None and p.material != "generated":
                uv[head.offsets[k] : head.offsets[k + 1]] = p.uv
        uv = _main_island(head, uv, candide_vertices(calibration, candide))
    else:
        pose = calibration.pose
        local = (head.vertices - np.asarray(pose.translation)) @ pose.matrix / pose.scale
        uv[driven] = local[driven, :2]
    return uv, source


def uv_islands(head: Head, uv: np.ndarray) -> np.ndarray:
    """Island label of every stacked vertex with a parameter (-1 elsewhere): connected
    components of the stacked (unwelded) triangles, whose vertices are split at UV seams."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    ok = np.isfinite(uv[:, 0])
    faces = head.faces[ok[head.faces].all(1)]
    n = head.n_vertices
    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    labels = connected_components(graph, directed=False)[1]
    return np.where(ok, labels, -1)


def _main_island(head: Head, uv: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Keep the parameters of the UV island holding most of Candide-3's nearest head vertices
    (a face spread over several islands cannot be interpolated across them)."""
    from scipy.spatial import cKDTree

    labels = uv_islands(head, uv)
    ok = labels >= 0
    if not ok.any():
        return uv
    idx = np.nonzero(ok)[0]
    _, nn = cKDTree(head.vertices[idx]).query(points)
    votes = np.bincount(labels[idx[nn]])
    main = int(np.argmax(votes))
    out = uv.copy()
    out[labels != main] = np.nan
    return out


def _front_faces(head: Head, uv: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """Stacked faces with a parameter at every corner whose normal has a positive component
    along ``forward``."""
    tri = head.vertices[head.faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return np.isfinite(uv[head.faces, 0]).all(1) & (normal @ np.asarray(forward) > 0)


@dataclass(frozen=True)
class _Rows:
    """Sparse rows of Candide-3 weights: vertex ``ids[i]`` takes ``vals[i]`` of ``cols[i]``."""

    ids: np.ndarray  # (n,)
    cols: np.ndarray  # (n, 3) Candide-3 vertex ids
    vals: np.ndarray  # (n, 3)


def build_operator(head: Head, calibration: Calibration, candide: Candide):
    """The retargeting operator from Candide-3's vertices to the head's, with its report.

    In four steps: project Candide-3 onto the head (:func:`_project`); drive the skin inside the
    control triangles (:func:`_interior_rows`) and fade that motion over the skin outside
    (:func:`_faded_rows`), with the rigid-motion compensation (:func:`_skin_operator`); then
    the disconnected parts (:func:`_part_operators`).

    Parameters
    ----------
    head : Head
        The (prepared) head.
    calibration : Calibration
        Places Candide-3 on the head; its options choose the interpolation rule.
    candide : Candide
        The face model.

    Returns
    -------
    operator : scipy.sparse.csr_matrix, shape (n_vertices, n_candide)
        Head vertices as linear combinations of Candide-3's vertices.
    control : ndarray, shape (n_candide,)
        The projection's control vertices.
    region : ndarray of int8, shape (n_welded,)
        ``REGION_STILL``, ``REGION_FACE``, ``REGION_FADED`` or ``REGION_PART`` per welded vertex.
    report : dict
        JSON-ready statistics (rule, projection, triangles, vertex counts, fade radius...).

    Raises
    ------
    CalibrationError
        If the calibration's options cannot be applied to the head (e.g. no UVs for
        ``uv_source="texture"``).
    """
    opts = calibration.options
    rule = str(opts["interpolation"])
    compensate = rule == "barycentric" and bool(opts.get("rigid_compensation", True))
    points = candide_vertices(calibration, candide)
    face_height = calibration.pose.scale * float(np.ptp(candide.vertices[:, 1]))
    uv, uv_source = parameterisation(head, calibration, candide)
    projection, face_graph = _project(head, calibration, candide, points, uv)
    interior, tri_ok, paper_stats = _interior_rows(
        head, calibration, candide, projection, uv, face_graph, rule=rule
    )
    skin_w = np.zeros(head.n_welded, dtype=bool)
    skin_w[head.weld[head.role_mask("skin")]] = True
    radius = float(opts["fade_radius"]) * face_height
    faded, rest_ids = _faded_rows(head, interior, skin_w, radius=radius)
    frame = affine_frame(points, still_vertices(candide))
    skin_op = _skin_operator(head, interior, faded, rest_ids, points, frame, compensate)
    welded_op, role_members = _part_operators(
        head, skin_op, skin_w, points, frame, candide, calibration, face_height
    )
    operator = welded_op[head.weld].tocsr()

    region = np.zeros(head.n_welded, dtype=np.int8)  # REGION_STILL
    region[faded.ids] = REGION_FADED
    region[interior.ids] = REGION_FACE
    for ids in role_members.values():
        region[ids] = REGION_PART
    report = {
        "interpolation": rule,
        "rigid_compensation": compensate,
        "uv_source": uv_source,
        "projection": projection.report,
        "triangles_used": int(tri_ok.sum()),
        "triangles_dropped": [int(f) for f in np.nonzero(~tri_ok)[0]],
        "welded_vertices": int(head.n_welded),
        "inside": len(interior.ids),
        "outside_faded": len(faded.ids),
        "outside_still": len(rest_ids),
        "fade_radius": radius,
        "parts": {role: len(ids) for role, ids in role_members.items()},
        "affine_frame": [int(v) for v in frame],
        "operator_nnz": int(operator.nnz),
    }
    if paper_stats:
        report["paper_rule"] = paper_stats
    return operator, projection.control, region, report


def _project(head: Head, calibration: Calibration, candide: Candide, points, uv):
    """Candide-3's vertices projected onto the head, and the face-front surface graph."""
    opts = calibration.options
    # Geodesics that check the projection run over the face's front: triangles of the UV island
    # that face Candide-3's forward direction. A mouth socket or inner mouth (other island, or
    # facing inwards) would otherwise join the lips behind the mouth.
    front = _front_faces(head, uv, calibration.pose.matrix[:, 2])
    face_graph = surface_graph(head, face_mask=front)
    projection = project_candide(
        head,
        points,
        candide.faces,
        face_graph,
        candidates=int(opts["candidates"]),
        geodesic_ratio=float(opts["geodesic_ratio"]),
        allowed=np.isfinite(uv[:, 0]),
        forward=calibration.pose.matrix[:, 2],
        up=calibration.pose.matrix[:, 1],
    )
    return projection, face_graph


def _interior_rows(head, calibration, candide, projection, uv, face_graph, *, rule: str):
    """Rows of the skin inside the control triangles (and of the control points themselves).

    Returns the rows, the mask of usable Candide-3 triangles and, for the paper's rule, the
    statistics of its coefficients (eq. 5).
    """
    from scipy.sparse.csgraph import dijkstra

    from avhead.retarget.projection import slit_side, welded_normals

    faces = candide.faces
    control, active = projection.control, projection.active
    pos = head.welded_vertices
    tri_xyz = pos[control[faces]]
    longest = np.max(np.linalg.norm(tri_xyz - np.roll(tri_xyz, 1, axis=1), axis=2), axis=1)
    limit = 1.6 * float(longest.max())
    row_of = np.full(candide.n_vertices, -1, dtype=np.int64)
    row_of[active] = np.arange(len(active))
    geo = dijkstra(face_graph, indices=control[active], limit=limit)
    tri_uv, tri_ok = triangle_uvs(head, control, faces, uv, candide.vertices[:, :2])
    up = calibration.pose.matrix[:, 1]
    param_faces = head.role_mask("skin")[head.faces].all(1) & np.isfinite(uv[head.faces, 0]).all(1)
    face_of, bary, _dist3 = locate(
        head,
        uv,
        tri_uv,
        tri_ok,
        tri_xyz,
        geo,
        row_of[faces],
        candidates=_driven_mask(head) & np.isfinite(uv[:, 0]),
        normals=welded_normals(head),
        forward=calibration.pose.matrix[:, 2],
        side=slit_side(pos, head.welded_faces[param_faces], up),
        up=up,
    )
    is_control = np.zeros(head.n_welded, dtype=bool)
    is_control[control[active]] = True
    inside = np.nonzero((face_of >= 0) & ~is_control)[0]
    if len(inside) == 0:
        raise CalibrationError(f"{head.source}: no skin vertex lies in a Candide-3 triangle")
    cols = faces[face_of[inside]]  # (n_in, 3) Candide vertex ids
    paper_stats = None
    if rule == "paper":
        z = tri_xyz[face_of[inside]]  # (n_in, 3 corners, 3 coords)
        zmat = np.transpose(z, (0, 2, 1))  # columns are control points
        cond = np.linalg.cond(zmat)
        vals = np.linalg.solve(zmat, pos[inside][:, :, None])[:, :, 0]
        paper_stats = {
            "max_abs_gamma": float(np.max(np.abs(vals))),
            "max_abs_gamma_sum_minus_1": float(np.max(np.abs(vals.sum(1) - 1.0))),
            "median_condition_number": float(np.median(cond)),
            "max_condition_number": float(np.max(cond)),
        }
    else:
        vals = bary[inside]
    # control points follow their Candide-3 vertex exactly, whatever triangles they are in
    rows = _Rows(
        ids=np.concatenate([inside, control[active]]),
        cols=np.concatenate([cols, np.repeat(active[:, None], 3, axis=1)]),
        vals=np.concatenate([vals, np.tile([1.0, 0.0, 0.0], (len(active), 1))]),
    )
    return rows, tri_ok, paper_stats


def _faded_rows(head, interior: _Rows, skin_w, *, radius: float):
    """The skin outside: the nearest inside vertex's row (along the surface), faded to nothing
    at ``radius``. Returns those rows and the skin vertices left still."""
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    pos = head.welded_vertices
    inside = interior.ids
    is_inside = np.zeros(head.n_welded, dtype=bool)
    is_inside[inside] = True
    dist, _pred, sources = dijkstra(
        surface_graph(head),
        indices=inside,
        min_only=True,
        return_predecessors=True,
        limit=radius,
    )
    outside = np.nonzero(skin_w & ~is_inside)[0]
    reached = outside[np.isfinite(dist[outside]) & (sources[outside] >= 0)]
    unreached = np.setdiff1d(outside, reached)
    slot = np.full(head.n_welded, -1, dtype=np.int64)
    slot[inside] = np.arange(len(inside))
    src = slot[sources[reached]]
    f_reached = fade(dist[reached] / radius)
    keep = f_reached > 0
    reached, src, f_reached = reached[keep], src[keep], f_reached[keep]
    # vertices beyond the fade radius (or not reachable along the skin): no residual motion
    rest_ids = np.setdiff1d(outside, reached)
    if len(unreached):
        # skin that no surface path reaches within the radius: nearest inside vertex in 3D
        d3, nn = cKDTree(pos[inside]).query(pos[unreached])
        f3 = fade(d3 / radius)
        near = f3 > 0
        far_3d = unreached[near]
        reached = np.concatenate([reached, far_3d])
        src = np.concatenate([src, nn[near]])
        f_reached = np.concatenate([f_reached, f3[near]])
        rest_ids = np.setdiff1d(rest_ids, far_3d)
    faded = _Rows(
        ids=reached, cols=interior.cols[src], vals=interior.vals[src] * f_reached[:, None]
    )
    return faded, rest_ids


def _skin_operator(head, interior: _Rows, faded: _Rows, rest_ids, points, frame, compensate):
    """The skin's rows as one sparse matrix, with the rigid-motion compensation."""
    import scipy.sparse as sp

    n_w, n_c = head.n_welded, len(points)
    res_rows = np.concatenate([interior.ids, faded.ids])
    res_cols = np.concatenate([interior.cols, faded.cols])
    res_vals = np.concatenate([interior.vals, faded.vals])
    rows_list, cols_list, vals_list = [res_rows.repeat(3)], [res_cols.ravel()], [res_vals.ravel()]
    if compensate:
        alpha_c = affine_rows(points, points, frame)  # (n_c, 4)
        skin_ids = np.concatenate([res_rows, rest_ids])
        corr = affine_rows(head.welded_vertices[skin_ids], points, frame)
        corr[: len(res_rows)] -= np.einsum("kj,kjf->kf", res_vals, alpha_c[res_cols])
        rows_list.append(skin_ids.repeat(4))
        cols_list.append(np.tile(frame, len(skin_ids)))
        vals_list.append(corr.ravel())
    skin_op = sp.csr_matrix(
        (np.concatenate(vals_list), (np.concatenate(rows_list), np.concatenate(cols_list))),
        shape=(n_w, n_c),
    )
    skin_op.sum_duplicates()
    return skin_op


def _part_operators(head, skin_op, skin_w, points, frame, candide, calibration, face_height):
    """The whole welded operator: the skin's rows and those of the disconnected parts (eyes and
    upper teeth rigid with the head, lower teeth and tongue with the jaw, anything else as its
    nearest skin vertex). Returns it and the parts' vertices by role."""
    import scipy.sparse as sp
    from scipy.spatial import cKDTree

    n_w, n_c = head.n_welded, len(points)
    pos = head.welded_vertices
    role_of = head.vertex_role.astype(str)
    jaw = jaw_vertices(candide)
    h = 0.1 * face_height
    alpha_c = affine_rows(points, points, frame)
    role_members: dict[str, np.ndarray] = {}
    for role in ("eyes", "upper_teeth", "lower_teeth", "tongue", "other"):
        ids = np.unique(head.weld[role_of == role])
        role_members[role] = ids[~skin_w[ids]]
    n_roles = np.zeros(n_w)
    for ids in role_members.values():
        n_roles[ids] += 1
    welded_op = skin_op.multiply(skin_w[:, None]).tocsr()
    for role, ids in role_members.items():
        if len(ids) == 0:
            continue
        x = pos[ids]
        if role in ("eyes", "upper_teeth"):
            vals = affine_rows(x, points, frame)
            cols = np.tile(frame, (len(ids), 1))
            block = sp.csr_matrix((vals.ravel(), (ids.repeat(4), cols.ravel())), shape=(n_w, n_c))
        elif role in ("lower_teeth", "tongue"):
            w = idw_rows(x, points[jaw], h) * hinge_factor(x, points, jaw, calibration)[:, None]
            corr = affine_rows(x, points, frame) - w @ alpha_c[jaw]
            rows = np.concatenate([ids.repeat(len(jaw)), ids.repeat(4)])
            cols = np.concatenate([np.tile(jaw, len(ids)), np.tile(frame, len(ids))])
            block = sp.csr_matrix(
                (np.concatenate([w.ravel(), corr.ravel()]), (rows, cols)), shape=(n_w, n_c)
            )
        else:  # other: the nearest skin vertex's row
            skin_ids = np.nonzero(skin_w)[0]
            _, nn = cKDTree(pos[skin_ids]).query(x)
            sel = skin_op[skin_ids[nn]].tocoo()
            block = sp.csr_matrix((sel.data, (ids[sel.row], sel.col)), shape=(n_w, n_c))
        welded_op = welded_op + block
    if np.any(n_roles > 1):
        scale = np.where(n_roles > 1, 1.0 / np.maximum(n_roles, 1), 1.0)
        scale[skin_w] = 1.0
        welded_op = sp.diags(scale) @ welded_op
    welded_op = welded_op.tocsr()
    welded_op.eliminate_zeros()
    return welded_op, role_members
