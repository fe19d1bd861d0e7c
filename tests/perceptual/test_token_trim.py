"""Tokens cut from longer takes: speech-activity trimming, takes, choice (perceptual.tokens)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from avhead.activity import speech_span
from avhead.video import read_audio, write_video
from perceptual.errors import ProtocolError, StimulusError
from perceptual.protocol import parse_protocol
from perceptual.stimuli import build_stimuli, load_stimulus_set
from perceptual.tokens import (
    Token,
    count_takes,
    folder_tokens,
    load_token_audio,
    load_token_media,
    number_takes,
    select_per_label,
    trim_tokens,
)

RATE = 16000
FPS = 25.0


def _take(path: Path, *, onsets, duration_s=3.0, syllable_s=0.35, noise_db=-60.0, seed=0):
    """A take of ``duration_s`` with low background noise and a syllable at each onset."""
    rng = np.random.default_rng(seed)
    n = round(duration_s * RATE)
    y = rng.normal(0, 10 ** (noise_db / 20), n)
    for k, onset in enumerate(onsets):
        idx = np.arange(round(onset * RATE), round((onset + syllable_s) * RATE))
        t = (idx - idx[0]) / RATE
        f0 = 120 + 20 * k
        body = sum(np.sin(2 * np.pi * f0 * h * t) / h for h in range(1, 10))
        y[idx] += 0.2 * body * np.minimum(1, (syllable_s - t) / 0.05)  # sudden onset, fade out
    n_frames = round(duration_s * FPS)
    frames = np.full((n_frames, 48, 48, 3), 90, np.uint8)
    frames[:, 20:28, 10:38] = np.linspace(100, 220, n_frames, dtype=np.uint8)[:, None, None, None]
    write_video(path, frames, fps=FPS, audio=y.astype(np.float32), sample_rate=RATE)
    return path


@pytest.fixture(scope="module")
def takes(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("takes") / "rec"
    folder.mkdir()
    # onsets off the frame grid (25 fps: 40 ms frames)
    _take(folder / "ba_1.mp4", onsets=[1.317], seed=1)
    _take(folder / "ba_2.mp4", onsets=[1.862], seed=2, noise_db=-45)
    _take(folder / "da_1.mp4", onsets=[0.951], seed=3)
    _take(folder / "da_2.mp4", onsets=[2.123], seed=4, noise_db=-50)
    return folder


TRUE_ONSETS = {"ba_1": 1.317, "ba_2": 1.862, "da_1": 0.951, "da_2": 2.123}


def test_trimmed_tokens_start_at_the_margin(takes):
    tokens = folder_tokens(takes, labels=["ba", "da"])
    trimmed = trim_tokens(tokens, method="energy", before_s=0.08, after_s=0.1)
    for tok in trimmed:
        true = TRUE_ONSETS[tok.id]
        assert abs(tok.speech_start_s - true) < 0.01
        assert tok.start_s == pytest.approx(tok.speech_start_s - 0.08, abs=1e-6)
        assert tok.end_s == pytest.approx(tok.speech_end_s + 0.1, abs=1e-6)
        assert abs(tok.speech_end_s - (true + 0.35)) < 0.03
        # the cut audio's own speech starts at the margin (sample-exact cut, not frames)
        audio = load_token_audio(tok, fps=FPS, sample_rate=RATE)
        onset, _ = speech_span(audio, sample_rate=RATE)
        assert abs(onset - 0.08) < 0.02
        media = load_token_media(tok, fps=30.0, sample_rate=RATE)
        assert media.n_frames == round((tok.end_s - tok.start_s) * 30)
        assert media.source_frames[0] == int(tok.start_s * FPS + 1e-6)
    # the take's own SNR: quieter background, better SNR
    snr = {t.id: t.snr_db for t in trimmed}
    assert snr["ba_1"] > snr["ba_2"] + 10 and snr["da_1"] > snr["da_2"]


def test_vad_and_fixed_length(takes):
    tokens = folder_tokens(takes, labels=["ba", "da"])
    fixed = trim_tokens(tokens, method="vad", before_s=0.1, length_s=0.6)
    for tok in fixed:
        assert abs(tok.speech_start_s - TRUE_ONSETS[tok.id]) < 0.02
        assert tok.end_s - tok.start_s == pytest.approx(0.6, abs=1e-6)
        assert load_token_audio(tok, fps=FPS, sample_rate=RATE).size == round(0.6 * RATE)


def test_several_tokens_per_file_from_a_csv(tmp_path):
    folder = tmp_path / "rec"
    folder.mkdir()
    _take(folder / "session1.mp4", onsets=[0.7, 2.3, 3.9], duration_s=5.0)
    (folder / "tokens.csv").write_text(
        "file,start,end,label\n"
        "session1.mp4,0.2,1.6,ba\nsession1.mp4,1.8,3.2,da\nsession1.mp4,3.4,4.9,ba\n",
        encoding="utf-8",
    )
    tokens = folder_tokens(
        folder, labels=["ba", "da"], labelling="csv", csv_path=folder / "tokens.csv"
    )
    trimmed = number_takes(trim_tokens(tokens, before_s=0.05, after_s=0.05))
    assert [round(t.speech_start_s, 2) for t in trimmed] == [0.7, 2.3, 3.9]
    assert [(t.label, t.take) for t in trimmed] == [("ba", 1), ("da", 1), ("ba", 2)]
    assert trimmed[1].id == "session1:1.8-3.2"
    assert trimmed[1].start_s == pytest.approx(2.25, abs=0.006)
    assert count_takes(trimmed, ["ba", "da"]) == {"ba": 2, "da": 1}
    first, spare = select_per_label(trimmed, labels=["ba", "da"], max_per_label=1, seed=0,
                                    choose="first")  # fmt: skip
    assert [t.take for t in first if t.label == "ba"] == [1] and len(spare) == 1


def test_choice_by_snr(takes):
    tokens = trim_tokens(folder_tokens(takes, labels=["ba", "da"]))
    kept, _ = select_per_label(tokens, labels=["ba", "da"], max_per_label=1, seed=0, choose="snr")
    assert [t.id for t in kept] == ["ba_1", "da_1"]
    with pytest.raises(StimulusError, match="choose = 'snr' needs each take's SNR"):
        select_per_label(
            folder_tokens(takes, labels=["ba", "da"]),
            labels=["ba", "da"],
            max_per_label=1,
            seed=0,
            choose="snr",
        )
    with pytest.raises(StimulusError, match="choose must be"):
        select_per_label(tokens, labels=["ba"], max_per_label=1, seed=0, choose="best")


def test_no_speech_is_an_error(tmp_path):
    folder = tmp_path / "rec"
    folder.mkdir()
    _take(folder / "ba_1.mp4", onsets=[], duration_s=1.0)
    with pytest.raises(StimulusError, match=r"token ba_1: no speech found in .*ba_1.mp4"):
        trim_tokens(folder_tokens(folder, labels=["ba"]))
    tok = Token(id="x", label="ba", video=folder / "ba_1.mp4", utterance="x", start_s=0.5,
                end_s=0.505)  # fmt: skip
    with pytest.raises(StimulusError, match="holds no audio"):
        trim_tokens([tok])


def test_protocol_trim_keys_validated():
    base = 'name = "t"\nseed = 1\nconditions = ["audio_only"]\nsnrs_db = [0.0]\n'
    base += '[response]\nlabels = ["ba"]\n[tokens]\nsource = "folder"\npath = "x"\n'
    p = parse_protocol(base + 'trim = "energy"\ntrim_length_s = 0.8\nchoose = "snr"\n')
    assert p.tokens.trimmed and p.tokens.trim_length_s == 0.8 and p.tokens.choose == "snr"
    with pytest.raises(ProtocolError, match=r"tokens.trim must be one of"):
        parse_protocol(base + 'trim = "loud"\n')
    with pytest.raises(ProtocolError, match=r"tokens.trim_before_s must be >= 0"):
        parse_protocol(base + "trim_before_s = -0.1\n")
    with pytest.raises(ProtocolError, match=r"tokens.choose must be one of"):
        parse_protocol(base + 'choose = "best"\n')


PROTOCOL = """
name = "trimmed"
seed = 5
conditions = ["audio_only"]
snrs_db = [30.0]
[response]
labels = ["ba", "da"]
[practice]
trials = 0
[noise]
lead_s = 0.2
lag_s = 0.2
ramp_s = 0.02
type = "white"
[output]
width = 48
height = 48
sample_rate = 16000
[tokens]
source = "folder"
path = "rec"
max_per_label = 1
trim = "energy"
trim_before_s = 0.12
trim_after_s = 0.1
choose = "snr"
"""


def test_stimuli_build_with_trimming(takes, tmp_path):
    (takes.parent / "trim.toml").write_text(PROTOCOL, encoding="utf-8")
    out = tmp_path / "set"
    result = build_stimuli(takes.parent / "trim.toml", out, jobs=1)
    assert result.n_clips == 2
    manifest = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    assert manifest["plan"]["takes_per_label"] == {"ba": 2, "da": 2}
    assert manifest["plan"]["trim"]["method"] == "energy"
    lead = 0.2 + 0.12  # the noise lead, then the set margin before the speech
    for clip in load_stimulus_set(out):
        row = next(r for r in manifest["clips"] if r["id"] == clip.id)
        assert row["token"] in ("ba_1", "da_1")  # the takes of the best SNR
        assert row["speech_onset_in_clip_s"] == pytest.approx(lead, abs=0.001)
        # in the encoded clip (30 dB SNR) the speech starts within 20 ms of the set lead
        y, rate = read_audio(out / row["file"])
        onset, _ = speech_span(y.mean(axis=1), sample_rate=rate, rise_db=10.0, range_db=20.0)
        assert abs(onset - lead) < 0.02, (row["token"], onset)
