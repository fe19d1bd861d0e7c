"""The online experiment in a real browser: Debian's Chromium driven by Selenium.

A whole participant runs through the served site by key presses and clicks — participant fields,
calibration, headphone check, sound check, instructions, practice with feedback, trials, a break,
a page reload in the middle (resumed at the first unanswered trial), the end — and the store is
checked trial by trial against the plan of perceptual.trials. A second participant runs on a
plain static host (as on JATOS or Pavlovia); the JSON file the page downloads is imported.

Set AVHEAD_WEB_SCREENSHOTS=docs/images to (re)write the screenshots of every screen.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.perceptual.web_helpers import (
    REPO,
    build,
    chromium,
    need_browser,
    served,
    shoot,
    static_host,
    tiny_set,
    wait_for,
)

pytestmark = [pytest.mark.slow]

SHOTS = (
    Path(os.environ["AVHEAD_WEB_SCREENSHOTS"]) if os.environ.get("AVHEAD_WEB_SCREENSHOTS") else None
)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    need_browser()
    root = tmp_path_factory.mktemp("web")
    stimuli, _ = tiny_set(root / "set")
    return build(stimuli, root / "site"), stimuli


def _config(site: Path) -> dict:
    return json.loads((site / "site.json").read_text("utf-8"))


def _fill_participant(driver, code: str, *, age: int = 31) -> None:
    code_box = wait_for(driver, "#participant")
    code_box.clear()
    code_box.send_keys(code)
    wait_for(driver, "#field-age").send_keys(str(age))


def _click_button(driver, text: str, timeout: float = 20.0) -> None:
    from selenium.webdriver.common.by import By

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for b in driver.find_elements(By.CSS_SELECTOR, "button"):
            try:
                if b.text.strip() == text and b.is_displayed() and b.is_enabled():
                    b.click()
                    return
            except Exception:  # re-rendered under us: look again
                pass
        time.sleep(0.03)
    raise AssertionError(f"no enabled button {text!r}; page: {driver.page_source[:800]}")


def _screening(driver, config: dict, *, shots: Path | None, fail: bool = False) -> None:
    wait_for(driver, "#av-calibration")
    shoot(driver, shots, "calibration")
    _click_button(driver, "The level is set: continue")
    _click_button(driver, "Start the headphone check")
    head = config["screening"]["headphone"]
    for i, trial in enumerate(head["trials"]):
        answer = (trial["answer"] + 1) % 3 if fail else trial["answer"]
        wait_for(driver, "#jspsych-audio-button-response-btngroup", timeout=30)
        if i == 0:
            shoot(driver, shots, "headphone-check")
        _click_button(driver, head["choices"][answer], timeout=30)
    _click_button(driver, "Start the sound check")
    for i, trial in enumerate(config["screening"]["sound"]["trials"]):
        text = next(c["text"] for c in trial["choices"] if c["label"] == trial["answer"])
        if i == 0:
            wait_for(driver, "#jspsych-audio-button-response-btngroup", timeout=30)
            shoot(driver, shots, "sound-check")
        _click_button(driver, text, timeout=30)


def _answer(driver, config: dict, label: str, *, by_key: bool) -> None:
    """Answer on the response grid: two keys (row, then column) or a click."""
    from selenium.webdriver.common.action_chains import ActionChains

    grid = config["grid"]
    if by_key:
        cell = next(c for row in grid["cells"] for c in row if c["label"] == label)
        row_key = next(r["key"] for r in grid["rows"] if r["id"] == cell["row"])
        col_key = next(c["key"] for c in grid["columns"] if c["id"] == cell["column"])
        ActionChains(driver).send_keys(row_key).pause(0.05).send_keys(col_key).perform()
    else:
        wait_for(driver, f"#response-{label}", enabled=True).click()


def _run_trials(driver, config, answers, *, n: int, shots: Path | None, seen: set) -> None:
    """Answer ``n`` trials (cycling through the labels), handling break / practice screens."""
    labels = config["protocol"]["labels"]
    done = 0
    while done < n:
        state = driver.execute_script(
            "const s = window.avheadState; const i = (() => { for (let k = 0; k < s.trials.length;"
            " k++) if (!s.answered.has(k)) return k; return null; })();"
            "return [i, document.querySelector('#av-break') !== null,"
            " document.querySelector('#av-practice-done') !== null,"
            " document.querySelector('#av-fixation') !== null,"
            " document.querySelector('#av-clip') !== null,"
            " document.querySelector('#av-response button:enabled') !== null];"
        )
        index, is_break, practice_done, fixation, clip, grid = state
        if is_break:
            if "break" not in seen:
                seen.add("break")
                shoot(driver, shots, "break")
            _click_button(driver, "Continue")
        elif practice_done:
            if "practice-done" not in seen:
                seen.add("practice-done")
                shoot(driver, shots, "practice-finished")
            _click_button(driver, "Start the experiment")
        elif fixation and "fixation" not in seen:
            seen.add("fixation")
            shoot(driver, shots, "fixation")
        elif clip and "clip" not in seen:
            seen.add("clip")
            shoot(driver, shots, "clip")
        elif grid:
            if "response" not in seen:
                seen.add("response")
                shoot(driver, shots, "response")
            label = labels[(index * 5 + 1) % len(labels)]
            by_key = index % 2 == 0
            _answer(driver, config, label, by_key=by_key)
            answers[index] = (label, "key" if by_key else "mouse")
            done += 1
            trial = driver.execute_script("return window.avheadState.trials[arguments[0]]", index)
            if trial["role"] == "practice" and "feedback" not in seen:
                wait_for(driver, "#av-feedback", timeout=10)
                end = time.monotonic() + 10
                while time.monotonic() < end and not driver.execute_script(
                    "return document.querySelector('#av-feedback') &&"
                    " document.querySelector('#av-feedback').textContent"
                ):
                    time.sleep(0.02)
                seen.add("feedback")
                shoot(driver, shots, "feedback")
            # wait until this trial is acknowledged before looking at the next screen
            end = time.monotonic() + 20
            while time.monotonic() < end and not driver.execute_script(
                "return window.avheadState.answered.has(arguments[0])", index
            ):
                time.sleep(0.02)
        else:
            time.sleep(0.02)


def test_whole_participant_served_with_reload(site, tmp_path):
    from perceptual.protocol import parse_protocol
    from perceptual.store import ResponseStore
    from perceptual.trials import ClipSpec, plan_session

    site_dir, stimuli = site
    config = _config(site_dir)
    store_path = tmp_path / "responses.sqlite"
    answers: dict[int, tuple[str, str]] = {}
    seen: set[str] = set()
    code = "P-WEB01"
    with served(site_dir, store_path) as url, chromium() as driver:
        driver.get(url)
        wait_for(driver, "#av-participant")
        _fill_participant(driver, code)
        shoot(driver, SHOTS, "participant")
        _click_button(driver, "Start")
        _screening(driver, config, shots=SHOTS)
        wait_for(driver, "#av-instructions", timeout=30)
        shoot(driver, SHOTS, "instructions")
        _click_button(driver, "Start the practice")
        n_total = len(driver.execute_script("return window.avheadState.trials"))
        assert n_total == 8
        _run_trials(driver, config, answers, n=4, shots=SHOTS, seen=seen)
        # a reload in the middle: the same tab comes back to the first unanswered trial
        driver.refresh()
        wait_for(driver, "#av-instructions", timeout=30)
        assert "Welcome back" in driver.find_element("css selector", "#av-instructions").text
        shoot(driver, SHOTS, "welcome-back")
        _click_button(driver, "Start")
        first = driver.execute_script(
            "const s = window.avheadState; for (let k = 0; k < s.trials.length; k++)"
            " if (!s.answered.has(k)) return k; return null;"
        )
        assert first == 4
        _run_trials(driver, config, answers, n=n_total - 4, shots=SHOTS, seen=seen)
        wait_for(driver, "#av-end", timeout=30)
        shoot(driver, SHOTS, "end")
        assert {"break", "practice-done", "feedback", "response"} <= seen, seen

    manifest = json.loads((stimuli / "manifest.json").read_text("utf-8"))
    protocol = parse_protocol(manifest["protocol"]["text"])
    planned = plan_session(protocol, [ClipSpec.from_clip(c) for c in manifest["clips"]], code)
    with ResponseStore(store_path, create=False) as store:
        session = store.find_session(code)
        assert session.mode == "online" and session.status == "completed"
        assert session.participant_info == {"age": 31}
        stored_plan = store.planned_trials(session.session)
        assert [t.stimulus_id for t in stored_plan] == [t.stimulus_id for t in planned]
        frame = store.to_dataframe()
        kinds = [e[1] for e in store.events(session.session)]
        screening = store.screening(code)
        assert store.integrity_check() == "ok"
    assert screening["passed"] and screening["result"]["headphone"]["n_correct"] == 6
    assert "resume" in kinds and "break" in kinds
    assert frame["trial"].tolist() == list(range(8))
    for row in frame.itertuples():
        label, how = answers[row.trial]
        assert row.response == label and row.input == how
        assert row.mode == "online"
        assert row.correct == int(label == planned[row.trial].label)
    # the browser measured every clip's start (first frame via requestVideoFrameCallback)
    onset = frame["clip_onset_ms"].astype(float)
    assert onset.notna().all() and (onset > -50).all() and (onset < 5000).all()


def test_static_host_download_then_import(site, tmp_path):
    """No avhead server (JATOS/Pavlovia-like): the page plans, downloads JSON; import reads it."""
    from analysis.responses import load_responses
    from perceptual.store import ResponseStore

    site_dir, stimuli = site
    config = _config(site_dir)
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    answers: dict[int, tuple[str, str]] = {}
    code = "P-WEB02"
    with static_host(site_dir) as url, chromium(download_dir=downloads) as driver:
        driver.get(url)
        _fill_participant(driver, code, age=45)
        _click_button(driver, "Start")
        _screening(driver, config, shots=None)
        wait_for(driver, "#av-instructions", timeout=30)
        _click_button(driver, "Start the practice")
        _run_trials(driver, config, answers, n=8, shots=None, seen=set())
        wait_for(driver, "#av-end", timeout=30)
        end = time.monotonic() + 20
        while time.monotonic() < end and not list(downloads.glob("*.json")):
            time.sleep(0.1)
    files = list(downloads.glob("*.json"))
    assert len(files) == 1, files
    store_path = tmp_path / "imported.sqlite"
    result = subprocess.run(
        [sys.executable, "-m", "avhead", "experiment", "import", str(files[0]), "--stimuli",
         str(stimuli), "-o", str(store_path)],
        capture_output=True, text=True, cwd=REPO, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    with ResponseStore(store_path, create=False) as store:
        session = store.find_session(code)
        assert session.mode == "online" and session.status == "completed"
        frame = store.to_dataframe()
    assert [answers[t][0] for t in frame["trial"]] == frame["response"].tolist()
    responses = load_responses(store_path)
    assert len(responses.frame) == 6  # the main trials
