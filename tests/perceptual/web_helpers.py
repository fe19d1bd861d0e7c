"""A tiny site, a server subprocess and a headless Chromium (Selenium) for the online tests.

Chromium and chromedriver are Debian's (/usr/bin/chromium, /usr/bin/chromedriver): Selenium is
pointed at them, so Selenium Manager never downloads a browser.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from tests.perceptual.experiment_helpers import make_stimulus_set

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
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


@contextlib.contextmanager
def chromium(download_dir: Path | None = None):
    """Headless Chromium with a 1280x720 viewport and autoplay allowed."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,900", "--autoplay-policy=no-user-gesture-required",
                "--mute-audio", "--hide-scrollbars"):  # fmt: skip
        opts.add_argument(arg)
    if download_dir is not None:
        opts.add_experimental_option(
            "prefs",
            {
                "download.default_directory": str(download_dir),
                "download.prompt_for_download": False,
            },
        )
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(options=opts, service=Service(CHROMEDRIVER))
    try:
        driver.execute_cdp_cmd(
            "Emulation.setDeviceMetricsOverride",
            {"width": 1280, "height": 720, "deviceScaleFactor": 1, "mobile": False},
        )
        if download_dir is not None:
            driver.execute_cdp_cmd(
                "Browser.setDownloadBehavior",
                {"behavior": "allow", "downloadPath": str(download_dir)},
            )
        yield driver
    finally:
        driver.quit()


def wait_for(driver, css: str, timeout: float = 20.0, *, enabled: bool = False):
    """The first element matching ``css`` once it is displayed (and enabled)."""
    from selenium.webdriver.common.by import By

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for element in driver.find_elements(By.CSS_SELECTOR, css):
            with contextlib.suppress(Exception):
                if element.is_displayed() and (not enabled or element.is_enabled()):
                    return element
        time.sleep(0.03)
    logs = "; ".join(e["message"] for e in driver.get_log("browser"))[-2000:]
    body = driver.find_element(By.TAG_NAME, "body").text[:500]
    raise AssertionError(f"timed out waiting for {css!r}; page: {body!r}; console: {logs}")


def shoot(driver, folder: Path | None, name: str) -> None:
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(folder / f"online-{name}-1280x720.png"))


def copy_if_missing(src: Path, dst: Path) -> None:
    if not dst.exists():
        shutil.copytree(src, dst)
