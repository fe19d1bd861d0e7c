"""Candide-3: the WFM file parser, the deformable model g(σ, α) = ḡ + Sσ + Aα, pose and projection.

Everything comes from the WFM file (Ahlberg 2001, version 3.1.6 in the reference data): the
113 vertices, 184 triangles, 65 animation units and 14 shape units are parsed, never
hard-coded. Coordinates are the file's: x to the model's left, y up, z towards the viewer.

The paper's visual features are four mouth animation units, :data:`MOUTH_UNITS`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from avhead.errors import ConfigError, DataError

__all__ = [
    "MOUTH_UNITS",
    "Unit",
    "Candide",
    "Pose",
    "parse_wfm",
    "load_candide",
    "rotation_matrix",
    "weak_perspective",
    "pinhole",
]

#: AUV0 upper lip raiser, AUV11 jaw drop, AUV2 lip stretcher, AUV14 lip corner depressor.
MOUTH_UNITS: tuple[str, ...] = ("AUV0", "AUV11", "AUV2", "AUV14")

CANDIDE_RELPATH = "candide3/candide3.wfm"

_SECTIONS = (
    "VERTEX LIST",
    "FACE LIST",
    "ANIMATION UNITS LIST",
    "SHAPE UNITS LIST",
    "ANIMATION PARAMETERS",
    "SHAPE PARAMETERS",
    "TEXTURE",
    "GLOBAL MOTION",
)


@dataclass(frozen=True, eq=False)
class Unit:
    """One animation or shape unit: per-vertex displacements for a unit parameter value.

    Parameters
    ----------
    name : str
        The short id (``"AUV11"``, ``"FAP3"``, or the shape unit's title).
    description : str
        The rest of its header line.
    vertices : ndarray of int, shape (k,)
        Indices of the vertices the unit moves.
    deltas : ndarray, shape (k, 3)
        Their displacements for unit value 1, in model units.
    fapu : str or None
        The MPEG-4 FAP unit line, if any.
    """

    name: str
    description: str
    vertices: np.ndarray  # (k,) int
    deltas: np.ndarray  # (k, 3)
    fapu: str | None = None

    def dense(self, n_vertices: int) -> np.ndarray:
        """The displacement field of unit value 1, shape ``(n_vertices, 3)``."""
        out = np.zeros((n_vertices, 3))
        np.add.at(out, self.vertices, self.deltas)
        return out


@dataclass(frozen=True, eq=False)
class Candide:
    """The parsed model. ``shape()`` evaluates g(σ, α) = ḡ + Sσ + Aα.

    Parameters
    ----------
    vertices : ndarray, shape (n_vertices, 3)
        ḡ, the neutral vertices in model coordinates.
    faces : ndarray of int, shape (n_faces, 3)
        Vertex indices of the triangles.
    animation_units : tuple of Unit
        The animation units (columns of A).
    shape_units : tuple of Unit
        The shape units (columns of S).
    global_motion : ndarray, shape (3, 3)
        Rows rotation, scale and translation of the file's GLOBAL MOTION section; default
        identity.
    source : str
        Where the model was read from (for messages).
    """

    vertices: np.ndarray  # ḡ, (n_vertices, 3)
    faces: np.ndarray  # (n_faces, 3) int
    animation_units: tuple[Unit, ...]
    shape_units: tuple[Unit, ...]
    global_motion: np.ndarray = field(
        default_factory=lambda: np.array([[0, 0, 0], [1, 1, 1], [0, 0, 0]], float)
    )
    source: str = ""

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @cached_property
    def animation_names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.animation_units)

    @cached_property
    def shape_names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.shape_units)

    @cached_property
    def A(self) -> np.ndarray:
        """Animation-unit basis, shape ``(n_vertices, 3, n_animation_units)``."""
        return np.stack([u.dense(self.n_vertices) for u in self.animation_units], axis=-1)

    @cached_property
    def S(self) -> np.ndarray:
        """Shape-unit basis, shape ``(n_vertices, 3, n_shape_units)``."""
        return np.stack([u.dense(self.n_vertices) for u in self.shape_units], axis=-1)

    def unit_index(self, name: str, *, kind: str = "animation") -> int:
        names = self.animation_names if kind == "animation" else self.shape_names
        try:
            return names.index(name)
        except ValueError:
            raise ConfigError(
                f"Candide-3 has no {kind} unit {name!r} (it has {len(names)}: "
                f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''})"
            ) from None

    def basis(self, names: Sequence[str], *, kind: str = "animation") -> np.ndarray:
        """Columns of A (or S) for the given unit names, shape ``(n_vertices, 3, len(names))``."""
        full = self.A if kind == "animation" else self.S
        return full[:, :, [self.unit_index(n, kind=kind) for n in names]]

    def _coefficients(self, values, kind: str) -> np.ndarray:
        names = self.animation_names if kind == "animation" else self.shape_names
        out = np.zeros(len(names))
        if values is None:
            return out
        if isinstance(values, Mapping):
            for name, value in values.items():
                out[self.unit_index(name, kind=kind)] = float(value)
            return out
        values = np.asarray(values, dtype=float)
        if values.shape != (len(names),):
            raise ConfigError(
                f"expected {len(names)} {kind} parameters (or a mapping name -> "
                f"value), got an array of shape {values.shape}"
            )
        return values

    def shape(
        self,
        *,
        shape_params: Mapping[str, float] | np.ndarray | None = None,
        animation: Mapping[str, float] | np.ndarray | None = None,
    ) -> np.ndarray:
        """g(σ, α) = ḡ + Sσ + Aα in model coordinates, shape ``(n_vertices, 3)``."""
        sigma = self._coefficients(shape_params, "shape")
        alpha = self._coefficients(animation, "animation")
        return self.vertices + self.S @ sigma + self.A @ alpha

    def animate(
        self,
        params: np.ndarray,
        *,
        names: Sequence[str] = MOUTH_UNITS,
        base: np.ndarray | None = None,
    ) -> np.ndarray:
        """Vertices for a sequence of unit values: ``params`` (n_frames, len(names)) ->
        ``(n_frames, n_vertices, 3)``, added to ``base`` (default the neutral ḡ)."""
        params = np.atleast_2d(np.asarray(params, dtype=float))
        if params.shape[1] != len(names):
            raise ConfigError(
                f"expected parameters with {len(names)} columns ({', '.join(names)}),"
                f" got shape {params.shape}"
            )
        basis = self.basis(names)  # (V, 3, k)
        base = self.vertices if base is None else np.asarray(base, dtype=float)
        return base[None] + np.einsum("vck,tk->tvc", basis, params)


@dataclass(frozen=True)
class Pose:
    """Global pose: ``x' = scale * R(rx, ry, rz) x + translation``; angles in radians.

    Parameters
    ----------
    rotation : tuple of float
        ``(rx, ry, rz)``, in radians (see :func:`rotation_matrix`); default no rotation.
    scale : float
        Uniform scale; default 1.
    translation : tuple of float
        ``(tx, ty, tz)``, in the units of the transformed points; default 0.
    """

    rotation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        return rotation_matrix(*self.rotation)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform points of shape ``(..., 3)``."""
        points = np.asarray(points, dtype=float)
        return self.scale * points @ self.matrix.T + np.asarray(self.translation, dtype=float)


def rotation_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """R = Rz(rz) @ Ry(ry) @ Rx(rx): pitch about x, then yaw about y, then roll about z.

    Parameters
    ----------
    rx, ry, rz : float
        Rotation angles about x, y and z, in radians.

    Returns
    -------
    ndarray, shape (3, 3)
        The rotation matrix.
    """
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    r_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    r_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    r_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return r_z @ r_y @ r_x


def weak_perspective(
    points: np.ndarray,
    *,
    rotation: Sequence[float] = (0.0, 0.0, 0.0),
    scale: float = 1.0,
    translation: Sequence[float] = (0.0, 0.0),
) -> np.ndarray:
    """Weak-perspective projection to image pixels (x right, y down).

    ``u = tx + scale * (R p)_x``, ``v = ty - scale * (R p)_y``.

    Parameters
    ----------
    points : ndarray, shape (..., 3)
        Points in model coordinates.
    rotation : sequence of float
        ``(rx, ry, rz)`` in radians (see :func:`rotation_matrix`); default none.
    scale : float
        Pixels per model unit.
    translation : sequence of float
        ``(tx, ty)``, the image position of the model origin, in pixels.

    Returns
    -------
    ndarray, shape (..., 2)
        Pixel coordinates.
    """
    rotated = np.asarray(points, dtype=float) @ rotation_matrix(*rotation).T
    out = np.empty((*rotated.shape[:-1], 2))
    out[..., 0] = translation[0] + scale * rotated[..., 0]
    out[..., 1] = translation[1] - scale * rotated[..., 1]
    return out


def pinhole(
    points: np.ndarray, *, focal: float, center: Sequence[float], pose: Pose = Pose()
) -> np.ndarray:
    """Perspective projection of model points placed by ``pose`` in front of a camera.

    The camera looks down the -z axis from the origin (OpenGL convention, as pyrender), so
    visible points have negative z after ``pose``.

    Parameters
    ----------
    points : ndarray, shape (..., 3)
        Points in model coordinates.
    focal : float
        Focal length, in pixels.
    center : sequence of float
        ``(cx, cy)``, the principal point, in pixels.
    pose : Pose
        Places the points in camera coordinates; default identity.

    Returns
    -------
    ndarray, shape (..., 2)
        Pixel coordinates (x right, y down).

    Raises
    ------
    ConfigError
        If some point is at or behind the camera (z >= 0 after the pose).
    """
    p = pose.apply(points)
    z = -p[..., 2]
    if np.any(z <= 0):
        raise ConfigError(
            "pinhole projection: some points are at or behind the camera "
            "(expected negative z after the pose)"
        )
    out = np.empty((*p.shape[:-1], 2))
    out[..., 0] = center[0] + focal * p[..., 0] / z
    out[..., 1] = center[1] - focal * p[..., 1] / z
    return out


# ----------------------------------------------------------------------------------------
# WFM parsing


class _Lines:
    """Non-blank lines with their 1-based numbers, and helpers that fail with the line number."""

    def __init__(self, text: str, source: str):
        self.source = source
        self.items = [
            (i + 1, line.strip()) for i, line in enumerate(text.splitlines()) if line.strip()
        ]
        self.pos = 0

    def error(self, message: str, lineno: int | None = None) -> DataError:
        if lineno is None:
            lineno = (
                self.items[self.pos][0]
                if self.pos < len(self.items)
                else (self.items[-1][0] if self.items else 0)
            )
        return DataError(f"{self.source}, line {lineno}: {message}")

    def peek(self) -> tuple[int, str] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def next(self, what: str) -> tuple[int, str]:
        if self.pos >= len(self.items):
            raise self.error(f"unexpected end of file, expected {what}")
        item = self.items[self.pos]
        self.pos += 1
        return item

    def count(self, what: str) -> int:
        lineno, line = self.next(f"the number of {what}")
        if not re.fullmatch(r"\d+", line):
            raise self.error(
                f"expected the number of {what} (a non-negative integer), found {line!r}", lineno
            )
        return int(line)

    def numbers(self, n: int, what: str, *, first_int: bool = False) -> list[float]:
        lineno, line = self.next(what)
        parts = line.split()
        try:
            values = [float(p) for p in parts]
        except ValueError:
            values = []
        if len(values) != n or (first_int and not re.fullmatch(r"\d+", parts[0])):
            raise self.error(f"expected {what} ({n} numbers), found {line!r}", lineno)
        return values

    def comments(self) -> list[str]:
        out = []
        while (item := self.peek()) is not None and item[1].startswith("#"):
            out.append(item[1].lstrip("#").strip())
            self.pos += 1
        return out


def _unit_name(title: str) -> tuple[str, str]:
    match = re.match(r"(AUV\d+|FAP\s*\d+)\s*(.*)", title)
    if match:
        return match.group(1).replace(" ", ""), match.group(2).strip()
    return title, ""


def _parse_units(lines: _Lines, kind: str, n_vertices: int) -> tuple[Unit, ...]:
    n_units = lines.count(f"{kind} units")
    units = []
    for index in range(n_units):
        titles = lines.comments()
        if not titles:
            raise lines.error(f"expected the '# NAME' line of {kind} unit {index + 1} of {n_units}")
        name, description = _unit_name(titles[0])
        fapu = titles[1] if len(titles) > 1 else None
        n_entries = lines.count(f"vertices of {kind} unit {name!r}")
        vertices, deltas = [], []
        for _ in range(n_entries):
            lineno = lines.peek()[0] if lines.peek() else None
            values = lines.numbers(4, f"'vertex dx dy dz' of {kind} unit {name!r}", first_int=True)
            vertex = int(values[0])
            if vertex >= n_vertices:
                raise lines.error(
                    f"{kind} unit {name!r} moves vertex {vertex}, but the model "
                    f"has {n_vertices} vertices (0-{n_vertices - 1})",
                    lineno,
                )
            vertices.append(vertex)
            deltas.append(values[1:])
        units.append(
            Unit(
                name=name,
                description=description,
                vertices=np.array(vertices, dtype=np.int64),
                deltas=np.array(deltas, dtype=float).reshape(-1, 3),
                fapu=fapu,
            )
        )
    return tuple(units)


def parse_wfm(text: str, *, source: str = "<wfm>") -> Candide:
    """Parse the text of a Candide WFM file; errors name the line.

    Parameters
    ----------
    text : str
        Contents of the WFM file.
    source : str
        Name of the file, used in error messages and stored in the model.

    Returns
    -------
    Candide
        The parsed model.

    Raises
    ------
    DataError
        If the text is malformed (unknown or repeated section, bad numbers, vertex indices out
        of range, missing required section).
    """
    lines = _Lines(text, source)
    sections: dict[str, object] = {}
    while (item := lines.peek()) is not None:
        lineno, line = item
        match = re.fullmatch(r"#\s*([A-Z ]+?)\s*:", line)
        if not match:
            lines.pos += 1  # comment or history text between sections
            if not line.startswith("#"):
                raise lines.error(
                    f"expected a section header such as '# VERTEX LIST:', found {line!r}", lineno
                )
            continue
        name = match.group(1)
        lines.pos += 1
        if name == "END OF FILE":
            break
        if name not in _SECTIONS:
            raise lines.error(
                f"unknown section {name!r} (expected one of: {', '.join(_SECTIONS)})", lineno
            )
        if name in sections:
            raise lines.error(f"section {name!r} appears twice", lineno)
        if name == "VERTEX LIST":
            n = lines.count("vertices")
            sections[name] = np.array(
                [lines.numbers(3, "a vertex 'x y z'") for _ in range(n)], dtype=float
            ).reshape(-1, 3)
        elif name == "FACE LIST":
            if "VERTEX LIST" not in sections:
                raise lines.error("the face list comes before the vertex list", lineno)
            n_vertices = len(sections["VERTEX LIST"])
            n = lines.count("faces")
            faces = []
            for _ in range(n):
                face_line = lines.peek()[0] if lines.peek() else None
                values = lines.numbers(3, "a face 'v0 v1 v2'")
                if any(v != int(v) or not 0 <= v < n_vertices for v in values):
                    raise lines.error(
                        f"face vertices must be integers in 0-{n_vertices - 1}, found {values}",
                        face_line,
                    )
                faces.append([int(v) for v in values])
            sections[name] = np.array(faces, dtype=np.int64).reshape(-1, 3)
        elif name in ("ANIMATION UNITS LIST", "SHAPE UNITS LIST"):
            if "VERTEX LIST" not in sections:
                raise lines.error(f"section {name!r} comes before the vertex list", lineno)
            kind = "animation" if name.startswith("ANIMATION") else "shape"
            sections[name] = _parse_units(lines, kind, len(sections["VERTEX LIST"]))
        elif name in ("ANIMATION PARAMETERS", "SHAPE PARAMETERS"):
            n = lines.count(name.lower())
            sections[name] = [lines.numbers(2, "'unit value'") for _ in range(n)]
        elif name == "TEXTURE":
            n = lines.count("texture coordinates")
            sections[name] = [lines.numbers(2, "a texture coordinate 'u v'") for _ in range(n)]
        elif name == "GLOBAL MOTION":
            sections[name] = np.array(
                [
                    lines.numbers(3, what)
                    for what in (
                        "the rotation 'rx ry rz'",
                        "the scale 'sx sy sz'",
                        "the translation 'tx ty tz'",
                    )
                ]
            )
    for required in ("VERTEX LIST", "FACE LIST", "ANIMATION UNITS LIST", "SHAPE UNITS LIST"):
        if required not in sections:
            raise DataError(f"{source}: missing section '# {required}:'")
    model = Candide(
        vertices=sections["VERTEX LIST"],
        faces=sections["FACE LIST"],
        animation_units=sections["ANIMATION UNITS LIST"],
        shape_units=sections["SHAPE UNITS LIST"],
        source=source,
        **({"global_motion": sections["GLOBAL MOTION"]} if "GLOBAL MOTION" in sections else {}),
    )
    return model


def load_candide(path: str | Path | None = None) -> Candide:
    """Read a WFM file (default: Candide-3 from the reference data folder).

    Parameters
    ----------
    path : str or Path, optional
        The WFM file; default ``candide3/candide3.wfm`` of the data folder.

    Returns
    -------
    Candide
        The parsed model.

    Raises
    ------
    DataError
        If the file cannot be read or is malformed.
    """
    if path is None:
        from avhead.data import data_path

        path = data_path(CANDIDE_RELPATH)
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise DataError(f"cannot read Candide model {path}: {exc}") from exc
    return parse_wfm(text, source=str(path))
