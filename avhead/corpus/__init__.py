"""Audio-visual corpora: the on-disk format (:mod:`avhead.corpus.format`) and builders."""

from avhead.corpus.format import (
    CORPUS_FORMAT,
    CORPUS_VERSION,
    DEFAULT_VISUAL_NAMES,
    MANIFEST_NAME,
    Corpus,
    CorpusWriter,
    Utterance,
    VisualTrack,
    Word,
)

__all__ = [
    "CORPUS_FORMAT",
    "CORPUS_VERSION",
    "DEFAULT_VISUAL_NAMES",
    "MANIFEST_NAME",
    "Corpus",
    "CorpusWriter",
    "Utterance",
    "VisualTrack",
    "Word",
]
