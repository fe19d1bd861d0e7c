"""A tiny site, a server subprocess and a headless Chromium (Selenium) for the online tests.

Chromium and chromedriver are Debian's (/usr/bin/chromium, /usr/bin/chromedriver): Selenium is
pointed at them, so Selenium Manager never downloads a browser.
"""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from perceptual.web.autopilot import CHROMEDRIVER, CHROMIUM
from tests.perceptual.experiment_helpers import make_stimulus_set

REPO = Path(__file__).resolve().parents[2]


def need_browser() -> None:
    pytest.importorskip("selenium", reason="selenium is not installed (pip install -e '.[test]')")
    for path in (CHROMIUM, CHROMEDRIVER):
        if not os.access(path, os.X_OK):
            pytest.skip(f"{path} is missing (Debian packages chromium and chromium-driver)")


def tiny_set(folder: Path) -> tuple[Path, Path]:
    """6 labels (b d ʃ x a i), natural at −10 dB, 2 practice clips, a break every 3 trials."""
    return make_stimulus_set(
        folder, conditions=("natural",), snrs=(-10.0,), practice=2, break_every=3,
        clip_seconds=0.6, clip_size=(160, 120),
    )  # fmt: skip


def build(stimuli: Path, site: Path) -> Path:
    from perceptual.web.site import build_site

    return build_site(stimuli, site)


@contextlib.contextmanager
def served(site: Path, store: Path):
    """``avhead experiment serve SITE -o STORE --port 0`` as a subprocess; yields its URL."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "avhead", "experiment", "serve", str(site), "-o", str(store),
         "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO,
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        match = re.search(r"at (http://127\.0\.0\.1:\d+/)", line)
        if not match:
            proc.kill()
            raise AssertionError(f"the server did not start: {line!r} {proc.stderr.read()!r}")
        yield match.group(1)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def static_host(site: Path):
    """A plain static file server (what JATOS or Pavlovia is to the page); yields its URL."""

    class Quiet(SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), partial(Quiet, directory=str(site)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()
