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

from tests.perceptual.web_helpers import REPO, build, need_browser, served, static_host, tiny_set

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


def test_whole_participant_served_with_reload(site, tmp_path):
    from perceptual.protocol import parse_protocol
    from perceptual.store import ResponseStore
    from perceptual.trials import ClipSpec, plan_session
    from perceptual.web.autopilot import chromium, run_participant, site_config

    site_dir, stimuli = site
    config = site_config(site_dir)
    store_path = tmp_path / "responses.sqlite"
    code = "P-WEB01"
    with served(site_dir, store_path) as url, chromium() as driver:
        visit = run_participant(
            driver, url, code, site_config=config, fields={"age": "31"}, reload_after=4,
            screenshots=SHOTS,
        )  # fmt: skip
    assert visit.n_trials == 8 and visit.resumed_at == 4
    assert {"break", "practice-finished", "feedback", "response", "welcome-back"} <= visit.seen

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
        label, how = visit.answers[row.trial]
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
    from perceptual.web.autopilot import chromium, run_participant, site_config

    site_dir, stimuli = site
    downloads = tmp_path / "downloads"
    downloads.mkdir()
    code = "P-WEB02"
    with static_host(site_dir) as url, chromium(download_dir=downloads) as driver:
        visit = run_participant(
            driver, url, code, site_config=site_config(site_dir), fields={"age": "45"},
            reload_after=3,
        )  # fmt: skip
        end = time.monotonic() + 20
        while time.monotonic() < end and not list(downloads.glob("*.json")):
            time.sleep(0.1)
        csv_text = driver.execute_script("return window.avheadJsPsych.data.get().csv()")
    assert visit.resumed_at == 3  # localStorage kept the answers over the reload
    files = list(downloads.glob("*.json"))
    assert len(files) == 1, files
    (tmp_path / "data.csv").write_text(csv_text, "utf-8")
    for name, data in (("json", files[0]), ("csv", tmp_path / "data.csv")):
        store_path = tmp_path / f"imported-{name}.sqlite"
        result = subprocess.run(
            [sys.executable, "-m", "avhead", "experiment", "import", str(data), "--stimuli",
             str(stimuli), "-o", str(store_path)],
            capture_output=True, text=True, cwd=REPO, check=False,
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        assert "1 completed" in result.stdout
        with ResponseStore(store_path, create=False) as store:
            session = store.find_session(code)
            assert session.mode == "online" and session.status == "completed"
            frame = store.to_dataframe()
        assert frame["trial"].tolist() == list(range(8))
        assert [visit.answers[t][0] for t in frame["trial"]] == frame["response"].tolist()
        assert frame["clip_onset_ms"].notna().all()
        responses = load_responses(store_path)
        assert len(responses.trials) == 6  # the main trials
