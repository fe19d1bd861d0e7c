"""Initialisation of the tracker: Haar-cascade face and eye detection, lip localisation, and
the fit of the pose and the person's Candide-3 shape units to these landmarks.

The face and eyes come from OpenCV's bundled Haar cascades (``cv2.data.haarcascades``). The
mouth is found from the face geometry: in a box below the eyes, the lips are the reddest region
(the a* channel of CIE Lab, thresholded by Otsu's method); their horizontal extent gives the
mouth corners and the darkest row between them the line where the lips meet. The first frame
is assumed neutral (mouth closed, animation units zero, frontal head).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cache

import cv2
import numpy as np

from avhead.candide import Candide
from avhead.errors import TrackingError

__all__ = ["Landmarks", "FaceNotFoundError", "detect_landmarks", "fit_initial", "SHAPE_FIT_UNITS"]

_log = logging.getLogger(__name__)

#: Candide-3 vertices whose mean is each eye's centre / the mouth corners / the lip line.
_EYE_IMAGE_LEFT = (53, 56)  # the person's right eye (model x < 0) is on the image's left
_EYE_IMAGE_RIGHT = (20, 23)
_MOUTH_IMAGE_LEFT, _MOUTH_IMAGE_RIGHT = 64, 31
_LIP_LINE = (87, 40, 81, 82, 83, 84)

#: Shape units fitted at initialisation (the others stay 0).
SHAPE_FIT_UNITS: tuple[str, ...] = ("Mouth vertical position", "Mouth width")

# Face-box geometry used when the eye cascade fails (fractions of the box, measured on GRID).
_EYE_FRACTIONS = ((0.32, 0.39), (0.66, 0.39))


class FaceNotFoundError(TrackingError):
    """The face detector found no face in a frame."""


@cache
def _cascade(name: str) -> cv2.CascadeClassifier:
    path = cv2.data.haarcascades + name
    cascade = cv2.CascadeClassifier(path)
    if cascade.empty():
        raise TrackingError(f"cannot load OpenCV's Haar cascade {path}")
    return cascade


@dataclass(frozen=True)
class Landmarks:
    """What initialisation found in a frame, in pixels (x right, y down).

    Parameters
    ----------
    face : tuple of int
        The face box ``(x, y, width, height)``.
    eyes : tuple of (float, float)
        ``((x, y) of the eye on the image's left, (x, y) on the image's right)``.
    mouth : tuple of (float, float)
        The two mouth corners, left then right.
    lip_y : float
        The row where the lips meet.
    eyes_detected : bool
        Whether the eyes came from the image (else guessed from the face box).
    mouth_detected : bool
        Whether the mouth came from the image (else guessed from the face box).
    """

    face: tuple[int, int, int, int]
    eyes: tuple[tuple[float, float], tuple[float, float]]
    mouth: tuple[tuple[float, float], tuple[float, float]]
    lip_y: float
    eyes_detected: bool
    mouth_detected: bool


def _gray(frame: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY) if frame.ndim == 3 else frame


def _detect_face(gray: np.ndarray, min_face: float) -> tuple[int, int, int, int]:
    height, width = gray.shape
    size = max(int(min_face * min(height, width)), 24)
    faces = _cascade("haarcascade_frontalface_default.xml").detectMultiScale(
        cv2.equalizeHist(gray), scaleFactor=1.1, minNeighbors=5, minSize=(size, size)
    )
    if len(faces) == 0:
        raise FaceNotFoundError(
            f"no face found by the Haar cascade in the {width}x{height} frame "
            f"(faces smaller than {size} pixels are ignored)"
        )
    x, y, w, h = max(faces, key=lambda f: f[2] * f[3])
    return int(x), int(y), int(w), int(h)


def _detect_eyes(gray: np.ndarray, face: tuple[int, int, int, int]):
    x, y, w, h = face
    roi = gray[y + h // 6 : y + int(0.6 * h), x : x + w]
    found = _cascade("haarcascade_eye.xml").detectMultiScale(
        roi, scaleFactor=1.05, minNeighbors=3, minSize=(max(w // 8, 8), max(w // 8, 8))
    )
    centres = [(x + ex + ew / 2.0, y + h // 6 + ey + eh / 2.0) for ex, ey, ew, eh in found]
    left = [c for c in centres if c[0] < x + 0.5 * w]
    right = [c for c in centres if c[0] >= x + 0.5 * w]
    best = None
    for a in left:
        for b in right:
            dx, dy = b[0] - a[0], b[1] - a[1]
            if not 0.25 * w <= dx <= 0.6 * w or abs(dy) > 0.25 * dx:
                continue
            score = abs(dy) + abs((a[0] + b[0]) / 2 - (x + 0.5 * w))
            if best is None or score < best[0]:
                best = (score, a, b)
    if best is None:
        guess = tuple((x + fx * w, y + fy * h) for fx, fy in _EYE_FRACTIONS)
        return guess, False
    return (best[1], best[2]), True


def _detect_mouth(frame: np.ndarray, gray: np.ndarray, eyes) -> tuple:
    """Mouth corners and lip line below the eyes; ``None`` when the lips are not found."""
    (lx, ly), (rx, ry) = eyes
    d = float(np.hypot(rx - lx, ry - ly))
    cx, cy = (lx + rx) / 2, (ly + ry) / 2
    height, width = gray.shape
    x0, x1 = int(max(cx - 0.85 * d, 0)), int(min(cx + 0.85 * d, width))
    y0, y1 = int(max(cy + 0.8 * d, 0)), int(min(cy + 1.75 * d, height))
    if frame.ndim != 3 or x1 - x0 < 8 or y1 - y0 < 8:
        return None
    region = frame[y0:y1, x0:x1]
    redness = cv2.cvtColor(region, cv2.COLOR_RGB2LAB)[..., 1]
    redness = cv2.GaussianBlur(redness, (5, 5), 0)
    _, mask = cv2.threshold(redness, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask)
    best, best_score = None, None
    for i in range(1, n):
        bx, by, bw, bh, area = stats[i]
        if bw < 0.35 * d or bw > 1.6 * d or bh > 0.8 * d:
            continue
        off = abs(x0 + centroids[i][0] - cx) / d
        score = area * (1.0 - min(off, 0.9))
        if best_score is None or score > best_score:
            best, best_score = i, score
    if best is None:
        return None
    # The lips meet on the darkest row of the middle half of the blob.
    bx, by, bw, bh, _ = stats[best]
    mid = gray[y0 + by : y0 + by + bh, x0 + bx + bw // 4 : x0 + bx + 3 * bw // 4]
    profile = cv2.GaussianBlur(mid.astype(np.float32), (3, 3), 0).mean(axis=1)
    lip_row = by + int(np.argmin(profile))
    lip_y = float(y0 + lip_row)
    # Corners: the blob's extent in the rows around the lip line (tails above/below ignored).
    band = labels[max(lip_row - max(int(0.08 * d), 1), 0) : lip_row + max(int(0.08 * d), 1) + 1]
    xs = np.nonzero((band == best).any(axis=0))[0]
    if xs.size < 2:
        return None
    left_x, right_x = float(xs.min()), float(xs.max())
    return ((x0 + left_x, lip_y), (x0 + right_x, lip_y)), lip_y


def detect_landmarks(frame: np.ndarray, *, min_face: float = 0.2) -> Landmarks:
    """Find the face, eyes and mouth in an RGB (or gray) uint8 frame.

    Parameters
    ----------
    frame : ndarray of uint8, shape (height, width, 3) or (height, width)
        The video frame.
    min_face : float
        Smallest face, as a fraction of the frame's shorter side; default 0.2.

    Returns
    -------
    Landmarks
        The face box, eyes and mouth, in pixels.

    Raises
    ------
    FaceNotFoundError
        When no face is found (a :class:`~avhead.errors.TrackingError`).
    TrackingError
        If the frame is not a 2-D or 3-D uint8 array.
    """
    frame = np.asarray(frame)
    if frame.dtype != np.uint8 or frame.ndim not in (2, 3):
        raise TrackingError(
            f"expected an RGB or gray uint8 frame, got dtype {frame.dtype} shape {frame.shape}"
        )
    gray = _gray(frame)
    face = _detect_face(gray, min_face)
    eyes, eyes_found = _detect_eyes(gray, face)
    mouth = _detect_mouth(frame, gray, eyes)
    if mouth is None:
        x, y, w, h = face
        corners = ((x + 0.36 * w, y + 0.81 * h), (x + 0.66 * w, y + 0.81 * h))
        return Landmarks(face, eyes, corners, y + 0.81 * h, eyes_found, False)
    return Landmarks(face, eyes, mouth[0], mouth[1], eyes_found, True)


def fit_initial(
    candide: Candide, landmarks: Landmarks, *, fit_shape: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Pose ``(rx, ry, rz, scale, tx, ty)`` and shape parameters σ from the landmarks.

    The eyes fix scale, roll and translation (a similarity of two points, head frontal);
    with ``fit_shape`` the mouth corners and lip line then fix the shape units
    :data:`SHAPE_FIT_UNITS`.

    Parameters
    ----------
    candide : Candide
        The face model.
    landmarks : Landmarks
        What :func:`detect_landmarks` found.
    fit_shape : bool
        Also fit the mouth shape units (only when the mouth was detected); default True.

    Returns
    -------
    pose : ndarray, shape (6,)
        rx, ry, rz in radians, scale in pixels per model unit, tx, ty in pixels.
    sigma : ndarray, shape (n_shape_units,)
        Shape parameters (zero but for the fitted units, clipped to [-3, 3]).
    """
    sigma = np.zeros(len(candide.shape_units))
    g = candide.vertices
    model_l = g[list(_EYE_IMAGE_LEFT), :2].mean(axis=0)
    model_r = g[list(_EYE_IMAGE_RIGHT), :2].mean(axis=0)
    (lx, ly), (rx, ry) = landmarks.eyes
    # Image (x right, y down) vs model (x to the image right, y up): flip y.
    img_vec = np.array([rx - lx, -(ry - ly)])
    mod_vec = model_r - model_l
    scale = np.linalg.norm(img_vec) / np.linalg.norm(mod_vec)
    roll = np.arctan2(img_vec[1], img_vec[0]) - np.arctan2(mod_vec[1], mod_vec[0])
    c, s = np.cos(roll), np.sin(roll)
    rot = np.array([[c, -s], [s, c]])
    mid_model = (model_l + model_r) / 2
    mid_img = np.array([(lx + rx) / 2, (ly + ry) / 2])
    offset = scale * rot @ mid_model
    tx, ty = mid_img[0] - offset[0], mid_img[1] + offset[1]
    pose = np.array([0.0, 0.0, roll, scale, tx, ty])
    if fit_shape and landmarks.mouth_detected:

        def to_model(px, py):
            p = np.array([px - tx, -(py - ty)]) / scale
            return rot.T @ p

        left = to_model(*landmarks.mouth[0])
        right = to_model(*landmarks.mouth[1])
        centre = to_model((landmarks.mouth[0][0] + landmarks.mouth[1][0]) / 2, landmarks.lip_y)
        i_vert = candide.unit_index(SHAPE_FIT_UNITS[0], kind="shape")
        i_width = candide.unit_index(SHAPE_FIT_UNITS[1], kind="shape")
        s_vert = candide.S[:, :, i_vert]
        s_width = candide.S[:, :, i_width]
        lip_y_model = g[list(_LIP_LINE), 1].mean()
        dy_unit = s_vert[list(_LIP_LINE), 1].mean()
        sigma[i_vert] = np.clip((centre[1] - lip_y_model) / dy_unit, -3.0, 3.0)
        width_model = g[_MOUTH_IMAGE_RIGHT, 0] - g[_MOUTH_IMAGE_LEFT, 0]
        dw_unit = s_width[_MOUTH_IMAGE_RIGHT, 0] - s_width[_MOUTH_IMAGE_LEFT, 0]
        sigma[i_width] = np.clip((right[0] - left[0] - width_model) / dw_unit, -3.0, 3.0)
    _log.debug("initial pose %s, shape %s", np.round(pose, 3), np.round(sigma, 3))
    return pose, sigma
