"""Child process of the adaptive GUI test: runs the real window offscreen and answers by mouse.

Usage: python gui_adaptive_driver.py STIMULI STORE PARTICIPANT SEED [--resume]. Whenever the
window shows the response grid, it clicks an answer (seeded: right with probability 0.6) on the
real button, and prints "INDEX SNR LABEL" once the click has returned (the answer is stored by
then). Message screens are passed with the Space key. The parent kills it with SIGKILL.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")

import numpy as np
from PySide6.QtCore import Qt, QTimer
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication

from perceptual.experiment import load_experiment
from perceptual.gui.window import ExperimentWindow, Timing
from perceptual.store import ResponseStore


def main() -> None:
    stimuli, store_path, participant, seed = sys.argv[1:5]
    resume = "--resume" in sys.argv
    rng = np.random.default_rng(int(seed))
    app = QApplication.instance() or QApplication([])
    exp = load_experiment(stimuli)
    store = ResponseStore(store_path)
    win = ExperimentWindow(
        protocol=exp.protocol,
        stimulus_set=exp.stimulus_set,
        store=store,
        participant=participant,
        resume=resume,
        experimenter_screen=False,
        timing=Timing(fixation_ms=20, feedback_ms=20, iti_ms=10),
    )
    win.resize(800, 600)
    win.show()
    print("START", flush=True)

    def tick() -> None:
        if win.phase == "participant":
            page = win.participant_page
            for widget in page.inputs.values():  # every field: the protocol may require them
                if hasattr(widget, "setCurrentIndex"):
                    widget.setCurrentIndex(widget.count() - 1)
                else:
                    widget.setText("30")
            QTest.mouseClick(page.start, Qt.MouseButton.LeftButton)
        elif win.phase in ("instructions", "practice_done", "break"):
            QTest.keyClick(win, Qt.Key.Key_Space)
        elif win.phase == "response":
            trial = win.session.current
            labels = list(win.session.response_labels)
            label = trial.label if rng.random() < 0.6 else labels[rng.integers(len(labels))]
            QTest.mouseClick(win.response_page.grid.buttons[label], Qt.MouseButton.LeftButton)
            print(f"{trial.index} {trial.snr_db} {label}", flush=True)
        elif win.phase == "end":
            print("DONE", flush=True)
            app.quit()

    timer = QTimer()
    timer.timeout.connect(tick)
    timer.start(15)
    app.exec()
    store.close()


if __name__ == "__main__":
    main()
