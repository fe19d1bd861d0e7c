"""Simulated participants: psychometric accuracy, viseme-class confusions and reaction times.

A simulated participant answers a trial of condition ``c`` at SNR ``s`` correctly with
probability

    p(c, s) = g + (1 - g - λ) / (1 + exp(-(s - θ_c - δ) / σ_c))

where ``g = 1 / n_labels`` is the guessing rate, ``λ`` the lapse rate, ``θ_c`` and ``σ_c`` the
threshold and spread (dB) of condition ``c``'s logistic psychometric curve, and ``δ`` the
participant's own threshold shift, drawn once per participant from N(0, σ²) with
σ = ``threshold_sd_db``.
The default curves are fitted to the paper's Table 1 (C_A, C_N, C_S at −10, −15, −20 dB).

A wrong answer keeps the consonant and changes the vowel with probability ``vowel_error``;
otherwise it keeps the vowel and changes the consonant, to one of the same viseme class
(e.g. /b/ for /p/) with probability ``within_class[c]`` (high when the face is visible, near
chance in ``audio_only``), else to a consonant of another class. Labels of a plain response list
(no consonant x vowel grid) are confused uniformly.

Reaction times (ms, from the response screen) are ex-Gaussian, slower for hard trials and
errors: ``speed * (mu + difficulty_ms * (1 - p) + N(0, sigma²) + Exp(tau)) + error_ms``.

The truth behind a simulated data set is recoverable: every simulated session stores its
participant's ``threshold_shift_db`` and ``speed`` in ``participant_info``, and
:meth:`ObserverModel.p_correct` gives the exact accuracy, so an analysis can be checked against it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from types import MappingProxyType
from typing import Any

import numpy as np

from avhead._progress import progress
from avhead.errors import ConfigError
from avhead.validation import check_int
from perceptual.session import Session, open_session
from perceptual.store import ResponseStore, utc_now
from perceptual.trials import Trial

__all__ = [
    "PsychometricCurve",
    "ObserverModel",
    "SimulatedParticipant",
    "LabelSpace",
    "default_viseme_classes",
    "PosteriorParticipant",
    "load_posteriors",
    "make_panel",
    "run_simulated_session",
    "simulate_experiment",
]

_log = logging.getLogger(__name__)


def default_viseme_classes() -> Mapping[str, str]:
    """Consonant -> viseme class, from the shared phonetic table (:mod:`perceptual.phonetics`).

    Keyed by the table's consonant ids (``"sh"``) and by their IPA symbols (``"ʃ"``).

    Returns
    -------
    Mapping[str, str]
        Read-only mapping consonant id or IPA symbol -> viseme class.
    """
    from perceptual.phonetics import phonetic_table

    table = phonetic_table()
    classes = {}
    for cid, row in table.consonants.items():
        classes[cid] = row["viseme"]
        classes.setdefault(row["ipa"], row["viseme"])
    return MappingProxyType(classes)


@dataclass(frozen=True)
class PsychometricCurve:
    """Logistic psychometric curve over SNR in dB: 50 % of the way up at ``threshold_db``.

    Parameters
    ----------
    threshold_db : float
        SNR of the curve's midpoint, in dB (finite).
    spread_db : float
        Logistic scale σ, in dB (positive).

    Raises
    ------
    ConfigError
        If either value is out of range.
    """

    threshold_db: float
    spread_db: float

    def __post_init__(self) -> None:
        if not (self.spread_db > 0 and math.isfinite(self.spread_db)):
            raise ConfigError(f"spread_db must be a positive number, got {self.spread_db!r}")
        if not math.isfinite(self.threshold_db):
            raise ConfigError(f"threshold_db must be finite, got {self.threshold_db!r}")


def _default_curves() -> Mapping[str, PsychometricCurve]:
    # Least-squares fits (guess 1/27, lapse 0.02) to Table 1 of Terissi et al. (2011).
    return MappingProxyType(
        {
            "audio_only": PsychometricCurve(-13.3, 11.6),
            "natural": PsychometricCurve(-35.3, 14.4),
            "synthetic_audio": PsychometricCurve(-26.4, 18.6),
            "synthetic_true": PsychometricCurve(-27.0, 18.6),
        }
    )


def _default_within() -> Mapping[str, float]:
    return MappingProxyType(
        {"audio_only": 0.3, "natural": 0.85, "synthetic_audio": 0.75, "synthetic_true": 0.75}
    )


@dataclass(frozen=True)
class ObserverModel:
    """Parameters of a population of simulated participants (see the module docstring).

    Parameters
    ----------
    curves : Mapping[str, PsychometricCurve], optional
        Condition -> psychometric curve (default: fits to the paper's Table 1).
    lapse : float, optional
        Lapse rate λ, in [0, 1) (default 0.02).
    threshold_sd_db : float, optional
        SD of the participants' threshold shifts δ, in dB (default 1.5).
    within_class : Mapping[str, float], optional
        Condition -> probability that a consonant error stays in the viseme class.
    vowel_error : float, optional
        Probability that an error changes the vowel, in [0, 1) (default 0.1).
    viseme_classes : Mapping[str, str], optional
        Consonant -> viseme class (default :func:`default_viseme_classes`).
    rt_mu_ms, rt_sigma_ms, rt_tau_ms : float, optional
        Ex-Gaussian reaction-time mean, SD and exponential mean, in ms.
    rt_difficulty_ms : float, optional
        Added reaction time times ``1 - p`` (hard trials are slower), in ms.
    rt_error_ms : float, optional
        Added reaction time of an error, in ms.
    speed_sd : float, optional
        SD of the log of the participants' speed factors (default 0.15).

    Raises
    ------
    ConfigError
        If a probability or SD is out of range.
    """

    curves: Mapping[str, PsychometricCurve] = field(default_factory=_default_curves)
    lapse: float = 0.02
    threshold_sd_db: float = 1.5
    within_class: Mapping[str, float] = field(default_factory=_default_within)
    vowel_error: float = 0.1
    viseme_classes: Mapping[str, str] = field(default_factory=default_viseme_classes)
    rt_mu_ms: float = 700.0
    rt_sigma_ms: float = 120.0
    rt_tau_ms: float = 250.0
    rt_difficulty_ms: float = 600.0
    rt_error_ms: float = 150.0
    speed_sd: float = 0.15

    def __post_init__(self) -> None:
        for name in ("lapse", "vowel_error"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ConfigError(f"{name} must be in [0, 1), got {value!r}")
        for cond, value in self.within_class.items():
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"within_class[{cond!r}] must be in [0, 1], got {value!r}")
        for name in ("threshold_sd_db", "rt_mu_ms", "rt_sigma_ms", "rt_tau_ms", "speed_sd"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)!r}")

    def curve(self, condition: str) -> PsychometricCurve:
        try:
            return self.curves[condition]
        except KeyError:
            raise ConfigError(
                f"the observer model has no psychometric curve for condition {condition!r} "
                f"(it has {', '.join(self.curves)})"
            ) from None

    def p_correct(
        self, condition: str, snr_db: float | None, *, n_labels: int, shift_db: float = 0.0
    ) -> float:
        """Probability of a correct answer (a clean clip, ``snr_db=None``, counts as +inf dB)."""
        check_int("n_labels", n_labels, minimum=2)
        guess = 1.0 / n_labels
        if snr_db is None:
            return 1.0 - self.lapse * (1.0 - guess)
        curve = self.curve(condition)
        z = (float(snr_db) - curve.threshold_db - shift_db) / curve.spread_db
        return guess + (1.0 - guess - self.lapse) / (1.0 + math.exp(-z))

    def expected_accuracy(self, condition: str, snr_db: float | None, *, n_labels: int) -> float:
        """Population mean of :meth:`p_correct` over the participants' threshold shifts."""
        # Gauss-Hermite quadrature over δ ~ N(0, threshold_sd_db²).
        nodes, weights = np.polynomial.hermite_e.hermegauss(32)
        values = [
            self.p_correct(condition, snr_db, n_labels=n_labels, shift_db=self.threshold_sd_db * x)
            for x in nodes
        ]
        return float(np.dot(weights, values) / weights.sum())

    def to_dict(self) -> dict[str, Any]:
        """The parameters as plain JSON-able values (stored with every simulated session)."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        out["curves"] = {k: asdict(v) for k, v in self.curves.items()}
        out["within_class"] = dict(self.within_class)
        out["viseme_classes"] = dict(self.viseme_classes)
        return out


class LabelSpace:
    """The response labels with their consonant and vowel (from a response set's grid).

    Parameters
    ----------
    labels : sequence of str
        The response labels (at least 2).
    rows, columns : sequence of str, optional
        The grid's consonants and vowels; with ``grid``, each label gets its (row, column).
    grid : sequence of sequence of str, optional
        The labels laid out as ``rows`` x ``columns``; None: a plain list (uniform confusions).

    Raises
    ------
    ConfigError
        If there are fewer than 2 labels.
    """

    def __init__(
        self,
        labels: Sequence[str],
        *,
        rows: Sequence[str] = (),
        columns: Sequence[str] = (),
        grid: Sequence[Sequence[str]] | None = None,
    ) -> None:
        self.labels = tuple(labels)
        if len(self.labels) < 2:
            raise ConfigError(f"a response set needs at least 2 labels, got {len(self.labels)}")
        self.parts: dict[str, tuple[str, str]] = {}
        if rows and columns and grid is not None:
            for r, row in enumerate(grid):
                for c, label in enumerate(row):
                    if label:
                        self.parts[label] = (rows[r], columns[c])

    @classmethod
    def from_response_set(cls, response: Any) -> LabelSpace:
        """From a :class:`perceptual.protocol.ResponseSet` (or a plain sequence of labels)."""
        if isinstance(response, Sequence) and not isinstance(response, str):
            return cls(response)
        rows, columns = tuple(response.rows), tuple(response.columns)
        return cls(response.labels, rows=rows, columns=columns, grid=response.grid())

    @property
    def is_grid(self) -> bool:
        return len(self.parts) == len(self.labels)


@dataclass
class SimulatedParticipant:
    """One simulated observer with its own threshold shift, speed and random stream.

    Parameters
    ----------
    participant : str
        Participant id.
    model : ObserverModel
        The population parameters.
    shift_db : float
        The participant's threshold shift δ, in dB.
    speed : float
        Factor on the reaction times.
    rng : numpy.random.Generator
        The participant's random stream.
    """

    participant: str
    model: ObserverModel
    shift_db: float
    speed: float
    rng: np.random.Generator

    def p_correct(self, condition: str, snr_db: float | None, *, n_labels: int) -> float:
        return self.model.p_correct(condition, snr_db, n_labels=n_labels, shift_db=self.shift_db)

    def respond(self, trial: Trial, space: LabelSpace) -> tuple[str, float]:
        """Answer one trial: (label, reaction time in ms)."""
        m = self.model
        p = self.p_correct(trial.condition, trial.snr_db, n_labels=len(space.labels))
        correct = self.rng.random() < p
        answer = trial.label if correct else self._confuse(trial, space)
        rt = (
            m.rt_mu_ms
            + m.rt_difficulty_ms * (1.0 - p)
            + self.rng.normal(0.0, m.rt_sigma_ms)
            + self.rng.exponential(m.rt_tau_ms)
        ) * self.speed + (0.0 if answer == trial.label else m.rt_error_ms)
        return answer, max(150.0, float(rt))

    def _confuse(self, trial: Trial, space: LabelSpace) -> str:
        m, rng, label = self.model, self.rng, trial.label
        others = [x for x in space.labels if x != label]
        if not space.is_grid or label not in space.parts:
            return others[rng.integers(len(others))]
        cons, vowel = space.parts[label]
        same_cons = [x for x in others if space.parts[x][0] == cons]
        same_vowel = [x for x in others if space.parts[x][1] == vowel]
        if same_cons and (not same_vowel or rng.random() < m.vowel_error):
            return same_cons[rng.integers(len(same_cons))]
        cls = m.viseme_classes.get(cons)
        inside = [x for x in same_vowel if cls and m.viseme_classes.get(space.parts[x][0]) == cls]
        outside = [x for x in same_vowel if x not in inside]
        within = m.within_class.get(trial.condition, 0.5)
        pool = inside if inside and (not outside or rng.random() < within) else outside
        return pool[rng.integers(len(pool))]


@dataclass
class PosteriorParticipant(SimulatedParticipant):
    """A simulated participant who answers from the model observer's posterior of each clip.

    The answer to a main trial is drawn from the posterior over the response set that
    ``avhead observe`` computed for that clip, sharpened or flattened by the participant's own
    ``temperature`` (``p ** (1 / temperature)``, renormalised) and mixed with the lapse rate
    (a uniform guess). Trials without a posterior (practice clips) are answered as by
    :class:`SimulatedParticipant`. So the simulated scores depend on the stimuli.

    Parameters
    ----------
    participant : str
        Id.
    model : ObserverModel
        Population parameters (lapse, reaction times).
    shift_db : float
        Threshold shift (practice trials).
    speed : float
        Speed factor.
    rng : numpy.random.Generator
        Random stream.
    posteriors : mapping
        Clip id -> label -> posterior.
    temperature : float
        Sharpening (< 1) or flattening (> 1) of the posteriors.
    """

    posteriors: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    temperature: float = 1.0

    def respond(self, trial: Trial, space: LabelSpace) -> tuple[str, float]:
        post = self.posteriors.get(trial.stimulus_id)
        if post is None:
            return super().respond(trial, space)
        m, labels = self.model, space.labels
        p = np.array([max(float(post.get(lab, 0.0)), 1e-12) for lab in labels])
        p = p ** (1.0 / self.temperature)
        p = (1.0 - m.lapse) * p / p.sum() + m.lapse / len(labels)
        answer = labels[int(self.rng.choice(len(labels), p=p))]
        p_right = float(p[labels.index(trial.label)]) if trial.label in labels else 0.0
        rt = (
            m.rt_mu_ms
            + m.rt_difficulty_ms * (1.0 - p_right)
            + self.rng.normal(0.0, m.rt_sigma_ms)
            + self.rng.exponential(m.rt_tau_ms)
        ) * self.speed + (0.0 if answer == trial.label else m.rt_error_ms)
        return answer, max(150.0, float(rt))


def load_posteriors(path) -> dict[str, dict[str, float]]:
    """Per-clip posteriors from ``avhead observe``'s ``posteriors.csv`` (or its folder).

    Columns ``clip`` and ``p_<label>`` (the audio-visual posterior over the response set).

    Parameters
    ----------
    path : str or Path
        The folder or its ``posteriors.csv``.

    Returns
    -------
    dict
        Clip id -> label -> posterior.
    """
    import csv
    from pathlib import Path

    path = Path(path)
    if path.is_dir():
        path = path / "posteriors.csv"
    if not path.is_file():
        raise ConfigError(f"model-observer posteriors {path} not found (run 'avhead observe')")
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        fields_ = reader.fieldnames or []
        cols = [f for f in fields_ if f.startswith("p_")]
        if "clip" not in fields_ or not cols:
            raise ConfigError(
                f"{path}: expected columns 'clip' and p_<label> (avhead observe's "
                f"posteriors.csv), found {', '.join(fields_) or 'none'}"
            )
        out: dict[str, dict[str, float]] = {}
        for line, row in enumerate(reader, start=2):
            try:
                out[row["clip"]] = {c[2:]: float(row[c]) for c in cols}
            except (TypeError, ValueError):
                raise ConfigError(f"{path}, line {line}: a posterior is not a number") from None
    if not out:
        raise ConfigError(f"{path}: no posteriors")
    return out


def make_panel(
    n: int,
    *,
    model: ObserverModel | None = None,
    seed: int = 0,
    prefix: str = "sim-",
    posteriors: Mapping[str, Mapping[str, float]] | None = None,
    temperature_sd: float = 0.3,
) -> list[SimulatedParticipant]:
    """``n`` simulated participants ``sim-01``, ``sim-02``, ... with seeded individual traits.

    Parameters
    ----------
    n : int
        Number of participants (>= 1).
    model : ObserverModel or None, optional
        Population parameters (default :class:`ObserverModel`).
    seed : int, optional
        Seed of the traits and random streams (default 0).
    prefix : str, optional
        Put before the zero-padded number (default ``"sim-"``).
    posteriors : mapping or None, optional
        ``avhead observe``'s posteriors per clip (:func:`load_posteriors`): each participant is
        then a :class:`PosteriorParticipant`.
    temperature_sd : float, optional
        Their temperatures are ``exp(N(0, temperature_sd²))`` (default 0.3).

    Returns
    -------
    list of SimulatedParticipant
        The panel, in id order.

    Raises
    ------
    ConfigError
        If ``n`` is not an integer >= 1.
    """
    check_int("the number of simulated participants", n, minimum=1)
    model = model or ObserverModel()
    width = max(2, len(str(n)))
    seeds = np.random.SeedSequence(seed).spawn(int(n))
    panel = []
    for i, ss in enumerate(seeds, start=1):
        rng = np.random.default_rng(ss)
        shift = float(rng.normal(0.0, model.threshold_sd_db))
        speed = float(math.exp(rng.normal(0.0, model.speed_sd)))
        pid = f"{prefix}{i:0{width}d}"
        if posteriors is not None:
            temperature = float(math.exp(rng.normal(0.0, temperature_sd)))
            panel.append(
                PosteriorParticipant(pid, model, shift, speed, rng, posteriors, temperature)
            )
        else:
            panel.append(SimulatedParticipant(pid, model, shift, speed, rng))
    return panel


def run_simulated_session(
    session: Session, observer: SimulatedParticipant, space: LabelSpace, *, limit: int | None = None
) -> int:
    """Answer the session's remaining trials (at most ``limit``); returns how many were answered.

    Each answer goes through :meth:`Session.record`, i.e. the real store, committed one by one.

    Parameters
    ----------
    session : Session
        An open session.
    observer : SimulatedParticipant
        Who answers.
    space : LabelSpace
        The response labels.
    limit : int or None, optional
        Most trials to answer; None: all remaining.

    Returns
    -------
    int
        Trials answered.
    """
    done = 0
    while session.current is not None and (limit is None or done < limit):
        trial = session.current
        onset = utc_now()
        answer, rt = observer.respond(trial, space)
        session.record(answer, rt_ms=rt, input="simulated", trial_onset_utc=onset)
        done += 1
    return done


def simulate_experiment(
    store: ResponseStore,
    *,
    protocol: Any,
    stimulus_set: Any,
    n_participants: int,
    model: ObserverModel | None = None,
    seed: int = 0,
    prefix: str = "sim-",
    posteriors: Mapping[str, Mapping[str, float]] | None = None,
) -> list[str]:
    """Run ``n_participants`` simulated observers through the real trial logic and store.

    ``posteriors`` (from :func:`load_posteriors`) makes them answer from the model observer's
    posterior of each main clip (:class:`PosteriorParticipant`); every main clip needs one.

    Returns the participant ids. Raises :class:`~perceptual.errors.StoreError` before anything is
    written when one of the ids already has a session in ``store``.

    Parameters
    ----------
    store : ResponseStore
        The store the sessions are written to (kind ``"simulated"``).
    protocol : Protocol
        The protocol.
    stimulus_set : StimulusSet
        Its stimulus set.
    n_participants : int
        Number of simulated participants.
    model : ObserverModel or None, optional
        Population parameters (default :class:`ObserverModel`).
    seed : int, optional
        Seed of the panel (default 0).
    prefix : str, optional
        Participant id prefix (default ``"sim-"``).
    posteriors : mapping or None, optional
        ``avhead observe``'s posteriors per clip.

    Returns
    -------
    list of str
        The participant ids.

    Raises
    ------
    StoreError
        If an id already has a session in ``store``.
    ConfigError
        If a condition of the set has no curve in ``model``, or ``n_participants`` < 1.
    """
    model = model or ObserverModel()
    space = LabelSpace.from_response_set(protocol.response)
    for clip in stimulus_set.clips:
        model.curve(clip.condition)  # every condition needs a curve: fail before writing
    if posteriors is not None:
        missing = [c.id for c in stimulus_set.main if c.id not in posteriors]
        if missing:
            raise ConfigError(
                f"the model-observer posteriors lack {len(missing)} main clip(s) of the "
                f"stimulus set (e.g. {missing[0]}); run 'avhead observe' on this set"
            )
    panel = make_panel(n_participants, model=model, seed=seed, prefix=prefix, posteriors=posteriors)
    taken = sorted(set(store.participants()) & {p.participant for p in panel})
    if taken:
        from perceptual.errors import StoreError

        raise StoreError(
            f"{store.path} already holds participant(s) {', '.join(taken)}; write to another "
            "file or choose another id prefix"
        )
    for observer in progress(panel, desc="simulated participants", unit="participant"):
        info = {
            "simulated": True,
            "threshold_shift_db": round(observer.shift_db, 6),
            "speed": round(observer.speed, 6),
            "seed": seed,
            "observer_model": model.to_dict(),
        }
        if isinstance(observer, PosteriorParticipant):
            info["observer"] = "model"
            info["temperature"] = round(observer.temperature, 6)
        session = open_session(
            store,
            protocol=protocol,
            stimulus_set=stimulus_set,
            participant=observer.participant,
            participant_info=info,
            kind="simulated",
        )
        run_simulated_session(session, observer, space)
        _log.info("%s: %d trials", observer.participant, len(session.trials))
    return [p.participant for p in panel]
