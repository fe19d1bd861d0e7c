"""An automated participant for the online site: a real Chromium, driven by key presses and clicks.

What :mod:`perceptual.observer` is to the Qt app, this is to the browser: it runs one participant
through a site (served by ``avhead experiment serve`` or any static host) exactly as a person
would — the participant screen, the level check, the headphone and sound checks, instructions,
practice with feedback, the trials (answered alternately by two key presses and by a click),
breaks, an optional page reload in the middle, the end screen — and can save a screenshot of
every screen. Used by the browser tests and by ``benchmarks/online_session.py``.

Debian's ``chromium`` and ``chromium-driver`` are used (``/usr/bin/chromium``,
``/usr/bin/chromedriver``): Selenium is pointed at them and never downloads a browser.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from avhead.errors import ConfigError

__all__ = ["CHROMIUM", "CHROMEDRIVER", "chromium", "Visit", "run_participant"]

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"

_STATE_JS = """
const s = window.avheadState;
if (!s) return [null, false, false, false, false, false];
let i = null;
for (let k = 0; k < s.trials.length; k++) if (!s.answered.has(k)) { i = k; break; }
return [i, document.querySelector('#av-break') !== null,
        document.querySelector('#av-practice-done') !== null,
        document.querySelector('#av-fixation') !== null,
        document.querySelector('#av-clip') !== null,
        document.querySelector('#av-response button:enabled') !== null];
"""


@contextlib.contextmanager
def chromium(*, width: int = 1280, height: int = 720, download_dir: Path | None = None) -> Iterator:
    """Headless Chromium (Selenium WebDriver) with a ``width`` x ``height`` viewport.

    A context manager: the browser quits on exit.

    Parameters
    ----------
    width, height : int
        Viewport size in CSS pixels (default 1280 x 720).
    download_dir : pathlib.Path, optional
        Folder where downloads are saved without prompting (default: downloads not set up).

    Yields
    ------
    selenium.webdriver.Chrome
        The driver.

    Raises
    ------
    ConfigError
        When selenium, ``/usr/bin/chromium`` or ``/usr/bin/chromedriver`` is missing.
    """
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError as exc:
        raise ConfigError(
            "the automated participant needs selenium (pip install selenium)"
        ) from exc
    for path in (CHROMIUM, CHROMEDRIVER):
        if not Path(path).exists():
            raise ConfigError(f"{path} is missing (Debian packages chromium, chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in (
        "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
        f"--window-size={width},{height + 200}", "--autoplay-policy=no-user-gesture-required",
        "--mute-audio", "--hide-scrollbars",
    ):  # fmt: skip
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
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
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
    """The first element matching ``css`` once displayed (and enabled); AssertionError if never."""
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


def click_button(driver, text: str, timeout: float = 20.0) -> None:
    """Click the enabled button whose text is ``text``."""
    from selenium.webdriver.common.by import By

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for button in driver.find_elements(By.CSS_SELECTOR, "button"):
            with contextlib.suppress(Exception):  # re-rendered under us: look again
                if button.text.strip() == text and button.is_displayed() and button.is_enabled():
                    button.click()
                    return
        time.sleep(0.03)
    raise AssertionError(f"no enabled button {text!r}; page: {driver.page_source[:800]}")


@dataclass
class Visit:
    """What one automated participant did: answers per trial, screens seen, screenshots.

    Parameters
    ----------
    answers : dict of int to (str, str)
        Per trial index: the label given and the input (``"key"`` or ``"mouse"``).
    seen : set of str
        Names of the screens shown (``"participant"``, ``"calibration"``, ``"response"``, ...).
    screenshots : list of pathlib.Path
        The screenshots saved, one per screen name.
    resumed_at : int or None
        First unanswered trial after the reload, None without a reload.
    n_trials : int
        Trials in the participant's plan (0 when screened out).
    """

    answers: dict[int, tuple[str, str]] = field(default_factory=dict)
    seen: set[str] = field(default_factory=set)
    screenshots: list[Path] = field(default_factory=list)
    resumed_at: int | None = None
    n_trials: int = 0


def run_participant(
    driver,
    url: str,
    participant: str,
    *,
    site_config: dict[str, Any],
    fields: dict[str, str] | None = None,
    answer: Callable[[dict[str, Any]], str] | None = None,
    reload_after: int | None = None,
    fail_headphone_check: bool = False,
    screenshots: Path | None = None,
    timeout: float = 60.0,
) -> Visit:
    """Run ``participant`` through the site at ``url``; returns the :class:`Visit`.

    ``answer(trial)`` picks the label for a trial (the page's trial record: ``index``,
    ``stimulus_id``, ``role``, ...); by default the labels in turn. Even-numbered trials are
    answered by keys, odd ones by a click. ``reload_after`` reloads the page after that many
    answers and checks that the session resumes at the first unanswered trial.

    Parameters
    ----------
    driver : selenium.webdriver.Chrome
        A browser, as from :func:`chromium`.
    url : str
        Address of the site's page.
    participant : str
        Participant code typed into the participant screen.
    site_config : dict
        The site's ``site.json`` (labels, response grid, screening answers).
    fields : dict of str to str, optional
        Values of the protocol's participant fields, by field name (choices by visible text).
    answer : callable, optional
        ``answer(trial) -> label``; default: the labels in turn.
    reload_after : int, optional
        Reload the page after this many answers (ignored unless fewer than the trials).
    fail_headphone_check : bool
        Give wrong headphone-check answers and stop at the screened-out screen.
    screenshots : pathlib.Path, optional
        Folder for one screenshot per screen (default: none saved).
    timeout : float
        Seconds to wait for a screen or for progress in the trials (default 60).

    Returns
    -------
    Visit
        What the participant did.

    Raises
    ------
    AssertionError
        When a screen, button or progress does not come in time, or the reload does not resume.
    """
    visit = Visit()
    labels = site_config["protocol"]["labels"]

    def shoot(name: str) -> None:
        if screenshots is not None and name not in visit.seen:
            screenshots.mkdir(parents=True, exist_ok=True)
            path = screenshots / f"online-{name}-1280x720.png"
            driver.save_screenshot(str(path))
            visit.screenshots.append(path)
        visit.seen.add(name)

    driver.get(url)
    wait_for(driver, "#av-participant", timeout)
    box = wait_for(driver, "#participant")
    box.clear()
    box.send_keys(participant)
    for name, value in (fields or {}).items():
        element = wait_for(driver, f"#field-{name}")
        if element.tag_name == "select":
            from selenium.webdriver.support.ui import Select

            Select(element).select_by_visible_text(value)
        else:
            element.send_keys(value)
    shoot("participant")
    click_button(driver, "Start")
    _screening(driver, site_config, shoot, fail=fail_headphone_check, timeout=timeout)
    if fail_headphone_check:
        wait_for(driver, "#av-screened-out", timeout)
        shoot("screened-out")
        return visit
    wait_for(driver, "#av-instructions", timeout)
    shoot("instructions")
    first = driver.execute_script("return window.avheadState.trials[0].role")
    click_button(driver, "Start the practice" if first == "practice" else "Start")
    visit.n_trials = driver.execute_script("return window.avheadState.trials.length")
    todo = visit.n_trials
    if reload_after is not None and 0 < reload_after < todo:
        _trials(driver, site_config, visit, shoot, answer, labels, reload_after, timeout)
        driver.refresh()
        wait_for(driver, "#av-instructions", timeout)
        text = driver.find_element("css selector", "#av-instructions").text
        if "Welcome back" not in text:
            raise AssertionError(f"no 'Welcome back' after the reload: {text!r}")
        shoot("welcome-back")
        visit.resumed_at = driver.execute_script(
            "const s = window.avheadState; for (let k = 0; k < s.trials.length; k++)"
            " if (!s.answered.has(k)) return k; return null;"
        )
        click_button(driver, "Start")
        todo -= reload_after
    _trials(driver, site_config, visit, shoot, answer, labels, todo, timeout)
    wait_for(driver, "#av-end", timeout)
    shoot("end")
    return visit


def _screening(driver, config: dict, shoot, *, fail: bool, timeout: float) -> None:
    wait_for(driver, "#av-calibration", timeout)
    shoot("calibration")
    click_button(driver, "The level is set: continue")
    click_button(driver, "Start the headphone check")
    head = config["screening"]["headphone"]
    for trial in head["trials"]:
        choice = (trial["answer"] + 1) % 3 if fail else trial["answer"]
        wait_for(driver, "#jspsych-audio-button-response-btngroup", timeout)
        shoot("headphone-check")
        click_button(driver, head["choices"][choice], timeout=timeout)
    click_button(driver, "Start the sound check")
    for trial in config["screening"]["sound"]["trials"]:
        text = next(c["text"] for c in trial["choices"] if c["label"] == trial["answer"])
        wait_for(driver, "#jspsych-audio-button-response-btngroup", timeout)
        shoot("sound-check")
        click_button(driver, text, timeout=timeout)


def _press(driver, config: dict, label: str, *, by_key: bool) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    grid = config["grid"]
    cell = next(c for row in grid["cells"] for c in row if c["label"] == label)
    if by_key and grid["is_grid"]:
        row_key = next(r["key"] for r in grid["rows"] if r["id"] == cell["row"])
        col_key = next(c["key"] for c in grid["columns"] if c["id"] == cell["column"])
        ActionChains(driver).send_keys(row_key).pause(0.05).send_keys(col_key).perform()
    elif by_key and cell["key"]:
        ActionChains(driver).send_keys(cell["key"]).perform()
    else:
        wait_for(driver, f"#response-{label}", enabled=True).click()


def _trials(driver, config, visit, shoot, answer, labels, n, timeout) -> None:
    done = 0
    deadline = time.monotonic() + timeout
    while done < n:
        if time.monotonic() > deadline:
            raise AssertionError(f"no progress for {timeout} s; page: {driver.page_source[:800]}")
        index, is_break, practice_done, fixation, clip, grid = driver.execute_script(_STATE_JS)
        if is_break:
            shoot("break")
            click_button(driver, "Continue")
        elif practice_done:
            shoot("practice-finished")
            click_button(driver, "Start the experiment")
        elif fixation and "fixation" not in visit.seen:
            shoot("fixation")
        elif clip and "clip" not in visit.seen:
            time.sleep(0.25)  # a frame well into the clip
            shoot("clip")
        elif grid:
            trial = driver.execute_script("return window.avheadState.trials[arguments[0]]", index)
            shoot("response")
            label = answer(trial) if answer else labels[(index * 5 + 1) % len(labels)]
            by_key = index % 2 == 0
            _press(driver, config, label, by_key=by_key)
            visit.answers[index] = (label, "key" if by_key else "mouse")
            done += 1
            if trial["role"] == "practice" and "feedback" not in visit.seen:
                end = time.monotonic() + 10
                while time.monotonic() < end and not driver.execute_script(
                    "const f = document.querySelector('#av-feedback'); return f && f.textContent"
                ):
                    time.sleep(0.02)
                shoot("feedback")
            end = time.monotonic() + timeout  # acknowledged before the next screen
            while time.monotonic() < end and not driver.execute_script(
                "return window.avheadState.answered.has(arguments[0])", index
            ):
                time.sleep(0.02)
            deadline = time.monotonic() + timeout
        else:
            time.sleep(0.02)


def site_config(site: str | Path) -> dict[str, Any]:
    """The ``site.json`` of a built site."""
    return json.loads((Path(site) / "site.json").read_text("utf-8"))
