import json

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.metrics import acc, amse
from analysis.model_eval import evaluate_model
from avhead.conversion import Conversion
from avhead.corpus.format import Corpus, CorpusWriter
from avhead.errors import CorpusError


@pytest.fixture(scope="module")
def evaluation(synthetic_model, synthetic_corpus):
    return evaluate_model(synthetic_model, synthetic_corpus, split="test")


def test_result_shapes_and_quality(evaluation, synthetic_corpus):
    test = synthetic_corpus.split("test")
    assert evaluation.utterance_ids == tuple(u.id for u in test)
    assert evaluation.amse_per_utterance.shape == (4, 4)
    assert evaluation.acc_per_utterance.shape == (4, 4)
    assert evaluation.n_frames == sum(u.n_frames for u in test)
    for traj, utt in zip(evaluation.trajectories, test, strict=True):
        assert traj.true.shape == traj.estimated.shape == (utt.n_frames, 4)
        np.testing.assert_array_equal(traj.true, utt.load_visual().visual)
        assert traj.times[1] == pytest.approx(1 / 25)
    assert evaluation.acc > 0.8 and 0 < evaluation.amse < 0.5


def test_aggregations_agree_with_the_metrics(evaluation):
    true = [t.true for t in evaluation.trajectories]
    est = [t.estimated for t in evaluation.trajectories]
    assert evaluation.amse == pytest.approx(amse(true, est))
    assert evaluation.acc == pytest.approx(acc(true, est))
    np.testing.assert_allclose(evaluation.acc_per_parameter, acc(true, est, per_parameter=True))
    pooled = evaluation.pooled()
    assert pooled["acc"] == pytest.approx(acc(true, est, aggregate="pooled"))
    assert pooled["amse"] == pytest.approx(amse(true, est, aggregate="pooled"))


def test_summary_and_table(evaluation):
    doc = json.loads(json.dumps(evaluation.to_dict()))
    assert doc["aggregation"].startswith("mean over utterances")
    assert doc["pooled"]["aggregation"] == "pooled over all frames"
    assert set(doc["acc_per_parameter"]) == {"AUV0", "AUV11", "AUV2", "AUV14"}
    assert len(doc["per_utterance"]) == 4 and doc["method"] == "hmmi"
    table = evaluation.table()
    assert "overall" in table and "AUV14" in table and "pooled" in table
    assert f"{evaluation.acc:7.3f}" in table.splitlines()[-2]


def test_methods_and_model_file(synthetic_model_file, synthetic_corpus):
    for method in ("mmse", "viterbi"):
        result = evaluate_model(
            synthetic_model_file, synthetic_corpus.root, conversion=Conversion(method=method)
        )
        assert result.method == method and result.acc > 0.8
        assert result.model_path == str(synthetic_model_file)
    rnd = evaluate_model(
        synthetic_model_file, synthetic_corpus.root, conversion=Conversion(init="random", n_iter=50)
    )
    assert np.isfinite(rnd.acc)


def test_bad_requests(synthetic_model, synthetic_corpus, tmp_path, rng):
    with pytest.raises(AnalysisError, match="conversion must be a Conversion, got str"):
        evaluate_model(synthetic_model, synthetic_corpus, conversion="best")
    with pytest.raises(CorpusError, match="no utterance in split 'dev'"):
        evaluate_model(synthetic_model, synthetic_corpus, split="dev")
    writer = CorpusWriter(tmp_path / "other", fps=25.0, visual_names=["JAW", "LIPS"])
    writer.add(
        "u",
        audio=rng.normal(size=4410) * 0.1,
        sample_rate=11025,
        visual=np.zeros((10, 2)),
        split="test",
    )
    with pytest.raises(CorpusError, match="missing"):
        evaluate_model(synthetic_model, Corpus.open(tmp_path / "other"))
    short = CorpusWriter(tmp_path / "short", fps=25.0)
    short.add(
        "u",
        audio=rng.normal(size=441) * 0.1,
        sample_rate=11025,
        visual=np.zeros((1, 4)),
        split="test",
    )
    with pytest.raises(AnalysisError, match="has no utterance to score"):
        evaluate_model(synthetic_model, tmp_path / "short")


def test_features_give_the_same_evaluation(synthetic_model, synthetic_corpus, evaluation):
    from analysis.model_eval import evaluate_features
    from avhead.training import corpus_features

    feats = corpus_features(synthetic_corpus, split="test", config=synthetic_model.feature_config)
    result = evaluate_features(synthetic_model, feats, fps=25.0, split="held-out")
    np.testing.assert_allclose(result.acc_per_utterance, evaluation.acc_per_utterance)
    np.testing.assert_allclose(result.amse_per_utterance, evaluation.amse_per_utterance)
    assert result.split == "held-out" and result.utterance_ids == evaluation.utterance_ids
    empty = evaluate_features(synthetic_model, [], fps=25.0)
    assert empty.utterance_ids == () and empty.acc_per_utterance.shape == (0, 4)


def test_smoothed_evaluation(synthetic_model, synthetic_corpus, evaluation):
    from avhead.hmm.inversion import smooth_trajectory

    smoothed = evaluate_model(
        synthetic_model, synthetic_corpus, conversion=Conversion(smoothing=1.0)
    )
    assert smoothed.smoothing == 1.0 and smoothed.to_dict()["smoothing_frames"] == 1.0
    assert "smoothed 1 frames" in smoothed.table().splitlines()[0]
    for a, b in zip(smoothed.trajectories, evaluation.trajectories, strict=True):
        np.testing.assert_allclose(a.estimated, smooth_trajectory(b.estimated, sigma=1.0))
    assert evaluation.to_dict()["smoothing_frames"] == 0.0


def test_evaluate_features_bad_input(synthetic_model, synthetic_corpus):
    from analysis.model_eval import evaluate_features
    from avhead.errors import ConfigError
    from avhead.training import UtteranceFeatures, corpus_features

    feats = corpus_features(synthetic_corpus, split="test", config=synthetic_model.feature_config)
    bad = [UtteranceFeatures("x", feats[0].audio, feats[0].visual[:-1])]
    with pytest.raises(AnalysisError, match=r"utterance 'x': expected true visual parameters"):
        evaluate_features(synthetic_model, bad, fps=25.0)
    with pytest.raises(AnalysisError, match="conversion must be a Conversion"):
        evaluate_features(synthetic_model, feats, fps=25.0, conversion={"method": "oracle"})
    with pytest.raises(ConfigError, match=r"smoothing \(frames\) must be a number >= 0"):
        evaluate_features(synthetic_model, feats, fps=25.0, conversion=Conversion(smoothing=-1.0))
