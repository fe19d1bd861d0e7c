"""An adaptive session in the real GUI (offscreen): keyboard and mouse, Quit and resume, and a
GUI process killed with SIGKILL and resumed; the stored SNRs follow the tracks throughout."""

from __future__ import annotations

import os

os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")  # before Qt starts

import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("PySide6.QtMultimedia")

from PySide6.QtCore import Qt

from perceptual.adaptive import Tracks
from perceptual.experiment import load_experiment
from perceptual.store import ResponseStore
from tests.perceptual.experiment_helpers import make_stimulus_set
from tests.perceptual.test_gui import Driver, _window

pytestmark = [pytest.mark.gui, pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")]

ROOT = Path(__file__).resolve().parents[2]
DRIVER = Path(__file__).with_name("gui_adaptive_driver.py")
ADAPTIVE = {
    "min_snr_db": -12.0,
    "max_snr_db": 0.0,
    "snr_step_db": 4.0,
    "start_snr_db": 0.0,
    "max_trials": 5,
    "step_db": 4.0,
    "initial_step_db": 4.0,
    "target": 0.75,
    "down": 1,
    "threshold_reversals": 2,
}


@pytest.fixture(scope="module")
def adaptive_set(tmp_path_factory):
    root = tmp_path_factory.mktemp("gui-adaptive")
    folder, protocol = make_stimulus_set(
        root / "set",
        rows=("b", "d"),
        columns=("a", "i"),
        conditions=("audio_only", "natural"),
        practice=1,
        break_every=4,
        clip_seconds=0.16,
        clip_size=(48, 48),
        adaptive=ADAPTIVE,
    )
    return load_experiment(folder, protocol)


def _follows_tracks(store, exp, participant):
    """Every stored main trial's SNR is the one its track (fed the earlier answers) asked for."""
    frame = store.to_dataframe()
    frame = frame[frame["participant"] == participant]
    tracks = Tracks(exp.protocol.adaptive, exp.protocol.conditions, n_labels=4)
    by_id = {c.id: c for c in exp.stimulus_set.clips}
    for row in frame[frame["role"] == "main"].itertuples():
        assert row.snr_db == tracks[row.condition].next_snr(), row
        assert by_id[row.stimulus_id].snr_db == row.snr_db
        tracks[row.condition].update(row.snr_db, bool(row.correct))
    return frame, tracks


def test_adaptive_session_by_keyboard_and_mouse_quit_and_resume(qtbot, adaptive_set, tmp_path):
    exp = adaptive_set
    store = ResponseStore(tmp_path / "r.sqlite")
    win = _window(qtbot, exp, store, participant="P01", experimenter_screen=False)
    d = Driver(qtbot, win, exp.protocol)
    qtbot.keyClicks(win.participant_page.inputs["age"], "28")
    qtbot.mouseClick(win.participant_page.start, Qt.MouseButton.LeftButton)
    d.click("Start the practice")
    trial, _ = d.answer(by_key=True)
    assert trial.role == "practice"
    d.wait("practice_done")
    d.click("Start the experiment")
    seen = []
    for i in range(4):
        trial, _ = d.answer(by_key=i % 2 == 0)
        assert trial.role == "main" and trial.snr_db in exp.protocol.snrs_db
        assert win._clip_path(trial).name == Path(trial.stimulus_file).name
        seen.append(trial.index)
    d.wait("break")
    qtbot.keyClick(win, Qt.Key.Key_Space)
    d.wait("response")
    qtbot.keyClick(win, Qt.Key.Key_Escape)
    d.click("Quit and save")
    assert store.find_session("P01").status == "interrupted"
    upcoming = win.session.current
    win.close()

    win2 = _window(qtbot, exp, store, participant="P01", resume=True, experimenter_screen=False)
    d.win = win2
    qtbot.mouseClick(win2.participant_page.start, Qt.MouseButton.LeftButton)
    assert win2.message.title.text() == "Welcome back"
    assert (win2.session.current.index, win2.session.current.snr_db) == (
        upcoming.index,
        upcoming.snr_db,
    )
    d.click("Start")
    n = 5
    while True:
        qtbot.waitUntil(lambda: win2.phase in ("response", "break", "end"), timeout=20000)
        if win2.phase == "end":
            break
        if win2.phase == "break":
            d.click("Continue")
            continue
        d.answer(by_key=n % 2 == 0)
        n += 1
    assert win2.session.finished
    frame, tracks = _follows_tracks(store, exp, "P01")
    assert len(frame) == 1 + 2 * ADAPTIVE["max_trials"] and tracks.finished
    assert set(frame["input"]) == {"key", "mouse"}
    assert frame["clip_onset_ms"].notna().all()
    assert store.find_session("P01").status == "completed"
    win2.close()
    store.close()


def _child(exp, store_path, seed, *, resume):
    env = dict(os.environ, PYTHONPATH=str(ROOT), QT_QPA_PLATFORM="offscreen")
    args = [
        sys.executable,
        str(DRIVER),
        str(exp.stimulus_set.root),
        str(store_path),
        "P02",
        str(seed),
    ] + (["--resume"] if resume else [])
    return subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT
    )


def test_a_killed_adaptive_gui_session_resumes_with_its_tracks(adaptive_set, tmp_path):
    exp = adaptive_set
    store_path = tmp_path / "r.sqlite"
    proc = _child(exp, store_path, 1, resume=False)
    assert proc.stdout.readline().strip() == "START", proc.stderr.read()
    reported = []
    for _ in range(5):  # practice + 4 main answers, then kill mid-session
        line = proc.stdout.readline().split()
        assert len(line) == 3, (line, proc.stderr.read() if not line else "")
        reported.append((int(line[0]), line[2]))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    for line in proc.stdout.read().split("\n"):
        if line.strip():
            reported.append((int(line.split()[0]), line.split()[2]))
    proc.stdout.close()
    proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    with ResponseStore(store_path, create=False) as store:
        assert store.integrity_check() == "ok"
        assert store.find_session("P02").status == "running"  # killed: never marked
        stored = store.to_dataframe()
        assert [tuple(x) for x in stored[["trial", "response"]].itertuples(index=False)][
            : len(reported)
        ] == reported
    proc = _child(exp, store_path, 2, resume=True)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert out.strip().endswith("DONE")
    with ResponseStore(store_path, create=False) as store:
        frame, tracks = _follows_tracks(store, exp, "P02")
        assert list(frame["trial"]) == list(range(1 + 2 * ADAPTIVE["max_trials"]))
        assert tracks.finished and store.find_session("P02").status == "completed"
