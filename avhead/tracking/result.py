"""Tracking a whole video: :func:`track_video` and its :class:`TrackResult`."""

from __future__ import annotations

import csv
import io
import logging
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from avhead._atomic import atomic_write_text
from avhead.candide import Candide
from avhead.errors import TrackerConfigError, TrackingError, VideoError
from avhead.tracking.config import TrackerConfig
from avhead.tracking.detect import FaceNotFoundError
from avhead.tracking.geometry import POSE_NAMES
from avhead.tracking.person import PersonModel
from avhead.tracking.tracker import FaceTracker, TrackState

__all__ = ["TrackResult", "track_video"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class TrackResult:
    """Per-frame tracker output for one video.

    Parameters
    ----------
    times : ndarray, shape (n_frames,)
        Presentation time of each frame in seconds from the first frame.
    pose : ndarray, shape (n_frames, 6)
        ``rx, ry, rz`` (radians), ``scale`` (pixels per Candide-3 unit), ``tx, ty`` (pixels).
    units : ndarray, shape (n_frames, k)
        Animation-unit values (Candide-3 units: a value of 1 moves each vertex by the unit's
        displacement in the WFM file), columns named by ``unit_names``.
    unit_names : tuple of str
        Names of the columns of ``units``.
    residual : ndarray, shape (n_frames,)
        RMS difference between the normalised texture and the appearance model.
    lost : ndarray of bool, shape (n_frames,)
        Frames where the fit failed the residual / geometry checks (their values are the last
        good ones, or the re-initialised ones).
    shape_params : ndarray, shape (n_shape_units,)
        The person's Candide-3 shape parameters σ fitted at initialisation.
    shape_names : tuple of str
        Names of ``shape_params``.
    fps : float
        Frame rate, in frames per second.
    source : str or None
        The video path when tracking a file.
    config : TrackerConfig or None
        The tracker configuration.
    person : PersonModel or None
        The shape and neutral texture used (given, or made from the first tracked frame):
        pass it to :func:`track_video` for the other clips of the same person.
    working_factor : float
        How much the frames were reduced for tracking (1: tracked at their own resolution;
        see :mod:`avhead.tracking.working`). ``pose`` is always in the video's own pixels.
    """

    times: np.ndarray
    pose: np.ndarray
    units: np.ndarray
    unit_names: tuple[str, ...]
    residual: np.ndarray
    lost: np.ndarray
    shape_params: np.ndarray
    shape_names: tuple[str, ...]
    fps: float
    source: str | None = None
    config: TrackerConfig | None = None
    person: PersonModel | None = None
    working_factor: float = 1.0

    pose_names = POSE_NAMES

    @property
    def n_frames(self) -> int:
        return int(self.times.size)

    def visual(self, names: Sequence[str]) -> np.ndarray:
        """Columns of ``units`` by name, shape ``(n_frames, len(names))``."""
        missing = [n for n in names if n not in self.unit_names]
        if missing:
            raise TrackingError(
                f"units {missing} were not tracked (tracked: {', '.join(self.unit_names)})"
            )
        return self.units[:, [self.unit_names.index(n) for n in names]]

    def columns(self) -> list[str]:
        """CSV header: time, the pose, the units, residual, lost."""
        return ["time", *POSE_NAMES, *self.unit_names, "residual", "lost"]

    def to_csv_text(self) -> str:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(self.columns())
        for i in range(self.n_frames):
            writer.writerow(
                [f"{self.times[i]:.6f}"]
                + [f"{v:.6f}" for v in self.pose[i]]
                + [f"{v:.6f}" for v in self.units[i]]
                + [f"{self.residual[i]:.6f}", int(self.lost[i])]
            )
        return buffer.getvalue()

    def to_csv(self, path: str | Path) -> None:
        """Write the table of :meth:`columns` to ``path`` (atomically)."""
        atomic_write_text(path, self.to_csv_text())


def _frames_from(path_or_frames, fps: float | None):
    """``(opener, n_frames or None, fps, source)``; ``opener(skip_loop_filter, max_frames)``
    gives an iterator of ``(time, SourceFrame)``."""
    from avhead.tracking.working import SourceFrame

    if isinstance(path_or_frames, str | Path):
        from avhead.video import decode_frames, probe

        path = Path(path_or_frames)
        try:
            info = probe(path)
        except VideoError as exc:
            raise TrackingError(f"cannot track {path}: {exc}") from exc

        def frames(skip: bool = False, max_frames: int | None = None):
            try:
                for t, frame in decode_frames(path, skip_loop_filter=skip, max_frames=max_frames):
                    yield t, SourceFrame(frame)
            except VideoError as exc:
                raise TrackingError(f"cannot track {path}: {exc}") from exc

        return frames, info.n_frames or None, info.fps, str(path)
    if isinstance(path_or_frames, np.ndarray):
        arr = path_or_frames
        if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8:
            raise TrackingError(
                "expected frames as a uint8 array of shape (n_frames, height, width, 3), "
                f"got dtype {arr.dtype} shape {arr.shape}"
            )
        if arr.shape[0] == 0:
            raise TrackingError("no frames to track (an empty array)")
    elif not isinstance(path_or_frames, Iterable):
        raise TrackingError(
            "expected a video path or a sequence of RGB frames, got "
            f"{type(path_or_frames).__name__}"
        )
    rate = 25.0 if fps is None else float(fps)
    if not np.isfinite(rate) or rate <= 0:
        raise TrackerConfigError(f"fps must be a positive number, got {fps!r}")
    n = len(path_or_frames) if hasattr(path_or_frames, "__len__") else None

    def arrays(skip: bool = False, max_frames: int | None = None):
        for i, f in enumerate(path_or_frames):
            if max_frames is not None and i >= max_frames:
                return
            frame = np.asarray(f)
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
                raise TrackingError(
                    f"frame {i}: expected an RGB frame of shape (height, width, 3) and dtype "
                    f"uint8, got shape {frame.shape} dtype {frame.dtype}"
                )
            yield i / rate, SourceFrame(frame)

    return arrays, n, rate, None


def _measure_face(opener, config: TrackerConfig, candide):
    """``(face size (pixels per unit), landmarks, own pixels?, frame index, frame)`` of a video
    file from its first frames (decoded with the deblocking filter): the first frame whose face
    has both eyes found (else the first with a face), or ``None`` when they show no face."""
    from avhead.tracking.working import face_scale

    fallback = None
    for i, (_t, frame) in enumerate(opener(False, config.init_frames)):
        try:
            found = face_scale(frame, min_face=config.min_face, candide=candide)
        except FaceNotFoundError:
            continue
        if found[1].eyes_detected:
            return (*found, i, frame)
        fallback = fallback or (*found, i, frame)
    return fallback


def track_video(
    path_or_frames,
    *,
    config: TrackerConfig | None = None,
    progress: bool | Callable[[int, int | None], None] = False,
    fps: float | None = None,
    candide: Candide | None = None,
    person: PersonModel | None = None,
    on_frame: Callable[[np.ndarray, TrackState], None] | None = None,
    max_frames: int | None = None,
) -> TrackResult:
    """Track Candide-3 through a video file or a sequence of RGB uint8 frames.

    The face is searched for in the first ``config.init_frames`` frames; frames before it
    is found are marked lost and carry the first tracked values.

    Parameters
    ----------
    path_or_frames : path, ndarray of shape (n_frames, height, width, 3), or iterable of frames
        The video file, or its RGB uint8 frames.
    config : TrackerConfig, optional
        Tracker configuration; default ``TrackerConfig()``.
    progress : bool or callable
        ``True`` shows a progress bar; a callable is called as ``progress(done, total)``.
    fps : float, optional
        Frame rate of in-memory frames (default 25; a file's own rate is used for files).
    candide : Candide, optional
        The face model (default: Candide-3 from the data folder).
    person : PersonModel, optional
        Shape and neutral texture of the person (e.g. ``track_video(first_clip).person``):
        the first frame is then fitted to it instead of being assumed neutral, and the units
        of all clips tracked with it share one zero.
    on_frame : callable, optional
        Called as ``on_frame(frame, state)`` for every frame (e.g. to write an overlay).
    max_frames : int, optional
        Track only the first ``max_frames`` frames of a file.

    Returns
    -------
    TrackResult
        The per-frame pose, units, residuals and lost flags.

    Raises
    ------
    TrackingError
        For an unreadable video, no frames or no face.
    TrackerConfigError
        If ``config`` is not a :class:`TrackerConfig`.
    """
    from avhead.tracking.tracker import _default_candide
    from avhead.tracking.working import WorkingFrame, choose_factor, face_scale

    config = config if config is not None else TrackerConfig()
    if not isinstance(config, TrackerConfig):
        raise TrackerConfigError(f"config must be a TrackerConfig, got {type(config).__name__}")
    opener, total, rate, source = _frames_from(path_or_frames, fps)
    where = source or "the frames"
    tracker = FaceTracker(config, candide=candide)
    face_model = candide if candide is not None else _default_candide()
    # The working resolution: from the face's size (for a file measured before decoding, so
    # that the decoder can skip its deblocking filter when the frames are much reduced).
    factor = None
    skip = False
    known: tuple[int, object] | None = None  # landmarks of a frame at its own resolution
    clean_frame: tuple[int, np.ndarray] | None = None  # a working frame decoded with deblocking
    if config.working_scale is None:
        factor = 1.0
    elif source is not None:
        measured = _measure_face(opener, config, face_model)
        factor = 1.0
        if measured is not None:
            scale, landmarks, own, first_face, clean = measured
            factor = choose_factor(scale, config.working_scale)
            known = (first_face, landmarks if own else None)
            skip = config.skip_loop_filter and factor <= 0.5
            if skip:  # initialise on that frame as decoded in full (the detector is sensitive)
                clean_work = WorkingFrame.of(clean.width, clean.height, factor)
                clean_frame = (first_face, clean.array(clean_work.size))
    working: WorkingFrame | None = None
    fmt = "gray" if config.channels == "gray" else "rgb24"
    bar = None
    if progress is True:
        from avhead._progress import progress as make_bar

        bar = make_bar(total=total, desc=Path(source).name if source else "tracking", unit="fr")
    times: list[float] = []
    states: list[TrackState] = []
    pending: list[np.ndarray | None] = []
    init_error: FaceNotFoundError | None = None
    try:
        for index, (t, frame) in enumerate(opener(skip, max_frames)):
            times.append(t)
            if tracker.state_ is None:
                if factor is None:
                    try:
                        scale, landmarks, own = face_scale(
                            frame, min_face=config.min_face, candide=face_model
                        )
                        factor = choose_factor(scale, config.working_scale)
                        known = (index, landmarks if own else None)
                    except FaceNotFoundError:
                        pass
                working = WorkingFrame.of(frame.width, frame.height, factor or 1.0)
            elif working.original != (frame.width, frame.height):
                working = WorkingFrame.of(frame.width, frame.height, working.factor)
            full = frame.array() if on_frame is not None else None
            if tracker.state_ is None:
                if clean_frame is not None and clean_frame[0] == index:
                    image = clean_frame[1]
                elif working.reduced:
                    image = frame.array(working.size)
                else:
                    image = full if full is not None else frame.array()
                reuse = None
                if known is not None and known[0] == index and not working.reduced:
                    reuse = known[1]
                if known is not None and index < known[0]:  # before the face the file showed
                    pending.append(full)
                    continue
                try:
                    state = tracker.init(
                        image, person=person, frame_index=len(pending), landmarks=reuse
                    )
                except FaceNotFoundError as exc:
                    init_error = exc
                    pending.append(full)
                    if len(pending) >= config.init_frames:
                        raise TrackingError(
                            f"{where}: no face found in the first {len(pending)} frames "
                            f"({init_error})"
                        ) from None
                    continue
                state = working.to_original(state)
                for i, missed in enumerate(pending):
                    states.append(replace(state, lost=True, frame_index=i))
                    if on_frame is not None:
                        on_frame(missed, states[-1])
                pending = []
            elif working.reduced:
                state = working.to_original(tracker.step(frame.array(working.size, fmt)))
            else:
                state = tracker.step(full if full is not None else frame.array())
            states.append(state)
            if on_frame is not None:
                on_frame(full, state)
            if bar is not None:
                bar.update(len(states) - bar.n)
            elif callable(progress):
                progress(len(states), total)
    finally:
        if bar is not None:
            bar.close()
    if not times:
        raise TrackingError(f"{where}: no frames to track")
    if not states:
        raise TrackingError(
            f"{where}: no face found in any of its {len(times)} frames ({init_error})"
        )
    candide_model = tracker.geometry_.candide
    result = TrackResult(
        times=np.asarray(times, dtype=float),
        pose=np.array([s.pose for s in states]),
        units=np.array([s.units for s in states]).reshape(len(states), len(config.units)),
        unit_names=config.units,
        residual=np.array([s.residual for s in states]),
        lost=np.array([s.lost for s in states], dtype=bool),
        shape_params=np.array(tracker.shape_params_),
        shape_names=candide_model.shape_names,
        fps=float(rate),
        source=source,
        config=config,
        person=tracker.person_,
        working_factor=working.factor if working is not None else 1.0,
    )
    _log.info(
        "%s: tracked %d frames, %d lost, median residual %.3f",
        where,
        result.n_frames,
        int(result.lost.sum()),
        float(np.median(result.residual)),
    )
    return result
