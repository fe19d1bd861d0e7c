"""The experiment online, end to end: one store holding a lab and an online session, one report.

1. ``avhead experiment web STIMULI -o SITE`` builds the site;
2. a lab session runs in the Qt app (offscreen, participant ``LAB-01``): a simulated observer
   (:mod:`perceptual.observer`) clicks its answers, as in ``benchmarks/experiment_timing.py``;
3. ``avhead experiment serve SITE -o STORE`` serves the site and Debian's Chromium
   (:mod:`perceptual.web.autopilot`) runs participant ``WEB-01`` through it — screening,
   practice, trials by keys and clicks, a page reload after ``--reload-after`` answers —
   answering with an observer of the same model;
4. ``avhead report STORE -o REPORT`` builds one report from both (Table 1, and the clip-onset
   timing of the online session beside the lab's).

Prints a table of the clip onsets per mode and writes ``benchmarks/results/online_session.json``
(paths relative to the repository; load averages and CPU count recorded: this machine is shared).

    AVHEAD_DATA=... QT_QPA_PLATFORM=offscreen python benchmarks/online_session.py \
        --stimuli /path/to/grid-letters-stimuli --work /tmp/online
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def lab_session(stimuli: Path, store_path: Path, *, participant: str, seed: int) -> float:
    """One whole Qt session into ``store_path``, answered by a simulated observer; seconds."""
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    from perceptual.experiment import load_experiment
    from perceptual.gui.app import ensure_application
    from perceptual.gui.screenshots import _wait_until
    from perceptual.gui.window import ExperimentWindow, Timing
    from perceptual.observer import LabelSpace, make_panel
    from perceptual.store import ResponseStore

    ensure_application()
    exp = load_experiment(stimuli)
    store = ResponseStore(store_path)
    window = ExperimentWindow(
        protocol=exp.protocol, stimulus_set=exp.stimulus_set, store=store,
        participant=participant, timing=Timing(fixation_ms=500, feedback_ms=600, iti_ms=400),
        experimenter_screen=False,
    )  # fmt: skip
    window.resize(1280, 720)
    window.show()
    for spec in exp.protocol.participant_fields:
        widget = window.participant_page.inputs[spec.name]
        if spec.kind == "choice":
            widget.setCurrentIndex(1)
        else:
            widget.setText("30" if spec.kind == "int" else "x")
    window.participant_page.start.click()
    observer = make_panel(2, seed=seed)[0]
    space = LabelSpace.from_response_set(exp.protocol.response)
    start = time.perf_counter()
    while window.session is not None and not window.session.finished:
        if window.phase in ("instructions", "practice_done", "break"):
            window.message.default_action()
            continue
        if not _wait_until(lambda: window.phase == "response", 30.0):
            raise RuntimeError(f"no response screen (phase {window.phase})")
        _wait_until(lambda: False, 0.3)
        label, _ = observer.respond(window.session.current, space)
        QTest.mouseClick(window.response_page.grid.buttons[label], Qt.MouseButton.LeftButton)
        _wait_until(lambda: window.phase not in ("feedback", "iti"), 10.0)
    window.close()
    store.close()
    return time.perf_counter() - start


def online_session(site: Path, store_path: Path, *, participant: str, seed: int,
                   reload_after: int, screenshots: Path | None) -> tuple[float, dict]:  # fmt: skip
    """One whole browser session through ``avhead experiment serve``; (seconds, visit summary)."""
    from perceptual.observer import LabelSpace, make_panel
    from perceptual.protocol import parse_protocol
    from perceptual.trials import ClipSpec, plan_session
    from perceptual.web.autopilot import chromium, run_participant, site_config

    config = site_config(site)
    manifest = json.loads((site / "server" / "manifest.json").read_text("utf-8"))
    protocol = parse_protocol(manifest["protocol"]["text"])
    plan = plan_session(protocol, [ClipSpec.from_clip(c) for c in manifest["clips"]], participant)
    observer = make_panel(2, seed=seed)[1]
    space = LabelSpace.from_response_set(protocol.response)

    def answer(trial: dict) -> str:
        return observer.respond(plan[trial["index"]], space)[0]

    fields = {}
    for spec in protocol.participant_fields:
        fields[spec.name] = spec.choices[0] if spec.kind == "choice" else "30"
    proc = subprocess.Popen(
        [sys.executable, "-m", "avhead", "experiment", "serve", str(site), "-o", str(store_path),
         "--port", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip
    try:
        line = proc.stdout.readline()
        url = re.search(r"at (http://127\.0\.0\.1:\d+/)", line).group(1)
        start = time.perf_counter()
        with chromium() as driver:
            visit = run_participant(
                driver, url, participant, site_config=config, fields=fields, answer=answer,
                reload_after=reload_after, screenshots=screenshots, timeout=120,
            )  # fmt: skip
        elapsed = time.perf_counter() - start
    finally:
        proc.terminate()
        proc.wait(timeout=20)
    return elapsed, {"trials": visit.n_trials, "resumed_at": visit.resumed_at,
                     "screens": sorted(visit.seen)}  # fmt: skip


def quantiles(values) -> dict:
    v = np.asarray(values, float)
    if not v.size:
        return {"n": 0}
    return {"n": int(v.size), "min": float(v.min()), "median": float(np.median(v)),
            "p90": float(np.percentile(v, 90)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}  # fmt: skip


def rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return path.name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stimuli", type=Path, required=True, help="stimulus set")
    parser.add_argument("--work", type=Path, required=True, help="folder for site, store, report")
    parser.add_argument("--reload-after", type=int, default=60)
    parser.add_argument("--no-lab", action="store_true", help="skip the Qt lab session")
    parser.add_argument("--screenshots", type=Path, help="save every screen here (1280x720)")
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks/results/online_session.json"
    )
    args = parser.parse_args()

    from perceptual.store import read_responses
    from perceptual.web.site import build_site

    work = args.work
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    site = build_site(args.stimuli, work / "site")
    build_s = time.perf_counter() - t0
    store = work / "responses.sqlite"
    lab_s = None if args.no_lab else lab_session(args.stimuli, store, participant="LAB-01", seed=3)
    online_s, visit = online_session(
        site, store, participant="WEB-01", seed=3, reload_after=args.reload_after,
        screenshots=args.screenshots,
    )  # fmt: skip
    report = subprocess.run(
        [sys.executable, "-m", "avhead", "report", str(store), "-o", str(work / "report")],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )  # fmt: skip
    if report.returncode != 0:
        raise SystemExit(f"avhead report failed: {report.stderr.strip()}")
    frame = read_responses(store)
    result = {
        "stimuli": rel(args.stimuli),
        "site_build_s": round(build_s, 2),
        "lab_session_s": None if lab_s is None else round(lab_s, 1),
        "online_session_s": round(online_s, 1),
        "online": visit,
        "trials_per_mode": frame.groupby("mode").size().to_dict(),
        "sessions": dict(zip(frame["participant"], frame["mode"], strict=True)),
        "clip_onset_ms": {
            mode: quantiles(g["clip_onset_ms"].dropna()) for mode, g in frame.groupby("mode")
        },
        "report_timing_csv": (work / "report" / "timing.csv").read_text("utf-8"),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpu_count": os.cpu_count(),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.platform()}",
    }
    print(f"site built in {build_s:.1f} s; lab session {lab_s and round(lab_s)} s; online "
          f"session {online_s:.0f} s (reload after {args.reload_after}, resumed at "
          f"{visit['resumed_at']}); load average {load_before[0]:.2f} -> "
          f"{result['load_average_after'][0]:.2f}, {os.cpu_count()} CPUs")  # fmt: skip
    print(f"{'clip onset (ms)':16s} {'n':>4s} {'min':>8s} {'median':>8s} {'p90':>8s} {'p99':>8s} "
          f"{'max':>8s}")  # fmt: skip
    for mode, q in result["clip_onset_ms"].items():
        if q["n"]:
            print(f"{mode:16s} {q['n']:4d} {q['min']:8.2f} {q['median']:8.2f} {q['p90']:8.2f} "
                  f"{q['p99']:8.2f} {q['max']:8.2f}")  # fmt: skip
    print(report.stdout.strip().splitlines()[-1] if report.stdout.strip() else "")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=1) + "\n", "utf-8")


if __name__ == "__main__":
    main()
