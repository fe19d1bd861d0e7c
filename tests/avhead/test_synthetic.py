import numpy as np
import pytest

from avhead.corpus.format import DEFAULT_VISUAL_NAMES, Corpus
from avhead.errors import ConfigError
from avhead.synthetic import VISEMES, make_synthetic_corpus, speech_from_visual, visual_trajectory


def test_corpus_layout(synthetic_corpus):
    corpus = Corpus.open(synthetic_corpus.root)
    assert len(corpus) == 16
    assert corpus.visual_names == DEFAULT_VISUAL_NAMES
    assert len(corpus.split("test")) == 4 and len(corpus.split("train")) == 12
    for utt in corpus.utterances:
        y, sr = utt.load_audio()
        v = utt.load_visual().visual
        assert sr == 11025 and v.shape == (utt.n_frames, 4)
        assert 2.0 * 25 - 1 <= utt.n_frames <= 3.0 * 25 + 1
        assert len(y) == int(np.ceil(utt.n_frames / 25 * sr))
        assert np.all(np.isfinite(y)) and np.abs(y).max() <= 1.0


def test_deterministic(tmp_path):
    a = make_synthetic_corpus(tmp_path / "a", n_utterances=2, random_state=3)
    b = make_synthetic_corpus(tmp_path / "b", n_utterances=2, random_state=3)
    for ua, ub in zip(a.utterances, b.utterances, strict=True):
        np.testing.assert_array_equal(ua.load_visual().visual, ub.load_visual().visual)
        np.testing.assert_array_equal(ua.load_audio()[0], ub.load_audio()[0])


def test_audio_follows_the_mouth(rng):
    """Loudness rises with the jaw opening; rest and closures are (nearly) silent."""
    fps, sr = 25.0, 11025
    visual, segments = visual_trajectory(400, fps=fps, rng=rng)
    assert {name for *_, name in segments} <= set(VISEMES)
    y = speech_from_visual(visual, segments, fps=fps, sample_rate=sr, rng=rng)
    hop = sr / fps
    rms = np.array(
        [np.sqrt(np.mean(y[int(k * hop) : int((k + 1) * hop)] ** 2)) for k in range(400)]
    )
    silent = np.zeros(400, dtype=bool)
    for start, end, name in segments:
        if VISEMES[name][1] in ("silent", "closure") and end - start >= 5:
            silent[start + 2 : end - 2] = True
    voiced = np.zeros(400, dtype=bool)
    for start, end, name in segments:
        if VISEMES[name][1] == "voiced" and end - start >= 5:
            voiced[start + 2 : end - 2] = True
    assert silent.any() and voiced.any()
    assert np.median(rms[voiced]) > 20 * np.median(rms[silent])
    assert np.corrcoef(rms[voiced], visual[voiced, 1])[0, 1] > 0.5


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_utterances": 1}, "n_utterances must be an integer >= 2"),
        ({"test_fraction": 1.0}, r"test_fraction must be a number in \(0, 1\), got 1.0"),
        ({"duration_s": (3.0, 2.0)}, "duration_s must be"),
    ],
)
def test_bad_arguments(tmp_path, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        make_synthetic_corpus(tmp_path / "c", **kwargs)
    assert not (tmp_path / "c").exists()


def test_bad_trajectory_length(rng):
    with pytest.raises(ConfigError, match="n_frames must be an integer >= 1, got 0"):
        visual_trajectory(0, fps=25.0, rng=rng)
