"""A synthetic talker: mouth trajectories and the speech a source-filter model makes of them.

Used by tests and by the demo before real audio-visual data exists. An utterance is a random
sequence of visemes (rest, open, spread, rounded, mid, closure, labiodental), each a target
for the four Candide-3 mouth units (AUV0 upper lip raiser, AUV11 jaw drop, AUV2 lip
stretcher, AUV14 lip corner depressor); the trajectory moves smoothly between the targets.
The audio follows the mouth at every sample:

- source: a glottal pulse train (f0 ≈ 110 Hz with drift and jitter) for voiced visemes,
  white noise for the labiodental fricative, nothing (only a faint background) at rest and
  during closures;
- filter: three cascaded formant resonators with F1 rising with the jaw drop, F2 rising
  with the lip stretch and falling with rounding and the corner depressor, F3 following F2;
- level: rises with the mouth opening.

So the visual parameters are recoverable from the spectrum (train → invert → evaluate on such
a corpus gives a clear ACC), but not trivially: the source and level vary independently.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import signal
from scipy.ndimage import gaussian_filter1d

from avhead.corpus.format import DEFAULT_VISUAL_NAMES, Corpus, CorpusWriter
from avhead.errors import ConfigError
from avhead.validation import check_int, check_number

__all__ = ["VISEMES", "visual_trajectory", "speech_from_visual", "make_synthetic_corpus"]

#: name: (AUV0, AUV11, AUV2, AUV14 targets, source kind)
VISEMES: dict[str, tuple[tuple[float, float, float, float], str]] = {
    "rest": ((0.0, 0.0, 0.0, 0.0), "silent"),
    "a": ((0.2, 0.8, 0.1, 0.0), "voiced"),
    "i": ((0.1, 0.25, 0.7, 0.0), "voiced"),
    "u": ((0.3, 0.3, -0.5, 0.3), "voiced"),
    "e": ((0.15, 0.5, 0.4, 0.1), "voiced"),
    "o": ((0.25, 0.55, -0.3, 0.2), "voiced"),
    "m": ((-0.15, 0.0, 0.0, 0.05), "closure"),
    "f": ((0.4, 0.1, 0.1, 0.35), "noise"),
}
_SPEECH = [v for v in VISEMES if v != "rest"]
_BANDWIDTHS = np.array([90.0, 110.0, 170.0])
_BLOCK = 64  # samples with constant filter coefficients


def visual_trajectory(
    n_frames: int, *, fps: float, rng: np.random.Generator
) -> tuple[np.ndarray, list[tuple[int, int, str]]]:
    """Random mouth trajectory and its viseme segments.

    Parameters
    ----------
    n_frames : int
        Number of video frames (>= 1).
    fps : float
        Video frame rate, in frames per second (segment lengths and smoothing scale with it).
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    visual : ndarray, shape (n_frames, 4)
        AUV0, AUV11, AUV2, AUV14 per video frame.
    segments : list of (start_frame, end_frame, viseme)
        The viseme segments (end exclusive), starting with a rest.

    Raises
    ------
    ConfigError
        If ``n_frames < 1``.
    """
    check_int("n_frames", n_frames, minimum=1)
    segments, t = [], 0
    lead = int(rng.integers(3, 8))
    segments.append((0, min(lead, n_frames), "rest"))
    t = segments[-1][1]
    while t < n_frames:
        name = "rest" if rng.random() < 0.08 else str(rng.choice(_SPEECH))
        length = int(rng.integers(max(2, round(0.08 * fps)), max(3, round(0.30 * fps)) + 1))
        segments.append((t, min(t + length, n_frames), name))
        t += length
    steps = np.zeros((n_frames, 4))
    for start, end, name in segments:
        target = np.array(VISEMES[name][0])
        if name != "rest":
            target = target + rng.normal(scale=0.05, size=4)
        steps[start:end] = target
    visual = gaussian_filter1d(steps, sigma=0.05 * fps, axis=0, mode="nearest")
    return visual, segments


def _resonate(x: np.ndarray, freqs: np.ndarray, sample_rate: float) -> np.ndarray:
    """Cascade of 2-pole resonators whose centre frequencies change every block."""
    y = x.astype(np.float64)
    for f in range(freqs.shape[1]):
        out = np.empty_like(y)
        zi = np.zeros(2)
        r = np.exp(-np.pi * _BANDWIDTHS[f] / sample_rate)
        for s in range(0, len(y), _BLOCK):
            theta = 2 * np.pi * freqs[s, f] / sample_rate
            a1, a2 = -2 * r * np.cos(theta), r * r
            gain = 1 + a1 + a2  # unity gain at DC (Klatt)
            out[s : s + _BLOCK], zi = signal.lfilter([gain], [1, a1, a2], y[s : s + _BLOCK], zi=zi)
        y = out
    return y


def speech_from_visual(
    visual: np.ndarray,
    segments: list[tuple[int, int, str]],
    *,
    fps: float,
    sample_rate: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Synthesise the speech of a mouth trajectory (see the module docstring).

    Parameters
    ----------
    visual : ndarray, shape (n_frames, 4)
        AUV0, AUV11, AUV2, AUV14 per video frame.
    segments : list of (start_frame, end_frame, viseme)
        The viseme segments (as :func:`visual_trajectory` returns them).
    fps : float
        Video frame rate, in frames per second.
    sample_rate : int
        Audio sample rate, in Hz.
    rng : numpy.random.Generator
        Source of randomness (f0 drift, jitter, noise).

    Returns
    -------
    y : ndarray, shape (ceil(n_frames / fps * sample_rate),), float32 in [-1, 1]
        The waveform, peak-normalised to 0.5.
    """
    n_frames = len(visual)
    n = int(np.ceil(n_frames / fps * sample_rate))
    frame_of = np.minimum((np.arange(n) * fps / sample_rate).astype(int), n_frames - 1)
    t_frames = (np.arange(n_frames) + 0.5) / fps
    t = np.arange(n) / sample_rate
    v = np.column_stack([np.interp(t, t_frames, visual[:, i]) for i in range(4)])
    kind = np.empty(n_frames, dtype=object)
    for start, end, name in segments:
        kind[start:end] = VISEMES[name][1]
    voiced = gaussian_filter1d((kind == "voiced").astype(float), 0.02 * fps)[frame_of]
    noisy = gaussian_filter1d((kind == "noise").astype(float), 0.02 * fps)[frame_of]
    # glottal source: pulses at a drifting f0, softened by a 2-pole low-pass
    f0 = 110 * np.exp(0.08 * np.sin(2 * np.pi * 0.7 * t + rng.uniform(0, 2 * np.pi)))
    f0 *= np.exp(rng.normal(scale=0.01, size=n))
    phase = np.cumsum(f0 / sample_rate)
    pulses = np.diff(np.floor(phase), prepend=0.0)
    glottal = signal.lfilter([1.0], [1, -1.6, 0.64], pulses)
    source = voiced * glottal / 5.0 + noisy * rng.normal(scale=0.3, size=n)
    jaw, stretch, corner, upper = v[:, 1], v[:, 2], v[:, 3], v[:, 0]
    freqs = np.column_stack(
        [
            280 + 650 * np.clip(jaw, 0, None) + 80 * upper,
            1450 + 750 * stretch - 450 * corner - 150 * upper,
            2550 + 250 * stretch - 200 * corner,
        ]
    )
    freqs = np.clip(freqs, 150, 0.45 * sample_rate)
    opening = np.clip(0.25 + jaw + 0.5 * np.abs(stretch), 0, None)
    y = _resonate(source * opening, freqs, sample_rate)
    y += rng.normal(scale=3e-4, size=n)  # background noise
    peak = np.max(np.abs(y))
    return (0.5 * y / peak if peak > 0 else y).astype(np.float32)


def make_synthetic_corpus(
    root: str | Path,
    *,
    n_utterances: int = 24,
    test_fraction: float = 0.25,
    duration_s: tuple[float, float] = (2.0, 4.0),
    fps: float = 25.0,
    sample_rate: int = 11025,
    random_state=0,
) -> Corpus:
    """Write a corpus of synthetic utterances (see :mod:`avhead.corpus.format`) and open it.

    The last ``round(test_fraction * n_utterances)`` utterances (at least one) form the
    ``test`` split, the others ``train``.

    Parameters
    ----------
    root : str or Path
        Folder of the new corpus.
    n_utterances : int
        Number of utterances (>= 2); default 24.
    test_fraction : float
        Fraction of utterances in the ``test`` split, in (0, 1); default 0.25.
    duration_s : tuple of float
        ``(min, max)`` duration of an utterance, in seconds; default (2, 4).
    fps : float
        Video frame rate, in frames per second; default 25.
    sample_rate : int
        Audio sample rate, in Hz; default 11025.
    random_state : int, numpy.random.Generator or None
        Seed of the generator; default 0.

    Returns
    -------
    Corpus
        The written corpus, opened.

    Raises
    ------
    ConfigError
        If ``n_utterances``, ``test_fraction`` or ``duration_s`` is out of range.
    """
    check_int("n_utterances", n_utterances, minimum=2)
    check_number("test_fraction", test_fraction, above=0, below=1)
    lo, hi = duration_s
    if not 0 < lo <= hi:
        raise ConfigError(f"duration_s must be (min, max) with 0 < min <= max, got {duration_s}")
    rng = np.random.default_rng(random_state)
    n_test = max(1, round(test_fraction * n_utterances))
    writer = CorpusWriter(
        root,
        fps=fps,
        visual_names=DEFAULT_VISUAL_NAMES,
        source={"generator": "avhead.synthetic", "random_state": str(random_state)},
        split={"test": f"last {n_test} of {n_utterances} utterances"},
    )
    for i in range(n_utterances):
        n_frames = max(2, round(rng.uniform(lo, hi) * fps))
        visual, segments = visual_trajectory(n_frames, fps=fps, rng=rng)
        audio = speech_from_visual(visual, segments, fps=fps, sample_rate=sample_rate, rng=rng)
        writer.add(
            f"synth{i:03d}",
            audio=audio,
            sample_rate=sample_rate,
            visual=visual,
            split="test" if i >= n_utterances - n_test else "train",
            source="avhead.synthetic",
        )
    return Corpus.open(root)
