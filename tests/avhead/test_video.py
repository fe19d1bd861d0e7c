import hashlib

import numpy as np
import pytest

from avhead.errors import ConfigError, VideoError
from avhead.video import VideoWriter, probe, read_audio, read_clip, write_video

FPS, SR = 25, 16000


def _tone_with_click(n_frames, click_frame):
    t = np.arange(int(n_frames / FPS * SR)) / SR
    audio = (0.2 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)
    start = int(click_frame / FPS * SR)
    audio[start : start + 80] = 0.9
    return audio, start


def _frames(n, size=(64, 48)):
    return [np.full((size[1], size[0], 3), (i * 10) % 250, np.uint8) for i in range(n)]


def test_round_trip_counts_duration_and_alignment(tmp_path):
    audio, click = _tone_with_click(30, 12)
    path = tmp_path / "clip.mp4"
    assert write_video(path, _frames(30), fps=FPS, audio=audio, sample_rate=SR) == 30
    info = probe(path)
    assert (info.n_frames, info.width, info.height, info.fps) == (30, 64, 48, 25.0)
    assert info.duration == pytest.approx(30 / FPS, abs=1e-3)
    clip = read_clip(path)
    assert clip.n_frames == 30
    np.testing.assert_allclose(clip.frame_times, np.arange(30) / FPS, atol=1e-6)
    assert clip.sample_rate == SR
    # AAC pads the end to whole codec frames, never the start: the click stays in place.
    assert clip.audio.shape[0] >= audio.shape[0]
    assert abs(int(np.argmax(np.abs(clip.audio[:, 0]) > 0.7)) - click) <= 2
    assert [round(float(f.mean()) / 10) for f in clip.frames[:4]] == [0, 1, 2, 3]


def test_same_input_same_bytes(tmp_path):
    audio, _ = _tone_with_click(10, 3)
    digests = []
    for name in ("a.mp4", "b.mp4"):
        write_video(tmp_path / name, _frames(10), fps=FPS, audio=audio, sample_rate=SR)
        digests.append(hashlib.sha256((tmp_path / name).read_bytes()).hexdigest())
    assert digests[0] == digests[1]


def test_fractional_fps_and_no_audio(tmp_path):
    path = tmp_path / "ntsc.mp4"
    write_video(path, _frames(8), fps=30000 / 1001)
    info = probe(path)
    assert info.fps == pytest.approx(29.97, abs=0.01) and not info.has_audio
    assert read_clip(path).audio is None


def test_failed_write_leaves_nothing(tmp_path):
    path = tmp_path / "out.mp4"
    with pytest.raises(RuntimeError), VideoWriter(path, fps=FPS, size=(64, 48)) as writer:
        writer.write(_frames(1)[0])
        raise RuntimeError("renderer crashed")
    assert list(tmp_path.iterdir()) == []


def test_wrong_frame_shape(tmp_path):
    with (
        pytest.raises(
            ConfigError, match=r"frame 1: expected shape \(48, 64, 3\), got \(48, 66, 3\)"
        ),
        VideoWriter(tmp_path / "x.mp4", fps=FPS, size=(64, 48)) as writer,
    ):
        writer.write(_frames(1)[0])
        writer.write(np.zeros((48, 66, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_odd_size_refused(tmp_path):
    with pytest.raises(ConfigError, match="positive and even"):
        VideoWriter(tmp_path / "x.mp4", fps=FPS, size=(63, 48))


def test_nan_audio_refused(tmp_path):
    with pytest.raises(ConfigError, match="NaN"):
        VideoWriter(
            tmp_path / "x.mp4",
            fps=FPS,
            size=(64, 48),
            audio=np.array([0.0, np.nan], np.float32),
            sample_rate=SR,
        )


def test_missing_file():
    with pytest.raises(VideoError, match="does not exist"):
        probe("/nonexistent/clip.mpg")


def test_not_a_video(tmp_path):
    bogus = tmp_path / "notes.mpg"
    bogus.write_text("this is not a video")
    with pytest.raises(VideoError, match=r"notes\.mpg"):
        read_clip(bogus)


def test_audio_only_file_has_no_video(tmp_path):
    import soundfile as sf

    wav = tmp_path / "speech.wav"
    sf.write(wav, np.zeros(1600, np.float32), SR)
    samples, rate = read_audio(wav)
    assert rate == SR and samples.shape == (1600, 1)
    with pytest.raises(VideoError, match="expected a video stream"):
        probe(wav)


@pytest.mark.realdata
def test_grid_clip(data_dir):
    clip = read_clip(data_dir / "grid/s1/video/bbaf2n.mpg")
    assert clip.frames.shape == (75, 288, 360, 3)
    assert clip.fps == 25.0 and clip.sample_rate == 44100
    assert clip.audio.shape[1] == 2
    assert clip.audio.shape[0] / 44100 == pytest.approx(3.0, abs=0.05)
