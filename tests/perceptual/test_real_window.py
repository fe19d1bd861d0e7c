"""The experiment in a real X11 window (Xvfb) with sound through a private PulseAudio sink.

The session runs in a child process (the test's own Qt application is offscreen; Qt has one
platform per process): practice, trials, a break, closing the window, a resume and the end.
Every clip is a sync-test clip (a white frame and a click at the same instant), and every
trial's clip onset and audio-video offset are measured from a recording of the sink's monitor.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.perceptual.experiment_helpers import make_stimulus_set

pytestmark = [pytest.mark.gui, pytest.mark.slow]

DRIVER = Path(__file__).with_name("real_window_driver.py")
ROOT = Path(__file__).resolve().parents[2]


def _sync_writer(path, n, **_kw):
    from perceptual.synctest import write_sync_clip

    write_sync_clip(path, fps=25, seconds=0.48, flash_s=0.12 + 0.04 * (n % 3))


@pytest.fixture(scope="module")
def sync_set(tmp_path_factory):
    root = tmp_path_factory.mktemp("realwin")
    folder, _protocol = make_stimulus_set(
        root / "set",
        rows=("b", "d"),
        columns=("a", "i"),
        conditions=("audio_only", "natural"),
        snrs=(-10.0,),
        practice=2,
        break_every=3,
        clip_writer=_sync_writer,
    )
    return folder


def test_a_whole_session_in_a_real_window_with_measured_sound(sync_set, tmp_path, real_env):
    from perceptual.store import ResponseStore

    store_path, out = tmp_path / "r.sqlite", tmp_path / "run.json"
    done = subprocess.run(
        [sys.executable, str(DRIVER), str(sync_set), str(store_path), str(out)],
        env=real_env, cwd=ROOT, capture_output=True, text=True,
        timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(out.read_text())
    assert result["platform"] == "xcb"  # a real X11 window, not offscreen
    assert result["device"]["name"] == "Null Output" and result["device"]["id"] == "avnull"
    assert result["device"]["latency_ms"] > 0
    seen = result["seen"]
    # Screens without traps.
    assert "“John Smith” is not a pseudonymous code" in seen["name_error"]
    assert seen["error_after_fix"] == ""
    assert seen["after_close"] == "confirm" and seen["visible_after_close"]
    command = f"avhead experiment run {sync_set} -o {store_path} --participant P07 --resume"
    assert command in seen["interrupted"] and seen["exit_code"] == 3
    assert seen["resume_title"].startswith("Continue P07 — trial 5 of 8")
    assert seen["welcome"] == "Welcome back"
    assert "8 of 8 trials answered, after 2 practice trials" in seen["end"]
    assert "It was “" in seen["feedback"] or "it was “" in seen["feedback"]

    with ResponseStore(store_path, create=False) as store:
        frame = store.to_dataframe()
        session = store.find_session("P07")
        presentation = store.presentation(session.session)
        kinds = [k for _, k, _ in store.events(session.session)]
    assert session.status == "completed" and len(frame) == 10
    for kind in ("level_check", "break", "interrupt", "resume", "complete"):
        assert kind in kinds, kind
    # Measured through the monitor, for every trial: not null, and the stored values are the
    # monitor's (the clip's own sound found in the recording). No timing target is asserted here
    # (a shared CI machine stalls); benchmarks/experiment_sync.py measures the distribution.
    assert frame["av_offset_ms"].notna().all() and frame["clip_onset_ms"].notna().all()
    meter = result["meter"]
    assert len(meter) == 10 and all(m["correlation"] > 0.9 for m in meter)
    stored = sorted(round(v, 6) for v in frame["av_offset_ms"])
    assert stored == sorted(round(m["av_offset_ms"], 6) for m in meter)
    assert (frame["av_offset_ms"].abs() < 480).all()  # the click found is this clip's (0.48 s)
    assert presentation["audio"]["name"] == "Null Output"
    assert presentation["audio"]["silent"] is False
    assert "pulseaudio" in presentation["audio"]["backend"]
    assert presentation["level"] == {
        "calibrated": True, "db_spl": 65.5, "weighting": "A", "noise_file": "reference/noise.wav",
        "noise_level_dbfs": -26.0, "noise_played_s": presentation["level"]["noise_played_s"],
    }  # fmt: skip
    assert presentation["level"]["noise_played_s"] > 0


def test_synctest_plays_flash_and_click_clips_and_measures_them(tmp_path, real_env):
    out = tmp_path / "synctest.json"
    done = subprocess.run(
        [sys.executable, "-m", "avhead", "experiment", "synctest", "--clips", "4",
         "--gap-ms", "100", "--record-monitor", "avnull.monitor", "-o", str(out)],
        env=real_env, cwd=ROOT, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert "4 of 4 sync-test clips played through Null Output" in done.stdout
    result = json.loads(out.read_text())
    assert result["complete"] and result["monitor"]["n"] == 4
    for clip in result["clips"]:
        assert clip["measured_by"] == "monitor"
        assert clip["av_offset_ms"] is not None and clip["clip_onset_ms"] >= 0
    bad = subprocess.run(
        [sys.executable, "-m", "avhead", "experiment", "synctest", "--clips", "0"],
        env=real_env, cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and len(lines) == 1
    assert lines[0].startswith("avhead: error: --clips must be >= 1")
