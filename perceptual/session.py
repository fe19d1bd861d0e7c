"""A participant's session: the planned trial list walked through, one stored response at a time.

The same driver runs behind the Qt GUI, the simulated observers (``avhead experiment simulate``)
and the crash test, so all three share one notion of "the next trial":

- :func:`start_session` creates a session with a freshly planned list, or resumes an existing
  one. A participant id that already has a session is refused unless ``resume=True``; a
  completed session, or one made with another protocol or stimulus set, cannot be resumed.
- :attr:`Session.current` is the first unanswered trial: resuming continues exactly there.
- :meth:`Session.record` stores the answer to the current trial and returns only once it is
  committed to disk; only then does :attr:`Session.current` move on.

:class:`AdaptiveSession` runs an adaptive protocol (:mod:`perceptual.adaptive`): its main trials
are planned without an SNR; :attr:`~AdaptiveSession.current` fills in the SNR the trial's track
asks for and the clip of that token, condition and SNR; :meth:`~Session.record` stores the answer
together with what was presented (one transaction), then updates the track; trials of a stopped
track are passed over. Nothing of a track is stored but the trials: a session opened again (after
a crash, Quit, or in another process) replays its stored answers through fresh tracks and
continues with exactly the SNR the interrupted session would have presented next.
"""

from __future__ import annotations

import copy
import hashlib
import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from perceptual.adaptive import ClipIndex, Tracks, plan_adaptive_session, resolve_trial
from perceptual.errors import StoreError
from perceptual.store import Response, ResponseStore, SessionRecord, utc_now
from perceptual.trials import Trial, participant_seed, plan_session

__all__ = [
    "Session",
    "AdaptiveSession",
    "start_session",
    "resume_session",
    "open_session",
    "manifest_sha256",
]

_log = logging.getLogger(__name__)


class Session:
    """One participant's progress through a stored trial list (see :func:`start_session`).

    Parameters
    ----------
    store : ResponseStore
        The store holding the session.
    record : SessionRecord
        The stored session; its planned trials and answers are read from ``store``.
    """

    def __init__(self, store: ResponseStore, record: SessionRecord) -> None:
        self.store = store
        self.info = record
        self.trials: list[Trial] = store.planned_trials(record.session)
        self._answered = set(store.answered_trials(record.session))
        self._next = self._first_unanswered(0)
        #: Milliseconds from the call of :meth:`record` to its durable commit, per response.
        self.commit_ms: list[float] = []

    @property
    def session_id(self) -> str:
        return self.info.session

    @property
    def participant(self) -> str:
        return self.info.participant

    @property
    def response_labels(self) -> tuple[str, ...]:
        return self.info.response_labels

    @property
    def current(self) -> Trial | None:
        """The first unanswered trial, or ``None`` when the session is complete."""
        return None if self._next is None else self.trials[self._next]

    @property
    def finished(self) -> bool:
        return self._next is None

    @property
    def n_answered(self) -> int:
        return len(self._answered)

    def progress(self, role: str = "main") -> tuple[int, int]:
        """(answered, planned) trials of ``role`` ("main" or "practice")."""
        planned = [t.index for t in self.trials if t.role == role]
        return sum(i in self._answered for i in planned), len(planned)

    def record(
        self,
        response: str,
        *,
        rt_ms: float,
        input: str,
        trial_onset_utc: str | None = None,
        clip_onset_ms: float | None = None,
        av_offset_ms: float | None = None,
    ) -> Response:
        """Store the answer to :attr:`current` (durably) and move to the next trial."""
        trial = self.current
        if trial is None:
            raise StoreError(f"session {self.session_id} is complete: no trial left to answer")
        start = time.perf_counter()
        presented = self._presented(trial)
        stored = self.store.record_response(
            self.session_id,
            trial.index,
            response=response,
            rt_ms=rt_ms,
            input=input,
            trial_onset_utc=trial_onset_utc or utc_now(),
            clip_onset_ms=clip_onset_ms,
            av_offset_ms=av_offset_ms,
            presented=presented,
        )
        self.commit_ms.append((time.perf_counter() - start) * 1000.0)
        self._answered.add(trial.index)
        self._after_record(trial, stored)
        self._next = self._first_unanswered(trial.index + 1)
        if self._next is None:
            self.store.set_status(self.session_id, "completed", detail=f"{len(self.trials)} trials")
            self.info = self.store.get_session(self.session_id) or self.info
        return stored

    def upcoming(self) -> Trial | None:
        """The trial after :attr:`current` if it is known before the current answer (to preload).

        For a fixed list that is simply the next planned trial.
        """
        trial = self.current
        if trial is None or trial.index + 1 >= len(self.trials):
            return None
        return self.trials[trial.index + 1]

    def _presented(self, trial: Trial) -> tuple[str, str, float] | None:
        """What the store records as presented for ``trial`` (adaptive sessions only)."""
        return None

    def _after_record(self, trial: Trial, stored: Response) -> None:
        """Hook after an answer is stored (adaptive sessions update their tracks)."""

    def log_event(self, kind: str, detail: str = "") -> None:
        self.store.log_event(self.session_id, kind, detail)

    def interrupt(self, reason: str = "") -> None:
        """Mark the session interrupted (resumable); every answered trial is already stored."""
        if not self.finished:
            self.store.set_status(self.session_id, "interrupted", detail=reason)
            self.info = self.store.get_session(self.session_id) or self.info

    def _first_unanswered(self, start: int) -> int | None:
        for i in range(start, len(self.trials)):
            if i not in self._answered:
                return i
        for i in range(start):  # a gap before ``start`` (never made by this driver)
            if i not in self._answered:
                return i
        return None


def start_session(
    store: ResponseStore,
    *,
    participant: str,
    trials: Sequence[Trial] | None,
    protocol_name: str,
    protocol_sha256: str,
    stimuli_sha256: str,
    stimuli_path: str,
    seed: int,
    randomisation: str,
    response_labels: Sequence[str],
    participant_info: Mapping[str, Any] | None = None,
    kind: str = "human",
    resume: bool = False,
    mode: str = "lab",
    protocol: Any = None,
    stimulus_set: Any = None,
) -> Session:
    """Create the session of ``participant`` or, with ``resume=True``, continue it.

    ``trials`` is the planned list for a new session (ignored when resuming: the stored list
    is used). Raises :class:`StoreError` when the id already has a session and ``resume`` is
    false, when there is nothing to resume, or when the existing session was made with another
    protocol or stimulus set or is already complete.

    Parameters
    ----------
    store : ResponseStore
        The response store.
    participant : str
        Participant id.
    trials : sequence of Trial or None
        The planned trial list of a new session; None when resuming.
    protocol_name, protocol_sha256 : str
        Name and sha256 of the protocol.
    stimuli_sha256 : str
        sha256 of the stimulus set's manifest (see :func:`manifest_sha256`).
    stimuli_path : str
        The stimulus-set folder.
    seed : int
        The participant's order seed.
    randomisation : str
        The protocol's randomisation, or ``"adaptive"`` for an adaptive session.
    response_labels : sequence of str
        The response alternatives.
    participant_info : Mapping[str, Any] or None, optional
        Answers of the participant dialog.
    kind : str, optional
        ``"human"`` (default) or ``"simulated"``.
    resume : bool, optional
        Continue the participant's existing session instead of creating one (default False).
    mode : str, optional
        ``"lab"`` (default: the Qt app, simulations) or ``"online"`` (the browser); recorded
        with a new session, ignored when resuming.
    protocol, stimulus_set : optional
        The protocol and stimulus set, for an adaptive session (read from the session's
        stimulus folder when not given).

    Returns
    -------
    Session
        The session, positioned at its first unanswered trial (an :class:`AdaptiveSession`
        when ``randomisation`` is ``"adaptive"``).

    Raises
    ------
    StoreError
        In the cases above, or when a new session has no trial list.
    """
    existing = store.find_session(participant)
    if existing is None:
        if resume:
            raise StoreError(
                f"cannot resume: participant {participant} has no session in {store.path}"
            )
        if not trials:
            raise StoreError("cannot start a session without a planned trial list")
        record = store.create_session(
            participant=participant,
            trials=trials,
            protocol_name=protocol_name,
            protocol_sha256=protocol_sha256,
            stimuli_sha256=stimuli_sha256,
            stimuli_path=stimuli_path,
            seed=seed,
            randomisation=randomisation,
            response_labels=response_labels,
            participant_info=participant_info,
            kind=kind,
            mode=mode,
        )
        _log.info("participant %s: new session %s", participant, record.session)
        if record.randomisation == "adaptive":
            return AdaptiveSession.from_record(
                store, record, protocol=protocol, stimulus_set=stimulus_set
            )
        return Session(store, record)
    done = store.n_answered(existing.session)
    if not resume:
        raise StoreError(
            f"participant {participant} already has a session in {store.path} "
            f"({done} of {existing.n_trials} trials answered, {existing.status}); "
            + (
                "choose another participant id"
                if existing.status == "completed"
                else "resume it (--resume) or choose another participant id"
            )
        )
    if existing.status == "completed":
        raise StoreError(
            f"participant {participant} has already completed the session in {store.path}"
        )
    for what, theirs, ours in (
        ("protocol", existing.protocol_sha256, protocol_sha256),
        ("stimulus set", existing.stimuli_sha256, stimuli_sha256),
    ):
        if theirs != ours:
            raise StoreError(
                f"cannot resume participant {participant}: the session was started with another "
                f"{what} (sha256 {theirs[:12]}..., now {ours[:12]}...)"
            )
    return resume_session(store, participant, protocol=protocol, stimulus_set=stimulus_set)


def resume_session(
    store: ResponseStore, participant: str, *, protocol: Any = None, stimulus_set: Any = None
) -> Session:
    """Continue the stored session of ``participant`` at its first unanswered trial.

    An adaptive session recomputes its tracks from the stored trials; it needs its protocol and
    stimulus set, which are read from the session's stimulus folder when not given.

    Parameters
    ----------
    store : ResponseStore
        The response store.
    participant : str
        Participant id.
    protocol, stimulus_set : optional
        The protocol and stimulus set of an adaptive session.

    Returns
    -------
    Session
        The session, marked running (an :class:`AdaptiveSession` when adaptive).

    Raises
    ------
    StoreError
        If the participant has no session or has completed it.
    """
    existing = store.find_session(participant)
    if existing is None:
        raise StoreError(f"cannot resume: participant {participant} has no session in {store.path}")
    if existing.status == "completed":
        raise StoreError(
            f"participant {participant} has already completed the session in {store.path}"
        )
    index = store.first_unanswered(existing.session)
    store.set_status(existing.session, "running", detail=f"resume at trial {index}")
    _log.info(
        "participant %s: resuming session %s at trial %s", participant, existing.session, index
    )
    record = store.get_session(existing.session)
    assert record is not None
    if record.randomisation == "adaptive":
        return AdaptiveSession.from_record(
            store, record, protocol=protocol, stimulus_set=stimulus_set
        )
    return Session(store, record)


def manifest_sha256(folder: str | Path) -> str:
    """sha256 of a stimulus set's ``manifest.json`` bytes: the identity the store records.

    Parameters
    ----------
    folder : str or pathlib.Path
        The stimulus-set folder.

    Returns
    -------
    str
        Hex sha256 of ``folder/manifest.json``.

    Raises
    ------
    StoreError
        If the manifest cannot be read.
    """
    path = Path(folder) / "manifest.json"
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError as exc:
        raise StoreError(f"cannot read the stimulus manifest {path}: {exc}") from exc


def open_session(
    store: ResponseStore,
    *,
    protocol: Any,
    stimulus_set: Any,
    participant: str,
    participant_info: Mapping[str, Any] | None = None,
    kind: str = "human",
    resume: bool = False,
    mode: str = "lab",
) -> Session:
    """:func:`start_session` for a :class:`~perceptual.protocol.Protocol` and a stimulus set.

    A new session's list is planned by :func:`perceptual.trials.plan_session` (adaptive
    protocols: :func:`perceptual.adaptive.plan_adaptive_session`).

    Parameters
    ----------
    store : ResponseStore
        The response store.
    protocol : Protocol
        The protocol.
    stimulus_set : StimulusSet
        The stimulus set built from it.
    participant : str
        Participant id.
    participant_info : Mapping[str, Any] or None, optional
        Answers of the participant dialog.
    kind : str, optional
        ``"human"`` (default) or ``"simulated"``.
    resume : bool, optional
        Continue the participant's existing session (default False).
    mode : str, optional
        ``"lab"`` (default) or ``"online"``, as :func:`start_session`.

    Returns
    -------
    Session
        As :func:`start_session`.

    Raises
    ------
    StoreError
        As :func:`start_session`, or when the manifest cannot be read.
    """
    folder = Path(stimulus_set.root)
    existing = store.find_session(participant)
    trials = None
    adaptive = bool(getattr(protocol, "is_adaptive", False))
    if existing is None and not resume:
        if adaptive:
            trials = plan_adaptive_session(protocol, stimulus_set.clips, participant)
        else:
            trials = plan_session(protocol, stimulus_set.clips, participant)
    return start_session(
        store,
        participant=participant,
        trials=trials,
        protocol_name=protocol.name,
        protocol_sha256=protocol.sha256,
        stimuli_sha256=manifest_sha256(folder),
        stimuli_path=str(folder.resolve()),
        seed=participant_seed(protocol.seed, participant),
        randomisation="adaptive" if adaptive else protocol.randomisation,
        response_labels=protocol.response.labels,
        participant_info=participant_info,
        kind=kind,
        resume=resume,
        mode=mode,
        protocol=protocol,
        stimulus_set=stimulus_set,
    )


# --------------------------------------------------------------------------------------------
# Adaptive sessions
# --------------------------------------------------------------------------------------------


class AdaptiveSession(Session):
    """A session whose main trials get their SNR from per-condition adaptive tracks.

    Parameters
    ----------
    store : ResponseStore
        The store holding the session.
    record : SessionRecord
        The stored session; the tracks are replayed from its answered trials.
    protocol : Protocol
        The adaptive protocol of the session.
    stimulus_set : StimulusSet
        Its stimulus set (the clips of every SNR a track can reach).

    Raises
    ------
    StoreError
        If ``protocol`` is not adaptive.
    """

    def __init__(
        self, store: ResponseStore, record: SessionRecord, *, protocol: Any, stimulus_set: Any
    ) -> None:
        if not getattr(protocol, "is_adaptive", False) or protocol.adaptive is None:
            raise StoreError(
                f"session {record.session} is adaptive but protocol '{protocol.name}' is not"
            )
        self.protocol = protocol
        self.stimulus_set = stimulus_set
        self.spec = protocol.adaptive
        self.index = ClipIndex(stimulus_set.clips, spec=self.spec)
        self.tracks: Tracks | None = None
        self._resolved: tuple[tuple[int, int], Trial] | None = None
        super().__init__(store, record)
        self.tracks = Tracks(
            self.spec, protocol.conditions, n_labels=len(record.response_labels)
        ).replay([(c, s, ok) for _, c, s, ok in store.answered_history(record.session)])
        self._next = self._first_unanswered(0)

    @classmethod
    def from_record(
        cls,
        store: ResponseStore,
        record: SessionRecord,
        *,
        protocol: Any = None,
        stimulus_set: Any = None,
    ) -> AdaptiveSession:
        """Open a stored adaptive session (its stimulus set and protocol read when not given)."""
        if stimulus_set is None:
            from perceptual.stimulus_set import load_stimulus_set

            stimulus_set = load_stimulus_set(record.stimuli_path)
        folder = Path(stimulus_set.root)
        if manifest_sha256(folder) != record.stimuli_sha256:
            raise StoreError(
                f"session {record.session} was made with another stimulus set than {folder} "
                f"(manifest sha256 {record.stimuli_sha256[:12]}...)"
            )
        if protocol is None:
            protocol = stimulus_set.protocol()
        if protocol.sha256 != record.protocol_sha256:
            raise StoreError(
                f"session {record.session} was made with another protocol (sha256 "
                f"{record.protocol_sha256[:12]}..., now {protocol.sha256[:12]}...)"
            )
        return cls(store, record, protocol=protocol, stimulus_set=stimulus_set)

    # -- which trial comes next -----------------------------------------------------------------

    def _skipped(self, trial: Trial) -> bool:
        return (
            trial.role == "main"
            and self.tracks is not None
            and self.tracks[trial.condition].finished
        )

    def _first_unanswered(self, start: int) -> int | None:
        for i in [*range(start, len(self.trials)), *range(start)]:
            if i not in self._answered and not self._skipped(self.trials[i]):
                return i
        return None

    def _resolve(self, trial: Trial) -> Trial:
        if trial.role != "main" or self.tracks is None:
            return trial
        track = self.tracks[trial.condition]
        key = (trial.index, track.n_trials)
        if self._resolved is not None and self._resolved[0] == key:
            return self._resolved[1]
        snr = track.next_snr()
        resolved = resolve_trial(trial, snr, self.index.clip(trial.token, trial.condition, snr))
        self._resolved = (key, resolved)
        return resolved

    @property
    def current(self) -> Trial | None:
        """The first unanswered trial of a running track, with its SNR and clip filled in."""
        trial = super().current
        return None if trial is None else self._resolve(trial)

    def upcoming(self) -> Trial | None:
        """The next trial, to preload its clip while the current one is answered.

        Another track's next trial does not depend on the current answer; the same track's next
        one does, and is returned for the more likely answer (correct when ``target >= 0.5``).
        """
        trial = self.current
        if trial is None:
            return None
        for i in range(trial.index + 1, len(self.trials)):
            nxt = self.trials[i]
            if i in self._answered or self._skipped(nxt):
                continue
            if nxt.role == "main" and trial.role == "main" and nxt.condition == trial.condition:
                # It depends on this answer: guess the more likely one (right when the target is
                # above 50 %). A wrong guess only means the clip is opened at presentation.
                track = copy.deepcopy(self.tracks[nxt.condition])
                track.update(float(trial.snr_db), self.spec.target >= 0.5)
                if track.finished:
                    return None
                snr = track.next_snr()
                return resolve_trial(nxt, snr, self.index.clip(nxt.token, nxt.condition, snr))
            if nxt.role != "main":
                return nxt
            track = self.tracks[nxt.condition]
            snr = track.next_snr()
            return resolve_trial(nxt, snr, self.index.clip(nxt.token, nxt.condition, snr))
        return None

    def progress(self, role: str = "main") -> tuple[int, int]:
        """(answered, planned) trials of ``role``; a stopped track's unused trials are dropped."""
        if role != "main" or self.tracks is None:
            return super().progress(role)
        done = sum(1 for t in self.trials if t.role == "main" and t.index in self._answered)
        left = sum(
            1
            for t in self.trials
            if t.role == "main" and t.index not in self._answered and not self._skipped(t)
        )
        return done, done + left

    # -- recording ------------------------------------------------------------------------------

    def _presented(self, trial: Trial) -> tuple[str, str, float] | None:
        if trial.role != "main":
            return None
        if trial.snr_db is None or not trial.stimulus_id:
            raise StoreError(f"adaptive trial {trial.index} has no presented clip")
        return trial.stimulus_id, trial.stimulus_file, float(trial.snr_db)

    def _after_record(self, trial: Trial, stored: Response) -> None:
        if trial.role == "main" and self.tracks is not None:
            self.tracks[trial.condition].update(float(trial.snr_db), bool(stored.correct))
            self._resolved = None
            self.trials[trial.index] = trial
