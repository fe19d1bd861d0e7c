"""Synthetic heads for tests: Candide-3's own surface, subdivided, with known placement.

The face is Candide-3 (its triangles subdivided twice, so Candide-3's vertices are head
vertices), texture coordinates are its frontal coordinates, and it is placed by ``POSE``; a
scalp (own UV island), an upper and a lower teeth arch in one "teeth" part, and two eyeballs
come with it. The calibration that puts Candide-3 back on it exactly is ``true_calibration``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from avhead.candide import Pose
from avhead.face.calibration import Calibration

POSE = Pose(rotation=(0.05, -0.08, 0.03), scale=10.0, translation=(1.0, 2.0, -3.0))


def _subdivide(vertices, faces, rounds=2):
    import trimesh

    for _ in range(rounds):
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return np.asarray(vertices), np.asarray(faces)


def _box(center, size):
    import trimesh

    box = trimesh.creation.box(extents=size)
    return np.asarray(box.vertices) + center, np.asarray(box.faces)


def _sphere(center, radius):
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=2, radius=radius)
    return np.asarray(s.vertices) + center, np.asarray(s.faces)


def face_mesh(candide, *, closed_mouth=False, rounds=2):
    """Candide-3's triangles (inner lips welded if ``closed_mouth``), subdivided, in model
    coordinates: (vertices, faces, uv)."""
    faces = candide.faces.copy()
    # the WFM file's triangles are not consistently oriented: make them all face the viewer
    tri = candide.vertices[faces]
    normal_z = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
    faces[normal_z < 0] = faces[normal_z < 0][:, ::-1]
    if closed_mouth:
        for a, b in ((83, 81), (84, 82), (40, 87)):
            faces[faces == a] = b
    used = np.unique(faces)
    remap = np.full(candide.n_vertices, -1)
    remap[used] = np.arange(len(used))
    vertices, faces = _subdivide(candide.vertices[used], remap[faces], rounds)
    uv = np.stack([0.5 + vertices[:, 0] / 1.4, 0.5 + vertices[:, 1] / 2.4], 1)
    return vertices, faces, uv


def write_obj(path: Path, parts) -> Path:
    """Write ``[(name, vertices, faces, uv or None), ...]`` as one OBJ with one material each."""
    path = Path(path)
    mtl = path.with_suffix(".mtl")
    lines = [f"mtllib {mtl.name}"]
    mtl_lines = []
    v_off = vt_off = 0
    for name, v, f, uv in parts:
        mtl_lines += [f"newmtl {name}", "Kd 0.7 0.6 0.5", ""]
        lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
        if uv is not None:
            lines += [f"vt {a:.9g} {b:.9g}" for a, b in uv]
        lines.append(f"usemtl {name}")
        for tri in f:
            if uv is not None:
                lines.append("f " + " ".join(f"{v_off + i + 1}/{vt_off + i + 1}" for i in tri))
            else:
                lines.append("f " + " ".join(str(v_off + i + 1) for i in tri))
        v_off += len(v)
        vt_off += 0 if uv is None else len(uv)
    path.write_text("\n".join(lines) + "\n")
    mtl.write_text("\n".join(mtl_lines) + "\n")
    return path


def synthetic_head(folder: Path, candide, *, closed_mouth=False, extras=True, name="synth"):
    """Write the synthetic head as OBJ+MTL into ``folder``; returns the OBJ path."""
    v, f, uv = face_mesh(candide, closed_mouth=closed_mouth)
    parts = [("Face", v, f, uv)]
    if extras:
        sv, sf = _sphere(np.array([0.0, 0.1, -0.9]), 0.8)
        parts.append(("Scalp", sv, sf, np.c_[1.5 + sv[:, 0] / 4, 0.5 + sv[:, 1] / 4]))
        uv_, uf = _box(np.array([0.0, -0.43, -0.05]), (0.3, 0.04, 0.1))
        lv, lf = _box(np.array([0.0, -0.50, -0.05]), (0.3, 0.04, 0.1))
        teeth_v = np.concatenate([uv_, lv])
        teeth_f = np.concatenate([uf, lf + len(uv_)])
        parts.append(("Teeth", teeth_v, teeth_f, None))
        for side, x in (("Left", 0.3), ("Right", -0.3)):
            ev, ef = _sphere(np.array([x, 0.19, -0.12]), 0.08)
            parts.append((f"Eyeball{side}", ev, ef, None))
    placed = [(n, POSE.apply(pv), pf, puv) for n, pv, pf, puv in parts]
    return write_obj(Path(folder) / f"{name}.obj", placed)


def true_calibration(head, **options) -> Calibration:
    return Calibration(head=head.source, pose=POSE, roles=head.roles, options=options)
