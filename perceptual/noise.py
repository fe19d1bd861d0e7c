"""Masking noise and SNR mixing for the stimulus clips.

Levels are in dB re full scale RMS (``20 log10(rms)`` for samples in [-1, 1]; a full-scale sine
is -3.01 dB).

Speech level: the SNR refers to the *active speech level* of ITU-T P.56 (method B), so that the
silence and margins around a syllable do not lower the speech level and raise the SNR. The
implementation follows P.56: the rectified signal is smoothed twice by a one-pole filter with a
30 ms time constant; for a ladder of thresholds c (here every 0.5 dB from -100 to 0 dB) the
activity is the fraction of samples whose envelope is above c, extended by a 200 ms hangover;
the active level at threshold c is the signal energy divided by the active duration; the active
speech level is where that level lies M = 15.9 dB above the threshold (linear interpolation in dB
between the two thresholds that bracket it). ``snr_reference = "rms"`` uses the RMS over the
whole token instead.

Noise level: the RMS of the noise over the span of the token (where speech is). The measured
SNR reported per clip is the active level of the speech as mixed minus that noise level; the
whole-clip SNR (speech energy over noise energy across the entire clip, lead and lag included)
is reported too.

Noise: Gaussian white noise, or speech-shaped noise with the talker's long-term average
spectrum (Welch estimate over all tokens, :func:`long_term_spectrum`), made by shaping white
Gaussian noise in the frequency domain. One noise sample per (token, SNR), from a seed derived
from the protocol seed, the token id and the SNR (:func:`noise_seed`), shared by the four
conditions. The noise starts ``lead_s`` before the token and ends ``lag_s`` after it, with
raised-cosine (Hann) ramps of ``ramp_s`` at both ends.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from avhead.errors import AudioError, ConfigError

__all__ = [
    "P56_MARGIN_DB",
    "ActiveLevel",
    "MixResult",
    "active_level",
    "rms_db",
    "long_term_spectrum",
    "make_noise",
    "raised_cosine_ramps",
    "noise_seed",
    "mix_at_snr",
]

P56_MARGIN_DB = 15.9
P56_TIME_CONSTANT_S = 0.03
P56_HANGOVER_S = 0.2
_FLOOR = 1e-20


@dataclass(frozen=True)
class ActiveLevel:
    """Result of :func:`active_level`: the level (dB re full-scale RMS) and the activity.

    Parameters
    ----------
    level_db : float
        Active speech level, in dB re full-scale RMS.
    activity : float
        Fraction of samples counted as active, in (0, 1].
    rms_db : float
        Plain RMS level over the whole signal, in dB.
    """

    level_db: float
    activity: float  # fraction of samples counted as active, in (0, 1]
    rms_db: float  # plain RMS over the whole signal


def rms_db(x: np.ndarray) -> float:
    """RMS level of ``x`` in dB re full scale (``-inf`` for silence).

    Parameters
    ----------
    x : numpy.ndarray
        Samples, any shape (full scale is 1).

    Returns
    -------
    float
        ``10 log10 mean(x**2)``; ``-inf`` when ``x`` is empty or all zeros.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.size == 0:
        return -math.inf
    power = float(np.mean(x * x))
    return 10.0 * math.log10(power) if power > 0 else -math.inf


def active_level(x: np.ndarray, *, sample_rate: float) -> ActiveLevel:
    """ITU-T P.56 method B active speech level.

    Parameters
    ----------
    x : ndarray, shape (n_samples,)
        Mono waveform, full scale 1.0.
    sample_rate : float
        Samples per second.

    Returns
    -------
    ActiveLevel
    """
    from scipy.ndimage import maximum_filter1d
    from scipy.signal import lfilter

    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 or x.size == 0:
        raise AudioError(f"active_level expects a non-empty 1-D waveform, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise AudioError("active_level: the waveform holds NaN or infinite samples")
    energy = float(np.sum(x * x))
    n = x.size
    overall = rms_db(x)
    if energy <= 0:
        raise AudioError("active_level: the waveform is silent (all samples zero)")
    g = math.exp(-1.0 / (sample_rate * P56_TIME_CONSTANT_S))
    env = lfilter([1.0 - g], [1.0, -g], np.abs(x))
    env = lfilter([1.0 - g], [1.0, -g], env)
    hang = max(1, math.ceil(P56_HANGOVER_S * sample_rate))
    # A sample is active at threshold c if the envelope reached c within the last `hang`
    # samples, i.e. if the trailing maximum of the envelope is >= c: one sliding maximum
    # gives the activity at every threshold at once.
    trailing = maximum_filter1d(env, size=hang + 1, mode="constant", cval=0.0, origin=hang // 2)
    trailing.sort()
    thresholds_db = np.arange(-100.0, 0.01, 0.5)
    counts = n - np.searchsorted(trailing, 10.0 ** (thresholds_db / 20.0), side="left")
    acts = counts / n
    with np.errstate(divide="ignore"):
        levels = np.where(counts > 0, 10.0 * np.log10(energy / np.maximum(counts, 1)), np.nan)
    diffs = np.where(counts > 0, levels - thresholds_db, -np.inf)
    # diffs decreases with the threshold; find the crossing of the margin M
    crossing = np.nonzero(diffs <= P56_MARGIN_DB)[0]
    if crossing.size == 0 or crossing[0] == 0:
        # degenerate: the margin is never crossed (or crossed at the lowest threshold)
        return ActiveLevel(level_db=float(levels[0]), activity=float(acts[0]), rms_db=overall)
    j = int(crossing[0])
    d0, d1 = diffs[j - 1], diffs[j]
    if not np.isfinite(d1):
        return ActiveLevel(
            level_db=float(levels[j - 1]), activity=float(acts[j - 1]), rms_db=overall
        )
    t = (d0 - P56_MARGIN_DB) / (d0 - d1)
    level = float(levels[j - 1] + t * (levels[j] - levels[j - 1]))
    activity = energy / (n * 10.0 ** (level / 10.0))
    return ActiveLevel(level_db=level, activity=float(min(1.0, activity)), rms_db=overall)


def long_term_spectrum(
    signals: Sequence[np.ndarray], *, sample_rate: float, n_fft: int = 1024
) -> tuple[np.ndarray, np.ndarray]:
    """Long-term average power spectrum of a talker (Welch, Hann window, 50 % overlap).

    Parameters
    ----------
    signals : sequence of ndarray, each shape (n_samples,)
        The talker's speech (e.g. every token); each contributes in proportion to its length.
    sample_rate : float
    n_fft : int
        Segment length.

    Returns
    -------
    freqs : ndarray, shape (n_fft // 2 + 1,)
    psd : ndarray, shape (n_fft // 2 + 1,)
        Average power spectral density (arbitrary scale).
    """
    from scipy.signal import welch

    if not signals:
        raise AudioError("long_term_spectrum needs at least one speech signal")
    total = None
    weight = 0
    freqs = None
    for x in signals:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 1 or x.size == 0:
            raise AudioError(f"long_term_spectrum: expected 1-D signals, got shape {x.shape}")
        if x.size < n_fft:
            x = np.pad(x, (0, n_fft - x.size))
        freqs, psd = welch(x, fs=sample_rate, window="hann", nperseg=n_fft, noverlap=n_fft // 2)
        total = psd * x.size if total is None else total + psd * x.size
        weight += x.size
    assert total is not None and freqs is not None
    psd = total / weight
    if not np.any(psd > 0):
        raise AudioError("long_term_spectrum: the speech signals are silent")
    return freqs, psd


def make_noise(
    n_samples: int,
    *,
    kind: str,
    sample_rate: float,
    rng: np.random.Generator,
    spectrum: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Gaussian noise of unit RMS, white or shaped by ``spectrum``.

    Parameters
    ----------
    n_samples : int
    kind : {"white", "speech_shaped"}
    sample_rate : float
    rng : numpy.random.Generator
    spectrum : (freqs, psd), optional
        Required for ``"speech_shaped"``: the long-term spectrum to impose
        (:func:`long_term_spectrum`).

    Returns
    -------
    ndarray, shape (n_samples,)
    """
    if n_samples < 1:
        raise ConfigError(f"make_noise: n_samples must be >= 1, got {n_samples}")
    white = rng.standard_normal(n_samples)
    if kind == "white":
        out = white
    elif kind == "speech_shaped":
        if spectrum is None:
            raise ConfigError("make_noise: speech_shaped noise needs the talker's spectrum")
        freqs, psd = spectrum
        spec = np.fft.rfft(white)
        f = np.fft.rfftfreq(n_samples, d=1.0 / sample_rate)
        gain = np.sqrt(np.maximum(np.interp(f, freqs, psd), 0.0))
        gain[0] = 0.0  # no DC
        out = np.fft.irfft(spec * gain, n=n_samples)
    else:
        raise ConfigError(f"make_noise: kind must be 'white' or 'speech_shaped', got {kind!r}")
    r = math.sqrt(float(np.mean(out * out)))
    if r <= 0:
        raise AudioError("make_noise: the spectrum has no energy below the Nyquist frequency")
    return out / r


def raised_cosine_ramps(n_samples: int, *, ramp: int) -> np.ndarray:
    """Envelope of ones with raised-cosine (Hann) fade-in and fade-out of ``ramp`` samples.

    Parameters
    ----------
    n_samples : int
        Length of the envelope.
    ramp : int
        Samples of each fade; capped at ``n_samples // 2``, 0 gives no fade.

    Returns
    -------
    numpy.ndarray, shape (n_samples,)
        The envelope, in (0, 1].
    """
    env = np.ones(n_samples)
    ramp = min(int(ramp), n_samples // 2)
    if ramp > 0:
        rise = 0.5 - 0.5 * np.cos(np.pi * (np.arange(ramp) + 0.5) / ramp)
        env[:ramp] = rise
        env[n_samples - ramp :] = rise[::-1]
    return env


def noise_seed(seed: int, token: str, snr_db: float) -> int:
    """A 63-bit seed for the noise of one (token, SNR), derived from the protocol seed.

    Parameters
    ----------
    seed : int
        The protocol's master seed.
    token : str
        Token id.
    snr_db : float
        SNR in dB (rounded to 3 decimals in the key).

    Returns
    -------
    int
        A non-negative seed below ``2**63``, from a sha256 of the three.
    """
    key = f"avhead-noise|{int(seed)}|{token}|{float(snr_db):.3f}".encode()
    return int.from_bytes(hashlib.sha256(key).digest()[:8], "big") >> 1


@dataclass(frozen=True)
class MixResult:
    """A mixed clip's audio and its measured levels (dB re full-scale RMS).

    Parameters
    ----------
    mixture : numpy.ndarray, shape (n_samples,)
        Speech plus noise.
    speech : numpy.ndarray, shape (n_samples,)
        The scaled speech alone.
    noise : numpy.ndarray, shape (n_samples,)
        The scaled noise alone.
    speech_level_db : float
        Active level (or RMS) of the speech, as mixed.
    noise_level_db : float
        RMS of the noise over the token span.
    measured_snr_db : float
        SNR measured on the mix (speech level minus noise level over the span).
    whole_clip_snr_db : float
        Speech energy over noise energy across the whole clip, in dB.
    peak_db : float
        ``20 log10 max |mixture|``.
    """

    mixture: np.ndarray  # shape (n_samples,)
    speech: np.ndarray  # the scaled speech alone, same length
    noise: np.ndarray  # the scaled noise alone, same length
    speech_level_db: float  # active level (or RMS) of the speech, as mixed
    noise_level_db: float  # RMS of the noise over the token span
    measured_snr_db: float
    whole_clip_snr_db: float
    peak_db: float  # 20 log10 max |mixture|

    def with_gain(self, gain_db: float) -> MixResult:
        """The same mix scaled by ``gain_db`` (SNRs unchanged)."""
        g = 10.0 ** (gain_db / 20.0)
        return MixResult(
            mixture=self.mixture * g,
            speech=self.speech * g,
            noise=self.noise * g,
            speech_level_db=self.speech_level_db + gain_db,
            noise_level_db=self.noise_level_db + gain_db,
            measured_snr_db=self.measured_snr_db,
            whole_clip_snr_db=self.whole_clip_snr_db,
            peak_db=self.peak_db + gain_db,
        )


def mix_at_snr(
    speech: np.ndarray,
    *,
    span: tuple[int, int],
    snr_db: float,
    sample_rate: float,
    rng: np.random.Generator,
    kind: str = "speech_shaped",
    spectrum: tuple[np.ndarray, np.ndarray] | None = None,
    snr_reference: str = "active_level",
    level_reference: str = "noise",
    level_dbfs: float = -20.0,
    ramp_s: float = 0.05,
) -> MixResult:
    """Mix ``speech`` with fresh noise at ``snr_db``, at a fixed presentation level.

    Parameters
    ----------
    speech : ndarray, shape (n_samples,)
        The whole clip's speech track: zeros in the lead and lag, the token in ``span``.
    span : (start, stop)
        Sample range of the token within ``speech``; the speech level and the noise level are
        measured there.
    snr_db : float
        Target SNR, speech level minus noise level.
    sample_rate : float
    rng : numpy.random.Generator
        Source of the noise sample (seed it with :func:`noise_seed`).
    kind, spectrum
        See :func:`make_noise`.
    snr_reference : {"active_level", "rms"}
        Speech level: P.56 active level, or RMS over the span.
    level_reference : {"noise", "speech", "mixture"}
        Which level is set to ``level_dbfs``: the noise (over the span), the speech, or the
        whole clip's mixture RMS.
    level_dbfs : float
    ramp_s : float
        Raised-cosine ramps of the noise at the clip's start and end.

    Returns
    -------
    MixResult
    """
    speech = np.asarray(speech, dtype=np.float64)
    if speech.ndim != 1 or speech.size == 0:
        raise AudioError(f"mix_at_snr expects a non-empty 1-D speech track, got {speech.shape}")
    start, stop = int(span[0]), int(span[1])
    if not 0 <= start < stop <= speech.size:
        raise ConfigError(
            f"mix_at_snr: span must satisfy 0 <= start < stop <= {speech.size}, "
            f"got ({start}, {stop})"
        )
    if snr_reference not in ("active_level", "rms"):
        raise ConfigError(f"snr_reference must be active_level or rms, got {snr_reference!r}")
    if level_reference not in ("noise", "speech", "mixture"):
        raise ConfigError(
            f"level_reference must be noise, speech or mixture, got {level_reference!r}"
        )

    def speech_level(x: np.ndarray) -> float:
        token = x[start:stop]
        if snr_reference == "active_level":
            return active_level(token, sample_rate=sample_rate).level_db
        return rms_db(token)

    s_level = speech_level(speech)
    if not math.isfinite(s_level):
        raise AudioError("mix_at_snr: the token is silent")
    noise = make_noise(
        speech.size, kind=kind, sample_rate=sample_rate, rng=rng, spectrum=spectrum
    ) * raised_cosine_ramps(speech.size, ramp=round(ramp_s * sample_rate))
    n_level = rms_db(noise[start:stop])
    # Put speech at 0 dB active level and the noise at -snr, then move both to the target.
    speech = speech * 10.0 ** (-s_level / 20.0)
    noise = noise * 10.0 ** ((-snr_db - n_level) / 20.0)
    if level_reference == "noise":
        offset = level_dbfs + snr_db
    elif level_reference == "speech":
        offset = level_dbfs
    else:
        offset = level_dbfs - rms_db(speech + noise)
    g = 10.0 ** (offset / 20.0)
    speech, noise = speech * g, noise * g
    mixture = speech + noise
    measured_speech = speech_level(speech)
    measured_noise = rms_db(noise[start:stop])
    e_s, e_n = float(np.sum(speech * speech)), float(np.sum(noise * noise))
    peak = float(np.max(np.abs(mixture)))
    return MixResult(
        mixture=mixture,
        speech=speech,
        noise=noise,
        speech_level_db=measured_speech,
        noise_level_db=measured_noise,
        measured_snr_db=measured_speech - measured_noise,
        whole_clip_snr_db=10.0 * math.log10(e_s / e_n),
        peak_db=20.0 * math.log10(peak) if peak > 0 else -math.inf,
    )
