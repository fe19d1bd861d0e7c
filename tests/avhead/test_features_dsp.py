"""The NumPy signal-processing pieces of the MFCC against the libraries they replace."""

import librosa
import numpy as np
import pytest
from scipy.signal import get_window

from avhead.features import FeatureConfig, _dsp, mfcc_frames, resample


@pytest.mark.parametrize("name", sorted(_dsp.COSINE_WINDOWS))
@pytest.mark.parametrize("n", [1, 2, 16, 441, 512, 1764])
def test_cosine_windows_are_scipys_bit_for_bit(name, n):
    np.testing.assert_array_equal(_dsp.cosine_window(name, n), get_window(name, n, fftbins=True))


def test_other_windows_still_come_from_scipy():
    w = FeatureConfig(window="bartlett").window_function(64)
    np.testing.assert_array_equal(w, get_window("bartlett", 64, fftbins=True))


@pytest.mark.parametrize("htk", [False, True])
@pytest.mark.parametrize(
    ("sr", "n_fft", "n_mels", "fmin", "fmax"),
    [(11025, 512, 26, 0.0, 5512.5), (16000, 1024, 40, 60.0, 7600.0), (44100, 2048, 26, 0.0, 8000)],
)
def test_mel_filters_are_librosas(htk, sr, n_fft, n_mels, fmin, fmax):
    ours = _dsp.mel_filters(sr=sr, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax, htk=htk)
    theirs = librosa.filters.mel(
        sr=sr, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax, htk=htk, dtype=np.float64
    )
    np.testing.assert_array_equal(ours, theirs)
    assert not ours.flags.writeable  # cached: nobody may change it


def test_preemphasis_and_db_are_librosas(rng):
    y = rng.standard_normal(1000)
    np.testing.assert_array_equal(
        _dsp.preemphasis(y, coef=0.97), librosa.effects.preemphasis(y, coef=0.97, zi=0.0)
    )
    power = rng.random((26, 50)) ** 4
    power[0, :3] = 0.0
    np.testing.assert_array_equal(
        _dsp.power_to_db(power, amin=1e-10),
        librosa.power_to_db(power, ref=1.0, amin=1e-10, top_db=None),
    )


@pytest.mark.parametrize(("orig", "target", "n"), [(22050, 11025, 5001), (16000, 11025, 3333)])
def test_resample_is_librosas_soxr_hq(rng, orig, target, n):
    y = rng.standard_normal(n).astype(np.float32)
    ours = resample(y, orig_sr=orig, target_sr=target)
    theirs = librosa.resample(y, orig_sr=orig, target_sr=target, res_type="soxr_hq")
    assert ours.dtype == theirs.dtype
    np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize("lifter", [0.0, 22.0])
def test_mfcc_frames_match_the_librosa_pipeline(rng, lifter):
    """The whole MFCC, recomputed with librosa's functions, agrees to rounding."""
    sr, fps = 11025, 25.0
    y = rng.standard_normal(sr)
    config = FeatureConfig(lifter=lifter)
    ours = mfcc_frames(y, sr=sr, fps=fps, config=config)
    length, n_fft = config.window_length(sr), config.fft_size(sr)
    window = get_window(config.window, length, fftbins=True)
    basis = librosa.filters.mel(sr=sr, n_fft=n_fft, n_mels=config.n_mels, dtype=np.float64)
    pre = librosa.effects.preemphasis(y, coef=config.preemphasis, zi=0.0)
    from avhead.features import window_starts

    starts = window_starts(len(ours), sr=sr, fps=fps, length=length)
    padded = np.pad(pre, (length, length))
    frames = padded[starts[:, None] + length + np.arange(length)]
    power = np.abs(np.fft.rfft(frames * window, n=n_fft, axis=1)) ** 2
    log_mel = librosa.power_to_db(basis @ power.T, ref=1.0, amin=config.log_floor, top_db=None)
    theirs = librosa.feature.mfcc(
        S=log_mel, n_mfcc=config.n_mfcc + 1, dct_type=2, norm="ortho", lifter=lifter
    )[1:].T
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("n_in", "n_out"), [(26, 12), (40, 13), (8, 8)])
def test_dct_matrix_is_scipys_orthonormal_dct2(rng, n_in, n_out):
    from scipy.fft import dct

    x = rng.normal(size=(n_in, 30)) * 50
    np.testing.assert_allclose(
        _dsp.dct_matrix(n_in, n_out) @ x,
        dct(x, axis=-2, type=2, norm="ortho")[:n_out],
        rtol=0,
        atol=1e-12,
    )
