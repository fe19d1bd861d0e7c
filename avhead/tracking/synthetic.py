"""Synthetic tracking sequences with known truth: a real face texture on a moving Candide-3.

A source frame (e.g. the first frame of a GRID clip) gives the texture: Candide-3 is placed on it
by the tracker's own initialisation, then the face under the mesh is re-drawn, frame after frame,
under the mesh moved by known pose and animation-unit trajectories (a piecewise-affine warp per
triangle), over the source frame as background. The mouth opening between the inner lips is
painted dark. Sensor noise and a brightness drift are added. Tracking the result and comparing
with the known trajectories validates the tracker.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from avhead.candide import MOUTH_UNITS, Candide, load_candide
from avhead.errors import ConfigError
from avhead.tracking.detect import detect_landmarks, fit_initial
from avhead.tracking.geometry import N_POSE, FaceGeometry
from avhead.tracking.warp import rasterize

__all__ = ["SyntheticSequence", "smooth_trajectories", "render_sequence"]

#: The inner lip contour, clockwise from the model's left corner: the mouth opening.
_INNER_MOUTH = (88, 81, 87, 82, 89, 84, 40, 83)
_MOUTH_COLOUR = (70, 28, 30)


@dataclass(frozen=True)
class SyntheticSequence:
    """Frames and the truth they were rendered from.

    Parameters
    ----------
    frames : ndarray of uint8, shape (n_frames, height, width, 3)
        The rendered RGB frames.
    pose : ndarray, shape (n_frames, 6)
        ``(rx, ry, rz, scale, tx, ty)`` as in :class:`~avhead.tracking.TrackState`.
    units : ndarray, shape (n_frames, k)
        The values of ``unit_names``.
    unit_names : tuple of str
        The animated units.
    shape_params : ndarray, shape (n_shape_units,)
        σ of the rendered face.
    fps : float
        Frame rate, in frames per second; default 25.
    """

    frames: np.ndarray
    pose: np.ndarray
    units: np.ndarray
    unit_names: tuple[str, ...]
    shape_params: np.ndarray
    fps: float = 25.0


def smooth_trajectories(
    n_frames: int,
    *,
    rng: np.random.Generator,
    amplitudes: Sequence[float],
    max_frequency: float = 2.0,
    fps: float = 25.0,
    n_components: int = 4,
) -> np.ndarray:
    """Random smooth trajectories (sums of sinusoids below ``max_frequency`` Hz).

    One column per amplitude, each starting at 0 and staying within ±amplitude.

    Parameters
    ----------
    n_frames : int
        Number of frames.
    rng : numpy.random.Generator
        Source of randomness.
    amplitudes : sequence of float
        Peak absolute value of each trajectory.
    max_frequency : float
        Highest sinusoid frequency, in Hz; default 2.
    fps : float
        Frame rate, in frames per second; default 25.
    n_components : int
        Sinusoids per trajectory; default 4.

    Returns
    -------
    ndarray, shape (n_frames, len(amplitudes))
        The trajectories.
    """
    t = np.arange(n_frames) / fps
    out = np.zeros((n_frames, len(amplitudes)))
    for j, amp in enumerate(amplitudes):
        freq = rng.uniform(0.2, max_frequency, n_components)
        phase = rng.uniform(0, 2 * np.pi, n_components)
        weight = rng.uniform(0.5, 1.0, n_components)
        wave = (weight[:, None] * np.sin(2 * np.pi * freq[:, None] * t + phase[:, None])).sum(0)
        wave -= wave[0]
        peak = np.abs(wave).max()
        out[:, j] = amp * wave / peak if peak > 0 else 0.0
    return out


def render_sequence(
    source: np.ndarray,
    pose_offsets: np.ndarray,
    units: np.ndarray,
    *,
    unit_names: Sequence[str] = MOUTH_UNITS,
    candide: Candide | None = None,
    noise: float = 2.0,
    gain: np.ndarray | None = None,
    bias: np.ndarray | None = None,
    rng: np.random.Generator,
    fps: float = 25.0,
) -> SyntheticSequence:
    """Render a sequence from ``source`` (RGB uint8 frame with a frontal, neutral face).

    Parameters
    ----------
    source : ndarray, shape (height, width, 3)
        The source frame.
    pose_offsets : ndarray, shape (n_frames, 6)
        Added to the pose found on ``source``: rotations (radians), a relative scale change
        (0.05 = 5 % larger) and translations (pixels).
    units : ndarray, shape (n_frames, len(unit_names))
        Animation-unit values.
    unit_names : sequence of str
        The animated units; default the four mouth units.
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.
    noise : float
        Standard deviation of the Gaussian pixel noise (grey levels).
    gain, bias : ndarray, shape (n_frames,), optional
        Brightness drift: ``frame = gain * frame + bias`` (defaults 1 and 0).
    rng : numpy.random.Generator
        Source of the noise.
    fps : float
        Frame rate, in frames per second; default 25.

    Returns
    -------
    SyntheticSequence
        The frames and their true pose and units.

    Raises
    ------
    ConfigError
        If ``pose_offsets`` or ``units`` has the wrong shape.
    FaceNotFoundError
        If no face is found on ``source``.
    """
    candide = candide if candide is not None else load_candide()
    pose_offsets = np.asarray(pose_offsets, dtype=float)
    units = np.asarray(units, dtype=float)
    n = pose_offsets.shape[0]
    if pose_offsets.shape != (n, N_POSE) or units.shape != (n, len(unit_names)):
        raise ConfigError(
            f"expected pose_offsets of shape (n, {N_POSE}) and units of shape "
            f"(n, {len(unit_names)}), got {pose_offsets.shape} and {units.shape}"
        )
    gain = np.ones(n) if gain is None else np.asarray(gain, dtype=float)
    bias = np.zeros(n) if bias is None else np.asarray(bias, dtype=float)
    landmarks = detect_landmarks(source)
    pose0, sigma = fit_initial(candide, landmarks)
    geometry = FaceGeometry(candide, unit_names, sigma)
    b_src = np.concatenate([pose0, np.zeros(len(unit_names))])
    src_points = geometry.project(b_src)
    source_f = source.astype(np.float32)
    poses = np.empty((n, N_POSE))
    frames = np.empty((n, *source.shape), dtype=np.uint8)
    for t in range(n):
        pose = pose0 + pose_offsets[t]
        pose[3] = pose0[3] * (1.0 + pose_offsets[t, 3])
        poses[t] = pose
        b = np.concatenate([pose, units[t]])
        points = geometry.project(b)
        background = source_f.copy()
        mouth = np.round(points[list(_INNER_MOUTH)] * 16).astype(np.int32)
        cv2.fillPoly(background, [mouth], _MOUTH_COLOUR, lineType=cv2.LINE_AA, shift=4)
        image, _ = rasterize(
            source_f,
            src_points,
            points,
            candide.faces,
            shape=source.shape[:2],
            depth=geometry.depth(b),
            background=background,
        )
        image = gain[t] * image + bias[t] + rng.normal(0.0, noise, image.shape)
        frames[t] = np.clip(np.round(image), 0, 255).astype(np.uint8)
    return SyntheticSequence(
        frames=frames,
        pose=poses,
        units=units.copy(),
        unit_names=tuple(unit_names),
        shape_params=sigma,
        fps=fps,
    )
