"""Adaptive tracks: one SNR track per condition, interleaved at random, chosen trial by trial.

An adaptive protocol (``procedure = "adaptive"``, ``[adaptive]`` in ``docs/protocols.md``) runs
one track per condition. Each main trial belongs to one track; the track's rule picks the SNR of
its next trial from its own past answers only, so interleaving tracks at random keeps the
listener from following any single one.

Two rules:

* ``updown``: a transformed / weighted up-down staircase (Levitt 1971; Kaernbach 1991). After
  ``down`` correct answers in a row the SNR goes down by ``step_db``; after a wrong answer it goes
  up by ``step_db * q / (1 - q)`` with ``q = target ** down``, so that the track converges on
  the proportion correct ``target`` (``down = 2`` and equal steps: 70.7 %, Levitt's 1-up-2-down;
  ``down = 1`` and ``target = 0.75``: up 3 x down, Kaernbach's weighted rule). Until
  ``initial_reversals`` reversals the steps are ``initial_step_db`` instead. The threshold
  estimate is the mean presented SNR at the last even number (at most ``threshold_reversals``) of
  the reversals after the initial ones.
* ``quest_plus``: QUEST+ (Watson 2017) with the ``questplus`` package over threshold and spread
  of a cumulative Gaussian in dB, with the guess rate fixed at 1 / K (K response labels) and a
  fixed lapse rate; each trial's SNR minimises the expected posterior entropy.

The track keeps a continuous level; the SNR presented is the nearest point of the protocol's SNR
grid (``min_snr_db`` to ``max_snr_db`` in ``snr_step_db`` steps), which is the grid the stimulus
set is rendered on, so every presented clip is a pre-rendered, hashed clip of the set.

The staircase update is a pure function over arrays (:func:`updown_update`): a session runs it on
one track at a time, and the validation benchmark runs the very same function on thousands of
simulated tracks at once. A track's state is never stored: it is recomputed from the stored
trials (:meth:`Tracks.replay`), so a resumed session continues exactly where it stopped.

Trial planning (:func:`plan_adaptive_trials`) fixes everything that does not depend on the
answers when the session starts: which track each main trial belongs to (a seeded random
interleaving), and which token it shows (seeded, balanced over the tokens). The SNR, and with it
the clip, is filled in when the trial is presented.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from avhead.errors import ConfigError
from perceptual.errors import StimulusError
from perceptual.trials import ClipSpec, Trial, plan_trials

__all__ = [
    "ADAPTIVE_METHODS",
    "AdaptiveSpec",
    "UpDownState",
    "updown_update",
    "updown_threshold",
    "snr_on_grid",
    "Track",
    "UpDownTrack",
    "QuestPlusTrack",
    "Tracks",
    "ClipIndex",
    "plan_adaptive_trials",
    "plan_adaptive_session",
    "resolve_trial",
]

ADAPTIVE_METHODS = ("updown", "quest_plus")


@dataclass(frozen=True)
class AdaptiveSpec:
    """The ``[adaptive]`` table of a protocol (``docs/protocols.md``).

    Parameters
    ----------
    method : str, optional
        ``"updown"`` (default) or ``"quest_plus"``.
    target : float, optional
        Proportion correct the tracks aim at (default 0.7071).
    start_snr_db : float, optional
        First SNR of every track, in dB (default 0).
    min_snr_db, max_snr_db : float, optional
        Limits of the SNR grid, in dB (default -30 and 6).
    snr_step_db : float, optional
        Grid spacing, in dB (default 2).
    max_trials : int, optional
        Trials per track (default 50).
    stop_reversals : int, optional
        Also stop a track after this many reversals (0, the default: by trials only).
    down : int, optional
        ``updown``: correct answers in a row before a step down (default 2).
    step_db : float, optional
        ``updown``: the down step after the initial reversals, in dB (default 2).
    initial_step_db : float, optional
        ``updown``: the down step before ``initial_reversals`` reversals, in dB (default 4).
    initial_reversals : int, optional
        ``updown``: reversals made with the initial step (default 2).
    threshold_reversals : int, optional
        ``updown``: even number of last reversals averaged for the threshold (default 8).
    quest_spreads_db : tuple of float, optional
        ``quest_plus``: the spreads (σ, dB) of the parameter grid.
    quest_lapse : float, optional
        ``quest_plus``: the lapse rate of the model (default 0.02).
    """

    method: str = "updown"
    target: float = 0.7071
    start_snr_db: float = 0.0
    min_snr_db: float = -30.0
    max_snr_db: float = 6.0
    snr_step_db: float = 2.0
    max_trials: int = 50
    stop_reversals: int = 0
    # up-down
    down: int = 2
    step_db: float = 2.0
    initial_step_db: float = 4.0
    initial_reversals: int = 2
    threshold_reversals: int = 8
    # QUEST+
    quest_spreads_db: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
    quest_lapse: float = 0.02

    @property
    def grid(self) -> np.ndarray:
        """The SNR grid (dB), ascending: every SNR a track can present."""
        n = round((self.max_snr_db - self.min_snr_db) / self.snr_step_db)
        return np.round(self.min_snr_db + self.snr_step_db * np.arange(n + 1), 6)

    @property
    def up_ratio(self) -> float:
        """step up / step down that makes the up-down track converge on ``target``."""
        q = self.target**self.down
        return q / (1.0 - q)

    def problems(self, *, n_labels: int | None = None) -> list[str]:
        """What is wrong with these values (empty when valid); ``n_labels`` checks the target."""
        out = []
        if self.method not in ADAPTIVE_METHODS:
            out.append(
                f"adaptive.method must be one of {', '.join(ADAPTIVE_METHODS)}, got {self.method!r}"
            )
        if not self.min_snr_db < self.max_snr_db:
            out.append(
                f"adaptive.min_snr_db ({self.min_snr_db:g}) must be below adaptive.max_snr_db "
                f"({self.max_snr_db:g})"
            )
        elif self.snr_step_db > 0:
            n = (self.max_snr_db - self.min_snr_db) / self.snr_step_db
            if abs(n - round(n)) > 1e-6:
                out.append(
                    f"adaptive.max_snr_db - adaptive.min_snr_db "
                    f"({self.max_snr_db - self.min_snr_db:g} dB) must be a whole number of "
                    f"adaptive.snr_step_db ({self.snr_step_db:g} dB)"
                )
            elif round(n) + 1 > 161:
                out.append(
                    f"the SNR grid has {round(n) + 1} points (at most 161: every point is a "
                    "rendered clip per token and condition); use a larger adaptive.snr_step_db"
                )
            if not self.min_snr_db <= self.start_snr_db <= self.max_snr_db:
                out.append(
                    f"adaptive.start_snr_db must be within [{self.min_snr_db:g}, "
                    f"{self.max_snr_db:g}] dB, got {self.start_snr_db:g}"
                )
        if n_labels is not None and n_labels >= 2:
            guess = 1.0 / n_labels
            if not guess + 0.1 <= self.target < 1.0:
                out.append(
                    f"adaptive.target must lie well above the guess rate 1/{n_labels} = "
                    f"{guess:.3f} (at least {guess + 0.1:.3f}) and below 1, got {self.target:g}"
                )
        if self.method == "updown" and self.step_db > 0:
            if self.initial_step_db < self.step_db:
                out.append(
                    f"adaptive.initial_step_db ({self.initial_step_db:g}) must be >= "
                    f"adaptive.step_db ({self.step_db:g}): larger steps before the first reversals"
                )
            if self.threshold_reversals < 2 or self.threshold_reversals % 2:
                out.append(
                    "adaptive.threshold_reversals must be an even number >= 2, got "
                    f"{self.threshold_reversals}"
                )
        if self.stop_reversals and self.stop_reversals <= self.initial_reversals:
            out.append(
                f"adaptive.stop_reversals ({self.stop_reversals}) must exceed "
                f"adaptive.initial_reversals ({self.initial_reversals}) (or be 0: stop by trials)"
            )
        if self.method == "quest_plus" and (
            not self.quest_spreads_db or min(self.quest_spreads_db) <= 0
        ):
            out.append("adaptive.quest_spreads_db must list positive spreads (dB)")
        return out

    def to_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["quest_spreads_db"] = list(self.quest_spreads_db)
        return out


def snr_on_grid(level: np.ndarray | float, *, spec: AdaptiveSpec) -> np.ndarray:
    """The grid SNR nearest to ``level`` (clipped to the limits); works on arrays.

    Parameters
    ----------
    level : numpy.ndarray or float
        Track levels, in dB.
    spec : AdaptiveSpec
        Gives the grid.

    Returns
    -------
    numpy.ndarray
        Grid SNRs in dB, the shape of ``level`` (0-d for a float).
    """
    k = np.round((np.asarray(level, float) - spec.min_snr_db) / spec.snr_step_db)
    n = len(spec.grid) - 1
    return np.round(spec.min_snr_db + spec.snr_step_db * np.clip(k, 0, n), 6)


# --------------------------------------------------------------------------------------------
# The up-down staircase as a pure, vectorised update
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class UpDownState:
    """States of any number of up-down tracks (arrays of one shape).

    ``level`` the continuous track level (dB), ``run`` correct answers in a row since the last
    step, ``direction`` of the last step (-1 down, +1 up, 0 none yet), ``n_reversals``,
    ``n_trials``.

    Parameters
    ----------
    level : numpy.ndarray of float
        The continuous track levels, in dB.
    run : numpy.ndarray of int
        Correct answers in a row since the last step.
    direction : numpy.ndarray of int
        Direction of the last step: -1 down, +1 up, 0 none yet.
    n_reversals : numpy.ndarray of int
        Reversals so far.
    n_trials : numpy.ndarray of int
        Trials so far.
    """

    level: np.ndarray
    run: np.ndarray
    direction: np.ndarray
    n_reversals: np.ndarray
    n_trials: np.ndarray

    @classmethod
    def start(cls, shape: int | tuple[int, ...] = (), *, spec: AdaptiveSpec) -> UpDownState:
        return cls(
            level=np.full(shape, float(spec.start_snr_db)),
            run=np.zeros(shape, int),
            direction=np.zeros(shape, int),
            n_reversals=np.zeros(shape, int),
            n_trials=np.zeros(shape, int),
        )

    def presented(self, *, spec: AdaptiveSpec) -> np.ndarray:
        """The SNR each track presents next."""
        return snr_on_grid(self.level, spec=spec)

    def finished(self, *, spec: AdaptiveSpec) -> np.ndarray:
        done = self.n_trials >= spec.max_trials
        if spec.stop_reversals:
            done = done | (self.n_reversals >= spec.stop_reversals)
        return done


def updown_update(
    state: UpDownState, correct: np.ndarray, *, spec: AdaptiveSpec, active: np.ndarray | None = None
) -> tuple[UpDownState, np.ndarray]:
    """One trial of every track: the new state and whether this answer made a reversal.

    Parameters
    ----------
    state : UpDownState
        The tracks' current state.
    correct : ndarray of bool, the state's shape
        The answers to the SNRs ``state.presented(spec=spec)``.
    spec : AdaptiveSpec
        The staircase's settings.
    active : ndarray of bool, optional
        Tracks that ran this trial (the others keep their state); default all.

    Returns
    -------
    state : UpDownState
        The new state.
    reversal : numpy.ndarray of bool
        Whether each track's answer made a reversal (the state's shape).
    """
    correct = np.asarray(correct, bool)
    active = np.ones(correct.shape, bool) if active is None else np.asarray(active, bool)
    step = np.where(state.n_reversals < spec.initial_reversals, spec.initial_step_db, spec.step_db)
    run = np.where(correct, state.run + 1, 0)
    step_down = correct & (run >= spec.down)
    run = np.where(step_down, 0, run)
    move = np.where(step_down, -step, np.where(correct, 0.0, step * spec.up_ratio))
    new_dir = np.sign(move).astype(int)
    reversal = active & (new_dir != 0) & (state.direction != 0) & (new_dir != state.direction)
    level = np.clip(state.level + move, spec.min_snr_db, spec.max_snr_db)
    new = UpDownState(
        level=np.where(active, level, state.level),
        run=np.where(active, run, state.run),
        direction=np.where(active & (new_dir != 0), new_dir, state.direction),
        n_reversals=state.n_reversals + reversal,
        n_trials=state.n_trials + active,
    )
    return new, reversal


def updown_threshold(
    snrs: Sequence[float], reversals: Sequence[bool], *, spec: AdaptiveSpec
) -> float:
    """Mean presented SNR at the last even number of reversals after the initial ones.

    NaN when fewer than two such reversals exist.

    Parameters
    ----------
    snrs : sequence of float
        The presented SNRs of one track, in trial order, in dB.
    reversals : sequence of bool
        Whether each trial made a reversal (same length).
    spec : AdaptiveSpec
        Gives ``initial_reversals`` and ``threshold_reversals``.

    Returns
    -------
    float
        The threshold estimate in dB, or NaN.
    """
    at = [float(s) for s, r in zip(snrs, reversals, strict=True) if r][spec.initial_reversals :]
    n = min(len(at), spec.threshold_reversals)
    n -= n % 2
    return float(np.mean(at[-n:])) if n >= 2 else float("nan")


# --------------------------------------------------------------------------------------------
# Tracks of one session
# --------------------------------------------------------------------------------------------


@dataclass
class Track:
    """One condition's track: its history and the rule's state.

    Parameters
    ----------
    condition : str
        The condition of the track.
    spec : AdaptiveSpec
        The adaptive settings.
    n_labels : int
        Number of response labels (the guess rate is 1 / n_labels).
    snrs : list of float, optional
        Presented SNRs so far, in dB.
    correct : list of bool, optional
        Answers so far.
    reversals : list of bool, optional
        Whether each trial made a reversal.
    """

    condition: str
    spec: AdaptiveSpec
    n_labels: int
    snrs: list[float] = field(default_factory=list)
    correct: list[bool] = field(default_factory=list)
    reversals: list[bool] = field(default_factory=list)

    @property
    def n_trials(self) -> int:
        return len(self.snrs)

    @property
    def finished(self) -> bool:
        done = self.n_trials >= self.spec.max_trials
        if self.spec.stop_reversals:
            done = done or sum(self.reversals) >= self.spec.stop_reversals
        return done

    def next_snr(self) -> float:  # pragma: no cover - abstract
        raise TypeError(f"{type(self).__name__} has no rule")

    def update(self, snr_db: float, correct: bool) -> None:  # pragma: no cover - abstract
        raise TypeError(f"{type(self).__name__} has no rule")

    def threshold(self) -> float:  # pragma: no cover - abstract
        raise TypeError(f"{type(self).__name__} has no rule")


@dataclass
class UpDownTrack(Track):
    """An up-down staircase (one track of :func:`updown_update`).

    Parameters
    ----------
    condition : str
        The condition of the track.
    spec : AdaptiveSpec
        The adaptive settings.
    n_labels : int
        Number of response labels (the guess rate is 1 / n_labels).
    snrs : list of float, optional
        Presented SNRs so far, in dB.
    correct : list of bool, optional
        Answers so far.
    reversals : list of bool, optional
        Whether each trial made a reversal.
    state : UpDownState or None, optional
        Ignored: set to the start state on creation.
    """

    state: UpDownState | None = None

    def __post_init__(self) -> None:
        self.state = UpDownState.start(spec=self.spec)

    def next_snr(self) -> float:
        return float(self.state.presented(spec=self.spec))

    def update(self, snr_db: float, correct: bool) -> None:
        self.state, reversal = updown_update(self.state, np.asarray(correct), spec=self.spec)
        self.snrs.append(float(snr_db))
        self.correct.append(bool(correct))
        self.reversals.append(bool(reversal))

    def threshold(self) -> float:
        return updown_threshold(self.snrs, self.reversals, spec=self.spec)


@dataclass
class QuestPlusTrack(Track):
    """QUEST+ over (threshold, spread) of a cumulative Gaussian, guess 1/K, fixed lapse.

    Parameters
    ----------
    condition : str
        The condition of the track.
    spec : AdaptiveSpec
        The adaptive settings.
    n_labels : int
        Number of response labels (the guess rate is 1 / n_labels).
    snrs : list of float, optional
        Presented SNRs so far, in dB.
    correct : list of bool, optional
        Answers so far.
    reversals : list of bool, optional
        Whether each trial made a reversal.
    _qp, _next : optional
        Internal state, set on creation (leave the defaults).
    """

    _qp: Any = None
    _next: float | None = None

    def __post_init__(self) -> None:
        import questplus

        grid = self.spec.grid
        half = self.spec.snr_step_db / 2.0
        thresholds = np.round(np.arange(grid[0] - 4 * half, grid[-1] + 4 * half + 1e-9, half), 6)
        self._qp = questplus.QuestPlus(
            stim_domain={"intensity": grid},
            param_domain={
                "mean": thresholds,
                "sd": np.asarray(self.spec.quest_spreads_db, float),
                "lower_asymptote": 1.0 / self.n_labels,
                "lapse_rate": float(self.spec.quest_lapse),
            },
            outcome_domain={"response": ["Correct", "Incorrect"]},
            func="norm_cdf",
            stim_scale="linear",
            stim_selection_method="min_entropy",
            param_estimation_method="mean",
        )
        self._next = float(self.spec.start_snr_db)

    def next_snr(self) -> float:
        if self._next is None:
            self._next = float(self._qp.next_stim["intensity"])
        return float(snr_on_grid(self._next, spec=self.spec))

    def update(self, snr_db: float, correct: bool) -> None:
        snr = float(snr_on_grid(snr_db, spec=self.spec))
        self._qp.update(
            stim={"intensity": snr}, outcome={"response": "Correct" if correct else "Incorrect"}
        )
        previous = self.snrs[-1] if self.snrs else None
        before = self.snrs[-2] if len(self.snrs) > 1 else None
        self.snrs.append(float(snr_db))
        self.correct.append(bool(correct))
        # QUEST+ has no steps; a reversal is a change of direction of the presented SNR.
        rev = False
        if previous is not None and before is not None and snr != previous and previous != before:
            rev = (snr - previous) * (previous - before) < 0
        self.reversals.append(bool(rev))
        self._next = None

    def threshold(self) -> float:
        """Threshold at ``spec.target`` of the posterior-mean cumulative Gaussian."""
        from scipy.stats import norm

        est = self._qp.param_estimate
        g, lam = 1.0 / self.n_labels, self.spec.quest_lapse
        f = (self.spec.target - g) / (1.0 - g - lam)
        if not 0.0 < f < 1.0:
            return float("nan")
        return float(est["mean"] + est["sd"] * norm.ppf(f))


_TRACKS = {"updown": UpDownTrack, "quest_plus": QuestPlusTrack}


class Tracks:
    """The tracks of one session, one per condition.

    Parameters
    ----------
    spec : AdaptiveSpec
        The adaptive settings; ``spec.method`` picks the track class.
    conditions : sequence of str
        One track per condition.
    n_labels : int
        Number of response labels.

    Raises
    ------
    ConfigError
        If ``spec.method`` is unknown.
    """

    def __init__(self, spec: AdaptiveSpec, conditions: Sequence[str], *, n_labels: int) -> None:
        if spec.method not in _TRACKS:
            raise ConfigError(
                f"adaptive method must be one of {', '.join(ADAPTIVE_METHODS)}, got {spec.method!r}"
            )
        self.spec = spec
        self.tracks: dict[str, Track] = {
            c: _TRACKS[spec.method](condition=c, spec=spec, n_labels=n_labels) for c in conditions
        }

    def __getitem__(self, condition: str) -> Track:
        try:
            return self.tracks[condition]
        except KeyError:
            raise ConfigError(
                f"no adaptive track for condition {condition!r} (tracks: {', '.join(self.tracks)})"
            ) from None

    @property
    def finished(self) -> bool:
        return all(t.finished for t in self.tracks.values())

    def replay(self, history: Sequence[tuple[str, float, bool]]) -> Tracks:
        """Feed stored (condition, presented SNR, correct) answers in trial order."""
        for condition, snr, correct in history:
            self[condition].update(float(snr), bool(correct))
        return self

    def thresholds(self) -> dict[str, float]:
        return {c: t.threshold() for c, t in self.tracks.items()}


# --------------------------------------------------------------------------------------------
# Planning and clips
# --------------------------------------------------------------------------------------------


class ClipIndex:
    """The main clips of a stimulus set by (token, condition, SNR), checked against a grid.

    Parameters
    ----------
    clips : sequence
        The stimulus set's clips (practice clips and clips without an SNR are ignored).
    spec : AdaptiveSpec
        Gives the SNR grid every (token, condition) must cover.
    tolerance_db : float, optional
        Largest allowed difference between a clip's measured and nominal SNR (default 0.2 dB).

    Raises
    ------
    StimulusError
        If a clip's measured SNR is off by more than ``tolerance_db``, or a grid point has no
        clip.
    """

    def __init__(self, clips: Sequence[Any], *, spec: AdaptiveSpec, tolerance_db: float = 0.2):
        self.spec = spec
        self._by_key: dict[tuple[str, str, float], Any] = {}
        self.tokens: dict[str, dict[str, str]] = {}  # condition -> token -> label
        for clip in clips:
            if (getattr(clip, "role", "main") or "main") != "main":
                continue
            snr = getattr(clip, "snr_db", None)
            if snr is None:
                continue
            measured = getattr(clip, "measured_snr_db", None)
            if measured is not None and abs(float(measured) - float(snr)) > tolerance_db:
                raise StimulusError(
                    f"clip {clip.id}: measured SNR {float(measured):.2f} dB differs from its "
                    f"nominal {float(snr):g} dB by more than {tolerance_db:g} dB"
                )
            key = (str(clip.token), str(clip.condition), round(float(snr), 3))
            self._by_key[key] = clip
            self.tokens.setdefault(str(clip.condition), {})[str(clip.token)] = str(clip.label)
        grid = [round(float(s), 3) for s in spec.grid]
        missing = [
            f"{token} {condition} {snr:g} dB"
            for condition, tokens in self.tokens.items()
            for token in tokens
            for snr in grid
            if (token, condition, snr) not in self._by_key
        ]
        if missing:
            shown = ", ".join(missing[:3]) + (
                f" and {len(missing) - 3} more" if len(missing) > 3 else ""
            )
            raise StimulusError(
                f"the stimulus set does not cover the adaptive SNR grid "
                f"({spec.min_snr_db:g} to {spec.max_snr_db:g} dB in {spec.snr_step_db:g} dB "
                f"steps): missing {shown}; rebuild the stimuli with this protocol"
            )

    def clip(self, token: str, condition: str, snr_db: float) -> Any:
        key = (token, condition, round(float(snr_on_grid(snr_db, spec=self.spec)), 3))
        try:
            return self._by_key[key]
        except KeyError:
            raise StimulusError(
                f"no clip for token {token}, condition {condition}, SNR {key[2]:g} dB"
            ) from None


def plan_adaptive_trials(
    *,
    tokens: Mapping[str, Mapping[str, str]],
    conditions: Sequence[str],
    spec: AdaptiveSpec,
    seed: int,
    practice_clips: Sequence[ClipSpec] = (),
    practice_trials: int = 0,
    break_every: int = 0,
) -> list[Trial]:
    """Plan an adaptive session: practice first, then ``max_trials`` slots per track, interleaved.

    Parameters
    ----------
    tokens : mapping condition -> (token -> label)
        The main tokens available in each condition.
    conditions : sequence of str
        One track per condition.
    spec : AdaptiveSpec
    seed : int
        The participant's order seed (:func:`perceptual.trials.participant_seed`).
    practice_clips, practice_trials, break_every
        As in :func:`perceptual.trials.plan_trials`.

    Returns
    -------
    list of Trial
        Main trials have ``snr_db = None`` and an empty ``stimulus_id`` / ``stimulus_file``: the
        session fills them in when it presents the trial. ``repetition`` is the trial's position
        in its track.
    """
    if spec.max_trials < 1:
        raise ConfigError(f"adaptive.max_trials must be >= 1, got {spec.max_trials}")
    for c in conditions:
        if not tokens.get(c):
            raise StimulusError(f"the stimulus set has no main clips of condition {c!r}")
    rng = np.random.default_rng(seed)
    practice: list[Trial] = []
    if practice_trials:
        # Reuse the fixed planner for the practice part (same draws as a fixed session).
        dummy = ClipSpec(
            id="-", file="-", role="main", condition="-", snr_db=0.0, label="-", token="-"
        )
        practice = [
            t
            for t in plan_trials(
                clips=[*practice_clips, dummy], seed=seed, practice_trials=practice_trials
            )
            if t.role == "practice"
        ]
    sequences: dict[str, list[str]] = {}
    for c in conditions:
        names = sorted(tokens[c])
        seq: list[str] = []
        while len(seq) < spec.max_trials:
            seq.extend(names[i] for i in rng.permutation(len(names)))
        sequences[c] = seq[: spec.max_trials]
    slots = [c for c in conditions for _ in range(spec.max_trials)]
    order = [slots[i] for i in rng.permutation(len(slots))]
    position = dict.fromkeys(conditions, 0)
    trials = list(practice)
    for m, c in enumerate(order):
        token = sequences[c][position[c]]
        trials.append(
            Trial(
                index=len(trials),
                role="main",
                main_index=m,
                block=1,
                repetition=position[c],
                stimulus_id="",
                stimulus_file="",
                condition=c,
                snr_db=None,
                label=tokens[c][token],
                token=token,
                break_before=bool(break_every and m > 0 and m % break_every == 0),
            )
        )
        position[c] += 1
    return trials


def resolve_trial(trial: Trial, snr_db: float, clip: Any) -> Trial:
    """``trial`` with its presented SNR and clip filled in.

    Parameters
    ----------
    trial : Trial
        A planned main trial of an adaptive session.
    snr_db : float
        The SNR presented, in dB.
    clip : Clip
        The clip presented (its ``id`` and ``file`` are used).

    Returns
    -------
    Trial
        A copy of ``trial`` with ``snr_db``, ``stimulus_id`` and ``stimulus_file`` set.
    """
    return replace(
        trial, snr_db=float(snr_db), stimulus_id=str(clip.id), stimulus_file=str(clip.file)
    )


def p_correct_logistic(
    snr_db: np.ndarray,
    *,
    threshold_db: np.ndarray,
    spread_db: np.ndarray,
    guess: float,
    lapse: float,
) -> np.ndarray:
    """ψ = g + (1 − g − λ) / (1 + exp(−(snr − θ)/σ)) on arrays (the simulated observers' curve)."""
    z = (np.asarray(snr_db, float) - threshold_db) / spread_db
    return guess + (1.0 - guess - lapse) / (1.0 + np.exp(-z))


def plan_adaptive_session(protocol: Any, clips: Any, participant: str) -> list[Trial]:
    """The trial list of ``participant`` for an adaptive ``protocol`` and a set's clips.

    Parameters
    ----------
    protocol : Protocol
        An adaptive protocol.
    clips : sequence
        The stimulus set's clips.
    participant : str
        Participant id (seeds the order).

    Returns
    -------
    list of Trial
        As :func:`plan_adaptive_trials`.

    Raises
    ------
    StimulusError
        If the clips do not cover the SNR grid, or a condition has no main clip.
    ConfigError
        If ``max_trials`` is below 1.
    """
    from perceptual.trials import participant_seed

    spec = protocol.adaptive
    index = ClipIndex(clips, spec=spec)
    practice = [
        c if isinstance(c, ClipSpec) else ClipSpec.from_clip(c)
        for c in clips
        if (getattr(c, "role", "main") or "main") == "practice"
    ]
    return plan_adaptive_trials(
        tokens={c: index.tokens.get(c, {}) for c in protocol.conditions},
        conditions=protocol.conditions,
        spec=spec,
        seed=participant_seed(protocol.seed, participant),
        practice_clips=practice,
        practice_trials=protocol.practice_trials,
        break_every=protocol.break_every,
    )
