import json

import numpy as np
import pytest

from avhead.corpus import Corpus, CorpusWriter, Word
from avhead.errors import CorpusError


def _write(tmp_path, rng, ids=("a", "b")):
    writer = CorpusWriter(tmp_path, fps=25.0)
    for i, utt in enumerate(ids):
        writer.add(
            utt,
            audio=rng.uniform(-0.5, 0.5, 1600).astype(np.float32),
            sample_rate=16000,
            visual=rng.normal(size=(3, 4)),
            split="test" if i else "train",
            words=[Word(0.0, 0.1, "bin")],
            pose=np.zeros((3, 6)),
        )
    return writer


def test_round_trip(tmp_path, rng):
    _write(tmp_path, rng)
    corpus = Corpus.open(tmp_path)
    assert len(corpus) == 2 and corpus.fps == 25.0
    assert [u.id for u in corpus.split("train")] == ["a"]
    track = corpus["b"].load_visual()
    assert track.visual.shape == (3, 4) and track.names == ("AUV0", "AUV11", "AUV2", "AUV14")
    audio, rate = corpus["a"].load_audio()
    assert rate == 16000 and audio.shape == (1600,)
    assert corpus["a"].words == (Word(0.0, 0.1, "bin"),)


def test_resume_keeps_existing(tmp_path, rng):
    _write(tmp_path, rng, ids=("a",))
    writer = CorpusWriter(tmp_path, fps=25.0)
    assert "a" in writer
    writer.add("c", audio=np.zeros(10, np.float32), sample_rate=8000, visual=np.zeros((1, 4)))
    assert [u.id for u in Corpus.open(tmp_path).utterances] == ["a", "c"]


def test_resume_with_other_fps_refused(tmp_path, rng):
    _write(tmp_path, rng, ids=("a",))
    with pytest.raises(CorpusError, match=r"fps=25\.0"):
        CorpusWriter(tmp_path, fps=30.0)


def test_missing_manifest(tmp_path):
    with pytest.raises(CorpusError, match=r"expected a manifest corpus\.json"):
        Corpus.open(tmp_path)


def test_wrong_version(tmp_path, rng):
    _write(tmp_path, rng)
    manifest = json.loads((tmp_path / "corpus.json").read_text())
    manifest["version"] = 99
    (tmp_path / "corpus.json").write_text(json.dumps(manifest))
    with pytest.raises(CorpusError, match="expected corpus format version 1, found 99"):
        Corpus.open(tmp_path)


def test_bad_field(tmp_path, rng):
    _write(tmp_path, rng)
    manifest = json.loads((tmp_path / "corpus.json").read_text())
    manifest["utterances"][0]["n_frames"] = "three"
    (tmp_path / "corpus.json").write_text(json.dumps(manifest))
    with pytest.raises(CorpusError, match=r"utterances\[0\]: field 'n_frames' must be int"):
        Corpus.open(tmp_path)


def test_frame_count_mismatch(tmp_path, rng):
    _write(tmp_path, rng)
    manifest = json.loads((tmp_path / "corpus.json").read_text())
    manifest["utterances"][0]["n_frames"] = 5
    (tmp_path / "corpus.json").write_text(json.dumps(manifest))
    with pytest.raises(CorpusError, match=r"expected 'visual' of shape \(5, n_visual\)"):
        Corpus.open(tmp_path)["a"].load_visual()


def test_unknown_split(tmp_path, rng):
    _write(tmp_path, rng)
    with pytest.raises(CorpusError, match="no utterance in split 'dev'"):
        Corpus.open(tmp_path).split("dev")


def test_visual_shape_checked_on_write(tmp_path):
    writer = CorpusWriter(tmp_path, fps=25.0)
    with pytest.raises(CorpusError, match=r"expected visual of shape \(n_frames, 4\)"):
        writer.add("x", audio=np.zeros(10, np.float32), sample_rate=8000, visual=np.zeros((3, 2)))
    assert not (tmp_path / "corpus.json").exists()


def test_info_and_extra_meta_round_trip(tmp_path, rng):
    writer = CorpusWriter(tmp_path, fps=25.0, source={"kind": "test"})
    writer.add(
        "a",
        audio=np.zeros(10, np.float32),
        sample_rate=8000,
        visual=np.zeros((1, 4)),
        info={"text": "bin blue", "lost_fraction": 0.0},
    )
    writer.update_meta(failed=[{"id": "b", "error": "bad"}])
    assert writer.entry("a")["info"]["text"] == "bin blue"
    corpus = Corpus.open(tmp_path)
    assert corpus["a"].info == {"text": "bin blue", "lost_fraction": 0.0}
    assert corpus.meta["failed"] == [{"id": "b", "error": "bad"}]
    resumed = CorpusWriter(tmp_path, fps=25.0)  # keeps the extra fields
    resumed.add("c", audio=np.zeros(10, np.float32), sample_rate=8000, visual=np.zeros((1, 4)))
    reopened = Corpus.open(tmp_path)
    assert reopened.meta["failed"] == [{"id": "b", "error": "bad"}]
    assert reopened.meta["source"] == {"kind": "test"} and reopened["c"].info == {}


def test_bad_info_and_meta(tmp_path):
    writer = CorpusWriter(tmp_path, fps=25.0)
    with pytest.raises(CorpusError, match=r"utterance 'a': info must hold finite JSON values"):
        writer.add(
            "a",
            audio=np.zeros(10, np.float32),
            sample_rate=8000,
            visual=np.zeros((1, 4)),
            info={"x": float("nan")},
        )
    assert not (tmp_path / "audio").exists()
    with pytest.raises(CorpusError, match=r"manifest fields \['fps'\] belong to the corpus format"):
        writer.update_meta(fps=30)
    with pytest.raises(CorpusError, match="manifest fields must hold finite JSON values only"):
        writer.update_meta(extra={1, 2})
    with pytest.raises(CorpusError, match="no utterance 'zz'"):
        writer.entry("zz")


def test_info_must_be_an_object(tmp_path, rng):
    _write(tmp_path, rng)
    manifest = json.loads((tmp_path / "corpus.json").read_text())
    manifest["utterances"][0]["info"] = [1]
    (tmp_path / "corpus.json").write_text(json.dumps(manifest))
    with pytest.raises(CorpusError, match=r"utterances\[0\]: field 'info' must be an object"):
        Corpus.open(tmp_path)
