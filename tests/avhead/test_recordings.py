"""``avhead recordings check``: per-clip checks of a lab's recordings (avhead.recordings)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from avhead.activity import frame_levels, speech_span
from avhead.cli import main
from avhead.errors import AudioError, ConfigError
from avhead.recordings import check_recordings
from avhead.video import write_video

SR = 16000


def _audio(n_frames: int, fps: float, *, onset=0.6, noise_db=-65.0, gain=0.2, seed=0):
    rng = np.random.default_rng(seed)
    n = round(n_frames / fps * SR)
    y = rng.normal(0, 10 ** (noise_db / 20), n)
    idx = np.arange(round(onset * SR), min(n, round((onset + 0.5) * SR)))
    t = idx / SR
    y[idx] += gain * np.sin(2 * np.pi * 150 * t) * np.sin(np.pi * (t - onset) / 0.5)
    return y.astype(np.float32)


@pytest.fixture(scope="module")
def folder(tmp_path_factory, data_dir):
    from avhead.candide import load_candide
    from avhead.tracking.synthetic import render_sequence
    from avhead.video import read_video

    frame = read_video(data_dir / "grid" / "s1" / "video" / "bbaf2n.mpg", max_frames=1)[0][0]
    n = 30
    seq = render_sequence(
        frame, np.zeros((n, 6)), np.zeros((n, 4)), candide=load_candide(), noise=2.0,
        rng=np.random.default_rng(0),
    )  # fmt: skip
    root = tmp_path_factory.mktemp("recordings")
    write_video(root / "good.mp4", seq.frames, fps=25, audio=_audio(n, 25), sample_rate=SR)
    loud = np.clip(_audio(n, 25, gain=3.0, noise_db=-20), -1, 1)
    write_video(root / "loud.mp4", seq.frames, fps=25, audio=loud, sample_rate=SR)
    blank = np.full((n, 288, 360, 3), 120, np.uint8)
    write_video(root / "noface.mp4", blank, fps=25, audio=_audio(n, 25), sample_rate=SR)
    write_video(root / "other_rate.mp4", seq.frames, fps=30, audio=_audio(n, 30), sample_rate=SR)
    write_video(root / "silent.mp4", seq.frames, fps=25)
    return root


@pytest.fixture(scope="module")
def checks(folder):
    paths = sorted(folder.glob("*.mp4"))
    return {c.path.stem: c for c in check_recordings(paths, max_seconds=1.0)}


def test_a_good_clip_passes(checks):
    good = checks["good"]
    assert good.usable, [(i.name, i.status, i.value) for i in good.items]
    for name in ("container", "resolution", "fps", "duration", "audio", "snr", "face",
                 "face_size", "pose", "tracking", "highlights", "shadows", "start"):  # fmt: skip
        assert good.item(name).status == "ok", (name, good.item(name).value)
    assert good.info["video_codec"] == "h264" and good.info["audio_codec"] == "aac"
    assert good.item("snr").detail["snr_db"] > 40
    assert 70 < good.item("face_size").detail["scale_px_per_unit"] < 90
    assert good.item("pose").detail["max_abs_deg"] < 5


def test_problems_are_found_with_advice(checks):
    loud = checks["loud"]
    assert (
        loud.item("clipping").status == "fail" and "microphone gain" in loud.item("clipping").advice
    )
    assert loud.item("snr").status in ("warn", "fail") and "quiet room" in loud.item("snr").advice
    assert not loud.usable
    noface = checks["noface"]
    assert noface.item("face").status == "fail" and not noface.usable
    assert checks["other_rate"].item("fps").status == "fail"
    assert "one frame rate" in checks["other_rate"].item("fps").advice
    assert checks["silent"].item("container").status == "fail"


def test_cli_table_json_and_exit_codes(folder, tmp_path, capsys):
    assert main(["recordings", "check", str(folder), "--max-seconds", "1"]) == 1
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert lines[0].split()[:3] == ["clip", "size", "fps"]
    assert any(line.startswith("good.mp4") and line.rstrip().endswith("ok") for line in lines)
    assert any("UNUSABLE" in line for line in lines)
    assert "5 clip(s): 1 ok" in out.out and "unusable clip(s)" in out.err
    assert main(["recordings", "check", str(folder), "--json", "--no-track"]) == 1
    payload = json.loads(capsys.readouterr().out)
    assert {c["clip"] for c in payload["clips"]} == {p.name for p in folder.glob("*.mp4")}
    assert "silent.mp4" in payload["unusable"]
    good = tmp_path / "good"
    good.mkdir()
    (good / "good.mp4").write_bytes((folder / "good.mp4").read_bytes())
    assert main(["-q", "recordings", "check", str(good), "--max-seconds", "1"]) == 0
    capsys.readouterr()
    assert main(["recordings", "check", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]
    assert main(["recordings", "check", str(good), "--max-seconds", "0"]) == 2
    assert "--max-seconds must be a positive" in capsys.readouterr().err


def test_activity_levels_and_bad_input():
    y = _audio(50, 25, onset=0.8)
    levels = frame_levels(y, sample_rate=SR)
    assert levels.floor_db == pytest.approx(-65, abs=2) and levels.snr_db > 40
    onset, offset = speech_span(y, sample_rate=SR)
    assert abs(onset - 0.8) < 0.06 and abs(offset - 1.3) < 0.06  # a smooth (sine) envelope
    assert speech_span(np.zeros(SR), sample_rate=SR) is None
    with pytest.raises(ConfigError, match="speech activity method must be one of"):
        speech_span(y, sample_rate=SR, method="loud")
    with pytest.raises(AudioError, match="expected a mono waveform"):
        frame_levels(np.zeros((2, 3, 4)), sample_rate=SR)
    with pytest.raises(ConfigError, match="sample_rate must be an integer"):
        frame_levels(y, sample_rate=10)
    with pytest.raises(ConfigError, match="no recordings to check"):
        check_recordings([])
