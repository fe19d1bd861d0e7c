"""Projection (section 5.1): every Candide-3 vertex to exactly one vertex of the target head.

1. **Optimal unique assignment.** For each Candide-3 vertex used by a triangle, its
   ``candidates`` nearest skin vertices (3D) are candidates; ``linear_sum_assignment`` picks the
   assignment with the least total distance in which no head vertex is used twice (the paper's
   greedy nearest-unused rule depends on the visiting order; the optimum does not). Vertices on a
   UV seam cost a little more, so control points sit inside UV islands when they can; a head
   vertex facing away from the Candide-3 vertex's normal, or lying on the other side of a
   horizontal slit (its triangles above where the Candide-3 vertex's are below, or the reverse,
   see :func:`fan_vectors`), costs much more.
2. **Geodesic check.** For every Candide-3 edge, the geodesic distance on the head's skin
   (Dijkstra on the welded mesh, ``scipy.sparse.csgraph``) between the two assigned vertices is
   compared with the edge's 3D length: an edge longer than ``geodesic_ratio`` times that (plus two
   mesh edges of slack) is a *jump*, typically a vertex of the upper lip assigned to the lower
   lip across a closed mouth.
3. **Repair.** The Candide-3 vertex with the most jumping edges is re-assigned to the free
   candidate (among its ``4 * candidates`` nearest) with the fewest jumps, then the nearest; this
   repeats until no jump is left or no re-assignment removes one.

Candide-3 vertices used by no triangle (the WFM file's duplicated midline vertices 4, 35-39,
41-43) are not control points: they would pin head vertices that their moving twins pull on.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from avhead.errors import CalibrationError
from avhead.face.head import Head

__all__ = [
    "Projection",
    "project_candide",
    "candide_edges",
    "control_candidates",
    "candide_normals",
    "fan_vectors",
    "slit_side",
]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class Projection:
    """Result of the projection of Candide-3 onto a head.

    ``report`` says what was checked and repaired.

    Parameters
    ----------
    control : ndarray of int, shape (n_candide,)
        ``control[j]`` is the welded head vertex of Candide-3 vertex ``j`` (-1 for vertices
        used by no triangle).
    report : dict
        JSON-ready account of the checks and repairs.
    """

    control: np.ndarray  # (n_candide,) int
    report: dict = field(default_factory=dict)

    @property
    def active(self) -> np.ndarray:
        return np.nonzero(self.control >= 0)[0]


def candide_edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges of Candide-3's triangles, shape ``(k, 2)``.

    Parameters
    ----------
    faces : ndarray of int, shape (n_faces, 3)
        Candide-3's triangles.

    Returns
    -------
    ndarray of int, shape (k, 2)
        The edges, each sorted, in lexicographic order.
    """
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
    return np.unique(e, axis=0)


def control_candidates(head: Head, *, allowed: np.ndarray | None = None) -> np.ndarray:
    """Welded ids that may hold a control point.

    Vertices of skin triangles, not of generated parts, and (if given) with a stacked member in
    ``allowed`` (e.g. those with a parameter in the face's UV island).

    Parameters
    ----------
    head : Head
        The head.
    allowed : ndarray of bool, shape (n_vertices,), optional
        Stacked vertices that may hold control points; default every skin vertex.

    Returns
    -------
    ndarray of int
        The welded vertex ids, sorted.
    """
    ok = np.zeros(head.n_welded, dtype=bool)
    for k, part in enumerate(head.parts):
        if part.role != "skin" or part.material == "generated":
            continue
        used = head.offsets[k] + np.unique(part.faces)
        if allowed is not None:
            used = used[allowed[used]]
        ok[head.weld[used]] = True
    return np.nonzero(ok)[0]


def candide_normals(points: np.ndarray, faces: np.ndarray, *, forward=None) -> np.ndarray:
    """Unit vertex normals of Candide-3 on the head, each face oriented towards ``forward``.

    Candide-3's faces are not consistently oriented in the WFM file.

    Parameters
    ----------
    points : ndarray, shape (n_candide, 3)
        Candide-3 vertices in head coordinates.
    faces : ndarray of int, shape (n_faces, 3)
        Candide-3's triangles.
    forward : ndarray, shape (3,), optional
        The facing direction; default the least-variance axis of the triangles' vertices, on the
        side most face normals agree with.

    Returns
    -------
    ndarray, shape (n_candide, 3)
        The unit normals (zero for vertices of no triangle).
    """
    tri = points[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    if forward is None:
        forward = np.linalg.svd(tri.reshape(-1, 3) - tri.reshape(-1, 3).mean(0))[2][2]
        if np.sum(n @ forward) < 0:
            forward = -forward
    n = np.where((n @ np.asarray(forward))[:, None] < 0, -n, n)
    out = np.zeros_like(points)
    for k in range(3):
        np.add.at(out, faces[:, k], n)
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.maximum(length, 1e-20)


def fan_vectors(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per vertex, the mean offset to its triangles' centroids over its mean edge length.

    About zero inside a surface, about 0.5 pointing into the surface at a boundary: it tells
    the two sides of a slit apart.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertex positions.
    faces : ndarray of int, shape (n_faces, 3)
        Triangles.

    Returns
    -------
    ndarray, shape (n, 3)
        The fan vector of every vertex (dimensionless).
    """
    n = len(points)
    cent = points[faces].mean(1)
    acc = np.zeros((n, 3))
    count = np.zeros(n)
    length = np.zeros(n)
    for k in range(3):
        v = faces[:, k]
        np.add.at(acc, v, cent - points[v])
        np.add.at(count, v, 1.0)
        e = np.linalg.norm(points[faces[:, (k + 1) % 3]] - points[v], axis=1)
        np.add.at(length, v, e)
    mean_len = np.where(count > 0, length / np.maximum(count, 1), 1.0)
    return acc / np.maximum(count, 1)[:, None] / np.maximum(mean_len, 1e-20)[:, None]


def boundary_vertices(faces: np.ndarray, n: int) -> np.ndarray:
    """Boolean mask of the vertices on a boundary edge (an edge of one triangle only)."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
    uniq, counts = np.unique(e, axis=0, return_counts=True)
    out = np.zeros(n, dtype=bool)
    out[uniq[counts == 1].ravel()] = True
    return out


def slit_side(points: np.ndarray, faces: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Per vertex: +1 on the edge of a horizontal slit with its triangles above it, -1 below.

    0 elsewhere (inside the surface, or on an edge that is not horizontal).

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertex positions.
    faces : ndarray of int, shape (n_faces, 3)
        Triangles.
    up : ndarray, shape (3,)
        The up direction.

    Returns
    -------
    ndarray, shape (n,)
        +1, -1 or 0 per vertex.
    """
    fan = fan_vectors(points, faces) @ np.asarray(up, dtype=float)
    edge = boundary_vertices(faces, len(points))
    return np.where(edge & (np.abs(fan) > 0.1), np.sign(fan), 0.0)


def welded_normals(head: Head) -> np.ndarray:
    """Unit normals per welded vertex from the skin's triangles, shape ``(n_welded, 3)``."""
    from avhead.face.head import vertex_normals

    mask = head.role_mask("skin")
    return vertex_normals(head.welded_vertices, head.welded_faces[mask[head.faces].all(1)])


def _seam_ids(head: Head) -> np.ndarray:
    """Welded ids whose stacked members carry different UVs (a UV seam)."""
    seam = np.zeros(head.n_welded, dtype=bool)
    uv = np.full((head.n_vertices, 2), np.nan)
    for k, part in enumerate(head.parts):
        if part.uv is not None:
            uv[head.offsets[k] : head.offsets[k + 1]] = part.uv
    good = np.isfinite(uv[:, 0])
    w = head.weld[good]
    u = uv[good]
    lo = np.full((head.n_welded, 2), np.inf)
    hi = np.full((head.n_welded, 2), -np.inf)
    np.minimum.at(lo, w, u)
    np.maximum.at(hi, w, u)
    seam[np.nonzero((hi - lo).max(1) > 1e-6)[0]] = True
    seam[~np.isfinite(lo[:, 0])] = False
    return seam


def project_candide(
    head: Head,
    points: np.ndarray,
    faces: np.ndarray,
    graph,
    *,
    candidates: int = 12,
    geodesic_ratio: float = 3.0,
    allowed: np.ndarray | None = None,
    max_repairs: int = 200,
    forward: np.ndarray | None = None,
    up: np.ndarray | None = None,
) -> Projection:
    """Assign each Candide-3 vertex used by ``faces`` to one skin vertex (welded id).

    Parameters
    ----------
    head : Head
        The head.
    points : ndarray, shape (n_candide, 3)
        Candide-3 vertices in head coordinates (calibrated).
    faces : ndarray, shape (n_faces, 3)
        Candide-3 triangles.
    graph : scipy.sparse matrix, shape (n_welded, n_welded)
        The skin's edge-length graph (:func:`avhead.face.mouth.surface_graph`).
    candidates : int
        Nearest skin vertices considered for each Candide-3 vertex; default 12.
    geodesic_ratio : float
        A Candide-3 edge whose ends' control points are further apart on the skin than this
        times its length (plus two skin edges) is a jump to repair; default 3.
    allowed : ndarray of bool, shape (n_vertices,), optional
        Stacked vertices that may hold control points (default: every skin vertex).
    max_repairs : int
        Largest number of repair rounds; default 200.
    forward : (3,) float, optional
        Candide-3's facing direction on the head (orients its normals); default: the mean
        normal's side that agrees with most head normals near Candide-3.
    up : (3,) float, optional
        Candide-3's up direction on the head (default +y): a Candide-3 vertex on one side of a
        horizontal slit (inner lips) must go to a head vertex on the same side.

    Returns
    -------
    Projection
        The control vertices and the report of checks and repairs.

    Raises
    ------
    CalibrationError
        If the skin has too few usable vertices, or no distinct assignment exists among the
        candidates.
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    used = np.zeros(len(points), dtype=bool)
    used[faces.ravel()] = True
    active = np.nonzero(used)[0]
    pool = control_candidates(head, allowed=allowed)
    if len(pool) < len(active):
        raise CalibrationError(
            f"{head.source}: the skin has {len(pool)} usable vertices, fewer than the "
            f"{len(active)} Candide-3 control points"
        )
    pos = head.welded_vertices
    tree = cKDTree(pos[pool])
    k = min(len(pool), max(candidates, 1))
    dist, idx = tree.query(points[active], k=k)
    dist = np.atleast_2d(dist).reshape(len(active), k)
    idx = np.atleast_2d(idx).reshape(len(active), k)
    cand = pool[idx]
    seam = _seam_ids(head)
    edge_len = float(np.median(graph.data)) if graph.nnz else 1.0
    # Candide-3 is a front-facing surface: a head vertex facing away from the Candide-3 vertex's
    # normal (inner lips, the inside of the eyelids) is a poor control point.
    c_normals = candide_normals(points, faces, forward=forward)
    h_normals = welded_normals(head)
    facing = np.einsum("kc,kjc->kj", c_normals[active], h_normals[cand])
    # Coincident vertices on the two sides of a slit (Candide-3's inner lips, 81/83 ...) differ
    # only in which side their triangles lie: both fans must point the same way.
    # sides over the triangles that may hold control points (the face's UV island): a lip's
    # edge is a boundary there even where a mouth socket continues it inwards
    pool_faces = head.role_mask("skin")[head.faces].all(1)
    if allowed is not None:
        pool_faces &= allowed[head.faces].all(1)
    vertical = np.asarray(up if up is not None else (0.0, 1.0, 0.0), dtype=float)
    c_side = slit_side(points, faces, vertical)[active][:, None]
    h_side = slit_side(pos, head.welded_faces[pool_faces], vertical)[cand]
    opposite = c_side * h_side < 0
    penalty = 4.0 * float(dist.max())
    cost_vals = dist + 0.25 * edge_len * seam[cand] + penalty * (facing < 0.3) + penalty * opposite
    cols, inverse = np.unique(cand, return_inverse=True)
    inverse = inverse.reshape(cand.shape)
    big = 1e6 * (float(dist.max()) + 1.0)
    cost = np.full((len(active), len(cols)), big)
    rows = np.repeat(np.arange(len(active)), k)
    cost[rows, inverse.ravel()] = cost_vals.ravel()
    r, c = linear_sum_assignment(cost)
    if np.any(cost[r, c] >= big):
        raise CalibrationError(
            f"{head.source}: cannot assign every Candide-3 vertex to a distinct nearby skin "
            f"vertex with {k} candidates each (raise the 'candidates' option)"
        )
    control = np.full(len(points), -1, dtype=np.int64)
    control[active[r]] = cols[c]
    initial = control.copy()

    edges = candide_edges(faces)
    edge3d = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    limit = geodesic_ratio * float(edge3d.max()) + 4 * edge_len
    slack = 2.0 * edge_len

    def geodesics(sources):
        return dijkstra(graph, indices=np.asarray(sources), limit=limit)

    geo = {}

    def geo_from(v):
        if v not in geo:
            geo[v] = geodesics([v])[0]
        return geo[v]

    def jumps_of(ctrl):
        g = np.array([geo_from(int(ctrl[a]))[ctrl[b]] for a, b in edges])
        return g > geodesic_ratio * edge3d + slack, g

    flagged, g = jumps_of(control)
    report = {
        "n_control": len(active),
        "unused_candide_vertices": [int(i) for i in np.nonzero(~used)[0]],
        "mean_distance": float(
            np.mean(np.linalg.norm(pos[control[active]] - points[active], axis=1))
        ),
        "max_distance": float(
            np.max(np.linalg.norm(pos[control[active]] - points[active], axis=1))
        ),
        "initial_jumps": [[int(a), int(b)] for a, b in edges[flagged]],
        "repairs": [],
    }
    neighbours = {int(v): [] for v in active}
    for e, (a, b) in enumerate(edges):
        neighbours[int(a)].append((int(b), e))
        neighbours[int(b)].append((int(a), e))
    tree_all = cKDTree(pos[pool])
    tried: set[tuple[int, int]] = set()
    for _ in range(max_repairs):
        if not flagged.any():
            break
        bad = np.bincount(edges[flagged].ravel(), minlength=len(points))
        order = np.argsort(-bad, kind="stable")
        improved = False
        for v in order[: int((bad > 0).sum())]:
            v = int(v)
            current = int(control[v])
            n_now = sum(bool(flagged[e]) for _, e in neighbours[v])
            taken = set(control[control >= 0].tolist())
            dd, ii = tree_all.query(points[v], k=min(len(pool), 4 * k))
            best = None
            for d_c, i_c in zip(np.atleast_1d(dd), np.atleast_1d(ii), strict=True):
                cnd = int(pool[i_c])
                if cnd in taken or (v, cnd) in tried:
                    continue
                g_c = geo_from(cnd)
                n_bad = sum(
                    bool(g_c[control[u]] > geodesic_ratio * edge3d[e] + slack)
                    for u, e in neighbours[v]
                )
                score = (n_bad, float(d_c))
                if best is None or score < best[0]:
                    best = (score, cnd)
            if best is not None and best[0][0] < n_now:
                control[v] = best[1]
                tried.add((v, current))
                report["repairs"].append(
                    {
                        "candide_vertex": v,
                        "from": current,
                        "to": best[1],
                        "jumps_before": n_now,
                        "jumps_after": best[0][0],
                    }
                )
                improved = True
                break
        flagged, g = jumps_of(control)
        if not improved:
            break
    report["remaining_jumps"] = [[int(a), int(b)] for a, b in edges[flagged]]
    report["changed_by_repair"] = int(np.sum(initial != control))
    finite = np.isfinite(g)
    report["max_geodesic_ratio"] = float(np.max(g[finite] / np.maximum(edge3d[finite], 1e-12)))
    if report["remaining_jumps"]:
        _log.warning(
            "projection: %d Candide-3 edges still jump across the head after repair: %s",
            len(report["remaining_jumps"]),
            report["remaining_jumps"][:6],
        )
    return Projection(control=control, report=report)
