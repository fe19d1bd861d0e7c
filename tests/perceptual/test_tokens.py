"""Token sources and the training-overlap check (perceptual.tokens)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from perceptual.errors import StimulusError
from perceptual.protocol import parse_protocol
from perceptual.tokens import (
    Token,
    TrainingSet,
    check_unseen,
    exclude_training,
    folder_tokens,
    grid_tokens,
    load_token_audio,
    load_token_media,
    select_per_label,
    tokens_from_protocol,
)

from ._media import FPS, RATE, recordings_folder, write_recording


def test_folder_tokens_by_filename(tmp_path):
    folder = recordings_folder(tmp_path / "rec")
    (folder / "notes.txt").write_text("ignored")
    toks = folder_tokens(folder, labels=["ba", "da"])
    assert [t.id for t in toks] == ["ba_01", "ba_02", "da_01", "da_02"]
    assert [t.label for t in toks] == ["ba", "ba", "da", "da"]
    assert toks[0].start_s is None and toks[0].utterance == "ba_01"


def test_folder_tokens_bad(tmp_path):
    folder = recordings_folder(tmp_path / "rec")
    with pytest.raises(
        StimulusError, match=r"2 recordings in .* no valid label.*da_01.mp4 -> 'da'"
    ):
        folder_tokens(folder, labels=["ba"])
    with pytest.raises(StimulusError, match=r"does not exist"):
        folder_tokens(tmp_path / "none", labels=["ba"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(StimulusError, match=r"holds no recordings"):
        folder_tokens(tmp_path / "empty", labels=["ba"])
    with pytest.raises(StimulusError, match=r"needs a CSV"):
        folder_tokens(folder, labels=["ba"], labelling="csv")


def test_folder_tokens_by_csv(tmp_path):
    folder = recordings_folder(tmp_path / "rec")
    table = tmp_path / "labels.csv"
    table.write_text("file,label,start_s,end_s\nba_01.mp4,ba,0.04,0.4\nda_02.mp4,da,,\n")
    toks = folder_tokens(folder, labels=["ba", "da"], labelling="csv", csv_path=table)
    assert [(t.id, t.label, t.start_s, t.end_s) for t in toks] == [
        ("ba_01:0.04-0.4", "ba", 0.04, 0.4),
        ("da_02", "da", None, None),
    ]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("file,lab\nba_01.mp4,ba\n", r"expected a header with columns file,label"),
        ("file,label\nba_01.mp4,zz\n", r"line 2: label 'zz' is not a response label"),
        ("file,label\nnone.mp4,ba\n", r"line 2: recording .*none.mp4 does not exist"),
        ("file,label,start_s,end_s\nba_01.mp4,ba,x,1\n", r"line 2: expected a number"),
        ("file,label,start_s,end_s\nba_01.mp4,ba,0.5,0.2\n", r"expected 0 <= start_s < end_s"),
        ("file,label\nba_01.mp4,ba\nba_01.mp4,ba\n", r"line 3: token 'ba_01' is listed twice"),
    ],
)
def test_csv_bad(tmp_path, text, match):
    folder = recordings_folder(tmp_path / "rec", labels=("ba",), per_label=1)
    table = tmp_path / "labels.csv"
    table.write_text(text)
    with pytest.raises(StimulusError, match=match):
        folder_tokens(folder, labels=["ba", "da"], labelling="csv", csv_path=table)
    with pytest.raises(StimulusError, match=r"does not exist"):
        folder_tokens(folder, labels=["ba"], labelling="csv", csv_path=tmp_path / "no.csv")


def test_load_token_media_and_audio(tmp_path):
    path = write_recording(tmp_path / "ba_01.mp4", n_frames=15)
    tok = Token(id="ba_01", label="ba", video=path, utterance="ba_01")
    m = load_token_media(tok, fps=FPS, sample_rate=RATE)
    assert m.n_frames == 15 and m.audio.size == round(15 / FPS * RATE)
    np.testing.assert_array_equal(m.source_frames, np.arange(15))
    assert abs(m.audio[0]) < 1e-3 and abs(m.audio[-1]) < 1e-3  # edge fades
    np.testing.assert_array_equal(load_token_audio(tok, fps=FPS, sample_rate=RATE), m.audio)
    # a segment, at another frame rate and sample rate
    cut = Token(id="x", label="ba", video=path, utterance="ba_01", start_s=0.2, end_s=0.4)
    m2 = load_token_media(cut, fps=50.0, sample_rate=8000)
    assert m2.n_frames == 10 and m2.audio.size == 1600
    np.testing.assert_array_equal(m2.source_frames, [5, 5, 6, 6, 7, 7, 8, 8, 9, 9])
    np.testing.assert_array_equal(m2.frames[2], m.frames[6])
    bad = Token(id="y", label="ba", video=path, utterance="ba_01", start_s=5.0, end_s=6.0)
    with pytest.raises(StimulusError, match=r"token y: the segment .* holds no frame"):
        load_token_media(bad, fps=FPS, sample_rate=RATE)
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"not a video")
    with pytest.raises(StimulusError, match=r"token z: cannot open"):
        load_token_media(Token("z", "ba", broken, "z"), fps=FPS, sample_rate=RATE)


def _tokens():
    return [
        Token(id=f"{u}:b", label="b", video=__import__("pathlib").Path(f"/g/{u}.mpg"), utterance=u)
        for u in ("bbaf2n", "bgab3s", "lwib9a")
    ]


def test_training_overlap_named():
    training = TrainingSet.from_ids(["s1_bbaf2n", "pgwx1a"], origin="model m.avhmm")
    toks = _tokens()
    with pytest.raises(
        StimulusError,
        match=r"1 tokens come from 1 utterances the AV-HMM was trained on "
        r"\(model m.avhmm\): bbaf2n",
    ):
        check_unseen(toks, training)
    keep, drop = exclude_training(toks, training)
    assert [t.utterance for t in drop] == ["bbaf2n"] and len(keep) == 2
    check_unseen(keep, training)  # no error
    by_source = TrainingSet(ids=frozenset({"u1"}), sources=frozenset({"lwib9a"}), origin="c")
    assert [t.utterance for t in exclude_training(toks, by_source)[1]] == ["lwib9a"]


def test_training_from_corpus(tmp_path):
    from avhead.corpus.format import CorpusWriter

    w = CorpusWriter(tmp_path / "corpus", fps=25.0)
    for utt, split in (("bbaf2n", "train"), ("bgab3s", "test")):
        w.add(
            utt,
            audio=np.zeros(1600, np.float32) + 0.1,
            sample_rate=16000,
            visual=np.zeros((4, 4)),
            split=split,
            source=f"grid/s1/video/{utt}.mpg",
        )
    training = TrainingSet.from_corpus(tmp_path / "corpus")
    assert training.ids == {"bbaf2n"} and training.sources == {"bbaf2n"}
    assert "split 'train'" in training.origin
    with pytest.raises(StimulusError, match=r"cannot read the training corpus"):
        TrainingSet.from_corpus(tmp_path / "nothing")


def test_select_per_label():
    toks = [Token(f"t{i}", "ab"[i % 2], __import__("pathlib").Path("x"), f"t{i}") for i in range(9)]
    kept, spare = select_per_label(toks, labels=["a", "b"], max_per_label=2, seed=3)
    assert len(kept) == 4 and len(spare) == 5
    assert sorted(t.label for t in kept) == ["a", "a", "b", "b"]
    assert select_per_label(toks, labels=["a", "b"], max_per_label=2, seed=3) == (kept, spare)
    assert select_per_label(toks, labels=["a", "b"], max_per_label=0, seed=3)[1] == []


PROTOCOL = """
name = "t"
seed = 1
snrs_db = [-10]
conditions = ["audio_only", "natural"]
[response]
labels = ["ba", "da"]
[tokens]
source = "folder"
path = "rec"
exclude_training = {exclude}
"""


def test_tokens_from_protocol(tmp_path):
    recordings_folder(tmp_path / "rec")
    p = parse_protocol(PROTOCOL.format(exclude="true"), path=tmp_path / "p.toml")
    assert len(tokens_from_protocol(p)) == 4
    training = TrainingSet.from_ids(["ba_01", "da_02"], origin="corpus c")
    assert [t.id for t in tokens_from_protocol(p, training=training)] == ["ba_02", "da_01"]
    strict = parse_protocol(PROTOCOL.format(exclude="false"), path=tmp_path / "p.toml")
    with pytest.raises(StimulusError, match=r"trained on \(corpus c\): ba_01, da_02"):
        tokens_from_protocol(strict, training=training)
    everything = TrainingSet.from_ids(["ba_01", "ba_02"], origin="corpus c")
    with pytest.raises(StimulusError, match=r"no unseen token for the labels ba .*corpus c"):
        tokens_from_protocol(p, training=everything)


def test_grid_tokens_synthetic(tmp_path):
    # a fake GRID folder: alignments are real text, videos tiny recordings
    root = tmp_path / "grid"
    (root / "s1" / "video").mkdir(parents=True)
    (root / "s1" / "align").mkdir(parents=True)
    for clip_id, letter in (("bbaf2n", "f"), ("bgab3s", "b"), ("lwaz9a", "z")):
        write_recording(root / "s1" / "video" / f"{clip_id}.mpg", n_frames=20)
        lines = [
            "0 5000 sil",
            "5000 8000 bin",
            "8000 10000 blue",
            "10000 12000 at",
            f"12000 17000 {letter}",
            "17000 19000 two",
            "19000 21000 now",
            "21000 25000 sil",
        ]
        (root / "s1" / "align" / f"{clip_id}.align").write_text("\n".join(lines) + "\n")
    toks = grid_tokens(
        root, speaker="s1", words={"b": "b", "f": "f"}, margin_before_s=0.03, margin_after_s=0.01
    )
    assert [(t.id, t.label) for t in toks] == [("bbaf2n:f", "f"), ("bgab3s:b", "b")]
    t = toks[0]
    assert t.word_start_s == pytest.approx(0.48) and t.word_end_s == pytest.approx(0.68)
    # margins snap outwards to frames of 40 ms: [0.45, 0.69] -> [0.44, 0.72]
    assert t.start_s == pytest.approx(0.44) and t.end_s == pytest.approx(0.72)
    m = load_token_media(t, fps=FPS, sample_rate=RATE)
    assert m.n_frames == 7 and m.source_frames[0] == 11
    with pytest.raises(StimulusError, match=r"cannot list GRID tokens"):
        grid_tokens(tmp_path / "nogrid", speaker="s1", words={"b": "b"})


@pytest.mark.realdata
def test_grid_letters_real(data_dir):
    from perceptual.protocol import load_protocol

    p = load_protocol(
        __import__("pathlib").Path(__file__).resolve().parents[2]
        / "protocols"
        / "grid-letters.toml"
    )
    toks = tokens_from_protocol(p)
    counts = {lab: sum(t.label == lab for t in toks) for lab in p.response.labels}
    assert sum(counts.values()) == 89 and min(counts.values()) >= 9
    assert all(t.start_s <= t.word_start_s < t.word_end_s <= t.end_s for t in toks)
    json.dumps([t.id for t in toks])
