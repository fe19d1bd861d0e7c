"""The synthetic conditions' parameter sources (perceptual._synthesis)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from perceptual import _synthesis
from perceptual.errors import StimulusError
from perceptual.protocol import parse_protocol
from perceptual.stimuli import TokenContext, TokenPlan
from perceptual.tokens import Token, check_unseen, load_token_media

from ._media import FPS, RATE, write_recording

PROTOCOL = """
name = "syn"
seed = 1
snrs_db = [-10]
conditions = ["audio_only", "natural"]
[response]
labels = ["ba"]
[tokens]
source = "folder"
path = "rec"
{corpus}
"""


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory) -> Path:
    """A 2-state AV-HMM trained on a synthetic corpus whose utterances are named like tokens."""
    from avhead.corpus.format import CorpusWriter
    from avhead.synthetic import speech_from_visual, visual_trajectory
    from avhead.training import TrainingSettings, train_model

    root = tmp_path_factory.mktemp("model")
    rng = np.random.default_rng(0)
    writer = CorpusWriter(root / "corpus", fps=FPS)
    for i, utt in enumerate(("ba_01", "ba_02", "da_01", "da_02")):
        visual, segments = visual_trajectory(40, fps=FPS, rng=rng)
        audio = speech_from_visual(visual, segments, fps=FPS, sample_rate=11025, rng=rng)
        writer.add(
            utt,
            audio=audio,
            sample_rate=11025,
            visual=visual,
            split="train" if i < 3 else "test",
            source=f"rec/{utt}.mp4",
        )
    model = train_model(
        root / "corpus", settings=TrainingSettings(n_states=2, n_mixtures=1, n_iter=3)
    )
    return model.save(root / "tiny.avhmm")


def test_model_training_set(tiny_model):
    training = _synthesis.model_training_set(tiny_model)
    assert training.ids == {"ba_01", "ba_02", "da_01"}
    assert "3 training utterances recorded in" in training.origin
    tokens = [Token(u, "ba", Path(f"rec/{u}.mp4"), u) for u in ("ba_02", "da_02")]
    with pytest.raises(StimulusError, match=r"1 tokens come from 1 utterances .*: ba_02"):
        check_unseen(tokens, training)


def test_model_without_record(tiny_model, tmp_path):
    from avhead.model import load_model

    bare = dataclasses.replace(load_model(tiny_model), metadata={})
    path = bare.save(tmp_path / "bare.avhmm")
    assert _synthesis.model_training_set(path) is None
    bad = tmp_path / "bad.avhmm"
    bad.write_bytes(b"junk")
    with pytest.raises(StimulusError, match=r"cannot read the AV-HMM .*bad.avhmm"):
        _synthesis.model_training_set(bad)


def _context(tmp_path, model=None, corpus=""):
    video = write_recording(tmp_path / "rec" / "ba_02.mp4", n_frames=15)
    text = PROTOCOL.format(corpus=f'corpus = "{corpus}"' if corpus else "")
    protocol = parse_protocol(text, path=tmp_path / "p.toml")
    token = Token("ba_02", "ba", video, "ba_02", start_s=0.08, end_s=0.52)
    media = load_token_media(token, fps=FPS, sample_rate=RATE)
    plan = TokenPlan(token, 3, media.n_frames, 3)
    return TokenContext(protocol=protocol, plan=plan, media=media, model_path=model)


def test_audio_parameters(tiny_model, tmp_path):
    ctx = _context(tmp_path, model=tiny_model)
    params = _synthesis.audio_parameters(ctx)
    assert params.shape == (ctx.plan.token_frames, 4) and np.all(np.isfinite(params))
    assert _synthesis.visual_names(ctx) == ("AUV0", "AUV11", "AUV2", "AUV14")


def test_tracked_parameters_from_corpus(tiny_model, tmp_path):
    corpus = tiny_model.parent / "corpus"
    ctx = _context(tmp_path, corpus=str(corpus))
    from avhead.corpus.format import Corpus

    track = Corpus.open(corpus)["ba_02"].load_visual().visual
    params = _synthesis.tracked_parameters(ctx)
    # the token's frames are source frames 2..12: the same rows of the corpus track
    np.testing.assert_array_equal(ctx.media.source_frames, np.arange(2, 13))
    np.testing.assert_array_equal(params, track[2:13])


def test_tracked_parameters_corpus_lacks_units(tiny_model, tmp_path):
    from avhead.corpus.format import CorpusWriter

    writer = CorpusWriter(tmp_path / "c2", fps=FPS, visual_names=("AUV11",))
    writer.add(
        "ba_02", audio=np.full(8000, 0.1, np.float32), sample_rate=16000, visual=np.zeros((20, 1))
    )
    ctx = _context(tmp_path, corpus=str(tmp_path / "c2"))
    with pytest.raises(StimulusError, match=r"has no visual parameters \['AUV0', 'AUV2'"):
        _synthesis.tracked_parameters(ctx)


@pytest.mark.realdata
def test_tracked_parameters_by_tracking(data_dir, tmp_path):
    from perceptual.tokens import grid_tokens

    token = grid_tokens(data_dir / "grid", speaker="s1", words={"b": "b"})[0]
    protocol = parse_protocol(PROTOCOL.format(corpus=""), path=tmp_path / "p.toml")
    media = load_token_media(token, fps=25.0, sample_rate=16000)
    ctx = TokenContext(protocol=protocol, plan=TokenPlan(token, 2, media.n_frames, 2), media=media)
    params = _synthesis.tracked_parameters(ctx)
    assert params.shape == (media.n_frames, 4) and np.all(np.isfinite(params))
    # the letter word /bi/: the jaw (AUV11) opens after the closure
    assert params[:, 1].max() - params[:, 1].min() > 0.05


def test_tracked_parameters_from_the_models_corpus(tiny_model, tmp_path):
    from avhead.corpus.format import Corpus

    ctx = _context(tmp_path, model=tiny_model)  # no [tokens] corpus: the model records one
    track = Corpus.open(tiny_model.parent / "corpus")["ba_02"].load_visual().visual
    np.testing.assert_array_equal(_synthesis.tracked_parameters(ctx), track[2:13])
