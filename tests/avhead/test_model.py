import json

import numpy as np
import pytest

from avhead._npzfile import read_npz, write_npz
from avhead.conversion import Conversion
from avhead.errors import ConfigError, ModelError
from avhead.features import FeatureConfig, Standardization, audio_features
from avhead.hmm import HMMParams
from avhead.model import MODEL_FORMAT, SpeechModel, load_model


def random_model(rng, *, context=1, n_visual=4, n_states=3, n_mixtures=2) -> SpeechModel:
    config = FeatureConfig(context=context)
    d = config.n_audio + n_visual
    a = rng.normal(size=(n_states, n_mixtures, d, d)) * 0.3
    covars = a @ np.swapaxes(a, -1, -2) + np.eye(d)
    trans = np.full((n_states, n_states), 0.1) + np.eye(n_states)
    hmm = HMMParams(
        np.full(n_states, 1.0 / n_states),
        trans / trans.sum(axis=1, keepdims=True),
        np.full((n_states, n_mixtures), 1.0 / n_mixtures),
        rng.normal(size=(n_states, n_mixtures, d)),
        covars,
    )
    return SpeechModel(
        hmm=hmm,
        feature_config=config,
        audio_standardization=Standardization(
            rng.normal(size=config.n_audio), np.full(config.n_audio, 2.0)
        ),
        visual_standardization=Standardization(
            np.arange(n_visual, dtype=float), np.full(n_visual, 0.1)
        ),
        visual_names=tuple(f"V{i}" for i in range(n_visual)),
        fps=25.0,
        metadata={"note": "random"},
    )


def rewrite_header(path, target, **changes):
    header, arrays = read_npz(path, fmt=MODEL_FORMAT, version=1, error=ModelError, what="model")
    header = {k: v for k, v in header.items() if k not in ("format", "version")} | changes
    fmt = header.pop("format_override", MODEL_FORMAT)
    version = header.pop("version_override", 1)
    write_npz(target, fmt=fmt, version=version, header=header, arrays=arrays)


def test_save_load_round_trip(rng, tmp_path):
    model = random_model(rng)
    path = model.save(tmp_path / "m")  # the suffix is added
    assert path.name == "m.avhmm"
    back = load_model(path)
    assert back.hmm.allclose(model.hmm, rtol=0.0)
    assert back.feature_config == model.feature_config
    assert back.audio_standardization == model.audio_standardization
    assert back.visual_standardization == model.visual_standardization
    assert back.visual_names == model.visual_names and back.fps == 25.0
    assert back.metadata == {"note": "random"}
    assert [p.name for p in tmp_path.iterdir()] == ["m.avhmm"]


def test_conversion_methods_and_units(rng):
    model = random_model(rng)
    o_a = model.audio_standardization.invert(rng.normal(size=(40, model.n_audio)))
    for method in ("hmmi", "mmse", "viterbi"):
        v = model.visual_from_features(o_a, conversion=Conversion(method=method))
        assert v.shape == (40, 4) and np.all(np.isfinite(v))
        # de-standardised: the model's visual means are ~N(0, 1) standardised values
        assert np.abs(v.mean(axis=0) - np.arange(4)).max() < 1.0
    start = model.visual_standardization.invert(np.zeros((40, 4)))
    hmmi = model.visual_from_features(o_a, start=start)
    assert hmmi.shape == (40, 4)


def test_visual_from_audio_frame_count(rng):
    model = random_model(rng)
    sr = 16000
    y = (0.1 * rng.normal(size=int(2.0 * sr))).astype(np.float32)
    v = model.visual_from_audio(y, sample_rate=sr, fps=25)
    assert v.shape == (50, 4)
    v30 = model.visual_from_audio(
        y, sample_rate=sr, fps=30, n_frames=45, conversion=Conversion(method="mmse")
    )
    assert v30.shape == (45, 4)
    # same as going through the features by hand
    o_a = audio_features(y, sr=sr, fps=25, config=model.feature_config)
    np.testing.assert_allclose(model.visual_from_features(o_a), v)


def test_smoothing_the_estimate(rng):
    from avhead.hmm.inversion import smooth_trajectory

    model = random_model(rng)
    o_a = model.audio_standardization.invert(rng.normal(size=(40, model.n_audio)))
    for method in ("hmmi", "mmse", "viterbi"):
        raw = model.visual_from_features(o_a, conversion=Conversion(method=method))
        smooth = model.visual_from_features(
            o_a, conversion=Conversion(method=method, smoothing=1.5)
        )
        np.testing.assert_allclose(smooth, smooth_trajectory(raw, sigma=1.5), atol=1e-12)
        assert np.abs(np.diff(smooth, axis=0)).sum() < np.abs(np.diff(raw, axis=0)).sum()


def test_bad_conversion_arguments(rng):
    model = random_model(rng)
    with pytest.raises(ConfigError, match="conversion must be a Conversion, got dict"):
        model.visual_from_features(np.zeros((5, model.n_audio)), conversion={"method": "mmse"})
    with pytest.raises(ConfigError, match="columns"):
        model.visual_from_features(np.zeros((5, 3)))


def test_inconsistent_bundle(rng):
    model = random_model(rng)
    with pytest.raises(ModelError, match="the AV-HMM has 37 features, expected 55 audio"):
        SpeechModel(
            model.hmm,
            FeatureConfig(context=2),
            model.audio_standardization,
            model.visual_standardization,
            model.visual_names,
            25.0,
        )
    with pytest.raises(ModelError, match="visual standardisation has 3 dimensions, expected 4"):
        SpeechModel(
            model.hmm,
            model.feature_config,
            model.audio_standardization,
            Standardization(np.zeros(3), np.ones(3)),
            model.visual_names,
            25.0,
        )
    with pytest.raises(ModelError, match="fps must be a positive number"):
        SpeechModel(
            model.hmm,
            model.feature_config,
            model.audio_standardization,
            model.visual_standardization,
            model.visual_names,
            0.0,
        )


def test_unserialisable_metadata(rng, tmp_path):
    model = random_model(rng)
    bad = SpeechModel(
        model.hmm,
        model.feature_config,
        model.audio_standardization,
        model.visual_standardization,
        model.visual_names,
        25.0,
        metadata={"when": object()},
    )
    with pytest.raises(ModelError, match="metadata is not JSON"):
        bad.save(tmp_path / "bad.avhmm")
    assert list(tmp_path.iterdir()) == []


def test_bad_model_files(rng, tmp_path):
    good = random_model(rng).save(tmp_path / "good.avhmm")
    with pytest.raises(ModelError, match="does not exist"):
        load_model(tmp_path / "missing.avhmm")
    (tmp_path / "text.avhmm").write_text("hello")
    with pytest.raises(ModelError, match="is not a readable avhead model file"):
        load_model(tmp_path / "text.avhmm")
    (tmp_path / "cut.avhmm").write_bytes(good.read_bytes()[:2000])
    with pytest.raises(ModelError, match="is not a readable avhead model file"):
        load_model(tmp_path / "cut.avhmm")
    hmm_only = tmp_path / "hmm.npz"
    random_model(rng).hmm.save(hmm_only)
    with pytest.raises(
        ModelError, match="expected a file of format 'avhead-model', found 'avhead-hmm'"
    ):
        load_model(hmm_only)
    rewrite_header(good, tmp_path / "v2.avhmm", version_override=2)
    with pytest.raises(ModelError, match="expected avhead model format version 1, found 2"):
        load_model(tmp_path / "v2.avhmm")
    rewrite_header(good, tmp_path / "names.avhmm", visual_names=["A", "B"])
    with pytest.raises(
        ModelError, match=r"inconsistent model file .*37 features, expected 33 audio"
    ):
        load_model(tmp_path / "names.avhmm")
    rewrite_header(good, tmp_path / "config.avhmm", feature_config={"n_mfcc": "eleven"})
    with pytest.raises(ModelError, match="inconsistent model file"):
        load_model(tmp_path / "config.avhmm")
    header, arrays = read_npz(good, fmt=MODEL_FORMAT, version=1, error=ModelError, what="m")
    del header["fps"], header["format"], header["version"]
    write_npz(tmp_path / "nofps.avhmm", fmt=MODEL_FORMAT, version=1, header=header, arrays=arrays)
    with pytest.raises(ModelError, match="lacks the field 'fps'"):
        load_model(tmp_path / "nofps.avhmm")
    arrays["hmm_transmat"] = arrays["hmm_transmat"] * 2
    header["fps"] = 25.0
    write_npz(tmp_path / "trans.avhmm", fmt=MODEL_FORMAT, version=1, header=header, arrays=arrays)
    with pytest.raises(ModelError, match=r"trans\.avhmm: HMM parameter 'transmat' must be"):
        load_model(tmp_path / "trans.avhmm")
    assert json.loads(json.dumps(header))  # the header is plain JSON
