"""Screens without traps (offscreen): each trap a new user found, as a test."""

from __future__ import annotations

import os

os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")

import pytest

pytest.importorskip("PySide6.QtMultimedia")

from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (
    QApplication,
    QCheckBox,
    QComboBox,
    QLabel,
    QLineEdit,
    QPushButton,
    QWidget,
)

from perceptual.experiment import load_experiment
from perceptual.gui.window import ExperimentWindow, Timing
from perceptual.store import ResponseStore
from tests.perceptual.experiment_helpers import make_stimulus_set

pytestmark = pytest.mark.gui

FAST = Timing(fixation_ms=40, feedback_ms=60, iti_ms=20)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder, protocol = make_stimulus_set(
        tmp_path_factory.mktemp("screens") / "set", rows=("b", "d"), columns=("a", "i"),
        conditions=("natural",), snrs=(-10.0,), practice=2, break_every=10, clip_seconds=0.2,
    )  # fmt: skip
    return load_experiment(folder, protocol)


@pytest.fixture
def store(tmp_path):
    with ResponseStore(tmp_path / "r.sqlite") as s:
        yield s


def _window(qtbot, exp, store, size=(1280, 720), **kw):
    kw.setdefault(
        "resume_hint", "avhead experiment run SET -o r.sqlite --participant {participant} --resume"
    )
    win = ExperimentWindow(
        protocol=exp.protocol, stimulus_set=exp.stimulus_set, store=store, timing=FAST, **kw
    )
    qtbot.addWidget(win)
    win.resize(*size)
    win.show()
    return win


def _start(qtbot, win, age="30"):
    if win.phase == "experimenter":
        qtbot.mouseClick(win.experimenter.proceed, Qt.MouseButton.LeftButton)
    page = win.participant_page
    if not page.inputs["age"].isReadOnly():
        qtbot.keyClicks(page.inputs["age"], age)
    qtbot.mouseClick(page.start, Qt.MouseButton.LeftButton)
    try:  # a loaded machine may take a moment to open the session
        qtbot.waitUntil(lambda: win.phase == "instructions", timeout=20000)
    except Exception:
        raise AssertionError(f"the form did not start the session: {page.error.text()!r}") from None


def _answer(qtbot, win, label=None):
    qtbot.waitUntil(lambda: win.phase == "response", timeout=20000)
    trial = win.session.current
    label = label or trial.label
    qtbot.mouseClick(win.response_page.grid.buttons[label], Qt.MouseButton.LeftButton)
    return trial


def _wait(qtbot, win, phase):
    try:
        qtbot.waitUntil(lambda: win.phase == phase, timeout=10000)
    except Exception:
        raise AssertionError(f"waiting for {phase}, the window is at {win.phase}") from None


def test_closing_asks_first_then_gives_the_exact_resume_command(qtbot, tiny, store):
    win = _window(qtbot, tiny, store, participant="P09", experimenter_screen=False)
    _start(qtbot, win)
    win.close()
    assert win.isVisible() and win.phase == "confirm"  # not closed: asked first
    assert store.find_session("P09").status == "running"
    qtbot.mouseClick(win.message.button("Continue"), Qt.MouseButton.LeftButton)
    assert win.phase == "instructions"
    win.close()
    qtbot.mouseClick(win.message.button("Quit and save"), Qt.MouseButton.LeftButton)
    assert win.phase == "interrupted" and win.exit_code == 3
    assert (
        "avhead experiment run SET -o r.sqlite --participant P09 --resume"
        in win.message.body.text()
    )
    assert store.find_session("P09").status == "interrupted"
    win.close()
    assert not win.isVisible()


def test_run_exits_non_zero_and_prints_the_resume_command(qtbot, tiny, store, capsys):
    from perceptual.gui.app import run

    steps, failures = [], []

    def drive():
        try:
            win = next(
                w
                for w in QApplication.topLevelWidgets()
                if isinstance(w, ExperimentWindow) and w.isVisible()
            )
            qtbot.waitUntil(lambda: win.phase in ("experimenter", "participant"), timeout=20000)
            _start(qtbot, win)
            win.close()
            steps.append(win.phase)
            win.message.button("Quit and save").click()
            steps.append(win.phase)
            win.message.button("Close").click()
        except BaseException as exc:  # a failure must end the app, not leave run() waiting
            failures.append(exc)
            QApplication.instance().exit(99)

    QTimer.singleShot(200, drive)
    hint = "avhead experiment run SET --participant {participant} --resume"
    code = run(
        protocol=tiny.protocol, stimulus_set=tiny.stimulus_set, store=store, participant="P10",
        experimenter_screen=False, timing=FAST, resume_hint=hint,
    )  # fmt: skip
    if failures:
        raise failures[0]
    assert steps == ["confirm", "interrupted"]
    assert code == 3
    err = capsys.readouterr().err
    assert "avhead experiment run SET --participant P10 --resume" in err


def test_the_resume_screen_names_the_participant_and_the_trial(qtbot, tiny, store):
    win = _window(qtbot, tiny, store, participant="P11", experimenter_screen=False)
    _start(qtbot, win, age="44")
    win.message.default_action()
    for _ in range(2):
        _answer(qtbot, win)
    _wait(qtbot, win, "practice_done")
    win.message.default_action()
    _answer(qtbot, win)  # main trial 1 of 4
    _wait(qtbot, win, "response")
    win.close()
    win.message.button("Quit and save").click()
    win.force_close()
    win2 = _window(qtbot, tiny, store, participant="P11", resume=True)
    qtbot.mouseClick(win2.experimenter.proceed, Qt.MouseButton.LeftButton)
    page = win2.participant_page
    assert page.title.text() == "Continue P11 — trial 2 of 4"
    assert page.inputs["age"].text() == "44" and page.inputs["age"].isReadOnly()
    assert page.start.text() == "Continue P11"
    qtbot.mouseClick(page.start, Qt.MouseButton.LeftButton)
    assert win2.phase == "instructions" and win2.session.current.main_index == 1
    win2.force_close()


def test_a_name_is_refused_not_altered_return_submits_stale_errors_go(qtbot, tiny, store):
    win = _window(qtbot, tiny, store, experimenter_screen=False)
    page = win.participant_page
    page.participant.clear()
    page.participant.setFocus()
    qtbot.keyClicks(page.participant, "John Smith")
    assert page.participant.text() == "John Smith"  # typed as it is, not "JohnSmith"
    qtbot.keyClicks(page.inputs["age"], "30")
    qtbot.keyClick(page.inputs["age"], Qt.Key.Key_Return)  # Return submits
    assert win.phase == "participant" and win.session is None
    assert "“John Smith” is not a pseudonymous code" in page.error.text()
    assert store.sessions() == []
    page.participant.clear()
    assert page.error.text() == ""  # the stale error goes as soon as the field changes
    qtbot.keyClicks(page.participant, "P12")
    qtbot.keyClick(page.participant, Qt.Key.Key_Return)
    assert win.phase == "instructions"  # and only that: Return did not also start the practice
    assert store.participants() == ["P12"]
    win.force_close()


def _buttons(widget: QWidget) -> list[QPushButton]:
    return [b for b in widget.findChildren(QPushButton) if b.isVisible()]


def test_every_button_takes_the_keyboard_and_the_focused_one_is_pressed(qtbot, tiny, store):
    win = _window(qtbot, tiny, store, participant="P13")
    assert "QPushButton:focus" in win.styleSheet()  # a visible focus ring
    for page in (win.experimenter, win.participant_page, win.response_page):
        for button in page.findChildren(QPushButton):
            assert button.focusPolicy() & Qt.FocusPolicy.TabFocus, button.text()
    _start(qtbot, win)
    win.message.default_action()
    _wait(qtbot, win, "response")
    for button in _buttons(win.response_page):
        assert button.focusPolicy() & Qt.FocusPolicy.TabFocus
    # ... but none has the focus when the grid appears: a stray Space answers nothing
    assert not isinstance(win.focusWidget(), QPushButton), win.focusWidget()
    qtbot.keyClick(win, Qt.Key.Key_Space)
    assert win.phase == "response"
    qtbot.keyClick(win, Qt.Key.Key_Escape)
    assert win.phase == "confirm"
    quit_button = win.message.button("Quit and save")
    assert win.message.default_button is win.message.button("Continue")
    assert all(b.focusPolicy() & Qt.FocusPolicy.TabFocus for b in win.message.buttons)
    quit_button.setFocus()
    qtbot.keyClick(win, Qt.Key.Key_Return)  # Return presses the focused button, not Continue
    assert win.phase == "interrupted"
    win.force_close()


def test_space_presses_the_focused_button(qtbot, tiny, store):
    win = _window(qtbot, tiny, store, participant="P14", experimenter_screen=False)
    _start(qtbot, win)
    win.message.default_action()
    _wait(qtbot, win, "response")
    qtbot.keyClick(win, Qt.Key.Key_Escape)
    win.message.button("Quit and save").setFocus()
    qtbot.keyClick(win.message.button("Quit and save"), Qt.Key.Key_Space)
    assert win.phase == "interrupted"
    win.force_close()


def test_end_screen_counts_like_the_progress_and_feedback_shows_the_answer(qtbot, tiny, store):
    win = _window(qtbot, tiny, store, participant="P15", experimenter_screen=False)
    _start(qtbot, win)
    win.message.default_action()
    trial = win.session.current
    _wait(qtbot, win, "response")
    wrong = next(lab for lab in win.response_page.grid.buttons if lab != trial.label)
    _answer(qtbot, win, wrong)
    _wait(qtbot, win, "feedback")
    shown = tiny.protocol.response.text(trial.label)
    chosen = tiny.protocol.response.text(wrong)
    assert (
        win.response_page.feedback.text() == f"Not quite: it was “{shown}” (you chose “{chosen}”)."
    )
    assert "#1b7f2a" in win.response_page.grid.buttons[trial.label].styleSheet()  # outlined
    _answer(qtbot, win)
    _wait(qtbot, win, "feedback")
    assert win.response_page.feedback.text().startswith("Correct! It was “")
    _wait(qtbot, win, "practice_done")
    win.message.default_action()
    last = ""
    while win.phase != "end":
        qtbot.waitUntil(lambda: win.phase in ("response", "end"), timeout=20000)
        if win.phase == "response":
            last = win.response_page.progress_label.text()
            _answer(qtbot, win)
            qtbot.waitUntil(lambda: win.phase != "response", timeout=20000)
    assert last == "Trial 4 of 4"
    assert "4 of 4 trials answered, after 2 practice trials" in win.message.body.text()
    win.close()


def _text_widgets(page: QWidget) -> list[QWidget]:
    kinds = (QLabel, QPushButton, QLineEdit, QCheckBox, QComboBox)
    return [
        w
        for w in page.findChildren(QWidget)
        if isinstance(w, kinds) and w.isVisible() and (not isinstance(w, QLabel) or w.text())
    ]


def _fonts(win) -> dict[str, list[int]]:
    page = win.stack.currentWidget()
    return {win.phase: [w.font().pixelSize() for w in _text_widgets(page)]}


def test_fonts_scale_with_the_screen_and_stay_readable(qtbot, tiny, store):
    sizes = {}
    for n, size in enumerate(((1280, 720), (1920, 1080))):
        win = _window(qtbot, tiny, store, size=size, participant=f"P2{n}")
        qtbot.wait(50)
        seen = _fonts(win)
        win.experimenter.proceed.click()
        qtbot.wait(50)
        seen |= _fonts(win)
        _start(qtbot, win)
        qtbot.wait(50)
        seen |= _fonts(win)
        win.message.default_action()
        _wait(qtbot, win, "response")
        qtbot.wait(50)
        seen |= _fonts(win)
        for phase, px in seen.items():
            assert px and min(px) >= 16, (size, phase, px)
        sizes[size] = seen
        win.force_close()
    for phase in sizes[(1280, 720)]:
        small, large = sizes[(1280, 720)][phase], sizes[(1920, 1080)][phase]
        assert min(large) >= 1.3 * min(small), (phase, small, large)
