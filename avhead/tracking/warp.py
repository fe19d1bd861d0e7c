"""Piecewise-affine warps between a triangle mesh's image and a shape-free texture.

:class:`TextureMap` is the fixed reference texture of the tracker: every pixel inside the mesh
drawn in a reference shape knows its triangle and barycentric coordinates, so that for any
placement of the mesh in a frame the pixel's source position is ``B @ points`` (``B`` a sparse
``(n_pixels, n_vertices)`` matrix of barycentric weights) and sampling is one ``cv2.remap``.

:func:`rasterize` is the inverse direction (texture or image -> a new mesh placement) used to
render synthetic sequences and to paint overlays.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import scipy.sparse as sp

from avhead.errors import ConfigError

__all__ = ["TextureMap", "build_texture_map", "triangle_ids", "rasterize"]

_SHIFT = 4  # sub-pixel bits for cv2.fillConvexPoly


def triangle_ids(
    points: np.ndarray, faces: np.ndarray, depth: np.ndarray | None, shape: tuple[int, int]
) -> np.ndarray:
    """Which triangle covers each pixel (-1: none), front-most first (painter's algorithm).

    Parameters
    ----------
    points : ndarray, shape (n_vertices, 2)
        Vertex positions in pixels (x right, y down); pixel centres are at integers.
    faces : ndarray, shape (n_faces, 3)
        Triangles (vertex indices).
    depth : ndarray, shape (n_vertices,) or None
        Larger is nearer the viewer; ``None`` draws in face order.
    shape : (height, width)
        Size of the image, in pixels.

    Returns
    -------
    ndarray of int32, shape (height, width)
        The triangle index of each pixel, -1 where none covers it.
    """
    ids = np.full(shape, -1, dtype=np.int32)
    scaled = np.round(np.asarray(points, dtype=np.float64) * (1 << _SHIFT)).astype(np.int32)
    order = np.arange(len(faces))
    if depth is not None:
        order = np.argsort(np.asarray(depth)[faces].mean(axis=1), kind="stable")
    for f in order:
        tri = scaled[faces[f]]
        # Degenerate (zero-area) triangles, e.g. a closed mouth's inner lips, cover nothing.
        area2 = (tri[1, 0] - tri[0, 0]) * (tri[2, 1] - tri[0, 1]) - (tri[2, 0] - tri[0, 0]) * (
            tri[1, 1] - tri[0, 1]
        )
        if area2 != 0:
            cv2.fillConvexPoly(ids, tri, int(f), lineType=cv2.LINE_8, shift=_SHIFT)
    return ids


def _raw_barycentric(tri: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points ``xy`` (n, 2) in triangles ``tri`` (n, 3, 2)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, xy - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)
    w1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    w2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    return np.stack([1.0 - w1 - w2, w1, w2], axis=1)


def _barycentric(
    points: np.ndarray,
    faces: np.ndarray,
    face_index: np.ndarray,
    xy: np.ndarray,
    depth: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Triangle and barycentric coordinates of pixel positions ``xy`` (n, 2).

    The rasteriser also marks pixels whose centres lie a hair outside their triangle (on an
    edge shared with a neighbour, or on the mesh's border). Those are moved to the front-most
    triangle that contains them when there is one; the rest keep their triangle with clamped,
    renormalised coordinates. Returns ``(face_index, bary)``.
    """
    face_index = np.array(face_index, copy=True)
    bary = _raw_barycentric(points[faces[face_index]], xy)
    outside = np.nonzero(bary.min(axis=1) < -1e-9)[0]
    if outside.size:
        n_faces = faces.shape[0]
        # Per face, the inverse of [[x_a x_b x_c], [y_a y_b y_c], [1 1 1]] maps (x, y, 1) to
        # barycentric coordinates; degenerate faces get a matrix that rejects every point.
        corners = np.ones((n_faces, 3, 3))
        corners[:, :2, :] = points[faces].transpose(0, 2, 1)
        det = np.linalg.det(corners)
        good = np.abs(det) > 1e-9
        inverse = np.zeros((n_faces, 3, 3))
        inverse[good] = np.linalg.inv(corners[good])
        inverse[~good] = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
        xyh = np.concatenate([xy[outside], np.ones((outside.size, 1))], axis=1)
        all_bary = np.einsum("fij,nj->nfi", inverse, xyh)
        inside = all_bary.min(axis=2) >= -1e-9
        face_depth = np.zeros(n_faces) if depth is None else np.asarray(depth)[faces].mean(axis=1)
        score = np.where(inside, face_depth[None, :], -np.inf)
        best = score.argmax(axis=1)
        found = np.isfinite(score[np.arange(outside.size), best])
        face_index[outside[found]] = best[found]
        bary[outside[found]] = all_bary[np.arange(outside.size), best][found]
    bary = np.clip(bary, 0.0, 1.0)
    return face_index, bary / bary.sum(axis=1, keepdims=True)


@dataclass(frozen=True, eq=False)
class TextureMap:
    """The shape-free reference texture: pixels, their triangles and barycentric weights.

    Parameters
    ----------
    width, height : int
        Size of the reference image.
    rows, cols : ndarray, shape (n_pixels,)
        Positions of the pixels inside the mesh.
    face_index : ndarray, shape (n_pixels,)
        Triangle of each pixel (index into ``faces``).
    bary : ndarray, shape (n_pixels, 3)
        Barycentric coordinates of each pixel in its triangle.
    faces : ndarray, shape (n_faces, 3)
        Triangles (vertex indices).
    weights : scipy.sparse.csr_matrix, shape (n_pixels, n_vertices)
        ``weights @ points`` gives every pixel's position for a mesh placement ``points``.
    reference : ndarray, shape (n_vertices, 2)
        The vertex positions that define the reference texture.
    model_spacing : float
        Size of one texture pixel in the units of the mesh it was drawn from (1 if unknown).
    """

    width: int
    height: int
    rows: np.ndarray
    cols: np.ndarray
    face_index: np.ndarray
    bary: np.ndarray
    faces: np.ndarray
    weights: sp.csr_matrix
    reference: np.ndarray
    model_spacing: float = 1.0

    @property
    def n_pixels(self) -> int:
        return int(self.rows.size)

    def positions(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Source positions ``(x, y)`` (float32, shape (1, n_pixels)) for a placement."""
        xy = self.weights @ np.asarray(points, dtype=np.float64)
        return (
            xy[:, 0].astype(np.float32).reshape(1, -1),
            xy[:, 1].astype(np.float32).reshape(1, -1),
        )

    def sample(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Warp ``image`` under the mesh placed at ``points`` into the texture.

        Returns shape ``(n_pixels,)`` for a one-channel image, ``(n_pixels, c)`` otherwise;
        positions outside the image read the nearest border pixel.
        """
        map_x, map_y = self.positions(points)
        out = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(self.n_pixels, -1) if out.ndim == 3 else out.reshape(-1)

    def to_image(self, values: np.ndarray, *, fill: float = 0.0) -> np.ndarray:
        """Lay per-pixel ``values`` (n_pixels,) or (n_pixels, c) out as a reference image."""
        values = np.asarray(values)
        out = np.full((self.height, self.width, *values.shape[1:]), fill, dtype=values.dtype)
        out[self.rows, self.cols] = values
        return out


def build_texture_map(
    reference: np.ndarray,
    faces: np.ndarray,
    *,
    width: int,
    height: int,
    depth: np.ndarray | None = None,
    model_spacing: float = 1.0,
) -> TextureMap:
    """Rasterise the mesh drawn at ``reference`` (pixels) into a :class:`TextureMap`.

    Parameters
    ----------
    reference : ndarray, shape (n_vertices, 2)
        Vertex positions in the reference image, in pixels.
    faces : ndarray of int, shape (n_faces, 3)
        Triangles (vertex indices).
    width, height : int
        Size of the reference image, in pixels (at least 4 each).
    depth : ndarray, shape (n_vertices,), optional
        Larger is nearer the viewer; default face order.
    model_spacing : float
        Records the size of a pixel in the mesh's own units; default 1.

    Returns
    -------
    TextureMap
        The texture's pixels, their triangles and barycentric weights.

    Raises
    ------
    ConfigError
        If the texture is smaller than 4x4 pixels or the mesh covers no pixel.
    """
    reference = np.asarray(reference, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if width < 4 or height < 4:
        raise ConfigError(f"texture size must be at least 4x4 pixels, got {width}x{height}")
    ids = triangle_ids(reference, faces, depth, (height, width))
    rows, cols = np.nonzero(ids >= 0)
    if rows.size == 0:
        raise ConfigError("the reference mesh covers no pixel of the texture")
    xy = np.stack([cols, rows], axis=1).astype(np.float64)
    face_index, bary = _barycentric(reference, faces, ids[rows, cols].astype(np.int64), xy, depth)
    n = rows.size
    weights = sp.csr_matrix(
        (bary.ravel(), (np.repeat(np.arange(n), 3), faces[face_index].ravel())),
        shape=(n, reference.shape[0]),
    )
    return TextureMap(
        width=int(width),
        height=int(height),
        rows=rows,
        cols=cols,
        face_index=face_index,
        bary=bary,
        faces=faces,
        weights=weights,
        reference=reference,
        model_spacing=float(model_spacing),
    )


def rasterize(
    source: np.ndarray,
    source_points: np.ndarray,
    target_points: np.ndarray,
    faces: np.ndarray,
    *,
    shape: tuple[int, int],
    depth: np.ndarray | None = None,
    background: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-affine warp of ``source`` from the mesh at ``source_points`` to ``target_points``.

    ``source`` is drawn under the mesh at ``source_points`` onto the mesh at ``target_points``
    in an image of ``shape`` (height, width).

    Parameters
    ----------
    source : ndarray, shape (src_height, src_width[, n_channels])
        The source image.
    source_points : ndarray, shape (n_vertices, 2)
        Vertex positions in ``source``, in pixels.
    target_points : ndarray, shape (n_vertices, 2)
        Vertex positions in the output image, in pixels.
    faces : ndarray of int, shape (n_faces, 3)
        Triangles (vertex indices).
    shape : (height, width)
        Size of the output image.
    depth : ndarray, shape (n_vertices,), optional
        Larger is nearer the viewer; default face order.
    background : ndarray, optional
        The output image's pixels where no triangle covers it (copied); default zeros.

    Returns
    -------
    image : ndarray, shape (height, width[, n_channels])
        The warped image, dtype of ``source``.
    covered : ndarray of bool, shape (height, width)
        The coverage mask.
    """
    source_points = np.asarray(source_points, dtype=np.float64)
    target_points = np.asarray(target_points, dtype=np.float64)
    ids = triangle_ids(target_points, faces, depth, shape)
    rows, cols = np.nonzero(ids >= 0)
    xy = np.stack([cols, rows], axis=1).astype(np.float64)
    face_index, bary = _barycentric(
        target_points, faces, ids[rows, cols].astype(np.int64), xy, depth
    )
    src = np.einsum("nk,nkc->nc", bary, source_points[faces[face_index]])
    if background is None:
        out = np.zeros((*shape, *source.shape[2:]), dtype=source.dtype)
    else:
        out = np.array(background, copy=True)
    if rows.size:
        sampled = cv2.remap(
            source,
            src[:, 0].astype(np.float32).reshape(1, -1),
            src[:, 1].astype(np.float32).reshape(1, -1),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        out[rows, cols] = sampled.reshape(rows.size, *source.shape[2:])
    return out, ids >= 0
