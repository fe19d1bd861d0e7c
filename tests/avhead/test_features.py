"""Frame-synchronous MFCCs: frame count, timing, context stacking, end-to-end features."""

from __future__ import annotations

import numpy as np
import pytest

from avhead.errors import AudioError, ConfigError
from avhead.features import (
    FeatureConfig,
    audio_features,
    frame_times,
    mfcc_frames,
    n_video_frames,
    stack_context,
    window_starts,
)

SR = 11025


def _noise(rng, seconds, sr=SR, level=1e-3):
    return level * rng.standard_normal(round(seconds * sr))


# --------------------------------------------------------------------------- frame count


@pytest.mark.parametrize(
    ("fps", "seconds", "expected"),
    [(25, 3.0, 75), (30, 3.0, 90), (30000 / 1001, 3.0, 89), (25, 2.99, 74), (30, 2.99, 89)],
)
def test_frame_count_is_whole_video_frames(rng, fps, seconds, expected):
    y = _noise(rng, seconds)
    assert n_video_frames(y.shape[0], sr=SR, fps=fps) == expected
    assert mfcc_frames(y, sr=SR, fps=fps).shape == (expected, 11)
    assert audio_features(y, sr=SR, fps=fps).shape == (expected, 77)


@pytest.mark.parametrize("fps", [25, 30])
def test_frame_count_survives_resampling(rng, fps):
    y = _noise(rng, 3.0, sr=44100)
    assert audio_features(y, sr=44100, fps=fps).shape == (3 * fps, 77)
    # one sample short of 3 s is one frame fewer, whatever the rate
    assert audio_features(y[:-1], sr=44100, fps=fps).shape == (3 * fps - 1, 77)


def test_explicit_frame_count_pads_or_truncates(rng):
    y = _noise(rng, 2.978)  # GRID clips' audio is a little shorter than their 75 frames
    assert mfcc_frames(y, sr=SR, fps=25).shape[0] == 74
    full = mfcc_frames(y, sr=SR, fps=25, n_frames=75)
    assert full.shape == (75, 11) and np.isfinite(full).all()
    np.testing.assert_allclose(mfcc_frames(y, sr=SR, fps=25, n_frames=10), full[:10])


# --------------------------------------------------------------------------- timing


@pytest.mark.parametrize("fps", [25, 30, 29.97])
def test_windows_are_centred_on_frame_intervals_without_drift(fps):
    length = 441
    n = 200_000  # ~2 hours of frames: the fractional hop must not accumulate error
    starts = window_starts(n, sr=SR, fps=fps, length=length)
    centres = frame_times(n, fps=fps) * SR
    assert np.abs(starts + length / 2 - centres).max() <= 0.5 + 1e-6
    np.testing.assert_allclose(frame_times(3, fps=fps), np.array([0.5, 1.5, 2.5]) / fps)


def test_30_fps_hop_is_fractional_and_windows_tile_at_25():
    # frame k's centre is (k + 0.5) * 367.5 samples; the 441-sample window starts 220.5 before
    assert window_starts(4, sr=SR, fps=30, length=441).tolist() == [-37, 331, 698, 1066]
    assert window_starts(4, sr=SR, fps=25, length=441).tolist() == [0, 441, 882, 1323]


@pytest.mark.parametrize("fps", [25, 30])
def test_each_frame_matches_librosa_on_its_own_window(rng, fps):
    """Row k is librosa's MFCC of exactly the samples of frame k's window."""
    import librosa

    config = FeatureConfig()
    y = rng.standard_normal(SR)
    a = mfcc_frames(y, sr=SR, fps=fps, config=config)
    emphasised = librosa.effects.preemphasis(y, coef=config.preemphasis, zi=0.0)
    length, n_fft = config.window_samples, config.fft_size(SR)
    starts = window_starts(a.shape[0], sr=SR, fps=fps, length=length)
    for k in (3, 10, 17):
        left = starts[k] - (n_fft - length) // 2  # librosa centres the window in the FFT frame
        S = librosa.feature.melspectrogram(
            y=emphasised[left : left + n_fft],
            sr=SR,
            n_fft=n_fft,
            hop_length=n_fft,
            win_length=length,
            window=config.window,
            center=False,
            power=2.0,
            n_mels=config.n_mels,
            fmin=config.fmin,
            fmax=SR / 2,
            htk=config.htk,
        )
        log_mel = librosa.power_to_db(S, ref=1.0, amin=config.log_floor, top_db=None)
        ref = librosa.feature.mfcc(S=log_mel, n_mfcc=12, norm="ortho")[1:, 0]
        np.testing.assert_allclose(a[k], ref, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("fps", [25, 30])
@pytest.mark.parametrize("frame", [0, 7, 42, -1])
def test_a_click_lands_in_its_frame(rng, fps, frame):
    seconds = 2.0
    n_frames = round(seconds * fps)
    frame = frame % n_frames
    t = np.arange(round(seconds * SR)) / SR
    background = 0.01 * np.sin(2 * np.pi * 220 * t) + _noise(rng, seconds)
    y = background.copy()
    click_at = round((frame + 0.4) / fps * SR)  # inside frame `frame`, off its centre
    y[click_at] += 0.8
    diff = np.linalg.norm(
        mfcc_frames(y, sr=SR, fps=fps) - mfcc_frames(background, sr=SR, fps=fps), axis=1
    )
    assert int(np.argmax(diff)) == frame
    others = np.delete(diff, frame)
    assert others.max() < 1e-6 < diff[frame]  # no other window contains the click


@pytest.mark.parametrize(
    ("fps", "untouched", "toned"),
    [
        # 25 fps: 40 ms windows tile the frames exactly, so only frames 10..19 see the burst
        (25, [*range(10), *range(20, 50)], range(10, 20)),
        # 30 fps: windows reach 20 ms either side of the centre; 9 and 20 overlap the edges
        (30, [*range(9), *range(21, 60)], range(10, 20)),
    ],
)
def test_a_tone_burst_occupies_its_frames(rng, fps, untouched, toned):
    seconds = 2.0
    background = _noise(rng, seconds)
    start, stop = round(10 / fps * SR), round(20 / fps * SR)  # video frames [10, 20)
    n = stop - start
    ramp = np.ones(n)
    fade = round(0.002 * SR)
    ramp[:fade] = np.sin(np.linspace(0, np.pi / 2, fade)) ** 2
    ramp[-fade:] = ramp[:fade][::-1]
    ramp[-1] = 0.0  # no step at the end for pre-emphasis to turn into a click
    burst = background.copy()
    burst[start:stop] += 0.3 * ramp * np.sin(2 * np.pi * 1500 * np.arange(n) / SR)
    diff = np.linalg.norm(
        mfcc_frames(burst, sr=SR, fps=fps) - mfcc_frames(background, sr=SR, fps=fps), axis=1
    )
    assert diff[list(untouched)].max() < 1e-6
    assert diff[list(toned)].min() > 10.0


# --------------------------------------------------------------------------- context


def test_stack_context_order_and_edge_repetition():
    a = np.arange(5)[:, None] * np.array([[1.0, 10.0]])  # frame t = [t, 10 t]
    o = stack_context(a, context=2)
    assert o.shape == (5, 10)
    blocks = o.reshape(5, 5, 2)[:, :, 0]  # the first coefficient of each stacked frame
    assert blocks.tolist() == [
        [0, 0, 0, 1, 2],
        [0, 0, 1, 2, 3],
        [0, 1, 2, 3, 4],
        [1, 2, 3, 4, 4],
        [2, 3, 4, 4, 4],
    ]
    np.testing.assert_array_equal(o.reshape(5, 5, 2)[:, :, 1], 10 * blocks)
    np.testing.assert_array_equal(stack_context(a, context=0), a)
    # a sequence shorter than the context still works: everything repeats
    assert stack_context(a[:1], context=3).tolist() == [[0.0, 0.0] * 7]


def test_stack_context_bad_input():
    with pytest.raises(ConfigError, match=r"context must be an integer >= 0, got -1"):
        stack_context(np.zeros((3, 2)), context=-1)
    with pytest.raises(ConfigError, match=r"context must be an integer >= 0, got 1.5"):
        stack_context(np.zeros((3, 2)), context=1.5)
    with pytest.raises(ConfigError, match=r"expected a of shape \(n_frames >= 1, n_coef\)"):
        stack_context(np.zeros(3), context=1)
    with pytest.raises(ConfigError, match=r"got shape \(0, 2\)"):
        stack_context(np.zeros((0, 2)), context=1)


def test_audio_features_is_resample_mfcc_context(rng):
    from avhead.features import resample

    y = rng.standard_normal(22050 * 2) * 0.1
    config = FeatureConfig(context=2)
    o = audio_features(y, sr=22050, fps=25, config=config)
    expected = stack_context(
        mfcc_frames(resample(y, orig_sr=22050, target_sr=SR), sr=SR, fps=25, config=config),
        context=2,
    )
    np.testing.assert_array_equal(o, expected)
    assert o.shape == (50, config.n_audio) and o.dtype == np.float64


def test_a_few_samples_with_an_explicit_frame_count():
    a = mfcc_frames(np.ones(1), sr=SR, fps=25, n_frames=2)
    assert a.shape == (2, 11) and np.isfinite(a).all()


def test_silence_gives_finite_features():
    o = audio_features(np.zeros(SR), sr=SR, fps=30)
    assert o.shape == (30, 77) and np.isfinite(o).all()


# --------------------------------------------------------------------------- bad arrays


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        (
            {"y": np.zeros((100, 2))},
            AudioError,
            r"expected a mono waveform y of shape \(n_samples,\), got shape \(100, 2\)",
        ),
        ({"y": np.zeros(0)}, AudioError, r"waveform y is empty"),
        (
            {"y": np.array([0.0, np.nan, 1.0, np.inf])},
            AudioError,
            r"found 2 NaN or infinite value\(s\), the first at sample 1",
        ),
        ({"y": np.array(["a", "b"])}, AudioError, r"must be real numbers, got dtype <U1"),
        ({"sr": 0}, ConfigError, r"sr must be a number > 0, got 0"),
        ({"fps": -25}, ConfigError, r"fps must be a number > 0, got -25"),
        ({"fps": float("nan")}, ConfigError, r"fps must be a number > 0, got nan"),
        ({"n_frames": 0}, ConfigError, r"n_frames \(or None\) must be an integer >= 1, got 0"),
        ({"n_frames": 2.5}, ConfigError, r"got 2.5"),
        (
            {"y": np.zeros(100)},
            AudioError,
            r"audio of 100 samples \(0.0091 s at 11025 Hz\) spans no whole video frame at 25 fps",
        ),
        ({"config": {"context": 3}}, ConfigError, r"config must be a FeatureConfig, got dict"),
    ],
)
@pytest.mark.parametrize("function", [mfcc_frames, audio_features])
def test_bad_arrays_are_clear_errors(function, kwargs, error, message):
    args = {"y": np.zeros(SR), "sr": SR, "fps": 25, **kwargs}
    with pytest.raises(error, match=message):
        function(**args)


def test_mfcc_frames_refuses_a_band_above_nyquist():
    with pytest.raises(
        ConfigError, match=r"config.fmax=5000.0 Hz exceeds the Nyquist frequency of sr=8000"
    ):
        mfcc_frames(np.zeros(8000), sr=8000, fps=25, config=FeatureConfig(fmax=5000.0))
