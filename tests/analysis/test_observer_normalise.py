"""Per-face mean normalisation of the observer's visual stream (synthetic data, known offsets)."""

from types import SimpleNamespace

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.observer.normalise import centre_clips, centre_tokens, face_means, face_of
from analysis.observer.observer import ClipStreams, ObserverSettings, TrainingToken
from analysis.observer.recognisers import TemplateLDA, with_deltas

LABELS = ("b", "d", "f")


def _units(label: str, rng, n: int = 10, noise: float = 0.05) -> np.ndarray:
    """Four mouth units whose opening and movement within the token depend on the label."""
    t = np.linspace(0, 1, n)
    level, shape = {"b": (0.0, t), "d": (0.3, 1 - t), "f": (0.6, np.sin(np.pi * t))}[label]
    return np.outer(level + 0.2 * shape, [1.0, 0.4, 0.8, 0.2]) + noise * rng.standard_normal((n, 4))


def _clip(units, *, token, condition, snr=-10.0, still=False):
    clip = SimpleNamespace(token=token, condition=condition, snr_db=snr, label=token[0])
    units = np.asarray(units, float)
    return ClipStreams(clip, units, with_deltas(units), np.zeros((5, 22)), True, still)


def test_face_of_conditions():
    assert face_of("natural") == "natural"
    assert {face_of(c) for c in ("synthetic_audio", "synthetic_true", "audio_only")} == {"head"}


def test_means_count_each_token_once_and_skip_still_mouths():
    a, b = np.full((4, 4), 1.0), np.full((6, 4), 3.0)
    streams = [
        _clip(a, token="b1", condition="synthetic_audio", snr=-10.0),
        _clip(a, token="b1", condition="synthetic_audio", snr=-20.0),  # same pictures again
        _clip(b, token="d1", condition="synthetic_true"),
        _clip(np.full((4, 4), 100.0), token="d1", condition="audio_only", still=True),
        _clip(np.full((3, 4), -2.0), token="f1", condition="natural"),
    ]
    means = face_means(streams)
    np.testing.assert_allclose(means["head"], (4 * 1.0 + 6 * 3.0) / 10)  # frames, not clips
    np.testing.assert_allclose(means["natural"], -2.0)
    centred, _ = centre_clips(streams)
    np.testing.assert_allclose(centred[0].units, 1.0 - 2.2)
    np.testing.assert_allclose(centred[4].units, 0.0)
    assert centred[3] is streams[3]  # a still mouth is left alone
    for before, after in zip(streams, centred, strict=True):  # movement (deltas) unchanged
        np.testing.assert_allclose(after.visual[:, 4:], before.visual[:, 4:])


def test_a_face_with_only_still_clips_has_no_mean():
    streams = [_clip(np.zeros((4, 4)), token="b1", condition="synthetic_audio", still=True)]
    assert face_means(streams) == {}
    assert centre_clips(streams)[0] == streams


def test_centred_tokens_have_zero_mean_and_the_same_deltas(rng):
    tokens = [
        TrainingToken(f"{lab}{i}", lab, with_deltas(_units(lab, rng) + 0.7), {})
        for lab in LABELS
        for i in range(3)
    ]
    centred, mean = centre_tokens(tokens)
    assert mean.shape == (4,) and np.all(mean > 0.6)
    pooled = np.concatenate([t.visual[:, :4] for t in centred])
    np.testing.assert_allclose(pooled.mean(axis=0), 0.0, atol=1e-12)
    for before, after in zip(tokens, centred, strict=True):
        np.testing.assert_allclose(after.visual[:, 4:], before.visual[:, 4:])
        assert after.label == before.label and after.id == before.id


def test_centring_recovers_a_head_whose_mouth_sits_open(rng):
    """A head that moves like the talker but sits more open: its tokens are taken for the more
    open letters until the faces are centred."""
    train = [
        TrainingToken(f"{lab}{i}", lab, with_deltas(_units(lab, rng)), {})
        for lab in LABELS
        for i in range(10)
    ]
    offset = 0.5 * np.array([1.0, 0.4, 0.8, 0.2])
    clips = [
        _clip(_units(lab, rng) + offset, token=f"{lab}{i}", condition="synthetic_audio")
        for lab in LABELS
        for i in range(10)
    ]
    truth = np.array([LABELS.index(c.clip.label) for c in clips])

    def accuracy(tokens, streams):
        rec = TemplateLDA().fit([t.visual for t in tokens], [t.label for t in tokens])
        scores = rec.score([s.visual for s in streams])
        return float(np.mean(np.argmax(scores, axis=1) == truth))

    raw = accuracy(train, clips)
    centred_clips, means = centre_clips(clips)
    centred_train, _ = centre_tokens(train)
    fixed = accuracy(centred_train, centred_clips)
    assert fixed >= 0.9, fixed
    assert raw <= 0.5, raw
    assert np.allclose(
        means["head"] - offset,
        np.mean([_units(lab, rng, noise=0) for lab in LABELS], axis=(0, 1)),
        atol=0.05,
    )


def test_settings_refuse_an_unknown_normalisation():
    with pytest.raises(AnalysisError, match="visual_normalisation must be one of face-mean, none"):
        ObserverSettings(visual_normalisation="z-score")


def test_training_tokens_are_tracked_with_the_natural_clips_person(monkeypatch, tmp_path):
    """One zero per face: the training tokens and the set's natural clips share a person model
    (the training tokens once got one made from their own first recording)."""
    import analysis.observer.observer as observer
    import perceptual.stimulus_set as stimulus_set
    from analysis.observer.run import observe_stimuli

    class Stop(Exception):
        pass

    clip = SimpleNamespace(snr_db=-10.0, condition="natural", token="x:b", label="b")
    protocol = SimpleNamespace(name="p", response=SimpleNamespace(labels=LABELS))
    fake_set = SimpleNamespace(main=[clip], clips=[clip], protocol=lambda: protocol)
    talker = object()
    seen = {}
    monkeypatch.setattr(stimulus_set, "load_stimulus_set", lambda path: fake_set)
    monkeypatch.setattr(observer, "protocol_tokens", lambda protocol: ["first", "t1", "t2"])
    monkeypatch.setattr(observer, "outside", lambda pool, clips: ["t1", "t2"])
    monkeypatch.setattr(observer, "too_few", lambda tokens, labels: [])
    monkeypatch.setattr(
        observer, "natural_person", lambda token: talker if token == "first" else object()
    )

    def measure(stimulus_set, *, cache, settings, person_natural):
        seen["clips"] = person_natural
        return []

    def prepare(protocol, tokens, *, cache, snrs, settings, person=None):
        seen["training"] = person if person is not None else observer.natural_person(tokens[0])
        raise Stop

    monkeypatch.setattr(observer, "measure_clips", measure)
    monkeypatch.setattr(observer, "prepare_training", prepare)
    for training in ("held-out", "cross-validation"):
        seen.clear()
        with pytest.raises(Stop):
            observe_stimuli(
                tmp_path, tmp_path / "out", settings=ObserverSettings(training=training)
            )
        assert seen["clips"] is talker
        assert seen["training"] is talker, training
