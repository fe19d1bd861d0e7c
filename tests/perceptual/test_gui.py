"""perceptual.gui offscreen: a whole session by simulated clicks and keys, quit, resume, layout."""

from __future__ import annotations

import os

os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")  # before Qt starts

import pytest

pytest.importorskip("PySide6.QtMultimedia")

from PySide6.QtCore import Qt

from perceptual.experiment import load_experiment
from perceptual.gui.window import ExperimentWindow, Timing
from perceptual.observer import LabelSpace, make_panel
from perceptual.store import ResponseStore
from tests.perceptual.experiment_helpers import make_stimulus_set

pytestmark = pytest.mark.gui

FAST = Timing(fixation_ms=60, feedback_ms=80, iti_ms=20)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("gui")
    folder, protocol = make_stimulus_set(
        root / "set",
        rows=("b", "d"),
        columns=("a", "i"),
        conditions=("audio_only", "natural"),
        snrs=(-10.0,),
        practice=2,
        break_every=3,
        clip_seconds=0.2,
    )
    return load_experiment(folder, protocol)


def _window(qtbot, exp, store, **kw):
    win = ExperimentWindow(
        protocol=exp.protocol, stimulus_set=exp.stimulus_set, store=store, timing=FAST, **kw
    )
    qtbot.addWidget(win)
    win.resize(1280, 720)
    win.show()
    return win


class Driver:
    """Answers trials like a participant would, through the real widgets."""

    def __init__(self, qtbot, win, protocol):
        self.qtbot, self.win = qtbot, win
        self.observer = make_panel(1, seed=3)[0]
        self.space = LabelSpace.from_response_set(protocol.response)
        self.answered: list[tuple[int, str, str]] = []

    def wait(self, phase, timeout=20000):  # generous: CI shares two cores with Qt's media threads
        self.qtbot.waitUntil(lambda: self.win.phase == phase, timeout=timeout)

    def answer(self, *, by_key=False):
        self.wait("response")
        trial = self.win.session.current
        label, _ = self.observer.respond(trial, self.space)
        grid = self.win.response_page.grid
        if by_key:
            row, col = self.space.parts[label]
            self.qtbot.keyClicks(self.win, grid.row_keys[row])
            assert grid.pending_row == row
            self.qtbot.keyClicks(self.win, grid.column_keys[col])
        else:
            self.qtbot.mouseClick(grid.buttons[label], Qt.MouseButton.LeftButton)
        self.answered.append((trial.index, label, "key" if by_key else "mouse"))
        return trial, label

    def click(self, text):
        self.qtbot.mouseClick(self.win.message.button(text), Qt.MouseButton.LeftButton)


def test_whole_session_practice_break_quit_and_resume(qtbot, tiny, tmp_path):
    store = ResponseStore(tmp_path / "r.sqlite")
    win = _window(qtbot, tiny, store, participant="P01")
    d = Driver(qtbot, win, tiny.protocol)
    assert win.phase == "experimenter"
    qtbot.mouseClick(win.experimenter.play, Qt.MouseButton.LeftButton)
    assert win.experimenter.play.text() == "Stop calibration noise"
    qtbot.wait(150)
    qtbot.mouseClick(win.experimenter.proceed, Qt.MouseButton.LeftButton)
    assert win.phase == "participant"
    assert win.participant_page.participant.text() == "P01"

    page = win.participant_page
    qtbot.mouseClick(page.start, Qt.MouseButton.LeftButton)
    assert "Please fill in: Age (years)" in page.error.text()
    assert win.phase == "participant" and win.session is None
    qtbot.keyClicks(page.inputs["age"], "31")
    qtbot.mouseClick(page.start, Qt.MouseButton.LeftButton)
    assert win.phase == "instructions"
    d.click("Start the practice")

    # Practice, with feedback.
    trial, label = d.answer()
    assert trial.role == "practice"
    d.wait("feedback")
    feedback = win.response_page.feedback.text()
    text = tiny.protocol.response.text(trial.label)
    assert f"It was “{text}”" in feedback or f"it was “{text}”" in feedback
    assert feedback.startswith("Correct!") == (label == trial.label)
    assert win.response_page.grid._correct == trial.label  # the right button outlined
    d.answer(by_key=True)
    d.wait("practice_done")
    d.click("Start the experiment")

    # Main trials: a break is due before main trial 3.
    for _ in range(3):
        trial, _ = d.answer()
        assert trial.role == "main"
    d.wait("break")
    assert "3 of 8 trials" in win.message.body.text()
    qtbot.keyClick(win, Qt.Key.Key_Space)

    # Esc during the fixation: continue replays the trial.
    d.wait("fixation")
    replayed = win.session.current.index
    qtbot.keyClick(win, Qt.Key.Key_Escape)
    assert win.phase == "confirm"
    d.click("Continue")
    trial, _ = d.answer(by_key=True)
    assert trial.index == replayed

    # Esc at the response grid, then quit: everything so far is saved.
    d.wait("response")
    qtbot.keyClick(win, Qt.Key.Key_Escape)
    assert win.phase == "confirm"
    d.click("Quit and save")
    assert win.phase == "interrupted"
    assert store.find_session("P01").status == "interrupted"
    assert store.n_answered(win.session.session_id) == len(d.answered) == 6
    win.close()

    # Resume in a new window: continues at the first unanswered trial.
    win2 = _window(qtbot, tiny, store, participant="P01", resume=True, experimenter_screen=False)
    d.win = win2
    assert win2.phase == "participant" and win2.participant_page.resume.isChecked()
    qtbot.mouseClick(win2.participant_page.start, Qt.MouseButton.LeftButton)
    assert win2.phase == "instructions" and win2.message.title.text() == "Welcome back"
    assert win2.session.current.index == 6
    d.click("Start")
    d.answer()
    d.answer()
    d.wait("break")  # before main trial 6
    d.click("Continue")
    d.answer()
    d.answer()
    d.wait("end")
    assert win2.session.finished
    win2.close()

    frame = store.to_dataframe()
    rows = list(zip(frame["trial"], frame["response"], frame["input"], strict=True))
    assert rows == d.answered
    assert list(frame["trial"]) == list(range(10))
    assert frame["clip_onset_ms"].notna().all()
    assert frame["av_offset_ms"].notna().all()
    assert (frame["rt_ms"] > 0).all()
    session = store.find_session("P01")
    assert session.status == "completed" and session.participant_info == {"age": 31}
    kinds = [k for _, k, _ in store.events(session.session)]
    for kind in ("start", "level_check", "break", "replay", "interrupt", "resume", "complete"):
        assert kind in kinds, kind
    assert store.integrity_check() == "ok"
    store.close()


def test_participant_dialog_refuses_an_existing_id_unless_resuming(qtbot, tiny, tmp_path):
    store = ResponseStore(tmp_path / "r.sqlite")
    win = _window(qtbot, tiny, store, participant="P02", experimenter_screen=False)
    page = win.participant_page
    qtbot.keyClicks(page.inputs["age"], "40")
    qtbot.mouseClick(page.start, Qt.MouseButton.LeftButton)
    assert win.phase == "instructions"
    win.close()  # closing before any answer asks first; Quit keeps the session, interrupted
    assert win.phase == "confirm" and win.isVisible()
    qtbot.mouseClick(win.message.button("Quit and save"), Qt.MouseButton.LeftButton)
    assert store.find_session("P02").status == "interrupted"
    win.close()
    win2 = _window(qtbot, tiny, store, participant="P02", experimenter_screen=False)
    page = win2.participant_page
    qtbot.keyClicks(page.inputs["age"], "40")
    qtbot.mouseClick(page.start, Qt.MouseButton.LeftButton)
    assert win2.phase == "participant"
    assert "P02 already has a session" in page.error.text()
    page.participant.setText("Jane Doe")
    qtbot.mouseClick(page.start, Qt.MouseButton.LeftButton)
    assert "pseudonymous code" in page.error.text()
    assert store.participants() == ["P02"]
    store.close()


def test_screenshots_at_both_sizes_show_a_complete_readable_grid(qtbot, tiny, tmp_path):
    from PySide6.QtGui import QImage

    from perceptual.gui.screenshots import SCREENS, capture_screens

    paths = capture_screens(tiny.protocol, tiny.stimulus_set, tmp_path)  # raises on layout faults
    names = {p.name for p in paths}
    for size in ("1280x720", "1920x1080"):
        for screen in SCREENS:
            assert f"experiment-{screen}-{size}.png" in names
    trial = QImage(str(tmp_path / "experiment-trial-1280x720.png"))
    assert (trial.width(), trial.height()) == (1280, 720)
    # The clip's frame is painted in the middle of the trial screen (not the grey background).
    assert trial.pixelColor(640, 360).name() != trial.pixelColor(10, 10).name()


@pytest.mark.parametrize(("size", "readable"), [((1280, 720), True), ((480, 270), False)])
def test_layout_check_on_the_papers_27_syllable_grid(qtbot, tmp_path, size, readable):
    from perceptual.gui.screenshots import layout_problems
    from perceptual.gui.widgets import ResponsePage
    from perceptual.protocol import parse_protocol
    from tests.perceptual.experiment_helpers import protocol_text

    rows = ("b", "d", "f", "k", "m", "p", "s", "t", "sh")
    protocol = parse_protocol(protocol_text(rows=rows, columns=("a", "i", "u")))
    page = ResponsePage(protocol.response)
    qtbot.addWidget(page)
    page.resize(*size)
    page.show()
    qtbot.wait(50)
    assert len(page.grid.buttons) == 27
    assert page.grid.buttons["sha"].text() == "ʃa"
    problems = layout_problems(page, page.grid, size=size)
    if readable:
        assert problems == []
    else:
        assert any(p.startswith("the window needs") for p in problems)
