"""Calibration: where Candide-3 sits on a target head, and how it is adapted to it.

A :class:`Calibration` holds the Candide-3 pose in head coordinates (``x_head = scale * R x +
translation``, :class:`avhead.candide.Pose`), the shape units σ, the head's part roles and the
retargeting options. It is saved as a small versioned JSON file (see ``docs/heads.md``)::

    {"format": "avhead-calibration", "version": 1,
     "head": "lee-perry-smith", "head_sha256": "...",
     "pose": {"rotation": [rx, ry, rz], "scale": s, "translation": [tx, ty, tz]},
     "shape_units": {"Head height": 0.0, ...},
     "roles": {"LeePerrySmith": "skin"},
     "options": {"interpolation": "barycentric", ...},
     "fit": {"method": "auto", "rms": 0.01, ...}}

:func:`auto_calibrate` makes one from the head's geometry: a coarse alignment (symmetry frame,
midline profile landmarks: nose tip, lips, mouth line; see :mod:`avhead.face.landmarks`) followed by
an ICP-like refinement of pose, scale and shape units against the skin surface
(``scipy.optimize.least_squares`` on point-to-plane distances, landmark terms and a ridge on σ,
with correspondences updated between rounds). ``avhead fit HEAD``
(:mod:`avhead.face.fit_window`) edits one interactively.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from avhead._atomic import atomic_write_text
from avhead.candide import Candide, Pose, load_candide, rotation_matrix
from avhead.errors import CalibrationError
from avhead.face.head import ROLES, Head
from avhead.validation import check_format, check_int, check_number, check_option

__all__ = [
    "FORMAT",
    "VERSION",
    "DEFAULT_OPTIONS",
    "Calibration",
    "load_calibration",
    "save_calibration",
    "auto_calibrate",
    "coarse_calibration",
    "refine_calibration",
    "candide_vertices",
    "eye_vertices",
]

_log = logging.getLogger(__name__)

FORMAT = "avhead-calibration"
VERSION = 1

#: Retargeting options stored in a calibration, with their defaults (see docs/heads.md).
DEFAULT_OPTIONS: dict[str, object] = {
    # "barycentric" (displacements interpolated with UV barycentric weights) or "paper" (eq. 4-5)
    "interpolation": "barycentric",
    # where the 2D parameterisation comes from: "auto", "texture" (the UVs) or "frontal"
    "uv_source": "auto",
    # displacement fades to zero this far (geodesic) from the driven face region, x face height
    "fade_radius": 0.35,
    # a projected Candide-3 triangle whose geodesic side exceeds this x its 3D side is a jump
    "geodesic_ratio": 3.0,
    # open a closed mouth along the lip line ("auto": when the lips are welded)
    "cut_mouth": "auto",
    # candidate target vertices per Candide-3 vertex for the optimal assignment
    "candidates": 12,
    # barycentric rule: interpolate the residual of the skull's rigid motion (exactly rigid)
    "rigid_compensation": True,
    # how avhead animate and the stimulus generator move the head: "retarget" (this rig, the
    # paper's rule) or "blendshapes" (the head's own ARKit morph targets, avhead.retarget.arkit)
    "drive": "retarget",
}

_OPTION_CHOICES = {
    "interpolation": ("barycentric", "paper"),
    "uv_source": ("auto", "texture", "frontal"),
    "cut_mouth": ("auto", "always", "never"),
    "drive": ("retarget", "blendshapes"),
}


def _check_options(options: Mapping[str, object], where: str) -> dict[str, object]:
    out = dict(DEFAULT_OPTIONS)
    for key, value in options.items():
        if key not in DEFAULT_OPTIONS:
            raise CalibrationError(
                f"{where}: unknown option {key!r} (expected one of {', '.join(DEFAULT_OPTIONS)})"
            )
        name = f"{where}: option {key!r}"
        if key in _OPTION_CHOICES:
            check_option(name, value, _OPTION_CHOICES[key], error=CalibrationError)
        elif key == "rigid_compensation":
            if not isinstance(value, bool):
                raise CalibrationError(f"{name} must be true or false, got {value!r}")
        elif key == "candidates":
            check_int(name, value, minimum=1, error=CalibrationError)
        else:
            value = check_number(name, value, above=0, finite=False, error=CalibrationError)
        out[key] = value
    return out


@dataclass(frozen=True)
class Calibration:
    """Candide-3 placed on a head (pose, shape units) plus roles and retargeting options.

    Parameters
    ----------
    head : str
        The head: a reference-head name or a file path.
    pose : Pose
        Places Candide-3's model coordinates in head coordinates.
    shape_units : mapping of str to float
        Candide-3 shape-unit values σ, by name.
    roles : mapping of str to str
        Role of each named part (one of the head roles, e.g. ``"skin"``, ``"eyes"``).
    options : mapping of str to object
        Retargeting options (interpolation, uv_source, cut_mouth, drive...); default
        :data:`DEFAULT_OPTIONS`.
    head_sha256 : str
        Hash of the head file the calibration was made for (empty if unknown).
    fit : mapping of str to object
        JSON-ready account of how the calibration was fitted.

    Raises
    ------
    CalibrationError
        If an option or role is invalid or the scale is not positive.
    """

    head: str
    pose: Pose = field(default_factory=Pose)
    shape_units: Mapping[str, float] = field(default_factory=dict)
    roles: Mapping[str, str] = field(default_factory=dict)
    options: Mapping[str, object] = field(default_factory=lambda: dict(DEFAULT_OPTIONS))
    head_sha256: str = ""
    fit: Mapping[str, object] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "options", _check_options(self.options, "calibration"))
        for name, role in self.roles.items():
            if role not in ROLES:
                raise CalibrationError(
                    f"calibration: role {role!r} of part {name!r} is not one of {', '.join(ROLES)}"
                )
        if not (math.isfinite(self.pose.scale) and self.pose.scale > 0):
            raise CalibrationError(f"calibration: scale must be positive, got {self.pose.scale!r}")

    def with_options(self, **options) -> Calibration:
        return replace(self, options={**self.options, **options})

    def shape_vector(self, candide: Candide) -> np.ndarray:
        """σ as an array in the model's shape-unit order."""
        sigma = np.zeros(len(candide.shape_names))
        for name, value in self.shape_units.items():
            sigma[candide.unit_index(name, kind="shape")] = float(value)
        return sigma

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "head": self.head,
            "head_sha256": self.head_sha256,
            "pose": {
                "rotation": [float(a) for a in self.pose.rotation],
                "scale": float(self.pose.scale),
                "translation": [float(t) for t in self.pose.translation],
            },
            "shape_units": {k: float(v) for k, v in self.shape_units.items()},
            "roles": dict(self.roles),
            "options": dict(self.options),
            "fit": _jsonable(self.fit),
        }

    @classmethod
    def from_dict(cls, data: Mapping, *, source: str = "calibration") -> Calibration:
        check_format(
            data,
            format=FORMAT,
            version=VERSION,
            where=source,
            what="calibration",
            error=CalibrationError,
        )
        try:
            pose = data["pose"]
            rotation = tuple(float(a) for a in pose["rotation"])
            translation = tuple(float(t) for t in pose["translation"])
            if len(rotation) != 3 or len(translation) != 3:
                raise ValueError("rotation and translation need 3 numbers each")
            pose_obj = Pose(rotation=rotation, scale=float(pose["scale"]), translation=translation)
            shape_units = {str(k): float(v) for k, v in dict(data.get("shape_units", {})).items()}
            head = str(data["head"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{source}: malformed field: {exc}") from exc
        if not all(map(math.isfinite, (*rotation, *translation, *shape_units.values()))):
            raise CalibrationError(f"{source}: pose and shape units must be finite numbers")
        try:
            return cls(
                head=head,
                pose=pose_obj,
                shape_units=shape_units,
                roles={str(k): str(v) for k, v in dict(data.get("roles", {})).items()},
                options=dict(data.get("options", {})),
                head_sha256=str(data.get("head_sha256", "")),
                fit=dict(data.get("fit", {})),
            )
        except CalibrationError as exc:
            raise CalibrationError(f"{source}: {exc}") from exc

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, ensure_ascii=False) + "\n"


def _jsonable(value):
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def save_calibration(calibration: Calibration, path: str | Path) -> Path:
    """Write ``calibration`` as JSON, atomically.

    Parameters
    ----------
    calibration : Calibration
        The calibration.
    path : str or Path
        The JSON file.

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    atomic_write_text(path, calibration.to_json())
    return path


def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration JSON file; errors name the file and the field.

    Parameters
    ----------
    path : str or Path
        The JSON file.

    Returns
    -------
    Calibration
        The calibration.

    Raises
    ------
    CalibrationError
        If the file cannot be read, is not JSON, or holds an invalid calibration.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(f"cannot read calibration file {path}: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationError(f"{path}: not valid JSON ({exc})") from exc
    return Calibration.from_dict(data, source=str(path))


# ------------------------------------------------------------------------------- geometry


def candide_vertices(
    calibration: Calibration,
    candide: Candide,
    *,
    animation: Mapping[str, float] | np.ndarray | None = None,
) -> np.ndarray:
    """Candide-3 vertices in head coordinates, shape ``(n_vertices, 3)``.

    Parameters
    ----------
    calibration : Calibration
        Its shape units and pose are applied.
    candide : Candide
        The face model.
    animation : mapping of str to float or ndarray, optional
        Animation-unit values α; default neutral.

    Returns
    -------
    ndarray, shape (n_vertices, 3)
        The vertices, in head coordinates.
    """
    local = candide.shape(shape_params=calibration.shape_vector(candide), animation=animation)
    return calibration.pose.apply(local)


def eye_vertices(candide: Candide) -> tuple[np.ndarray, np.ndarray]:
    """Candide-3 eye-outline vertex indices (model's left side x > 0, right side x < 0).

    Parameters
    ----------
    candide : Candide
        The face model.

    Returns
    -------
    left, right : ndarray of int
        The vertices of the model's left (x > 0) and right (x < 0) eye outline (empty when the
        model has no eye shape units).
    """
    idx = set()
    for name in ("Eyes, width", "Eyes, height"):
        if name in candide.shape_names:
            idx |= set(
                candide.shape_units[candide.unit_index(name, kind="shape")].vertices.tolist()
            )
    idx = np.array(sorted(idx), dtype=int)
    if len(idx) == 0:
        return idx, idx
    x = candide.vertices[idx, 0]
    return idx[x > 0], idx[x < 0]


def _used_vertices(candide: Candide) -> np.ndarray:
    used = np.zeros(candide.n_vertices, bool)
    used[candide.faces.ravel()] = True
    return np.nonzero(used)[0]


# Candide-3 midline vertices matching the profile landmarks (WFM 3.1.6 numbering, checked
# against the model's geometry in _landmark_vertices).
_LANDMARK_CANDIDATES = {
    "nose_tip": "max_z_mid",
    "upper_lip": 7,
    "mouth": 87,
    "lower_lip": 8,
    "subnasale": 6,
}


def _landmark_vertices(candide: Candide) -> dict[str, int]:
    v = candide.vertices
    mid = np.nonzero(np.abs(v[:, 0]) < 1e-9)[0]
    used = set(_used_vertices(candide).tolist())
    mid = np.array([i for i in mid if i in used])
    out = {"nose_tip": int(mid[np.argmax(v[mid, 2])])}
    for name in ("upper_lip", "mouth", "lower_lip", "subnasale"):
        i = _LANDMARK_CANDIDATES[name]
        if i < len(v) and abs(v[i, 0]) < 1e-9:
            out[name] = int(i)
    return out


def _skin_surface(head: Head):
    mask = head.role_mask("skin")
    faces = head.welded_faces[mask[head.faces].all(1)]
    vertices = head.welded_vertices
    used = np.unique(faces)
    from avhead.face.head import vertex_normals

    normals = vertex_normals(vertices, faces)
    return vertices, faces, used, normals


def coarse_calibration(
    head: Head,
    *,
    candide: Candide | None = None,
    forward=(0.0, 0.0, 1.0),
) -> tuple[Calibration, dict]:
    """Symmetry frame + profile landmarks -> pose and scale (σ = 0).

    Parameters
    ----------
    head : Head
        The head.
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.
    forward : sequence of float
        Approximate facing direction of the head, in head coordinates; default +z.

    Returns
    -------
    calibration : Calibration
        The coarse calibration.
    info : dict
        ``landmarks`` (profile landmarks in head coordinates), ``candide_landmarks``
        (the matching Candide-3 vertices) and ``frame`` (the symmetry frame).
    """
    from avhead.face.landmarks import (
        midline_profile,
        nose_tip_index,
        profile_landmarks,
        symmetry_frame,
    )

    candide = candide or load_candide()
    vertices, faces, used, _ = _skin_surface(head)
    frame = symmetry_frame(vertices[used], up=head.up, forward=forward)
    heights, depths = midline_profile(vertices, faces, frame)
    coords = frame.to_frame(vertices[used])
    nose_h = heights[nose_tip_index(heights, depths)]
    band = np.abs(coords[:, 1] - nose_h) < 0.02 * np.ptp(coords[:, 1])
    face_width = float(np.ptp(coords[band, 0])) if band.sum() > 2 else float(np.ptp(coords[:, 0]))
    cand_width = float(np.ptp(candide.vertices[:, 0]))
    lm_idx = _landmark_vertices(candide)
    cand_nose_chin = float(candide.vertices[lm_idx["nose_tip"], 1] - candide.vertices[:, 1].min())
    # Candide-3 spans about 0.75 of the head's width at the nose (ears included).
    scale0 = 0.75 * face_width / cand_width
    landmarks = profile_landmarks(heights, depths, nose_chin=scale0 * cand_nose_chin)
    names = [n for n in ("nose_tip", "subnasale", "upper_lip", "mouth", "lower_lip") if n in lm_idx]
    target = landmarks.as_array(names)  # frame coordinates
    source = candide.vertices[[lm_idx[n] for n in names]]
    # Fit scale, pitch and the (up, forward) translation in the frame (right fixed at 0).
    from scipy.optimize import least_squares

    def residual(p):
        s, pitch, ty, tz = math.exp(p[0]), p[1], p[2], p[3]
        pts = s * source @ rotation_matrix(pitch, 0, 0).T + np.array([0.0, ty, tz])
        return (pts - target).ravel() / (scale0 * cand_nose_chin)

    nose_t = target[0] - scale0 * source[0]
    sol = least_squares(residual, x0=[math.log(scale0), 0.0, nose_t[1], nose_t[2]])
    s, pitch, ty, tz = math.exp(sol.x[0]), sol.x[1], sol.x[2], sol.x[3]
    # Candide -> frame -> head: x_head = M^T (s R_pitch x + t) + origin
    rot = frame.matrix.T @ rotation_matrix(pitch, 0, 0)
    translation = frame.from_frame(np.array([0.0, ty, tz]))
    calibration = Calibration(
        head=head.source,
        pose=Pose(rotation=_euler(rot), scale=s, translation=tuple(translation.tolist())),
        shape_units=dict.fromkeys(candide.shape_names, 0.0),
        roles=head.roles,
        head_sha256=head.sha256,
        fit={"method": "coarse", "landmark_rms": float(np.sqrt(np.mean(sol.fun**2)))},
    )
    lm_head = {n: frame.from_frame(np.array([0.0, *landmarks.points[n]])) for n in landmarks.points}
    return calibration, {"landmarks": lm_head, "candide_landmarks": lm_idx, "frame": frame}


def _euler(rot: np.ndarray) -> tuple[float, float, float]:
    """(rx, ry, rz) with rotation_matrix(rx, ry, rz) == rot (R = Rz Ry Rx)."""
    ry = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    if abs(math.cos(ry)) > 1e-9:
        rx = math.atan2(rot[2, 1], rot[2, 2])
        rz = math.atan2(rot[1, 0], rot[0, 0])
    else:  # gimbal lock
        rx = math.atan2(-rot[1, 2], rot[1, 1])
        rz = 0.0
    return (rx, ry, rz)


#: Barycentric weights of the points spread over each Candide-3 triangle in the refinement.
_SAMPLE_WEIGHTS = np.array(
    [
        [1, 0, 0],
        [0, 1, 0],
        [0, 0, 1],
        [1 / 3, 1 / 3, 1 / 3],
        [0.5, 0.5, 0],
        [0, 0.5, 0.5],
        [0.5, 0, 0.5],
    ]
)


def refine_calibration(
    head: Head,
    calibration: Calibration,
    *,
    candide: Candide | None = None,
    landmarks: Mapping[str, np.ndarray] | None = None,
    candide_landmarks: Mapping[str, int] | None = None,
    rounds: int = 6,
    shape_ridge: float = 0.05,
    landmark_weight: float = 2.0,
    fit_shape: bool = True,
) -> Calibration:
    """ICP-like refinement of pose, scale and shape units against the skin surface.

    Minimises, over (rotation, log scale, translation, σ), the point-to-plane distances of
    points spread over Candide-3's triangles to their nearest skin vertex (correspondences
    updated each round), plus ``landmark_weight`` times the landmark distances, plus a ridge
    ``shape_ridge * |σ|²``; distances are in units of the Candide-3 face height on the head.
    Eye parts, when the head has them, pull Candide-3's eye outlines to the irises.

    Parameters
    ----------
    head : Head
        The head.
    calibration : Calibration
        The starting calibration (e.g. :func:`coarse_calibration`).
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.
    landmarks : mapping of str to ndarray, optional
        Landmark positions in head coordinates (from :func:`coarse_calibration`).
    candide_landmarks : mapping of str to int, optional
        The Candide-3 vertex of each landmark.
    rounds : int
        Correspondence rounds; default 6.
    shape_ridge : float
        Weight of the ridge on σ; default 0.05.
    landmark_weight : float
        Weight of the landmark distances; default 2.
    fit_shape : bool
        Also fit the shape units (else only pose and scale); default True.

    Returns
    -------
    Calibration
        The refined calibration.
    """
    from scipy.optimize import least_squares
    from scipy.spatial import cKDTree

    candide = candide or load_candide()
    vertices, _faces, used, normals = _skin_surface(head)
    tree = cKDTree(vertices[used])
    skin_points, skin_normals = vertices[used], normals[used]
    sigma0 = calibration.shape_vector(candide)
    bary = _SAMPLE_WEIGHTS
    tri = candide.faces
    n_sigma = len(sigma0) if fit_shape else 0
    lm_pairs = []
    if landmarks and candide_landmarks:
        for name, idx in candide_landmarks.items():
            if name in landmarks:
                lm_pairs.append((idx, np.asarray(landmarks[name], dtype=float)))
    eye_centers = _eye_centers(head)
    eye_sides = eye_vertices(candide)

    pose = calibration.pose
    p0 = np.concatenate(
        [pose.rotation, [math.log(pose.scale)], pose.translation, sigma0 if fit_shape else []]
    )
    face_height = float(np.ptp(candide.vertices[:, 1]))

    def model_points(p):
        sigma = p[7 : 7 + n_sigma] if fit_shape else sigma0
        local = candide.vertices + candide.S @ sigma
        return math.exp(p[3]) * local @ rotation_matrix(*p[:3]).T + p[4:7]

    def samples(points):
        return np.einsum("kj,fjc->fkc", bary, points[tri]).reshape(-1, 3)

    p = p0.copy()
    history = []
    for _round in range(rounds):
        pts = samples(model_points(p))
        _, nearest = tree.query(pts)
        anchor, anchor_n = skin_points[nearest], skin_normals[nearest]
        unit = math.exp(p[3]) * face_height
        eye_targets = []
        if len(eye_centers) == 2 and all(len(s) for s in eye_sides):
            current = model_points(p)
            a, b = (current[s].mean(0) for s in eye_sides)
            direct = np.linalg.norm(a - eye_centers[0]) + np.linalg.norm(b - eye_centers[1])
            swapped = np.linalg.norm(a - eye_centers[1]) + np.linalg.norm(b - eye_centers[0])
            order = (0, 1) if direct <= swapped else (1, 0)
            eye_targets = [
                (eye_sides[0], eye_centers[order[0]]),
                (eye_sides[1], eye_centers[order[1]]),
            ]

        def residual(q, anchor=anchor, anchor_n=anchor_n, unit=unit, eye_targets=eye_targets):
            pts_q = model_points(q)
            res = [np.einsum("kc,kc->k", samples(pts_q) - anchor, anchor_n) / unit]
            res.append(0.15 * np.linalg.norm(samples(pts_q) - anchor, axis=1) / unit)
            for idx, target in lm_pairs:
                res.append(landmark_weight * (pts_q[idx] - target) / unit)
            for idx, target in eye_targets:
                res.append(landmark_weight * (pts_q[idx].mean(0) - target) / unit)
            if fit_shape:
                res.append(math.sqrt(shape_ridge) * q[7:])
            return np.concatenate([np.ravel(r) for r in res])

        lower = np.full(len(p), -np.inf)
        upper = np.full(len(p), np.inf)
        if fit_shape:
            lower[7:], upper[7:] = -2.0, 2.0
        sol = least_squares(
            residual, p, bounds=(lower, upper), x_scale="jac", max_nfev=60, method="trf"
        )
        p = sol.x
        rms = float(np.sqrt(np.mean(sol.fun[: len(anchor)] ** 2)))
        history.append(rms)
        _log.info(
            "calibration refinement round %d: rms point-to-plane %.4f face heights", _round, rms
        )
        if len(history) > 1 and abs(history[-2] - history[-1]) < 1e-4:
            break
    sigma = p[7 : 7 + n_sigma] if fit_shape else sigma0
    new_pose = Pose(
        rotation=tuple(float(a) for a in p[:3]),
        scale=float(math.exp(p[3])),
        translation=tuple(float(t) for t in p[4:7]),
    )
    fit = {
        "method": "auto",
        "rms_point_to_plane": history[-1] if history else None,
        "rounds": len(history),
        "units": "Candide-3 face heights",
    }
    return replace(
        calibration,
        pose=new_pose,
        shape_units={
            n: round(float(v), 6) for n, v in zip(candide.shape_names, sigma, strict=True)
        },
        fit=fit,
    )


def _eye_centers(head: Head) -> list[np.ndarray]:
    """Centres of the head's two eyes (irises if named so, else whole eye parts), or []."""
    eyes = [p for p in head.parts if p.role == "eyes"]
    irises = [p for p in eyes if "iris" in p.name.lower()] or eyes
    if not irises:
        return []
    from avhead.face.head import _components

    points = np.concatenate([p.vertices for p in irises])
    offsets = np.cumsum([0] + [q.n_vertices for q in irises])
    faces = np.concatenate([p.faces + o for p, o in zip(irises, offsets, strict=False)])
    labels = _components(len(points), faces)
    sizes = np.bincount(labels)
    centers = np.array([points[labels == k].mean(0) for k in range(len(sizes))])
    if len(centers) < 2:
        return []
    # Two eyes: split the components along their main spread.
    axis = np.linalg.svd(centers - centers.mean(0))[2][0]
    side = (centers - centers.mean(0)) @ axis > 0
    return [
        np.average(centers[side], axis=0, weights=sizes[side]),
        np.average(centers[~side], axis=0, weights=sizes[~side]),
    ]


def auto_calibrate(
    head: Head,
    *,
    candide: Candide | None = None,
    forward=(0.0, 0.0, 1.0),
    options: Mapping[str, object] | None = None,
) -> Calibration:
    """Place and adapt Candide-3 on ``head`` automatically (coarse alignment, then refinement).

    Parameters
    ----------
    head : Head
        The head.
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.
    forward : sequence of float
        Approximate facing direction of the head, in head coordinates; default +z.
    options : mapping of str to object, optional
        Retargeting options stored in the calibration (over the defaults).

    Returns
    -------
    Calibration
        The calibration.
    """
    candide = candide or load_candide()
    coarse, info = coarse_calibration(head, candide=candide, forward=forward)
    # Pose and scale first, then shape units too.
    refined = refine_calibration(
        head,
        coarse,
        candide=candide,
        landmarks=info["landmarks"],
        candide_landmarks=info["candide_landmarks"],
        fit_shape=False,
        rounds=4,
    )
    refined = refine_calibration(
        head,
        refined,
        candide=candide,
        landmarks=info["landmarks"],
        candide_landmarks=info["candide_landmarks"],
        fit_shape=True,
    )
    fit = dict(refined.fit)
    fit["landmarks"] = {k: [float(x) for x in v] for k, v in info["landmarks"].items()}
    return replace(refined, options={**refined.options, **(options or {})}, fit=fit)
