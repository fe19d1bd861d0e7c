"""Tracking a whole video: :func:`track_video` and its :class:`TrackResult`."""

from __future__ import annotations

import csv
import io
import logging
from collections.abc import Callable, Iterable, Iterator, Sequence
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
    """``(iterator of (time, frame), n_frames or None, fps, source)``."""
    if isinstance(path_or_frames, str | Path):
        from avhead.video import iter_frames, probe

        path = Path(path_or_frames)
        try:
            info = probe(path)
        except VideoError as exc:
            raise TrackingError(f"cannot track {path}: {exc}") from exc

        def frames() -> Iterator[tuple[float, np.ndarray]]:
            try:
                yield from iter_frames(path)
            except VideoError as exc:
                raise TrackingError(f"cannot track {path}: {exc}") from exc

        return frames(), info.n_frames or None, info.fps, str(path)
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
    return ((i / rate, f) for i, f in enumerate(path_or_frames)), n, rate, None


def track_video(
    path_or_frames,
    *,
    config: TrackerConfig | None = None,
    progress: bool | Callable[[int, int | None], None] = False,
    fps: float | None = None,
    candide: Candide | None = None,
    person: PersonModel | None = None,
    on_frame: Callable[[np.ndarray, TrackState], None] | None = None,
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
    config = config if config is not None else TrackerConfig()
    if not isinstance(config, TrackerConfig):
        raise TrackerConfigError(f"config must be a TrackerConfig, got {type(config).__name__}")
    frames, total, rate, source = _frames_from(path_or_frames, fps)
    where = source or "the frames"
    tracker = FaceTracker(config, candide=candide)
    bar = None
    if progress is True:
        from avhead._progress import progress as make_bar

        bar = make_bar(total=total, desc=Path(source).name if source else "tracking", unit="fr")
    times: list[float] = []
    states: list[TrackState] = []
    pending: list[np.ndarray] = []
    init_error: FaceNotFoundError | None = None
    try:
        for t, frame in frames:
            times.append(t)
            if tracker.state_ is None:
                try:
                    state = tracker.init(frame, person=person, frame_index=len(pending))
                except FaceNotFoundError as exc:
                    init_error = exc
                    pending.append(frame)
                    if len(pending) >= config.init_frames:
                        raise TrackingError(
                            f"{where}: no face found in the first {len(pending)} frames "
                            f"({init_error})"
                        ) from None
                    continue
                for i, missed in enumerate(pending):
                    states.append(replace(state, lost=True, frame_index=i))
                    if on_frame is not None:
                        on_frame(missed, states[-1])
                pending = []
            else:
                state = tracker.step(frame)
            states.append(state)
            if on_frame is not None:
                on_frame(frame, state)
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
    )
    _log.info(
        "%s: tracked %d frames, %d lost, median residual %.3f",
        where,
        result.n_frames,
        int(result.lost.sum()),
        float(np.median(result.residual)),
    )
    return result
