"""Benchmark: clip onset, audio-video offset and click-to-durable latency of the experiment GUI.

Runs a whole session of the real :class:`~perceptual.gui.window.ExperimentWindow` offscreen on a
demo stimulus set with the paper's 27-syllable grid (see ``experiment_demo_set.py``): a
simulated participant clicks a response button ``--response-ms`` after the grid appears. For
every trial it records

- the clip onset (ms from the trial onset, i.e. the start of the clip after the fixation, to
  its first painted frame), as stored in the response store;
- the audio-video offset as stored (see ``perceptual/gui/player.py`` for its definition);
- the time a clip had to wait for loading at its onset (0 when it was preloaded in time);
- click -> durable: from the synthetic mouse click (press and release) to the return of the
  commit of its response (WAL + synchronous=FULL), and the commit alone.

As the floor under the commit time it also measures, in the same run and the same directory,
the disk's own latency: ``--disk-syncs`` small writes to a preallocated file, each followed by
``fdatasync``, 10 ms apart (what one durable response needs at least, without SQLite).

Prints a table and writes ``benchmarks/results/experiment_timing.json``. Run with ``nice``;
figures measured while other jobs share the machine are pessimistic::

    QT_QPA_PLATFORM=offscreen AVHEAD_DATA=../shared/data \\
        nice -n 10 python benchmarks/experiment_timing.py [--stimuli DIR] [--no-preload]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: The issue's targets: clip onset after trial onset, and click to durable response.
ONSET_TARGET_MS = 100.0
DURABLE_TARGET_MS = 20.0


def _quantiles(values: list[float]) -> dict[str, float]:
    values = sorted(v for v in values if v is not None)
    if not values:
        return {"n": 0}

    def q(p: float) -> float:
        k = (len(values) - 1) * p
        lo, hi = int(k), min(int(k) + 1, len(values) - 1)
        return values[lo] + (values[hi] - values[lo]) * (k - lo)

    return {
        "n": len(values),
        "min": values[0],
        "median": statistics.median(values),
        "mean": statistics.fmean(values),
        "p90": q(0.90),
        "p99": q(0.99),
        "max": values[-1],
    }


def disk_sync_ms(directory: Path, n: int) -> list[float]:
    """Latency (ms) of ``n`` 600-byte writes, each made durable by ``fdatasync``, 10 ms apart."""
    path = directory / "fdatasync.bin"
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC)
    try:
        os.posix_fallocate(fd, 0, n * 4096)
        os.fsync(fd)
        out = []
        for i in range(n):
            t0 = time.perf_counter()
            os.pwrite(fd, b"r" * 600, i * 4096)
            os.fdatasync(fd)
            out.append((time.perf_counter() - t0) * 1000.0)
            time.sleep(0.01)
        return out
    finally:
        os.close(fd)
        path.unlink()


def run(
    stimuli: Path, protocol: Path | None, *, response_ms: int, preload: bool, limit: int,
    disk_syncs: int,
):  # fmt: skip
    from PySide6.QtCore import Qt
    from PySide6.QtTest import QTest

    from perceptual.experiment import load_experiment
    from perceptual.gui.app import ensure_application
    from perceptual.gui.screenshots import _wait_until
    from perceptual.gui.window import ExperimentWindow, Timing
    from perceptual.observer import LabelSpace, make_panel
    from perceptual.store import ResponseStore

    ensure_application()
    exp = load_experiment(stimuli, protocol)
    tmp = tempfile.TemporaryDirectory()
    store = ResponseStore(Path(tmp.name) / "bench.sqlite")
    window = ExperimentWindow(
        protocol=exp.protocol,
        stimulus_set=exp.stimulus_set,
        store=store,
        participant="BENCH",
        timing=Timing(fixation_ms=500, feedback_ms=600, iti_ms=400),
        experimenter_screen=False,
    )
    if not preload:
        window.player.preload = lambda path: None  # every clip loads at its onset
    window.resize(1280, 720)
    window.show()
    for spec in exp.protocol.participant_fields:
        widget = window.participant_page.inputs[spec.name]
        if spec.kind == "choice":
            widget.setCurrentIndex(1)
        else:
            widget.setText("30" if spec.kind == "int" else "x")
    window.participant_page.start.click()
    (observer,) = make_panel(1, seed=1)
    space = LabelSpace.from_response_set(exp.protocol.response)
    click_ms: list[float] = []
    durable_at: list[float] = []
    n = 0
    timed_session = None
    t_start = time.perf_counter()
    while window.session is not None and not window.session.finished and n < limit:
        if window.phase in ("instructions", "practice_done", "break"):
            window.message.default_action()
            continue
        if not _wait_until(lambda: window.phase == "response", 30.0):
            raise RuntimeError(f"no response screen (phase {window.phase})")
        _wait_until(lambda: False, response_ms / 1000.0)
        if timed_session is not window.session:  # note when each response's commit returns
            timed_session = window.session
            record = timed_session.record

            def timed(*a, _record=record, **k):
                stored = _record(*a, **k)
                durable_at.append(time.perf_counter())
                return stored

            timed_session.record = timed
        trial = window.session.current
        label, _ = observer.respond(trial, space)
        button = window.response_page.grid.buttons[label]
        before = len(window.session.commit_ms)
        t0 = time.perf_counter()
        QTest.mouseClick(button, Qt.MouseButton.LeftButton)
        if len(window.session.commit_ms) != before + 1:
            raise RuntimeError("the click did not store a response")
        click_ms.append((durable_at[-1] - t0) * 1000.0)
        n += 1
        _wait_until(lambda: window.phase not in ("feedback", "iti"), 10.0)
    elapsed = time.perf_counter() - t_start
    disk_ms = disk_sync_ms(Path(tmp.name), disk_syncs) if disk_syncs else []
    frame = store.to_dataframe()
    commit_ms = list(window.session.commit_ms)
    loads = [r.load_wait_ms for r in window.reports]
    window.close()
    store.close()
    tmp.cleanup()
    return {
        "trials": n,
        "elapsed_s": elapsed,
        "clip_onset_ms": _quantiles(list(frame["clip_onset_ms"].dropna())),
        "clip_onset_all_ms": [round(x, 2) for x in frame["clip_onset_ms"].dropna()],
        "av_offset_ms": _quantiles(list(frame["av_offset_ms"].dropna())),
        "load_wait_ms": _quantiles(loads),
        "click_to_durable_ms": _quantiles(click_ms),
        "click_to_durable_all_ms": [round(x, 2) for x in click_ms],
        "commit_ms": _quantiles(commit_ms),
        "disk_fdatasync_ms": _quantiles(disk_ms),
        "disk_fdatasync_over_20ms": sum(x > DURABLE_TARGET_MS for x in disk_ms),
        "onset_over_100ms": int((frame["clip_onset_ms"] > ONSET_TARGET_MS).sum()),
        "click_over_20ms": sum(x > DURABLE_TARGET_MS for x in click_ms),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stimuli", type=Path, help="stimulus set (default: build the demo set)")
    parser.add_argument("--protocol", type=Path)
    parser.add_argument("--response-ms", type=int, default=300)
    parser.add_argument("--no-preload", action="store_true")
    parser.add_argument("--limit", type=int, default=10_000, help="at most this many trials")
    parser.add_argument(
        "--disk-syncs", type=int, default=2000, help="fdatasyncs in the disk baseline (0: none)"
    )
    parser.add_argument(
        "--output", type=Path, default=ROOT / "benchmarks/results/experiment_timing.json"
    )
    args = parser.parse_args()
    build_dir = None
    if args.stimuli is None:
        from benchmarks.experiment_demo_set import build

        build_dir = tempfile.TemporaryDirectory()
        args.stimuli, args.protocol = build(
            Path(build_dir.name) / "set",
            conditions=("audio_only", "natural", "synthetic_audio", "synthetic_true"),
        )
    load_before = os.getloadavg()
    result = run(
        args.stimuli, args.protocol, response_ms=args.response_ms,
        preload=not args.no_preload, limit=args.limit, disk_syncs=args.disk_syncs,
    )  # fmt: skip
    result["preload"] = not args.no_preload
    result["load_average_before"] = load_before
    result["load_average_after"] = os.getloadavg()
    result["machine"] = f"{platform.machine()} {os.cpu_count()} cores, {platform.platform()}"
    result["qt_platform"] = os.environ.get("QT_QPA_PLATFORM", "")
    rows = [
        ("clip onset (ms)", result["clip_onset_ms"]),
        ("audio-video offset (ms)", result["av_offset_ms"]),
        ("load wait at onset (ms)", result["load_wait_ms"]),
        ("click -> durable (ms)", result["click_to_durable_ms"]),
        ("commit only (ms)", result["commit_ms"]),
        ("disk fdatasync alone (ms)", result["disk_fdatasync_ms"]),
    ]
    after = result["load_average_after"][0]
    print(f"{result['trials']} trials in {result['elapsed_s']:.0f} s, preload={result['preload']}, "
          f"load average {load_before[0]:.2f} -> {after:.2f}")  # fmt: skip
    print(f"{'':26s} {'n':>4s} {'min':>8s} {'median':>8s} {'p90':>8s} {'p99':>8s} {'max':>8s}")
    for name, q in rows:
        if q.get("n"):
            print(f"{name:26s} {q['n']:4d} {q['min']:8.2f} {q['median']:8.2f} {q['p90']:8.2f} "
                  f"{q['p99']:8.2f} {q['max']:8.2f}")  # fmt: skip
    late, slow = result["onset_over_100ms"], result["click_over_20ms"]
    disk = result["disk_fdatasync_ms"].get("n", 0)
    print(f"onsets > 100 ms: {late}; clicks > 20 ms: {slow} of {result['trials']}; "
          f"bare fdatasyncs > 20 ms: {result['disk_fdatasync_over_20ms']} of {disk}")  # fmt: skip
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print(f"-> {args.output}")
    if build_dir is not None:
        build_dir.cleanup()


if __name__ == "__main__":
    main()
