import numpy as np
import pytest

from avhead.corpus import Corpus, CorpusWriter
from avhead.corpus.info import corpus_info, format_info


def _corpus(tmp_path, rng):
    writer = CorpusWriter(tmp_path, fps=25.0)
    lost = {"a": [0, 0, 1, 0], "b": [1, 1, 1, 0], "c": [0, 0, 0, 0]}
    visual = {}
    for utt_id, split in (("a", "train"), ("b", "excluded"), ("c", "test")):
        visual[utt_id] = rng.normal(size=(4, 4))
        writer.add(
            utt_id,
            audio=np.zeros(4 * 640, np.float32),
            sample_rate=16000,
            visual=visual[utt_id],
            split=split,
            words=[(0.0, 0.1, "x")] if utt_id == "a" else [],
            lost=np.array(lost[utt_id], bool),
            info={"text": "hello"} if utt_id == "c" else None,
        )
    writer.update_meta(
        failed=[{"id": "d", "source": "d.mp4", "error": "bad"}],
        split={"method": "rank", "seed": 4, "test_fraction": 0.2, "max_lost": 0.2},
    )
    return Corpus.open(tmp_path), visual


def test_corpus_info(tmp_path, rng):
    corpus, visual = _corpus(tmp_path, rng)
    info = corpus_info(corpus)
    assert info["splits"]["train"] == {
        "utterances": 1,
        "frames": 4,
        "duration_s": 0.16,
        "lost_frames": 1,
        "lost_fraction": 0.25,
    }
    assert info["splits"]["excluded"]["lost_frames"] == 3
    assert info["total"]["utterances"] == 3 and info["total"]["lost_fraction"] == pytest.approx(
        4 / 12
    )
    used = np.concatenate([visual["a"], visual["c"]])  # excluded utterances do not count
    assert info["visual"]["AUV11"]["max"] == pytest.approx(used[:, 1].max())
    assert info["visual"]["AUV0"]["median"] == pytest.approx(np.median(used[:, 0]))
    assert info["visual"]["AUV14"]["std"] == pytest.approx(used[:, 3].std())
    assert info["with_words"] == 1 and info["with_text"] == 2 and info["failed"] == ["d"]
    text = format_info(info)
    assert "excluded        1        4     0.00   75.00" in text
    assert "failed clips (skipped): 1: d" in text
    assert "split: smallest id hashes, seed 4, test fraction 0.2" in text
    assert "AUV11" in text.splitlines()[-3]
