"""Target heads: load glTF/GLB, OBJ(+MTL) and PLY through trimesh, keep their parts and roles.

A :class:`Head` is a tuple of :class:`Part` objects (one per mesh of a glTF scene, one per
material group of an OBJ), each with its vertices, triangles, UVs, normals, texture image and
base colour, plus a *role* that says how the part moves when the face talks:

``skin``
    driven by Candide-3 through the UV interpolation of :mod:`avhead.retarget`;
``eyes``, ``upper_teeth``
    rigid with the skull (they never move under mouth units);
``lower_teeth``, ``tongue``
    follow the jaw;
``other``
    follows the nearest skin vertex (eyelashes, eyebrows, beards, tear films...).

Roles are guessed from part and material names (:func:`guess_role`) and can be overridden with
``roles={"part name": "role"}``. A part whose name says teeth without saying upper or lower is
split geometrically into its upper and lower arch (connected components on either side of the
largest vertical gap between them); a part named gums-and-tongue is split into upper gums, lower
gums and tongue (by height relative to the occlusal plane of the teeth, and by distance from the
lower teeth). "Vertical" is the head's ``up`` axis, +y by default (the glTF convention).

Vertices that are one point of the surface but were split by the file format (UV seams, one
vertex list per glTF primitive) share a *weld id* (:attr:`Head.weld`): the retargeting gives
them one displacement, so UV seams never tear. For OBJ files the weld ids are the file's own
vertex numbers; for other formats coincident vertices are welded unless their normals differ by
more than 60 degrees (the touching lips of a closed mouth face opposite ways), or they are of
one part with one UV (no reason to split them but being two points: a slit's edges, closed
eyelids), or welding them would make an edge non-manifold.

Texture convention: ``Part.texture`` is an image array whose row 0 is the top of the image; a
vertex with texture coordinate ``(u, v)`` samples column ``u * W`` and row ``(1 - v) * H``
(OpenGL's convention, which pyrender follows).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from avhead.errors import HeadError

__all__ = [
    "ROLES",
    "REFERENCE_HEADS",
    "Part",
    "Head",
    "load_head",
    "resolve_head",
    "guess_role",
]

_log = logging.getLogger(__name__)

#: The roles a part can take (see the module docstring for what each means).
ROLES: tuple[str, ...] = ("skin", "eyes", "upper_teeth", "lower_teeth", "tongue", "other")

#: Reference heads by name: files relative to the data folder (:func:`avhead.data.data_path`).
#: ``texture`` is attached when the file carries none; ``flip_texture_v`` flips the image
#: vertically (Lee Perry-Smith's UVs, as trimesh reads them, address the image bottom-up).
REFERENCE_HEADS: dict[str, dict] = {
    "lee-perry-smith": {
        "path": "heads/lee-perry-smith/LeePerrySmith.glb",
        "texture": "heads/lee-perry-smith/Map-COL.jpg",
        "flip_texture_v": True,
    },
    "ict-facekit": {"path": "heads/ict-facekit/generic_neutral_mesh.obj"},
}

_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")

# (pattern, role) tried in order on "part name + material name", lower-cased.
_ROLE_PATTERNS: tuple[tuple[str, str], ...] = (
    (r"gum.*tongue|tongue.*gum", "mouth"),  # split geometrically
    (r"tongue", "tongue"),
    (r"(upper|top|maxill).*(teeth|tooth|gum)|(teeth|tooth|gum).*(upper|top)", "upper_teeth"),
    (
        r"(lower|bottom|mandib|jaw).*(teeth|tooth|gum)|(teeth|tooth|gum).*(lower|bottom)",
        "lower_teeth",
    ),
    (r"teeth|tooth|dent", "teeth"),  # split geometrically
    (r"gum", "mouth"),
    (r"lash|brow|lacrimal|tear|occlusion|eyeblend|eye_?blend|hair|beard|mustache", "other"),
    (r"eye|iris|sclera|cornea|pupil", "eyes"),
    (r"skin|face|head|body|neck|scalp|ear|skull", "skin"),
)


def guess_role(name: str, material: str | None = None) -> str | None:
    """The role suggested by a part's name and material, or ``None`` when nothing matches.

    Besides the :data:`ROLES` it may return ``"teeth"`` (upper and lower teeth in one part) or
    ``"mouth"`` (gums and tongue in one part): :func:`load_head` splits those geometrically.

    Parameters
    ----------
    name : str
        The part's name.
    material : str, optional
        Its material's name.

    Returns
    -------
    str or None
        The suggested role.
    """
    text = f"{name} {material or ''}".lower()
    for pattern, role in _ROLE_PATTERNS:
        if re.search(pattern, text):
            return role
    return None


@dataclass(frozen=True, eq=False)
class Part:
    """One mesh of a head: geometry, texture coordinates, appearance and role.

    Parameters
    ----------
    name : str
        The part's name.
    role : str
        One of :data:`ROLES`.
    vertices : ndarray, shape (n, 3)
        Vertex positions, in head units.
    faces : ndarray of int, shape (m, 3)
        Triangles, indices into ``vertices``.
    normals : ndarray, shape (n, 3)
        Unit vertex normals.
    uv : ndarray, shape (n, 2), optional
        Texture coordinates, OpenGL convention.
    texture : ndarray of uint8, shape (h, w, 3 or 4), optional
        Colour texture, row 0 at the top.
    color : tuple of float
        Base colour, RGBA 0-1.
    material : str, optional
        The material's name.
    weld : ndarray of int, shape (n,), optional
        Weld ids (see :attr:`Head.weld`).
    """

    name: str
    role: str
    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int64, indices into vertices
    normals: np.ndarray  # (n, 3) unit vertex normals
    uv: np.ndarray | None = None  # (n, 2) texture coordinates, OpenGL convention
    texture: np.ndarray | None = None  # (h, w, 3|4) uint8, row 0 at the top
    color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)  # base colour, RGBA 0-1
    material: str | None = None
    weld: np.ndarray | None = None  # (n,) int: weld ids, see Head.weld

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])


@dataclass(frozen=True, eq=False)
class Head:
    """A target head: its parts, where it came from, and the weld of split vertices.

    Parameters
    ----------
    parts : tuple of Part
        The meshes.
    source : str
        Reference-head name or file path.
    up : tuple of float
        The head's up axis; default +y.
    sha256 : str
        Hash of the head file (empty if unknown).
    """

    parts: tuple[Part, ...]
    source: str = ""
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    sha256: str = ""

    # ------------------------------------------------------------------ stacked views
    @cached_property
    def offsets(self) -> np.ndarray:
        """Start of each part in the stacked vertex array, shape ``(n_parts + 1,)``."""
        return np.concatenate([[0], np.cumsum([p.n_vertices for p in self.parts])]).astype(int)

    @property
    def n_vertices(self) -> int:
        return int(self.offsets[-1])

    @cached_property
    def vertices(self) -> np.ndarray:
        """All parts' vertices stacked in part order, shape ``(n_vertices, 3)``."""
        return np.concatenate([p.vertices for p in self.parts])

    @cached_property
    def faces(self) -> np.ndarray:
        """All triangles, indexing :attr:`vertices`, shape ``(n_faces, 3)``."""
        return np.concatenate([p.faces + o for p, o in zip(self.parts, self.offsets, strict=False)])

    @cached_property
    def vertex_part(self) -> np.ndarray:
        """Part index of every stacked vertex, shape ``(n_vertices,)``."""
        return np.repeat(np.arange(len(self.parts)), np.diff(self.offsets))

    @cached_property
    def vertex_role(self) -> np.ndarray:
        """Role name of every stacked vertex, shape ``(n_vertices,)``."""
        return np.array([p.role for p in self.parts], dtype=object)[self.vertex_part]

    @cached_property
    def weld(self) -> np.ndarray:
        """Weld id of every stacked vertex, shape ``(n_vertices,)``, ids ``0 .. n_welded - 1``.

        Vertices with the same weld id are one point of the surface.
        """
        raw = np.concatenate(
            [
                p.weld if p.weld is not None else -1 - np.arange(p.n_vertices) - o
                for p, o in zip(self.parts, self.offsets, strict=False)
            ]
        )
        _, ids = np.unique(raw, return_inverse=True)
        return ids.astype(np.int64)

    @property
    def n_welded(self) -> int:
        return int(self.weld.max()) + 1 if self.n_vertices else 0

    @cached_property
    def welded_vertices(self) -> np.ndarray:
        """One position per weld id (the first member's), shape ``(n_welded, 3)``."""
        first = np.full(self.n_welded, -1)
        first[self.weld[::-1]] = np.arange(self.n_vertices)[::-1]
        return self.vertices[first]

    @cached_property
    def welded_faces(self) -> np.ndarray:
        """Triangles over weld ids, shape ``(n_faces, 3)``."""
        return self.weld[self.faces]

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise HeadError(
            f"{self.source}: no part named {name!r} (parts: {', '.join(self.part_names)})"
        )

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.parts)

    @property
    def roles(self) -> dict[str, str]:
        """Part name -> role."""
        return {p.name: p.role for p in self.parts}

    def role_mask(self, *roles: str) -> np.ndarray:
        """Boolean mask over stacked vertices whose part has one of ``roles``."""
        return np.isin(self.vertex_role.astype(str), roles)

    @cached_property
    def skin_has_uv(self) -> bool:
        skin = [p for p in self.parts if p.role == "skin"]
        return bool(skin) and all(p.uv is not None for p in skin)

    def with_roles(self, roles: Mapping[str, str]) -> Head:
        """A copy with some parts' roles replaced (``{part name: role}``)."""
        _check_roles(roles, self.part_names, self.source)
        parts = tuple(replace(p, role=roles.get(p.name, p.role)) for p in self.parts)
        return replace(self, parts=parts)

    def with_vertices(self, vertices: np.ndarray) -> Head:
        """A copy with new stacked vertex positions (normals recomputed)."""
        vertices = np.asarray(vertices, dtype=float)
        if vertices.shape != (self.n_vertices, 3):
            raise HeadError(
                f"expected vertices of shape {(self.n_vertices, 3)}, got {vertices.shape}"
            )
        parts = []
        for p, a, b in zip(self.parts, self.offsets[:-1], self.offsets[1:], strict=False):
            v = vertices[a:b]
            parts.append(replace(p, vertices=v, normals=vertex_normals(v, p.faces)))
        return replace(self, parts=tuple(parts))

    @cached_property
    def scale(self) -> float:
        """Diagonal of the skin's bounding box (all parts' if there is no skin)."""
        mask = self.role_mask("skin")
        points = self.vertices[mask] if mask.any() else self.vertices
        return float(np.linalg.norm(points.max(0) - points.min(0)))


# ---------------------------------------------------------------------------------- geometry


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, shape ``(n_vertices, 3)`` (zero-area -> +z)."""
    vertices = np.asarray(vertices, dtype=float)
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_n)
    length = np.linalg.norm(normals, axis=1)
    bad = length <= 1e-20
    normals[bad] = (0.0, 0.0, 1.0)
    length[bad] = 1.0
    return normals / length[:, None]


def _same_uv(a: int, b: int, uv: np.ndarray | None, part: np.ndarray | None) -> bool:
    """Two vertices of one part with the same texture coordinate (a file has no reason to
    split such a vertex: they are two points of the surface, such as the edges of a slit)."""
    if uv is None or part is None or part[a] != part[b]:
        return False
    ua, ub = uv[a], uv[b]
    if np.isnan(ua).any() or np.isnan(ub).any():
        return False
    return bool(np.allclose(ua, ub, atol=1e-9))


def _weld_by_position(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    tol: float,
    normals: np.ndarray | None = None,
    uv: np.ndarray | None = None,
    part: np.ndarray | None = None,
    max_angle: float = 60.0,
) -> np.ndarray:
    """Weld ids for coincident vertices.

    Coincident vertices are one surface point split by a UV seam or a part boundary, unless
    their ``normals`` differ by more than ``max_angle`` degrees (the two lips of a closed mouth
    touch with opposite normals), or they are of the same ``part`` with the same ``uv`` (NaN
    where none; a file splits a vertex where its UV differs: two vertices with one UV are two
    points of the surface, such as the edges of a slit or of closed eyelids), or welding them
    would make an edge non-manifold.
    """
    if len(vertices) == 0:
        return np.zeros(0, dtype=np.int64)
    keys = np.round(vertices / tol).astype(np.int64)
    _, ids = np.unique(keys, axis=0, return_inverse=True)
    ids = ids.ravel().astype(np.int64)
    if normals is not None:
        counts = np.bincount(ids)
        shared = np.nonzero(counts[ids] > 1)[0]
        if len(shared):
            cos_max = np.cos(np.radians(max_angle))
            next_id = int(ids.max()) + 1
            order = shared[np.argsort(ids[shared], kind="stable")]
            groups = np.split(order, np.nonzero(np.diff(ids[order]))[0] + 1)
            for group in groups:
                leaders: list[int] = []
                for member in group:
                    match = next(
                        (
                            g
                            for g in leaders
                            if normals[g] @ normals[member] >= cos_max
                            and not _same_uv(g, member, uv, part)
                        ),
                        None,
                    )
                    if match is None:
                        if leaders:
                            ids[member] = next_id
                            next_id += 1
                        leaders.append(int(member))
                    else:
                        ids[member] = ids[match]
    welded = ids[faces]
    edges = np.sort(np.concatenate([welded[:, [0, 1]], welded[:, [1, 2]], welded[:, [2, 0]]]), 1)
    edges = edges[edges[:, 0] != edges[:, 1]]
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    bad = np.unique(uniq[counts > 2])
    if len(bad):
        # Welding these groups glues two sheets together (e.g. touching lips): keep them apart.
        _log.debug("not welding %d coincident vertex groups (non-manifold)", len(bad))
        revert = np.isin(ids, bad)
        ids = ids.copy()
        ids[revert] = ids.max() + 1 + np.arange(int(revert.sum()))
    return ids


# ---------------------------------------------------------------------------------- loading


def resolve_head(head: str | Path) -> tuple[Path, dict]:
    """Path and loading options of a head given as a reference name or a file path.

    Parameters
    ----------
    head : str or Path
        A name in :data:`REFERENCE_HEADS` or a file path.

    Returns
    -------
    path : Path
        The head file.
    options : dict
        Loading options of a reference head (``texture``, ``flip_texture_v``); empty for a file.

    Raises
    ------
    HeadError
        If ``head`` is neither a reference head nor an existing file of a supported format.
    DataError
        If a reference head's files are not in the data folder.
    """
    name = str(head)
    if name in REFERENCE_HEADS:
        from avhead.data import data_path

        spec = REFERENCE_HEADS[name]
        options = {}
        if "texture" in spec:
            options["texture"] = data_path(spec["texture"])
            options["flip_texture_v"] = spec.get("flip_texture_v", False)
        return data_path(spec["path"]), options
    path = Path(head).expanduser()
    if not path.is_file():
        raise HeadError(
            f"head {name!r} is neither a reference head ({', '.join(REFERENCE_HEADS)}) "
            "nor an existing file"
        )
    if path.suffix.lower() not in _SUFFIXES:
        raise HeadError(
            f"{path}: unsupported head format {path.suffix!r} (expected one of "
            f"{', '.join(_SUFFIXES)})"
        )
    return path, {}


def load_head(
    head: str | Path,
    *,
    roles: Mapping[str, str] | None = None,
    texture: str | Path | np.ndarray | None = None,
    flip_texture_v: bool | None = None,
    up: Sequence[float] = (0.0, 1.0, 0.0),
    require_uv: bool = False,
) -> Head:
    """Load a head from a file (glTF/GLB, OBJ+MTL, PLY) or a reference-head name.

    Parameters
    ----------
    head : str or Path
        A file path or a name in :data:`REFERENCE_HEADS` (``"lee-perry-smith"``,
        ``"ict-facekit"``).
    roles : mapping, optional
        ``{part name: role}`` overriding the guessed roles. A name may be a part of the file
        (then that part is not split) or a part made by the geometric split (``"M_Teeth:upper"``).
    texture : path or array, optional
        Colour texture for the skin parts that carry UVs but no image.
    flip_texture_v : bool, optional
        Flip the texture image vertically (see :data:`REFERENCE_HEADS`).
    up : (3,) float
        The head's up axis, used to split teeth and gums into upper and lower.
    require_uv : bool
        Raise :class:`HeadError` when a skin part has no texture coordinates (otherwise the
        retargeting falls back to a frontal projection, see :mod:`avhead.retarget`).

    Returns
    -------
    Head
        The head, parts with roles assigned.

    Raises
    ------
    HeadError
        If the head cannot be found or read, ``up`` is not a non-zero 3-vector, or (with
        ``require_uv``) a skin part has no texture coordinates.
    """
    path, options = resolve_head(head)
    if texture is None:
        texture = options.get("texture")
    if flip_texture_v is None:
        flip_texture_v = bool(options.get("flip_texture_v", False))
    source = str(head) if str(head) in REFERENCE_HEADS else str(path)
    up_axis = np.asarray(up, dtype=float)
    if up_axis.shape != (3,) or not np.linalg.norm(up_axis) > 0:
        raise HeadError(f"up must be a non-zero 3-vector, got {up!r}")
    up_axis = up_axis / np.linalg.norm(up_axis)

    from avhead.face.head_cache import cached_parts

    sha256 = _sha256(path)
    roles = dict(roles or {})
    parts = cached_parts(
        path,
        sha256,
        lambda p: _prepare_parts(p, source=source, roles=roles, up_axis=up_axis),
        part_type=Part,
        variant=[sorted(roles.items()), up_axis.tolist()],
    )
    if texture is not None:
        image = _load_image(texture, flip_texture_v)
        parts = [
            replace(p, texture=image) if p.uv is not None and p.texture is None else p
            for p in parts
        ]
    elif flip_texture_v:
        parts = [
            replace(p, texture=p.texture[::-1].copy()) if p.texture is not None else p
            for p in parts
        ]

    head_obj = Head(parts=tuple(parts), source=source, up=tuple(up_axis.tolist()), sha256=sha256)
    if not head_obj.role_mask("skin").any():
        raise HeadError(f"{source}: no part has the role 'skin' (roles: {head_obj.roles})")
    if require_uv:
        for p in head_obj.parts:
            if p.role == "skin" and p.uv is None:
                raise HeadError(
                    f"{source}: skin part {p.name!r} has no texture coordinates (UVs); "
                    "the paper's interpolation needs them"
                )
    return head_obj


def _prepare_parts(
    path: Path, *, source: str, roles: Mapping[str, str], up_axis: np.ndarray
) -> list[Part]:
    """The file's parts with their roles, teeth and gums split into upper and lower (what
    :func:`load_head` caches; textures given apart are applied afterwards)."""
    raw = _read_parts(path)
    _check_finite(raw, source)
    parts: list[Part] = []
    for p in raw:
        if p.name in roles:
            parts.append(replace(p, role=roles[p.name]))
            continue
        guessed = guess_role(p.name, p.material) or "skin"
        parts.append(replace(p, role=guessed))
    parts = _split_mouth_parts(parts, up_axis)
    _check_roles(roles, tuple(p.name for p in parts) + tuple(p.name for p in raw), source)
    return [replace(p, role=roles.get(p.name, p.role)) for p in parts]


def _check_finite(parts: Sequence[Part], source: str) -> None:
    """Refuse NaN or infinite vertex coordinates, naming the part and the first vertex."""
    for p in parts:
        bad = np.flatnonzero(~np.isfinite(np.asarray(p.vertices, dtype=float)).all(axis=1))
        if bad.size:
            v = int(bad[0])
            more = f" (and {bad.size - 1} more)" if bad.size > 1 else ""
            raise HeadError(
                f"{source}: part {p.name!r}, vertex {v} is not a finite point "
                f"{tuple(float(x) for x in p.vertices[v])}{more}; every vertex needs three "
                "finite coordinates"
            )


_WARNED_UNTEXTURED: set[str] = set()


def with_texture(
    head: Head, texture: str | Path | np.ndarray, *, flip_texture_v: bool = False
) -> Head:
    """``head`` with ``texture`` on every part that has UVs but no image (a loaded head or a
    rig's prepared head)."""
    image = _load_image(texture, flip_texture_v)
    parts = tuple(
        replace(p, texture=image) if p.uv is not None and p.texture is None else p
        for p in head.parts
    )
    return replace(head, parts=parts)


def warn_if_untextured(head: Head) -> bool:
    """Log a warning, once per head source, when no skin part has a texture image (the head
    then renders in a flat grey-beige). Returns whether the head is untextured."""
    skin = [p for p in head.parts if p.role == "skin"]
    if not skin or any(p.texture is not None for p in skin):
        return False
    if head.source not in _WARNED_UNTEXTURED:
        _WARNED_UNTEXTURED.add(head.source)
        with_uv = any(p.uv is not None for p in skin)
        _log.warning(
            "head %s has no texture image%s: it renders untextured (flat grey); give the "
            'image with --texture IMAGE (in a protocol: [head] texture = "IMAGE")',
            head.source,
            "" if with_uv else " and no texture coordinates",
        )
    return True


def _check_roles(roles: Mapping[str, str], names: Sequence[str], source: str) -> None:
    for name, role in roles.items():
        if role not in ROLES:
            raise HeadError(
                f"{source}: role {role!r} for part {name!r} is not one of {', '.join(ROLES)}"
            )
        if name not in names:
            raise HeadError(
                f"{source}: roles name a part {name!r} that the head does not have "
                f"(parts: {', '.join(dict.fromkeys(names))})"
            )


def _sha256(path: Path) -> str:
    from avhead.validation import sha256_file

    return sha256_file(path)


def _load_image(texture, flip: bool) -> np.ndarray:
    if isinstance(texture, np.ndarray):
        image = texture
    else:
        from PIL import Image, UnidentifiedImageError

        try:
            with Image.open(texture) as im:
                image = np.asarray(im.convert("RGB"))
        except (OSError, UnidentifiedImageError) as exc:
            raise HeadError(f"cannot read texture image {texture}: {exc}") from exc
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in (3, 4) or image.dtype != np.uint8:
        raise HeadError(
            f"texture must be an (h, w, 3|4) uint8 image, got {image.shape} {image.dtype}"
        )
    return np.ascontiguousarray(image[::-1] if flip else image)


def _material_appearance(material) -> tuple[np.ndarray | None, tuple, str | None]:
    """(texture image or None, RGBA colour, material name) of a trimesh material."""
    if material is None:
        return None, (0.8, 0.8, 0.8, 1.0), None
    name = getattr(material, "name", None)
    image = getattr(material, "baseColorTexture", None)
    if image is None:
        image = getattr(material, "image", None)
    color = getattr(material, "baseColorFactor", None)
    if color is None:
        color = getattr(material, "diffuse", None)
    if color is None:
        color = np.array([204, 204, 204, 255])
    color = np.asarray(color, dtype=float).ravel()
    if color.max() > 1.0:
        color = color / 255.0
    if color.size == 3:
        color = np.append(color, 1.0)
    tex = None
    if image is not None:
        tex = np.asarray(image.convert("RGBA" if image.mode in ("RGBA", "LA") else "RGB"))
    return tex, tuple(float(c) for c in color[:4]), name


def _read_parts(path: Path) -> list[Part]:
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="scene", process=False)
    except Exception as exc:  # trimesh raises many types on corrupt input
        raise HeadError(f"cannot read head file {path}: {type(exc).__name__}: {exc}") from exc
    geometry_nodes = list(loaded.graph.nodes_geometry)
    parts: list[Part] = []
    names_seen: set[str] = set()
    for node in geometry_nodes:
        transform, geom_name = loaded.graph.get(node)
        mesh = loaded.geometry.get(geom_name)
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            continue
        vertices = np.asarray(mesh.vertices, dtype=float)
        normals = np.asarray(mesh.vertex_normals, dtype=float)
        if not np.allclose(transform, np.eye(4)):
            vertices = vertices @ transform[:3, :3].T + transform[:3, 3]
            normals = normals @ np.linalg.inv(transform[:3, :3])
            normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-20)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        uv = None
        visual = mesh.visual
        if getattr(visual, "kind", None) == "texture" and getattr(visual, "uv", None) is not None:
            uv_arr = np.asarray(visual.uv, dtype=float)
            if uv_arr.shape == (len(vertices), 2) and np.all(np.isfinite(uv_arr)):
                uv = uv_arr
        texture, color, material = _material_appearance(getattr(visual, "material", None))
        if getattr(visual, "kind", None) == "vertex":
            color = tuple(float(c) for c in np.asarray(visual.vertex_colors)[:, :4].mean(0) / 255)
        name = str(node if node != geom_name and geom_name in names_seen else geom_name)
        while name in names_seen:
            name += "_"
        names_seen.add(name)
        parts.append(
            Part(
                name=name,
                role="skin",
                vertices=vertices,
                faces=faces,
                normals=normals,
                uv=uv,
                texture=texture if uv is not None else None,
                color=color,
                material=material,
            )
        )
    if not parts:
        raise HeadError(f"{path}: the file holds no triangle mesh (an empty scene or only points)")
    return _assign_welds(parts, path)


def _assign_welds(parts: list[Part], path: Path) -> list[Part]:
    vertices = np.concatenate([p.vertices for p in parts])
    offsets = np.concatenate([[0], np.cumsum([p.n_vertices for p in parts])])
    ids = None
    if path.suffix.lower() == ".obj":
        ids = _obj_vertex_ids(path, parts)
    if ids is None:
        faces = np.concatenate([p.faces + o for p, o in zip(parts, offsets, strict=False)])
        extent = float(np.linalg.norm(vertices.max(0) - vertices.min(0))) or 1.0
        normals = np.concatenate([p.normals for p in parts])
        uv = np.concatenate(
            [p.uv if p.uv is not None else np.full((p.n_vertices, 2), np.nan) for p in parts]
        )
        part = np.repeat(np.arange(len(parts)), [p.n_vertices for p in parts])
        ids = _weld_by_position(
            vertices, faces, tol=1e-7 * extent, normals=normals, uv=uv, part=part
        )
    return [
        replace(p, weld=ids[a:b]) for p, a, b in zip(parts, offsets[:-1], offsets[1:], strict=False)
    ]


def _obj_vertex_ids(path: Path, parts: list[Part]) -> np.ndarray | None:
    """The OBJ file's own vertex number of every loaded vertex (None if it cannot be matched).

    trimesh splits an OBJ vertex into one vertex per (position, texture coordinate) pair; the
    pair identifies the file's vertex again. Where two file vertices share both (touching lips
    with a frontal UV map), the loaded triangle is matched to the file polygon holding its
    corners, which says which file vertex each corner is.
    """
    text = path.read_text(errors="replace")
    v_lines = re.findall(r"^v\s+(\S+)\s+(\S+)\s+(\S+)", text, flags=re.MULTILINE)
    vt_lines = re.findall(r"^vt\s+(\S+)\s+(\S+)", text, flags=re.MULTILINE)
    face_lines = re.findall(r"^f\s+(.*)$", text, flags=re.MULTILINE)
    try:
        v = np.array(v_lines, dtype=float).reshape(-1, 3)
        vt = np.array(vt_lines, dtype=float).reshape(-1, 2)
        polygons = []
        for line in face_lines:
            corners = []
            for token in line.split():
                fields = token.split("/")
                a = int(fields[0])
                b = int(fields[1]) if len(fields) > 1 and fields[1] else 0
                corners.append(
                    (len(v) + a if a < 0 else a - 1, len(vt) + b if b < 0 else b - 1, b != 0)
                )
            polygons.append(corners)
    except ValueError:
        return None
    if len(v) == 0 or not polygons:
        return None

    def key(a: int, b: int, has_t: bool) -> bytes:
        return v[a].tobytes() + (vt[b].tobytes() if has_t and 0 <= b < len(vt) else b"")

    owners: dict[bytes, set[int]] = {}
    poly_keys = []
    for poly in polygons:
        keys = {}
        for a, b, t in poly:
            k = key(a, b, t)
            keys[k] = a
            owners.setdefault(k, set()).add(a)
        poly_keys.append(keys)
    by_key: dict[bytes, list[int]] = {}
    ambiguous = {k for k, s in owners.items() if len(s) > 1}
    if ambiguous:
        for pi, keys in enumerate(poly_keys):
            for k in keys:
                if k in ambiguous:
                    by_key.setdefault(k, []).append(pi)
    ids = []
    for p in parts:
        local = np.full(p.n_vertices, -1, dtype=np.int64)
        keys = [
            p.vertices[k].tobytes() + (p.uv[k].tobytes() if p.uv is not None else b"")
            for k in range(p.n_vertices)
        ]
        for k, kk in enumerate(keys):
            s = owners.get(kk)
            if s is None:
                return None
            if len(s) == 1:
                local[k] = next(iter(s))
        if (local < 0).any():
            for tri in p.faces:
                tri_keys = [keys[c] for c in tri]
                for c, kk in zip(tri, tri_keys, strict=True):
                    if local[c] >= 0:
                        continue
                    for pi in by_key.get(kk, []):
                        if all(t in poly_keys[pi] for t in tri_keys):
                            local[c] = poly_keys[pi][kk]
                            break
            if (local < 0).any():
                return None
        ids.append(local)
    return np.concatenate(ids)


# ---------------------------------------------------------------------------------- splits


def _components(n: int, faces: np.ndarray) -> np.ndarray:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _split_part(
    part: Part, labels: np.ndarray, names_roles: Sequence[tuple[str, str]]
) -> list[Part]:
    """Split ``part`` by a per-vertex label; a face goes to the label most of its vertices have."""
    f = labels[part.faces]
    face_label = np.where(f[:, 1] == f[:, 2], f[:, 1], f[:, 0])
    out = []
    for label, (suffix, role) in enumerate(names_roles):
        faces = part.faces[face_label == label]
        if len(faces) == 0:
            continue
        keep = np.unique(faces)
        remap = np.full(part.n_vertices, -1)
        remap[keep] = np.arange(len(keep))
        out.append(
            replace(
                part,
                name=f"{part.name}:{suffix}",
                role=role,
                vertices=part.vertices[keep],
                faces=remap[faces],
                normals=part.normals[keep],
                uv=None if part.uv is None else part.uv[keep],
                weld=None if part.weld is None else part.weld[keep],
            )
        )
    return out


def _largest_gap_split(heights: np.ndarray) -> float:
    """The middle of the largest gap between sorted values."""
    order = np.sort(heights)
    if len(order) < 2:
        return float(order[0]) if len(order) else 0.0
    k = int(np.argmax(np.diff(order)))
    return float(0.5 * (order[k] + order[k + 1]))


def _upper_mask(part: Part, up: np.ndarray) -> tuple[np.ndarray, float]:
    """Upper-arch vertices of a teeth part and the height of the split (occlusal plane).

    Teeth are separate connected components: the components are split at the largest gap
    between their mean heights. A single connected mesh is split at the largest gap between
    vertex heights.
    """
    h = part.vertices @ up
    labels = _components(part.n_vertices, part.faces)
    n_comp = int(labels.max()) + 1
    if n_comp >= 2:
        comp_h = np.bincount(labels, weights=h) / np.bincount(labels)
        split = _largest_gap_split(comp_h)
        return comp_h[labels] > split, split
    split = _largest_gap_split(h)
    return h > split, split


def _split_mouth_parts(parts: list[Part], up: np.ndarray) -> list[Part]:
    """Split 'teeth' parts into upper/lower arches and 'mouth' parts into gums and tongue.

    Gums and tongue: vertices above the occlusal plane of the teeth are the upper gums (rigid
    with the skull), those below it are the lower gums when they lie within 8 % of the lower
    arch's size from a lower tooth, the tongue otherwise (both follow the jaw). Without a teeth
    part the split height is the median vertex height.
    """
    splits = {p.name: _upper_mask(p, up) for p in parts if p.role == "teeth"}
    occlusal = float(np.mean([s for _, s in splits.values()])) if splits else None
    lower_teeth = [p.vertices[~splits[p.name][0]] for p in parts if p.name in splits]
    out: list[Part] = []
    for p in parts:
        if p.role == "teeth":
            upper = splits[p.name][0]
            labels = np.where(upper, 0, 1)
            out += _split_part(p, labels, (("upper", "upper_teeth"), ("lower", "lower_teeth")))
        elif p.role == "mouth":
            h = p.vertices @ up
            split = occlusal if occlusal is not None else float(np.median(h))
            labels = np.where(h > split, 0, 1)
            teeth = np.concatenate(lower_teeth) if lower_teeth else np.zeros((0, 3))
            if len(teeth):
                from scipy.spatial import cKDTree

                dist = cKDTree(teeth).query(p.vertices)[0]
                extent = float(np.linalg.norm(teeth.max(0) - teeth.min(0)))
                labels[(labels == 1) & (dist > 0.08 * extent)] = 2
            out += _split_part(
                p,
                labels,
                (("upper", "upper_teeth"), ("lower", "lower_teeth"), ("tongue", "tongue")),
            )
        else:
            out.append(p)
    return out
