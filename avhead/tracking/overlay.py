"""Draw the fitted Candide-3 mesh over a frame, so that a person can judge the fit."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["draw_overlay", "draw_mesh"]

_MOUTH_VERTICES = frozenset((7, 8, 31, 33, 40, 64, 66, 79, 80, 81, 82, 83, 84, 85, 86, 87, 88, 89))


def draw_mesh(
    frame: np.ndarray,
    points: np.ndarray,
    faces: np.ndarray,
    *,
    color: tuple[int, int, int] = (255, 255, 255),
    mouth_color: tuple[int, int, int] = (255, 60, 60),
    scale: int = 1,
) -> np.ndarray:
    """A copy of ``frame`` with the mesh edges drawn.

    The frame is optionally enlarged ``scale`` times; edges between mouth vertices are drawn in
    ``mouth_color``.

    Parameters
    ----------
    frame : ndarray of uint8, shape (height, width, 3) or (height, width)
        RGB (or gray) frame.
    points : ndarray, shape (n_vertices, 2)
        Projected vertices, in pixels of ``frame``.
    faces : ndarray of int, shape (n_faces, 3)
        Triangles (vertex indices).
    color : tuple of int
        RGB colour of the edges.
    mouth_color : tuple of int
        RGB colour of the mouth edges.
    scale : int
        Enlargement factor; default 1.

    Returns
    -------
    ndarray of uint8, shape (scale * height, scale * width, 3)
        The drawn RGB frame.
    """
    out = np.ascontiguousarray(frame if frame.ndim == 3 else np.repeat(frame[..., None], 3, 2))
    if scale != 1:
        out = cv2.resize(out, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    else:
        out = out.copy()
    shift = 4
    pts = np.round((np.asarray(points) * scale + (scale - 1) / 2) * (1 << shift)).astype(np.int32)
    edges = set()
    for a, b, c in np.asarray(faces):
        for e in ((a, b), (b, c), (c, a)):
            edges.add((min(e), max(e)))
    for a, b in sorted(edges):
        col = mouth_color if a in _MOUTH_VERTICES and b in _MOUTH_VERTICES else color
        cv2.line(out, tuple(pts[a]), tuple(pts[b]), col, 1, cv2.LINE_AA, shift)
    return out


def draw_overlay(frame: np.ndarray, state, *, scale: int = 1, text: bool = True) -> np.ndarray:
    """Frame with the tracked mesh of ``state`` (a :class:`~avhead.tracking.TrackState`).

    Lost frames are drawn in orange; with ``text`` the mouth-unit values and the residual are
    written in the corner.

    Parameters
    ----------
    frame : ndarray of uint8, shape (height, width, 3) or (height, width)
        RGB (or gray) frame.
    state : TrackState
        The tracked state of that frame.
    scale : int
        Enlargement factor; default 1.
    text : bool
        Write the unit values and residual; default True.

    Returns
    -------
    ndarray of uint8, shape (scale * height, scale * width, 3)
        The drawn RGB frame.
    """
    lost = bool(state.lost)
    color = (255, 160, 0) if lost else (255, 255, 255)
    out = draw_mesh(frame, state.points, state.faces, color=color, scale=scale)
    if text:
        lines = [f"{n} {v:+.2f}" for n, v in zip(state.unit_names, state.units, strict=True)]
        lines.append(f"res {state.residual:.2f}{'  LOST' if lost else ''}")
        for i, line in enumerate(lines):
            org = (4, 12 + 12 * i)
            cv2.putText(out, line, org, cv2.FONT_HERSHEY_PLAIN, 0.8, (0, 0, 0), 2, cv2.LINE_AA)
            cv2.putText(out, line, org, cv2.FONT_HERSHEY_PLAIN, 0.8, color, 1, cv2.LINE_AA)
    return out
