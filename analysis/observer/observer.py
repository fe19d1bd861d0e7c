"""The model observer: recognisers trained on natural tokens, fused per SNR, applied to clips.

Training data are natural tokens that are not in the stimulus set: the protocol's own token
source (for ``grid-letters``: the letter word of every GRID sentence of the speaker, cut with
the alignments) minus every utterance any clip of the set was cut from. Each training token is
shown as the ``natural`` condition shows it (the face box, the output size, the held lead and
lag frames) and tracked like a clip; its clean sound is mixed with the protocol's noise (type,
SNR reference, level, ramps; speech-shaped noise from the training tokens' long-term spectrum)
at every SNR of the set, ``n_draws`` noise samples each.

For the visual stream and for the audio stream at each SNR, the recogniser (per-label HMMs or
template LDA, :mod:`analysis.observer.recognisers`) with the higher cross-validated accuracy
(stratified folds over training tokens) is kept. The fusion weight λ of each SNR maximises the
cross-validated audio-visual accuracy of the rule λ log p(O_A | w) + (1 − λ) log p(O_V | w)
(Potamianos et al. 2003), ties broken by the mean log posterior of the right label.

A clip whose tracked mouth does not move (every unit's standard deviation over the token below
``still_threshold``: an ``audio_only`` still head or blank screen, a head frozen at rest) is
outside the visual recogniser's domain: its visual stream is uninformative (equal scores), so
its audio-visual decision is the audio decision and its visual-only posterior is uniform.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.errors import AnalysisError
from analysis.observer.normalise import NORMALISATIONS, face_of
from analysis.observer.recognisers import (
    cross_validate,
    make_recogniser,
    stratified_folds,
    with_deltas,
)
from analysis.observer.streams import (
    VisualCache,
    audio_stream,
    person_digest,
    track_clip_frames,
)

__all__ = [
    "ObserverSettings",
    "TrainingToken",
    "FittedObserver",
    "training_tokens",
    "prepare_training",
    "fit_observer",
    "ClipStreams",
    "measure_clips",
    "score_clips",
]

_log = logging.getLogger(__name__)
TRAIN_VERSION = 1


@dataclass(frozen=True)
class ObserverSettings:
    """Settings of the model observer (all recorded in its output).

    Parameters
    ----------
    n_draws : int
        Noise samples per training token and SNR.
    n_folds : int
        Cross-validation folds.
    seed : int
        Seed of the noise and folds.
    still_threshold : float
        Unit standard deviation below which a mouth is still.
    recognisers : tuple of str
        The classifiers compared by cross-validation.
    training : str
        ``auto``, ``held-out`` or ``cross-validation``.
    curve_snrs : tuple of float
        Extra SNRs of the audio recogniser's accuracy curve.
    lambdas : tuple of float
        The fusion weights tried.
    visual_normalisation : str
        ``face-mean``: each face's mean units subtracted (:mod:`analysis.observer.normalise`);
        ``none``: the tracked units as they are.
    """

    n_draws: int = 6
    n_folds: int = 5
    seed: int = 0
    still_threshold: float = 0.01
    recognisers: tuple[str, ...] = ("hmm", "lda")
    #: "auto": recognisers trained on tokens outside the set when every label has 2, else
    #: cross-validation by token (the set's own tokens, each scored by recognisers that never
    #: saw its utterance); "held-out" / "cross-validation" force one
    training: str = "auto"
    #: extra SNRs (dB) at which only the audio recogniser's cross-validated accuracy is
    #: measured (its curve; +30 dB stands for quiet)
    curve_snrs: tuple[float, ...] = (30.0, 0.0, -5.0)
    lambdas: tuple[float, ...] = tuple(round(x, 2) for x in np.arange(0.0, 1.0001, 0.05))
    visual_normalisation: str = "face-mean"

    def __post_init__(self) -> None:
        if self.visual_normalisation not in NORMALISATIONS:
            raise AnalysisError(
                f"observer settings: visual_normalisation must be one of "
                f"{', '.join(NORMALISATIONS)}, got {self.visual_normalisation!r}"
            )
        if self.training not in ("auto", "held-out", "cross-validation"):
            raise AnalysisError(
                f"observer settings: training must be auto, held-out or cross-validation, got "
                f"{self.training!r}"
            )
        if self.n_draws < 1 or self.n_folds < 2:
            raise AnalysisError(
                f"observer settings: n_draws must be >= 1 and n_folds >= 2, got "
                f"{self.n_draws} and {self.n_folds}"
            )


@dataclass(frozen=True)
class TrainingToken:
    """The observations of one natural training token.

    Parameters
    ----------
    id : str
        Token id.
    label : str
        Its response label.
    visual : ndarray
        Tracked units and deltas, shape (T, 8).
    audio : dict
        SNR -> noisy MFCC arrays, one per draw.
    """

    id: str
    label: str
    visual: np.ndarray  # (T, 8): units and deltas
    audio: dict[float, list[np.ndarray]]  # SNR -> n_draws arrays (T_a, 22)


# ---------------------------------------------------------------------------------------------
# training data


def _source_stems(clips) -> set[str]:
    stems = set()
    for clip in clips:
        source = clip.extra.get("source")
        if source:
            stems.add(Path(str(source)).stem)
        stems.add(str(clip.token).split(":")[0])
    return stems


def protocol_tokens(protocol) -> list:
    """Every natural token of the protocol's token source (sorted by id)."""
    from avhead.errors import AvheadError
    from perceptual.tokens import tokens_from_protocol

    try:
        tokens = tokens_from_protocol(protocol)
    except AvheadError as exc:
        raise AnalysisError(f"cannot list the training tokens of {protocol.name}: {exc}") from exc
    return sorted(tokens, key=lambda t: t.id)


def outside(tokens, clips) -> list:
    """The tokens that share no utterance with any of ``clips``."""
    used = _source_stems(clips)
    ids = {c.token for c in clips}
    return [
        t
        for t in tokens
        if t.id not in ids and t.utterance not in used and t.video.stem not in used
    ]


def too_few(tokens, labels) -> list[str]:
    """Labels with fewer than 2 tokens, as ``"label (n)"``."""
    counts = {lab: sum(t.label == lab for t in tokens) for lab in labels}
    return [f"{lab} ({n})" for lab, n in counts.items() if n < 2]


def training_tokens(protocol, stimulus_set) -> list:
    """The protocol's natural tokens whose utterance gave no clip of the set (sorted by id).

    Parameters
    ----------
    protocol : Protocol
        The set's protocol.
    stimulus_set : StimulusSet
        The set.

    Returns
    -------
    list of Token
        Sorted by id.
    """
    keep = outside(protocol_tokens(protocol), stimulus_set.clips)
    short = too_few(keep, protocol.response.labels)
    if short:
        raise AnalysisError(
            f"protocol {protocol.name}: the model observer needs at least 2 natural training "
            f"tokens per label outside the stimulus set; found too few for {', '.join(short)}"
        )
    return keep


def natural_person(token):
    """The talker's person model, from the first frames of a source recording."""
    from avhead.errors import AvheadError
    from avhead.tracking import track_video
    from avhead.video import read_video

    try:
        frames, _t, fps = read_video(token.video)
        return track_video(frames[:10], fps=fps).person
    except AvheadError as exc:
        raise AnalysisError(
            f"cannot make the talker's person model from {token.video}: {exc}"
        ) from exc


def _noise_seed(seed: int, token: str, snr: float, draw: int) -> int:
    digest = hashlib.sha256(f"avhead-observer|{seed}|{token}|{snr:g}|{draw}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def _token_visual(protocol, token, media, *, person) -> np.ndarray:
    """The token as the natural condition shows it, tracked: units of its frames (T, 4)."""
    from perceptual.facecrop import crop_frames, stable_face_box

    out = protocol.output
    lead = round(protocol.noise.lead_s * out.fps)
    lag = round(protocol.noise.lag_s * out.fps)
    box = stable_face_box(media.frames, aspect=out.width / out.height, margin=out.face_margin)
    crop = crop_frames(media.frames, box, size=(out.width, out.height))
    held = np.concatenate(
        [np.repeat(crop[:1], lead, axis=0), crop, np.repeat(crop[-1:], lag, axis=0)]
    )
    return track_clip_frames(held, fps=out.fps, person=person)["units"][
        lead : lead + media.n_frames
    ]


def _token_audio(protocol, token, clean, *, snr, spectrum, settings) -> list[np.ndarray]:
    """``n_draws`` noisy versions of the token, mixed as the stimulus builder mixes: MFCCs."""
    from perceptual.noise import mix_at_snr

    out = protocol.output
    rate = out.sample_rate
    lead = round(protocol.noise.lead_s * out.fps)
    lag = round(protocol.noise.lag_s * out.fps)
    n_tok = round(clean.size / rate * out.fps)
    total = round((lead + n_tok + lag) / out.fps * rate)
    start = round(lead / out.fps * rate)
    stop = min(total, start + clean.size)
    track = np.zeros(total)
    track[start:stop] = clean[: stop - start]
    draws = []
    for d in range(settings.n_draws):
        mix = mix_at_snr(
            track,
            span=(start, stop),
            snr_db=float(snr),
            sample_rate=rate,
            rng=np.random.default_rng(_noise_seed(settings.seed, token.id, snr, d)),
            kind=protocol.noise.type,
            spectrum=spectrum,
            snr_reference=protocol.noise.snr_reference,
            level_reference=protocol.noise.level_reference,
            level_dbfs=protocol.noise.level_dbfs,
            ramp_s=protocol.noise.ramp_s,
        )
        draws.append(audio_stream(mix.mixture[start:stop], sample_rate=rate))
    return draws


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, default=str).encode()).hexdigest()[:24]


def _token_key(protocol, token) -> list:
    out = protocol.output
    return [
        TRAIN_VERSION,
        token.id,
        str(token.video.name),
        token.start_s,
        token.end_s,
        protocol.noise.lead_s,
        protocol.noise.lag_s,
        out.width,
        out.height,
        out.fps,
        out.sample_rate,
        out.face_margin,
    ]


def _audio_key(protocol, token, snr, settings) -> str:
    n = protocol.noise
    return _key(
        _token_key(protocol, token),
        "audio",
        float(snr),
        settings.n_draws,
        settings.seed,
        n.type,
        n.snr_reference,
        n.level_reference,
        n.level_dbfs,
        n.ramp_s,
    )


def _save_npz(path: Path, **arrays) -> None:
    from avhead._atomic import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def _load_npz(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (OSError, ValueError):
        return None


def prepare_training(
    protocol,
    tokens,
    *,
    cache: Path,
    snrs: Sequence[float],
    settings: ObserverSettings,
    person=None,
) -> list[TrainingToken]:
    """Features of every training token (cached under ``cache/train/``: tracking once per
    token, noisy MFCCs once per token, SNR and draw count).

    Parameters
    ----------
    protocol : Protocol
        The set's protocol.
    tokens : list of Token
        The training tokens.
    cache : Path
        The observer's cache folder.
    snrs : sequence of float
        SNRs to mix at.
    settings : ObserverSettings
        Settings.
    person : PersonModel or None, optional
        The talker's person model, the one the set's natural clips are tracked with (so that
        both share one zero); None: made from the first token's recording.

    Returns
    -------
    list of TrainingToken
        In the order of ``tokens``.
    """
    from avhead._progress import progress
    from perceptual.noise import long_term_spectrum
    from perceptual.tokens import load_token_media

    person = natural_person(tokens[0]) if person is None else person
    pkey = person_digest(person)
    out = protocol.output
    media: dict[str, object] = {}

    def get_media(tok):
        if tok.id not in media:
            media[tok.id] = load_token_media(tok, fps=out.fps, sample_rate=out.sample_rate)
        return media[tok.id]

    vpaths = {
        t.id: cache / "train" / "visual" / f"{_key(_token_key(protocol, t), pkey)}.npz"
        for t in tokens
    }
    apaths = {
        (t.id, float(s)): cache / "train" / "audio" / f"{_audio_key(protocol, t, s, settings)}.npz"
        for t in tokens
        for s in snrs
    }
    spectrum = None
    if protocol.noise.type == "speech_shaped" and not all(p.is_file() for p in apaths.values()):
        clean = [get_media(t).audio for t in tokens]
        spectrum = long_term_spectrum(clean, sample_rate=out.sample_rate)
    result = []
    for tok in progress(tokens, desc="observer training tokens", unit="token"):
        found = _load_npz(vpaths[tok.id])
        if found is None:
            units = _token_visual(protocol, tok, get_media(tok), person=person)
            _save_npz(vpaths[tok.id], units=units)
        else:
            units = found["units"]
        audio = {}
        for snr in snrs:
            path = apaths[(tok.id, float(snr))]
            found = _load_npz(path)
            if found is None or len(found) != settings.n_draws:
                draws = _token_audio(
                    protocol,
                    tok,
                    get_media(tok).audio,
                    snr=snr,
                    spectrum=spectrum,
                    settings=settings,
                )
                _save_npz(path, **{f"d{i}": a for i, a in enumerate(draws)})
            else:
                draws = [found[f"d{i}"] for i in range(settings.n_draws)]
            audio[float(snr)] = draws
        media.pop(tok.id, None)
        result.append(TrainingToken(tok.id, tok.label, with_deltas(units), audio))
    return result


# ---------------------------------------------------------------------------------------------
# fitting


def _softmax(scores: np.ndarray) -> np.ndarray:
    s = np.asarray(scores, np.float64)
    s = s - s.max(axis=-1, keepdims=True)
    e = np.exp(s)
    return e / e.sum(axis=-1, keepdims=True)


def _accuracy(scores: np.ndarray, truth: np.ndarray) -> float:
    return float(np.mean(np.argmax(scores, axis=1) == truth))


def _cv_audio(kind, toks, labels, folds, snr):
    """Held-out audio scores of draw 0 of each token, trained on every draw of the others."""
    names = tuple(sorted(set(labels)))
    out = np.full((len(toks), len(names)), -1e300)
    for f in np.unique(folds):
        train = np.flatnonzero(folds != f)
        test = np.flatnonzero(folds == f)
        seqs = [a for i in train for a in toks[i].audio[snr]]
        labs = [labels[i] for i in train for _ in toks[i].audio[snr]]
        rec = make_recogniser(kind).fit(seqs, labs)
        cols = [names.index(lab) for lab in rec.labels_]
        out[np.ix_(test, cols)] = rec.score([toks[i].audio[snr][0] for i in test])
    return out


@dataclass
class FittedObserver:
    """The trained recognisers and fusion weights, with their cross-validated accuracies.

    Parameters
    ----------
    labels : tuple of str
        The response labels (sorted).
    visual : recogniser
        The visual recogniser.
    audio : dict
        SNR -> audio recogniser.
    lambdas : dict
        SNR -> fusion weight.
    settings : ObserverSettings
        Settings.
    summary : dict
        Cross-validated accuracies and choices.
    """

    labels: tuple[str, ...]
    visual: object
    audio: dict[float, object]
    lambdas: dict[float, float]
    settings: ObserverSettings
    summary: dict = field(default_factory=dict)

    def scores(self, visual: np.ndarray, audio: np.ndarray, snr: float, *, still: bool):
        """(fused, visual, audio) scores over :attr:`labels` for one clip."""
        snr = self._snr(snr)
        sv = np.zeros(len(self.labels)) if still else self.visual.score([visual])[0]
        sa = self.audio[snr].score([audio])[0]
        lam = self.lambdas[snr]
        return lam * sa + (1.0 - lam) * sv, sv, sa

    def _snr(self, snr: float) -> float:
        if snr in self.audio:
            return snr
        return min(self.audio, key=lambda s: abs(s - snr))


def fit_observer(
    tokens: Sequence[TrainingToken], labels: Sequence[str], settings: ObserverSettings
) -> FittedObserver:
    """Choose recognisers and fusion weights by cross-validation, then fit on every token.

    Parameters
    ----------
    tokens : sequence of TrainingToken
        Training data.
    labels : sequence of str
        The response labels.
    settings : ObserverSettings
        Settings.

    Returns
    -------
    FittedObserver
        Trained on every token.
    """
    from perceptual.phonetics import LabelSet

    labels = tuple(labels)
    y = [t.label for t in tokens]
    truth = np.array([labels.index(lab) for lab in y])
    folds = stratified_folds(
        y, n_folds=min(settings.n_folds, min(y.count(x) for x in set(y))), seed=settings.seed
    )
    viseme = LabelSet.from_labels(labels).feature_of("viseme")
    cons = LabelSet.from_labels(labels).consonant

    def by_class(scores: np.ndarray, *, within: bool = False) -> dict[str, float]:
        pred = np.argmax(scores, axis=1)
        out = {}
        classes = [viseme[cons[lab]] for lab in y]
        for cls in _class_order(set(classes)):
            idx = [i for i, c in enumerate(classes) if c == cls]
            if within:  # the answer is in the stimulus's viseme class
                out[cls] = float(np.mean([viseme[cons[labels[pred[i]]]] == cls for i in idx]))
            else:
                out[cls] = float(np.mean(pred[idx] == truth[idx]))
        return out

    def aligned(scores: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
        full = np.full((scores.shape[0], len(labels)), -1e300)
        full[:, [labels.index(n) for n in names]] = scores
        return full

    summary: dict = {
        "n_training_tokens": len(tokens),
        "training_tokens_per_label": {lab: y.count(lab) for lab in labels},
        "n_folds": int(folds.max() + 1),
        "visual": {},
        "audio": {},
    }
    cv_visual = {}
    for kind in settings.recognisers:
        sc, names = cross_validate(
            lambda k=kind: make_recogniser(k), [t.visual for t in tokens], y, folds
        )
        cv_visual[kind] = aligned(sc, names)
        summary["visual"][kind] = {
            "cv_accuracy": _accuracy(cv_visual[kind], truth),
            "cv_accuracy_by_viseme": by_class(cv_visual[kind]),
            "cv_viseme_class_accuracy": by_class(cv_visual[kind], within=True),
        }
    v_kind = max(settings.recognisers, key=lambda k: summary["visual"][k]["cv_accuracy"])
    summary["visual"]["chosen"] = v_kind
    snrs = sorted(tokens[0].audio)
    cv_audio: dict[str, dict[float, np.ndarray]] = {}
    for kind in settings.recognisers:
        cv_audio[kind] = {}
        for snr in snrs:
            cv_audio[kind][snr] = _cv_audio(kind, tokens, y, folds, snr)
        summary["audio"][kind] = {f"{snr:g}": _accuracy(cv_audio[kind][snr], truth) for snr in snrs}
    a_kind = max(
        settings.recognisers,
        key=lambda k: np.mean([summary["audio"][k][f"{s:g}"] for s in snrs]),
    )
    summary["audio"]["chosen"] = a_kind
    lambdas, fusion = {}, {}
    sv = cv_visual[v_kind]
    for snr in snrs:
        sa = cv_audio[a_kind][snr]
        best = None
        for lam in settings.lambdas:
            fused = lam * sa + (1.0 - lam) * sv
            acc = _accuracy(fused, truth)
            logp = float(np.mean(np.log(_softmax(fused)[np.arange(truth.size), truth] + 1e-300)))
            key = (acc, logp)
            if best is None or key > best[0]:
                best = (key, lam)
        lambdas[snr] = float(best[1])
        fusion[f"{snr:g}"] = {"lambda": float(best[1]), "cv_accuracy": best[0][0]}
    summary["fusion"] = fusion
    visual = make_recogniser(v_kind).fit([t.visual for t in tokens], y)
    audio = {
        snr: make_recogniser(a_kind).fit(
            [a for t in tokens for a in t.audio[snr]],
            [t.label for t in tokens for _ in t.audio[snr]],
        )
        for snr in snrs
    }
    for rec in (visual, *audio.values()):
        if tuple(rec.labels_) != tuple(sorted(labels)):
            raise AnalysisError("the training tokens do not cover every response label")
    return FittedObserver(
        labels=tuple(sorted(labels)),
        visual=visual,
        audio=audio,
        lambdas=lambdas,
        settings=settings,
        summary=summary,
    )


def _class_order(classes) -> list[str]:
    order = ["bilabial", "labiodental", "dental", "postalveolar", "rounded", "alveolar_velar"]
    return [c for c in order if c in classes] + sorted(c for c in classes if c not in order)


# ---------------------------------------------------------------------------------------------
# clips


@dataclass(frozen=True)
class ClipStreams:
    """The two streams of one clip.

    Parameters
    ----------
    clip : Clip
        The manifest entry.
    units : ndarray
        Tracked units over the token, (T, 4).
    visual : ndarray
        Units and deltas, (T, 8).
    audio : ndarray
        MFCCs and deltas, (T_a, 22).
    face : bool
        A face was found.
    still : bool
        The mouth does not move.
    """

    clip: object
    units: np.ndarray  # (token_frames, 4)
    visual: np.ndarray  # (token_frames, 8)
    audio: np.ndarray  # (T_a, 22)
    face: bool
    still: bool


def _head_person(stimulus_set, cache: VisualCache):
    """The head's person model: from a still-head audio-only clip, else a synthetic clip."""
    from avhead.video import read_video

    order = [c for c in stimulus_set.clips if c.condition == "audio_only"] + [
        c for c in stimulus_set.clips if c.condition.startswith("synthetic")
    ]
    for clip in order:
        frames, _t, fps = read_video(clip.path)
        tracked = track_clip_frames(frames[:5], fps=fps)
        if bool(tracked["face"]):
            return tracked["person"]
        if clip.condition != "audio_only":
            break
    return None


def measure_clips(stimulus_set, *, cache: Path, settings: ObserverSettings, person_natural=None):
    """The visual and audio streams of every main clip (visual results cached).

    Parameters
    ----------
    stimulus_set : StimulusSet
        The set.
    cache : Path
        The observer's cache folder.
    settings : ObserverSettings
        Settings.
    person_natural : PersonModel or None, optional
        The talker's person model.

    Returns
    -------
    list of ClipStreams
        One per main clip.
    """
    from avhead._progress import progress
    from avhead.errors import AvheadError
    from avhead.video import read_audio

    vcache = VisualCache(cache)
    head = _head_person(stimulus_set, vcache)
    keys = {"natural": person_digest(person_natural), "head": person_digest(head)}
    out = []
    for clip in progress(stimulus_set.main, desc="observer: clips", unit="clip"):
        face = face_of(clip.condition)
        person = person_natural if face == "natural" else head
        tracked = vcache.measure(clip, person=person, person_key=keys[face])
        lead = int(clip.extra.get("lead_frames", 0))
        n_tok = int(clip.extra.get("token_frames", clip.n_frames - 2 * lead))
        units = np.asarray(tracked["units"])[lead : lead + n_tok]
        try:
            samples, rate = read_audio(clip.path)
        except AvheadError as exc:
            raise AnalysisError(f"cannot decode the sound of clip {clip.file}: {exc}") from exc
        mono = samples.mean(axis=1).astype(np.float64)
        a0 = round(lead / _fps(clip) * rate)
        a1 = round((lead + n_tok) / _fps(clip) * rate)
        audio = audio_stream(mono[a0:a1], sample_rate=rate)
        still = bool(np.all(units.std(axis=0) < settings.still_threshold))
        out.append(
            ClipStreams(clip, units, with_deltas(units), audio, bool(tracked["face"]), still)
        )
    return out


def _fps(clip) -> float:
    if clip.n_frames and math.isfinite(clip.duration_s) and clip.duration_s > 0:
        return clip.n_frames / clip.duration_s
    return 25.0


def score_clips(observer: FittedObserver, streams: Sequence[ClipStreams]):
    """Per-trial rows: posteriors (fused, visual-only, audio-only) and decisions.

    Parameters
    ----------
    observer : FittedObserver
        The trained observer.
    streams : sequence of ClipStreams
        The clips.

    Returns
    -------
    DataFrame
        One row per clip.
    """
    import pandas as pd

    rows = []
    for s in streams:
        fused, sv, sa = observer.scores(s.visual, s.audio, float(s.clip.snr_db), still=s.still)
        post, vpost, apost = _softmax(fused), _softmax(sv), _softmax(sa)
        labels = observer.labels
        # visual-only: among equally best labels (all of them for a still mouth) each gets an
        # equal share, so a still mouth scores exactly chance
        v_best = [labels[i] for i in np.flatnonzero(vpost >= vpost.max() * (1 - 1e-9))]
        row = {
            "clip": s.clip.id,
            "condition": s.clip.condition,
            "snr_db": float(s.clip.snr_db),
            "label": s.clip.label,
            "token": s.clip.token,
            "decision": labels[int(np.argmax(post))],
            "visual_decision": v_best[0] if len(v_best) == 1 else "",
            "visual_best": " ".join(v_best),
            "visual_credit": (s.clip.label in v_best) / len(v_best),
            "audio_decision": labels[int(np.argmax(apost))],
            "still_mouth": s.still,
            "face_found": s.face,
            "lambda": observer.lambdas[observer._snr(float(s.clip.snr_db))],
        }
        row.update({f"p_{lab}": float(p) for lab, p in zip(labels, post, strict=True)})
        row.update({f"pv_{lab}": float(p) for lab, p in zip(labels, vpost, strict=True)})
        row.update({f"pa_{lab}": float(p) for lab, p in zip(labels, apost, strict=True)})
        rows.append(row)
    return pd.DataFrame(rows)
