"""An adaptive session: the stored trial list walked through with one SNR track per condition.

:class:`AdaptiveSession` is a :class:`perceptual.session.Session` whose main trials are planned
without an SNR (:func:`perceptual.adaptive.plan_adaptive_trials`): :attr:`~AdaptiveSession.current`
fills in the SNR that the trial's track asks for and the clip of that token, condition and SNR;
:meth:`~perceptual.session.Session.record` stores the answer together with what was presented
(one transaction), then updates the track. Trials of a track that has stopped are passed over.

Nothing of a track is stored but the trials themselves: a session opened again (after a crash,
Quit, or in another process) replays its stored answers through fresh tracks
(:meth:`perceptual.adaptive.Tracks.replay`) and continues with exactly the SNR the interrupted
session would have presented next.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from avhead.errors import StoreError
from perceptual.adaptive import ClipIndex, Tracks, plan_adaptive_trials, resolve_trial
from perceptual.session import Session, manifest_sha256
from perceptual.store import Response, ResponseStore, SessionRecord
from perceptual.trials import ClipSpec, Trial, participant_seed

__all__ = ["AdaptiveSession", "plan_adaptive_session"]

_log = logging.getLogger(__name__)


def plan_adaptive_session(protocol: Any, clips: Any, participant: str) -> list[Trial]:
    """The trial list of ``participant`` for an adaptive ``protocol`` and a set's clips."""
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


class AdaptiveSession(Session):
    """A session whose main trials get their SNR from per-condition adaptive tracks."""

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
        """The next trial if its SNR does not depend on the current answer (another track's)."""
        trial = self.current
        if trial is None:
            return None
        for i in range(trial.index + 1, len(self.trials)):
            nxt = self.trials[i]
            if i in self._answered or self._skipped(nxt):
                continue
            if nxt.role == "main" and trial.role == "main" and nxt.condition == trial.condition:
                return None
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
