"""Frame rates other than GRID's 25 fps end to end: 30, 50, 60 and NTSC's 29.97 (30000/1001).

Per rate, on small synthetic material: clips written at the rate are built into a corpus (the
corpus builder's stand-in tracker), a synthetic corpus at the rate trains a tiny model (audio
features frame-synchronous with the video), HMM inversion gives one row per frame at the rate,
a head is rendered at it, and a stimulus set is made at it from clips recorded at it.
"""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest

from avhead.corpus.build import build_corpus
from avhead.corpus.sources import video_sources
from avhead.synthetic import make_synthetic_corpus, speech_from_visual, visual_trajectory
from avhead.training import TrainingSettings, train_model
from avhead.video import probe, write_video
from tests.avhead.corpus_doubles import FakeConfig, fake_track

RATES = [30.0, 50.0, 60.0, 30000 / 1001]
IDS = ["30", "50", "60", "29.97"]
SR = 16000


def _clips(folder, fps: float, n: int = 3, seconds: float = 1.2):
    """Clips at ``fps`` whose frame colours follow a synthetic mouth trajectory (what the
    stand-in tracker reads) and whose sound follows it too."""
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(n):
        rng = np.random.default_rng(k)
        n_frames = round(seconds * fps)
        visual, segments = visual_trajectory(n_frames, fps=fps, rng=rng)
        y = speech_from_visual(visual, segments, fps=fps, sample_rate=SR, rng=rng)
        frames = np.zeros((n_frames, 32, 32, 3), np.uint8)
        frames[:] = np.clip(100 + 80 * visual[:, None, None, :3], 0, 199).astype(np.uint8)
        write_video(folder / f"ba_{k + 1}.mp4", frames, fps=fps, audio=y, sample_rate=SR)
    return folder


@pytest.mark.parametrize("fps", RATES, ids=IDS)
def test_rate_end_to_end(fps, tmp_path, data_dir, monkeypatch):
    monkeypatch.setenv("AVHEAD_CACHE", str(tmp_path / "cache"))
    rate = Fraction(fps).limit_denominator(1001)
    # 1. the corpus builder keeps the clips' rate and cuts the audio to their frames
    clips = _clips(tmp_path / "clips", fps)
    assert abs(probe(clips / "ba_1.mp4").fps - float(rate)) < 1e-6
    report = build_corpus(
        video_sources(clips), tmp_path / "built", tracker=fake_track,
        tracker_config=FakeConfig(), jobs=1, person=None,
    )  # fmt: skip
    from avhead.corpus.format import Corpus

    built = Corpus.open(report.root)
    assert abs(built.fps - float(rate)) < 1e-6
    for utt in built.utterances:
        y, sr = utt.load_audio()
        assert y.size == round(utt.n_frames * sr / built.fps)
        assert utt.n_frames == round(1.2 * fps)

    # 2-3. features at the rate, training, inversion one row per frame
    corpus = make_synthetic_corpus(
        tmp_path / "synthetic", n_utterances=6, duration_s=(1.0, 1.5), fps=fps, random_state=1
    )
    settings = TrainingSettings(n_states=3, n_mixtures=1, n_iter=3, covariance="diag")
    model = train_model(corpus, settings=settings)
    assert model.fps == pytest.approx(fps)
    utt = corpus.split("test")[0]
    y, sr = utt.load_audio()
    visual = model.visual_from_audio(y, sample_rate=sr)
    assert visual.shape == (utt.n_frames, 4)
    model_path = model.save(tmp_path / "m.avhmm")

    # 4. rendering at the model's rate (the audio track covers exactly the frames)
    import soundfile as sf

    from avhead.candide import load_candide
    from avhead.cli import main
    from avhead.face.calibration import save_calibration
    from avhead.face.head import load_head
    from tests.avhead._synthetic_heads import synthetic_head, true_calibration

    (tmp_path / "head").mkdir()
    head = synthetic_head(tmp_path / "head", load_candide(data_dir / "candide3/candide3.wfm"))
    cal = save_calibration(true_calibration(load_head(head)), tmp_path / "head" / "cal.json")
    speech = tmp_path / "speech.wav"
    sf.write(speech, y[: sr // 2], sr)
    out = tmp_path / "talk.mp4"
    assert main(["-q", "animate", str(speech), "--model", str(model_path), "--head", str(head),
                 "--calibration", str(cal), "--size", "48x48", "-o", str(out)]) == 0  # fmt: skip
    info = probe(out)
    assert abs(info.fps - float(rate)) < 1e-6
    assert abs(info.n_frames - (sr // 2) / sr * fps) < 1

    # 5. a stimulus set at the rate from tokens recorded at it (trimmed to their speech)
    from perceptual.stimuli import build_stimuli

    protocol = tmp_path / "p.toml"
    protocol.write_text(
        f"""name = "rate"
seed = 1
conditions = ["audio_only", "natural"]
snrs_db = [0.0]
[response]
labels = ["ba"]
[practice]
trials = 0
[noise]
lead_s = 0.1
lag_s = 0.1
type = "white"
[output]
width = 32
height = 32
fps = {fps!r}
sample_rate = 16000
[tokens]
source = "folder"
path = "{clips}"
max_per_label = 1
trim = "energy"
""",
        encoding="utf-8",
    )
    result = build_stimuli(protocol, tmp_path / "set", jobs=1)
    manifest = json.loads((tmp_path / "set" / "manifest.json").read_text(encoding="utf-8"))
    assert result.n_clips == 2
    for row in manifest["clips"]:
        clip = probe(tmp_path / "set" / row["file"])
        assert abs(clip.fps - float(rate)) < 1e-6
        assert (
            clip.n_frames
            == row["n_frames"]
            == row["lead_frames"] + row["token_frames"] + row["lag_frames"]
        )
        assert row["lead_frames"] == round(0.1 * fps)
