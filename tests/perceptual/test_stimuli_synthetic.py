"""A tiny build with all four conditions: a real head, a tiny AV-HMM, tracked parameters."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perceptual.errors import StimulusError
from perceptual.stimuli import build_stimuli, load_stimulus_set

from ._media import FPS, recordings_folder

pytestmark = [pytest.mark.realdata, pytest.mark.render, pytest.mark.slow]

PROTOCOL = """
name = "tiny4"
seed = 4
snrs_db = [-10.0]
[response]
labels = ["ba", "da"]
[audio_only]
show = "still_head"
[noise]
lead_s = 0.08
lag_s = 0.08
[output]
width = 64
height = 64
sample_rate = 16000
[head]
name = "lee-perry-smith"
[tokens]
source = "folder"
path = "rec"
corpus = "corpus"
exclude_training = {exclude}
[model]
path = "tiny.avhmm"
"""


@pytest.fixture(scope="module")
def project(tmp_path_factory, data_dir) -> Path:
    """Recordings ba_01..da_02; a corpus of the same names (ba_01, da_01 train) and a model."""
    from avhead.corpus.format import CorpusWriter
    from avhead.synthetic import speech_from_visual, visual_trajectory
    from avhead.training import TrainingSettings, train_model
    from avhead.video import probe

    root = tmp_path_factory.mktemp("stim4")
    recordings_folder(root / "rec", per_label=2)
    rng = np.random.default_rng(1)
    writer = CorpusWriter(root / "corpus", fps=FPS)
    for utt in ("ba_01", "ba_02", "da_01", "da_02"):
        n = probe(root / "rec" / f"{utt}.mp4").n_frames
        visual, segments = visual_trajectory(n, fps=FPS, rng=rng)
        visual[:, 1] = 0.6 * np.sin(np.pi * np.arange(n) / (n - 1)) ** 2  # jaw opens and closes
        audio = speech_from_visual(visual, segments, fps=FPS, sample_rate=11025, rng=rng)
        writer.add(
            utt,
            audio=audio,
            sample_rate=11025,
            visual=visual,
            split="train" if utt.endswith("01") else "test",
            source=f"rec/{utt}.mp4",
        )
    train_model(
        root / "corpus", settings=TrainingSettings(n_states=2, n_mixtures=1, n_iter=3)
    ).save(root / "tiny.avhmm")
    for exclude in ("true", "false"):
        (root / f"p-{exclude}.toml").write_text(PROTOCOL.format(exclude=exclude))
    return root


def _token(project, name):
    from perceptual.tokens import Token

    return Token(name, name[:2], project / "rec" / f"{name}.mp4", name)


def test_four_conditions(project, monkeypatch):
    from avhead.corpus.format import Corpus
    from avhead.video import read_video
    from perceptual.sync import best_lag, mouth_opening

    monkeypatch.setenv("AVHEAD_CACHE", str(project / "cache"))
    out = project / "set"
    result = build_stimuli(project / "p-true.toml", out, jobs=1)
    stim = load_stimulus_set(out)
    assert stim.verify().ok
    # ba_01 and da_01 trained the model: only ba_02, da_02 are presented
    assert {c.token for c in stim.main} == {"ba_02", "da_02"}
    assert result.n_clips == 2 * 4
    assert stim.plan["dropped_training_tokens"] == 2 and stim.model_sha256
    assert stim.head == "lee-perry-smith"
    by = {c.condition: c for c in stim.main if c.token == "ba_02"}
    frames = {k: read_video(c.path)[0] for k, c in by.items()}
    still = frames["audio_only"][0]

    def change(k):  # mean absolute change from the first audio-only frame, per frame
        return np.abs(frames[k].astype(int) - still).mean(axis=(1, 2, 3))

    assert change("audio_only").max() < 1.5  # a still head (up to coding noise)
    # synthetic_audio shows the model's estimate: its rendered opening follows the HMMI jaw drop
    from avhead.model import load_model
    from perceptual.tokens import load_token_media

    sa = by["synthetic_audio"]
    media = load_token_media(_token(project, "ba_02"), fps=FPS, sample_rate=16000)
    from avhead.video import read_audio

    source_audio, rate = read_audio(project / "rec" / "ba_02.mp4")
    est = load_model(project / "tiny.avhmm").visual_from_audio(
        source_audio.mean(axis=1), sample_rate=rate, fps=FPS
    )[media.source_frames, 1]
    lead = sa.extra["lead_frames"]
    opening_sa = mouth_opening(frames["synthetic_audio"], still=still)[lead : lead + media.n_frames]
    assert np.corrcoef(est, opening_sa)[0, 1] > 0.8
    # synthetic_true follows the corpus jaw drop of the frames shown, without lag
    clip = by["synthetic_true"]
    lead, n_tok = clip.extra["lead_frames"], clip.extra["token_frames"]
    jaw = Corpus.open(project / "corpus")["ba_02"].load_visual().visual[:, 1]
    opening = mouth_opening(frames["synthetic_true"], still=still)[lead : lead + n_tok]
    lag, r = best_lag(jaw[:n_tok], opening, max_lag=2)
    assert lag == 0 and r > 0.8


def test_overlap_refused_when_not_excluding(project, monkeypatch):
    monkeypatch.setenv("AVHEAD_CACHE", str(project / "cache"))
    with pytest.raises(StimulusError, match=r"2 tokens come from 2 utterances .*: ba_01, da_01"):
        build_stimuli(project / "p-false.toml", project / "refused", jobs=1)
    assert not (project / "refused" / "manifest.json").exists()


def test_a_frozen_synthesis_is_a_still_head_and_says_so(project, monkeypatch):
    from avhead.video import read_video

    monkeypatch.setenv("AVHEAD_CACHE", str(project / "cache"))
    real = project / "set"
    if not (real / "manifest.json").is_file():
        build_stimuli(project / "p-true.toml", real, jobs=1)
    out = project / "set-frozen"
    build_stimuli(project / "p-true.toml", out, jobs=1, degrade="frozen")
    a, b = load_stimulus_set(real), load_stimulus_set(out)
    assert b.meta["degrade"] == "frozen" and "degrade" not in a.meta
    ida, idb = ({c.condition: c.id for c in s.main if c.token == "ba_02"} for s in (a, b))
    for cond in ("audio_only", "natural"):
        assert ida[cond] == idb[cond]  # unchanged clips keep their ids
    for cond in ("synthetic_audio", "synthetic_true"):
        assert ida[cond] != idb[cond]
        frames = read_video(b[idb[cond]].path)[0]
        still = read_video(b[idb["audio_only"]].path)[0][0]
        assert np.abs(frames.astype(int) - still).mean(axis=(1, 2, 3)).max() < 1.5
    with pytest.raises(StimulusError, match="unknown degradation 'blur'"):
        build_stimuli(project / "p-true.toml", project / "set-x", jobs=1, degrade="blur")


def test_protocol_head_drive_blendshapes_renders_through_the_heads_own_shapes(data_dir):
    """[head] drive = "blendshapes": the synthetic conditions' head moves through ICT-FaceKit's
    ARKit expression deltas (avhead.retarget.arkit), and the stimulus fingerprint says so."""
    from types import SimpleNamespace

    from perceptual import _synthesis
    from perceptual.protocol_spec import HeadSpec

    def ctx(drive):
        protocol = SimpleNamespace(
            name="p", head=HeadSpec(name="ict-facekit", drive=drive), resolve_path=Path
        )
        return SimpleNamespace(protocol=protocol, head="ict-facekit", size=(64, 48))

    shapes, rule = _synthesis.talking_head(ctx("blendshapes")), _synthesis.talking_head(ctx(""))
    assert shapes.drive is not None and "jawOpen" in shapes.drive.names and rule.drive is None
    jaw = np.array([[0.0, 0.5, 0.0, 0.0]])
    open_shapes, open_rule = next(shapes.frames(jaw)), next(rule.frames(jaw))
    assert np.abs(open_shapes.astype(int) - shapes.still().astype(int)).sum() > 0
    assert np.abs(open_shapes.astype(int) - open_rule.astype(int)).sum() > 0
    fingerprints = {
        _synthesis.head_fingerprint(ctx(d).protocol, "ict-facekit") for d in ("", "blendshapes")
    }
    assert len(fingerprints) == 2
