"""Audio output checks, the presentation record, Qt's platform plugin check, real servers."""

from __future__ import annotations

import os
import subprocess
import sys

os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")

import pytest

pytest.importorskip("PySide6.QtMultimedia")

import perceptual.audio_devices as audio_devices
from avhead.cli import main
from avhead.errors import ConfigError
from perceptual.audio_devices import AudioDevice, choose_output, format_devices
from perceptual.errors import StoreError
from perceptual.experiment import load_experiment
from perceptual.qt_platform import check_platform_plugin, debian_package, missing_libraries
from perceptual.store import ResponseStore
from tests.perceptual.experiment_helpers import make_stimulus_set
from tests.perceptual.test_store import _session

USB = AudioDevice("USB Audio CODEC", "alsa_output.usb", 48000, 2, False, None, "test backend")
HDMI = AudioDevice("HDMI Output", "alsa_output.hdmi", 44100, 8, True, None, "test backend")


@pytest.fixture
def outputs(monkeypatch):
    """Pretend Qt lists ``outputs[:]`` (empty: no device)."""
    found: list[AudioDevice] = []
    monkeypatch.setattr(audio_devices, "list_outputs", lambda **kw: list(found))
    monkeypatch.setattr(audio_devices, "_latency_of", lambda device: 21.5)
    return found


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder, protocol = make_stimulus_set(
        tmp_path_factory.mktemp("pres") / "set", rows=("b", "d"), columns=("a", "i"),
        conditions=("natural",), snrs=(-10.0,), practice=0, clip_seconds=0.2,
    )  # fmt: skip
    return folder, protocol


def test_choose_output_by_name_default_or_refuse(outputs):
    with pytest.raises(ConfigError, match="no audio output device: the session would run silently"):
        choose_output()
    assert choose_output(allow_silent=True) is None
    outputs += [HDMI, USB]
    chosen = choose_output()
    assert chosen.name == "HDMI Output" and chosen.latency_ms == 21.5
    assert choose_output("usb").id == "alsa_output.usb"
    assert choose_output("alsa_output.hdmi").name == "HDMI Output"
    with pytest.raises(ConfigError, match=r"--audio-device 'u' matches 2 devices"):
        choose_output("u")
    with pytest.raises(ConfigError, match=r"matches no device; the outputs are: 'HDMI Output'"):
        choose_output("speakers")
    table = format_devices([HDMI, USB])
    assert "* HDMI Output" in table and "USB Audio CODEC" in table and "44100" in table
    assert "would be silent" in format_devices([])


def test_run_refuses_a_silent_session_in_one_line(tiny, tmp_path, capsys, outputs, monkeypatch):
    import perceptual.gui

    started = []
    monkeypatch.setattr(perceptual.gui, "run_experiment", lambda **kw: started.append(kw) or 0)
    folder, protocol = tiny
    store = tmp_path / "r.sqlite"
    base = ["experiment", "run", str(folder), "--protocol", str(protocol), "-o", str(store)]
    assert main(base) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("avhead: error: no audio output device")
    assert not store.exists() and not started  # nothing written, no window
    assert main([*base, "--allow-silent", "--participant", "P01"]) == 0
    assert started[0]["silent"] is True and started[0]["audio_device"] is None
    assert "--allow-silent" in started[0]["resume_hint"]
    outputs.append(USB)
    assert main([*base, "--audio-device", "nothing"]) == 2
    assert "matches no device" in capsys.readouterr().err
    assert main([*base, "--audio-device", "USB", "--participant", "P02"]) == 0
    assert started[1]["audio_device"].name == "USB Audio CODEC" and started[1]["silent"] is False
    assert "--audio-device USB" in started[1]["resume_hint"]


def test_devices_command_lists_what_qt_finds(capsys, outputs):
    outputs += [HDMI]
    assert main(["experiment", "devices"]) == 0
    assert "* HDMI Output" in capsys.readouterr().out


def test_a_silent_session_is_red_on_screen_and_stored(qtbot, tiny, tmp_path):
    from PySide6.QtCore import Qt

    from perceptual.gui.window import ExperimentWindow

    exp = load_experiment(*tiny)
    store = ResponseStore(tmp_path / "r.sqlite")
    win = ExperimentWindow(protocol=exp.protocol, stimulus_set=exp.stimulus_set, store=store,
                           participant="P03", silent=True)  # fmt: skip
    qtbot.addWidget(win)
    win.resize(1280, 720)
    win.show()
    warning = win.experimenter.warning
    assert warning.isVisible() and "SILENT" in warning.text()
    assert "#b00020" in warning.styleSheet()  # red
    assert not win.experimenter.play.isEnabled()
    assert "none" in win.experimenter.info.text()
    qtbot.mouseClick(win.experimenter.proceed, Qt.MouseButton.LeftButton)
    qtbot.keyClicks(win.participant_page.inputs["age"], "30")
    qtbot.keyClick(win.participant_page.inputs["age"], Qt.Key.Key_Return)
    assert win.phase == "instructions"
    record = store.presentation(win.session.session_id)
    assert record["audio"]["silent"] is True
    assert record["level"] == {"calibrated": False}
    win.force_close()
    store.close()


def test_level_entry_and_device_are_stored_with_the_session(qtbot, tiny, tmp_path, monkeypatch):
    from PySide6.QtCore import Qt
    from PySide6.QtMultimedia import QAudioDevice

    from perceptual.gui.window import ExperimentWindow

    monkeypatch.setattr(audio_devices, "qt_device", lambda device: QAudioDevice())
    exp = load_experiment(*tiny)
    store = ResponseStore(tmp_path / "r.sqlite")
    device = AudioDevice(**{**USB.to_dict(), "latency_ms": 21.5})
    win = ExperimentWindow(protocol=exp.protocol, stimulus_set=exp.stimulus_set, store=store,
                           participant="P04", audio_device=device)  # fmt: skip
    qtbot.addWidget(win)
    win.show()
    assert "USB Audio CODEC (48000 Hz, 2 ch, latency 22 ms)" in win.experimenter.info.text()
    assert not win.experimenter.warning.isVisible()
    page = win.experimenter
    page.level.setFocus()
    qtbot.keyClicks(page.level, "abc71,5")  # letters are not taken; a decimal comma is
    page.weighting.setCurrentText("Z")
    assert page.level_entry() == (71.5, "Z")
    qtbot.keyClick(page.level, Qt.Key.Key_Return)  # Return in the level field goes on, once
    assert win.phase == "participant"
    qtbot.keyClicks(win.participant_page.inputs["age"], "30")
    qtbot.mouseClick(win.participant_page.start, Qt.MouseButton.LeftButton)
    record = store.presentation(win.session.session_id)
    assert record["audio"]["name"] == "USB Audio CODEC" and record["audio"]["latency_ms"] == 21.5
    assert record["audio"]["backend"] == "test backend"
    assert record["level"]["db_spl"] == 71.5 and record["level"]["weighting"] == "Z"
    assert record["level"]["noise_file"] == "reference/noise.wav"
    win.force_close()
    store.close()


def test_presentation_keys_are_checked(tmp_path):
    with ResponseStore(tmp_path / "r.sqlite") as store:
        session = _session(store)
        store.set_presentation(session.session, "level", {"calibrated": False})
        store.set_presentation(session.session, "level", {"calibrated": True, "db_spl": 60.0})
        assert store.presentation(session.session)["level"]["db_spl"] == 60.0  # the latest
        with pytest.raises(StoreError, match="presentation key must be one of"):
            store.set_presentation(session.session, "volume", {})
        with pytest.raises(StoreError, match="no session s-none"):
            store.set_presentation("s-none", "level", {})


# -- Qt's platform plugin ------------------------------------------------------------------------

LDD = """\
\tlinux-vdso.so.1 (0x00007ffd)
\tlibxcb-icccm.so.4 => not found
\tlibxcb-keysyms.so.1 => not found
\tlibX11-xcb.so.1 => /lib/x86_64-linux-gnu/libX11-xcb.so.1 (0x00007f49)
\tlibxkbcommon-x11.so.0 => not found
"""


def test_missing_libraries_and_their_debian_packages():
    assert missing_libraries(LDD) == [
        "libxcb-icccm.so.4", "libxcb-keysyms.so.1", "libxkbcommon-x11.so.0"
    ]  # fmt: skip
    assert [debian_package(s) for s in missing_libraries(LDD)] == [
        "libxcb-icccm4", "libxcb-keysyms1", "libxkbcommon-x11-0"
    ]  # fmt: skip
    assert debian_package("libX11.so.6") == "libx11-6"
    assert debian_package("libGL.so.1") == "libgl1"


def test_a_broken_xcb_plugin_is_one_error_line(tiny, tmp_path, capsys, monkeypatch):
    import perceptual.qt_platform as qt_platform

    monkeypatch.setattr(qt_platform, "_ldd", lambda path: LDD)
    monkeypatch.setattr(qt_platform.sys, "platform", "linux")
    with pytest.raises(ConfigError, match=r"sudo apt-get install -y libxcb-icccm4 libxcb-keysyms1"):
        check_platform_plugin("xcb")
    check_platform_plugin("offscreen")  # needs nothing
    monkeypatch.setenv("QT_QPA_PLATFORM", "xcb")
    folder, protocol = tiny
    store = tmp_path / "r.sqlite"
    assert main(["experiment", "run", str(folder), "--protocol", str(protocol), "-o",
                 str(store)]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("avhead: error: Qt's xcb platform plugin")
    assert "libxcb-icccm.so.4" in err[0] and "apt-get install -y libxcb-icccm4" in err[0]
    assert not store.exists()


def test_the_real_xcb_plugin_has_every_library():
    """The setup (Makefile DEBIAN_PACKAGES) installs everything the plugin links against."""
    from perceptual.qt_platform import _ldd, plugin_path

    path = plugin_path("xcb")
    if path is None or not sys.platform.startswith("linux"):
        pytest.skip("no PySide6 xcb plugin on this platform")
    assert missing_libraries(_ldd(path)) == []


# -- real servers (Xvfb, a private PulseAudio) ---------------------------------------------------


@pytest.mark.gui
def test_devices_through_a_private_pulseaudio_server(real_env):
    def devices(env):
        done = subprocess.run(
            [sys.executable, "-m", "avhead", "experiment", "devices"],
            env=env, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        return done.stdout

    out = devices(real_env)
    assert "* Null Output" in out and "48000" in out and "avnull" in out and " ms " in out
    assert "sound server pulseaudio" in out
    gone = {**real_env, "PULSE_SERVER": "unix:/nonexistent/native"}
    assert "no audio output device found" in devices(gone)
