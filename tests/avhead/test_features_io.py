"""load_audio: sound files, videos' audio tracks, and every bad input as a clear AudioError."""

from __future__ import annotations

import re

import numpy as np
import pytest
import soundfile as sf

from avhead.cli import main
from avhead.errors import AudioError
from avhead.features import audio_features, load_audio

SR = 11025


def _tone(seconds=1.0, sr=SR, freq=440.0, amp=0.3):
    t = np.arange(round(seconds * sr)) / sr
    return (amp * np.sin(2 * np.pi * freq * t)).astype(np.float32)


def _peak_hz(y, sr):
    spectrum = np.abs(np.fft.rfft(y * np.hanning(y.size)))
    return np.argmax(spectrum) * sr / y.size


@pytest.mark.parametrize("fmt", ["wav", "flac", "ogg"])
def test_reads_sound_files(tmp_path, fmt):
    path = tmp_path / f"tone.{fmt}"
    sf.write(path, _tone(), SR)
    y, sr = load_audio(path)
    assert sr == SR and y.dtype == np.float32 and y.ndim == 1
    assert y.shape[0] == SR
    assert _peak_hz(y, sr) == pytest.approx(440, abs=2)


def test_stereo_is_averaged(tmp_path):
    left, right = _tone(freq=440), _tone(freq=1000, amp=0.1)
    path = tmp_path / "stereo.wav"
    sf.write(path, np.column_stack([left, right]), SR, subtype="FLOAT")
    y, _ = load_audio(path)
    np.testing.assert_allclose(y, (left + right) / 2, atol=1e-7)


def test_resamples_on_request_keeping_time(tmp_path):
    y44 = np.zeros(44100, np.float32)
    y44[22050] = 1.0  # an impulse at 0.5 s
    path = tmp_path / "click.wav"
    sf.write(path, y44, 44100, subtype="FLOAT")
    y, sr = load_audio(path, sample_rate=SR)
    assert sr == SR and y.shape[0] == SR
    assert abs(int(np.argmax(np.abs(y))) - SR // 2) <= 1
    tone, _ = load_audio(_write(tmp_path / "t.wav", _tone(sr=44100), 44100), sample_rate=SR)
    assert _peak_hz(tone, SR) == pytest.approx(440, abs=2)


def _write(path, y, sr, **kw):
    sf.write(path, y, sr, **kw)
    return path


def test_reads_the_audio_track_of_a_video(tmp_path):
    from avhead.video import write_video

    fps, sr = 25, 16000
    audio = _tone(seconds=1.2, sr=sr, freq=800)
    click = round(0.5 * sr)
    audio[click : click + 40] = 0.9
    frames = [np.full((48, 64, 3), 100, np.uint8)] * 30
    path = tmp_path / "talk.mp4"
    write_video(path, frames, fps=fps, audio=audio, sample_rate=sr)
    y, rate = load_audio(path)
    assert rate == sr and y.ndim == 1 and y.dtype == np.float32
    assert abs(int(np.argmax(y > 0.7)) - click) <= 2  # sample 0 is the start of frame 0
    assert audio_features(y, sr=rate, fps=fps, n_frames=30).shape == (30, 77)


@pytest.mark.realdata
def test_reads_a_grid_clip(data_dir):
    y, sr = load_audio(data_dir / "grid" / "s1" / "video" / "bbaf2n.mpg", sample_rate=SR)
    assert sr == SR and 2.9 < y.shape[0] / sr <= 3.0
    o = audio_features(y, sr=sr, fps=25, n_frames=75)
    assert o.shape == (75, 77) and np.isfinite(o).all()


# --------------------------------------------------------------------------- bad inputs


def _error(path, **kwargs) -> str:
    with pytest.raises(AudioError) as info:
        load_audio(path, **kwargs)
    message = str(info.value)
    assert str(path) in message  # every message names the file
    return message


def test_empty_file(tmp_path):
    path = tmp_path / "take1.wav"
    path.write_bytes(b"")
    assert re.search(r"is empty \(0 bytes\): expected a sound file", _error(path))


def test_no_samples(tmp_path):
    path = _write(tmp_path / "take2.wav", np.zeros(0, np.float32), SR)
    assert "holds no audio samples: expected at least one" in _error(path)


def test_nan_samples(tmp_path):
    y = _tone()
    y[[100, 5000]] = [np.nan, np.inf]
    path = _write(tmp_path / "take3.wav", y, SR, subtype="FLOAT")
    message = _error(path)
    assert (
        "expected finite samples, found 2 NaN or infinite value(s), the first at sample 100"
        in message
    )


def test_six_channels(tmp_path):
    path = _write(tmp_path / "take3.wav", np.tile(_tone()[:, None], (1, 6)), SR)
    assert _error(path) == f"expected audio of 1 or 2 channels, got 6 in {path}"


@pytest.mark.parametrize("name", ["notes.wav", "noise.bin"])
def test_not_audio(tmp_path, rng, name):
    path = tmp_path / name
    content = b"these are my notes, not audio\n" * 40 if name == "notes.wav" else rng.bytes(5000)
    path.write_bytes(content)
    message = _error(path)
    assert "is not audio: expected a sound file (WAV, FLAC, OGG...) or a video" in message


def test_an_image_is_a_video_without_audio(tmp_path):
    import cv2

    path = tmp_path / "face.png"
    cv2.imwrite(str(path), np.zeros((24, 32, 3), np.uint8))
    assert "has no audio track: expected a video with audio, found only 32x24 video" in _error(path)


def test_a_video_without_audio(tmp_path):
    from avhead.video import write_video

    path = tmp_path / "silent.mp4"
    write_video(path, [np.zeros((48, 64, 3), np.uint8)] * 5, fps=25)
    assert "has no audio track: expected a video with audio" in _error(path)


@pytest.mark.parametrize("fmt", ["wav", "flac", "ogg"])
def test_truncated_file(tmp_path, fmt):
    whole = _write(tmp_path / f"whole.{fmt}", _tone(seconds=2.0), SR)
    path = tmp_path / f"cut.{fmt}"
    path.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    message = _error(path)
    assert "is truncated" in message
    if fmt == "wav":
        assert re.search(r"header declares 44100 bytes of audio data, the file holds \d+", message)


def test_missing_file_and_folder(tmp_path):
    assert "does not exist" in _error(tmp_path / "nope.wav")
    assert "is not a file" in _error(tmp_path)


# --------------------------------------------------------------------------- CLI


def test_features_command_writes_npy_and_csv(tmp_path, capsys):
    path = _write(tmp_path / "speech.wav", _tone(seconds=1.0, sr=22050), 22050)
    out = tmp_path / "feats.npy"
    assert main(["features", str(path), "-o", str(out), "--fps", "30", "--context", "1"]) == 0
    assert np.load(out).shape == (30, 33)
    assert "30 frames x 33 features" in capsys.readouterr().out
    csv = tmp_path / "feats.csv"
    assert main(["features", str(path), "-o", str(csv), "--config", '{"n_mfcc": 5}']) == 0
    lines = csv.read_text().splitlines()
    assert lines[0].split(",")[:2] == ["c1_t-3", "c2_t-3"] and len(lines) == 26
    assert len(lines[1].split(",")) == 35


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ([], "is not audio"),
        (["--config", '{"n_mfcc": -2}'], "n_mfcc must be an integer >= 1"),
        (["--config", "missing.json"], "no such file"),
        (["--config", "{oops"], "not valid JSON"),
    ],
)
def test_features_command_errors_exit_2_and_write_nothing(tmp_path, capsys, extra, message):
    path = tmp_path / "text.wav"
    path.write_text("not audio\n" * 20)
    source = _write(tmp_path / "ok.wav", _tone(), SR) if extra else path
    out = tmp_path / "feats.npy"
    assert main(["features", str(source), "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error: ") and message in err and err.count("\n") == 1
    assert list(tmp_path.glob("feats*")) == [] and list(tmp_path.glob(".feats*")) == []


def test_features_command_refuses_unknown_output_type(tmp_path, capsys):
    path = _write(tmp_path / "ok.wav", _tone(), SR)
    assert main(["features", str(path), "-o", str(tmp_path / "f.txt")]) == 2
    assert "expected a .npy or .csv file name" in capsys.readouterr().err
