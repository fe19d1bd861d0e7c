"""The stimulus generator: one blinded mp4 per token x condition x SNR, and the manifest.

:func:`plan_build` turns a protocol into a :class:`BuildPlan` (tokens, clip ids, noise seeds,
measured levels, the one gain that keeps every clip below the peak limit) without rendering
anything; :func:`build_stimuli` renders the clips that are not there yet (in parallel, one task
per token: the token is decoded once and each condition's frames are made once, then encoded
with each SNR's audio), writes the reference noise and the manifest. See ``docs/stimuli.md``.

Each condition is one function from a :class:`TokenContext` to the frames of the whole clip
(:data:`CONDITION_FRAMES`): the noise lead, the token, the noise lag. All four conditions of a
(token, SNR) share the same audio samples, so they differ only in what is seen.

Re-running a build skips finished clips (clips are written atomically, so a file that exists is
complete); a build killed midway and restarted produces the same bytes, because everything is
seeded and the encoder is bit-exact (:class:`avhead.video.VideoWriter`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from avhead.errors import StimulusError
from perceptual.protocol import Protocol, load_protocol
from perceptual.stimulus_set import (
    CLIPS_DIR,
    MANIFEST_CSV,
    MANIFEST_JSON,
    REFERENCE_NOISE,
    StimulusSet,
    StimulusSetWriter,
    load_stimulus_set,
    sha256_file,
)
from perceptual.tokens import Token, TokenMedia, TrainingSet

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
# The plan
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClipPlan:
    """One clip to make: what it shows and hears, and its measured audio levels."""

    id: str
    role: str  # "main" | "practice"
    condition: str
    snr_db: float
    token: Token
    noise_seed: int
    measured_snr_db: float
    whole_clip_snr_db: float
    speech_level_dbfs: float
    noise_level_dbfs: float

    @property
    def file(self) -> str:
        return f"{CLIPS_DIR}/{self.id}.mp4"


@dataclass(frozen=True)
class TokenPlan:
    """The timing of one token's clips (frames at the output rate)."""

    token: Token
    lead_frames: int
    token_frames: int
    lag_frames: int

    @property
    def n_frames(self) -> int:
        return self.lead_frames + self.token_frames + self.lag_frames


@dataclass(frozen=True)
class BuildPlan:
    protocol: Protocol
    tokens: tuple[TokenPlan, ...]
    clips: tuple[ClipPlan, ...]
    spectrum: tuple[np.ndarray, np.ndarray] | None
    gain_db: float
    max_peak_dbfs: float
    model_sha256: str = ""
    head: str = ""
    head_sha256: str = ""
    training_origin: str = ""
    dropped_training_tokens: int = 0

    @property
    def n_main(self) -> int:
        return sum(1 for c in self.clips if c.role == "main")

    @property
    def n_practice(self) -> int:
        return sum(1 for c in self.clips if c.role == "practice")


def _digest(*parts: Any) -> str:
    return hashlib.sha256("|".join(str(p) for p in parts).encode()).hexdigest()


def _speech_track(audio: np.ndarray, tp: TokenPlan, fps: float, rate: int) -> tuple:
    """The clip's speech: silence, the token, silence; and the token's sample span."""
    total = round(tp.n_frames / fps * rate)
    start = round(tp.lead_frames / fps * rate)
    track = np.zeros(total)
    stop = min(total, start + audio.size)
    track[start:stop] = audio[: stop - start]
    return track, (start, stop)


def _mix(protocol: Protocol, audio: np.ndarray, tp: TokenPlan, snr: float, seed: int, spectrum):
    from perceptual.noise import mix_at_snr

    out = protocol.output
    track, span = _speech_track(audio, tp, out.fps, out.sample_rate)
    return mix_at_snr(
        track,
        span=span,
        snr_db=snr,
        sample_rate=out.sample_rate,
        rng=np.random.default_rng(seed),
        kind=protocol.noise.type,
        spectrum=spectrum,
        snr_reference=protocol.noise.snr_reference,
        level_reference=protocol.noise.level_reference,
        level_dbfs=protocol.noise.level_dbfs,
        ramp_s=protocol.noise.ramp_s,
    )


def _training_set(protocol: Protocol, model_path: Path | None) -> TrainingSet | None:
    """What the AV-HMM was trained on: the model's own record and/or the corpus train split."""
    sets = []
    if protocol.tokens is not None and protocol.tokens.corpus:
        sets.append(TrainingSet.from_corpus(protocol.resolve_path(protocol.tokens.corpus)))
    if model_path is not None:
        from perceptual._synthesis import model_training_set

        recorded = model_training_set(model_path)
        if recorded is not None:
            sets.append(recorded)
    if not sets:
        return None
    return TrainingSet(
        ids=frozenset().union(*(s.ids for s in sets)),
        sources=frozenset().union(*(s.sources for s in sets)),
        origin=" and ".join(s.origin for s in sets),
    )


def _corpus_digest(protocol: Protocol) -> str:
    spec = protocol.tokens
    if spec is None or not spec.corpus:
        return ""
    manifest = protocol.resolve_path(spec.corpus) / "corpus.json"
    return sha256_file(manifest) if manifest.is_file() else ""


def _pick_practice(protocol: Protocol, spare: list[Token], main: list[Token]) -> list[Token]:
    """Practice tokens, seeded: spare (unused) tokens before main ones, new labels first."""
    n = protocol.practice_trials
    if n == 0:
        return []
    rng = np.random.default_rng([protocol.seed, 11])
    spare = [spare[i] for i in rng.permutation(len(spare))]
    main = [main[i] for i in rng.permutation(len(main))]
    chosen: list[Token] = []
    while len(chosen) < n:
        used = {t.label for t in chosen}
        for pool, new_label in ((spare, True), (spare, False), (main, True), (main, False)):
            pick = [t for t in pool if t not in chosen and (not new_label or t.label not in used)]
            if pick:
                chosen.append(pick[0])
                break
        else:  # fewer tokens than practice trials: cycle
            chosen.append((spare + main)[len(chosen) % len(spare + main)])
    if any(t in main for t in chosen):
        _log.info("not enough spare tokens: some practice clips reuse main tokens (other noise)")
    return chosen


def plan_build(
    protocol: Protocol | str | Path,
    *,
    model: str | Path | None = None,
    head: str | None = None,
) -> BuildPlan:
    """Plan a stimulus set: tokens, clip ids, seeds, levels and the common gain.

    Parameters
    ----------
    protocol : Protocol or path
    model : path, optional
        Overrides ``[model] path`` of the protocol.
    head : str, optional
        Overrides ``[head] name``.
    """
    from perceptual.noise import long_term_spectrum, noise_seed
    from perceptual.tokens import load_token_audio, select_per_label, tokens_from_protocol

    if not isinstance(protocol, Protocol):
        protocol = load_protocol(protocol)
    out = protocol.output
    unknown = [c for c in protocol.conditions if c not in CONDITION_FRAMES]
    if unknown:
        raise StimulusError(f"conditions {unknown} have no frame generator")

    model_path = None
    model_sha = ""
    if model is not None or protocol.model.given:
        model_path = (
            Path(model) if model is not None else protocol.resolve_path(protocol.model.path)
        )
        if protocol.needs_model:
            if not model_path.is_file():
                raise StimulusError(
                    f"AV-HMM file {model_path} does not exist (condition synthetic_audio needs it; "
                    "train one with 'avhead train' or pass --model)"
                )
            model_sha = sha256_file(model_path)
    head_name = head if head is not None else protocol.head.name
    head_sha = ""
    if protocol.needs_head or protocol.needs_model or "synthetic_true" in protocol.conditions:
        from perceptual._synthesis import check_available

        check_available(protocol)
    if protocol.needs_head:
        from perceptual._synthesis import head_fingerprint

        head_sha = head_fingerprint(protocol, head_name)

    training = _training_set(protocol, model_path if protocol.needs_model else None)
    if protocol.needs_model and training is None:
        raise StimulusError(
            "cannot check that the tokens are unseen by the AV-HMM: the model file does not "
            "record its training utterances and the protocol gives no [tokens] corpus "
            "(set it to the corpus the model was trained on)"
        )
    all_tokens = tokens_from_protocol(protocol, training=training)
    n_before = len(tokens_from_protocol(protocol)) if training is not None else len(all_tokens)
    spec = protocol.tokens
    main, spare = select_per_label(
        all_tokens,
        labels=protocol.response.labels,
        max_per_label=spec.max_per_label if spec is not None else 0,
        seed=protocol.seed,
    )
    practice = _pick_practice(protocol, spare, main)

    lead = round(protocol.noise.lead_s * out.fps)
    lag = round(protocol.noise.lag_s * out.fps)
    audio: dict[str, np.ndarray] = {}
    tplans: dict[str, TokenPlan] = {}
    from avhead._progress import progress

    for tok in progress(
        sorted({t.id: t for t in [*main, *practice]}.values(), key=lambda t: t.id),
        desc="reading token audio",
        unit="token",
        leave=False,
    ):
        a = load_token_audio(tok, fps=out.fps, sample_rate=out.sample_rate)
        audio[tok.id] = a
        n_tok = round(a.size / out.sample_rate * out.fps)
        tplans[tok.id] = TokenPlan(tok, lead, n_tok, lag)
    spectrum = None
    if protocol.noise.type == "speech_shaped":
        spectrum = long_term_spectrum(list(audio.values()), sample_rate=out.sample_rate)

    fingerprints = {
        "audio_only": head_sha if protocol.audio_only_show == "still_head" else "",
        "natural": f"crop{out.face_margin}",
        "synthetic_audio": f"{model_sha}|{head_sha}",
        # the tracked parameters come from [tokens] corpus or the model's corpus
        "synthetic_true": f"{head_sha}|{model_sha}|{_corpus_digest(protocol)}",
    }
    from avhead import __version__

    # the avhead version is an input too: another version may render other pixels
    base = _digest(
        "avhead-stimuli-v1", __version__, protocol.sha256, out.width, out.height, out.fps
    )
    mixes = []  # (role, token, snr, seed, MixResult)
    for tok in main:
        for snr in protocol.snrs_db:
            seed = noise_seed(protocol.seed, tok.id, snr)
            mixes.append(("main", tok, snr, seed))
    practice_snr = (
        protocol.practice_snr_db if protocol.practice_snr_db is not None else max(protocol.snrs_db)
    )
    for i, tok in enumerate(practice):
        seed = noise_seed(protocol.seed, f"practice{i}|{tok.id}", practice_snr)
        mixes.append(("practice", tok, practice_snr, seed))

    results = []
    peak = -math.inf
    for role, tok, snr, seed in mixes:
        m = _mix(protocol, audio[tok.id], tplans[tok.id], snr, seed, spectrum)
        peak = max(peak, m.peak_db)
        results.append((role, tok, snr, seed, m))
    gain = min(0.0, protocol.noise.peak_limit_dbfs - peak)
    if gain < 0:
        _log.warning(
            "the loudest clip would peak at %.2f dBFS, above the limit %.1f dBFS: every clip is "
            "attenuated by %.2f dB (recorded as gain_db)",
            peak,
            protocol.noise.peak_limit_dbfs,
            -gain,
        )
    clips = []
    for k, (role, tok, snr, seed, m) in enumerate(results):
        conditions = protocol.conditions if role == "main" else (protocol.practice_condition,)
        for cond in conditions:
            cid = _digest(
                base,
                role,
                k if role == "practice" else "",
                tok.id,
                cond,
                f"{snr:.3f}",
                seed,
                fingerprints[cond],
            )[:20]
            clips.append(
                ClipPlan(
                    id=cid,
                    role=role,
                    condition=cond,
                    snr_db=float(snr),
                    token=tok,
                    noise_seed=seed,
                    measured_snr_db=m.measured_snr_db,
                    whole_clip_snr_db=m.whole_clip_snr_db,
                    speech_level_dbfs=m.speech_level_db + gain,
                    noise_level_dbfs=m.noise_level_db + gain,
                )
            )
    if len({c.id for c in clips}) != len(clips):
        raise StimulusError("internal error: two clips of the plan got the same id")
    return BuildPlan(
        protocol=protocol,
        tokens=tuple(tplans[t] for t in sorted(tplans)),
        clips=tuple(clips),
        spectrum=spectrum,
        gain_db=gain,
        max_peak_dbfs=peak + gain,
        model_sha256=model_sha,
        head=head_name if protocol.needs_head else "",
        head_sha256=head_sha,
        training_origin=training.origin if training is not None else "",
        dropped_training_tokens=n_before - len(all_tokens),
    )


# --------------------------------------------------------------------------------------------
# Conditions: frames of a whole clip
# --------------------------------------------------------------------------------------------


@dataclass
class TokenContext:
    """What a condition function needs to make the frames of one token's clips."""

    protocol: Protocol
    plan: TokenPlan
    media: TokenMedia
    model_path: Path | None = None
    head: str = ""
    info: dict[str, Any] = field(default_factory=dict)  # per-condition notes for the manifest

    @property
    def size(self) -> tuple[int, int]:
        return self.protocol.output.width, self.protocol.output.height

    def hold(self, frames: np.ndarray) -> np.ndarray:
        """Extend the token's frames over the noise lead and lag (first/last frame held)."""
        n = self.plan.token_frames
        if frames.shape[0] != n:
            idx = np.minimum(np.arange(n), frames.shape[0] - 1)
            frames = frames[idx]
        lead = np.repeat(frames[:1], self.plan.lead_frames, axis=0)
        lag = np.repeat(frames[-1:], self.plan.lag_frames, axis=0)
        return np.concatenate([lead, frames, lag])


def frames_audio_only(ctx: TokenContext) -> np.ndarray:
    """A blank frame of the background colour, or the still neutral head, for the whole clip."""
    w, h = ctx.size
    if ctx.protocol.audio_only_show == "still_head":
        from perceptual._synthesis import still_head_frame

        frame = still_head_frame(ctx)
    else:
        frame = np.empty((h, w, 3), np.uint8)
        frame[:] = np.asarray(ctx.protocol.output.background, np.uint8)
    return np.repeat(frame[None], ctx.plan.n_frames, axis=0)


def frames_natural(ctx: TokenContext) -> np.ndarray:
    """The original video, cut to a stable face box and scaled to the output size."""
    from perceptual.facecrop import crop_frames, stable_face_box

    w, h = ctx.size
    box = stable_face_box(ctx.media.frames, aspect=w / h, margin=ctx.protocol.output.face_margin)
    ctx.info["natural"] = {"face_box": box.as_list(), "face_detected": box.detected}
    return ctx.hold(crop_frames(ctx.media.frames, box, size=(w, h)))


def frames_synthetic_audio(ctx: TokenContext) -> np.ndarray:
    """The head animated by HMM inversion of the clean token audio."""
    from perceptual._synthesis import synthetic_from_audio

    return ctx.hold(synthetic_from_audio(ctx))


def frames_synthetic_true(ctx: TokenContext) -> np.ndarray:
    """The head animated by the mouth parameters tracked on the original video."""
    from perceptual._synthesis import synthetic_from_tracking

    return ctx.hold(synthetic_from_tracking(ctx))


CONDITION_FRAMES: dict[str, Callable[[TokenContext], np.ndarray]] = {
    "audio_only": frames_audio_only,
    "natural": frames_natural,
    "synthetic_audio": frames_synthetic_audio,
    "synthetic_true": frames_synthetic_true,
}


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


def _worker_init() -> None:
    """Worker set-up: one OpenCV thread per worker, and die with the parent (Linux).

    Without the parent-death signal, workers of a build killed with SIGKILL would go on
    rendering the tasks already queued to them.
    """
    import signal
    import sys

    import cv2

    cv2.setNumThreads(1)
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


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
    """
    from avhead import __version__
    from avhead._atomic import atomic_write_text
    from avhead._progress import progress

    if not isinstance(protocol, Protocol):
        protocol = load_protocol(protocol)
    root = Path(out_dir)
    _check_folder(root, protocol)
    plan = plan_build(protocol, model=model, head=head)
    model_path = None
    if protocol.needs_model:
        model_path = str(
            Path(model) if model is not None else protocol.resolve_path(protocol.model.path)
        )
    clips_dir = root / CLIPS_DIR
    clips_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(
        root / BUILD_STATE,
        json.dumps({"protocol": protocol.name, "protocol_sha256": protocol.sha256}) + "\n",
    )
    planned = {c.id for c in plan.clips}
    for stale in sorted(clips_dir.iterdir()):
        # left-overs: temporary files of a killed build, clips of an earlier plan
        if stale.name.startswith(".") or stale.stem not in planned:
            _log.info("removing %s (not part of this plan)", stale.name)
            if stale.is_file():
                stale.unlink()
    # clips the previous manifest knows but whose bytes changed are rendered again
    if (root / MANIFEST_JSON).is_file():
        with contextlib.suppress(StimulusError):
            previous = load_stimulus_set(root, check_files=False)
            for clip in previous.clips:
                if clip.path.is_file() and (
                    clip.path.stat().st_size != clip.size_bytes
                    or sha256_file(clip.path) != clip.sha256
                ):
                    _log.warning(
                        "%s was altered since the last build: rendering it again", clip.file
                    )
                    clip.path.unlink()
    # the manifest is rewritten at the end; until then it must not describe a partial set
    for name in (MANIFEST_JSON, MANIFEST_CSV):
        with contextlib.suppress(FileNotFoundError):
            (root / name).unlink()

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
        )
        for tid, clips in sorted(todo.items())
    ]
    jobs = jobs or os.cpu_count() or 1
    notes: dict[str, dict[str, Any]] = {}
    bar = progress(total=n_todo, desc="rendering clips", unit="clip")
    try:
        if jobs == 1 or len(job_list) <= 1:
            for job in job_list:
                notes.update(_render_token(job))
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
                    bar.update(len(futures[fut].clips))
    finally:
        bar.close()

    ref = _write_reference_noise(plan, root)
    rows = []
    for clip in plan.clips:
        path = root / clip.file
        tp = tplans[clip.token.id]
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
            "lead_frames": tp.lead_frames,
            "token_frames": tp.token_frames,
            "lag_frames": tp.lag_frames,
        }
        row.update(notes.get(clip.id, {}))
        rows.append(row)
    header = {
        "protocol": {"name": protocol.name, "sha256": protocol.sha256, "text": protocol.text},
        "model_sha256": plan.model_sha256,
        "head": plan.head,
        "head_sha256": plan.head_sha256,
        "seeds": {
            "protocol": protocol.seed,
            "noise": "sha256('avhead-noise|seed|token|snr')[:8] per (token, SNR), see noise_seed",
            "practice": [protocol.seed, 11],
            "token_choice": [protocol.seed, 7],
        },
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "avhead_version": __version__,
        "reference_noise": ref,
        "plan": {
            "n_main": plan.n_main,
            "n_practice": plan.n_practice,
            "n_tokens": len({c.token.id for c in plan.clips if c.role == "main"}),
            "conditions": list(protocol.conditions),
            "snrs_db": list(protocol.snrs_db),
            "gain_db": plan.gain_db,
            "max_peak_dbfs": plan.max_peak_dbfs,
            "training_check": plan.training_origin or "no model used",
            "dropped_training_tokens": plan.dropped_training_tokens,
            "noise": {
                "type": protocol.noise.type,
                "snr_reference": protocol.noise.snr_reference,
                "level_reference": protocol.noise.level_reference,
                "level_dbfs": protocol.noise.level_dbfs,
            },
        },
    }
    StimulusSetWriter(root, header).write(rows)
    atomic_write_text(
        root / BUILD_STATE,
        json.dumps(
            {"protocol": protocol.name, "protocol_sha256": protocol.sha256, "complete": True}
        )
        + "\n",
    )
    return BuildResult(
        root=root,
        n_clips=len(plan.clips),
        n_rendered=n_todo,
        n_skipped=n_skip,
        gain_db=plan.gain_db,
    )


def _check_folder(root: Path, protocol: Protocol) -> None:
    if root.exists() and not root.is_dir():
        raise StimulusError(f"{root} exists and is not a folder")
    state = root / BUILD_STATE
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
