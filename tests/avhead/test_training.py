import json
from dataclasses import replace

import numpy as np
import pytest

from avhead.conversion import Conversion
from avhead.corpus.format import CorpusWriter
from avhead.errors import ConfigError, CorpusError
from avhead.features import FeatureConfig
from avhead.training import (
    TrainingSettings,
    UtteranceFeatures,
    corpus_features,
    fit_speech_model,
    train_model,
    visual_columns,
)


def test_trained_model_describes_the_corpus(synthetic_corpus, synthetic_model):
    model = synthetic_model
    assert model.n_audio == 33 and model.visual_names == synthetic_corpus.visual_names
    assert model.fps == synthetic_corpus.fps
    meta = model.metadata
    assert meta["split"] == "train" and len(meta["utterances"]) == 12
    assert meta["n_frames"] == sum(u.n_frames for u in synthetic_corpus.split("train"))
    history = meta["em"]["history"]
    assert np.all(np.diff(history) >= -1e-9 * np.abs(history[:-1]))
    json.dumps(meta)
    # the standardisation is the training data's: standardised features are ~N(0, 1)
    feats = corpus_features(synthetic_corpus, split="train", config=model.feature_config)
    audio = np.concatenate([f.audio for f in feats])
    z = model.audio_standardization.apply(audio)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(z.std(axis=0), 1.0, rtol=1e-9)


def test_audio_to_visual_on_held_out_utterances(synthetic_corpus, synthetic_model):
    """The synthetic talker is learnable: the mouth follows from the sound."""
    accs = []
    for utt in synthetic_corpus.split("test"):
        y, sr = utt.load_audio()
        true = utt.load_visual().visual
        est = synthetic_model.visual_from_audio(
            y, sample_rate=sr, fps=synthetic_corpus.fps, n_frames=utt.n_frames
        )
        assert est.shape == true.shape
        accs.append(np.mean([np.corrcoef(true[:, r], est[:, r])[0, 1] for r in range(4)]))
    assert np.mean(accs) > 0.8


def test_feature_rows_match_visual_frames(synthetic_corpus):
    feats = corpus_features(synthetic_corpus, split="test", config=FeatureConfig(context=2))
    for f, utt in zip(feats, synthetic_corpus.split("test"), strict=True):
        assert f.id == utt.id
        assert f.audio.shape == (utt.n_frames, 55) and f.visual.shape == (utt.n_frames, 4)


def test_missing_split_and_columns(synthetic_corpus):
    with pytest.raises(CorpusError, match="no utterance in split 'dev'"):
        train_model(
            synthetic_corpus, split="dev", settings=TrainingSettings(n_states=2, n_mixtures=1)
        )
    with pytest.raises(
        CorpusError, match=r"the model needs \['AUV0', 'JAW'\] \(missing \['JAW'\]\)"
    ):
        visual_columns(synthetic_corpus, ["AUV0", "JAW"])


def test_bad_arguments(synthetic_corpus, tmp_path):
    with pytest.raises(ConfigError, match="config must be a FeatureConfig"):
        train_model(synthetic_corpus, config={"context": 3})
    with pytest.raises(CorpusError, match="does not exist"):
        train_model(tmp_path / "nowhere")


def test_non_finite_visual_parameters(tmp_path, rng):
    writer = CorpusWriter(tmp_path / "c", fps=25.0)
    visual = rng.normal(size=(30, 4))
    visual[3, 1] = np.nan
    writer.add("u1", audio=0.1 * rng.normal(size=13230), sample_rate=11025, visual=visual)
    with pytest.raises(CorpusError, match="'u1': visual parameters hold NaN"):
        train_model(tmp_path / "c", settings=TrainingSettings(n_states=2, n_mixtures=1))


def test_utterance_shorter_than_the_context(tmp_path, rng):
    """A 2-frame utterance with context ±3: edge repetition, no NaN."""
    writer = CorpusWriter(tmp_path / "c", fps=25.0)
    for i, n in enumerate([2, 60, 60]):
        writer.add(
            f"u{i}",
            audio=0.1 * rng.normal(size=int(n / 25 * 11025)),
            sample_rate=11025,
            visual=rng.normal(size=(n, 4)),
        )
    model = train_model(
        tmp_path / "c", settings=TrainingSettings(n_states=2, n_mixtures=2, n_iter=3)
    )
    assert np.all(np.isfinite(model.hmm.means))


def test_fit_from_features_is_train_model(synthetic_corpus):
    """Precomputed features give the same model as training from the corpus."""
    config = FeatureConfig(context=1)
    feats = corpus_features(synthetic_corpus, split="train", config=config)
    settings = TrainingSettings(
        n_states=3, n_mixtures=2, n_iter=4, covariance_floor=0.1, random_state=3
    )
    a = train_model(synthetic_corpus, config=config, settings=settings)
    b = fit_speech_model(
        feats,
        config=config,
        visual_names=synthetic_corpus.visual_names,
        fps=synthetic_corpus.fps,
        settings=settings,
        metadata={"note": "from features"},
    )
    assert a.hmm.allclose(b.hmm, rtol=1e-12)
    assert a.audio_standardization == b.audio_standardization
    assert b.metadata["note"] == "from features" and b.metadata["covariance_floor"] == 0.1
    assert b.metadata["utterances"] == [f.id for f in feats]
    assert a.metadata["split"] == "train" and a.metadata["transition_floor"] == 1e-5


def test_fit_from_features_bad_input(synthetic_corpus):
    config = FeatureConfig(context=1)
    feats = corpus_features(synthetic_corpus, split="test", config=config)
    common = {
        "visual_names": synthetic_corpus.visual_names,
        "fps": 25.0,
        "settings": TrainingSettings(n_states=2, n_mixtures=1),
    }
    with pytest.raises(CorpusError, match="no training utterances"):
        fit_speech_model([], config=config, **common)
    with pytest.raises(ConfigError, match="config must be a FeatureConfig"):
        fit_speech_model(feats, config=None, **common)
    with pytest.raises(ConfigError, match=r"expected audio features of shape \(n_frames, 77\)"):
        fit_speech_model(feats, config=FeatureConfig(context=3), **common)
    short = [UtteranceFeatures(feats[0].id, feats[0].audio, feats[0].visual[:, :2]), *feats[1:]]
    with pytest.raises(ConfigError, match=rf"utterance '{feats[0].id}': expected visual"):
        fit_speech_model(short, config=config, **common)


def test_default_floor_regularises_an_oversized_model(synthetic_corpus):
    """The speech-model default floor (1.0) against the estimator's generic 1e-3: an
    over-sized full-covariance model (24 Gaussians of dimension 81 for 12 short utterances)
    over-fits with the small floor and generalises with the default."""
    from analysis.model_eval import evaluate_model
    from avhead.training import DEFAULT_COVARIANCE_FLOOR

    assert DEFAULT_COVARIANCE_FLOOR == 1.0
    config = FeatureConfig(context=3)
    settings = TrainingSettings(n_states=8, n_mixtures=3, n_iter=15)
    regularised = train_model(synthetic_corpus, settings=settings, config=config)
    overfitted = train_model(
        synthetic_corpus, settings=replace(settings, covariance_floor=1e-3), config=config
    )
    assert regularised.metadata["covariance_floor"] == DEFAULT_COVARIANCE_FLOOR
    mmse = Conversion(method="mmse")
    good = evaluate_model(regularised, synthetic_corpus, conversion=mmse)
    bad = evaluate_model(overfitted, synthetic_corpus, conversion=mmse)
    assert good.acc > 0.9 and good.acc > bad.acc + 0.03 and good.amse < bad.amse


def test_training_settings_check_every_field():
    with pytest.raises(ConfigError, match="n_states must be an integer >= 1, got 0"):
        TrainingSettings(n_states=0)
    with pytest.raises(ConfigError, match="covariance must be one of full, diag, got 'tied'"):
        TrainingSettings(covariance="tied")
    with pytest.raises(ConfigError, match=r"covariance_floor must be a number > 0, got 0"):
        TrainingSettings(covariance_floor=0)
    with pytest.raises(ConfigError, match=r"transition_floor must be a number in \[0, 1\)"):
        TrainingSettings(transition_floor=1.0)
    with pytest.raises(ConfigError, match="random_state must be an integer, got None"):
        TrainingSettings(random_state=None)
    with pytest.raises(ConfigError, match="settings must be TrainingSettings, got dict"):
        train_model("nowhere", settings={"n_states": 2})
    est = TrainingSettings(n_states=3, n_mixtures=2, covariance="diag").estimator()
    assert (est.n_states, est.n_mixtures, est.covariance) == (3, 2, "diag")
