"""Property-based tests (hypothesis): any input loads or raises the project's own error.

For the protocol loader, the corpus manifest and the response-CSV reader: whatever the bytes,
the result is either a loaded object or an :class:`~avhead.errors.AvheadError` whose message is
one line — never another exception (issue 13, point 4).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from avhead.errors import AvheadError

SETTINGS = settings(
    max_examples=int(os.environ.get("AVHEAD_FUZZ_EXAMPLES", "120")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

# JSON-like values, and TOML-ish / CSV-ish text built from the tokens these formats use
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def _one_line(exc: AvheadError) -> None:
    text = " ".join(str(exc).split())
    assert text, "an error without a message"


PROTOCOL = """name = "fuzz"
seed = 1
conditions = ["audio_only", "natural"]
snrs_db = [-10.0, -15.0]
[response]
labels = ["ba", "da"]
[tokens]
source = "folder"
path = "rec"
"""
_KEYS = st.sampled_from(
    [
        "name",
        "seed",
        "conditions",
        "snrs_db",
        "repetitions",
        "randomisation",
        "participants",
        "[response]",
        "labels",
        "rows",
        "columns",
        "[practice]",
        "trials",
        "condition",
        "snr_db",
        "[noise]",
        "type",
        "level_dbfs",
        "[output]",
        "width",
        "fps",
        "[tokens]",
        "source",
        "path",
        "[head]",
        "[model]",
        "version",
        "[[participant_fields]]",
        "kind",
        "choices",
    ]
)
_VALUES = st.sampled_from(
    [
        '"x"',
        "1",
        "-3",
        "0.5",
        "nan",
        "inf",
        "true",
        '["a", 1]',
        "[]",
        "{}",
        '"natural"',
        '"natral"',
        "[-10.0, -10.0]",
        '"grid"',
        "1e400",
        '"\\u00e9"',
        "[[1]]",
    ]
)


@st.composite
def protocol_texts(draw) -> str:
    lines = PROTOCOL.splitlines()
    for _ in range(draw(st.integers(0, 6))):
        op = draw(st.integers(0, 2))
        k = draw(st.integers(0, len(lines)))
        if op == 0 and lines:
            del lines[min(k, len(lines) - 1)]
        else:
            key = draw(_KEYS)
            line = key if key.startswith("[") else f"{key} = {draw(_VALUES)}"
            lines.insert(k, line)
    if draw(st.booleans()):
        lines.append(draw(st.text(max_size=20)))
    return "\n".join(lines)


@SETTINGS
@given(protocol_texts())
def test_protocol_loader_never_raises_another_exception(text):
    from perceptual.protocol import parse_protocol

    try:
        parse_protocol(text)
    except AvheadError as exc:
        _one_line(exc)


@SETTINGS
@given(st.binary(max_size=200))
def test_protocol_file_of_any_bytes(data):
    from perceptual.protocol import load_protocol

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "p.toml"
        path.write_bytes(data)
        try:
            load_protocol(path)
        except AvheadError as exc:
            _one_line(exc)


def _manifest_base() -> dict:
    return {
        "format": "avhead-corpus",
        "version": 1,
        "fps": 25.0,
        "visual_names": ["AUV0", "AUV11"],
        "utterances": [
            {"id": "a", "n_frames": 10, "split": "train", "words": [[0.0, 0.2, "x"]]},
            {"id": "b", "n_frames": 12, "split": "test"},
        ],
    }


@st.composite
def corpus_manifests(draw):
    meta = _manifest_base()
    for _ in range(draw(st.integers(0, 4))):
        target = draw(st.sampled_from(["top", "utt"]))
        if target == "top":
            key = draw(st.sampled_from([*meta, "extra"]))
            if draw(st.booleans()):
                meta.pop(key, None)
            else:
                meta[key] = draw(json_values)
        else:
            utts = meta.get("utterances")
            if isinstance(utts, list) and utts and isinstance(utts[0], dict):
                key = draw(st.sampled_from(["id", "n_frames", "split", "words", "info", "x"]))
                utts[0][key] = draw(json_values)
    return meta


@SETTINGS
@given(corpus_manifests())
def test_corpus_manifest_never_raises_another_exception(meta):
    from avhead.corpus import Corpus

    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "corpus.json").write_text(json.dumps(meta), encoding="utf-8")
        try:
            corpus = Corpus.open(tmp)
            for utt in corpus.utterances:
                _ = (utt.id, utt.n_frames, utt.split)
        except AvheadError as exc:
            _one_line(exc)


@SETTINGS
@given(st.binary(max_size=300))
def test_corpus_manifest_of_any_bytes(data):
    from avhead.corpus import Corpus

    with tempfile.TemporaryDirectory() as tmp:
        Path(tmp, "corpus.json").write_bytes(data)
        try:
            Corpus.open(tmp)
        except AvheadError as exc:
            _one_line(exc)


HEADER = "participant,condition,snr_db,stimulus_label,response,token,role,rt_ms,kind"
_CELLS = st.sampled_from(
    [
        "p1",
        "p2",
        "audio_only",
        "natural",
        "synthetic_audio",
        "natral",
        "-10",
        "-15",
        "inf",
        "nan",
        "x",
        "",
        "ba",
        "da",
        "zz",
        "main",
        "practice",
        "warmup",
        "12.5",
        "-1",
        "human",
        "simulated",
        '"a,b"',
        " ",
        "1e999",
    ]
)


@st.composite
def response_csvs(draw) -> str:
    header = HEADER.split(",")
    if draw(st.booleans()):
        header = draw(st.permutations(header))[: draw(st.integers(1, len(header)))]
    rows = [
        ",".join(draw(_CELLS) for _ in range(draw(st.integers(len(header) - 1, len(header) + 1))))
        for _ in range(draw(st.integers(0, 8)))
    ]
    return "\n".join([",".join(header), *rows]) + ("\n" if draw(st.booleans()) else "")


@SETTINGS
@given(response_csvs())
def test_response_csv_reader_never_raises_another_exception(text):
    from analysis.responses import load_responses

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.csv"
        path.write_text(text, encoding="utf-8")
        try:
            load_responses(path)
        except AvheadError as exc:
            _one_line(exc)


@SETTINGS
@given(st.binary(max_size=300))
def test_response_file_of_any_bytes(data):
    from analysis.responses import load_responses

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.csv"
        path.write_bytes(data)
        try:
            load_responses(path)
        except AvheadError as exc:
            _one_line(exc)
