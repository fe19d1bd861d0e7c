"""Noise generation, P.56 active level and SNR mixing (perceptual.noise)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from avhead.errors import AudioError, ConfigError
from perceptual.noise import (
    active_level,
    long_term_spectrum,
    make_noise,
    mix_at_snr,
    noise_seed,
    raised_cosine_ramps,
    rms_db,
)

SR = 16000


def _syllable(rng, sr=SR, dur=0.4):
    """A speech-like token: a harmonic vowel with a 4 Hz envelope and a noise burst."""
    t = np.arange(int(dur * sr)) / sr
    f0 = 120.0
    vowel = sum(np.sin(2 * np.pi * f0 * k * t) / k for k in range(1, 20))
    env = np.sin(np.pi * t / dur) ** 2
    burst = np.zeros_like(t)
    burst[: int(0.03 * sr)] = rng.standard_normal(int(0.03 * sr)) * 0.5
    return 0.1 * (vowel * env + burst)


def _clip(rng, lead=0.3, lag=0.3):
    token = _syllable(rng)
    n_lead, n_lag = int(lead * SR), int(lag * SR)
    speech = np.concatenate([np.zeros(n_lead), token, np.zeros(n_lag)])
    return speech, (n_lead, n_lead + token.size)


def test_active_level_continuous_equals_rms(rng):
    x = 0.05 * rng.standard_normal(3 * SR)
    lev = active_level(x, sample_rate=SR)
    assert lev.level_db == pytest.approx(rms_db(x), abs=0.15)
    assert lev.activity > 0.95


def test_active_level_ignores_silence(rng):
    x = 0.05 * rng.standard_normal(2 * SR)
    padded = np.concatenate([np.zeros(2 * SR), x, np.zeros(2 * SR)])
    a, b = active_level(x, sample_rate=SR), active_level(padded, sample_rate=SR)
    # RMS drops by 10 log10(3) = 4.8 dB; the active level only by the 200 ms hangover and
    # the envelope decay after the end (about 2.27 s counted active of 2 s: 0.55 dB)
    assert rms_db(x) - rms_db(padded) == pytest.approx(10 * math.log10(3), abs=0.01)
    assert abs(a.level_db - b.level_db) < 0.8
    assert b.activity == pytest.approx(1 / 3, abs=0.06)


def test_active_level_scales_with_gain(rng):
    speech, _ = _clip(rng)
    a = active_level(speech, sample_rate=SR).level_db
    b = active_level(speech * 0.1, sample_rate=SR).level_db
    assert a - b == pytest.approx(20.0, abs=0.05)


@pytest.mark.parametrize(
    ("x", "match"),
    [
        (np.zeros(100), "silent"),
        (np.zeros((2, 10)), "1-D"),
        (np.array([]), "non-empty"),
        (np.array([0.1, np.nan]), "NaN"),
    ],
)
def test_active_level_bad_input(x, match):
    with pytest.raises(AudioError, match=match):
        active_level(x, sample_rate=SR)


@pytest.mark.parametrize("snr", [-20.0, -15.0, -10.0, 0.0, 12.5])
@pytest.mark.parametrize("kind", ["white", "speech_shaped"])
@pytest.mark.parametrize("level_reference", ["noise", "speech", "mixture"])
def test_measured_snr_within_0p2_db(rng, snr, kind, level_reference):
    speech, span = _clip(rng)
    spectrum = long_term_spectrum([speech[span[0] : span[1]]], sample_rate=SR)
    mix = mix_at_snr(
        speech,
        span=span,
        snr_db=snr,
        sample_rate=SR,
        rng=np.random.default_rng(noise_seed(1, "tok", snr)),
        kind=kind,
        spectrum=spectrum,
        level_reference=level_reference,
        level_dbfs=-25.0,
    )
    # re-measure independently from the returned mixture: speech = mixture - noise
    s = (mix.mixture - mix.noise)[span[0] : span[1]]
    measured = active_level(s, sample_rate=SR).level_db - rms_db(mix.noise[span[0] : span[1]])
    assert measured == pytest.approx(snr, abs=0.2)
    assert mix.measured_snr_db == pytest.approx(snr, abs=0.2)
    target = {
        "noise": mix.noise_level_db,
        "speech": mix.speech_level_db,
        "mixture": rms_db(mix.mixture),
    }[level_reference]
    assert target == pytest.approx(-25.0, abs=0.01)
    # the whole clip holds more noise (lead, lag) than the token span: lower SNR
    assert mix.whole_clip_snr_db < mix.measured_snr_db
    assert mix.peak_db == pytest.approx(20 * math.log10(np.abs(mix.mixture).max()))


def test_rms_reference(rng):
    speech, span = _clip(rng)
    mix = mix_at_snr(
        speech, span=span, snr_db=-5.0, sample_rate=SR, rng=rng, kind="white", snr_reference="rms"
    )
    s = mix.speech[span[0] : span[1]]
    assert rms_db(s) - rms_db(mix.noise[span[0] : span[1]]) == pytest.approx(-5.0, abs=1e-6)
    # active level > RMS for a token with silent parts: the active-level SNR is higher
    assert active_level(s, sample_rate=SR).level_db > rms_db(s)


def test_same_seed_same_samples_different_tokens_different_noise(rng):
    speech, span = _clip(rng)

    def mix(token, snr=-10.0):
        return mix_at_snr(
            speech,
            span=span,
            snr_db=snr,
            sample_rate=SR,
            rng=np.random.default_rng(noise_seed(2011, token, snr)),
            kind="white",
        )

    a, b, c = mix("bbaf2n:f"), mix("bbaf2n:f"), mix("bgaf3n:f")
    np.testing.assert_array_equal(a.mixture, b.mixture)
    assert abs(np.corrcoef(a.noise, c.noise)[0, 1]) < 0.05
    d = mix("bbaf2n:f", -15.0)
    assert abs(np.corrcoef(a.noise, d.noise)[0, 1]) < 0.05
    assert noise_seed(2011, "x", -10) == noise_seed(2011, "x", -10.0)
    assert noise_seed(2011, "x", -10) != noise_seed(2012, "x", -10)
    assert 0 <= noise_seed(1, "x", 0) < 2**63


def test_speech_shaped_noise_follows_spectrum(rng):
    # a low-pass "talker": the noise must have most of its power below 1 kHz too
    from scipy.signal import butter, lfilter, welch

    b, a = butter(4, 800, fs=SR)
    talker = lfilter(b, a, rng.standard_normal(4 * SR))
    spectrum = long_term_spectrum([talker], sample_rate=SR)
    noise = make_noise(2 * SR, kind="speech_shaped", sample_rate=SR, rng=rng, spectrum=spectrum)
    assert rms_db(noise) == pytest.approx(0.0, abs=1e-9)
    f, p = welch(noise, fs=SR, nperseg=1024)
    low = p[f < 1000].sum() / p.sum()
    assert low > 0.95
    white = make_noise(2 * SR, kind="white", sample_rate=SR, rng=rng)
    f, p = welch(white, fs=SR, nperseg=1024)
    assert 0.05 < p[f < 1000].sum() / p.sum() < 0.2


def test_ramps():
    env = raised_cosine_ramps(1000, ramp=100)
    assert env[0] < 0.001 and env[99] > 0.999 and np.all(env[100:900] == 1.0)
    assert np.all(np.diff(env[:100]) > 0)
    np.testing.assert_allclose(env[::-1], env)
    assert raised_cosine_ramps(10, ramp=0).tolist() == [1.0] * 10
    assert raised_cosine_ramps(10, ramp=50).max() <= 1.0  # ramps shortened to half the length


def test_noise_ramps_in_mix(rng):
    speech, span = _clip(rng)
    mix = mix_at_snr(speech, span=span, snr_db=0.0, sample_rate=SR, rng=rng, kind="white")
    assert abs(mix.noise[0]) < 1e-3 * np.abs(mix.noise).max()
    assert abs(mix.noise[-1]) < 1e-3 * np.abs(mix.noise).max()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"span": (0, 0)}, ConfigError, r"span must satisfy"),
        ({"span": (0, 10**9)}, ConfigError, r"span must satisfy"),
        ({"snr_reference": "peak"}, ConfigError, r"snr_reference must be"),
        ({"level_reference": "loud"}, ConfigError, r"level_reference must be"),
        ({"kind": "pink"}, ConfigError, r"kind must be 'white' or 'speech_shaped'"),
        ({"kind": "speech_shaped"}, ConfigError, r"needs the talker's spectrum"),
    ],
)
def test_mix_bad_input(rng, kwargs, error, match):
    speech, span = _clip(rng)
    args = {"span": span, "snr_db": 0.0, "sample_rate": SR, "rng": rng, "kind": "white"}
    args.update(kwargs)
    with pytest.raises(error, match=match):
        mix_at_snr(speech, **args)


def test_mix_silent_token(rng):
    with pytest.raises(AudioError, match="silent"):
        mix_at_snr(np.zeros(1000), span=(100, 900), snr_db=0.0, sample_rate=SR, rng=rng)


def test_spectrum_bad_input():
    with pytest.raises(AudioError, match="at least one"):
        long_term_spectrum([], sample_rate=SR)
    with pytest.raises(AudioError, match="silent"):
        long_term_spectrum([np.zeros(2000)], sample_rate=SR)
    with pytest.raises(ConfigError, match="n_samples must be an integer >= 1"):
        make_noise(0, kind="white", sample_rate=SR, rng=np.random.default_rng(0))


def test_with_gain(rng):
    speech, span = _clip(rng)
    mix = mix_at_snr(speech, span=span, snr_db=-10.0, sample_rate=SR, rng=rng, kind="white")
    g = mix.with_gain(-6.0)
    np.testing.assert_allclose(g.mixture, mix.mixture * 10 ** (-6 / 20))
    assert g.measured_snr_db == mix.measured_snr_db
    assert g.noise_level_db == pytest.approx(mix.noise_level_db - 6.0)
    assert g.peak_db == pytest.approx(mix.peak_db - 6.0)
