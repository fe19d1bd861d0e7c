"""Candide-3 mouth units -> ARKit blendshape weights, and heads driven through their own shapes.

ARKit's 52 blendshape names (:data:`ARKIT_NAMES`, in the column order of Epic's Live Link Face
recordings) are what game engines and avatar tools consume. A head's *blendshapes*
(:class:`Blendshapes`: ARKit-named vertex deltas on the head's stacked vertices) come from
ICT-FaceKit's expression deltas (the reference rig, :func:`ict_blendshapes`) or from a glTF
file's morph targets (:func:`glb_blendshapes`).

:class:`ArkitSolver` is fitted once per head: over the mouth region, the head's blendshape
deltas ``B`` (3m x K) and the retargeted Candide-3 unit displacements ``R`` (3m x k) give the
Gram matrix ``G = BᵀB`` and ``C = BᵀR``; a frame of unit values ``u`` then has the weights::

    w = argmin_{w in [0, 1]^K} |B w - R u|²  =  argmin |Lᵀ w - L⁻¹ C u|²,   G = L Lᵀ,

a K x K bounded least-squares problem per frame (:func:`scipy.optimize.lsq_linear`). With
``smoothness`` s > 0 the frames are solved jointly with ``s · mean(diag G) · Σ_t |w_t - w_t-1|²``
added (one sparse bounded problem). ``residual_`` reports, per unit, how much of the unit's
retargeted motion the blendshapes cannot reproduce (``|B w - R u| / |R u|`` at u = ±0.5).

:class:`BlendshapeDrive` renders a head through its own shapes: unit values -> weights ->
``rest + Σ_j w_j B_j`` (``--drive blendshapes``), instead of the projection + interpolation
operator.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avhead.candide import MOUTH_UNITS
from avhead.errors import ConfigError, DataError, HeadError

__all__ = [
    "ARKIT_NAMES",
    "MOUTH_SHAPES",
    "DRIVES",
    "Blendshapes",
    "ArkitSolver",
    "BlendshapeDrive",
    "arkit_name",
    "ict_blendshapes",
    "transfer_blendshapes",
    "head_blendshapes",
    "glb_blendshapes",
]

_log = logging.getLogger(__name__)

#: The 52 ARKit blendshapes, in the order of Live Link Face's CSV columns.
ARKIT_NAMES: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight", "jawForward",
    "jawRight", "jawLeft", "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthRight",
    "mouthLeft", "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft",
    "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthUpperUpLeft",
    "mouthUpperUpRight", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft",
    "browOuterUpRight", "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "noseSneerLeft",
    "noseSneerRight", "tongueOut",
)  # fmt: skip

#: The jaw and mouth shapes the solver uses (the symmetric speech shapes; no jaw/mouth sideways).
MOUTH_SHAPES: tuple[str, ...] = (
    "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthStretchLeft",
    "mouthStretchRight", "mouthUpperUpLeft", "mouthUpperUpRight", "mouthLowerDownLeft",
    "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight", "mouthRollLower",
    "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight",
    "mouthFrownLeft", "mouthFrownRight",
)  # fmt: skip

#: How a head is animated: the paper's projection + interpolation rule, or its own blendshapes.
DRIVES = ("retarget", "blendshapes")

_BY_LOWER = {n.lower(): n for n in ARKIT_NAMES}
#: ICT-FaceKit (and others) split some of ARKit's single shapes into left and right halves.
_MERGED = ("browInnerUp", "cheekPuff")


def arkit_name(name: str) -> str | None:
    """The ARKit name for ``name`` (``mouthSmile_L``, ``MouthSmileLeft``, ``jawOpen``...), or None.

    None when it is not one of the 52 (a ``_L``/``_R`` half of ``browInnerUp`` or ``cheekPuff``
    is not: see :func:`ict_blendshapes`).

    Parameters
    ----------
    name : str
        A blendshape name.

    Returns
    -------
    str or None
        The ARKit name.
    """
    text = str(name).strip()
    text = re.sub(r"(?:[_.\s-](?:L|l|Left|left)|(?<=[a-z])Left)$", "Left", text)
    text = re.sub(r"(?:[_.\s-](?:R|r|Right|right)|(?<=[a-z])Right)$", "Right", text)
    return _BY_LOWER.get(text.lower())


@dataclass(frozen=True, eq=False)
class Blendshapes:
    """ARKit-named vertex deltas of one head.

    ``deltas[j]`` moves the head's stacked vertices (``head.vertices``) at weight 1.

    Parameters
    ----------
    names : tuple of str
        The (unique) shape names.
    deltas : ndarray, shape (n_shapes, n_vertices, 3)
        The displacement of every vertex by each shape at weight 1, in the head's units.
    source : str
        Where the shapes came from (for messages).

    Raises
    ------
    ConfigError
        If ``deltas`` has the wrong shape or the names repeat.
    """

    names: tuple[str, ...]
    deltas: np.ndarray  # (K, n_vertices, 3)
    source: str = ""

    def __post_init__(self):
        d = np.asarray(self.deltas, dtype=float)
        if d.ndim != 3 or d.shape[2] != 3 or d.shape[0] != len(self.names):
            raise ConfigError(
                f"blendshapes of {self.source or 'a head'}: expected deltas of shape "
                f"({len(self.names)}, n_vertices, 3), got {d.shape}"
            )
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"blendshapes of {self.source or 'a head'}: duplicate names")
        object.__setattr__(self, "deltas", d)
        object.__setattr__(self, "names", tuple(self.names))

    @property
    def n_vertices(self) -> int:
        return int(self.deltas.shape[1])

    def subset(self, names: Sequence[str]) -> Blendshapes:
        """The shapes ``names`` that this set has, in that order."""
        keep = [n for n in names if n in self.names]
        idx = [self.names.index(n) for n in keep]
        return Blendshapes(tuple(keep), self.deltas[idx], self.source)

    def displacement(self, weights) -> np.ndarray:
        """``Σ_j w_j deltas[j]``, shape ``(n_vertices, 3)`` (or ``(T, n, 3)`` for ``(T, K)``)."""
        w = np.asarray(weights, dtype=float)
        return np.tensordot(w, self.deltas, axes=(w.ndim - 1, 0))


def _arkit_from_named(names: Sequence[str], deltas: np.ndarray, source: str) -> Blendshapes:
    """Keep the ARKit-named shapes (``_L``/``_R`` renamed), summing split halves of
    ``browInnerUp`` and ``cheekPuff``; other shapes are dropped (logged)."""
    out: dict[str, np.ndarray] = {}
    dropped = []
    for name, delta in zip(names, deltas, strict=True):
        arkit = arkit_name(name)
        base = re.sub(r"(?:[_.\s-](?:L|R|Left|Right)|(?<=[a-z])(?:Left|Right))$", "", str(name))
        if arkit is None and base in _MERGED:
            arkit = base
            out[arkit] = out.get(arkit, 0.0) + delta
            continue
        if arkit is None:
            dropped.append(str(name))
            continue
        out[arkit] = delta
    if dropped:
        _log.info("%s: shapes without an ARKit name ignored: %s", source, ", ".join(dropped))
    order = [n for n in ARKIT_NAMES if n in out]
    if not order:
        return Blendshapes((), np.zeros((0, deltas.shape[1], 3)), source)
    return Blendshapes(tuple(order), np.stack([out[n] for n in order]), source)


ICT_DELTAS = "heads/ict-facekit/ict_blendshape_deltas.npz"


def ict_blendshapes(head, path: str | Path | None = None) -> Blendshapes:
    """ICT-FaceKit's expression deltas as ARKit blendshapes on ``head`` (its loaded OBJ).

    ``head`` must be ICT-FaceKit's neutral mesh as :func:`avhead.face.head.load_head` reads it: for
    OBJ files the weld ids are the file's own vertex numbers, which index the deltas.

    Parameters
    ----------
    head : Head
        ICT-FaceKit's neutral head.
    path : str or Path, optional
        The deltas ``.npz`` file; default ``heads/ict-facekit/ict_blendshape_deltas.npz`` of
        the data folder.

    Returns
    -------
    Blendshapes
        The ARKit-named shapes on ``head``'s vertices.

    Raises
    ------
    DataError
        If the file cannot be read or does not fit ``head``.
    """
    from avhead.data import data_path

    path = Path(path) if path is not None else data_path(ICT_DELTAS)
    try:
        with np.load(path) as data:
            neutral = np.asarray(data["neutral"], dtype=float)
            names = [str(n) for n in data["expression_names"]]
            deltas = np.asarray(data["expression_deltas"], dtype=float)
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"cannot read blendshape deltas {path}: {exc}") from exc
    weld = head.weld
    if weld.max() >= len(neutral) or deltas.shape[1:] != neutral.shape:
        raise DataError(
            f"{path}: the deltas ({neutral.shape[0]} vertices) do not fit head "
            f"{head.source!r} ({head.n_welded} welded vertices)"
        )
    gap = float(np.abs(head.vertices - neutral[weld]).max())
    if gap > 1e-4 * float(np.ptp(neutral, axis=0).max()):
        raise DataError(
            f"{path}: head {head.source!r} is not ICT-FaceKit's neutral mesh (a vertex is "
            f"{gap:.3g} from its neutral position)"
        )
    return _arkit_from_named(names, deltas[:, weld], f"{path.name} on {head.source}")


def _midpoint_deltas(part, n0: int, own: np.ndarray, tol: float, source_faces) -> np.ndarray:
    """Deltas ``(K, n, 3)`` of all of ``part``'s vertices from those of its first ``n0``: a
    later vertex that is the midpoint of two of its mesh neighbours (an edge it split) takes
    their mean, resolved round by round; others (a cut's copies) take the nearest resolved
    vertex's."""
    from scipy.spatial import cKDTree

    n = part.n_vertices
    out = np.zeros((own.shape[0], n, 3))
    out[:, :n0] = own
    faces = part.faces
    neighbours: list[set[int]] = [set() for _ in range(n)]
    for i, j in ((0, 1), (1, 2), (2, 0)):
        for a, b in zip(faces[:, i].tolist(), faces[:, j].tolist(), strict=True):
            neighbours[a].add(b)
            neighbours[b].add(a)
    x = part.vertices
    src = np.sort(np.asarray(source_faces)[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    source_edges = set(map(tuple, src.tolist()))
    resolved = np.zeros(n, dtype=bool)
    resolved[:n0] = True
    todo = list(range(n0, n))
    while todo:
        # only vertices resolved before this pass: the ends of a split edge are of an earlier
        # round than its midpoint; of several pairs (a parallelogram's midpoints also average
        # to it), the one of the earliest vertices
        before = resolved.copy()
        left = []
        for v in todo:
            ring = sorted(u for u in neighbours[v] if before[u])
            best = None
            for i in range(len(ring)):
                for j in range(i + 1, len(ring)):
                    a, b = ring[i], ring[j]
                    if b < n0 and (a, b) not in source_edges:
                        continue  # two original vertices: only an edge of the source was split
                    if (best is None or b < best[1]) and np.linalg.norm(
                        0.5 * (x[a] + x[b]) - x[v]
                    ) < tol:
                        best = (a, b)
            if best is not None:
                out[:, v] = 0.5 * (out[:, best[0]] + out[:, best[1]])
                resolved[v] = True
            else:
                left.append(v)
        if len(left) == len(todo):
            break
        todo = left
    if todo:
        known = np.nonzero(resolved)[0]
        _, near = cKDTree(x[known]).query(x[todo])
        out[:, todo] = out[:, known[near]]
    return out


def transfer_blendshapes(shapes: Blendshapes, source, target) -> Blendshapes:
    """Blendshapes of the loaded head ``source`` onto ``target``, the head after mouth preparation.

    ``target`` is the same head after the rig's mouth preparation
    (:func:`avhead.retarget.prepare_head`: refined triangles add midpoints after a part's own
    vertices, a cut duplicates lip vertices, a cavity part may be added).

    A target part of the source's name keeps the deltas of its first vertices; the vertices it
    gained are edge midpoints (of a source edge, or of earlier midpoints) and take the mean of
    their ends' deltas, so one round of refinement and the deformation commute (a second round's
    midpoint is matched geometrically among its neighbours, unambiguous except where two
    later-round vertices average to it too); others (a cut's copies) and parts the source does
    not have take the nearest source vertex's.

    Parameters
    ----------
    shapes : Blendshapes
        Shapes on ``source``'s vertices.
    source : Head
        The loaded head.
    target : Head
        The prepared head.

    Returns
    -------
    Blendshapes
        The shapes on ``target``'s vertices.

    Raises
    ------
    ConfigError
        If ``shapes`` does not have ``source``'s vertex count.
    """
    from scipy.spatial import cKDTree

    if shapes.n_vertices != source.n_vertices:
        raise ConfigError(
            f"blendshapes have {shapes.n_vertices} vertices, head {source.source!r} has "
            f"{source.n_vertices}"
        )
    k = len(shapes.names)
    out = np.zeros((k, target.n_vertices, 3))
    by_name = {p.name: i for i, p in enumerate(source.parts)}
    tree = None
    for t_i, part in enumerate(target.parts):
        a, b = int(target.offsets[t_i]), int(target.offsets[t_i + 1])
        s_i = by_name.get(part.name)
        if s_i is not None:
            sp = source.parts[s_i]
            sa = int(source.offsets[s_i])
            n0 = sp.n_vertices
            if part.n_vertices >= n0 and np.allclose(part.vertices[:n0], sp.vertices):
                own = shapes.deltas[:, sa : sa + n0]
                if part.n_vertices == n0:
                    out[:, a:b] = own
                else:
                    tol = 1e-9 * max(float(np.ptp(sp.vertices, axis=0).max()), 1e-12)
                    out[:, a:b] = _midpoint_deltas(part, n0, own, tol, sp.faces)
                continue
        if tree is None:
            tree = cKDTree(source.vertices)
        _, near = tree.query(part.vertices)
        out[:, a:b] = shapes.deltas[:, near]
    return Blendshapes(shapes.names, out, shapes.source)


def glb_blendshapes(path, head) -> Blendshapes:
    """The ARKit-named morph targets of a glTF head file on ``head``.

    ``head`` is the file as :func:`avhead.face.head.load_head` read it; see
    :func:`avhead.export.gltf.read_morph_targets`.

    Parameters
    ----------
    path : str or Path
        The ``.glb`` or ``.gltf`` file.
    head : Head
        The head loaded from it.

    Returns
    -------
    Blendshapes
        The ARKit-named shapes (possibly none) on ``head``'s vertices.
    """
    from avhead.export.gltf import read_morph_targets

    names, deltas = read_morph_targets(path, head)
    return _arkit_from_named(names, deltas, str(path))


def head_blendshapes(rig) -> Blendshapes:
    """The ARKit blendshapes of the rig's head, on ``rig.head`` (the prepared head).

    ICT-FaceKit (the reference head) uses its expression deltas; a glTF/GLB head uses its morph
    targets with ARKit names (:func:`avhead.export.gltf.read_morph_targets`).

    Parameters
    ----------
    rig : Rig
        The retargeting rig.

    Returns
    -------
    Blendshapes
        The shapes on ``rig.head``'s vertices.

    Raises
    ------
    HeadError
        For a head that has no ARKit-named blendshapes.
    """
    from avhead.face.head import REFERENCE_HEADS, load_head, resolve_head

    name = rig.calibration.head
    loaded = load_head(name)
    if name == "ict-facekit":
        shapes = ict_blendshapes(loaded)
    else:
        path, _ = resolve_head(name)
        if path.suffix.lower() not in (".glb", ".gltf"):
            raise HeadError(
                f"head {name!r} carries no morph targets (only glTF/GLB heads can, or the "
                f"reference head ict-facekit; references: {', '.join(REFERENCE_HEADS)}): "
                "drive it with the retargeting rule"
            )
        shapes = glb_blendshapes(path, loaded)
    if not shapes.names:
        raise HeadError(
            f"head {name!r} has no morph targets with ARKit names (expected e.g. jawOpen, "
            "mouthSmileLeft in mesh.extras.targetNames)"
        )
    return transfer_blendshapes(shapes, loaded, rig.head)


def _first_of_weld(head) -> np.ndarray:
    weld = head.weld
    first = np.zeros(head.n_welded, dtype=np.int64)
    first[weld[::-1]] = np.arange(len(weld))[::-1]
    return first


class ArkitSolver:
    """Candide-3 unit values -> weights of a head's ARKit blendshapes (bounded least squares).

    Attributes (after :meth:`fit`): ``names_`` (the shapes solved for), ``region_`` (head vertex
    indices of the region, one per welded vertex), ``gram_`` ``(K, K)``, ``cross_`` ``(K, k)``,
    ``unit_gram_`` ``(k, k)``, ``residual_`` (per unit: relative residual at ±0.5),
    ``weights_per_unit_`` (per unit: the weights at +0.5).

    Parameters
    ----------
    shapes : sequence of str
        The blendshapes to solve for (those the head has; default :data:`MOUTH_SHAPES`).
    units : sequence of str
        The Candide-3 units of the parameter sequences (default the four mouth units).
    smoothness : float
        Weight of the temporal smoothness term, relative to the mean diagonal of ``BᵀB``
        (0: each frame on its own).
    region_threshold : float
        The mouth region: vertices moved by a unit (at 1) or a shape (at 1) more than this
        fraction of the largest such motion.
    """

    def __init__(
        self,
        *,
        shapes: Sequence[str] = MOUTH_SHAPES,
        units: Sequence[str] = MOUTH_UNITS,
        smoothness: float = 0.0,
        region_threshold: float = 0.02,
    ):
        self.shapes = tuple(shapes)
        self.units = tuple(units)
        self.smoothness = smoothness
        self.region_threshold = region_threshold

    def _check(self) -> None:
        if not (np.isfinite(self.smoothness) and self.smoothness >= 0):
            raise ConfigError(f"smoothness must be a number >= 0, got {self.smoothness!r}")
        if not 0 < self.region_threshold < 1:
            raise ConfigError(f"region_threshold must be in (0, 1), got {self.region_threshold!r}")

    def fit(self, rig, blendshapes: Blendshapes) -> ArkitSolver:
        """Fit on ``rig`` (its retargeted units) and ``blendshapes`` (on ``rig.head``)."""
        from scipy.linalg import cho_factor

        self._check()
        if blendshapes.n_vertices != rig.head.n_vertices:
            raise ConfigError(
                f"blendshapes of {blendshapes.source} have {blendshapes.n_vertices} vertices, "
                f"the rig's head {rig.head.source!r} has {rig.head.n_vertices}"
            )
        shapes = blendshapes.subset(self.shapes)
        if not shapes.names:
            raise ConfigError(
                f"{blendshapes.source}: none of the shapes to solve for "
                f"({', '.join(self.shapes)}) is among the head's ({', '.join(blendshapes.names)})"
            )
        for u in self.units:
            rig.candide.unit_index(u)
        idx = _first_of_weld(rig.head)
        eyes = rig.head.role_mask("eyes")[idx]
        idx = idx[~eyes]
        k = len(self.units)
        unit_d = np.stack(
            [rig.displacement(np.eye(k)[i], self.units)[idx] for i in range(k)]
        )  # (k, m, 3)
        shape_d = shapes.deltas[:, idx]  # (K, m, 3)
        mag_u = np.linalg.norm(unit_d, axis=2).max(0)
        mag_s = np.linalg.norm(shape_d, axis=2).max(0)
        region = (mag_u > self.region_threshold * mag_u.max()) | (
            mag_s > self.region_threshold * mag_s.max()
        )
        if mag_u.max() <= 0:
            raise ConfigError(f"the units {', '.join(self.units)} do not move the head")
        R = unit_d[:, region].reshape(k, -1).T  # (3m, k)
        B = shape_d[:, region].reshape(len(shapes.names), -1).T  # (3m, K)
        G = B.T @ B
        self.ridge_ = 1e-6 * float(np.trace(G)) / len(G)
        self.names_ = shapes.names
        self.region_ = idx[region]
        self.gram_ = G
        self.cross_ = B.T @ R
        self.unit_gram_ = R.T @ R
        factor = cho_factor(G + self.ridge_ * np.eye(len(G)), lower=True)
        L = np.tril(factor[0])
        self._design = L.T
        self._project = np.linalg.solve(L, self.cross_)  # L⁻¹ C, (K, k)
        self.residual_ = {}
        self.weights_per_unit_ = {}
        for i, unit in enumerate(self.units):
            res = {}
            for sign, label in ((0.5, "+0.5"), (-0.5, "-0.5")):
                u = np.zeros(k)
                u[i] = sign
                w = self._solve_frames(u[None])[0]
                res[label] = float(self._relative_residual(u, w))
                if sign > 0:
                    self.weights_per_unit_[unit] = {
                        n: round(float(x), 4) for n, x in zip(self.names_, w, strict=True) if x
                    }
            self.residual_[unit] = res
        return self

    def _relative_residual(self, u: np.ndarray, w: np.ndarray) -> float:
        r2 = float(u @ self.unit_gram_ @ u)
        e2 = float(w @ self.gram_ @ w - 2 * w @ self.cross_ @ u + r2)
        return float(np.sqrt(max(e2, 0.0) / r2)) if r2 > 0 else 0.0

    def _solve_frames(self, params: np.ndarray, smoothness: float = 0.0) -> np.ndarray:
        from scipy.optimize import lsq_linear

        rhs = params @ self._project.T  # (T, K)
        K = self._design.shape[0]
        if smoothness <= 0 or len(params) < 2:
            out = np.empty_like(rhs)
            for t, b in enumerate(rhs):
                out[t] = lsq_linear(self._design, b, bounds=(0.0, 1.0), method="bvls").x
            return np.clip(out, 0.0, 1.0)
        import scipy.sparse as sp

        T = len(params)
        s = np.sqrt(smoothness * float(np.mean(np.diag(self.gram_))))
        diff = sp.diags([-np.ones(T - 1), np.ones(T - 1)], [0, 1], shape=(T - 1, T))
        A = sp.vstack(
            [sp.kron(sp.eye(T), sp.csr_matrix(self._design)), s * sp.kron(diff, sp.eye(K))]
        ).tocsr()
        b = np.concatenate([rhs.ravel(), np.zeros((T - 1) * K)])
        res = lsq_linear(A, b, bounds=(0.0, 1.0), method="trf", lsmr_tol="auto", tol=1e-10)
        return np.clip(res.x.reshape(T, K), 0.0, 1.0)

    def _check_fitted(self) -> None:
        if not hasattr(self, "names_"):
            raise ConfigError("the ARKit solver is not fitted: call fit(rig, blendshapes) first")

    def transform(self, params, *, names: Sequence[str] | None = None) -> np.ndarray:
        """Weights ``(n_frames, len(names_))`` in [0, 1] for unit values ``(n_frames, k)``.

        ``names`` are the units of ``params`` (default the solver's ``units``); units the
        solver was not fitted for raise :class:`ConfigError`, missing ones count as 0.
        """
        self._check_fitted()
        names = tuple(names) if names is not None else self.units
        arr = np.asarray(params, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != len(names):
            raise ConfigError(
                f"expected unit values of shape (n_frames, {len(names)}), got {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ConfigError("unit values must be finite")
        extra = [n for n in names if n not in self.units]
        if extra:
            raise ConfigError(
                f"the ARKit solver was fitted for {', '.join(self.units)}, not {', '.join(extra)}"
            )
        full = np.zeros((len(arr), len(self.units)))
        for j, n in enumerate(names):
            full[:, self.units.index(n)] = arr[:, j]
        return self._solve_frames(full, float(self.smoothness))

    def relative_residual(self, params, weights) -> np.ndarray:
        """``|B w_t − R u_t| / |R u_t|`` per frame over the mouth region (0 where u_t moves
        nothing)."""
        self._check_fitted()
        return np.array(
            [
                self._relative_residual(np.asarray(u, float), np.asarray(w, float))
                for u, w in zip(params, weights, strict=True)
            ]
        )

    def report(self) -> dict:
        """The fit: shapes, region size, per-unit residuals and weights."""
        self._check_fitted()
        return {
            "shapes": list(self.names_),
            "units": list(self.units),
            "region_vertices": len(self.region_),
            "residual_per_unit": self.residual_,
            "weights_at_unit_0.5": self.weights_per_unit_,
            "smoothness": float(self.smoothness),
        }


class BlendshapeDrive:
    """Animate ``rig.head`` through its own ARKit blendshapes: units -> weights -> vertices.

    ``blendshapes`` default to :func:`head_blendshapes` (the head file's ARKit morph targets).

    Parameters
    ----------
    rig : Rig
        The retargeting rig.
    blendshapes : Blendshapes, optional
        Shapes on ``rig.head``; default :func:`head_blendshapes`.
    smoothness : float
        Temporal smoothness of the solver (see :class:`ArkitSolver`); default 0.
    units : sequence of str
        The Candide-3 units of the parameter sequences; default the four mouth units.

    Raises
    ------
    HeadError
        If the head has no ARKit blendshapes (and none are given).
    ConfigError
        If the solver cannot be fitted (no shape to solve for, bad settings).
    """

    def __init__(
        self,
        rig,
        *,
        blendshapes: Blendshapes | None = None,
        smoothness: float = 0.0,
        units: Sequence[str] = MOUTH_UNITS,
    ):
        self.rig = rig
        shapes = blendshapes if blendshapes is not None else head_blendshapes(rig)
        self.solver = ArkitSolver(smoothness=smoothness, units=units).fit(rig, shapes)
        self.shapes = shapes.subset(self.solver.names_)
        self.names = self.solver.names_

    @property
    def moving(self) -> np.ndarray:
        """Head vertices any solved shape moves, ``(n_vertices,)`` bool."""
        return np.abs(self.shapes.deltas).sum((0, 2)) > 0

    def weights(self, params, names: Sequence[str] = MOUTH_UNITS) -> np.ndarray:
        return self.solver.transform(params, names=names)

    def vertices(self, weights) -> np.ndarray:
        """Head vertices for one frame of weights ``(K,)``."""
        return self.rig.rest + self.shapes.displacement(weights)


def check_drive(drive: str) -> str:
    if drive not in DRIVES:
        raise ConfigError(f"drive must be one of {', '.join(DRIVES)}, got {drive!r}")
    return drive
