"""Building a corpus: track every clip (in parallel), store audio and visual parameters, split.

:func:`build_corpus` turns a list of :class:`~avhead.corpus.sources.ClipSource` into a corpus
folder (:mod:`avhead.corpus.format`):

- every clip is tracked by the face tracker (:func:`avhead.tracking.track_video`, or any
  function with its signature: ``track(path, *, config, progress[, person]) -> TrackResult``)
  in worker processes, one per core by default;
- each clip's audio is read as mono (:func:`avhead.features.load_audio`: sample 0 is the start
  of video frame 0), optionally resampled, and trimmed or padded with silence to exactly
  ``n_frames / fps`` seconds, where ``n_frames`` is the number of decoded video frames;
- lost frames: the tracker's raw values are stored as ``units``/``pose`` with the ``lost`` flags
  and ``residual``; ``visual`` has the lost frames linearly interpolated between the nearest
  tracked frames (held constant at the ends). An utterance whose lost-frame fraction exceeds
  ``max_lost`` is kept on disk but put in the split ``"excluded"``, so that the ``train`` and
  ``test`` splits the tools use never see it;
- one person model for all clips (``person="auto"``, the default): the reference clip (the
  first id, or ``person_clip``) is tracked first and its ``TrackResult.person`` (the speaker's
  Candide-3 shape and neutral texture) is passed to every clip, so that the unit values of all
  utterances share one shape and one zero. It is saved as ``person.npz`` in the corpus (for
  ``avhead track --person``) and re-derived, deterministically, when a build is continued.
  ``person=None`` tracks every clip on its own (e.g. a folder of several speakers); a
  ``PersonModel`` object uses that one;
- the manifest is rewritten atomically after every utterance; a build that is run again on the
  same folder (after a crash or ^C) skips the utterances already there and retries the clips
  that failed;
- a clip that cannot be read or tracked (an :class:`~avhead.errors.AvheadError`) is reported,
  recorded in the manifest's ``failed`` list and skipped;
- the split (:class:`~avhead.corpus.split.SplitSpec`) is computed over the ids of all input
  clips (and utterances already in the corpus), independent of the processing order, and is
  re-applied to the whole corpus at the end of every run, so it may be changed on a re-run.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avhead._workers import usable_cores
from avhead.candide import MOUTH_UNITS
from avhead.corpus.clip import init_worker, interpolate_lost, longest_run, process_clip
from avhead.corpus.format import MANIFEST_NAME, CorpusWriter
from avhead.corpus.sources import ClipSource, check_sources
from avhead.corpus.split import SplitSpec
from avhead.errors import AvheadError, ConfigError, CorpusError
from avhead.validation import check_int, check_number

__all__ = [
    "DEFAULT_MAX_LOST",
    "EXCLUDED",
    "PERSON_FILE",
    "BuildReport",
    "build_corpus",
    "interpolate_lost",
    "longest_run",
    "process_clip",
    "default_jobs",
]

_log = logging.getLogger(__name__)

#: Utterances with a larger fraction of lost frames go to the split ``"excluded"``.
DEFAULT_MAX_LOST = 0.2
EXCLUDED = "excluded"
_FPS_TOLERANCE = 1e-3  # relative


@dataclass(frozen=True)
class BuildReport:
    """What a :func:`build_corpus` run did.

    Parameters
    ----------
    root : Path
        The corpus folder.
    n_utterances : int
        Utterances in the corpus after the run.
    n_new : int
        Utterances written by this run.
    n_skipped : int
        Clips already in the corpus (not tracked again).
    failed : dict of str to str
        Error message of every clip that failed, by id.
    counts : dict of str to int
        Number of utterances in each split.
    elapsed_s : float
        Wall-clock duration of the run, in seconds.
    n_new_frames : int
        Video frames of the new utterances.
    lost_fraction : float
        Fraction of the corpus's frames where tracking was lost (NaN without frames).
    jobs : int
        Worker processes used.
    """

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
    """The number of cores this process may use (:func:`avhead._workers.usable_cores`).

    Returns
    -------
    int
        The number of usable cores (at least 1).
    """
    return usable_cores()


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
    def comparable(key: str, value: Any) -> Any:
        if key == "person" and isinstance(value, dict):  # the reference clip found is a result
            return {k: v for k, v in value.items() if k != "reference"}
        return value

    for key in ("kind", "input", "tracker", "person", "sample_rate"):
        if key in stored and comparable(key, stored.get(key)) != comparable(key, wanted.get(key)):
            raise CorpusError(
                f"{root} was built with {key} = {stored.get(key)!r}, this build asks for "
                f"{wanted.get(key)!r}: continue it with the same settings or use a new folder"
            )


def _final_split(assigned: str, lost_fraction: float, max_lost: float) -> str:
    return EXCLUDED if lost_fraction > max_lost else assigned


def _readable(utt) -> bool:
    """An utterance a continued build may keep: its visual track and its audio can be read."""
    import soundfile as sf

    try:
        utt.load_visual()
        info = sf.info(str(utt.audio_path))
        if info.frames <= 0:
            raise CorpusError(f"{utt.audio_path} holds no samples")
    except (CorpusError, RuntimeError, OSError, ValueError) as exc:
        _log.warning("%s: %s; tracking it again", utt.id, " ".join(str(exc).split()))
        return False
    return True


def _apply_splits(
    writer: CorpusWriter, assigned: dict[str, str], max_lost: float
) -> dict[str, int]:
    assignment = {}
    for utt_id in writer.ids:
        lost = writer.entry(utt_id).get("info", {}).get("lost_fraction", 0.0)
        assignment[utt_id] = _final_split(assigned[utt_id], float(lost), max_lost)
    if assignment:
        writer.set_splits(assignment)
    counts: dict[str, int] = {}
    for name in assignment.values():
        counts[name] = counts.get(name, 0) + 1
    return counts


def _store(
    writer: CorpusWriter, source: ClipSource, out: dict[str, Any], assigned: str, max_lost: float
) -> None:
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
        split=_final_split(assigned, lost_fraction, max_lost),
        words=source.words,
        source=str(source.path),
        pose=out["pose"],
        units=out["units"],
        unit_names=out["unit_names"],
        lost=lost,
        residual=out["residual"],
        info=info,
    )


PERSON_FILE = "person.npz"


def _derive_person(
    sources: Sequence[ClipSource],
    person_clip: str | None,
    tracker: Callable[..., Any],
    tracker_config: Any,
    *,
    attempts: int = 10,
) -> tuple[Any, str]:
    """Track the reference clip alone: ``(its person model, its id)``.

    Without ``person_clip`` the clips are tried in id order until one tracks (at most
    ``attempts``), so the choice is deterministic.
    """
    ordered = sorted(sources, key=lambda s: s.id)
    if person_clip is not None:
        candidates = [s for s in ordered if s.id == person_clip]
        if not candidates:
            raise CorpusError(
                f"the person model's clip {person_clip!r} is not among the {len(ordered)} clips"
            )
    else:
        candidates = ordered[:attempts]
    errors = []
    for source in candidates:
        try:
            result = tracker(source.path, config=tracker_config, progress=False)
        except AvheadError as exc:
            errors.append(f"{source.id}: {' '.join(str(exc).split())}")
            _log.warning("clip %s cannot give the person model: %s", source.id, exc)
            continue
        person = getattr(result, "person", None)
        if person is None:
            raise CorpusError(
                f"the tracker {_tracker_name(tracker)} gives no person model; use person=None"
            )
        return person, source.id
    raise CorpusError(
        f"cannot make the person model: {'; '.join(errors)}; choose another reference clip "
        "(person_clip / --person-clip) or track every clip on its own (person=None)"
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
    person: Any = "auto",
    person_clip: str | None = None,
    scheduler: str | None = None,
    connect_timeout: float = 10.0,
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
    person : "auto", None or a person model
        One person model for every clip (see the module docstring); ``"auto"`` derives it
        from ``person_clip`` (default: the first clip id).
    person_clip : str, optional
        The reference clip of ``person="auto"`` (its first frame should be neutral).
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://HOST:PORT``): the clips are tracked
        on its workers, one task per clip, instead of in local worker processes (``jobs`` is
        then not used). The workers must see the clips at the same paths and import the
        tracker; results are written here as they arrive.
    connect_timeout : float
        Seconds to wait for the scheduler.

    Raises
    ------
    CorpusError
        No clips, duplicate ids, clips of different frame rates, a folder that is not a corpus,
        a corpus built with other settings, or no utterance at all could be built.
    ConfigError
        Bad ``jobs``, ``max_lost`` or ``sample_rate``.

    Returns
    -------
    BuildReport
        What the run did (see :meth:`BuildReport.summary`).
    """
    tic = time.perf_counter()
    check_sources(sources)
    split = split if split is not None else SplitSpec()
    split.check_ids(s.id for s in sources)
    jobs = default_jobs() if jobs is None else jobs
    check_int("jobs", jobs, minimum=1)
    check_number("max_lost", max_lost, minimum=0, maximum=1)
    if sample_rate is not None:
        check_int("sample_rate", sample_rate, minimum=1000)
    root = Path(root)
    created, resuming = _output_folder(root)
    if tracker is None:
        tracker, tracker_config = _default_tracker(visual_names, tracker_config)
    settings = _settings(
        description, tracker, tracker_config, _person_record(person, person_clip, sources)
    )
    settings["sample_rate"] = sample_rate
    previous = _Previous.read(root, settings) if resuming else _Previous()
    todo = [s for s in sources if s.id not in previous.done]
    failed: dict[str, dict[str, str]] = {}
    rates = _probe_rates(todo, failed)
    fps = _common_fps(rates, previous.fps)
    if fps is None:
        raise CorpusError(
            f"none of the {len(todo)} clips could be opened: "
            + "; ".join(f"{k}: {v['error']}" for k, v in sorted(failed.items())[:3])
        )
    runnable = [s for s in todo if s.id in rates]
    # connect first: an unreachable cluster leaves nothing behind
    client = _connect(scheduler, connect_timeout) if scheduler is not None and runnable else None
    person_model = None if isinstance(person, str) else person
    if person == "auto" and runnable:
        # a continued build re-makes the person model of the clip it was first made from
        clip = person_clip or previous.person.get("reference")
        person_model, reference = _derive_person(sources, clip, tracker, tracker_config)
        settings["person"]["reference"] = reference
        _log.info("person model from clip %s (saved as %s)", reference, PERSON_FILE)
    elif "reference" in previous.person:
        settings["person"]["reference"] = previous.person["reference"]
    writer = CorpusWriter(
        root,
        fps=fps,
        visual_names=visual_names,
        source=settings,
        split={**split.describe(), "max_lost": max_lost},
    )
    known = {s.id for s in sources}
    # over every input clip (built or not) and every utterance already in the corpus
    assigned = split.assign_all(known | previous.done)
    stale = sorted(previous.done - known)
    if stale:
        _log.warning(
            "%d utterance(s) of %s are not among the inputs and are kept: %s",
            len(stale),
            root,
            ", ".join(stale[:5]),
        )
    # earlier failures of clips that are inputs again and cannot be read now, and today's
    kept = {k: v for k, v in previous.failed.items() if k in known and k not in rates}
    failures = _Failures(writer, {**kept, **failed})
    failures.save()
    if person_model is not None and hasattr(person_model, "save"):
        person_model.save(root / PERSON_FILE)
    n_workers = min(jobs, max(1, len(runnable)))
    if scheduler is not None:
        _log.info("tracking on the Dask cluster at %s", scheduler)
    _log.info(
        "%s: %d clips to track (%d already done, %d unreadable) with %d job(s)",
        root,
        len(runnable),
        len(previous.done),
        len(failed),
        n_workers,
    )
    kwargs = {
        "tracker": tracker,
        "tracker_config": tracker_config,
        "fps": fps,
        "sample_rate": sample_rate,
        "visual_names": tuple(visual_names),
        "person": person_model,
    }
    tracked = _track(
        runnable, kwargs, writer, failures, assigned, max_lost, client, n_workers, root
    )
    if not writer.ids:
        _remove_empty(root, created=created, resuming=resuming)
        raise CorpusError(
            f"no utterance could be built into {root}: every clip failed ("
            + "; ".join(f"{k}: {v['error']}" for k, v in sorted(failures.record.items())[:3])
            + ")"
        )
    counts = _apply_splits(writer, assigned, max_lost)
    _warn_empty_test(split, counts, assigned, known, failures.record, root)
    writer.update_meta(split={**split.describe(), "max_lost": max_lost, "counts": counts})
    n_lost = n_total = 0
    for utt_id in writer.ids:
        entry = writer.entry(utt_id)
        n_total += entry["n_frames"]
        n_lost += entry.get("info", {}).get("n_lost", 0)
    return BuildReport(
        root=root,
        n_utterances=len(writer.ids),
        n_new=tracked.n_new,
        n_skipped=len(previous.done),
        failed={k: v["error"] for k, v in failures.record.items()},
        counts=counts,
        elapsed_s=time.perf_counter() - tic,
        n_new_frames=tracked.n_new_frames,
        lost_fraction=n_lost / n_total if n_total else math.nan,
        jobs=tracked.n_workers,
    )


def _output_folder(root: Path) -> tuple[bool, bool]:
    """(created, resuming) for the corpus folder ``root``; refuses a folder of other things."""
    if root.exists() and not root.is_dir():
        raise CorpusError(f"output {root} exists and is not a folder")
    created = not root.exists()
    resuming = (root / MANIFEST_NAME).is_file()
    if root.is_dir() and not resuming and any(root.iterdir()):
        raise CorpusError(
            f"output folder {root} is not empty and holds no corpus ({MANIFEST_NAME}): "
            "choose a new or empty folder"
        )
    return created, resuming


def _person_record(person, person_clip, sources) -> dict[str, Any] | None:
    """The manifest's record of the person model (checked against the arguments)."""
    if isinstance(person, str) and person != "auto":
        raise ConfigError(f"person must be 'auto', None or a person model, got {person!r}")
    if person_clip is not None and person != "auto":
        raise ConfigError("person_clip names the reference clip of person='auto' only")
    if person_clip is not None and person_clip not in {s.id for s in sources}:
        raise CorpusError(f"person clip {person_clip!r} is not among the {len(sources)} clips")
    if person is None:
        return None
    if isinstance(person, str):
        return {"mode": "auto", "clip": person_clip}
    return {"mode": "given", "source": str(getattr(person, "source", ""))}


def _settings(description, tracker, tracker_config, person_record) -> dict[str, Any]:
    """The build settings a continued build must share (the manifest's ``source``)."""
    settings = {
        **(description or {}),
        "tracker": {"function": _tracker_name(tracker), "config": _config_record(tracker_config)},
        "person": person_record,
    }
    try:
        return json.loads(json.dumps(settings, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"the corpus description must hold JSON values only ({exc})") from exc


@dataclass
class _Previous:
    """What an interrupted or finished build left: its fps, person, utterances and failures."""

    fps: float | None = None
    person: dict[str, Any] = field(default_factory=dict)
    done: set[str] = field(default_factory=set)
    failed: dict[str, dict[str, str]] = field(default_factory=dict)

    @classmethod
    def read(cls, root: Path, settings: dict[str, Any]) -> _Previous:
        from avhead.corpus.format import Corpus

        corpus = Corpus.open(root)
        _check_resumable(root, corpus.meta.get("source", {}), settings)
        return cls(
            fps=corpus.fps,
            person=corpus.meta.get("source", {}).get("person") or {},
            done={u.id for u in corpus.utterances if _readable(u)},
            failed={
                f["id"]: {"source": f.get("source", ""), "error": f.get("error", "")}
                for f in corpus.meta.get("failed", [])
                if isinstance(f, dict) and "id" in f
            },
        )


@dataclass
class _Failures:
    """The clips that failed, kept in the manifest as the build goes."""

    writer: CorpusWriter
    record: dict[str, dict[str, str]]

    def save(self) -> None:
        self.writer.update_meta(failed=[{"id": k, **self.record[k]} for k in sorted(self.record)])


@dataclass(frozen=True)
class _Tracked:
    n_new: int
    n_new_frames: int
    n_workers: int


def _track(runnable, kwargs, writer, failures, assigned, max_lost, client, n_workers, root):
    """Track ``runnable`` (in this process, a local pool or on a cluster), storing each clip
    as its result arrives; returns what was done."""
    from avhead._progress import progress

    by_id = {s.id: s for s in runnable}
    counts = {"n_new": 0, "n_new_frames": 0}
    bar = progress(total=len(runnable), desc="tracking", unit="clip")

    def handle(out: dict[str, Any]) -> None:
        source = by_id[out["id"]]
        changed = True
        if out["ok"]:
            _store(writer, source, out, assigned[source.id], max_lost)
            changed = failures.record.pop(source.id, None) is not None
            counts["n_new"] += 1
            counts["n_new_frames"] += out["n_frames"]
            _log.debug(
                "%s: %d frames, %d lost, %.2f s",
                source.id,
                out["n_frames"],
                int(out["lost"].sum()),
                out["seconds"],
            )
        else:
            failures.record[source.id] = {"source": str(source.path), "error": out["error"]}
            _log.warning("skipping %s: %s", source.path, out["error"])
        if changed or writer.flush_interval_s <= 0:
            failures.save()
        bar.update(1)
        bar.set_postfix(failed=len(failures.record), refresh=False)

    try:
        if client is not None:
            # tens of thousands of clips: the manifest is rewritten at most every 10 s
            writer.flush_interval_s = 10.0
            n_workers = _run_cluster(runnable, kwargs, client, handle, str(root.resolve()))
        elif n_workers == 1:
            for source in runnable:
                handle(process_clip(source, **kwargs))
        else:
            _run_pool(runnable, kwargs, n_workers, handle)
    finally:
        bar.close()
        if writer.pending:  # what arrived since the last manifest rewrite (also after ^C)
            writer.flush()
    return _Tracked(counts["n_new"], counts["n_new_frames"], n_workers)


def _remove_empty(root: Path, *, created: bool, resuming: bool) -> None:
    """Leave no empty corpus behind a build in which every clip failed."""
    if resuming:
        return
    (root / MANIFEST_NAME).unlink(missing_ok=True)
    (root / PERSON_FILE).unlink(missing_ok=True)
    if created and not any(root.iterdir()):
        root.rmdir()


def _warn_empty_test(split, counts, assigned, known, failed, root) -> None:
    wants_test = split.test_ids is not None or split.test_fraction > 0
    if wants_test and not counts.get("test") and any(assigned.get(k) == "test" for k in known):
        lost_test = sorted(k for k in failed if assigned.get(k) == "test")
        _log.warning(
            "the test split of %s is empty: its clip(s) %s failed; train on it only with care "
            "(no held-out utterance to evaluate on)",
            root,
            ", ".join(lost_test[:5]) or "(none built)",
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
    pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=context, initializer=init_worker)
    try:
        futures = [pool.submit(process_clip, source, **kwargs) for source in runnable]
        for future in as_completed(futures):
            handle(future.result())
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _cluster_clip(source: ClipSource, **kwargs: Any) -> dict[str, Any]:
    """One clip on a Dask worker: one thread for OpenCV and the BLAS, as in the local pool."""
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover - a dependency
        pass
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return process_clip(source, **kwargs)


def _connect(scheduler: str, timeout: float):
    from distributed import Client

    try:
        return Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise CorpusError(
            f"cannot connect to the Dask scheduler at {scheduler} within {timeout:g} s: {exc}"
        ) from exc


def _run_cluster(
    runnable: Sequence[ClipSource],
    kwargs: dict[str, Any],
    client,
    handle: Callable[[dict[str, Any]], None],
    root: str,
) -> int:
    """Track every clip as one task on the Dask cluster of ``client`` (closed at the end);
    returns the number of worker threads."""
    import hashlib

    from distributed import as_completed

    try:
        workers = client.scheduler_info().get("workers", {})
        n_threads = sum(w.get("nthreads", 1) for w in workers.values()) or 1
        token = hashlib.sha256(root.encode()).hexdigest()[:8]
        futures = {
            client.submit(
                _cluster_clip, source, key=f"avhead-corpus-{token}-{source.id}", pure=False,
                **kwargs,
            ): source
            for source in runnable
        }  # fmt: skip
        try:
            for future in as_completed(list(futures)):
                source = futures[future]
                error = future.exception()
                if error is not None:
                    handle(
                        {
                            "id": source.id,
                            "ok": False,
                            "error": f"failed on the cluster: {type(error).__name__}: {error}",
                        }
                    )
                else:
                    handle(future.result())
                future.release()
        except BaseException:
            client.cancel(list(futures))
            raise
    finally:
        client.close()
    return n_threads
