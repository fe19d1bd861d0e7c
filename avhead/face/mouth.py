"""Preparing a head's mouth for speech: local refinement, cutting welded lips, a mouth cavity.

Scanned heads such as Lee Perry-Smith have a closed mouth whose lips are one surface and a
mesh that is coarse around the lips (7 edges across the mouth). :func:`prepare_mouth` makes such
a head speakable, in three steps, each only when needed:

1. **Refine** the triangles within ``radius`` of the Candide-3 mouth (red-green midpoint
   subdivision: split triangles into four, neighbours with one split edge into two, so there
   are no T-junctions) until the mouth is at least ``min_edges`` edges wide. Positions, UVs and
   normals of new vertices are the midpoints of their edge's; the surface does not change.
2. **Cut** the lips open along the lip line (:func:`lip_line`): the shortest path on the skin
   from one mouth corner through the mouth centre to the other, where an edge costs its length
   times a factor that is small in the concave crease between the lips. The path's inner
   vertices are duplicated and the triangles below the path take the copies.
3. **Close** the opening from behind with a dark mouth cavity: a bag whose rim is the cut
   (welded to both lips, so it opens with them) and which bulges backwards by half the mouth's
   width, role ``skin`` without UVs (it follows the lips and fades, as any vertex outside the
   interpolated face region does).

A head whose lips are already separate surfaces (ICT-FaceKit: coincident but distinct vertices,
with a mouth socket behind) is left as it is.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from avhead.errors import CalibrationError
from avhead.face.head import Head, Part, vertex_normals

__all__ = [
    "surface_graph",
    "refine_faces",
    "mouth_is_open",
    "lip_line",
    "cut_along_path",
    "add_mouth_cavity",
    "prepare_mouth",
]

_log = logging.getLogger(__name__)

#: Colour of the generated mouth cavity (RGBA).
CAVITY_COLOR = (0.23, 0.05, 0.06, 1.0)
CAVITY_NAME = "mouth cavity (generated)"


def surface_graph(
    head: Head,
    *,
    roles=("skin",),
    weights: np.ndarray | None = None,
    face_mask: np.ndarray | None = None,
):
    """Sparse symmetric graph over weld ids with edge lengths, from faces of parts with ``roles``.

    Only faces in ``face_mask`` (a boolean over the stacked faces) are used, if given.

    Parameters
    ----------
    head : Head
        The head.
    roles : sequence of str
        Roles of the parts whose faces are used; default ``("skin",)``.
    weights : ndarray, shape (n_welded,), optional
        Multiplies each edge's length by the mean of its two ends' weights.
    face_mask : ndarray of bool, shape (n_faces,), optional
        The stacked faces to use.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (n_welded, n_welded)
        Edge lengths (head units) between neighbouring welded vertices.
    """
    import scipy.sparse as sp

    mask = head.role_mask(*roles)
    keep = mask[head.faces].all(1)
    if face_mask is not None:
        keep &= face_mask
    faces = head.welded_faces[keep]
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    pos = head.welded_vertices
    length = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1)
    if weights is not None:
        length = length * 0.5 * (weights[edges[:, 0]] + weights[edges[:, 1]])
    length = np.maximum(length, 1e-12)
    n = head.n_welded
    graph = sp.csr_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    return graph.maximum(graph.T).tocsr()


# ------------------------------------------------------------------------ refinement


def _welded_edges(head: Head) -> tuple[np.ndarray, np.ndarray]:
    """Unique welded edges (k, 2) and each face's edge ids (n_faces, 3): (a,b), (b,c), (c,a)."""
    wf = head.welded_faces
    pairs = np.sort(np.stack([wf[:, [0, 1]], wf[:, [1, 2]], wf[:, [2, 0]]], axis=1), axis=2)
    edges, inverse = np.unique(pairs.reshape(-1, 2), axis=0, return_inverse=True)
    return edges, inverse.reshape(-1, 3)


def refine_faces(head: Head, face_mask: np.ndarray) -> Head:
    """One round of red-green midpoint refinement of the faces in ``face_mask`` (stacked faces).

    Marked faces split into four; closure marks every face with two or more split edges; faces
    with one split edge split into two. New vertices on a welded edge share one weld id across
    parts and UV seams.

    Parameters
    ----------
    head : Head
        The head.
    face_mask : ndarray of bool, shape (n_faces,)
        The stacked faces to refine.

    Returns
    -------
    Head
        The refined head (new vertices after each part's own).

    Raises
    ------
    CalibrationError
        If ``face_mask`` does not have one entry per face.
    """
    face_mask = np.asarray(face_mask, dtype=bool)
    if face_mask.shape != (len(head.faces),):
        raise CalibrationError(
            f"face mask must have one entry per face ({len(head.faces)}), got {face_mask.shape}"
        )
    edges, face_edges = _welded_edges(head)
    marked = np.zeros(len(edges), dtype=bool)
    marked[face_edges[face_mask].ravel()] = True
    while True:
        count = marked[face_edges].sum(1)
        grow = (count >= 2) & ~marked[face_edges].all(1)
        if not grow.any():
            break
        marked[face_edges[grow].ravel()] = True
    edge_weld = head.n_welded + np.cumsum(marked) - 1  # weld id of each marked edge's midpoint
    welds = head.weld
    parts = []
    face_start = 0
    for k, part in enumerate(head.parts):
        n_f = len(part.faces)
        fe = face_edges[face_start : face_start + n_f]
        face_start += n_f
        fm = marked[fe]
        if not fm.any():
            parts.append(replace(part, weld=welds[head.offsets[k] : head.offsets[k + 1]]))
            continue
        f = part.faces
        local_pairs = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1)
        sel = fm.ravel()
        lp = np.sort(local_pairs.reshape(-1, 2)[sel], axis=1)
        uniq, inv = np.unique(lp, axis=0, return_inverse=True)
        n0 = part.n_vertices
        mid = np.full(f.shape, -1, dtype=np.int64)
        mid.reshape(-1)[np.nonzero(sel)[0]] = n0 + inv.ravel()
        # midpoint attributes
        new_v = 0.5 * (part.vertices[uniq[:, 0]] + part.vertices[uniq[:, 1]])
        new_n = part.normals[uniq[:, 0]] + part.normals[uniq[:, 1]]
        new_n /= np.maximum(np.linalg.norm(new_n, axis=1, keepdims=True), 1e-20)
        new_uv = None if part.uv is None else 0.5 * (part.uv[uniq[:, 0]] + part.uv[uniq[:, 1]])
        first_of = np.zeros(len(uniq), dtype=np.int64)
        first_of[inv.ravel()] = np.arange(len(inv.ravel()))
        edge_ids = fe.ravel()[sel][first_of]
        new_w = edge_weld[edge_ids]
        faces_out = []
        count = fm.sum(1)
        keep = f[count == 0]
        faces_out.append(keep)
        red = count == 3
        a, b, c = f[red, 0], f[red, 1], f[red, 2]
        m0, m1, m2 = mid[red, 0], mid[red, 1], mid[red, 2]
        faces_out += [
            np.stack([a, m0, m2], 1),
            np.stack([m0, b, m1], 1),
            np.stack([m2, m1, c], 1),
            np.stack([m0, m1, m2], 1),
        ]
        for e in range(3):
            green = (count == 1) & fm[:, e]
            a, b, c = (f[green, (e + j) % 3] for j in range(3))
            m = mid[green, e]
            faces_out += [np.stack([a, m, c], 1), np.stack([m, b, c], 1)]
        parts.append(
            replace(
                part,
                vertices=np.concatenate([part.vertices, new_v]),
                normals=np.concatenate([part.normals, new_n]),
                uv=None if new_uv is None else np.concatenate([part.uv, new_uv]),
                faces=np.concatenate(faces_out).astype(np.int64),
                weld=np.concatenate([welds[head.offsets[k] : head.offsets[k + 1]], new_w]),
            )
        )
    return replace(head, parts=tuple(parts))


# ------------------------------------------------------------------------ lip line and cut


def mouth_is_open(head: Head, upper: int, lower: int, graph=None) -> bool:
    """Whether the lips are separate surfaces between welded vertices ``upper`` and ``lower``.

    ``upper`` and ``lower`` are the outer upper and lower lip on the midline: along closed lips
    the surface path between them is about as long as the straight line; with a slit it has to
    go around a mouth corner.

    Parameters
    ----------
    head : Head
        The head.
    upper, lower : int
        Welded vertex ids of the outer upper and lower lip.
    graph : scipy.sparse matrix, optional
        The skin's :func:`surface_graph` (computed when not given).

    Returns
    -------
    bool
        True if the mouth is open (the lips are not joined).
    """
    from scipy.sparse.csgraph import dijkstra

    graph = surface_graph(head) if graph is None else graph
    pos = head.welded_vertices
    straight = float(np.linalg.norm(pos[upper] - pos[lower]))
    edge = float(np.median(graph.data)) if graph.nnz else 0.0
    dist = dijkstra(graph, indices=[upper], limit=4 * (straight + 2 * edge))[0][lower]
    return bool(dist > 2.0 * (straight + 2 * edge))


def _concavity(head: Head, graph) -> np.ndarray:
    """Per welded vertex: (mean of neighbours - vertex) . normal, positive in valleys."""
    pos = head.welded_vertices
    adj = (graph > 0).astype(float)
    deg = np.asarray(adj.sum(1)).ravel()
    mean = (adj @ pos) / np.maximum(deg, 1)[:, None]
    normals = vertex_normals(pos, head.welded_faces[head.role_mask("skin")[head.faces].all(1)])
    return np.einsum("ij,ij->i", mean - pos, normals)


def lip_line(
    head: Head,
    corners: tuple[int, int],
    *,
    band: np.ndarray,
    crease: float = 8.0,
) -> np.ndarray:
    """Welded vertex ids of the lip line from one mouth corner to the other.

    Only vertices in ``band`` (boolean over weld ids) are used; an edge's cost is its length
    times ``exp(-crease * c)``, ``c`` the concavity of its ends normalised by the band's
    largest, so the shortest path follows the crease between the lips.

    Parameters
    ----------
    head : Head
        The head.
    corners : tuple of int
        Welded ids of the two mouth corners.
    band : ndarray of bool, shape (n_welded,)
        The vertices the line may use.
    crease : float
        How strongly the path follows concave valleys; default 8.

    Returns
    -------
    ndarray of int
        Welded ids along the line, from ``corners[0]`` to ``corners[1]``.

    Raises
    ------
    CalibrationError
        If the corners are not connected within ``band``.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    graph = surface_graph(head)
    conc = _concavity(head, graph)
    scale = max(float(np.max(np.abs(conc[band]))) if band.any() else 1.0, 1e-12)
    weight = np.exp(-crease * np.clip(conc / scale, -1.0, 1.0))
    graph = surface_graph(head, weights=weight)
    keep = sp.diags(band.astype(float))
    graph = (keep @ graph @ keep).tocsr()
    graph.eliminate_zeros()
    a, b = corners
    dist, pred = dijkstra(graph, indices=[a], return_predecessors=True)
    if not np.isfinite(dist[0][b]):
        raise CalibrationError(
            "cannot find the lip line: the mouth corners are not connected on the skin near "
            "the Candide-3 mouth line (check the calibration)"
        )
    path = [b]
    while path[-1] != a:
        path.append(int(pred[0][path[-1]]))
    return np.asarray(path[::-1], dtype=np.int64)


def cut_along_path(head: Head, path: np.ndarray, up: np.ndarray) -> tuple[Head, np.ndarray]:
    """Duplicate the inner vertices of ``path`` (welded ids) so the surface opens along it.

    Triangles below the path (along ``up``) take the copies.

    Parameters
    ----------
    head : Head
        The head.
    path : ndarray of int
        Welded ids of the line (at least 3), corners first and last.
    up : ndarray, shape (3,)
        The head's up direction.

    Returns
    -------
    head : Head
        The cut head.
    lower : ndarray of int
        The welded ids of the lower side of the path (corners unchanged).

    Raises
    ------
    CalibrationError
        If the path has fewer than 3 vertices.
    """
    path = np.asarray(path, dtype=np.int64)
    if len(path) < 3:
        raise CalibrationError(f"a lip line needs at least 3 vertices, got {len(path)}")
    inner = path[1:-1]
    wf = head.welded_faces
    pos = head.welded_vertices
    path_edges = {tuple(sorted(e)) for e in zip(path[:-1].tolist(), path[1:].tolist(), strict=True)}
    touches = np.isin(wf, inner).any(1)
    inc = np.nonzero(touches)[0]
    # adjacency among incident faces through shared edges that are not on the path
    edge_owner: dict[tuple[int, int], list[int]] = {}
    for fi in inc:
        f = wf[fi]
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            key = (min(a, b), max(a, b))
            if key in path_edges:
                continue
            edge_owner.setdefault(key, []).append(int(fi))
    parent = {int(fi): int(fi) for fi in inc}

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    inner_set = set(inner.tolist())
    for key, owners in edge_owner.items():
        if not (key[0] in inner_set or key[1] in inner_set):
            continue
        for o in owners[1:]:
            ra, rb = find(owners[0]), find(o)
            if ra != rb:
                parent[ra] = rb
    groups: dict[int, list[int]] = {}
    for fi in inc:
        groups.setdefault(find(int(fi)), []).append(int(fi))
    # height of the path as a function of position along the path's chord
    chord = pos[path[-1]] - pos[path[0]]
    chord_u = chord / max(np.linalg.norm(chord), 1e-12)
    along = (pos[path] - pos[path[0]]) @ chord_u
    height = pos[path] @ up
    order = np.argsort(along)
    lower_faces = []
    for faces in groups.values():
        cent = pos[wf[faces]].mean(1)
        t = (cent - pos[path[0]]) @ chord_u
        h_path = np.interp(t, along[order], height[order])
        if np.mean(cent @ up - h_path) < 0:
            lower_faces += faces
    lower_faces = np.array(sorted(lower_faces), dtype=np.int64)
    if len(lower_faces) == 0:
        raise CalibrationError("cutting the lips: no triangle lies below the lip line")
    in_lower = set(np.unique(wf[lower_faces]).tolist())
    cut_ids = [int(w) for w in inner.tolist() if w in in_lower]
    new_weld = {w: head.n_welded + i for i, w in enumerate(cut_ids)}
    parts = []
    face_start = 0
    is_lower = np.zeros(len(wf), dtype=bool)
    is_lower[lower_faces] = True
    for k, part in enumerate(head.parts):
        n_f = len(part.faces)
        lf = is_lower[face_start : face_start + n_f]
        face_start += n_f
        weld = head.weld[head.offsets[k] : head.offsets[k + 1]]
        if not lf.any():
            parts.append(replace(part, weld=weld))
            continue
        faces = part.faces.copy()
        sub = faces[lf]
        targets = np.unique(sub[np.isin(weld[sub], inner)])
        remap = np.arange(part.n_vertices)
        remap[targets] = part.n_vertices + np.arange(len(targets))
        faces[lf] = remap[sub]
        parts.append(
            replace(
                part,
                vertices=np.concatenate([part.vertices, part.vertices[targets]]),
                normals=np.concatenate([part.normals, part.normals[targets]]),
                uv=None if part.uv is None else np.concatenate([part.uv, part.uv[targets]]),
                faces=faces,
                weld=np.concatenate([weld, [new_weld[int(w)] for w in weld[targets]]]).astype(
                    np.int64
                ),
            )
        )
    lower_path = np.array([path[0], *[new_weld.get(int(w), int(w)) for w in inner], path[-1]])
    return replace(head, parts=tuple(parts)), lower_path


def add_mouth_cavity(
    head: Head,
    upper_path: np.ndarray,
    lower_path: np.ndarray,
    *,
    up: np.ndarray,
    forward: np.ndarray,
    depth: float,
    rings: int = 5,
) -> Head:
    """Close a cut mouth from behind with a cavity part whose rim is welded to the lips.

    Parameters
    ----------
    head : Head
        The cut head.
    upper_path, lower_path : ndarray of int
        Welded ids of the upper and lower lip edges, corner to corner (:func:`cut_along_path`).
    up : ndarray, shape (3,)
        The head's up direction.
    forward : ndarray, shape (3,)
        The head's facing direction.
    depth : float
        Depth of the cavity behind the lips, in head units.
    rings : int
        Rings of vertices between rim and tip; default 5.

    Returns
    -------
    Head
        The head with a ``generated`` cavity part added.
    """
    rim = np.concatenate([upper_path, lower_path[-2:0:-1]])  # closed loop, corners once
    sides = np.concatenate([np.ones(len(upper_path)), -np.ones(len(lower_path) - 2)])
    rim_pos = head.welded_vertices[rim]
    right = np.cross(up, forward)
    center = rim_pos.mean(0)
    lateral = (rim_pos - center) @ right
    half_w = max(float(np.max(np.abs(lateral))), 1e-9)
    t = np.clip(lateral / half_w, -1.0, 1.0)
    arc = np.sqrt(1.0 - t**2)
    verts = [rim_pos]
    for k in range(1, rings + 1):
        s = k / rings
        ring = (
            center
            - forward * depth * s
            + right[None] * (lateral * (1.0 - 0.35 * s))[:, None]
            + up[None]
            * (sides * arc * 0.45 * half_w * np.sin(np.pi * 0.5 * min(1.0, 2 * s)))[:, None]
            * (1.0 - 0.5 * s)
            + (rim_pos - center - right[None] * lateral[:, None]) * (1.0 - s)
        )
        verts.append(ring)
    n = len(rim)
    tip = center - forward * depth * 1.08
    vertices = np.concatenate([*verts, tip[None]])
    faces = []
    for k in range(rings):
        a0, b0 = k * n, (k + 1) * n
        for i in range(n):
            j = (i + 1) % n
            faces += [[a0 + i, b0 + i, a0 + j], [a0 + j, b0 + i, b0 + j]]
    last = rings * n
    tip_i = len(vertices) - 1
    faces += [[last + i, tip_i, last + (i + 1) % n] for i in range(n)]
    faces = np.asarray(faces, dtype=np.int64)
    # orient the cavity's triangles to face its inside (towards the opening)
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = (center - forward * depth * 0.5) - tri.mean(1)
    if np.mean(np.einsum("ij,ij->i", normal, inward)) < 0:
        faces = faces[:, ::-1].copy()
    next_weld = head.n_welded
    weld = np.concatenate([rim, next_weld + np.arange(len(vertices) - n)]).astype(np.int64)
    cavity = Part(
        name=CAVITY_NAME,
        role="skin",
        vertices=vertices,
        faces=faces,
        normals=vertex_normals(vertices, faces),
        uv=None,
        texture=None,
        color=CAVITY_COLOR,
        material="generated",
        weld=weld,
    )
    parts = [
        replace(p, weld=head.weld[head.offsets[k] : head.offsets[k + 1]])
        for k, p in enumerate(head.parts)
    ]
    return replace(head, parts=(*parts, cavity))


def prepare_mouth(
    head: Head,
    candide_points: np.ndarray,
    *,
    up: np.ndarray,
    forward: np.ndarray,
    mode: str = "auto",
    min_edges: int = 24,
    max_rounds: int = 2,
) -> tuple[Head, dict]:
    """Refine, cut and close a head's mouth if needed.

    Parameters
    ----------
    head : Head
        The head.
    candide_points : ndarray, shape (n_candide, 3)
        Candide-3's vertices on the head (calibrated).
    up : ndarray, shape (3,)
        The head's up direction.
    forward : ndarray, shape (3,)
        The head's facing direction.
    mode : {"auto", "always", "never"}
        The calibration option ``cut_mouth``: cut only a closed mouth, always, or never.
    min_edges : int
        Refine until the mouth's width spans at least this many edges; default 24.
    max_rounds : int
        Refinement rounds at most; default 2.

    Returns
    -------
    head : Head
        The prepared head.
    report : dict
        ``refined_rounds``, ``cut``, ``open`` and, after a cut, the lip line and mouth width.

    Raises
    ------
    CalibrationError
        If the lip line cannot be found.
    """
    report: dict[str, object] = {"refined_rounds": 0, "cut": False}
    if mode == "never":
        return head, report
    corner_a, corner_b = candide_points[88], candide_points[89]
    mouth_c = candide_points[87]
    width = float(np.linalg.norm(corner_a - corner_b))
    # refine while the mouth is crossed by too few edges
    for _round in range(max_rounds):
        graph = surface_graph(head)
        coo = graph.tocoo()
        pos = head.welded_vertices
        near = np.linalg.norm(pos - mouth_c, axis=1) < 0.8 * width
        sel = near[coo.row] & near[coo.col]
        if not sel.any():
            break
        edge = float(np.median(coo.data[sel]))
        if width / edge >= min_edges:
            break
        skin = head.role_mask("skin")[head.faces]
        cent = head.vertices[head.faces].mean(1)
        region = skin.all(1) & (np.linalg.norm(cent - mouth_c, axis=1) < 0.9 * width)
        head = refine_faces(head, region)
        report["refined_rounds"] = int(report["refined_rounds"]) + 1
    skin_ids = np.unique(head.welded_faces[head.role_mask("skin")[head.faces].all(1)])
    pos = head.welded_vertices
    skin_pos = pos[skin_ids]

    def nearest(p):  # four queries: a plain scan (no k-d tree, no scipy.spatial import)
        return int(skin_ids[np.argmin(np.sum((skin_pos - p) ** 2, axis=1))])

    upper_c, lower_c = nearest(candide_points[7]), nearest(candide_points[8])
    graph = surface_graph(head)
    report["open"] = mouth_is_open(head, upper_c, lower_c, graph)
    if report["open"] and mode != "always":
        return head, report
    # band around the Candide-3 mouth line (corners, inner lips, centre)
    line = candide_points[[89, 82, 87, 81, 88]]
    seg_a, seg_b = line[:-1], line[1:]
    d = np.full(len(pos), np.inf)
    for a, b in zip(seg_a, seg_b, strict=True):
        ab = b - a
        t = np.clip(((pos - a) @ ab) / max(ab @ ab, 1e-20), 0, 1)
        d = np.minimum(d, np.linalg.norm(pos - (a + t[:, None] * ab), axis=1))
    band = np.zeros(len(pos), dtype=bool)
    band[skin_ids] = d[skin_ids] < 0.12 * width
    ca, cb = nearest(corner_b), nearest(corner_a)
    band[[ca, cb]] = True
    path = lip_line(head, (ca, cb), band=band)
    head, lower = cut_along_path(head, path, up)
    head = add_mouth_cavity(head, path, lower, up=up, forward=forward, depth=0.45 * width)
    report.update(cut=True, lip_line=[int(p) for p in path], mouth_width=width)
    _log.info("cut the lips along %d vertices and added a mouth cavity", len(path))
    return head, report
