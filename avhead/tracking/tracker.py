"""The appearance-based Candide-3 tracker (Dornaika & Davoine 2006 lineage).

Per frame the state ``b = (rx, ry, rz, scale, tx, ty, α)`` is refined from the previous frame's
by Levenberg-Marquardt on the robust, variance-normalised difference between the shape-free
texture under the mesh and the online appearance model:

    min_b  Σ_i ρ( (x_i(b) − μ_i) / σ_i )  +  ½ Σ_j (α_j / s_α)²

``x(b)`` is the frame warped piecewise-affinely into the reference texture and normalised to
zero mean and unit variance (per channel), ρ a Huber or Geman-McClure loss. The Jacobian is
analytic: image gradients sampled at the warped positions times the sparse barycentric
operator times the derivative of the projected vertices.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

from avhead.candide import Candide, load_candide
from avhead.errors import ConfigError, TrackerConfigError, TrackingError
from avhead.tracking.appearance import AppearanceModel, robust_cost, robust_weights
from avhead.tracking.config import TrackerConfig
from avhead.tracking.detect import Landmarks, detect_landmarks, fit_initial
from avhead.tracking.geometry import N_POSE, FaceGeometry, rotation_derivatives
from avhead.tracking.person import PersonModel
from avhead.tracking.warp import TextureMap, build_texture_map

__all__ = ["TrackState", "FaceTracker", "reference_texture_map"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class TrackState:
    """The tracker's result for one frame.

    ``pose`` is ``(rx, ry, rz, scale, tx, ty)`` (radians, pixels per model unit, pixels),
    ``units`` the values of ``unit_names``, ``residual`` the RMS difference between the
    normalised texture and the appearance mean (in texture standard deviations), ``lost`` whether
    the fit failed the residual / geometry checks, ``points`` the projected vertices (V, 2).

    Parameters
    ----------
    frame_index : int
        Index of the frame in its video.
    pose : ndarray, shape (6,)
        ``(rx, ry, rz, scale, tx, ty)``.
    units : ndarray, shape (k,)
        The values of ``unit_names``.
    unit_names : tuple of str
        The tracked animation units.
    residual : float
        RMS texture difference, in texture standard deviations.
    lost : bool
        Whether the fit failed the checks.
    points : ndarray, shape (n_vertices, 2)
        The projected vertices, in pixels.
    faces : ndarray of int, shape (n_faces, 3)
        The mesh triangles.
    iterations : int
        Optimisation iterations spent on the frame.
    reinitialised : bool
        Whether the face was re-detected on this frame.
    """

    frame_index: int
    pose: np.ndarray
    units: np.ndarray
    unit_names: tuple[str, ...]
    residual: float
    lost: bool
    points: np.ndarray
    faces: np.ndarray
    iterations: int = 0
    reinitialised: bool = False

    @property
    def params(self) -> np.ndarray:
        """The state vector ``b`` = pose followed by the unit values."""
        return np.concatenate([self.pose, self.units])


@cache
def reference_texture_map(candide: Candide, width: int, top: float | None = None) -> TextureMap:
    """The shape-free texture: the neutral mesh ḡ, frontal, ``width`` pixels across.

    With ``top``, only triangles whose vertices all lie at or below model height ``top`` are
    part of it (0.4 keeps the eyebrows and everything below, dropping forehead and hair).
    """
    g = candide.vertices
    faces = candide.faces
    if top is not None:
        faces = faces[g[faces, 1].max(axis=1) <= top + 1e-9]
        if faces.size == 0:
            raise TrackerConfigError(f"TrackerConfig.texture_top={top} leaves no triangle")
    used = np.unique(faces)
    margin = 1.0
    lo, hi = g[used, :2].min(axis=0), g[used, :2].max(axis=0)
    scale = (width - 2 * margin - 1) / (hi[0] - lo[0])
    height = int(np.ceil((hi[1] - lo[1]) * scale + 2 * margin + 1))
    ref = np.empty((g.shape[0], 2))
    ref[:, 0] = margin + (g[:, 0] - lo[0]) * scale
    ref[:, 1] = margin + (hi[1] - g[:, 1]) * scale
    return build_texture_map(
        ref, faces, width=width, height=height, depth=g[:, 2], model_spacing=1.0 / scale
    )


@cache
def _default_candide() -> Candide:
    return load_candide()


def _check_frame(frame, *, gray: bool = False) -> np.ndarray:
    frame = np.asarray(frame)
    if gray and frame.dtype == np.uint8 and frame.ndim == 2:
        pass
    elif frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        kind = "an RGB (or, with channels 'gray', a gray (height, width))" if gray else "an RGB"
        raise TrackingError(
            f"expected {kind} frame of shape (height, width, 3) and dtype uint8, got "
            f"shape {frame.shape} dtype {frame.dtype}"
        )
    if min(frame.shape[:2]) < 32:
        raise TrackingError(f"frame of {frame.shape[1]}x{frame.shape[0]} pixels is too small")
    return frame


class FaceTracker:
    """Track Candide-3 through a video, one frame at a time.

    >>> tracker = FaceTracker(TrackerConfig())
    >>> state = tracker.init(frames[0])      # detection, shape fit, appearance model
    >>> states = [tracker.step(f) for f in frames[1:]]

    Attributes (after :meth:`init`): ``geometry_`` (the fitted :class:`FaceGeometry`, with
    ``shape_params``), ``person_`` (the :class:`PersonModel` in use: given, or made from the
    first frame), ``texture_map_``, ``appearance_``, ``landmarks_`` (what the initialisation
    detected), ``state_`` (the last :class:`TrackState`).

    Parameters
    ----------
    config : TrackerConfig, optional
        Tracker configuration; default ``TrackerConfig()``.
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.

    Raises
    ------
    TrackerConfigError
        If ``config`` is not a :class:`TrackerConfig`.
    """

    def __init__(self, config: TrackerConfig | None = None, *, candide: Candide | None = None):
        if config is not None and not isinstance(config, TrackerConfig):
            raise TrackerConfigError(f"config must be a TrackerConfig, got {type(config).__name__}")
        self.config = config if config is not None else TrackerConfig()
        self.candide = candide
        self.geometry_: FaceGeometry | None = None
        self.state_: TrackState | None = None

    # ------------------------------------------------------------------ set-up

    @property
    def shape_params_(self) -> np.ndarray:
        self._require_init()
        return self.geometry_.shape_params

    def _require_init(self) -> None:
        if self.geometry_ is None:
            raise TrackingError("the tracker is not initialised: call init(frame) first")

    def init(
        self,
        frame: np.ndarray,
        *,
        person: PersonModel | None = None,
        shape_params: np.ndarray | None = None,
        landmarks: Landmarks | None = None,
        frame_index: int = 0,
    ) -> TrackState:
        """Start tracking on ``frame`` (number ``frame_index`` of its video).

        Without ``person`` the frame is assumed neutral (mouth closed, units zero, head
        frontal): the face is detected, pose and shape fitted to the landmarks, and the frame's
        texture starts the appearance model. With a :class:`PersonModel` its shape and neutral
        texture are used instead, and the pose and units of ``frame`` are fitted to that
        texture (the frame need not be neutral). ``shape_params`` (σ) replaces the shape fit;
        ``landmarks`` the detection.
        """
        cfg = self.config
        frame = _check_frame(frame)
        candide = self.candide if self.candide is not None else _default_candide()
        try:
            for name in cfg.units:
                candide.unit_index(name)
        except ConfigError as exc:
            raise TrackerConfigError(f"TrackerConfig.units: {exc}") from None
        if person is not None:
            made = (person.texture_width, person.texture_top, person.channels)
            if made != (cfg.texture_width, cfg.texture_top, cfg.channels):
                raise TrackingError(
                    "the person model was made with (texture_width, texture_top, channels) = "
                    f"{made}; the tracker has {(cfg.texture_width, cfg.texture_top, cfg.channels)}"
                )
            shape_params = person.shape_params
        if landmarks is None:
            landmarks = detect_landmarks(frame, min_face=cfg.min_face)
        pose, sigma = fit_initial(
            candide, landmarks, fit_shape=cfg.fit_shape and shape_params is None
        )
        if shape_params is not None:
            sigma = np.asarray(shape_params, dtype=float)
            if sigma.shape != (len(candide.shape_units),):
                raise TrackingError(
                    f"shape_params must have {len(candide.shape_units)} values, got "
                    f"shape {sigma.shape}"
                )
        self.landmarks_ = landmarks
        self.geometry_ = FaceGeometry(candide, cfg.units, sigma)
        self.texture_map_ = reference_texture_map(candide, cfg.texture_width, cfg.texture_top)
        n_values = self.texture_map_.n_pixels * (2 if cfg.channels == "gray+redness" else 1)
        if person is not None and person.texture.shape != (n_values,):
            raise TrackingError(
                f"the person model's texture has {person.texture.size} values, the tracker's "
                f"reference texture {n_values} (made with another Candide model?)"
            )
        self.initial_scale_ = float(pose[3])
        self._frame_index = int(frame_index)
        self.appearance_ = AppearanceModel(
            rate=cfg.learning_rate,
            variance_init=cfg.variance_init,
            variance_floor=cfg.variance_floor,
        )
        b = np.concatenate([pose, np.zeros(len(cfg.units))])
        if person is None:
            features = self._features(frame, self.geometry_.project(b))
            texture, _ = self._texture(features, self.geometry_.project(b))
            self.appearance_.start(texture)
            self.person_ = PersonModel(
                shape_params=sigma.copy(),
                texture=texture.copy(),
                texture_width=cfg.texture_width,
                channels=cfg.channels,
                texture_top=cfg.texture_top,
            )
            self.state_ = self._make_state(b, 0.0, False, 0)
            return self.state_
        self.person_ = person
        self.appearance_.start(person.texture)
        self._mean, self._std = self.appearance_.mean_, self.appearance_.std_
        # The pose alone first (from the eyes it can be a few pixels off), then everything.
        features = self._features(frame, self.geometry_.project(b))
        pose_only = np.arange(b.size) < N_POSE
        b, *_ = self._fit(features, b, 2 * cfg.max_iterations, active=pose_only)
        b, texture, weights, iterations = self._fit(features, b, 4 * cfg.max_iterations)
        residual = float(np.sqrt(np.mean((texture - self._mean) ** 2)))
        self.appearance_.update(texture, np.minimum(weights, 1.0))
        self.state_ = self._make_state(b, residual, residual > cfg.lost_residual, iterations)
        return self.state_

    # ------------------------------------------------------------------ features

    def _features(self, frame: np.ndarray, points: np.ndarray):
        """Blurred channels and their gradients in a box around the mesh: (crop, offset)."""
        cfg = self.config
        height, width = frame.shape[:2]
        lo, hi = points.min(axis=0), points.max(axis=0)
        pad = 0.25 * (hi - lo).max() + 8
        x0, y0 = int(max(lo[0] - pad, 0)), int(max(lo[1] - pad, 0))
        x1, y1 = int(min(hi[0] + pad + 1, width)), int(min(hi[1] + pad + 1, height))
        if x1 - x0 < 8 or y1 - y0 < 8:
            x0, y0, x1, y1 = 0, 0, width, height
        crop = frame[y0:y1, x0:x1]
        # A face much larger than the texture would alias: blur at least half a texture pixel.
        spacing = self.initial_scale_ * self.texture_map_.model_spacing
        sigma = max(cfg.smoothing, 0.5 * spacing) if cfg.smoothing > 0 else 0.0
        gray = crop if crop.ndim == 2 else cv2.cvtColor(crop, cv2.COLOR_RGB2GRAY)
        chans = [gray.astype(np.float32) / 255.0]
        if cfg.channels == "gray+redness":
            lab = cv2.cvtColor(crop, cv2.COLOR_RGB2LAB)
            chans.append(lab[..., 1].astype(np.float32) / 255.0)
        stack = []
        for ch in chans:
            if sigma > 0:
                ch = cv2.GaussianBlur(ch, (0, 0), sigma)
            stack += [
                ch,
                cv2.Sobel(ch, cv2.CV_32F, 1, 0, ksize=3, scale=0.125),
                cv2.Sobel(ch, cv2.CV_32F, 0, 1, ksize=3, scale=0.125),
            ]
        return np.ascontiguousarray(np.dstack(stack)), np.array([x0, y0], dtype=float)

    def _texture(self, features, points: np.ndarray):
        """Normalised texture (n_pixels * n_channels,) and the raw samples (P, 3C)."""
        image, offset = features
        samples = self.texture_map_.sample(image, points - offset)
        values = samples[:, 0::3].astype(np.float64)
        mean = values.mean(axis=0)
        std = np.maximum(values.std(axis=0), 1e-6)
        return ((values - mean) / std).T.ravel(), samples

    def _evaluate(self, features, b: np.ndarray):
        """Normalised texture and projected points at ``b``, without the Jacobian: the same
        numbers as :meth:`_linearise` gives (a trial step that is rejected, or the last one,
        needs no derivatives)."""
        geometry = self.geometry_
        g = geometry.vertices(b)
        rot = rotation_derivatives(*b[:3])[0]
        rotated = g @ rot.T
        points = np.empty((g.shape[0], 2))
        points[:, 0] = b[4] + b[3] * rotated[:, 0]
        points[:, 1] = b[5] - b[3] * rotated[:, 1]
        image, offset = features
        tmap = self.texture_map_
        stacked = tmap.weights @ (points - offset)
        samples = (
            cv2.remap(
                image,
                stacked[:, 0].astype(np.float32).reshape(1, -1),
                stacked[:, 1].astype(np.float32).reshape(1, -1),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            .reshape(tmap.n_pixels, -1)
            .astype(np.float64)
        )
        textures = []
        for c in range(samples.shape[1] // 3):
            v = samples[:, 3 * c]
            mean, std = v.mean(), max(v.std(), 1e-6)
            textures.append((v - mean) / std)
        return np.concatenate(textures), points

    def _linearise(self, features, b: np.ndarray):
        """Normalised texture and its Jacobian d texture / d b, shape (P*C, n)."""
        points, dpts = self.geometry_.project_jacobian(b)
        image, offset = features
        tmap = self.texture_map_
        n = b.size
        # One sparse product gives the pixel positions and their derivatives.
        stacked = tmap.weights @ np.concatenate([points - offset, dpts[:, 0, :], dpts[:, 1, :]], 1)
        samples = (
            cv2.remap(
                image,
                stacked[:, 0].astype(np.float32).reshape(1, -1),
                stacked[:, 1].astype(np.float32).reshape(1, -1),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            .reshape(tmap.n_pixels, -1)
            .astype(np.float64)
        )
        jx, jy = stacked[:, 2 : 2 + n], stacked[:, 2 + n :]
        textures, jacobians = [], []
        for c in range(samples.shape[1] // 3):
            v, gx, gy = samples[:, 3 * c], samples[:, 3 * c + 1], samples[:, 3 * c + 2]
            mean, std = v.mean(), max(v.std(), 1e-6)
            xn = (v - mean) / std
            j = gx[:, None] * jx + gy[:, None] * jy
            # Derivative of the normalisation (x - mean(x)) / std(x).
            j = (j - j.mean(axis=0) - xn[:, None] * (xn @ j / xn.size)) / std
            textures.append(xn)
            jacobians.append(j)
        return np.concatenate(textures), np.vstack(jacobians), points

    # ------------------------------------------------------------------ optimisation

    def _cost(self, texture: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
        cfg = self.config
        r = (texture - self._mean) / self._std
        prior = 0.5 * float(np.sum((b[N_POSE:] / cfg.unit_prior) ** 2))
        return robust_cost(r, loss=cfg.loss, c=cfg.loss_scale) + prior, r

    def _fit(self, features, b: np.ndarray, max_iterations: int, active=None):
        """Levenberg-Marquardt from ``b`` (only the ``active`` parameters, default all);
        returns (b, texture, weights, iterations)."""
        cfg = self.config
        n = b.size
        lo, hi = cfg.unit_bounds
        prior_h = np.zeros(n)
        prior_h[N_POSE:] = 1.0 / cfg.unit_prior**2
        texture, jac, points = self._linearise(features, b)
        cost, r = self._cost(texture, b)
        lam = 1e-3
        iterations = 0
        for iterations in range(1, max_iterations + 1):
            w = robust_weights(r, loss=cfg.loss, c=cfg.loss_scale)
            jw = jac / self._std[:, None]
            h = jw.T @ (w[:, None] * jw)
            g = jw.T @ (w * r)
            h[np.diag_indices(n)] += prior_h
            g = g + prior_h * b
            if active is not None:
                h[~active, :] = 0.0
                h[:, ~active] = 0.0
                h[~active, ~active] = 1.0
                g[~active] = 0.0
            accepted = False
            for _ in range(6):
                a = h + lam * np.diag(np.diag(h))
                try:
                    step = -np.linalg.solve(a, g)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                trial = b + step
                trial[N_POSE:] = np.clip(trial[N_POSE:], lo, hi)
                t_texture, t_points = self._evaluate(features, trial)
                t_cost, t_r = self._cost(t_texture, trial)
                if t_cost <= cost:
                    moved = float(np.abs(t_points - points).max())
                    b, cost, r = trial, t_cost, t_r
                    texture, points = t_texture, t_points
                    if moved >= cfg.tolerance and iterations < max_iterations:
                        # the next iteration needs the derivatives here
                        texture, jac, points = self._linearise(features, trial)
                    lam = max(lam / 10, 1e-7)
                    accepted = True
                    break
                lam *= 10
            if not accepted or moved < cfg.tolerance:
                break
        w = robust_weights(r, loss=cfg.loss, c=cfg.loss_scale)
        return b, texture, w, iterations

    # ------------------------------------------------------------------ per frame

    def _make_state(self, b, residual, lost, iterations, reinitialised=False) -> TrackState:
        return TrackState(
            frame_index=self._frame_index,
            pose=np.array(b[:N_POSE]),
            units=np.array(b[N_POSE:]),
            unit_names=self.config.units,
            residual=float(residual),
            lost=bool(lost),
            points=self.geometry_.project(b),
            faces=self.geometry_.candide.faces,
            iterations=iterations,
            reinitialised=reinitialised,
        )

    def _implausible(self, b: np.ndarray, frame_shape) -> str | None:
        cfg = self.config
        if np.any(np.abs(b[:3]) > cfg.max_rotation):
            return f"rotation {np.degrees(b[:3]).round(1)} degrees"
        ratio = b[3] / self.initial_scale_
        if not cfg.scale_range[0] <= ratio <= cfg.scale_range[1]:
            return f"scale {ratio:.2f} times the initial one"
        height, width = frame_shape[:2]
        if not (0 <= b[4] < width and 0 <= b[5] < height):
            return f"face centre ({b[4]:.0f}, {b[5]:.0f}) outside the frame"
        return None

    def step(self, frame: np.ndarray) -> TrackState:
        """Track one more frame from the previous state.

        With ``channels = "gray"`` the frame may be gray, shape (height, width) (e.g. the luma
        plane of the video): the texture is normalised, so any linear luma scale gives the same
        fit as the RGB frame's.
        """
        self._require_init()
        cfg = self.config
        frame = _check_frame(frame, gray=cfg.channels == "gray")
        self._frame_index += 1
        self._mean = self.appearance_.mean_
        self._std = self.appearance_.std_
        previous = self.state_
        b0 = previous.params
        if previous.lost and cfg.reinitialise:
            state = self._reinitialise(frame)
            if state is not None:
                self.state_ = state
                return state
        features = self._features(frame, self.geometry_.project(b0))
        b, texture, weights, iterations = self._fit(features, b0, cfg.max_iterations)
        residual = float(np.sqrt(np.mean((texture - self._mean) ** 2)))
        implausible = self._implausible(b, frame.shape)
        reason = implausible
        if reason is None and residual > cfg.lost_residual:
            reason = f"texture residual {residual:.2f} > {cfg.lost_residual}"
        if reason is not None:
            # An implausible pose is dropped (the last one is kept); a poor texture match keeps
            # the fit but does not teach the appearance model.
            _log.info("frame %d: lost (%s)", self._frame_index, reason)
            state = self._make_state(b0 if implausible else b, residual, True, iterations)
        else:
            self.appearance_.update(texture, np.minimum(weights, 1.0))
            state = self._make_state(b, residual, False, iterations)
        self.state_ = state
        return state

    def _reinitialise(self, frame: np.ndarray) -> TrackState | None:
        """Re-detect the face and fit from there; ``None`` when that fails too."""
        cfg = self.config
        try:
            landmarks = detect_landmarks(frame, min_face=cfg.min_face)
        except TrackingError:
            return None
        pose, _ = fit_initial(self.geometry_.candide, landmarks, fit_shape=False)
        b0 = np.concatenate([pose, np.zeros(len(cfg.units))])
        features = self._features(frame, self.geometry_.project(b0))
        b, texture, weights, iterations = self._fit(features, b0, 4 * cfg.max_iterations)
        residual = float(np.sqrt(np.mean((texture - self._mean) ** 2)))
        if residual > cfg.lost_residual or self._implausible(b, frame.shape):
            return None
        self.appearance_.update(texture, np.minimum(weights, 1.0))
        _log.info("frame %d: re-initialised (residual %.2f)", self._frame_index, residual)
        return self._make_state(b, residual, False, iterations, reinitialised=True)
