"""Response labels and their phonetic features (consonant, vowel, voicing, place, manner, viseme).

The tables are data, in ``perceptual/data/phonetics.toml``; this module only reads them. A response
label is ASCII: a consonant id followed by an optional vowel id (``"ba"``, ``"shi"``), or a bare
consonant id (``"j"``, the spoken letter J of the GRID-letters protocol). Labels are split by the
longest consonant prefix whose remainder is a known vowel (or empty): ``"shi"`` is ``sh`` + ``i``.
Labels that do not split (a protocol with whole words, say) are still valid responses: they are
scored as whole labels, and the consonant analyses report that they do not apply.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from types import MappingProxyType

from perceptual.errors import VocabularyError

__all__ = [
    "PhoneticTable",
    "LabelSet",
    "phonetic_table",
    "named_label_set",
    "label_set_names",
    "FEATURES",
]

#: The consonant features the confusion analysis reports, in order.
FEATURES: tuple[str, ...] = ("voicing", "place", "manner", "viseme")


@dataclass(frozen=True)
class PhoneticTable:
    """The contents of ``phonetics.toml``.

    Parameters
    ----------
    features : Mapping[str, tuple of str]
        Feature name -> its values, in display order.
    consonants : Mapping[str, Mapping[str, str]]
        Consonant id -> mapping feature -> value (and ``"ipa"``).
    vowels : Mapping[str, Mapping[str, str]]
        Vowel id -> mapping with ``"ipa"``.
    response_sets : Mapping[str, Mapping[str, object]]
        Name -> raw table of a named response set.
    """

    features: Mapping[str, tuple[str, ...]]
    consonants: Mapping[str, Mapping[str, str]]
    vowels: Mapping[str, Mapping[str, str]]
    response_sets: Mapping[str, Mapping[str, object]]

    def split(self, label: str) -> tuple[str | None, str | None]:
        """Split ``label`` into (consonant, vowel); (None, None) when it does not split.

        A bare consonant gives (consonant, None).
        """
        for n in range(len(label), 0, -1):
            head, rest = label[:n], label[n:]
            if head in self.consonants and (rest == "" or rest in self.vowels):
                return head, (rest or None)
        return None, None

    def ipa(self, label: str) -> str:
        """IPA rendering of a label (``"shi"`` -> ``"ʃi"``), or the label if it does not split."""
        consonant, vowel = self.split(label)
        if consonant is None:
            return label
        text = self.consonants[consonant]["ipa"]
        if vowel is not None:
            text += self.vowels[vowel]["ipa"]
        return text


def _freeze(mapping: Mapping) -> Mapping:
    return MappingProxyType(dict(mapping))


def _parse_table(data: Mapping[str, object], source: str) -> PhoneticTable:
    if data.get("format") != "avhead-phonetics" or data.get("version") != 1:
        raise VocabularyError(
            f"{source}: expected format 'avhead-phonetics' version 1, "
            f"got {data.get('format')!r} version {data.get('version')!r}"
        )
    features = {name: tuple(values) for name, values in dict(data.get("features", {})).items()}
    for name in FEATURES:
        if name not in features:
            raise VocabularyError(f"{source}: [features] lacks {name!r}")
    consonants = {}
    for cid, entry in dict(data.get("consonants", {})).items():
        for name, values in features.items():
            value = entry.get(name)
            if value not in values:
                raise VocabularyError(
                    f"{source}: consonant {cid!r} has {name} = {value!r}, expected one of "
                    f"{', '.join(values)}"
                )
        if "ipa" not in entry:
            raise VocabularyError(f"{source}: consonant {cid!r} has no 'ipa'")
        consonants[cid] = _freeze(entry)
    vowels = {}
    for vid, entry in dict(data.get("vowels", {})).items():
        if "ipa" not in entry:
            raise VocabularyError(f"{source}: vowel {vid!r} has no 'ipa'")
        vowels[vid] = _freeze(entry)
    return PhoneticTable(
        features=_freeze(features),
        consonants=_freeze(consonants),
        vowels=_freeze(vowels),
        response_sets=_freeze(
            {k: _freeze(v) for k, v in dict(data.get("response_sets", {})).items()}
        ),
    )


@functools.cache
def phonetic_table() -> PhoneticTable:
    """The packaged phonetic table (read once)."""
    ref = resources.files("perceptual") / "data" / "phonetics.toml"
    return _parse_table(
        tomllib.loads(ref.read_text(encoding="utf-8")), "perceptual/data/phonetics.toml"
    )


@dataclass(frozen=True)
class LabelSet:
    """The closed set of response labels of an experiment, with each label's consonant and vowel.

    Build one with :meth:`from_labels` (e.g. from a protocol's response labels) or
    :func:`named_label_set`.

    Parameters
    ----------
    labels : tuple of str
        The response labels, in order.
    consonant : Mapping[str, str or None]
        Label -> its consonant id, None when the label does not split.
    vowel : Mapping[str, str or None]
        Label -> its vowel id, None for a bare consonant or a label that does not split.
    name : str, optional
        Name of the set (``"cv27"``...); empty when unnamed.
    """

    labels: tuple[str, ...]
    consonant: Mapping[str, str | None] = field(repr=False)
    vowel: Mapping[str, str | None] = field(repr=False)
    name: str = ""

    @classmethod
    def from_labels(
        cls, labels: Iterable[str], *, name: str = "", table: PhoneticTable | None = None
    ) -> LabelSet:
        table = table or phonetic_table()
        labels = tuple(str(x) for x in labels)
        if not labels:
            raise VocabularyError(f"response set {name or '(unnamed)'}: no labels")
        seen: set[str] = set()
        for label in labels:
            if label in seen:
                raise VocabularyError(
                    f"response set {name or '(unnamed)'}: label {label!r} appears twice"
                )
            seen.add(label)
        splits = {label: table.split(label) for label in labels}
        return cls(
            labels=labels,
            consonant=_freeze({k: v[0] for k, v in splits.items()}),
            vowel=_freeze({k: v[1] for k, v in splits.items()}),
            name=name,
        )

    def __contains__(self, label: object) -> bool:
        return label in self.consonant

    @property
    def splits(self) -> bool:
        """True when every label has a consonant (consonant analyses apply)."""
        return all(c is not None for c in self.consonant.values())

    @property
    def has_vowels(self) -> bool:
        """True when the labels carry vowels (syllable and consonant scoring then differ)."""
        return any(v is not None for v in self.vowel.values())

    @property
    def consonants(self) -> tuple[str, ...]:
        """The distinct consonants, in label order."""
        return tuple(dict.fromkeys(c for c in self.consonant.values() if c is not None))

    @property
    def vowels(self) -> tuple[str, ...]:
        """The distinct vowels, in label order."""
        return tuple(dict.fromkeys(v for v in self.vowel.values() if v is not None))

    def feature_of(self, feature: str, *, table: PhoneticTable | None = None) -> dict[str, str]:
        """Mapping consonant -> value of ``feature`` for this set's consonants."""
        table = table or phonetic_table()
        if feature not in table.features:
            raise VocabularyError(
                f"unknown phonetic feature {feature!r}; expected one of {', '.join(table.features)}"
            )
        return {c: table.consonants[c][feature] for c in self.consonants}


def label_set_names() -> tuple[str, ...]:
    """Names of the packaged response sets (``cv27``, ``grid-letters``...).

    Returns
    -------
    tuple of str
        The set names, as in ``phonetics.toml``.
    """
    return tuple(phonetic_table().response_sets)


def named_label_set(name: str) -> LabelSet:
    """A packaged response set by name: ``named_label_set("cv27")`` is the paper's 27 syllables.

    Parameters
    ----------
    name : str
        Name of a packaged response set (one of :func:`label_set_names`).

    Returns
    -------
    LabelSet
        The set, named ``name``.

    Raises
    ------
    VocabularyError
        If ``name`` is not a packaged response set.
    """
    table = phonetic_table()
    try:
        spec = table.response_sets[name]
    except KeyError:
        raise VocabularyError(
            f"unknown response set {name!r}; expected one of {', '.join(table.response_sets)} "
            "or a comma-separated list of labels"
        ) from None
    if "labels" in spec:
        labels: Sequence[str] = list(spec["labels"])  # type: ignore[arg-type]
    else:
        labels = [c + v for c in spec["consonants"] for v in spec["vowels"]]  # type: ignore[union-attr]
    return LabelSet.from_labels(labels, name=name, table=table)
