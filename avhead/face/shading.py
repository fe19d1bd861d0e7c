"""Per-vertex colour multipliers that make a rendered mouth readable.

Two things a speech-reading viewer needs that a plain material may not give:

* **A dark mouth interior.** Skin behind the lips' contact (a mouth socket, a scan's inner
  mouth, the generated cavity) is lit like the face by a simple renderer; a real mouth opening
  is dark. The interior is the skin outside the interpolated face region (``Rig.region``),
  within a box around the mouth (1.4 mouth widths wide, from 0.35 below to 0.6 above its
  centre, up to 2 deep behind the lip line: lower down is the neck hidden by the chin) that
  the head hides from the front at rest (an orthographic depth render along Candide-3's
  forward axis). Its colour multiplier falls smoothly from 1 at 2 % of the mouth's
  width behind the lip line to ``interior`` 12 % further back.
* **Lips on untextured heads.** A head without a texture (ICT-FaceKit) has lips of the skin's
  colour; vertices inside Candide-3's upper and lower lip polygons, near the face surface, get
  the ``lip`` multiplier (soft-edged by averaging over mesh neighbours).

The result is an ``(n_vertices, 4)`` RGBA multiplier array for
:class:`avhead.face.render.HeadRenderer`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mouth_shading", "UPPER_LIP", "LOWER_LIP"]

#: Candide-3 (WFM 3.1.6) upper lip polygon: outer contour, then inner contour back.
UPPER_LIP = (31, 79, 7, 80, 64, 89, 82, 87, 81, 88)
#: Candide-3 lower lip polygon.
LOWER_LIP = (31, 88, 83, 40, 84, 89, 64, 86, 8, 85)


def _local(points: np.ndarray, calibration) -> np.ndarray:
    pose = calibration.pose
    return (np.asarray(points) - np.asarray(pose.translation)) @ pose.matrix / pose.scale


def _smooth_over_mesh(values: np.ndarray, head, rounds: int) -> np.ndarray:
    import scipy.sparse as sp

    f = head.welded_faces
    n = head.n_welded
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], np.arange(n)])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], np.arange(n)])
    adj = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    adj = ((adj + adj.T) > 0).astype(float)
    deg = np.asarray(adj.sum(1)).ravel()
    out = values
    for _ in range(rounds):
        out = (adj @ out) / deg
    return out


def _hidden_from_front(head, calibration, mask: np.ndarray, *, tolerance: float) -> np.ndarray:
    """Welded vertices in ``mask`` that the head itself hides from an orthographic camera
    looking along Candide-3's forward axis (a depth render of the rest pose)."""
    from avhead.face.render import _import_pyrender

    out = np.zeros(head.n_welded, dtype=bool)
    if not mask.any():
        return out
    pyrender = _import_pyrender()
    rot = calibration.pose.matrix
    pts = head.welded_vertices
    sel = np.nonzero(mask)[0]
    center = pts[sel].mean(0)
    local = (pts - center) @ rot  # x right, y up, z forward
    half = float(np.max(np.abs(local[sel, :2]))) * 1.1 + 1e-9
    far = float(np.ptp(local[:, 2])) * 2 + 1.0
    eye = center + rot[:, 2] * (float(local[:, 2].max()) + 1.0)
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = eye
    size = 256
    scene = pyrender.Scene()
    for part in head.parts:
        scene.add(pyrender.Mesh.from_trimesh(_as_trimesh(part), smooth=False))
    scene.add(pyrender.OrthographicCamera(xmag=half, ymag=half, znear=0.01, zfar=far), pose=pose)
    renderer = pyrender.OffscreenRenderer(size, size)
    try:
        depth = renderer.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY)
    finally:
        renderer.delete()
    px = ((local[sel, 0] / half) * 0.5 + 0.5) * (size - 1)
    py = (0.5 - (local[sel, 1] / half) * 0.5) * (size - 1)
    ix = np.clip(np.round(px).astype(int), 0, size - 1)
    iy = np.clip(np.round(py).astype(int), 0, size - 1)
    # vertex distance from the camera plane vs the nearest surface seen in that pixel
    vdepth = float(local[:, 2].max()) + 1.0 - local[sel, 2]
    # the farthest surface seen in the 3x3 pixels around: a sloping surface is not "hidden"
    from scipy.ndimage import maximum_filter

    seen = maximum_filter(np.where(depth > 0, depth, 0.0), size=3)[iy, ix]
    out[sel] = (seen > 0) & (vdepth > seen + tolerance)
    return out


def _as_trimesh(part):
    import trimesh

    return trimesh.Trimesh(part.vertices, part.faces, process=False)


def mouth_shading(
    rig,
    *,
    interior: float = 0.12,
    lip: tuple[float, float, float] | None = None,
) -> np.ndarray:
    """RGBA colour multipliers per stacked vertex of ``rig.head``, shape ``(n_vertices, 4)``.

    ``lip`` defaults to a reddish tint on heads whose skin has no texture and to no tint on
    textured heads.

    Parameters
    ----------
    rig : Rig
        The rig whose head is shaded.
    interior : float
        Brightness multiplier of the mouth's interior (skin behind the lips); default 0.12.
    lip : tuple of float, optional
        RGB multiplier of the lips.

    Returns
    -------
    ndarray, shape (n_vertices, 4)
        The multipliers (alpha 1).
    """
    from matplotlib.path import Path as MplPath

    head = rig.head
    cal = rig.calibration
    local_c = _local(rig.candide_rest, cal)
    local = _local(head.welded_vertices, cal)
    mult = np.ones((head.n_welded, 3))
    skin = np.zeros(head.n_welded, dtype=bool)
    skin[head.weld[head.role_mask("skin")]] = True
    # --- interior: skin outside the interpolated face, near the mouth, hidden at rest
    outer = local_c[[31, 79, 7, 80, 64, 86, 8, 85]]
    center = outer.mean(0)
    width = float(np.ptp(outer[:, 0]))
    lip_z = float(local_c[[87, 40, 88, 89]][:, 2].mean())
    depth = lip_z - local[:, 2]
    from avhead.retarget.operator import REGION_FACE

    near = (
        (np.abs(local[:, 0] - center[0]) < 0.7 * width)
        & (local[:, 1] - center[1] < 0.6 * width)
        & (local[:, 1] - center[1] > -0.35 * width)
        & (depth > 0)
        & (depth < 2.0 * width)
    )
    candidates = skin & near & (rig.region != REGION_FACE)
    hidden = _hidden_from_front(head, cal, candidates, tolerance=0.03 * width * cal.pose.scale)
    t = np.clip((depth - 0.02 * width) / (0.12 * width), 0.0, 1.0)
    factor = 1.0 - (1.0 - interior) * t * t * (3 - 2 * t)
    dark = hidden
    mult[dark] *= factor[dark, None]
    # --- lips
    textured = any(p.texture is not None for p in head.parts if p.role == "skin")
    if lip is None and not textured:
        lip = (0.85, 0.52, 0.52)
    if lip is not None:
        front = np.abs(local[:, 2] - lip_z) < 0.6 * width
        is_lip = np.zeros(head.n_welded)
        for poly in (UPPER_LIP, LOWER_LIP):
            path = MplPath(local_c[list(poly), :2])
            is_lip += path.contains_points(local[:, :2]) & front & skin & ~dark
        soft = np.clip(_smooth_over_mesh(np.clip(is_lip, 0, 1), head, 2), 0, 1)
        mult *= 1.0 - soft[:, None] * (1.0 - np.asarray(lip)[None])
    out = np.ones((head.n_vertices, 4))
    out[:, :3] = mult[head.weld]
    return out
