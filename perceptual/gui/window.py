"""The experiment window: one session, screen after screen, driven by a :class:`Session`.

Screens (``ExperimentWindow.phase``)::

    experimenter -> participant -> instructions -> [practice trials -> practice_done]
        -> trials (fixation -> clip -> response [-> feedback] -> iti), with breaks -> end

A trial: the fixation cross for ``Timing.fixation_ms``; then the clip with its sound (the trial
onset is the moment it is started: it was preloaded during the previous response); then the
response grid, whose appearance starts the reaction-time clock. The click (or key) is stored and
committed by :meth:`Session.record` before anything else happens; practice trials then show
feedback when the protocol asks for it; a short blank (``iti_ms``) leads to the next trial.

Esc asks for confirmation (in the window, no modal dialog); "Quit" marks the session
interrupted (every answer is already stored) and shows the exact command that resumes it;
"Continue" goes back to the response grid, or replays the interrupted clip from its fixation
cross (logged as an event). Closing the window during a session asks the same question first.
F11 toggles full screen. Every button takes the keyboard focus (Tab; a visible focus ring) and
Space or Return press the focused one.

The audio output the session plays through (:class:`perceptual.audio_devices.AudioDevice`), or
the fact that it is silent, and the presentation level the experimenter entered are stored in
the session record (``presentation`` table) when the session starts or resumes. With a
``meter`` (:class:`perceptual.presentation.MonitorSyncMeter`), each trial's clip onset and
audio-video offset are measured from a recording of what the sound device played.
"""

from __future__ import annotations

import logging
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, QTimer, QUrl
from PySide6.QtGui import QKeyEvent
from PySide6.QtMultimedia import QAudioOutput, QMediaPlayer
from PySide6.QtWidgets import QApplication, QMainWindow, QPushButton, QStackedWidget, QWidget

from avhead.errors import AvheadError
from perceptual.gui.player import ClipPlayer, PlaybackReport, VideoView
from perceptual.gui.widgets import ExperimenterPage, MessagePage, ParticipantPage, ResponsePage
from perceptual.session import Session, open_session
from perceptual.store import ResponseStore, new_participant_id, utc_now, validate_participant_id
from perceptual.trials import Trial

__all__ = ["Timing", "ExperimentWindow"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Timing:
    """Durations of the fixed parts of a trial, in milliseconds."""

    fixation_ms: int = 500
    feedback_ms: int = 1200
    iti_ms: int = 400


class ExperimentWindow(QMainWindow):
    """The participant-facing window of ``avhead experiment run`` (see the module docstring)."""

    def __init__(
        self,
        *,
        protocol: Any,
        stimulus_set: Any,
        store: ResponseStore,
        participant: str | None = None,
        resume: bool = False,
        timing: Timing | None = None,
        experimenter_screen: bool = True,
        resume_hint: str = "",
        audio_device: Any = None,
        silent: bool = False,
        meter: Any = None,
    ) -> None:
        super().__init__()
        self.audio_device = audio_device
        self.silent = bool(silent)
        self.meter = meter
        #: what ``run`` exits with: 0 when the session completed, 3 when it was interrupted
        self.exit_code = 0
        self.protocol = protocol
        self.stimulus_set = stimulus_set
        self.store = store
        self.timing = timing or Timing()
        self.resume_hint = resume_hint
        self.session: Session | None = None
        self.phase = "setup"
        self.last_report: PlaybackReport | None = None
        self.reports: list[PlaybackReport] = []
        self.setWindowTitle(f"avhead experiment: {protocol.name}")
        self.setStyleSheet(
            "QMainWindow, QStackedWidget > QWidget { background: #d8d8d8; }"
            "QPushButton { padding: 6px 28px; }"
            "QPushButton:focus { border: 4px solid #1565c0; border-radius: 4px; }"
            "QLineEdit:focus, QComboBox:focus, QCheckBox:focus { border: 3px solid #1565c0; }"
        )

        self.stack = QStackedWidget(self)
        self.setCentralWidget(self.stack)
        noise = getattr(stimulus_set, "reference_noise", None)
        info = {
            "Protocol": f"{protocol.name} (sha256 {protocol.sha256[:12]}…)",
            "Stimulus set": str(stimulus_set.root),
            "Clips": f"{len(stimulus_set.clips)}",
            "Response store": str(store.path),
            "Sessions": _session_summary(store, protocol),
            "Calibration noise": (
                f"{noise.file}, {noise.level_dbfs:.1f} dBFS" if noise is not None else "none"
            ),
            "Audio output": (
                audio_device.summary()
                if audio_device is not None
                else ("none" if silent else "Qt's default output (not checked)")
            ),
        }
        if audio_device is not None and audio_device.backend:
            info["Audio backend"] = audio_device.backend
        warning = (
            "No audio output device: this session is SILENT (--allow-silent). Participants "
            "will see the clips without hearing them."
            if silent
            else ""
        )
        self.experimenter = ExperimenterPage(info, self, warning=warning)
        self.participant_page = ParticipantPage(
            protocol.participant_fields,
            participant=participant or new_participant_id(),
            resume=resume,
            parent=self,
        )
        self.message = MessagePage(self)
        self.view = VideoView(self)
        self.response_page = ResponsePage(protocol.response, self)
        for page in (
            self.experimenter,
            self.participant_page,
            self.message,
            self.view,
            self.response_page,
        ):
            self.stack.addWidget(page)

        self.player = ClipPlayer(self.view, self)
        self._qt_device = None
        if audio_device is not None:
            from perceptual.audio_devices import qt_device

            self._qt_device = qt_device(audio_device)
            self.player.set_audio_device(self._qt_device)
        self.player.finished.connect(self._on_clip_finished)
        self.player.failed.connect(self._on_clip_failed)
        self.response_page.grid.answered.connect(self._on_answer)
        self.participant_page.submitted.connect(self._on_participant)
        self.experimenter.play.toggled.connect(self._toggle_noise)
        self.experimenter.proceed.clicked.connect(self._show_participant)
        self.experimenter.play.setEnabled(noise is not None and not silent)

        self._noise_player: QMediaPlayer | None = None
        self._noise_started: float | None = None
        self._noise_seconds = 0.0
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.timeout.connect(self._on_timer)
        self._timer_action = None
        self._trial: Trial | None = None
        self._trial_onset_utc = ""
        self._response_shown = 0.0
        self._paused_ms = 0.0
        self._confirm_from: str | None = None
        self._confirm_started = 0.0
        self._practice_done_shown = False
        self._break_shown_for: int | None = None
        self._first_of_sitting = True
        self._last_message: tuple | None = None

        if experimenter_screen:
            self._go("experimenter", self.experimenter)
        else:
            self._show_participant()

    # -- navigation helpers -------------------------------------------------------------------

    def _go(self, phase: str, page: QWidget) -> None:
        self.phase = phase
        self.stack.setCurrentWidget(page)

    def _after(self, ms: int, action) -> None:
        self._timer_action = action
        self._timer.start(max(0, int(ms)))

    def _on_timer(self) -> None:
        action, self._timer_action = self._timer_action, None
        if action is not None:
            action()

    def _message(self, phase: str, title: str, body: str, buttons, default: int = 0) -> None:
        if phase != "confirm":
            self._last_message = (phase, title, body, buttons, default)
        self.message.show_message(title, body, buttons, default=default)
        self._go(phase, self.message)
        if self.message.default_button is not None:
            self.message.default_button.setFocus()

    # -- experimenter and participant ---------------------------------------------------------

    def _toggle_noise(self, on: bool) -> None:
        noise = self.stimulus_set.reference_noise
        if on:
            if self._noise_player is None:
                self._noise_player = QMediaPlayer(self)
                self._noise_audio = QAudioOutput(self)
                if self._qt_device is not None:
                    self._noise_audio.setDevice(self._qt_device)
                self._noise_audio.setVolume(1.0)
                self._noise_player.setAudioOutput(self._noise_audio)
                self._noise_player.setLoops(QMediaPlayer.Loops.Infinite)
                self._noise_player.setSource(QUrl.fromLocalFile(str(Path(noise.path).resolve())))
            self._noise_player.play()
            self._noise_started = time.perf_counter()
            self.experimenter.play.setText("Stop calibration noise")
            self.experimenter.status.setText(f"playing {noise.file} in a loop")
        else:
            self._stop_noise()

    def _stop_noise(self) -> None:
        if self._noise_player is not None:
            self._noise_player.stop()
        if self._noise_started is not None:
            self._noise_seconds += time.perf_counter() - self._noise_started
            self._noise_started = None
        self.experimenter.play.blockSignals(True)
        self.experimenter.play.setChecked(False)
        self.experimenter.play.blockSignals(False)
        self.experimenter.play.setText("Play calibration noise")
        if self._noise_seconds:
            self.experimenter.status.setText(f"played for {self._noise_seconds:.0f} s")

    def _show_participant(self) -> None:
        self._stop_noise()
        page = self.participant_page
        code = page.participant.text().strip()
        existing = self.store.find_session(code) if code else None
        if page.resume.isChecked() and existing is not None and existing.status != "completed":
            answered = set(self.store.answered_trials(existing.session))
            trials = self.store.planned_trials(existing.session)
            main = [t for t in trials if t.role == "main"]
            done = sum(t.index in answered for t in main)
            page.set_resume(
                code,
                f"Continue {code} — trial {min(done + 1, len(main))} of {len(main)}",
                existing.participant_info,
            )
        self._go("participant", page)
        (page.start if page.participant.isReadOnly() else page.participant).setFocus()

    def _on_participant(self, participant: str, values: dict, resume: bool) -> None:
        try:
            validate_participant_id(participant)
            self.session = open_session(
                self.store,
                protocol=self.protocol,
                stimulus_set=self.stimulus_set,
                participant=participant,
                participant_info=values,
                resume=resume,
            )
        except AvheadError as exc:
            self.participant_page.show_error(str(exc))
            return
        if self._noise_seconds:
            self.session.log_event(
                "level_check", f"calibration noise played {self._noise_seconds:.1f} s"
            )
        self._store_presentation()
        first = self.session.current
        if first is not None:
            self.player.warm_up(self._clip_path(first))
        self._show_instructions(resumed=resume)

    def presentation_record(self) -> dict[str, dict]:
        """What :meth:`_store_presentation` stores: the audio output and the level entry."""
        if self.audio_device is not None:
            audio = {**self.audio_device.to_dict(), "silent": False}
        elif self.silent:
            audio = {"silent": True, "reason": "no audio output device; --allow-silent"}
        else:
            audio = {"silent": False, "name": "Qt default output (not checked)"}
        noise = getattr(self.stimulus_set, "reference_noise", None)
        entry = self.experimenter.level_entry() if not self.silent else None
        if entry is None:
            level = {"calibrated": False}
        else:
            level = {
                "calibrated": True,
                "db_spl": entry[0],
                "weighting": entry[1],
                "noise_file": noise.file if noise is not None else None,
                "noise_level_dbfs": noise.level_dbfs if noise is not None else None,
                "noise_played_s": round(self._noise_seconds, 1),
            }
        return {"audio": audio, "level": level}

    def _store_presentation(self) -> None:
        session = self.session
        assert session is not None
        stored = self.store.presentation(session.session_id)
        record = self.presentation_record()
        if stored.get("level", {}).get("calibrated") and not record["level"]["calibrated"]:
            record.pop("level")  # a resumed sitting without a new entry keeps the first one
        for key, value in record.items():
            self.store.set_presentation(session.session_id, key, value)

    def _show_instructions(self, *, resumed: bool) -> None:
        session = self.session
        assert session is not None
        text = (self.protocol.instructions or "").strip()
        grid = self.response_page.grid
        if grid.is_grid:
            keys = "Keys: the consonant's key, then the vowel's key (shown on the answer screen)."
        else:
            keys = "Keys: each answer's key (shown on the answer screen)."
        practice = session.current is not None and session.current.role == "practice"
        if resumed:
            done, total = session.progress()
            title = "Welcome back"
            text = f"{text}\n\nYou have answered {done} of {total} trials; we continue from there."
        else:
            title = "Instructions"
        label = "Start the practice" if practice else "Start"
        self._message(
            "instructions", title, f"{text}\n\n{keys}\nPress Esc to pause or quit.",
            [(label, self._next_trial)],
        )  # fmt: skip

    # -- the trial loop -----------------------------------------------------------------------

    def _clip_path(self, trial: Trial) -> Path:
        return Path(self.stimulus_set.root) / trial.stimulus_file

    def _next_trial(self) -> None:
        session = self.session
        assert session is not None
        trial = session.current
        if trial is None:
            self._finish()
            return
        previous_role = self._trial.role if self._trial is not None else None
        if trial.role == "main" and previous_role == "practice" and not self._practice_done_shown:
            self._practice_done_shown = True
            self._message(
                "practice_done",
                "Practice finished",
                "The experiment starts now. From here on there is no feedback.",
                [("Start the experiment", self._next_trial)],
            )
            return
        if (
            trial.break_before
            and not self._first_of_sitting
            and self._break_shown_for != trial.index
        ):
            self._break_shown_for = trial.index
            done, total = session.progress()
            session.log_event("break", f"before main trial {trial.main_index}")
            self._message(
                "break",
                "Break",
                f"You have completed {done} of {total} trials.\nTake a rest; continue when you "
                "are ready.",
                [("Continue", self._next_trial)],
            )
            return
        self._present(trial)

    def _present(self, trial: Trial) -> None:
        self._trial = trial
        self._first_of_sitting = False
        self.player.preload(self._clip_path(trial))
        self.view.show_fixation()
        self._go("fixation", self.view)
        self._after(self.timing.fixation_ms, self._start_clip)

    def _start_clip(self) -> None:
        assert self._trial is not None
        self._trial_onset_utc = utc_now()
        self.phase = "clip"
        self.player.play(self._clip_path(self._trial))

    def _on_clip_finished(self, report: PlaybackReport) -> None:
        if self.phase != "clip":
            return
        self.last_report = report
        self.reports.append(report)
        _log.debug(
            "trial %s: onset %.1f ms, av offset %s ms, load wait %.1f ms",
            self._trial.index if self._trial else None,
            report.onset_ms if report.onset_ms is not None else float("nan"),
            report.av_offset_ms,
            report.load_wait_ms,
        )
        self._show_response()

    def _on_clip_failed(self, message: str) -> None:
        self._fail(f"A clip could not be played: {message}")

    def _show_response(self) -> None:
        session, trial = self.session, self._trial
        assert session is not None and trial is not None
        page = self.response_page
        if trial.role == "practice":
            done, total = session.progress("practice")
            page.set_progress(f"Practice {done + 1} of {total}", done, total)
        else:
            done, total = session.progress()
            page.set_progress(f"Trial {done + 1} of {total}", done, total)
        page.feedback.setText("")
        page.grid.reset()
        page.grid.setEnabled(True)
        self._paused_ms = 0.0
        self._go("response", page)
        page.setFocus()  # no answer button has the focus: Space cannot answer by accident
        self._response_shown = time.perf_counter()
        upcoming = self._upcoming()
        if upcoming is not None:
            self.player.preload(self._clip_path(upcoming))

    def _upcoming(self) -> Trial | None:
        # The next trial if it is known before this answer (an adaptive session's next trial
        # of the same track is not: its clip is then opened after the answer, during the blank
        # and the fixation).
        session = self.session
        assert session is not None and self._trial is not None
        return session.upcoming()

    def _on_answer(self, label: str, how: str) -> None:
        if self.phase != "response":
            return
        session, trial = self.session, self._trial
        assert session is not None and trial is not None
        rt = (time.perf_counter() - self._response_shown) * 1000.0 - self._paused_ms
        self.phase = "saving"  # no second answer; the store comes before any screen update
        report = self.last_report
        if self.meter is not None and report is not None:
            report = self.meter.measure(report)
            self.last_report = report
            if self.reports and self.reports[-1].path == report.path:
                self.reports[-1] = report
        try:
            session.record(
                label,
                rt_ms=max(0.0, rt),
                input=how,
                trial_onset_utc=self._trial_onset_utc,
                clip_onset_ms=report.onset_ms if report else None,
                av_offset_ms=report.av_offset_ms if report else None,
            )
        except (AvheadError, sqlite3.Error, OSError) as exc:
            self._fail(f"The answer could not be saved: {exc}")
            return
        self.response_page.grid.setEnabled(False)
        if trial.role == "practice" and self.protocol.practice_feedback:
            right = label == trial.label
            text = self.protocol.response.text(trial.label)
            chosen = self.protocol.response.text(label)
            self.response_page.grid.mark_correct(trial.label)
            self.response_page.feedback.setText(
                f"Correct! It was “{text}”."
                if right
                else f"Not quite: it was “{text}” (you chose “{chosen}”)."
            )
            self.response_page.feedback.setStyleSheet(
                "color: #1b7f2a" if right else "color: #b00020"
            )
            self.phase = "feedback"
            self._after(self.timing.feedback_ms, self._inter_trial)
        else:
            self._inter_trial()

    def _inter_trial(self) -> None:
        self.view.show_blank()
        self._go("iti", self.view)
        self._after(self.timing.iti_ms, self._next_trial)

    def _finish(self) -> None:
        self.player.stop()
        done, total = self.session.progress() if self.session else (0, 0)
        practice = self.session.progress("practice")[1] if self.session else 0
        extra = f", after {practice} practice trials" if practice else ""
        self._message(
            "end", "Thank you!",
            f"The session is complete: {done} of {total} trials answered{extra}. "
            "You may leave now.",
            [("Close", self.close)],
        )  # fmt: skip

    def _fail(self, message: str) -> None:
        _log.error("%s", message)
        self.player.stop()
        self._timer.stop()
        if self.session is not None:
            try:
                self.session.interrupt(message[:200])
            except (AvheadError, sqlite3.Error, OSError):
                _log.exception("could not mark the session interrupted")
        self._message("error", "The experiment stopped", message, [("Close", self.close)])

    # -- quitting -----------------------------------------------------------------------------

    def request_quit(self) -> None:
        """What Esc does: ask (in the window) whether to quit; answers so far are saved."""
        if self.phase in ("end", "error", "confirm", "interrupted"):
            return
        if self.session is None:
            self.close()
            return
        self._confirm_from = self.phase
        self._confirm_started = time.perf_counter()
        self._timer.stop()
        if self.phase in ("fixation", "clip"):
            self.player.stop()
        self._message(
            "confirm",
            "Pause",
            "Quit the experiment? Every answer so far is saved, and the session can be "
            "resumed later.",
            [("Continue", self._cancel_quit), ("Quit and save", self._quit)],
        )

    def _cancel_quit(self) -> None:
        origin, self._confirm_from = self._confirm_from, None
        if origin == "response":
            self._paused_ms += (time.perf_counter() - self._confirm_started) * 1000.0
            self._go("response", self.response_page)
            self.response_page.setFocus()
        elif origin in ("fixation", "clip", "iti", "feedback") and self._trial is not None:
            if origin in ("fixation", "clip") and self.session is not None:
                self.session.log_event("replay", f"trial {self._trial.index} restarted after Esc")
                self._present(self._trial)
            else:
                self._next_trial()
        elif self._last_message is not None and origin == self._last_message[0]:
            self._message(*self._last_message)
        else:
            self._next_trial()

    def _quit(self) -> None:
        self.player.stop()
        session = self.session
        assert session is not None
        session.interrupt("quit by Esc")
        done, total = session.progress()
        self.exit_code = 3
        self._message(
            "interrupted",
            "Session saved",
            f"Participant {session.participant}: {done} of {total} trials answered and saved.\n"
            f"To continue later:\n{self.resume_command()}",
            [("Close", self.close)],
        )

    def resume_command(self) -> str:
        """The exact command that resumes this session (the real participant code)."""
        code = self.session.participant if self.session is not None else "<code>"
        hint = (
            self.resume_hint or "avhead experiment run STIMULI --participant {participant} --resume"
        )
        return hint.replace("{participant}", code).replace("<code>", code)

    def keyPressEvent(self, event: QKeyEvent) -> None:
        key = event.key()
        if key == Qt.Key.Key_Escape:
            self.request_quit()
        elif key == Qt.Key.Key_F11:
            self.setWindowState(self.windowState() ^ Qt.WindowState.WindowFullScreen)
        elif self.phase == "response":
            grid = self.response_page.grid
            if not grid.handle_key(event.text(), backspace=key == Qt.Key.Key_Backspace):
                super().keyPressEvent(event)
        elif key in (Qt.Key.Key_Space, Qt.Key.Key_Return, Qt.Key.Key_Enter) and isinstance(
            QApplication.focusWidget(), QPushButton
        ):
            button = QApplication.focusWidget()
            if button.isVisible() and button.isEnabled() and self.isAncestorOf(button):
                button.click()  # the focused button, not the default one
        elif self.stack.currentWidget() is self.message and key in (
            Qt.Key.Key_Space,
            Qt.Key.Key_Return,
            Qt.Key.Key_Enter,
        ):
            if self.message.default_action is not None:
                self.message.default_action()
        else:
            super().keyPressEvent(event)

    def closeEvent(self, event) -> None:
        session = self.session
        if (
            session is not None
            and not session.finished
            and session.info.status == "running"
            and self.phase not in ("interrupted", "end", "error")
            and not getattr(self, "_force_close", False)
        ):
            event.ignore()  # ask first (the window's own confirmation screen)
            if self.phase != "confirm":
                self.request_quit()
            return
        self._timer.stop()
        # Every media player lets go of its file and stops its decoders now: a closed window
        # (one the caller keeps, or a test) must not go on loading, warming up or looping.
        self.player.shutdown()
        self._stop_noise()
        if self._noise_player is not None:
            self._noise_player.setSource(QUrl())
        session = self.session
        if session is not None and not session.finished and session.info.status == "running":
            try:
                session.interrupt("window closed")
            except (AvheadError, sqlite3.Error, OSError):
                _log.exception("could not mark the session interrupted")
        if session is not None and not session.finished:
            self.exit_code = 3
        event.accept()

    def force_close(self) -> None:
        """Close without asking (the session is marked interrupted)."""
        self._force_close = True
        self.close()


def _session_summary(store: ResponseStore, protocol: Any) -> str:
    sessions = [s for s in store.sessions() if s.protocol_sha256 == protocol.sha256]
    done = sum(s.status == "completed" for s in sessions)
    open_ = len(sessions) - done
    planned = getattr(protocol, "participants", 0)
    return f"{done} completed, {open_} not finished; {planned} planned"
