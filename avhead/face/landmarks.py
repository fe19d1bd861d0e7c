"""Facial landmarks found from a head's geometry alone: symmetry plane and midline profile.

They drive the coarse step of the automatic calibration
(:func:`avhead.face.calibration.auto_calibrate`).

* **Frame.** The head is assumed to have ``up`` along :attr:`avhead.face.head.Head.up` (+y) and
  to face ``forward`` (+z, the glTF convention); :func:`symmetry_frame` refines yaw and roll and
  finds the left-right symmetry plane by reflecting the skin onto itself (mean
  nearest-neighbour distance of the mirrored points minimised over the plane's normal and
  offset, Nelder-Mead).
* **Profile.** The skin is cut by the symmetry plane (:func:`midline_profile`); for each height
  the front-most point of the cut is the facial profile.
* **Landmarks** on the profile (:func:`profile_landmarks`): the nose tip is the front-most
  profile point above the lowest quarter of the skin (a neck or shoulders may protrude less
  than the nose, a head without a neck has its nose low); below it, the profile (median
  filtered) alternates between valleys
  and bumps: subnasale (valley), upper lip (bump), mouth line (valley), lower lip (bump), the
  chin's sulcus (valley) and chin (bump). The search windows are fractions of the nose-to-chin
  distance measured on Candide-3, scaled by the head's face width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avhead.errors import CalibrationError

__all__ = [
    "Frame",
    "symmetry_frame",
    "midline_profile",
    "nose_tip_index",
    "profile_landmarks",
    "Landmarks",
]


@dataclass(frozen=True)
class Frame:
    """An orthonormal head frame: ``right``, ``up``, ``forward`` and a point of the symmetry plane.

    Parameters
    ----------
    right : ndarray, shape (3,)
        The symmetry plane's normal (first row of :attr:`matrix`).
    up : ndarray, shape (3,)
        The up axis.
    forward : ndarray, shape (3,)
        The facing axis.
    origin : ndarray, shape (3,)
        A point of the symmetry plane, in head coordinates.
    """

    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    origin: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """Rows right, up, forward: ``matrix @ (p - origin)`` gives frame coordinates."""
        return np.stack([self.right, self.up, self.forward])

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, dtype=float) - self.origin) @ self.matrix.T

    def from_frame(self, coords: np.ndarray) -> np.ndarray:
        return np.asarray(coords, dtype=float) @ self.matrix + self.origin


def _orthonormal(up: np.ndarray, forward: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    up = up / np.linalg.norm(up)
    forward = forward - (forward @ up) * up
    if np.linalg.norm(forward) < 1e-9:
        raise CalibrationError("the head's up and forward directions must not be parallel")
    forward = forward / np.linalg.norm(forward)
    right = np.cross(up, forward)
    return right, up, forward


def symmetry_frame(
    points: np.ndarray,
    *,
    up=(0.0, 1.0, 0.0),
    forward=(0.0, 0.0, 1.0),
    max_points: int = 3000,
    random_state: int = 0,
) -> Frame:
    """The head frame whose right axis is the normal of the best left-right symmetry plane.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Skin vertices.
    up, forward : (3,) float
        Initial guesses of the head's up and facing directions.
    max_points : int
        Points used at most (a random subset); default 3000.
    random_state : int
        Seed of the subset; default 0.

    Returns
    -------
    Frame
        The head frame.

    Raises
    ------
    CalibrationError
        If there are fewer than 10 points or ``up`` and ``forward`` are parallel.
    """
    from scipy.optimize import minimize
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    if len(points) < 10:
        raise CalibrationError(f"need at least 10 skin vertices to find a frame, got {len(points)}")
    right0, up0, fwd0 = _orthonormal(np.asarray(up, float), np.asarray(forward, float))
    rng = np.random.default_rng(random_state)
    sample = points[rng.choice(len(points), min(max_points, len(points)), replace=False)]
    tree = cKDTree(points)
    center = points.mean(0)
    extent = float(np.linalg.norm(points.max(0) - points.min(0)))

    def normal(params):
        yaw, roll = params[0], params[1]
        n = (
            np.cos(yaw) * np.cos(roll) * right0
            + np.sin(yaw) * fwd0
            + np.cos(yaw) * np.sin(roll) * up0
        )
        return n / np.linalg.norm(n)

    def loss(params):
        n = normal(params)
        offset = center @ n + params[2] * extent
        reflected = sample - 2.0 * ((sample @ n) - offset)[:, None] * n
        d = tree.query(reflected)[0]
        return float(np.mean(np.minimum(d, 0.05 * extent) ** 2))

    best = minimize(
        loss,
        x0=np.zeros(3),
        method="Nelder-Mead",
        options={"xatol": 1e-4, "fatol": 1e-12, "maxiter": 400, "initial_simplex": None},
    )
    n = normal(best.x)
    offset = center @ n + best.x[2] * extent
    origin = center - ((center @ n) - offset) * n
    right = n
    up_v = up0 - (up0 @ right) * right
    up_v /= np.linalg.norm(up_v)
    fwd = np.cross(right, up_v)
    return Frame(right=right, up=up_v, forward=fwd, origin=origin)


def midline_profile(
    vertices: np.ndarray, faces: np.ndarray, frame: Frame, *, n_samples: int = 600
) -> tuple[np.ndarray, np.ndarray]:
    """Front-most depth of the skin's cut by the symmetry plane, per height.

    Parameters
    ----------
    vertices : ndarray, shape (n, 3)
        Skin vertices, in head coordinates.
    faces : ndarray of int, shape (m, 3)
        Skin triangles.
    frame : Frame
        The head frame (:func:`symmetry_frame`).
    n_samples : int
        Number of heights sampled; default 600.

    Returns
    -------
    heights : ndarray, shape (n_samples,)
        Heights, in frame coordinates.
    depths : ndarray, shape (n_samples,)
        Front-most depth at each height, in frame coordinates (NaN where the plane does not
        cut the skin).

    Raises
    ------
    CalibrationError
        If the symmetry plane does not cut the skin.
    """
    coords = frame.to_frame(vertices)
    x = coords[:, 0]
    tri_x = x[faces]
    crossing = (tri_x.min(1) <= 0) & (tri_x.max(1) >= 0)
    segments = []
    for a, b in ((0, 1), (1, 2), (2, 0)):
        ia, ib = faces[crossing, a], faces[crossing, b]
        xa, xb = x[ia], x[ib]
        ok = (xa * xb <= 0) & (xa != xb)
        t = xa[ok] / (xa[ok] - xb[ok])
        p = coords[ia[ok]] + t[:, None] * (coords[ib[ok]] - coords[ia[ok]])
        segments.append(p)
    if not segments or sum(len(s) for s in segments) < 4:
        raise CalibrationError("the symmetry plane does not cut the skin: cannot find a profile")
    pts = np.concatenate(segments)
    # Cut points come in pairs per triangle; the profile is the upper envelope of their depth.
    # Interpolate along each triangle's cut segment by sampling heights densely.
    tri_pts = []
    for k in range(3):
        a, b = (k, (k + 1) % 3)
        ia, ib = faces[crossing, a], faces[crossing, b]
        xa, xb = x[ia], x[ib]
        ok = (xa * xb <= 0) & (xa != xb)
        t = np.where(ok, xa / np.where(xa != xb, xa - xb, 1.0), np.nan)
        tri_pts.append(coords[ia] + t[:, None] * (coords[ib] - coords[ia]))
    tri_pts = np.stack(tri_pts, 1)  # (m, 3 edges, 3)
    heights = np.linspace(pts[:, 1].min(), pts[:, 1].max(), n_samples)
    depth = np.full(n_samples, -np.inf)
    for e0, e1 in ((0, 1), (1, 2), (0, 2)):
        p, q = tri_pts[:, e0], tri_pts[:, e1]
        good = np.isfinite(p[:, 1]) & np.isfinite(q[:, 1])
        p, q = p[good], q[good]
        lo, hi = np.minimum(p[:, 1], q[:, 1]), np.maximum(p[:, 1], q[:, 1])
        i0 = np.searchsorted(heights, lo)
        i1 = np.searchsorted(heights, hi, side="right")
        for j in np.nonzero(i1 > i0)[0]:
            hs = heights[i0[j] : i1[j]]
            dy = q[j, 1] - p[j, 1]
            t = (hs - p[j, 1]) / dy if dy != 0 else np.zeros_like(hs)
            zs = p[j, 2] + t * (q[j, 2] - p[j, 2])
            depth[i0[j] : i1[j]] = np.maximum(depth[i0[j] : i1[j]], zs)
    depth[~np.isfinite(depth)] = np.nan
    return heights, depth


@dataclass(frozen=True)
class Landmarks:
    """Midline landmarks in frame coordinates (x = 0): ``{name: (height, depth)}``.

    Parameters
    ----------
    points : dict of str to (float, float)
        ``(height, depth)`` of each landmark, by name.
    """

    points: dict[str, tuple[float, float]]

    def as_array(self, names) -> np.ndarray:
        return np.array([[0.0, *self.points[n]] for n in names])


def _smooth(values: np.ndarray, width: int) -> np.ndarray:
    if width < 2:
        return values
    kernel = np.hanning(2 * width + 1)
    kernel /= kernel.sum()
    padded = np.pad(values, width, mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def nose_tip_index(heights: np.ndarray, depths: np.ndarray) -> int:
    """Index of the front-most profile point above the lowest quarter of the profile.

    Parameters
    ----------
    heights : ndarray, shape (k,)
        Profile heights.
    depths : ndarray, shape (k,)
        Profile depths (NaN where none).

    Returns
    -------
    int
        Index into ``heights`` of the nose tip.

    Raises
    ------
    CalibrationError
        If the profile is empty.
    """
    good = np.isfinite(depths)
    if not good.any():
        raise CalibrationError("the midline profile is empty")
    h = heights[good]
    upper = heights >= h.min() + 0.25 * (h.max() - h.min())
    cand = np.nonzero(upper & good)[0]
    return int(cand[np.argmax(depths[cand])])


def profile_landmarks(heights: np.ndarray, depths: np.ndarray, *, nose_chin: float) -> Landmarks:
    """Nose tip, subnasale, upper lip, mouth line, lower lip, sulcus and chin on a profile.

    Parameters
    ----------
    heights : ndarray, shape (k,)
        Profile heights (:func:`midline_profile`).
    depths : ndarray, shape (k,)
        Profile depths (NaN where none).
    nose_chin : float
        The expected nose-tip-to-chin distance, in frame units (sets the search windows).

    Returns
    -------
    Landmarks
        The landmarks found.

    Raises
    ------
    CalibrationError
        If the profile is too short or a landmark cannot be found.
    """
    good = np.isfinite(depths)
    if good.sum() < 20:
        raise CalibrationError("the midline profile is too short to find landmarks")
    h = heights[good]
    d = depths[good]
    step = float(np.median(np.diff(h)))
    from scipy.ndimage import median_filter

    # a median removes the spikes where the cut runs into a mouth opening or a nostril
    width = max(3, int(0.03 * nose_chin / step) | 1)
    d = _smooth(median_filter(d, size=width, mode="nearest"), max(1, int(0.01 * nose_chin / step)))
    nose_i = nose_tip_index(h, d)
    nose_h = h[nose_i]

    def extremum(lo_frac, hi_frac, kind):
        window = (h <= nose_h - lo_frac * nose_chin) & (h >= nose_h - hi_frac * nose_chin)
        if not window.any():
            raise CalibrationError(
                f"profile landmark search window {lo_frac:.2f}-{hi_frac:.2f} of the "
                "nose-chin distance is outside the skin"
            )
        idx = np.nonzero(window)[0]
        k = idx[np.argmax(d[idx])] if kind == "max" else idx[np.argmin(d[idx])]
        return int(k)

    # Candide-3 proportions (nose tip at 0, chin at 1): subnasale 0.07, upper lip 0.31,
    # mouth 0.38, lower lip 0.48, sulcus 0.58, chin tip ~0.85.
    sub = extremum(0.02, 0.25, "min")
    upper_lip = extremum(max(0.1, (nose_h - h[sub]) / nose_chin + 0.02), 0.45, "max")
    mouth = extremum((nose_h - h[upper_lip]) / nose_chin + 0.02, 0.6, "min")
    lower_lip = extremum((nose_h - h[mouth]) / nose_chin + 0.02, 0.7, "max")
    sulcus = extremum((nose_h - h[lower_lip]) / nose_chin + 0.02, 0.85, "min")
    chin = extremum((nose_h - h[sulcus]) / nose_chin + 0.02, 1.15, "max")
    names = {
        "nose_tip": nose_i,
        "subnasale": sub,
        "upper_lip": upper_lip,
        "mouth": mouth,
        "lower_lip": lower_lip,
        "sulcus": sulcus,
        "chin": chin,
    }
    return Landmarks(points={k: (float(h[i]), float(d[i])) for k, i in names.items()})
