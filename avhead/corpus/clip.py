"""One clip → the arrays of one utterance: tracking, audio trimmed to the video, lost frames.

:func:`process_clip` runs in the builder's worker processes (:mod:`avhead.corpus.build`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from avhead.corpus.sources import ClipSource
from avhead.errors import AvheadError, ConfigError, CorpusError

__all__ = ["interpolate_lost", "longest_run", "process_clip", "init_worker"]


def interpolate_lost(values: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """Replace lost frames by linear interpolation between the nearest tracked frames.

    Parameters
    ----------
    values : ndarray, shape (n_frames, n_params)
    lost : ndarray of bool, shape (n_frames,)

    Returns
    -------
    ndarray, shape (n_frames, n_params)
        A copy; leading/trailing lost frames take the first/last tracked value. With every
        frame lost the values are returned unchanged.
    """
    values = np.asarray(values, dtype=np.float64)
    lost = np.asarray(lost, dtype=bool)
    if values.ndim != 2 or lost.shape != (values.shape[0],):
        raise ConfigError(
            f"expected values (n_frames, n_params) and lost (n_frames,), got {values.shape} "
            f"and {lost.shape}"
        )
    out = values.copy()
    good = ~lost
    if good.all() or not good.any():
        return out
    t = np.arange(values.shape[0])
    for j in range(values.shape[1]):
        out[lost, j] = np.interp(t[lost], t[good], values[good, j])
    return out


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of ``True`` in a boolean vector.

    Parameters
    ----------
    flags : array_like of bool, shape (n,)
        The vector.

    Returns
    -------
    int
        The length of the longest run (0 if none is ``True``).
    """
    flags = np.asarray(flags, dtype=bool)
    if not flags.any():
        return 0
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return int((edges[1::2] - edges[::2]).max())


# -- worker side ---------------------------------------------------------------------------


def init_worker() -> None:
    """Worker processes: ignore ^C (the parent handles it), one thread each (one per core)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover - a dependency
        pass


def _check_track(result: Any, path: Path, visual_names: Sequence[str]) -> dict[str, np.ndarray]:
    try:
        units = np.asarray(result.units, dtype=np.float64)
        pose = np.asarray(result.pose, dtype=np.float64)
        lost = np.asarray(result.lost, dtype=bool)
        residual = np.asarray(result.residual, dtype=np.float64)
        unit_names = tuple(str(n) for n in result.unit_names)
        times = np.asarray(result.times, dtype=np.float64)
    except AttributeError as exc:
        raise CorpusError(f"{path}: the tracker returned no TrackResult ({exc})") from exc
    n = times.shape[0]
    if n < 1 or units.shape != (n, len(unit_names)) or lost.shape != (n,) or pose.shape[0] != n:
        raise CorpusError(
            f"{path}: inconsistent tracker output: {n} times, units {units.shape} for "
            f"{len(unit_names)} names, lost {lost.shape}, pose {pose.shape}"
        )
    missing = [name for name in visual_names if name not in unit_names]
    if missing:
        raise CorpusError(
            f"{path}: the tracker did not track the visual parameters {missing} "
            f"(tracked: {', '.join(unit_names)})"
        )
    shape = {}
    names = getattr(result, "shape_names", ())
    params = getattr(result, "shape_params", None)
    if params is not None and len(names) == len(params):
        shape = {str(k): float(v) for k, v in zip(names, np.asarray(params), strict=True)}
    return {
        "units": units,
        "pose": pose,
        "lost": lost,
        "residual": residual,
        "unit_names": unit_names,
        "n_frames": n,
        "shape": shape,
    }


def process_clip(
    source: ClipSource,
    *,
    tracker: Callable[..., Any],
    tracker_config: Any,
    fps: float,
    sample_rate: int | None,
    visual_names: Sequence[str],
    person: Any = None,
) -> dict[str, Any]:
    """Track one clip and read its audio; an :class:`AvheadError` is returned, not raised.

    Parameters
    ----------
    source : ClipSource
        The clip.
    tracker : callable
        ``tracker(path, *, config, progress, [person]) -> TrackResult``.
    tracker_config : object
        Passed to the tracker as ``config``.
    fps : float
        Frame rate of the corpus, in frames per second (the audio is cut or zero-padded to
        the tracked frames' duration).
    sample_rate : int or None
        Resample the audio to this rate, in Hz; None keeps the clip's rate.
    visual_names : sequence of str
        The tracked units stored as ``visual`` (lost frames interpolated).
    person : object, optional
        Person model passed to the tracker; default none.

    Returns
    -------
    dict
        ``{"id", "ok": True, ...arrays...}`` (audio, sample rate, visual, the tracker's
        output) or ``{"id", "ok": False, "error": message}``.
    """
    from avhead.features import load_audio

    tic = time.perf_counter()
    try:
        extra = {} if person is None else {"person": person}
        track = _check_track(
            tracker(source.path, config=tracker_config, progress=False, **extra),
            source.path,
            visual_names,
        )
        y, sr = load_audio(source.path, sample_rate=sample_rate)
    except AvheadError as exc:
        return {"id": source.id, "ok": False, "error": " ".join(str(exc).split())}
    n_frames = track["n_frames"]
    n_samples = round(n_frames * sr / fps)
    adjust = n_samples - y.shape[0]
    y = np.concatenate([y, np.zeros(adjust, dtype=y.dtype)]) if adjust > 0 else y[:n_samples]
    idx = [track["unit_names"].index(name) for name in visual_names]
    raw = track["units"][:, idx]
    return {
        "id": source.id,
        "ok": True,
        "audio": y.astype(np.float32, copy=False),
        "sample_rate": int(sr),
        "visual": interpolate_lost(raw, track["lost"]),
        "audio_adjust_s": adjust / sr,
        "seconds": time.perf_counter() - tic,
        **track,
    }
