"""The working resolution: HD video is tracked at the face size where the tracker is validated.

A lab's camera gives 1920x1080 or 3840x2160 frames with a face 4-10 times larger than GRID's.
The tracker's cost per frame grows with the face's pixel area (blur and gradients of the region
under the mesh) and the decoder's colour conversion with the frame's, while its accuracy does
not improve beyond the size of the shape-free texture (64 pixels across). So the face decides
the resolution, not the file:

1. the first frames are reduced to :data:`DETECTION_SIDE` pixels on their shorter side, the face
   and eyes are found there (:func:`~avhead.tracking.detect.detect_landmarks`) and the face's
   size in the original frame measured (pixels per Candide-3 unit, from the eyes);
2. the *working factor* ``f = working_scale / face_scale`` (``TrackerConfig.working_scale``,
   80 by default: GRID's faces are 75-80) is applied to every frame while it is decoded
   (libswscale scales and converts in one pass: only the luma when the tracker works on gray
   values), when it reduces the frame below :data:`REDUCE_BELOW` times (else the frame is
   tracked as it is, bit-identical to tracking without this module);
3. the tracker runs on the working frames and every :class:`~avhead.tracking.TrackState` is
   mapped back to the original pixels (scale ``/ f``, translation and mesh points through the
   pixel-centre convention ``u = (u_w + 0.5) / f - 0.5``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from avhead.tracking.tracker import TrackState

__all__ = [
    "DETECTION_SIDE",
    "REDUCE_BELOW",
    "SourceFrame",
    "WorkingFrame",
    "choose_factor",
    "face_scale",
]

#: Shorter side (pixels) of the frames the face size is measured on.
DETECTION_SIDE = 480
#: Frames are reduced only when the working factor is below this.
REDUCE_BELOW = 0.8


class SourceFrame:
    """One frame of the video, converted on demand at any size.

    Parameters
    ----------
    frame : av.VideoFrame or ndarray
        A decoded frame (scaled by libswscale) or an RGB uint8 array (scaled by OpenCV's area
        averaging).
    """

    def __init__(self, frame):
        self._frame = frame
        if isinstance(frame, np.ndarray):
            self.height, self.width = frame.shape[:2]
        else:
            self.width, self.height = frame.width, frame.height

    def array(self, size: tuple[int, int] | None = None, fmt: str = "rgb24") -> np.ndarray:
        """The frame as ``rgb24`` (h, w, 3) or ``gray`` (h, w) uint8.

        Parameters
        ----------
        size : tuple of int, optional
            ``(width, height)``; default the frame's own.
        fmt : {"rgb24", "gray"}
            RGB or the luma.

        Returns
        -------
        ndarray of uint8
            The frame.
        """
        frame = self._frame
        if not isinstance(frame, np.ndarray):
            from avhead.video import frame_array

            return frame_array(frame, size=size, format=fmt)
        if size is not None and (size[0], size[1]) != (self.width, self.height):
            frame = cv2.resize(frame, (int(size[0]), int(size[1])), interpolation=cv2.INTER_AREA)
        if fmt == "gray":
            return cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY)
        return frame


@dataclass(frozen=True)
class WorkingFrame:
    """The working resolution of a video.

    Parameters
    ----------
    width, height : int
        The working frame's size; ``fx = width / original width``, ``fy`` likewise (equal up
        to rounding).
    original : tuple of int
        ``(width, height)`` of the video's own frames.
    """

    width: int
    height: int
    original: tuple[int, int]

    @classmethod
    def of(cls, width: int, height: int, factor: float) -> WorkingFrame:
        """The working frame of a ``width`` x ``height`` video reduced by ``factor``.

        Parameters
        ----------
        width, height : int
            The video's frame size.
        factor : float
            The reduction (1 or more: none).

        Returns
        -------
        WorkingFrame
            Its size (at least 32 pixels a side).
        """
        if factor >= 1.0:
            return cls(int(width), int(height), (int(width), int(height)))
        h = max(32, round(height * factor))
        w = max(32, round(width * h / height))
        return cls(int(w), int(h), (int(width), int(height)))

    @property
    def size(self) -> tuple[int, int]:
        return (self.width, self.height)

    @property
    def fx(self) -> float:
        return self.width / self.original[0]

    @property
    def fy(self) -> float:
        return self.height / self.original[1]

    @property
    def reduced(self) -> bool:
        return self.size != self.original

    @property
    def factor(self) -> float:
        return float(np.sqrt(self.fx * self.fy))

    def to_original(self, state: TrackState) -> TrackState:
        """``state`` (tracked on the working frame) in the original frame's pixels.

        Parameters
        ----------
        state : TrackState
            Tracked on the working frame.

        Returns
        -------
        TrackState
            Pose and mesh points in the original frame's pixels.
        """
        if not self.reduced:
            return state
        pose = np.array(state.pose, dtype=float)
        pose[3] /= self.factor
        pose[4] = (pose[4] + 0.5) / self.fx - 0.5
        pose[5] = (pose[5] + 0.5) / self.fy - 0.5
        points = (np.asarray(state.points, dtype=float) + 0.5) / [self.fx, self.fy] - 0.5
        return replace(state, pose=pose, points=points)


def face_scale(frame: SourceFrame, *, min_face: float, candide) -> tuple[float, object, bool]:
    """The face's size in ``frame``'s own pixels per Candide-3 unit (from the eyes), measured
    on the frame reduced to :data:`DETECTION_SIDE` pixels on its shorter side; the
    :class:`~avhead.tracking.Landmarks` found; and whether they are in the frame's own pixels
    (the frame needed no reduction).

    Parameters
    ----------
    frame : SourceFrame
        The frame.
    min_face : float
        Smallest face, a fraction of the shorter side.
    candide : Candide
        The face model.

    Returns
    -------
    scale : float
        Pixels per Candide-3 unit in the frame's own pixels.
    landmarks : Landmarks
        What was detected (in the reduced frame's pixels unless ``own``).
    own : bool
        Whether ``landmarks`` are in the frame's own pixels.

    Raises
    ------
    FaceNotFoundError
        When there is no face.
    """
    from avhead.tracking.detect import detect_landmarks, fit_initial

    det = min(1.0, DETECTION_SIDE / min(frame.width, frame.height))
    small = WorkingFrame.of(frame.width, frame.height, det)
    landmarks = detect_landmarks(frame.array(small.size), min_face=min_face)
    pose, _ = fit_initial(candide, landmarks, fit_shape=False)
    return float(pose[3]) / small.factor, landmarks, not small.reduced


def choose_factor(scale: float, working_scale: float | None) -> float:
    """The working factor for a face of ``scale`` pixels per unit.

    Parameters
    ----------
    scale : float
        The face's size, pixels per Candide-3 unit.
    working_scale : float or None
        ``TrackerConfig.working_scale``.

    Returns
    -------
    float
        The reduction (1: keep the frame).
    """
    if working_scale is None or scale <= 0:
        return 1.0
    factor = working_scale / scale
    return factor if factor < REDUCE_BELOW else 1.0
