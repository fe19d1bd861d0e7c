"""The stimulus generator: one blinded mp4 per token x condition x SNR, and the manifest.

:func:`~perceptual.stimulus_plan.plan_build` turns a protocol into a :class:`BuildPlan`
(tokens, clip ids, noise seeds, measured levels, the one gain that keeps every clip below the
peak limit) without rendering anything; :func:`build_stimuli` renders the clips that are not
there yet (in parallel, one task per token: the token is decoded once and each condition's
frames are made once, then encoded with each SNR's audio), writes the reference noise and the
manifest. See ``docs/stimuli.md``.

Each condition is one function from a :class:`TokenContext` to the frames of the whole clip
(:data:`perceptual.conditions.CONDITION_FRAMES`): the noise lead, the token, the noise lag. All
four conditions of a (token, SNR) share the same audio samples, so they differ only in what is
seen.

Re-running a build skips finished clips (clips are written atomically, so a file that exists is
complete); a build killed midway and restarted produces the same bytes, because everything is
seeded and the encoder is bit-exact (:class:`avhead.video.VideoWriter`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from perceptual.conditions import CONDITION_FRAMES, TokenContext
from perceptual.errors import StimulusError
from perceptual.protocol import Protocol, load_protocol
from perceptual.stimulus_plan import BuildPlan, ClipPlan, TokenPlan, _mix, plan_build
from perceptual.stimulus_set import (
    CLIPS_DIR,
    CSV_COLUMNS,
    MANIFEST_CSV,
    MANIFEST_JSON,
    REFERENCE_NOISE,
    StimulusSet,
    StimulusSetWriter,
    load_stimulus_set,
    sha256_file,
)

__all__ = [
    "ClipPlan",
    "TokenPlan",
    "BuildPlan",
    "BuildResult",
    "TokenContext",
    "CONDITION_FRAMES",
    "plan_build",
    "build_stimuli",
    "load_stimulus_set",
    "StimulusSet",
]

_log = logging.getLogger(__name__)
REFERENCE_NOISE_S = 10.0


# --------------------------------------------------------------------------------------------
# Rendering one token's clips (runs in a worker process)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _TokenJob:
    protocol_path: str | None
    protocol_text: str
    protocol_sha256: str
    tplan: TokenPlan
    clips: tuple[ClipPlan, ...]
    spectrum: tuple[np.ndarray, np.ndarray] | None
    gain_db: float
    out_dir: str
    model_path: str | None
    head: str
    degrade: str = ""


def _worker_init() -> None:
    """Worker set-up: one OpenCV thread per worker, and die with the parent (Linux).

    Without the parent-death signal, workers of a build killed with SIGKILL would go on
    rendering the tasks already queued to them.
    """
    import cv2

    from avhead._workers import die_with_parent

    cv2.setNumThreads(1)
    die_with_parent()


def _render_token(job: _TokenJob) -> dict[str, dict[str, Any]]:
    from avhead.video import VideoWriter
    from perceptual.protocol import parse_protocol
    from perceptual.tokens import load_token_media

    protocol = parse_protocol(
        job.protocol_text,
        path=Path(job.protocol_path) if job.protocol_path else None,
        sha256=job.protocol_sha256,
    )
    out = protocol.output
    media = load_token_media(job.tplan.token, fps=out.fps, sample_rate=out.sample_rate)
    ctx = TokenContext(
        protocol=protocol,
        plan=job.tplan,
        media=media,
        model_path=Path(job.model_path) if job.model_path else None,
        head=job.head,
        degrade=job.degrade,
    )
    frames_by_condition: dict[str, np.ndarray] = {}
    audio_by_seed: dict[tuple[float, int], np.ndarray] = {}
    gain = 10.0 ** (job.gain_db / 20.0)
    notes: dict[str, dict[str, Any]] = {}
    for clip in job.clips:
        if clip.condition not in frames_by_condition:
            frames_by_condition[clip.condition] = CONDITION_FRAMES[clip.condition](ctx)
        key = (clip.snr_db, clip.noise_seed)
        if key not in audio_by_seed:
            m = _mix(protocol, media.audio, job.tplan, clip.snr_db, clip.noise_seed, job.spectrum)
            audio_by_seed[key] = (m.mixture * gain).astype(np.float32)
        frames = frames_by_condition[clip.condition]
        path = Path(job.out_dir) / clip.file
        with VideoWriter(
            path,
            fps=out.fps,
            size=(out.width, out.height),
            audio=audio_by_seed[key],
            sample_rate=out.sample_rate,
            crf=out.crf,
            audio_bitrate=out.audio_bitrate,
        ) as writer:
            for frame in frames:
                writer.write(frame)
        notes[clip.id] = dict(ctx.info.get(clip.condition, {}))
    return notes


# --------------------------------------------------------------------------------------------
# The build
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BuildResult:
    """What :func:`build_stimuli` did.

    Parameters
    ----------
    root : pathlib.Path
        The stimulus-set folder.
    n_clips : int
        Clips in the set.
    n_rendered : int
        Clips rendered by this call.
    n_skipped : int
        Clips already finished and kept.
    gain_db : float
        The common gain applied to every clip, in dB.
    """

    root: Path
    n_clips: int
    n_rendered: int
    n_skipped: int
    gain_db: float


BUILD_STATE = ".build.json"


def build_stimuli(
    protocol: Protocol | str | Path,
    out_dir: str | Path,
    *,
    model: str | Path | None = None,
    head: str | None = None,
    jobs: int | None = None,
    degrade: str | None = None,
) -> BuildResult:
    """Build (or complete) the stimulus set of ``protocol`` in ``out_dir``.

    Parameters
    ----------
    protocol : Protocol or path
    out_dir : path
        The stimulus-set folder; an existing set of the same protocol is completed (finished
        clips are kept), a folder holding another protocol's set is refused.
    model, head
        Override the protocol's ``[model] path`` and ``[head] name``.
    jobs : int, optional
        Worker processes (default: the number of cores; 1 renders in this process).
    degrade : str, optional
        Render the synthetic conditions from a deliberately broken parameter track
        (:mod:`perceptual.degrade`; diagnostics only, recorded in the manifest).

    Returns
    -------
    BuildResult
        The folder and the counts of rendered and kept clips.

    Raises
    ------
    StimulusError
        If ``out_dir`` is not a folder or holds something else, or planning fails (see
        :func:`perceptual.stimulus_plan.plan_build`).
    """
    if not isinstance(protocol, Protocol):
        protocol = load_protocol(protocol)
    root = Path(out_dir)
    previous_state = _check_folder(root, protocol)
    if degrade:
        from perceptual.degrade import DEGRADATIONS

        if degrade not in DEGRADATIONS:
            raise StimulusError(
                f"unknown degradation {degrade!r}; expected one of {', '.join(DEGRADATIONS)}"
            )
    plan = plan_build(protocol, model=model, head=head, degrade=degrade or "")
    model_path = None
    if protocol.needs_model:
        model_path = str(
            Path(model) if model is not None else protocol.resolve_path(protocol.model.path)
        )
    # the time the set was first built (or SOURCE_DATE_EPOCH): a re-run writes the same manifest
    created = _created(previous_state, protocol)
    (root / CLIPS_DIR).mkdir(parents=True, exist_ok=True)
    _write_state(root, protocol, created)
    notes = _prepare_folder(root, plan)
    todo: dict[str, list[ClipPlan]] = {}
    for clip in plan.clips:
        if not (root / clip.file).is_file():
            todo.setdefault(clip.token.id, []).append(clip)
    n_todo = sum(len(v) for v in todo.values())
    n_skip = len(plan.clips) - n_todo
    if n_skip:
        _log.info("%d of %d clips already built: skipped", n_skip, len(plan.clips))
    tplans = {tp.token.id: tp for tp in plan.tokens}
    job_list = [
        _TokenJob(
            protocol_path=str(protocol.path) if protocol.path else None,
            protocol_text=protocol.text,
            protocol_sha256=protocol.sha256,
            tplan=tplans[tid],
            clips=tuple(sorted(clips, key=lambda c: (c.condition, c.snr_db, c.id))),
            spectrum=plan.spectrum,
            gain_db=plan.gain_db,
            out_dir=str(root),
            model_path=model_path,
            head=plan.head,
            degrade=degrade or "",
        )
        for tid, clips in sorted(todo.items())
    ]
    notes = {k: v for k, v in notes.items() if (root / f"{CLIPS_DIR}/{k}.mp4").is_file()}
    _save_notes(root, notes)
    _render(job_list, jobs or os.cpu_count() or 1, root, notes, n_todo)

    ref = _write_reference_noise(plan, root)
    rows = [
        _manifest_row(root, clip, tplans[clip.token.id], plan, protocol, notes.get(clip.id, {}))
        for clip in plan.clips
    ]
    header = _manifest_header(plan, protocol, degrade=degrade, created=created, reference=ref)
    StimulusSetWriter(root, header).write(rows)
    _write_state(root, protocol, created, complete=True)
    with contextlib.suppress(FileNotFoundError):
        (root / BUILD_NOTES).unlink()
    return BuildResult(
        root=root,
        n_clips=len(plan.clips),
        n_rendered=n_todo,
        n_skipped=n_skip,
        gain_db=plan.gain_db,
    )


def _write_state(root: Path, protocol: Protocol, created: str, *, complete: bool = False) -> None:
    """The build state beside the clips: which protocol, since when, and whether finished."""
    from avhead._atomic import atomic_write_text

    state = {"protocol": protocol.name, "protocol_sha256": protocol.sha256, "created": created}
    if complete:
        state["complete"] = True
    atomic_write_text(root / BUILD_STATE, json.dumps(state) + "\n")


def _prepare_folder(root: Path, plan) -> dict[str, dict[str, Any]]:
    """Clear what does not belong to ``plan`` and return the notes of the clips kept.

    Left-overs of a killed build and clips of an earlier plan go; a clip whose bytes changed
    since the last manifest is rendered again; the manifest goes until the set is complete.
    """
    clips_dir = root / CLIPS_DIR
    planned = {c.id for c in plan.clips}
    for stale in sorted(clips_dir.iterdir()):
        # left-overs: temporary files of a killed build, clips of an earlier plan
        if stale.name.startswith(".") or stale.stem not in planned:
            _log.info("removing %s (not part of this plan)", stale.name)
            if stale.is_file():
                stale.unlink()
    # what the workers noted about clips already built (face boxes...): kept, so that a re-run
    # writes the same manifest as a clean build
    notes: dict[str, dict[str, Any]] = _load_notes(root, planned)
    # clips the previous manifest knows but whose bytes changed are rendered again
    if (root / MANIFEST_JSON).is_file():
        with contextlib.suppress(StimulusError):
            previous = load_stimulus_set(root, check_files=False, check_seal=False)
            for entry in previous.meta.get("clips", ()):
                if isinstance(entry, dict) and entry.get("id") in planned:
                    extra = {k: v for k, v in entry.items() if k not in _ROW_KEYS}
                    notes.setdefault(str(entry["id"]), extra)
            for clip in previous.clips:
                if clip.path.is_file() and (
                    clip.path.stat().st_size != clip.size_bytes
                    or sha256_file(clip.path) != clip.sha256
                ):
                    _log.warning(
                        "%s was altered since the last build: rendering it again", clip.file
                    )
                    clip.path.unlink()
                    notes.pop(clip.id, None)
    # the manifest is rewritten at the end; until then it must not describe a partial set
    for name in (MANIFEST_JSON, MANIFEST_CSV):
        with contextlib.suppress(FileNotFoundError):
            (root / name).unlink()
    return notes


def _render(job_list, jobs: int, root: Path, notes: dict, n_todo: int) -> None:
    """Render every token's clips (in this process, or in ``jobs`` worker processes)."""
    from avhead._progress import progress

    bar = progress(total=n_todo, desc="rendering clips", unit="clip")
    try:
        if jobs == 1 or len(job_list) <= 1:
            for job in job_list:
                notes.update(_render_token(job))
                _save_notes(root, notes)
                bar.update(len(job.clips))
        else:
            import multiprocessing

            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                max_workers=jobs, mp_context=ctx, initializer=_worker_init
            ) as pool:
                futures = {pool.submit(_render_token, job): job for job in job_list}
                for fut in as_completed(futures):
                    notes.update(fut.result())
                    _save_notes(root, notes)
                    bar.update(len(futures[fut].clips))
    finally:
        bar.close()


def _manifest_row(
    root: Path, clip, tp, plan, protocol: Protocol, notes: dict[str, Any]
) -> dict[str, Any]:
    """The manifest entry of one rendered clip (with what its worker noted, sorted)."""
    path = root / clip.file
    row = {
        "id": clip.id,
        "file": clip.file,
        "sha256": sha256_file(path),
        "size_bytes": path.stat().st_size,
        "duration_s": round(tp.n_frames / protocol.output.fps, 6),
        "n_frames": tp.n_frames,
        "role": clip.role,
        "condition": clip.condition,
        "snr_db": clip.snr_db,
        "label": clip.token.label,
        "token": clip.token.id,
        "measured_snr_db": round(clip.measured_snr_db, 4),
        "whole_clip_snr_db": round(clip.whole_clip_snr_db, 4),
        "speech_level_dbfs": round(clip.speech_level_dbfs, 4),
        "noise_level_dbfs": round(clip.noise_level_dbfs, 4),
        "gain_db": round(plan.gain_db, 4),
        "noise_seed": clip.noise_seed,
        "source": str(clip.token.video.name),
        "source_start_s": clip.token.start_s,
        "source_end_s": clip.token.end_s,
        "take": clip.token.take,
        "lead_frames": tp.lead_frames,
        "token_frames": tp.token_frames,
        "lag_frames": tp.lag_frames,
    }
    if clip.token.speech_start_s is not None:  # trimmed: where the speech is
        row["speech_start_s"] = clip.token.speech_start_s
        row["speech_end_s"] = clip.token.speech_end_s
        row["take_snr_db"] = clip.token.snr_db
        row["speech_onset_in_clip_s"] = round(
            tp.lead_frames / protocol.output.fps
            + clip.token.speech_start_s
            - (clip.token.start_s or 0.0),
            6,
        )
    row.update(sorted(notes.items()))
    return row


def _manifest_header(
    plan, protocol: Protocol, *, degrade: str | None, created: str, reference
) -> dict[str, Any]:
    """The manifest's top-level fields: provenance, seeds and the plan it was built to."""
    from avhead import __version__

    per_label: dict[str, int] = {}
    for tok in {c.token.id: c.token for c in plan.clips if c.role == "main"}.values():
        per_label[tok.label] = per_label.get(tok.label, 0) + 1
    tokens = protocol.tokens
    return {
        "protocol": {"name": protocol.name, "sha256": protocol.sha256, "text": protocol.text},
        "model_sha256": plan.model_sha256,
        "head": plan.head,
        "head_sha256": plan.head_sha256,
        **({"degrade": degrade} if degrade else {}),
        "seeds": {
            "protocol": protocol.seed,
            "noise": "sha256('avhead-noise|seed|token|snr')[:8] per (token, SNR), see noise_seed",
            "practice": [protocol.seed, 11],
            "token_choice": [protocol.seed, 7],
        },
        "created": created,
        "avhead_version": __version__,
        "reference_noise": reference,
        "plan": {
            "n_main": plan.n_main,
            "n_practice": plan.n_practice,
            "n_tokens": len({c.token.id for c in plan.clips if c.role == "main"}),
            "tokens_per_label": dict(sorted(per_label.items())),
            "conditions": list(protocol.conditions),
            "snrs_db": list(protocol.snrs_db),
            "gain_db": plan.gain_db,
            "max_peak_dbfs": plan.max_peak_dbfs,
            "training_check": plan.training_origin or "no model used",
            "dropped_training_tokens": plan.dropped_training_tokens,
            "takes_per_label": dict(plan.takes),
            "token_choice": tokens.choose if tokens else "random",
            "trim": (
                {
                    "method": tokens.trim,
                    "before_s": tokens.trim_before_s,
                    "after_s": tokens.trim_after_s,
                    "length_s": tokens.trim_length_s,
                }
                if tokens is not None and tokens.trimmed
                else None
            ),
            "noise": {
                "type": protocol.noise.type,
                "snr_reference": protocol.noise.snr_reference,
                "level_reference": protocol.noise.level_reference,
                "level_dbfs": protocol.noise.level_dbfs,
            },
        },
    }


def _check_folder(root: Path, protocol: Protocol) -> dict[str, Any]:
    if root.exists() and not root.is_dir():
        raise StimulusError(f"{root} exists and is not a folder")
    state = root / BUILD_STATE
    prev: dict[str, Any] = {}
    if state.is_file():
        try:
            prev = json.loads(state.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            prev = {}
        if prev.get("protocol") not in (None, protocol.name):
            raise StimulusError(
                f"{root} holds the stimulus set of protocol {prev.get('protocol')!r}, not "
                f"{protocol.name!r}: build into another folder"
            )
    elif root.is_dir() and any(root.iterdir()) and not (root / MANIFEST_JSON).is_file():
        raise StimulusError(f"{root} is not empty and holds no stimulus set: use a new folder")
    return prev if isinstance(prev, dict) else {}


BUILD_NOTES = ".build-notes.json"
# the row fields build_stimuli computes itself; anything else in a clip entry is a worker's note
_ROW_KEYS = frozenset(CSV_COLUMNS) | {
    "source",
    "source_start_s",
    "source_end_s",
    "lead_frames",
    "token_frames",
    "lag_frames",
}


def _created(previous_state: dict[str, Any], protocol: Protocol) -> str:
    epoch = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if epoch.isdigit():
        return datetime.fromtimestamp(int(epoch), UTC).isoformat(timespec="seconds")
    if previous_state.get("protocol_sha256") == protocol.sha256 and isinstance(
        previous_state.get("created"), str
    ):
        return previous_state["created"]
    return datetime.now(UTC).isoformat(timespec="seconds")


def _load_notes(root: Path, planned: set[str]) -> dict[str, dict[str, Any]]:
    try:
        raw = json.loads((root / BUILD_NOTES).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(raw, dict):
        return {}
    return {k: dict(v) for k, v in raw.items() if k in planned and isinstance(v, dict)}


def _save_notes(root: Path, notes: dict[str, dict[str, Any]]) -> None:
    from avhead._atomic import atomic_write_text

    atomic_write_text(root / BUILD_NOTES, json.dumps(notes, sort_keys=True) + "\n")


def _write_reference_noise(plan: BuildPlan, root: Path) -> dict[str, Any]:
    """Write REFERENCE_NOISE_S seconds of the noise at the (loudest) presentation level."""
    import soundfile as sf

    from avhead._atomic import atomic_path
    from perceptual.noise import make_noise, noise_seed, raised_cosine_ramps

    p = plan.protocol
    rate = p.output.sample_rate
    level = max(c.noise_level_dbfs for c in plan.clips)
    n = round(REFERENCE_NOISE_S * rate)
    noise = make_noise(
        n,
        kind=p.noise.type,
        sample_rate=rate,
        rng=np.random.default_rng(noise_seed(p.seed, "reference-noise", 0.0)),
        spectrum=plan.spectrum,
    )
    noise *= 10.0 ** (level / 20.0)
    noise *= raised_cosine_ramps(n, ramp=round(p.noise.ramp_s * rate))
    path = root / REFERENCE_NOISE
    with atomic_path(path) as tmp:
        sf.write(tmp, noise.astype(np.float32), rate, subtype="PCM_24", format="WAV")
    return {"file": REFERENCE_NOISE, "sha256": sha256_file(path), "level_dbfs": round(level, 4)}
