"""Animated glTF binaries (.glb) of a head with morph targets, and reading morph targets back.

:func:`write_glb` writes one glTF mesh per visible part of a head (positions, normals, texture
coordinates, colour texture, per-vertex colour multipliers), the morph targets that move the
part (named in ``mesh.extras.targetNames``, the convention three.js, Blender and Babylon read),
and an animation with one ``weights`` channel per mesh sampled at the frame rate (linear
interpolation between frames). The speech is not in it: glTF has no audio.

:func:`read_glb` decodes such a file (any glTF 2.0 file with float accessors, dense or sparse);
:func:`evaluate_glb` gives every mesh's vertices at a time of its animation;
:func:`read_morph_targets` gives a head's ARKit-named morph targets as
:class:`avhead.retarget.arkit.Blendshapes` on the head as :func:`avhead.face.head.load_head`
reads it.

Coordinates are the head's own; texture coordinates follow glTF (v down the image), i.e.
``v_gltf = 1 - v`` of :class:`avhead.face.head.Part`'s OpenGL convention.
"""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avhead._atomic import atomic_path
from avhead.errors import ConfigError, HeadError

__all__ = [
    "write_glb",
    "read_glb",
    "evaluate_glb",
    "read_morph_targets",
    "GlbMesh",
    "GlbFile",
    "export_part_name",
]

_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
           5126: np.float32}  # fmt: skip

#: A name per role that :func:`avhead.face.head.guess_role` maps back to the role.
_ROLE_NAMES = {
    "skin": "skin",
    "eyes": "eye",
    "upper_teeth": "upper_teeth",
    "lower_teeth": "lower_teeth",
    "tongue": "tongue",
    "other": "hair",
}


def export_part_name(part, used: set[str]) -> str:
    """The part's name, unless :func:`avhead.face.head.guess_role` would read another role from it.

    For a split part such as ``M_GumsTongue:lower`` the name is one of its role
    (``lower_teeth``); a suffix ``_2``, ``_3``... makes it unique.

    Parameters
    ----------
    part : Part
        The head part.
    used : set of str
        Names already given; the returned name is added to it.

    Returns
    -------
    str
        The name to write.
    """
    from avhead.face.head import guess_role

    guessed = guess_role(part.name, part.material) or "skin"
    name = part.name if guessed == part.role else _ROLE_NAMES[part.role]
    base, k = name, 1
    while name in used:
        k += 1
        name = f"{base}_{k}"
    used.add(name)
    return name


class _Blob:
    """The binary buffer with its buffer views and accessors."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list = []
        self.accessors: list = []

    def view(self, data: bytes, target: int | None = None) -> int:
        import pygltflib as g

        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        self.views.append(
            g.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target)
        )
        self.chunks.append(data)
        self.size += len(data)
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, kind: str, *, target=None, bounds=False) -> int:
        import pygltflib as g

        arr = np.ascontiguousarray(array)
        component = _UINT if arr.dtype == np.uint32 else _FLOAT
        arr = arr.astype(np.uint32 if component == _UINT else np.float32)
        n = len(arr) if kind != "SCALAR" or arr.ndim else 1
        flat = arr.reshape(n, -1)
        acc = g.Accessor(
            bufferView=self.view(arr.tobytes(), target),
            componentType=component,
            count=n,
            type=kind,
        )
        if bounds:
            acc.min = [float(x) for x in flat.min(0)]
            acc.max = [float(x) for x in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _encode_image(image: np.ndarray) -> tuple[bytes, str]:
    from PIL import Image

    buf = io.BytesIO()
    if image.shape[2] == 4:
        Image.fromarray(image, "RGBA").save(buf, format="PNG")
        return buf.getvalue(), "image/png"
    Image.fromarray(image[:, :, :3], "RGB").save(buf, format="JPEG", quality=90)
    return buf.getvalue(), "image/jpeg"


def write_glb(
    path,
    head,
    *,
    blendshapes=None,
    weights: np.ndarray | None = None,
    fps: float | None = None,
    vertex_colors: np.ndarray | None = None,
    skin_color: Sequence[float] | None = None,
    hidden: str | None = None,
    extras: dict | None = None,
    camera=None,
    aspect: float = 4 / 3,
) -> Path:
    """Write ``head`` (its rest vertices) as a .glb, atomically; returns the path.

    Parameters
    ----------
    path : str or Path
        The ``.glb`` file.
    head : avhead.face.head.Head
        The head.
    blendshapes : Blendshapes, optional
        Morph targets (``deltas`` on ``head``'s stacked vertices); each mesh carries the targets
        that move it.
    weights : ndarray, shape (n_frames, len(blendshapes.names)), optional
        Frame ``k`` (time ``k / fps``) of the weight animation.
    fps : float, optional
        Frame rate of ``weights``, in frames per second (required with them).
    vertex_colors : ndarray, shape (n_vertices, 4), optional
        Colour multipliers (``COLOR_0``), e.g. :func:`avhead.face.shading.mouth_shading`.
    skin_color : (3,) float, optional
        Base colour of skin parts without a texture.
    hidden : str, optional
        Regular expression: parts whose name matches are left out (e.g.
        :data:`avhead.face.render.HIDDEN_PARTS`).
    extras : dict, optional
        Stored as the scene's ``extras`` (JSON).
    camera : avhead.face.render.Camera, optional
        Added as the scene's perspective camera (e.g. :func:`avhead.face.render.face_camera`, the
        framing of the rendered video), with ``aspect`` (width / height).
    aspect : float
        Width over height of the camera's image; default 4/3.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ConfigError
        If ``path`` does not end in ``.glb``, or the blendshapes, weights, ``fps`` or vertex
        colours do not fit the head.
    """
    import re

    import pygltflib as g

    path = Path(path)
    if path.suffix.lower() != ".glb":
        raise ConfigError(f"{path}: expected a .glb file name")
    names: tuple[str, ...] = ()
    deltas = None
    if blendshapes is not None:
        names = tuple(blendshapes.names)
        deltas = np.asarray(blendshapes.deltas, dtype=float)
        if deltas.shape[1] != head.n_vertices:
            raise ConfigError(
                f"blendshapes move {deltas.shape[1]} vertices, the head has {head.n_vertices}"
            )
    if weights is not None:
        weights = np.asarray(weights, dtype=float)
        if weights.ndim != 2 or weights.shape[1] != len(names) or len(weights) == 0:
            raise ConfigError(
                f"expected weights of shape (n_frames, {len(names)}) for the morph targets, "
                f"got {weights.shape}"
            )
        if fps is None or not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"fps must be a positive number with weights, got {fps!r}")
        if not np.all(np.isfinite(weights)):
            raise ConfigError("morph target weights must be finite")
    if vertex_colors is not None:
        vertex_colors = np.asarray(vertex_colors, dtype=float)
        if vertex_colors.shape != (head.n_vertices, 4):
            raise ConfigError(
                f"vertex_colors must have shape {(head.n_vertices, 4)}, got {vertex_colors.shape}"
            )
    pattern = re.compile(hidden, re.IGNORECASE) if hidden else None
    blob = _Blob()
    gltf = g.GLTF2(asset=g.Asset(generator="avhead", version="2.0"))
    images: dict[int, int] = {}
    node_targets: list[tuple[int, list[int]]] = []
    used: set[str] = set()
    for k, part in enumerate(head.parts):
        if pattern is not None and pattern.search(part.name):
            continue
        a, b = int(head.offsets[k]), int(head.offsets[k + 1])
        attrs = g.Attributes(
            POSITION=blob.accessor(part.vertices, "VEC3", target=_ARRAY_BUFFER, bounds=True),
            NORMAL=blob.accessor(part.normals, "VEC3", target=_ARRAY_BUFFER),
        )
        textured = part.texture is not None and part.uv is not None
        if part.uv is not None:
            uv = np.c_[part.uv[:, 0], 1.0 - part.uv[:, 1]]
            attrs.TEXCOORD_0 = blob.accessor(uv, "VEC2", target=_ARRAY_BUFFER)
        if vertex_colors is not None:
            attrs.COLOR_0 = blob.accessor(
                np.clip(vertex_colors[a:b], 0, 1), "VEC4", target=_ARRAY_BUFFER
            )
        color = list(part.color)
        if textured:
            color = [1.0, 1.0, 1.0, 1.0]
        elif skin_color is not None and part.role == "skin" and part.material != "generated":
            color = [*[float(c) for c in skin_color[:3]], 1.0]
        pbr = g.PbrMetallicRoughness(
            baseColorFactor=color, metallicFactor=0.0, roughnessFactor=0.75
        )
        if textured:
            key = id(part.texture)
            if key not in images:
                data, mime = _encode_image(part.texture)
                gltf.images.append(g.Image(bufferView=blob.view(data), mimeType=mime))
                if not gltf.samplers:
                    gltf.samplers.append(g.Sampler(magFilter=9729, minFilter=9987))
                gltf.textures.append(g.Texture(source=len(gltf.images) - 1, sampler=0))
                images[key] = len(gltf.textures) - 1
            pbr.baseColorTexture = g.TextureInfo(index=images[key])
        mesh_name = export_part_name(part, used)
        gltf.materials.append(
            g.Material(
                name=mesh_name,
                pbrMetallicRoughness=pbr,
                doubleSided=part.material == "generated",
            )
        )
        prim = g.Primitive(
            attributes=attrs,
            indices=blob.accessor(
                part.faces.astype(np.uint32).ravel(), "SCALAR", target=_ELEMENT_ARRAY_BUFFER
            ),
            material=len(gltf.materials) - 1,
        )
        mesh = g.Mesh(name=mesh_name, primitives=[prim], weights=None)
        cols: list[int] = []
        if deltas is not None:
            moving = np.abs(deltas[:, a:b]).reshape(len(names), -1).max(1) > 0
            cols = [int(j) for j in np.nonzero(moving)[0]]
            if cols:
                prim.targets = [
                    g.Attributes(
                        POSITION=blob.accessor(
                            deltas[j, a:b], "VEC3", target=_ARRAY_BUFFER, bounds=True
                        )
                    )
                    for j in cols
                ]
                mesh.weights = [0.0] * len(cols)
                mesh.extras = {"targetNames": [names[j] for j in cols]}
        if not cols:
            prim.targets = None
        gltf.meshes.append(mesh)
        gltf.nodes.append(
            g.Node(mesh=len(gltf.meshes) - 1, name=mesh_name, extras={"avhead_part": part.name})
        )
        if cols:
            node_targets.append((len(gltf.nodes) - 1, cols))
    if not gltf.nodes:
        raise ConfigError(f"{path}: every part of {head.source!r} is hidden: nothing to write")
    roots = list(range(len(gltf.nodes)))
    if camera is not None:
        scale = float(np.ptp(head.vertices, axis=0).max())
        gltf.cameras = [
            g.Camera(
                type="perspective",
                name="face",
                perspective=g.Perspective(
                    yfov=float(camera.yfov), aspectRatio=float(aspect), znear=1e-3 * scale,
                    zfar=100.0 * scale,
                ),
            )
        ]  # fmt: skip
        gltf.nodes.append(
            g.Node(camera=0, name="face camera", matrix=[float(x) for x in camera.pose.T.ravel()])
        )
        roots.append(len(gltf.nodes) - 1)
    gltf.scenes = [g.Scene(nodes=roots, extras=extras or None)]
    gltf.scene = 0
    if weights is not None and node_targets:
        times = np.arange(len(weights)) / float(fps)
        time_acc = blob.accessor(times, "SCALAR", bounds=True)
        anim = g.Animation(name="speech")
        for node, cols in node_targets:
            out = blob.accessor(weights[:, cols].ravel(), "SCALAR")
            anim.samplers.append(g.AnimationSampler(input=time_acc, output=out))
            anim.channels.append(
                g.AnimationChannel(
                    sampler=len(anim.samplers) - 1,
                    target=g.AnimationChannelTarget(node=node, path="weights"),
                )
            )
        gltf.animations = [anim]
    gltf.accessors = blob.accessors
    gltf.bufferViews = blob.views
    data = b"".join(blob.chunks)
    data += b"\0" * ((-len(data)) % 4)
    gltf.buffers = [g.Buffer(byteLength=len(data))]
    gltf.set_binary_blob(data)
    with atomic_path(path, suffix=".glb") as tmp:
        Path(tmp).write_bytes(b"".join(gltf.save_to_bytes()))
    return path


# ---------------------------------------------------------------------------------- reading


@dataclass
class GlbMesh:
    """One primitive of a glTF file in world coordinates (node transforms applied).

    Parameters
    ----------
    node : int
        Index of the node holding the mesh.
    name : str
        The mesh's name.
    positions : ndarray, shape (n, 3)
        Vertex positions, in world coordinates.
    target_names : tuple of str
        Names of the morph targets.
    targets : ndarray, shape (K, n, 3), optional
        Position deltas of the morph targets.
    weights : ndarray, shape (K,), optional
        Default morph weights.
    """

    node: int
    name: str
    positions: np.ndarray  # (n, 3)
    target_names: tuple[str, ...] = ()
    targets: np.ndarray | None = None  # (K, n, 3) position deltas
    weights: np.ndarray | None = None  # (K,) default weights


@dataclass
class GlbFile:
    """The decoded contents of a glTF file (:func:`read_glb`).

    Parameters
    ----------
    meshes : list of GlbMesh
        Every primitive, in world coordinates.
    animation : dict of int to (ndarray, ndarray)
        Per animated node: ``(times (T,), weights (T, K))``, from the first animation.
    extras : dict
        The scene's ``extras``.
    """

    meshes: list[GlbMesh]
    #: per animated node: (times (T,), weights (T, K)), from the first animation
    animation: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    extras: dict = field(default_factory=dict)


def _buffers(gltf, path: Path) -> list[bytes]:
    out = []
    for i, buf in enumerate(gltf.buffers):
        uri = getattr(buf, "uri", None)
        if not uri:
            out.append(gltf.binary_blob() if i == 0 else b"")
        elif uri.startswith("data:"):
            out.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            out.append((path.parent / uri).read_bytes())
    return out


def _read_accessor(gltf, buffers, index: int) -> np.ndarray:
    acc = gltf.accessors[index]
    n_comp = _COMPONENTS[acc.type]
    dtype = np.dtype(_DTYPES[acc.componentType])
    out = np.zeros((acc.count, n_comp), dtype=np.float64)
    if acc.bufferView is not None:
        view = gltf.bufferViews[acc.bufferView]
        data = buffers[view.buffer]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        stride = view.byteStride or dtype.itemsize * n_comp
        raw = np.frombuffer(
            data, dtype=np.uint8, count=stride * (acc.count - 1) + dtype.itemsize * n_comp,
            offset=start,
        )  # fmt: skip
        rows = np.lib.stride_tricks.as_strided(
            raw, shape=(acc.count, dtype.itemsize * n_comp), strides=(stride, 1)
        )
        out = np.ascontiguousarray(rows).view(dtype).reshape(acc.count, n_comp).astype(float)
    sparse = getattr(acc, "sparse", None)
    if sparse is not None and sparse.count:
        iv = gltf.bufferViews[sparse.indices.bufferView]
        idt = np.dtype(_DTYPES[sparse.indices.componentType])
        idx = np.frombuffer(
            buffers[iv.buffer], dtype=idt, count=sparse.count,
            offset=(iv.byteOffset or 0) + (sparse.indices.byteOffset or 0),
        )  # fmt: skip
        vv = gltf.bufferViews[sparse.values.bufferView]
        vals = np.frombuffer(
            buffers[vv.buffer], dtype=dtype, count=sparse.count * n_comp,
            offset=(vv.byteOffset or 0) + (sparse.values.byteOffset or 0),
        ).reshape(sparse.count, n_comp)  # fmt: skip
        out[idx.astype(np.int64)] = vals
    return out if n_comp > 1 else out[:, 0]


def _local_matrix(node) -> np.ndarray:
    if node.matrix:
        return np.asarray(node.matrix, dtype=float).reshape(4, 4).T
    m = np.eye(4)
    t = node.translation or [0, 0, 0]
    r = node.rotation or [0, 0, 0, 1]
    s = node.scale or [1, 1, 1]
    x, y, z, w = r
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m[:3, :3] = rot * np.asarray(s, dtype=float)
    m[:3, 3] = t
    return m


def read_glb(path) -> GlbFile:
    """Decode a glTF/GLB file's meshes (world coordinates), morph targets and first animation.

    Parameters
    ----------
    path : str or Path
        The ``.glb`` or ``.gltf`` file.

    Returns
    -------
    GlbFile
        The decoded meshes, animation and extras.

    Raises
    ------
    HeadError
        If the file cannot be read or decoded.
    """
    import pygltflib as g

    path = Path(path)
    try:
        gltf = g.GLTF2.load(str(path))
        if gltf is None:
            raise ValueError("not a glTF file")
        buffers = _buffers(gltf, path)
    except Exception as exc:  # pygltflib raises many types on corrupt input
        raise HeadError(f"cannot read glTF file {path}: {type(exc).__name__}: {exc}") from exc
    try:
        scene = gltf.scenes[gltf.scene or 0] if gltf.scenes else None
        roots = scene.nodes if scene is not None else list(range(len(gltf.nodes)))
        world: dict[int, np.ndarray] = {}
        stack = [(int(n), np.eye(4)) for n in roots]
        while stack:
            n, parent = stack.pop()
            m = parent @ _local_matrix(gltf.nodes[n])
            world[n] = m
            stack += [(int(c), m) for c in (gltf.nodes[n].children or [])]
        meshes = []
        for n in sorted(world):
            node = gltf.nodes[n]
            if node.mesh is None:
                continue
            mesh = gltf.meshes[node.mesh]
            m = world[n]
            extras = mesh.extras if isinstance(mesh.extras, dict) else {}
            for prim in mesh.primitives:
                pos = _read_accessor(gltf, buffers, prim.attributes.POSITION)
                pos = pos @ m[:3, :3].T + m[:3, 3]
                targets = prim.targets or []
                names: list[str] = []
                pextras = prim.extras if isinstance(prim.extras, dict) else {}
                given = extras.get("targetNames") or pextras.get("targetNames") or []
                deltas = []
                for j, t in enumerate(targets):
                    index = t.POSITION if isinstance(t, g.Attributes) else t.get("POSITION")
                    if index is None:
                        d = np.zeros_like(pos)
                    else:
                        d = _read_accessor(gltf, buffers, index) @ m[:3, :3].T
                    deltas.append(d)
                    if j < len(given):
                        names.append(str(given[j]))
                    elif index is not None and gltf.accessors[index].name:
                        names.append(str(gltf.accessors[index].name))
                    else:
                        names.append(f"target_{j}")
                meshes.append(
                    GlbMesh(
                        node=n,
                        name=str(mesh.name or node.name or f"mesh_{node.mesh}"),
                        positions=pos,
                        target_names=tuple(names),
                        targets=np.stack(deltas) if deltas else None,
                        weights=np.asarray(mesh.weights, float) if mesh.weights else None,
                    )
                )
        animation = {}
        if gltf.animations:
            anim = gltf.animations[0]
            for ch in anim.channels:
                if ch.target.path != "weights" or ch.target.node is None:
                    continue
                sampler = anim.samplers[ch.sampler]
                times = _read_accessor(gltf, buffers, sampler.input)
                values = _read_accessor(gltf, buffers, sampler.output)
                animation[int(ch.target.node)] = (times, values.reshape(len(times), -1))
        scene_extras = scene.extras if scene is not None and isinstance(scene.extras, dict) else {}
    except (AttributeError, IndexError, KeyError, TypeError, ValueError) as exc:
        raise HeadError(f"{path}: malformed glTF content: {type(exc).__name__}: {exc}") from exc
    return GlbFile(meshes=meshes, animation=animation, extras=scene_extras)


def evaluate_glb(glb: GlbFile, time: float) -> dict[int, np.ndarray]:
    """Vertices of every morphing mesh at ``time``, keyed by node index.

    Weights are linearly interpolated between their samples; meshes without animation are at
    their default weights.

    Parameters
    ----------
    glb : GlbFile
        The decoded file.
    time : float
        The time, in seconds.

    Returns
    -------
    dict of int to ndarray
        Vertex positions, shape (n, 3), of each mesh's node.
    """
    out = {}
    for mesh in glb.meshes:
        if mesh.targets is None:
            out[mesh.node] = mesh.positions
            continue
        if mesh.node in glb.animation:
            times, values = glb.animation[mesh.node]
            w = np.array([np.interp(time, times, values[:, j]) for j in range(values.shape[1])])
        else:
            w = mesh.weights if mesh.weights is not None else np.zeros(len(mesh.target_names))
        out[mesh.node] = mesh.positions + np.tensordot(w, mesh.targets, axes=(0, 0))
    return out


def read_morph_targets(path, head) -> tuple[tuple[str, ...], np.ndarray]:
    """All morph targets of a glTF head on ``head``.

    ``head`` is ``path`` as :func:`avhead.face.head.load_head` read it; names are as in the
    file (:func:`avhead.retarget.arkit.glb_blendshapes` keeps the ARKit-named ones).

    A part is matched to the primitive with the same vertices in the same order (trimesh keeps
    the file's order); a part made by a geometric split takes, per vertex, the target deltas of
    the nearest primitive vertex.

    Parameters
    ----------
    path : str or Path
        The glTF/GLB file.
    head : Head
        The head loaded from it.

    Returns
    -------
    names : tuple of str
        The morph target names.
    deltas : ndarray, shape (K, head.n_vertices, 3)
        Their deltas on the head's stacked vertices.

    Raises
    ------
    HeadError
        If the file cannot be read.
    """
    from scipy.spatial import cKDTree

    glb = read_glb(path)
    all_names: list[str] = []
    for m in glb.meshes:
        for n in m.target_names:
            if n not in all_names:
                all_names.append(n)
    deltas = np.zeros((len(all_names), head.n_vertices, 3))
    if not all_names:
        return (), deltas
    stacked = []
    for m in glb.meshes:
        full = np.zeros((len(all_names), len(m.positions), 3))
        if m.targets is not None:
            for j, n in enumerate(m.target_names):
                full[all_names.index(n)] = m.targets[j]
        stacked.append(full)
    used = set()
    unmatched = []
    for k, part in enumerate(head.parts):
        a, b = int(head.offsets[k]), int(head.offsets[k + 1])
        for i, m in enumerate(glb.meshes):
            if i in used or m.positions.shape != part.vertices.shape:
                continue
            scale = float(np.ptp(m.positions, axis=0).max()) or 1.0
            if np.allclose(m.positions, part.vertices, atol=1e-5 * scale, rtol=0):
                deltas[:, a:b] = stacked[i]
                used.add(i)
                break
        else:
            unmatched.append(k)
    if unmatched:
        pos = np.concatenate([m.positions for m in glb.meshes])
        tree = cKDTree(pos)
        every = np.concatenate(stacked, axis=1)
        for k in unmatched:
            a, b = int(head.offsets[k]), int(head.offsets[k + 1])
            _, near = tree.query(head.parts[k].vertices)
            deltas[:, a:b] = every[:, near]
    return tuple(all_names), deltas


def glb_json(path) -> dict:
    """The JSON chunk of a .glb (for inspection and tests)."""
    data = Path(path).read_bytes()
    length = int.from_bytes(data[12:16], "little")
    return json.loads(data[20 : 20 + length])
