"""Child process of the real-window test: a whole session in an X11 window with real sound.

Usage: python real_window_driver.py STIMULI STORE OUT.json [--size WxH] [--screenshots DIR]
[--prefix experiment]. Needs DISPLAY (an Xvfb server), QT_QPA_PLATFORM=xcb and a PulseAudio
server whose default sink has a monitor (the test starts both). It drives the real
:class:`ExperimentWindow` with key and mouse events like a participant would: the experimenter
screen (calibration noise, level entry), the participant form (Return submits), practice with
feedback, a break, closing the window (confirmed with the keyboard), and a resume in a new window
to the end. Each clip's sound is found in a recording of the sink's monitor
(:class:`perceptual.presentation.MonitorSyncMeter`). Writes what it saw to OUT.json; with
``--screenshots`` it saves every screen as ``<prefix>-<screen>-<W>x<H>.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

from perceptual.audio_devices import choose_output
from perceptual.experiment import load_experiment
from perceptual.gui.app import ensure_application
from perceptual.gui.window import ExperimentWindow, Timing
from perceptual.observer import LabelSpace, make_panel
from perceptual.presentation import MonitorSyncMeter
from perceptual.pulse import MonitorRecorder
from perceptual.store import ResponseStore

TIMING = Timing(fixation_ms=300, feedback_ms=500, iti_ms=200)


def wait_until(predicate, timeout_s=15.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        QApplication.processEvents()
        if predicate():
            return
        time.sleep(0.002)
    raise TimeoutError(f"timed out waiting for {predicate}")


def settle(seconds=0.15):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        QApplication.processEvents()
        time.sleep(0.005)


class Run:
    def __init__(self, args):
        self.args = args
        self.size = tuple(int(v) for v in args.size.split("x"))
        self.shots = Path(args.screenshots) if args.screenshots else None
        self.saved: list[str] = []
        self.seen: dict[str, str] = {}
        self.observer = make_panel(1, seed=11)[0]

    def grab(self, win, name):
        if self.shots is None:
            return
        settle(0.2)
        path = self.shots / f"{self.args.prefix}-{name}-{self.size[0]}x{self.size[1]}.png"
        win.grab().save(str(path))
        from perceptual.gui.screenshots import _shrink

        if path.stat().st_size > 300_000:
            _shrink(path)
        self.saved.append(path.name)

    def window(self, exp, store, device, meter, **kw):
        win = ExperimentWindow(
            protocol=exp.protocol,
            stimulus_set=exp.stimulus_set,
            store=store,
            timing=TIMING,
            audio_device=device,
            meter=meter,
            resume_hint=f"avhead experiment run {self.args.stimuli} -o {self.args.store} "
            "--participant {participant} --resume",
            **kw,
        )
        win.resize(*self.size)
        win.show()
        win.raise_()
        win.activateWindow()  # no window manager on Xvfb: take the focus explicitly
        wait_until(lambda: win.isVisible() and win.isActiveWindow())
        settle(0.3)
        return win

    def answer(self, win, space, *, by_key, shot=None):
        wait_until(lambda: win.phase == "response")
        trial = win.session.current
        label, _ = self.observer.respond(trial, space)
        if shot:
            self.grab(win, shot)
        grid = win.response_page.grid
        if by_key:
            row, col = space.parts[label]
            QTest.keyClicks(win, grid.row_keys[row])
            QTest.keyClicks(win, grid.column_keys[col])
        else:
            QTest.mouseClick(grid.buttons[label], Qt.MouseButton.LeftButton)
        return trial

    def press_focused(self, win, text):
        """Tab to the button ``text`` of the message page and press Return on it."""
        target = win.message.button(text)
        for _ in range(10):
            if QApplication.focusWidget() is target:
                break
            QTest.keyClick(QApplication.focusWidget() or win, Qt.Key.Key_Tab)
            QApplication.processEvents()
        assert QApplication.focusWidget() is target, QApplication.focusWidget()
        QTest.keyClick(target, Qt.Key.Key_Return)

    def main(self):
        args = self.args
        app = ensure_application()
        exp = load_experiment(args.stimuli)
        device = choose_output(None)
        recorder = MonitorRecorder("@DEFAULT_MONITOR@").start()
        meter = MonitorSyncMeter(recorder)
        store = ResponseStore(args.store)
        space = LabelSpace.from_response_set(exp.protocol.response)
        out = {"platform": app.platformName(), "device": device.to_dict()}
        try:
            if self.shots is not None:  # the silent variant of the experimenter screen
                silent = ExperimentWindow(
                    protocol=exp.protocol, stimulus_set=exp.stimulus_set, store=store,
                    silent=True,
                )  # fmt: skip
                silent.resize(*self.size)
                silent.show()
                wait_until(silent.isVisible)
                self.grab(silent, "setup-silent")
                silent.close()
            win = self.window(exp, store, device, meter, participant="P07")
            out["screen"] = [win.screen().size().width(), win.screen().size().height()]
            out["window"] = [win.width(), win.height()]
            page = win.experimenter
            QTest.mouseClick(page.play, Qt.MouseButton.LeftButton)
            settle(0.4)
            QTest.keyClicks(page.level, "65.5")
            page.weighting.setCurrentText("A")
            self.grab(win, "setup")
            QTest.mouseClick(page.play, Qt.MouseButton.LeftButton)
            QTest.mouseClick(page.proceed, Qt.MouseButton.LeftButton)
            assert win.phase == "participant"
            form = win.participant_page
            form.participant.setText("John Smith")
            QTest.keyClick(form.participant, Qt.Key.Key_Return)  # Return submits
            self.seen["name_error"] = form.error.text()
            self.grab(win, "participant-error")
            form.participant.setText("P07")
            self.seen["error_after_fix"] = form.error.text()
            QTest.keyClicks(form.inputs["age"], "31")
            self.grab(win, "participant")
            QTest.keyClick(form.inputs["age"], Qt.Key.Key_Return)
            wait_until(lambda: win.phase != "participant" or form.error.text())
            assert win.phase == "instructions", (win.phase, form.error.text())
            self.grab(win, "instructions")
            QTest.keyClick(win.message.default_button, Qt.Key.Key_Space)
            wait_until(lambda: win.phase == "clip" and win.player.frame_shown)
            settle(0.1)
            self.grab(win, "trial")
            self.answer(win, space, by_key=False, shot="practice")
            wait_until(lambda: win.phase == "feedback")
            self.seen["feedback"] = win.response_page.feedback.text()
            self.grab(win, "feedback")
            self.answer(win, space, by_key=True)
            wait_until(lambda: win.phase == "practice_done")
            self.grab(win, "practice-done")
            QTest.keyClick(win.message.default_button, Qt.Key.Key_Return)
            self.answer(win, space, by_key=False, shot="response")
            while win.phase != "break":
                wait_until(lambda: win.phase in ("response", "break"))
                if win.phase == "response":
                    self.answer(win, space, by_key=True)
                    settle(0.05)
            self.seen["break"] = win.message.body.text()
            self.grab(win, "break")
            QTest.keyClick(win.message.default_button, Qt.Key.Key_Space)
            self.answer(win, space, by_key=False)
            wait_until(lambda: win.phase == "response")
            win.close()  # the window's close button: asks first
            settle()
            self.seen["after_close"] = win.phase
            self.seen["visible_after_close"] = win.isVisible()
            self.grab(win, "confirm")
            self.press_focused(win, "Quit and save")  # Tab + Return on the focused button
            wait_until(lambda: win.phase == "interrupted")
            self.seen["interrupted"] = win.message.body.text()
            self.seen["exit_code"] = win.exit_code
            self.grab(win, "interrupted")
            win.close()
            settle()

            win = self.window(exp, store, device, meter, participant="P07", resume=True)
            wait_until(lambda: win.phase == "experimenter")
            QTest.mouseClick(win.experimenter.proceed, Qt.MouseButton.LeftButton)
            self.seen["resume_title"] = win.participant_page.title.text()
            self.grab(win, "resume")
            QTest.keyClick(win.participant_page.start, Qt.Key.Key_Return)
            wait_until(lambda: win.phase == "instructions")
            self.seen["welcome"] = win.message.title.text()
            self.grab(win, "welcome-back")
            QTest.keyClick(win.message.default_button, Qt.Key.Key_Return)
            while win.phase != "end":
                wait_until(lambda: win.phase in ("response", "break", "end"))
                if win.phase == "response":
                    self.answer(win, space, by_key=False)
                    settle(0.05)
                elif win.phase == "break":
                    QTest.keyClick(win.message.default_button, Qt.Key.Key_Space)
            self.seen["end"] = win.message.body.text()
            self.grab(win, "end")
            out["progress_text"] = win.response_page.progress_label.text()
            win.close()
            settle()
        finally:
            recorder.stop()
            store.close()
        out["seen"] = self.seen
        out["meter"] = meter.log
        out["screenshots"] = self.saved
        Path(args.out).write_text(json.dumps(out, indent=1, default=float), encoding="utf-8")


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("stimuli")
    parser.add_argument("store")
    parser.add_argument("out")
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--screenshots")
    parser.add_argument("--prefix", default="experiment")
    Run(parser.parse_args(argv)).main()
    return 0


if __name__ == "__main__":
    sys.exit(main())
