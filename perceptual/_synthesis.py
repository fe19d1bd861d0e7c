"""The synthetic conditions' link to the synthesis pipeline (avhead.model, tracking, rendering).

The generator imports this module only for protocols whose conditions need a model or a head.
:func:`check_available` says, before anything is rendered, which parts of the pipeline a
protocol needs and this installation lacks.
"""

from __future__ import annotations

import importlib.util

from avhead.errors import StimulusError

__all__ = ["NEEDED_MODULES", "check_available"]

#: what each need requires: (module, what it provides)
NEEDED_MODULES: dict[str, tuple[tuple[str, str], ...]] = {
    "model": (("avhead.model", "the AV-HMM and HMM inversion"),),
    "tracking": (("avhead.tracking", "the Candide-3 face tracker"),),
    "head": (
        ("avhead.head", "head loading"),
        ("avhead.retarget", "Candide-3 to head retargeting"),
        ("avhead.render", "the head renderer"),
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

    from avhead.model import load_model

    from avhead.errors import AvheadError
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

        try:
            opened = Corpus.open(corpus)
            wanted = set(ids)
            sources |= {
                Path(u.source).stem for u in opened.utterances if u.id in wanted and u.source
            }
        except AvheadError:
            pass  # the ids alone still identify the utterances
    return TrainingSet(
        ids=frozenset(ids),
        sources=frozenset(sources),
        origin=f"the {len(ids)} training utterances recorded in {model_path}",
    )
