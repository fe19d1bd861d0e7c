"""``avhead experiment run|simulate|export``: outputs, and one-line errors (exit 2) on bad input."""

from __future__ import annotations

import os
import shutil
import stat

import numpy as np
import pandas as pd
import pytest

from avhead.cli import main
from perceptual.store import ResponseStore
from tests.perceptual.experiment_helpers import make_stimulus_set

os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    return make_stimulus_set(
        root / "set", rows=("b", "d"), columns=("a", "i"), conditions=("audio_only", "natural"),
        snrs=(-10.0, -20.0), practice=2, clip_seconds=0.2,
    )  # fmt: skip


@pytest.fixture
def stimuli(built, tmp_path):
    """A private copy of the stimulus set and its protocol (tests may damage them)."""
    folder, protocol = built
    shutil.copytree(folder, tmp_path / "set")
    shutil.copy(protocol, tmp_path / protocol.name)
    return tmp_path / "set", tmp_path / protocol.name


@pytest.fixture
def no_gui(monkeypatch):
    """Fail the test if a window would open."""
    import perceptual.gui

    def forbidden(**kwargs):
        raise AssertionError("the GUI was started despite bad input")

    monkeypatch.setattr(perceptual.gui, "run_experiment", forbidden)


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("avhead: error: ")
    return err[0]


def test_simulate_writes_a_complete_owner_only_store_and_csv(stimuli, tmp_path, capsys):
    folder, _ = stimuli
    out, csv = tmp_path / "responses.sqlite", tmp_path / "responses.csv"
    code = main(["-q", "experiment", "simulate", str(folder), "--participants", "3",
                 "-o", str(out), "--csv", str(csv), "--seed", "4"])  # fmt: skip
    assert code == 0
    assert "3 simulated participants (sim-01 .. sim-03)" in capsys.readouterr().out
    assert stat.S_IMODE(out.stat().st_mode) == 0o600
    assert not list(tmp_path.glob(".responses.sqlite*"))  # no temporary left behind
    with ResponseStore(out, create=False) as store:
        assert store.participants() == ["sim-01", "sim-02", "sim-03"]
        assert all(s.status == "completed" and s.kind == "simulated" for s in store.sessions())
        assert store.integrity_check() == "ok"
        shifts = [s.participant_info["threshold_shift_db"] for s in store.sessions()]
    assert len(set(shifts)) == 3
    frame = pd.read_csv(csv)
    assert len(frame) == 3 * (16 + 2)
    assert set(frame["condition"]) == {"audio_only", "natural"}

    # The same seed gives the same responses.
    again = tmp_path / "again.sqlite"
    assert main(["-q", "experiment", "simulate", str(folder), "--participants", "3",
                 "-o", str(again), "--seed", "4"]) == 0  # fmt: skip
    with ResponseStore(again, create=False) as store:
        frame2 = store.to_dataframe()
    assert list(frame2["response"]) == list(frame["response"])

    # export
    exported = tmp_path / "main.csv"
    assert main(["-q", "experiment", "export", str(out), "-o", str(exported), "--no-practice"]) == 0
    assert len(pd.read_csv(exported)) == 3 * 16


def test_simulate_refuses_to_overwrite_or_duplicate_ids(stimuli, tmp_path, capsys):
    folder, _ = stimuli
    out = tmp_path / "r.sqlite"
    assert main(["-q", "experiment", "simulate", str(folder), "--participants", "2",
                 "-o", str(out)]) == 0  # fmt: skip
    before = out.read_bytes()
    capsys.readouterr()
    assert main(["experiment", "simulate", str(folder), "-o", str(out)]) == 2
    assert "already exists; remove it or pass --append" in _error(capsys)
    assert main(["experiment", "simulate", str(folder), "--participants", "3", "-o", str(out),
                 "--append"]) == 2  # fmt: skip
    assert "already holds participant(s) sim-01, sim-02" in _error(capsys)
    assert out.read_bytes() == before
    assert main(["-q", "experiment", "simulate", str(folder), "--participants", "1", "-o",
                 str(out), "--append", "--prefix", "extra-"]) == 0  # fmt: skip
    with ResponseStore(out, create=False) as store:
        assert store.participants() == ["sim-01", "sim-02", "extra-01"]
    assert main(["experiment", "simulate", str(folder), "--participants", "0", "-o",
                 str(tmp_path / "x.sqlite")]) == 2  # fmt: skip
    assert "--participants must be an integer >= 1" in _error(capsys)


def _damage_missing(folder, protocol):
    next((folder / "clips").glob("*.mp4")).unlink()
    return "does not match its manifest: 1 clip files missing"


def _damage_altered(folder, protocol):
    clip = next((folder / "clips").glob("*.mp4"))
    data = bytearray(clip.read_bytes())
    data[-1] ^= 0xFF  # same size, other bytes
    clip.write_bytes(bytes(data))
    return "does not match its manifest: 1 altered"


def _damage_unexpected(folder, protocol):
    shutil.copy(next((folder / "clips").glob("*.mp4")), folder / "clips" / "stray.mp4")
    return r"does not match its manifest: 1 unexpected \(clips/stray.mp4\)"


def _damage_manifest(folder, protocol):
    (folder / "manifest.json").write_text("{ not json", encoding="utf-8")
    return "manifest.json: not valid JSON"


def _damage_protocol_syntax(folder, protocol):
    protocol.write_text("version = 1\nname = [unclosed\n", encoding="utf-8")
    return "not valid TOML"


def _damage_protocol_missing(folder, protocol):
    protocol.unlink()
    return "protocol file .* does not exist"


def _damage_protocol_other(folder, protocol):
    protocol.write_text(protocol.read_text(encoding="utf-8").replace("seed = 5", "seed = 6"))
    return "is not the protocol the stimulus set .* was built from"


def _damage_folder(folder, protocol):
    shutil.rmtree(folder)
    return "stimulus set folder .* does not exist"


DAMAGES = [
    _damage_missing,
    _damage_altered,
    _damage_unexpected,
    _damage_manifest,
    _damage_protocol_syntax,
    _damage_protocol_missing,
    _damage_protocol_other,
    _damage_folder,
]


@pytest.mark.parametrize("damage", DAMAGES, ids=lambda f: f.__name__[8:])
def test_run_reports_bad_input_before_any_participant_starts(
    stimuli, tmp_path, capsys, no_gui, damage
):
    folder, protocol = stimuli
    pattern = damage(folder, protocol)
    store = tmp_path / "responses.sqlite"
    code = main(["experiment", "run", str(folder), "--protocol", str(protocol), "-o", str(store),
                 "--participant", "P01"])  # fmt: skip
    assert code == 2
    import re

    assert re.search(pattern, _error(capsys)), pattern
    assert not store.exists()  # nothing written


@pytest.mark.parametrize("damage", DAMAGES[:4], ids=lambda f: f.__name__[8:])
def test_simulate_reports_bad_stimuli_and_writes_nothing(stimuli, tmp_path, capsys, damage):
    folder, protocol = stimuli
    pattern = damage(folder, protocol)
    out = tmp_path / "sim.sqlite"
    assert main(["experiment", "simulate", str(folder), "-o", str(out)]) == 2
    import re

    assert re.search(pattern, _error(capsys)), pattern
    assert not out.exists() and not list(tmp_path.glob(".sim.sqlite*"))


def test_run_checks_the_participant_before_opening_a_window(stimuli, tmp_path, capsys, no_gui):
    folder, protocol = stimuli
    store_path = tmp_path / "r.sqlite"
    base = ["experiment", "run", str(folder), "--protocol", str(protocol), "-o", str(store_path)]
    assert main([*base, "--participant", "Jane Doe"]) == 2
    assert "participant id must be a pseudonymous code" in _error(capsys)
    assert main([*base, "--resume"]) == 2
    assert "--resume needs --participant ID" in _error(capsys)
    assert main([*base, "--participant", "P01", "--resume"]) == 2
    assert "cannot resume: response store" in _error(capsys)
    # P01 has a session (made by the simulator here): run refuses it without --resume.
    assert main(["-q", "experiment", "simulate", str(folder), "--participants", "1", "-o",
                 str(store_path), "--prefix", "P"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main([*base, "--participant", "P01"]) == 2
    assert "has already completed the session" in _error(capsys)
    assert main([*base, "--participant", "P02", "--resume"]) == 2
    assert "cannot resume: participant P02 has no session" in _error(capsys)


def test_run_opens_the_window_and_returns_when_it_closes(stimuli, tmp_path, qtbot, monkeypatch):
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    from perceptual.gui.window import ExperimentWindow

    folder, protocol = stimuli
    seen = []
    # The offscreen screen is 800x800, smaller than the window's minimum size, so Qt cannot
    # honour full screen there: check that it is requested.
    fullscreen = []
    original = ExperimentWindow.showFullScreen
    monkeypatch.setattr(
        ExperimentWindow, "showFullScreen", lambda self: (fullscreen.append(1), original(self))
    )

    def close_windows():
        for widget in QApplication.topLevelWidgets():
            if isinstance(widget, ExperimentWindow) and widget.isVisible():
                seen.append((widget.windowTitle(), widget.phase, widget.isVisible()))
                widget.close()

    QTimer.singleShot(300, close_windows)
    code = main(["-q", "experiment", "run", str(folder), "--protocol", str(protocol), "-o",
                 str(tmp_path / "r.sqlite"), "--participant", "P05", "--fullscreen",
                 "--allow-silent"])  # fmt: skip
    assert code == 0
    assert seen == [("avhead experiment: tiny", "experimenter", True)]
    assert fullscreen == [1]
    with ResponseStore(tmp_path / "r.sqlite", create=False) as store:
        assert store.participants() == []  # nobody started


def test_first_screen_hook_saves_the_painted_window_and_quits(
    stimuli, tmp_path, qtbot, monkeypatch, capsys
):
    from PIL import Image

    from perceptual.gui.app import FIRST_SCREEN_ENV

    folder, protocol = stimuli
    shot = tmp_path / "first.png"
    monkeypatch.setenv(FIRST_SCREEN_ENV, str(shot))
    code = main(["-q", "experiment", "run", str(folder), "--protocol", str(protocol), "-o",
                 str(tmp_path / "r.sqlite"), "--participant", "P06",
                 "--allow-silent"])  # fmt: skip
    assert code == 0  # returned by itself: nobody closed the window
    assert f"first screen painted: {shot}" in capsys.readouterr().err
    image = np.asarray(Image.open(shot).convert("L"))
    assert image.shape == (720, 1280)
    assert image.std() > 5  # text and buttons were painted, not an empty window
    # run() returned by quitting the event loop: no stray Quit event may stay queued and end
    # every later event loop of the process at once (a later session's clips never ended)
    from PySide6.QtCore import QTimer
    from PySide6.QtWidgets import QApplication

    QApplication.processEvents()  # delivered outside any event loop, such an event sticks
    fired = []
    QTimer.singleShot(20, lambda: fired.append(True))
    qtbot.wait(100)
    assert fired, "a timer did not fire after experiment run returned: a Quit event was left"


def test_run_without_a_display_fails_cleanly(stimuli, tmp_path, capsys, monkeypatch, no_gui):
    folder, protocol = stimuli
    for name in ("QT_QPA_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    store = tmp_path / "r.sqlite"
    code = main(["experiment", "run", str(folder), "--protocol", str(protocol), "-o", str(store)])
    assert code == 2
    assert "no display for the experiment window" in _error(capsys)
    assert not store.exists()
