"""Online screening: the headphone check (Woods et al. 2017) and the sound check, with pass rules.

**Headphone check** (Woods, Siegel, Traer & McDermott, "Headphone screening to facilitate
web-based auditory experiments", Atten. Percept. Psychophys. 2017): each trial plays three 200 Hz
tones (1 s each, 100 ms raised-cosine ramps, 0.5 s apart); one is 6 dB softer, one is in
antiphase between the two channels (left = −right) at the reference level, one is the reference.
The listener picks the softest. Over headphones the antiphase tone sounds as loud as the
reference, so the 6 dB step is easy; over loudspeakers the two channels cancel in the air and the
antiphase tone sounds softest. Six trials; pass with at least five correct (Woods et al.'s rule).

**Sound check**: three clean spoken words (the response labels, synthesised with espeak-ng at
build time); the listener picks each one among four of the protocol's display names and must get
all three right. A participant who cannot hear the words cannot do the experiment.

The sounds are generated here, at build time, from a seed; the answers and the pass rules are
written into the site's configuration and applied again by the server (and by the import) on the
raw answers, so a page cannot declare itself passed.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from avhead.errors import ConfigError
from perceptual.errors import StimulusError

__all__ = [
    "HEADPHONE_TEST",
    "headphone_trial",
    "write_headphone_check",
    "write_sound_check",
    "headphone_key",
    "sound_key",
    "screening_key",
    "score_screening",
]

HEADPHONE_TEST = "woods2017-antiphase"
TONE_HZ = 200.0
TONE_S = 1.0
RAMP_S = 0.1
GAP_S = 0.5
REFERENCE_DBFS = -20.0  # RMS of the reference tone in each channel
SOFT_DB = -6.0
SAMPLE_RATE = 22050
N_HEADPHONE = 6
HEADPHONE_MIN_CORRECT = 5
N_SOUND = 3
SOUND_MIN_CORRECT = 3
N_CHOICES = 4


def headphone_trial(*, soft: int, antiphase: int, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """One antiphase-test trial: three tones, ``soft`` is 6 dB down, ``antiphase`` is inverted.

    Parameters
    ----------
    soft : int
        Position (0, 1 or 2) of the tone 6 dB below the reference.
    antiphase : int
        Position (0, 1 or 2, not ``soft``) of the tone with the right channel inverted.
    sample_rate : int
        Sampling rate in Hz (default 22050).

    Returns
    -------
    ndarray, shape (n_samples, 2), float32 in [-1, 1]

    Raises
    ------
    ConfigError
        When ``soft`` and ``antiphase`` are not two different positions of 0, 1, 2.
    """
    if {soft, antiphase} - {0, 1, 2} or soft == antiphase:
        raise ConfigError(f"soft and antiphase must be two different positions of 0, 1, 2, got "
                          f"{soft} and {antiphase}")  # fmt: skip
    n = round(TONE_S * sample_rate)
    t = np.arange(n) / sample_rate
    amplitude = np.sqrt(2.0) * 10 ** (REFERENCE_DBFS / 20)  # sine RMS = amplitude / sqrt(2)
    tone = amplitude * np.sin(2 * np.pi * TONE_HZ * t)
    ramp = round(RAMP_S * sample_rate)
    window = np.ones(n)
    fade = 0.5 - 0.5 * np.cos(np.pi * np.arange(ramp) / ramp)
    window[:ramp] = fade
    window[-ramp:] = fade[::-1]
    tone *= window
    gap = np.zeros((round(GAP_S * sample_rate), 2))
    parts = []
    for k in range(3):
        left = tone * (10 ** (SOFT_DB / 20) if k == soft else 1.0)
        right = -left if k == antiphase else left
        parts.append(np.stack([left, right], axis=1))
        if k < 2:
            parts.append(gap)
    return np.concatenate(parts).astype(np.float32)


def headphone_key(*, seed: int) -> dict[str, Any]:
    """The headphone check's trials (soft, antiphase positions), answers and rule, from a seed.

    Parameters
    ----------
    seed : int
        Seed of the trials' random positions.

    Returns
    -------
    dict
        ``test``, ``trials`` (``file``, ``answer`` = soft position, ``antiphase``), ``choices``,
        ``min_correct``, ``tone_hz``, ``reference_dbfs``, ``soft_db``.
    """
    rng = np.random.default_rng([int(seed), 2017])
    trials = []
    for i in range(N_HEADPHONE):
        soft, antiphase = (int(x) for x in rng.permutation(3)[:2])
        trials.append({"file": f"screening/headphone-{i + 1}.wav", "answer": soft,
                       "antiphase": antiphase})  # fmt: skip
    return {
        "test": HEADPHONE_TEST,
        "trials": trials,
        "choices": ["First", "Second", "Third"],
        "min_correct": HEADPHONE_MIN_CORRECT,
        "tone_hz": TONE_HZ,
        "reference_dbfs": REFERENCE_DBFS,
        "soft_db": SOFT_DB,
    }


def write_headphone_check(folder: Path, *, seed: int) -> dict[str, Any]:
    """Write the six trials' WAVs into ``folder`` (``screening/``); return :func:`headphone_key`.

    Parameters
    ----------
    folder : pathlib.Path
        Output folder (created if missing).
    seed : int
        Seed of the trials, as for :func:`headphone_key`.

    Returns
    -------
    dict
        The :func:`headphone_key` of ``seed``.
    """
    import soundfile as sf

    key = headphone_key(seed=seed)
    folder.mkdir(parents=True, exist_ok=True)
    for trial in key["trials"]:
        wave = headphone_trial(soft=trial["answer"], antiphase=trial["antiphase"])
        sf.write(folder / Path(trial["file"]).name, wave, SAMPLE_RATE, subtype="PCM_16")
    return key


def sound_key(*, labels: Sequence[str], display: Mapping[str, str], seed: int) -> dict[str, Any]:
    """The sound check's words, choices and rule, from the labels and a seed.

    Parameters
    ----------
    labels : sequence of str
        The protocol's response labels (at least four).
    display : mapping of str to str
        Display name of each label (the label itself when missing).
    seed : int
        Seed of the words' and choices' random draws.

    Returns
    -------
    dict
        ``trials`` (``file``, ``answer`` = the word, ``choices`` of ``label`` and ``text``),
        ``min_correct`` and ``voice``.

    Raises
    ------
    StimulusError
        When there are fewer than four labels.
    """
    labels = list(labels)
    if len(labels) < N_CHOICES:
        raise StimulusError(
            f"the sound check needs at least {N_CHOICES} response labels, got {len(labels)}"
        )
    rng = np.random.default_rng([int(seed), 3])
    words = [labels[i] for i in rng.permutation(len(labels))[:N_SOUND]]
    trials = []
    for i, word in enumerate(words):
        others = [lab for lab in labels if lab != word]
        choices = [word] + [others[j] for j in rng.permutation(len(others))[: N_CHOICES - 1]]
        choices = [choices[j] for j in rng.permutation(N_CHOICES)]
        trials.append(
            {
                "file": f"screening/word-{i + 1}.wav",
                "answer": word,
                "choices": [{"label": c, "text": display.get(c, c)} for c in choices],
            }
        )
    return {"trials": trials, "min_correct": SOUND_MIN_CORRECT, "voice": "espeak-ng en"}


def write_sound_check(
    folder: Path, *, labels: Sequence[str], display: Mapping[str, str], seed: int
) -> dict[str, Any]:
    """Speak the :func:`sound_key` words with espeak-ng into ``folder``; return the key.

    Parameters
    ----------
    folder : pathlib.Path
        Output folder (created if missing).
    labels : sequence of str
        The protocol's response labels, as for :func:`sound_key`.
    display : mapping of str to str
        Display name of each label.
    seed : int
        Seed of the words and choices.

    Returns
    -------
    dict
        The :func:`sound_key` of the arguments.

    Raises
    ------
    StimulusError
        When espeak-ng is not installed or cannot speak a word, or with fewer than four labels.
    """
    import soundfile as sf

    espeak = shutil.which("espeak-ng")
    if espeak is None:
        raise StimulusError(
            "the sound check needs espeak-ng to speak its words (Debian: apt-get install espeak-ng)"
        )
    key = sound_key(labels=labels, display=display, seed=seed)
    folder.mkdir(parents=True, exist_ok=True)
    for trial in key["trials"]:
        word = trial["answer"]
        with tempfile.TemporaryDirectory() as tmp:
            raw = Path(tmp) / "w.wav"
            result = subprocess.run(
                [espeak, "-v", "en", "-s", "130", "-w", str(raw), word],
                capture_output=True, text=True, check=False,
            )  # fmt: skip
            if result.returncode != 0 or not raw.exists():
                raise StimulusError(f"espeak-ng could not speak {word!r}: {result.stderr.strip()}")
            wave, rate = sf.read(raw, dtype="float32")
        peak = float(np.max(np.abs(wave))) or 1.0
        wave = 0.5 * wave / peak
        # half a second of silence before the word, so that no device swallows its onset
        wave = np.concatenate([np.zeros(rate // 2, np.float32), wave])
        sf.write(folder / Path(trial["file"]).name, wave, rate, subtype="PCM_16")
    return key


def screening_key(protocol: Any) -> dict[str, Any]:
    """Both checks' keys for a protocol (what the site was built with; no files needed).

    Parameters
    ----------
    protocol : Protocol
        The study's protocol (its ``seed`` and ``response`` labels).

    Returns
    -------
    dict
        ``{"headphone": headphone_key(...), "sound": sound_key(...)}``.
    """
    display = {lab: protocol.response.text(lab) for lab in protocol.response.labels}
    return {
        "headphone": headphone_key(seed=protocol.seed),
        "sound": sound_key(labels=protocol.response.labels, display=display, seed=protocol.seed),
    }


def score_screening(config: Mapping[str, Any], answers: Mapping[str, Any]) -> dict[str, Any]:
    """Apply the pass rules to the raw answers ``{"headphone": [...], "sound": [...]}``.

    Each list holds the chosen position (headphone: 0, 1, 2) or label (sound) per trial, in
    order. Raises :class:`ConfigError` when a list has the wrong length or type.

    Parameters
    ----------
    config : mapping
        The screening keys, as from :func:`screening_key`.
    answers : mapping
        The raw answers, one list per check.

    Returns
    -------
    dict
        Per check (``headphone``, ``sound``): ``answers``, ``n_correct``, ``n_trials``,
        ``min_correct``, ``passed`` (and ``test`` for the headphone check); and the overall
        ``passed``.

    Raises
    ------
    ConfigError
        When a list of answers is missing, has the wrong length or the wrong value type.
    """
    result: dict[str, Any] = {}
    passed = True
    for name, key in (("headphone", "headphone"), ("sound", "sound")):
        spec = config[key]
        given = answers.get(name)
        expected = [t["answer"] for t in spec["trials"]]
        if not isinstance(given, list) or len(given) != len(expected):
            raise ConfigError(
                f"screening answers {name!r}: expected a list of {len(expected)} answers, got "
                f"{given!r}"
            )
        kind = int if name == "headphone" else str
        if not all(isinstance(g, kind) and not isinstance(g, bool) for g in given):
            raise ConfigError(
                f"screening answers {name!r}: expected {kind.__name__} values, got {given!r}"
            )
        n_correct = sum(g == e for g, e in zip(given, expected, strict=True))
        ok = n_correct >= int(spec["min_correct"])
        passed = passed and ok
        result[name] = {
            "answers": given,
            "n_correct": n_correct,
            "n_trials": len(expected),
            "min_correct": int(spec["min_correct"]),
            "passed": ok,
        }
    result["headphone"]["test"] = config["headphone"]["test"]
    result["passed"] = passed
    return result
