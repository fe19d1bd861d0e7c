import pytest

from perceptual.errors import VocabularyError
from perceptual.phonetics import (
    FEATURES,
    LabelSet,
    _parse_table,
    label_set_names,
    named_label_set,
    phonetic_table,
)


@pytest.mark.parametrize(
    ("label", "expected"),
    [
        ("ba", ("b", "a")),
        ("shi", ("sh", "i")),
        ("su", ("s", "u")),
        ("j", ("j", None)),
        ("thi", ("th", "i")),
        ("hello", (None, None)),
        ("bx", (None, None)),
    ],
)
def test_split(label, expected):
    assert phonetic_table().split(label) == expected


def test_ipa():
    table = phonetic_table()
    assert table.ipa("shi") == "ʃi"
    assert table.ipa("j") == "dʒ"
    assert table.ipa("word") == "word"


def test_every_consonant_has_every_feature():
    table = phonetic_table()
    for cid, entry in table.consonants.items():
        for feature in FEATURES:
            assert entry[feature] in table.features[feature], (cid, feature)


def test_paper_set():
    cv27 = named_label_set("cv27")
    assert len(cv27.labels) == 27
    assert cv27.splits and cv27.has_vowels
    assert cv27.consonants == ("b", "d", "f", "k", "m", "p", "s", "t", "sh")
    assert cv27.vowels == ("a", "i", "u")
    assert cv27.consonant["shu"] == "sh" and cv27.vowel["shu"] == "u"
    assert cv27.feature_of("viseme")["p"] == "bilabial"
    assert cv27.feature_of("voicing")["m"] == "voiced"


def test_grid_letters_set():
    letters = named_label_set("grid-letters")
    assert letters.labels == ("b", "d", "f", "j", "k", "m", "p", "s", "t")
    assert letters.splits and not letters.has_vowels
    assert letters.feature_of("manner")["j"] == "affricate"


def test_names():
    assert {"cv27", "grid-letters"} <= set(label_set_names())


def test_plain_words_do_not_split():
    words = LabelSet.from_labels(["yes", "hello"])
    assert not words.splits
    assert words.consonants == ()


def test_unknown_set():
    with pytest.raises(VocabularyError, match="unknown response set 'cv99'"):
        named_label_set("cv99")


def test_duplicate_label():
    with pytest.raises(VocabularyError, match="label 'ba' appears twice"):
        LabelSet.from_labels(["ba", "da", "ba"], name="x")


def test_empty_label_set():
    with pytest.raises(VocabularyError, match="no labels"):
        LabelSet.from_labels([])


def test_unknown_feature():
    with pytest.raises(VocabularyError, match="unknown phonetic feature 'height'"):
        named_label_set("cv27").feature_of("height")


def test_table_format_checked():
    with pytest.raises(VocabularyError, match="expected format 'avhead-phonetics' version 1"):
        _parse_table({"format": "other", "version": 1}, "x.toml")


def test_table_values_checked():
    data = {
        "format": "avhead-phonetics",
        "version": 1,
        "features": {f: ["a", "b"] for f in FEATURES},
        "consonants": {
            "q": {"ipa": "q", "voicing": "a", "place": "a", "manner": "z", "viseme": "a"}
        },
    }
    with pytest.raises(VocabularyError, match="consonant 'q' has manner = 'z'"):
        _parse_table(data, "x.toml")


def test_table_needs_every_feature():
    data = {"format": "avhead-phonetics", "version": 1, "features": {"voicing": ["a"]}}
    with pytest.raises(VocabularyError, match=r"\[features\] lacks 'place'"):
        _parse_table(data, "x.toml")
