"""The synthetic conditions' link to the synthesis pipeline (avhead.model, tracking, rendering).

The generator imports this module only for protocols whose conditions need a model or a head.
:func:`check_available` says, before anything is rendered, which parts of the pipeline a
protocol needs and this installation lacks.
"""

from __future__ import annotations

import contextlib
import importlib.util

from perceptual.errors import StimulusError

__all__ = ["NEEDED_MODULES", "check_available"]

#: what each need requires: (module, what it provides)
NEEDED_MODULES: dict[str, tuple[tuple[str, str], ...]] = {
    "model": (("avhead.model", "the AV-HMM and HMM inversion"),),
    "tracking": (("avhead.tracking", "the Candide-3 face tracker"),),
    "head": (
        ("avhead.face.head", "head loading"),
        ("avhead.retarget", "Candide-3 to head retargeting"),
        ("avhead.face.render", "the head renderer"),
    ),
}


def _needs(protocol) -> list[str]:
    needs = []
    if "synthetic_audio" in protocol.conditions:
        needs.append("model")
    if "synthetic_true" in protocol.conditions:
        needs.append("tracking")
    if protocol.needs_head:
        needs.append("head")
    return needs


def check_available(protocol) -> None:
    """Raise :class:`StimulusError` naming the pipeline parts the protocol needs but lacks."""
    missing = []
    for need in _needs(protocol):
        for module, what in NEEDED_MODULES[need]:
            if importlib.util.find_spec(module) is None:
                missing.append(f"{module} ({what})")
    if missing:
        users = [c for c in protocol.conditions if c.startswith("synthetic")]
        if protocol.audio_only_show == "still_head" and "audio_only" in protocol.conditions:
            users.append('audio_only with show = "still_head"')
        raise StimulusError(
            f"protocol {protocol.name}: {', '.join(users)} need parts of the synthesis "
            f"pipeline this installation lacks: {', '.join(missing)}"
        )


def model_training_set(model_path):
    """The utterances a model file records as its training data (``None`` if it records none).

    ``avhead.training`` stores them in the model's metadata: ``utterances`` (ids) and
    ``corpus`` (the corpus folder, whose manifest gives each utterance's source clip).
    """
    from pathlib import Path

    from avhead.errors import AvheadError
    from avhead.model import load_model
    from perceptual.tokens import TrainingSet

    try:
        model = load_model(model_path)
    except AvheadError as exc:
        raise StimulusError(f"cannot read the AV-HMM {model_path}: {exc}") from exc
    ids = model.metadata.get("utterances")
    if not ids:
        return None
    ids = [str(i) for i in ids]
    sources = {Path(i).stem for i in ids}
    corpus = model.metadata.get("corpus")
    if corpus and (Path(corpus) / "corpus.json").is_file():
        from avhead.corpus.format import Corpus

        # An unreadable corpus is no error here: the ids alone still identify the utterances.
        with contextlib.suppress(AvheadError):
            opened = Corpus.open(corpus)
            wanted = set(ids)
            sources |= {
                Path(u.source).stem for u in opened.utterances if u.id in wanted and u.source
            }
    return TrainingSet(
        ids=frozenset(ids),
        sources=frozenset(sources),
        origin=f"the {len(ids)} training utterances recorded in {model_path}",
    )


# --------------------------------------------------------------------------------------------
# Where the synthetic conditions' mouth parameters come from
# --------------------------------------------------------------------------------------------

_MODELS: dict = {}
_CORPORA: dict = {}


def _model(path):
    """The AV-HMM, loaded once per process."""
    from avhead.model import load_model

    key = str(path)
    if key not in _MODELS:
        _MODELS[key] = load_model(path)
    return _MODELS[key]


def visual_names(ctx) -> tuple[str, ...]:
    """The mouth parameters both synthetic conditions use: the model's, else the default four."""
    if ctx.model_path is not None:
        return tuple(_model(ctx.model_path).visual_names)
    from avhead.corpus.format import DEFAULT_VISUAL_NAMES

    return tuple(DEFAULT_VISUAL_NAMES)


def audio_parameters(ctx):
    """HMM inversion of the clean source audio: shape (token_frames, n_visual).

    The inversion runs over the whole source utterance (the GRID sentence, the recording), at
    the source frame rate, and the rows of the frames the natural condition shows are kept: the
    three visual conditions then show the same stretch of the same utterance, with the same
    coarticulation, and the HMM's state inference is not cut short at the token's edges.
    """
    from avhead.errors import AvheadError
    from avhead.video import probe, read_audio

    model = _model(ctx.model_path)
    token = ctx.plan.token
    try:
        audio, rate = read_audio(token.video)
        n_src = probe(token.video).n_frames
    except AvheadError as exc:
        raise StimulusError(f"token {token.id}: {exc}") from exc
    estimate = model.visual_from_audio(
        audio.mean(axis=1),
        sample_rate=rate,
        fps=ctx.media.source_fps,
        n_frames=max(n_src, int(ctx.media.source_frames.max()) + 1),
    )
    return estimate[ctx.media.source_frames]


def _corpus_track(ctx, names):
    """Tracked parameters of the token's source clip from the protocol's corpus, if it has it."""
    from pathlib import Path

    from avhead.corpus.format import Corpus
    from avhead.errors import CorpusError

    spec = ctx.protocol.tokens
    if spec is not None and spec.corpus:
        root = ctx.protocol.resolve_path(spec.corpus)
    elif ctx.model_path is not None and _model(ctx.model_path).metadata.get("corpus"):
        # the corpus the model was trained on holds the same tracking for held-out clips too
        root = Path(_model(ctx.model_path).metadata["corpus"])
        if not (root / "corpus.json").is_file():
            return None
    else:
        return None
    key = str(root)
    if key not in _CORPORA:
        try:
            _CORPORA[key] = Corpus.open(root)
        except CorpusError as exc:
            raise StimulusError(f"cannot read the corpus {root}: {exc}") from exc
    corpus = _CORPORA[key]
    token = ctx.plan.token
    for utt in corpus.utterances:
        if utt.id == token.utterance or (utt.source and Path(utt.source).stem == token.video.stem):
            missing = [n for n in names if n not in corpus.visual_names]
            if missing:
                raise StimulusError(
                    f"corpus {root} has no visual parameters {missing} "
                    f"(it has {', '.join(corpus.visual_names)})"
                )
            track = utt.load_visual().visual
            cols = [corpus.visual_names.index(n) for n in names]
            return track[:, cols], corpus.fps
    return None


def tracked_parameters(ctx):
    """The mouth parameters tracked on the original video: shape (token_frames, n_visual).

    Taken from the protocol's corpus (``[tokens] corpus``), else from the corpus the model
    records it was trained on, when that corpus holds the token's clip (the same tracking, with
    the same neutral, as the model's training data); else by tracking the source clip with
    :func:`avhead.tracking.track_video` (its neutral is then the clip's first frame). The rows
    follow the frames the natural condition shows.
    """
    import numpy as np

    names = visual_names(ctx)
    found = _corpus_track(ctx, names)
    if found is None:
        from avhead.errors import TrackingError
        from avhead.tracking import track_video

        try:
            result = track_video(ctx.plan.token.video)
        except TrackingError as exc:
            raise StimulusError(f"token {ctx.plan.token.id}: {exc}") from exc
        track, fps = result.visual(names), result.fps
    else:
        track, fps = found
    # source frame indices of the token's frames (at the source rate); convert if the
    # corpus was tracked at another rate than the source video's
    src = ctx.media.source_frames
    src_fps = ctx.media.source_fps
    rows = np.clip(np.round(src / src_fps * fps).astype(int), 0, track.shape[0] - 1)
    return track[rows]


# --------------------------------------------------------------------------------------------
# The head: fingerprint, renderer, frames
# --------------------------------------------------------------------------------------------

_HEADS: dict = {}


def head_fingerprint(protocol, head_name: str) -> str:
    """SHA-256 over the head file (and texture) and the calibration file, if any."""
    import hashlib

    from avhead.errors import AvheadError
    from avhead.face.head import resolve_head
    from perceptual.stimulus_set import sha256_file

    try:
        path, options = resolve_head(head_name)
    except AvheadError as exc:
        raise StimulusError(f"protocol {protocol.name}: head {head_name!r}: {exc}") from exc
    parts = [sha256_file(path), f"fill={protocol.head.fill}"]
    if protocol.head.drive:
        parts.append(f"drive={protocol.head.drive}")
    if options.get("texture"):
        parts.append(sha256_file(options["texture"]))
    if protocol.head.texture:
        texture = protocol.resolve_path(protocol.head.texture)
        if not texture.is_file():
            raise StimulusError(f"head texture {texture} does not exist ([head] texture)")
        parts.append("texture=" + sha256_file(texture))
    if protocol.head.calibration:
        cal = protocol.resolve_path(protocol.head.calibration)
        if not cal.is_file():
            raise StimulusError(f"head calibration {cal} does not exist ([head] calibration)")
        parts.append(sha256_file(cal))
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


def talking_head(ctx):
    """The head renderer for this protocol's head and size, made once per process."""
    from avhead.errors import AvheadError
    from avhead.face.animation import TalkingHead, get_rig
    from avhead.face.render import face_camera

    cal = ctx.protocol.head.calibration
    fill = ctx.protocol.head.fill
    tex = ctx.protocol.head.texture
    drive = ctx.protocol.head.drive or None
    key = (ctx.head, cal, ctx.size, fill, drive, tex)
    if key not in _HEADS:
        try:
            rig = get_rig(
                ctx.head,
                calibration=ctx.protocol.resolve_path(cal) if cal else None,
                texture=ctx.protocol.resolve_path(tex) if tex else None,
            )
            w, h = ctx.size
            camera = face_camera(rig.calibration, rig.candide, aspect=w / h, fill=fill)
            _HEADS[key] = TalkingHead(rig, size=ctx.size, camera=camera, drive=drive)
        except AvheadError as exc:
            raise StimulusError(f"cannot set up the head {ctx.head!r}: {exc}") from exc
    return _HEADS[key]


def still_head_frame(ctx):
    """The neutral head, one frame ``(height, width, 3)``."""
    return talking_head(ctx).still()


def _render(ctx, params):
    import numpy as np

    if getattr(ctx, "degrade", ""):
        from perceptual.degrade import degrade_parameters

        params = degrade_parameters(
            params, kind=ctx.degrade, names=visual_names(ctx), fps=ctx.protocol.output.fps
        )

    frames = list(talking_head(ctx).frames(params, names=visual_names(ctx)))
    return np.stack(frames)


def synthetic_from_audio(ctx):
    """Frames of the head driven by HMM inversion of the clean token audio."""
    params = audio_parameters(ctx)
    ctx.info["synthetic_audio"] = {"visual_names": list(visual_names(ctx))}
    return _render(ctx, params)


def synthetic_from_tracking(ctx):
    """Frames of the head driven by the mouth parameters tracked on the original video."""
    params = tracked_parameters(ctx)
    ctx.info["synthetic_true"] = {"visual_names": list(visual_names(ctx))}
    return _render(ctx, params)
