"""Fixtures of the perceptual tests: real servers for the GUI, a private PulseAudio daemon with
a null sink and an Xvfb X server. Both are started by the test itself (CI needs no service), in
their own temporary folders, and stopped by their PID at the end."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest


@pytest.fixture(scope="module")
def private_pulse():
    """A :class:`perceptual.pulse.PrivatePulse` (sink ``avnull``, 48 kHz stereo)."""
    from perceptual.pulse import PrivatePulse, pulse_available

    problem = pulse_available()
    if problem:
        pytest.skip(f"no PulseAudio for the real-sound test: {problem}")
    server = PrivatePulse().start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def xvfb_display():
    """``":N"`` of an Xvfb server (1920x1080x24) started for this module."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb not installed (Debian: apt-get install xvfb)")
    folder = Path(tempfile.mkdtemp(prefix="avhead-xvfb-"))
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1920x1080x24", "-nolisten", "tcp",
         "-noreset"],
        pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=open(folder / "xvfb.log", "wb"),  # noqa: SIM115
    )  # fmt: skip
    os.close(write)
    try:
        with os.fdopen(read) as pipe:
            number = pipe.readline().strip()
        if not number:
            log = (folder / "xvfb.log").read_text(errors="replace")[-400:]
            pytest.fail(f"Xvfb did not start: {log}")
        yield f":{number}"
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def real_env(xvfb_display, private_pulse) -> dict[str, str]:
    """The environment of a child process that uses the X server and the PulseAudio server."""
    env = {**os.environ, **private_pulse.env, "DISPLAY": xvfb_display, "QT_QPA_PLATFORM": "xcb"}
    env.pop("WAYLAND_DISPLAY", None)
    env.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")
    return env
