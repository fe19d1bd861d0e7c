"""A stable face crop for the natural condition (OpenCV's bundled Haar cascade).

The face is detected on a few frames spread over the clip; the crop box is the median detection
(so it does not jitter from frame to frame), enlarged by a margin, given the output aspect ratio
and shifted inside the frame. Every frame of the token is cut with the same box and scaled to the
output size.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from avhead.errors import ConfigError

__all__ = ["CropBox", "detect_face", "stable_face_box", "crop_frames"]

_log = logging.getLogger(__name__)
_CASCADE = None


@dataclass(frozen=True)
class CropBox:
    """A crop rectangle in source pixels (``x, y`` top-left; ``w, h`` size).

    Parameters
    ----------
    x, y : int
        Top-left corner, in pixels.
    w, h : int
        Width and height, in pixels.
    detected : bool, optional
        False when no face was found and the whole frame is used (default True).
    """

    x: int
    y: int
    w: int
    h: int
    detected: bool = True  # False: no face found, the whole frame is used

    def as_list(self) -> list[int]:
        return [self.x, self.y, self.w, self.h]


def _cascade():
    global _CASCADE
    if _CASCADE is None:
        import cv2

        path = cv2.data.haarcascades + "haarcascade_frontalface_default.xml"
        _CASCADE = cv2.CascadeClassifier(path)
        if _CASCADE.empty():
            raise ConfigError(f"cannot load OpenCV's face cascade from {path}")
    return _CASCADE


def detect_face(frame: np.ndarray) -> tuple[int, int, int, int] | None:
    """The largest frontal face in an RGB frame as (x, y, w, h), or ``None``.

    Parameters
    ----------
    frame : numpy.ndarray, shape (height, width, 3)
        A uint8 RGB frame.

    Returns
    -------
    tuple of int or None
        (x, y, w, h) of the largest face found by OpenCV's Haar cascade, in pixels; None when
        there is none.

    Raises
    ------
    ConfigError
        If OpenCV's face cascade cannot be loaded.
    """
    import cv2

    gray = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
    gray = cv2.equalizeHist(gray)
    h, w = gray.shape
    faces = _cascade().detectMultiScale(
        gray, scaleFactor=1.1, minNeighbors=5, minSize=(max(24, w // 12), max(24, h // 12))
    )
    if len(faces) == 0:
        return None
    x, y, fw, fh = max(faces, key=lambda f: f[2] * f[3])
    return int(x), int(y), int(fw), int(fh)


def stable_face_box(
    frames: np.ndarray, *, aspect: float, margin: float = 0.35, n_probe: int = 7
) -> CropBox:
    """One crop box for all ``frames``: median face detection, margin, aspect, kept inside.

    Parameters
    ----------
    frames : ndarray, shape (n_frames, height, width, 3)
        The token's uint8 RGB frames.
    aspect : float
        Output width / height.
    margin : float
        Added on every side, as a fraction of the face size.
    n_probe : int
        Number of frames (evenly spread) the face is detected on.

    Returns
    -------
    CropBox
        The box, of aspect ``aspect``, inside the frame; the whole frame (``detected`` False)
        when no face is found.
    """
    n, height, width = frames.shape[:3]
    picks = np.unique(np.linspace(0, n - 1, min(n_probe, n)).round().astype(int))
    boxes = [b for b in (detect_face(frames[i]) for i in picks) if b is not None]
    if not boxes:
        _log.warning("no face found in %d probed frames: using the whole frame", len(picks))
        return _fit(width / 2, height / 2, width, height, aspect, width, height, detected=False)
    arr = np.median(np.asarray(boxes, dtype=float), axis=0)
    cx, cy = arr[0] + arr[2] / 2, arr[1] + arr[3] / 2
    # The Haar box stops at the chin: move the centre down a little so the jaw stays inside.
    cy += 0.08 * arr[3]
    bw, bh = arr[2] * (1 + 2 * margin), arr[3] * (1 + 2 * margin)
    return _fit(cx, cy, bw, bh, aspect, width, height, detected=True)


def _fit(cx, cy, bw, bh, aspect, width, height, *, detected) -> CropBox:
    # grow the box to the output aspect ratio, shrink it if it exceeds the frame
    if bw / bh < aspect:
        bw = bh * aspect
    else:
        bh = bw / aspect
    scale = min(1.0, width / bw, height / bh)
    bw, bh = bw * scale, bh * scale
    w, h = max(2, round(bw)), max(2, round(bh))
    x = round(float(min(max(cx - w / 2, 0), width - w)))
    y = round(float(min(max(cy - h / 2, 0), height - h)))
    return CropBox(x=x, y=y, w=int(w), h=int(h), detected=detected)


def crop_frames(frames: np.ndarray, box: CropBox, *, size: tuple[int, int]) -> np.ndarray:
    """Cut ``box`` out of every frame and scale to ``size`` = (width, height).

    Parameters
    ----------
    frames : numpy.ndarray, shape (n_frames, height, width, 3)
        uint8 RGB frames.
    box : CropBox
        The region to cut.
    size : tuple of int
        Output (width, height), in pixels.

    Returns
    -------
    numpy.ndarray, shape (n_frames, size[1], size[0], 3)
        The cropped, scaled frames.
    """
    import cv2

    out_w, out_h = size
    region = frames[:, box.y : box.y + box.h, box.x : box.x + box.w]
    interp = cv2.INTER_AREA if box.w > out_w else cv2.INTER_CUBIC
    return np.stack(
        [cv2.resize(np.ascontiguousarray(f), (out_w, out_h), interpolation=interp) for f in region]
    )
