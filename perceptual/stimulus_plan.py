"""Planning a stimulus set: tokens, clip ids, noise seeds, levels and the common gain.

:func:`plan_build` turns a protocol into a :class:`BuildPlan` without rendering anything: which
tokens (unseen by the AV-HMM, at most ``max_per_label`` per label, practice tokens), the opaque
id of every clip, each (token, SNR)'s noise seed and measured levels, and the one gain that
keeps every clip below the peak limit. :mod:`perceptual.stimuli` renders the plan.
"""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from perceptual.errors import StimulusError
from perceptual.protocol import CONDITIONS, Protocol, load_protocol
from perceptual.stimulus_set import CLIPS_DIR, sha256_file
from perceptual.tokens import Token, TrainingSet

__all__ = ["ClipPlan", "TokenPlan", "BuildPlan", "plan_build"]

_log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# The plan
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ClipPlan:
    """One clip to make: what it shows and hears, and its measured audio levels.

    Parameters
    ----------
    id : str
        Opaque clip id.
    role : str
        ``"main"`` or ``"practice"``.
    condition : str
        The condition the clip shows.
    snr_db : float
        Nominal SNR, in dB.
    token : Token
        The token it presents.
    noise_seed : int
        Seed of its noise.
    measured_snr_db, whole_clip_snr_db : float
        SNR measured over the token span and over the whole clip, in dB.
    speech_level_dbfs, noise_level_dbfs : float
        Speech and noise levels as mixed (before the common gain), in dBFS.
    """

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
    """The timing of one token's clips (frames at the output rate).

    Parameters
    ----------
    token : Token
        The token.
    lead_frames : int
        Frames of noise before the token.
    token_frames : int
        Frames of the token itself.
    lag_frames : int
        Frames of noise after the token.
    """

    token: Token
    lead_frames: int
    token_frames: int
    lag_frames: int

    @property
    def n_frames(self) -> int:
        return self.lead_frames + self.token_frames + self.lag_frames


@dataclass(frozen=True)
class BuildPlan:
    """A planned stimulus set: what :func:`plan_build` decided, before any clip is rendered.

    Parameters
    ----------
    protocol : Protocol
        The protocol planned.
    tokens : tuple of TokenPlan
        The timing of every token used.
    clips : tuple of ClipPlan
        Every clip to make, main and practice.
    spectrum : tuple of numpy.ndarray or None
        (frequencies, power) of the tokens' long-term spectrum for speech-shaped noise; None
        for white noise.
    gain_db : float
        Gain applied to every clip so that no peak exceeds the limit (0 or negative).
    max_peak_dbfs : float
        The highest clip peak after that gain, in dBFS.
    model_sha256 : str, optional
        Hex sha256 of the AV-HMM file (empty when not needed).
    head : str, optional
        The head used (empty when no condition needs one).
    head_sha256 : str, optional
        Fingerprint of the head (empty when not needed).
    training_origin : str, optional
        Where the training-utterance list came from (empty when none).
    dropped_training_tokens : int, optional
        Tokens dropped because their utterance was used in training.
    takes : tuple of (str, int), optional
        Per label, the takes available after the training check.
    """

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
    takes: tuple[tuple[str, int], ...] = ()  # (label, takes available) after the training check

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
    degrade: str = "",
) -> BuildPlan:
    """Plan a stimulus set: tokens, clip ids, seeds, levels and the common gain.

    Parameters
    ----------
    protocol : Protocol or path
    model : path, optional
        Overrides ``[model] path`` of the protocol.
    head : str, optional
        Overrides ``[head] name``.
    degrade : str
        A deliberately broken synthesis (:mod:`perceptual.degrade`): part of the synthetic
        clips' ids.

    Returns
    -------
    BuildPlan
        The plan.

    Raises
    ------
    StimulusError
        If the model file is missing, the training utterances cannot be known when a model is
        used, the synthesis dependencies or head are unavailable, or the tokens fall short.
    """
    from perceptual.noise import long_term_spectrum, noise_seed
    from perceptual.tokens import (
        count_takes,
        load_token_audio,
        select_per_label,
        tokens_from_protocol,
    )

    if not isinstance(protocol, Protocol):
        protocol = load_protocol(protocol)
    out = protocol.output
    # Conditions are checked against CONDITIONS by the protocol schema; perceptual.conditions
    # has a frame generator for each of them (tested), so the plan need not import it.
    unknown = [c for c in protocol.conditions if c not in CONDITIONS]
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
        choose=spec.choose if spec is not None else "random",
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
    if degrade:
        for cond in ("synthetic_audio", "synthetic_true"):
            fingerprints[cond] += f"|degrade={degrade}"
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
        takes=tuple(count_takes(all_tokens, protocol.response.labels).items()),
    )
