"""Building a corpus: track every clip (in parallel), store audio and visual parameters, split.

:func:`build_corpus` turns a list of :class:`~avhead.corpus.sources.ClipSource` into a corpus
folder (:mod:`avhead.corpus.format`):

- every clip is tracked by the face tracker (:func:`avhead.tracking.track_video`, or any
  function with its signature: ``track(path, *, config, progress) -> TrackResult``) in worker
  processes, one per core by default;
- its audio is read as mono (:func:`avhead.features.load_audio`: sample 0 is the start of video
  frame 0), optionally resampled, and trimmed or padded with silence to exactly
  ``n_frames / fps`` seconds, where ``n_frames`` is the number of decoded video frames;
- lost frames: the tracker's raw values are stored as ``units``/``pose`` with the ``lost`` flags
  and ``residual``; ``visual`` has the lost frames linearly interpolated between the nearest
  tracked frames (held constant at the ends). An utterance whose lost-frame fraction exceeds
  ``max_lost`` is kept on disk but put in the split ``"excluded"``, so that the ``train`` and
  ``test`` splits the tools use never see it;
- the manifest is rewritten atomically after every utterance; a build that is run again on the
  same folder (after a crash or ^C) skips the utterances already there and retries the clips
  that failed;
- a clip that cannot be read or tracked (an :class:`~avhead.errors.AvheadError`) is reported,
  recorded in the manifest's ``failed`` list and skipped;
- the split (:class:`~avhead.corpus.split.SplitSpec`) depends only on each utterance's id, and is
  re-applied to the whole corpus at the end of every run, so it may be changed on a re-run.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avhead.candide import MOUTH_UNITS
from avhead.corpus.format import MANIFEST_NAME, CorpusWriter
from avhead.corpus.sources import ClipSource, check_sources
from avhead.corpus.split import SplitSpec
from avhead.errors import AvheadError, ConfigError, CorpusError

__all__ = [
    "DEFAULT_MAX_LOST",
    "EXCLUDED",
    "BuildReport",
    "build_corpus",
    "interpolate_lost",
    "longest_run",
    "default_jobs",
]

_log = logging.getLogger(__name__)

#: Utterances with a larger fraction of lost frames go to the split ``"excluded"``.
DEFAULT_MAX_LOST = 0.2
EXCLUDED = "excluded"
_FPS_TOLERANCE = 1e-3  # relative


@dataclass(frozen=True)
class BuildReport:
    """What a :func:`build_corpus` run did."""

    root: Path
    n_utterances: int
    n_new: int
    n_skipped: int
    failed: dict[str, str]
    counts: dict[str, int]
    elapsed_s: float
    n_new_frames: int
    lost_fraction: float
    jobs: int
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> str:
        splits = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        text = (
            f"{self.root}: {self.n_utterances} utterances ({splits}); {self.n_new} new in "
            f"{self.elapsed_s:.1f} s with {self.jobs} job(s), {self.n_skipped} already there; "
            f"lost frames {100 * self.lost_fraction:.2f} %"
        )
        if self.failed:
            ids = ", ".join(sorted(self.failed)[:5])
            more = " ..." if len(self.failed) > 5 else ""
            text += (
                f"; {len(self.failed)} clip(s) failed ({ids}{more}: see 'failed' in "
                f"{MANIFEST_NAME})"
            )
        return text


def default_jobs() -> int:
    """The number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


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
    """Length of the longest run of ``True`` in a boolean vector."""
    flags = np.asarray(flags, dtype=bool)
    if not flags.any():
        return 0
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return int((edges[1::2] - edges[::2]).max())


# -- worker side ---------------------------------------------------------------------------


def _init_worker() -> None:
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
) -> dict[str, Any]:
    """Track one clip and read its audio; an :class:`AvheadError` is returned, not raised.

    Returns ``{"id", "ok": True, ...arrays...}`` or ``{"id", "ok": False, "error": message}``.
    """
    from avhead.features import load_audio

    tic = time.perf_counter()
    try:
        track = _check_track(
            tracker(source.path, config=tracker_config, progress=False),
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


# -- parent side ---------------------------------------------------------------------------


def _tracker_name(tracker: Callable[..., Any]) -> str:
    return (
        f"{getattr(tracker, '__module__', '?')}.{getattr(tracker, '__qualname__', repr(tracker))}"
    )


def _config_record(config: Any) -> Any:
    if config is None:
        return None
    if hasattr(config, "to_dict"):
        return config.to_dict()
    return repr(config)


def _default_tracker(visual_names: Sequence[str], config: Any):
    from avhead.tracking import TrackerConfig, track_video

    if config is None:
        config = TrackerConfig(units=tuple(visual_names))
    missing = [n for n in visual_names if n not in config.units]
    if missing:
        raise ConfigError(
            f"the tracker configuration tracks {list(config.units)}, but the corpus needs the "
            f"visual parameters {list(visual_names)} (missing {missing})"
        )
    return track_video, config


def _probe_rates(
    sources: Sequence[ClipSource], failed: dict[str, dict[str, str]]
) -> dict[str, float]:
    from avhead.video import probe

    rates = {}
    for source in sources:
        try:
            rates[source.id] = probe(source.path).fps
        except AvheadError as exc:
            failed[source.id] = {"source": str(source.path), "error": " ".join(str(exc).split())}
    return rates


def _common_fps(rates: dict[str, float], existing: float | None) -> float | None:
    groups: dict[float, list[str]] = {}
    for clip_id, rate in sorted(rates.items()):
        key = next((r for r in groups if abs(r - rate) <= _FPS_TOLERANCE * r), rate)
        groups.setdefault(key, []).append(clip_id)
    if existing is not None:
        key = next((r for r in groups if abs(r - existing) <= _FPS_TOLERANCE * r), None)
        others = {r: ids for r, ids in groups.items() if r != key}
        if others:
            detail = "; ".join(f"{r:g} fps: {', '.join(ids[:3])}" for r, ids in others.items())
            raise CorpusError(
                f"the corpus has {existing:g} fps but some clips have another frame rate "
                f"({detail}); a corpus holds one frame rate"
            )
        return existing
    if len(groups) > 1:
        detail = "; ".join(
            f"{r:g} fps ({len(ids)} clips: {', '.join(ids[:3])}{' ...' if len(ids) > 3 else ''})"
            for r, ids in groups.items()
        )
        raise CorpusError(
            f"the clips have different frame rates: {detail}; a corpus holds one frame rate: "
            "convert the clips or build one corpus per rate"
        )
    return next(iter(groups), None)


def _check_resumable(root: Path, stored: dict[str, Any], wanted: dict[str, Any]) -> None:
    for key in ("kind", "input", "tracker", "sample_rate"):
        if key in stored and stored.get(key) != wanted.get(key):
            raise CorpusError(
                f"{root} was built with {key} = {stored.get(key)!r}, this build asks for "
                f"{wanted.get(key)!r}: continue it with the same settings or use a new folder"
            )


def _final_split(split: SplitSpec, utt_id: str, lost_fraction: float, max_lost: float) -> str:
    return EXCLUDED if lost_fraction > max_lost else split.assign(utt_id)


def _apply_splits(writer: CorpusWriter, split: SplitSpec, max_lost: float) -> dict[str, int]:
    assignment = {}
    for utt_id in writer.ids:
        lost = writer.entry(utt_id).get("info", {}).get("lost_fraction", 0.0)
        assignment[utt_id] = _final_split(split, utt_id, float(lost), max_lost)
    if assignment:
        writer.set_splits(assignment)
    counts: dict[str, int] = {}
    for name in assignment.values():
        counts[name] = counts.get(name, 0) + 1
    return counts


def _store(writer: CorpusWriter, source: ClipSource, out: dict[str, Any], split, max_lost) -> None:
    lost = out["lost"]
    lost_fraction = float(lost.mean())
    info: dict[str, Any] = {
        "lost_fraction": lost_fraction,
        "n_lost": int(lost.sum()),
        "longest_lost_run": longest_run(lost),
        "median_residual": float(np.median(out["residual"])),
        "audio_adjust_s": float(out["audio_adjust_s"]),
    }
    if source.text is not None:
        info["text"] = source.text
    if source.transcript is not None:
        info["transcript"] = str(source.transcript)
    if out["shape"]:
        info["shape_params"] = out["shape"]
    writer.add(
        source.id,
        audio=out["audio"],
        sample_rate=out["sample_rate"],
        visual=out["visual"],
        split=_final_split(split, source.id, lost_fraction, max_lost),
        words=source.words,
        source=str(source.path),
        pose=out["pose"],
        units=out["units"],
        unit_names=out["unit_names"],
        lost=lost,
        residual=out["residual"],
        info=info,
    )


def build_corpus(
    sources: Sequence[ClipSource],
    root: str | Path,
    *,
    tracker: Callable[..., Any] | None = None,
    tracker_config: Any = None,
    jobs: int | None = None,
    split: SplitSpec | None = None,
    max_lost: float = DEFAULT_MAX_LOST,
    sample_rate: int | None = None,
    visual_names: Sequence[str] = MOUTH_UNITS,
    description: dict[str, Any] | None = None,
) -> BuildReport:
    """Track ``sources`` and write (or continue) the corpus in ``root``.

    Parameters
    ----------
    sources : sequence of ClipSource
    root : path
        The corpus folder: new, empty, or a corpus to continue.
    tracker : callable, optional
        ``tracker(path, *, config, progress) -> TrackResult``; default
        :func:`avhead.tracking.track_video`. It must be picklable (a module-level function)
        when ``jobs > 1``.
    tracker_config : optional
        Passed to the tracker (default: ``TrackerConfig(units=visual_names)`` for the real one).
    jobs : int, optional
        Worker processes (default: the number of cores); 1 runs in this process.
    split : SplitSpec, optional
        Default ``SplitSpec()`` (hash of the id with seed 0, about 20 % test).
    max_lost : float
        Utterances with a larger lost-frame fraction go to the split ``"excluded"``.
    sample_rate : int, optional
        Resample the audio to this rate (default: keep each clip's own rate).
    visual_names : sequence of str
        The tracked units stored as ``visual``.
    description : dict, optional
        Provenance for the manifest's ``source`` field (``kind``, ``input``, ...).

    Raises
    ------
    CorpusError
        No clips, duplicate ids, clips of different frame rates, a folder that is not a corpus,
        a corpus built with other settings, or no utterance at all could be built.
    ConfigError
        Bad ``jobs``, ``max_lost`` or ``sample_rate``.
    """
    from avhead._progress import progress

    tic = time.perf_counter()
    check_sources(sources)
    split = split if split is not None else SplitSpec()
    split.check_ids(s.id for s in sources)
    jobs = default_jobs() if jobs is None else jobs
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs must be a positive integer, got {jobs!r}")
    if not (isinstance(max_lost, int | float) and 0.0 <= max_lost <= 1.0):
        raise ConfigError(f"max_lost must be a fraction in [0, 1], got {max_lost!r}")
    if sample_rate is not None and (
        isinstance(sample_rate, bool) or not isinstance(sample_rate, int) or sample_rate < 1000
    ):
        raise ConfigError(f"sample_rate must be an integer >= 1000 Hz, got {sample_rate!r}")
    root = Path(root)
    if root.exists() and not root.is_dir():
        raise CorpusError(f"output {root} exists and is not a folder")
    created = not root.exists()
    resuming = (root / MANIFEST_NAME).is_file()
    if root.is_dir() and not resuming and any(root.iterdir()):
        raise CorpusError(
            f"output folder {root} is not empty and holds no corpus ({MANIFEST_NAME}): "
            "choose a new or empty folder"
        )
    if tracker is None:
        tracker, tracker_config = _default_tracker(visual_names, tracker_config)
    settings = {
        **(description or {}),
        "tracker": {"function": _tracker_name(tracker), "config": _config_record(tracker_config)},
        "sample_rate": sample_rate,
    }
    try:
        settings = json.loads(json.dumps(settings, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"the corpus description must hold JSON values only ({exc})") from exc

    existing_fps = None
    done: set[str] = set()
    previous_failed: dict[str, dict[str, str]] = {}
    if resuming:
        from avhead.corpus.format import Corpus

        corpus = Corpus.open(root)
        _check_resumable(root, corpus.meta.get("source", {}), settings)
        existing_fps = corpus.fps
        done = {u.id for u in corpus.utterances}
        previous_failed = {
            f["id"]: {"source": f.get("source", ""), "error": f.get("error", "")}
            for f in corpus.meta.get("failed", [])
            if isinstance(f, dict) and "id" in f
        }
    todo = [s for s in sources if s.id not in done]
    failed: dict[str, dict[str, str]] = {}
    rates = _probe_rates(todo, failed)
    fps = _common_fps(rates, existing_fps)
    if fps is None:
        raise CorpusError(
            f"none of the {len(todo)} clips could be opened: "
            + "; ".join(f"{k}: {v['error']}" for k, v in sorted(failed.items())[:3])
        )
    writer = CorpusWriter(
        root,
        fps=fps,
        visual_names=visual_names,
        source=settings,
        split={**split.describe(), "max_lost": max_lost},
    )
    known = {s.id for s in sources}
    stale = sorted(done - known)
    if stale:
        _log.warning(
            "%d utterance(s) of %s are not among the inputs and are kept: %s",
            len(stale),
            root,
            ", ".join(stale[:5]),
        )
    failed_record = {k: v for k, v in previous_failed.items() if k in known and k not in rates}
    failed_record.update(failed)

    def record_failures() -> None:
        writer.update_meta(failed=[{"id": k, **failed_record[k]} for k in sorted(failed_record)])

    record_failures()
    runnable = [s for s in todo if s.id in rates]
    n_workers = min(jobs, max(1, len(runnable)))
    _log.info(
        "%s: %d clips to track (%d already done, %d unreadable) with %d job(s)",
        root,
        len(runnable),
        len(done),
        len(failed),
        n_workers,
    )
    kwargs = {
        "tracker": tracker,
        "tracker_config": tracker_config,
        "fps": fps,
        "sample_rate": sample_rate,
        "visual_names": tuple(visual_names),
    }
    by_id = {s.id: s for s in runnable}
    n_new = n_new_frames = 0
    bar = progress(total=len(runnable), desc="tracking", unit="clip")

    def handle(out: dict[str, Any]) -> None:
        nonlocal n_new, n_new_frames
        source = by_id[out["id"]]
        if out["ok"]:
            _store(writer, source, out, split, max_lost)
            failed_record.pop(source.id, None)
            n_new += 1
            n_new_frames += out["n_frames"]
            _log.debug(
                "%s: %d frames, %d lost, %.2f s",
                source.id,
                out["n_frames"],
                int(out["lost"].sum()),
                out["seconds"],
            )
        else:
            failed_record[source.id] = {"source": str(source.path), "error": out["error"]}
            _log.warning("skipping %s: %s", source.path, out["error"])
        record_failures()
        bar.update(1)
        bar.set_postfix(failed=len(failed_record), refresh=False)

    try:
        if n_workers == 1:
            for source in runnable:
                handle(process_clip(source, **kwargs))
        else:
            _run_pool(runnable, kwargs, n_workers, handle)
    finally:
        bar.close()
    if not writer.ids:
        if not resuming:  # leave no empty corpus behind
            (root / MANIFEST_NAME).unlink(missing_ok=True)
            if created and not any(root.iterdir()):
                root.rmdir()
        raise CorpusError(
            f"no utterance could be built into {root}: every clip failed ("
            + "; ".join(f"{k}: {v['error']}" for k, v in sorted(failed_record.items())[:3])
            + ")"
        )
    counts = _apply_splits(writer, split, max_lost)
    writer.update_meta(split={**split.describe(), "max_lost": max_lost, "counts": counts})
    n_lost = n_total = 0
    for utt_id in writer.ids:
        entry = writer.entry(utt_id)
        n_total += entry["n_frames"]
        n_lost += entry.get("info", {}).get("n_lost", 0)
    return BuildReport(
        root=root,
        n_utterances=len(writer.ids),
        n_new=n_new,
        n_skipped=len(done),
        failed={k: v["error"] for k, v in failed_record.items()},
        counts=counts,
        elapsed_s=time.perf_counter() - tic,
        n_new_frames=n_new_frames,
        lost_fraction=n_lost / n_total if n_total else math.nan,
        jobs=n_workers,
    )


def _run_pool(
    runnable: Sequence[ClipSource],
    kwargs: dict[str, Any],
    n_workers: int,
    handle: Callable[[dict[str, Any]], None],
) -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # "spawn": clean workers whatever threads the parent runs (tqdm, logging), on every OS.
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=context, initializer=_init_worker)
    try:
        futures = [pool.submit(process_clip, source, **kwargs) for source in runnable]
        for future in as_completed(futures):
            handle(future.result())
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
