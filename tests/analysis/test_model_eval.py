import json

import numpy as np
import pytest

from analysis.metrics import acc, amse
from analysis.model_eval import evaluate_model
from avhead.corpus.format import Corpus, CorpusWriter
from avhead.errors import AnalysisError, CorpusError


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
        result = evaluate_model(synthetic_model_file, synthetic_corpus.root, method=method)
        assert result.method == method and result.acc > 0.8
        assert result.model_path == str(synthetic_model_file)
    rnd = evaluate_model(synthetic_model_file, synthetic_corpus.root, init="random", n_iter=50)
    assert np.isfinite(rnd.acc)


def test_bad_requests(synthetic_model, synthetic_corpus, tmp_path, rng):
    with pytest.raises(AnalysisError, match="method must be one of"):
        evaluate_model(synthetic_model, synthetic_corpus, method="best")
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
