"""Trial lists: the per-participant, seeded order in which a stimulus set is presented.

A session presents ``practice_trials`` practice clips first, then every main clip of the stimulus
set ``repetitions`` times, in an order drawn from a generator seeded by the protocol's seed and the
participant id (:func:`participant_seed`): the same protocol, stimulus set and participant always
give the same list, and two participants get different lists.

``randomisation`` is ``"full"`` (all main trials shuffled together) or ``"blocked_by_snr"`` (one
block per SNR, the blocks in a random order per participant, trials shuffled within each block).
A break is due before main trial ``m`` when ``m`` is a positive multiple of ``break_every`` and,
in blocked designs, at every block boundary.

The list is planned once, when a session starts, and stored with it (:mod:`perceptual.store`);
resuming a session reads the stored list back instead of planning again, so a change of code or
of the stimulus folder can never reorder a half-done session. Resuming and refusing a second
participant with an existing id are :mod:`perceptual.session`'s job.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from avhead.errors import ConfigError
from perceptual.errors import StimulusError

__all__ = [
    "Trial",
    "ClipSpec",
    "RANDOMISATIONS",
    "participant_seed",
    "plan_trials",
    "plan_session",
]

RANDOMISATIONS = ("full", "blocked_by_snr")
ROLES = ("practice", "main")


@dataclass(frozen=True)
class ClipSpec:
    """What the trial planner needs to know about one clip of a stimulus set.

    Parameters
    ----------
    id : str
        Clip id.
    file : str
        Clip file inside the stimulus set.
    role : str
        ``"main"`` or ``"practice"``.
    condition : str
        The condition the clip shows.
    snr_db : float or None
        SNR in dB (None when not given).
    label : str
        The correct answer.
    token : str
        Token id (may be empty).
    """

    id: str
    file: str
    role: str
    condition: str
    snr_db: float | None
    label: str
    token: str

    @classmethod
    def from_clip(cls, clip: Any) -> ClipSpec:
        """Build from any object with the manifest's clip fields (attributes or mapping keys)."""

        def get(name: str) -> Any:
            if isinstance(clip, dict):
                return clip.get(name)
            return getattr(clip, name, None)

        snr = get("snr_db")
        return cls(
            id=str(get("id")),
            file=str(get("file")),
            role=str(get("role") or "main"),
            condition=str(get("condition")),
            snr_db=None if snr is None else float(snr),
            label=str(get("label")),
            token=str(get("token") or ""),
        )


@dataclass(frozen=True)
class Trial:
    """One planned presentation.

    ``index`` is the 0-based position in the session's list (practice first), ``main_index`` the
    0-based position among the main trials (``None`` for practice), ``block`` 0 for practice and
    1, 2, ... for the main blocks (a single block 1 when the order is fully random).
    ``label`` is the correct answer; ``break_before`` says a break screen comes first.

    Parameters
    ----------
    index : int
        Position in the session's list, 0-based (practice first).
    role : str
        ``"main"`` or ``"practice"``.
    main_index : int or None
        Position among the main trials, 0-based; None for practice.
    block : int
        0 for practice, 1, 2, ... for the main blocks.
    repetition : int
        Which presentation of the clip this is, 0-based.
    stimulus_id : str
        Clip id.
    stimulus_file : str
        Clip file inside the stimulus set.
    condition : str
        The condition the clip shows.
    snr_db : float or None
        SNR in dB.
    label : str
        The correct answer.
    token : str
        Token id.
    break_before : bool, optional
        Whether a break screen comes first (default False).
    """

    index: int
    role: str
    main_index: int | None
    block: int
    repetition: int
    stimulus_id: str
    stimulus_file: str
    condition: str
    snr_db: float | None
    label: str
    token: str
    break_before: bool = False


def participant_seed(seed: int, participant: str) -> int:
    """The order seed of one participant: a stable hash of the protocol seed and the id.

    Unlike Python's ``hash``, it does not change between runs or machines.

    Parameters
    ----------
    seed : int
        The protocol's master seed.
    participant : str
        Participant id.

    Returns
    -------
    int
        A non-negative 63-bit seed.
    """
    digest = hashlib.sha256(f"{int(seed)}\x00{participant}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1  # a non-negative int64


def plan_trials(
    *,
    clips: Sequence[ClipSpec],
    seed: int,
    randomisation: str = "full",
    repetitions: int = 1,
    practice_trials: int = 0,
    break_every: int = 0,
) -> list[Trial]:
    """Plan one session's trial list.

    Parameters
    ----------
    clips : sequence of ClipSpec
        Every clip of the stimulus set; ``role`` ``"main"`` clips are the experiment,
        ``"practice"`` clips are drawn for the practice trials.
    seed : int
        The order seed (see :func:`participant_seed`).
    randomisation : {"full", "blocked_by_snr"}
    repetitions : int
        How many times each main clip is presented.
    practice_trials : int
        Number of practice trials (0 = none); practice clips are reused in a new random order
        when there are fewer of them than trials.
    break_every : int
        Main trials between breaks (0 = breaks only between SNR blocks, if blocked).

    Returns
    -------
    list of Trial, length practice_trials + repetitions * n_main_clips
    """
    if randomisation not in RANDOMISATIONS:
        raise ConfigError(
            f"randomisation must be one of {', '.join(RANDOMISATIONS)}, got {randomisation!r}"
        )
    for name, value, low in (
        ("repetitions", repetitions, 1),
        ("practice_trials", practice_trials, 0),
        ("break_every", break_every, 0),
    ):
        if int(value) != value or value < low:
            raise ConfigError(f"{name} must be an integer >= {low}, got {value!r}")
    for clip in clips:
        if clip.role not in ROLES:
            raise StimulusError(
                f"clip {clip.id}: role must be 'main' or 'practice', got {clip.role!r}"
            )
    main = [c for c in clips if c.role == "main"]
    practice = [c for c in clips if c.role == "practice"]
    if not main:
        raise StimulusError("the stimulus set has no main clips (role 'main')")
    if practice_trials and not practice:
        raise StimulusError(
            f"the protocol asks for {practice_trials} practice trials but the stimulus set has "
            "no practice clips (role 'practice')"
        )
    rng = np.random.default_rng(seed)

    chosen_practice: list[ClipSpec] = []
    while len(chosen_practice) < practice_trials:
        chosen_practice.extend(practice[i] for i in rng.permutation(len(practice)))
    chosen_practice = chosen_practice[:practice_trials]

    # Main trials as (clip, repetition, block) in presentation order.
    items = [(clip, rep) for rep in range(int(repetitions)) for clip in main]
    ordered: list[tuple[ClipSpec, int, int]] = []
    if randomisation == "full":
        ordered = [(*items[i], 1) for i in rng.permutation(len(items))]
    else:
        snrs = sorted({_snr_key(c.snr_db) for c, _ in items})
        block_order = [snrs[i] for i in rng.permutation(len(snrs))]
        for block, snr in enumerate(block_order, start=1):
            in_block = [it for it in items if _snr_key(it[0].snr_db) == snr]
            ordered.extend((*in_block[i], block) for i in rng.permutation(len(in_block)))

    trials: list[Trial] = []
    for clip in chosen_practice:
        trials.append(_trial(len(trials), clip, role="practice", main_index=None, block=0, rep=0))
    previous_block = None
    for m, (clip, rep, block) in enumerate(ordered):
        due = m > 0 and (
            (break_every and m % break_every == 0)
            or (previous_block is not None and block != previous_block)
        )
        trials.append(
            _trial(len(trials), clip, role="main", main_index=m, block=block, rep=rep, brk=due)
        )
        previous_block = block
    return trials


def plan_session(protocol: Any, clips: Sequence[Any], participant: str) -> list[Trial]:
    """Plan the trial list of ``participant`` from a protocol and a stimulus set's clips.

    ``protocol`` needs the fields ``seed``, ``randomisation``, ``practice_trials`` and
    ``break_every`` of :class:`perceptual.protocol.Protocol`; ``clips`` are the stimulus set's
    clip records (any objects with the manifest's clip fields). Each main clip is presented
    ``protocol.repetitions`` times (``docs/protocols.md``).

    Parameters
    ----------
    protocol : Protocol
        The protocol (or any object with those fields).
    clips : sequence
        The stimulus set's clips (:class:`ClipSpec`, or records with the manifest's fields).
    participant : str
        Participant id; seeds the order with :func:`participant_seed`.

    Returns
    -------
    list of Trial
        Practice trials first, then ``repetitions`` presentations of each main clip.

    Raises
    ------
    ConfigError
        If the protocol's randomisation, repetitions, practice or break settings are invalid.
    StimulusError
        If a clip has an unknown role, there is no main clip, or practice trials are asked
        for without practice clips.
    """
    return plan_trials(
        clips=[c if isinstance(c, ClipSpec) else ClipSpec.from_clip(c) for c in clips],
        seed=participant_seed(protocol.seed, participant),
        randomisation=protocol.randomisation,
        repetitions=protocol.repetitions,
        practice_trials=protocol.practice_trials,
        break_every=protocol.break_every,
    )


def _snr_key(snr: float | None) -> float:
    return float("inf") if snr is None else float(snr)


def _trial(
    index: int, clip: ClipSpec, *, role: str, main_index: int | None, block: int, rep: int,
    brk: bool = False,
) -> Trial:  # fmt: skip
    return Trial(
        index=index,
        role=role,
        main_index=main_index,
        block=block,
        repetition=rep,
        stimulus_id=clip.id,
        stimulus_file=clip.file,
        condition=clip.condition,
        snr_db=clip.snr_db,
        label=clip.label,
        token=clip.token,
        break_before=bool(brk),
    )
