"""Benchmark: audio-video offset and clip onset of the experiment's player, measured through a
real audio server.

Starts a private PulseAudio daemon with a null sink and (unless ``--display`` is given) an Xvfb
X server, then runs ``avhead experiment synctest --clips N --record-monitor`` in a real X11 window:
N flash-and-click clips (a white frame and a click at the same instant, three flash positions)
through the same :class:`~perceptual.gui.player.ClipPlayer` as the trials, while ``parec``
records the sink's monitor. Per clip:

- **measured offset** (picture − sound, ms; :mod:`perceptual.presentation`): the video's origin
  (paint time − frame timestamp, median over the clip's frames) minus the instant the clip's own
  audio track started in the monitor recording (cross-correlation);
- **clip onset**: the later of the two origins, from the call that starts the clip;
- **Qt-clock estimate** (the peer, same clips, same run): the offset the player estimates from
  Qt's media clock alone (``positionChanged``), which is what the store held before.

Targets (issue 12): median |offset| <= 20 ms, max |offset| <= 40 ms, clip onset p99 <= 100 ms.
The load average and the disk's busy time (``/proc/diskstats``) during the run are recorded:
they are noisy on a shared machine. Prints a table and writes
``benchmarks/results/experiment_sync.json``::

    python benchmarks/experiment_sync.py [--clips 120] [--fps 25] [--display :0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TARGETS = {"median_abs_offset_ms": 20.0, "max_abs_offset_ms": 40.0, "onset_p99_ms": 100.0}


def _q(values, p):
    values = sorted(values)
    k = (len(values) - 1) * p
    lo, hi = int(k), min(int(k) + 1, len(values) - 1)
    return values[lo] + (values[hi] - values[lo]) * (k - lo)


def _stats(values):
    values = [float(v) for v in values if v is not None]
    if not values:
        return {"n": 0}
    return {
        "n": len(values),
        "min": min(values),
        "median": _q(values, 0.5),
        "p90": _q(values, 0.9),
        "p99": _q(values, 0.99),
        "max": max(values),
    }


def _disk_ticks() -> int:
    """Milliseconds the block devices were busy (sum of io_ticks over whole disks)."""
    total = 0
    try:
        for line in Path("/proc/diskstats").read_text().splitlines():
            f = line.split()
            if len(f) > 12 and not f[2].startswith(("loop", "ram")) and not f[2][-1].isdigit():
                total += int(f[12])
    except OSError:
        return 0
    return total


def _start_xvfb():
    read, write = os.pipe()
    proc = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1920x1080x24", "-nolisten", "tcp"],
        pass_fds=(write,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    os.close(write)
    with os.fdopen(read) as pipe:
        number = pipe.readline().strip()
    if not number:
        proc.kill()
        raise SystemExit("Xvfb did not start")
    return proc, f":{number}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clips", type=int, default=120)
    parser.add_argument("--fps", type=int, default=25)
    parser.add_argument("--gap-ms", type=int, default=300)
    parser.add_argument("--display", help="use this X display instead of starting Xvfb")
    parser.add_argument(
        "-o", "--output", default=str(ROOT / "benchmarks/results/experiment_sync.json")
    )
    args = parser.parse_args(argv)

    from perceptual.pulse import PrivatePulse

    xvfb = None
    display = args.display
    if display is None:
        xvfb, display = _start_xvfb()
    load_before = os.getloadavg()
    disk_before, t0 = _disk_ticks(), time.monotonic()
    try:
        with PrivatePulse() as pulse, tempfile.TemporaryDirectory() as tmp:
            env = {**os.environ, **pulse.env, "DISPLAY": display, "QT_QPA_PLATFORM": "xcb"}
            env.pop("WAYLAND_DISPLAY", None)
            out = Path(tmp) / "synctest.json"
            cmd = [sys.executable, "-m", "avhead", "-q", "experiment", "synctest",
                   "--clips", str(args.clips), "--fps", str(args.fps), "--gap-ms",
                   str(args.gap_ms), "--record-monitor", pulse.monitor, "-o", str(out)]  # fmt: skip
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            if done.returncode != 0:
                print(done.stderr[-2000:], file=sys.stderr)
                return 1
            run = json.loads(out.read_text())
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(5)
    wall = time.monotonic() - t0
    disk_busy = (_disk_ticks() - disk_before) / (wall * 1000.0)
    load_after = os.getloadavg()

    clips = run["clips"]
    monitor = [c for c in clips if c["measured_by"] == "monitor"]
    av = [c["av_offset_ms"] for c in monitor]
    onset = [c["clip_onset_ms"] for c in monitor]
    # The peer: the player's own estimate from Qt's media clock, for the same clips.
    qt = [m.get("qt_av_offset_ms") for m in run.get("monitor_log", [])] or []
    result = {
        "clips": args.clips,
        "fps": args.fps,
        "measured": len(monitor),
        "device": run["device"],
        "offset_ms": _stats(av),
        "abs_offset_ms": _stats([abs(v) for v in av]),
        "clip_onset_ms": _stats(onset),
        "qt_clock_offset_ms": _stats(qt),
        "targets": TARGETS,
        "meets_targets": bool(
            av
            and _stats([abs(v) for v in av])["median"] <= TARGETS["median_abs_offset_ms"]
            and max(abs(v) for v in av) <= TARGETS["max_abs_offset_ms"]
            and _stats(onset)["p99"] <= TARGETS["onset_p99_ms"]
        ),
        "load_average_before": load_before,
        "load_average_after": load_after,
        "disk_busy_fraction": round(disk_busy, 4),
        "cpu_count": os.cpu_count(),
        "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.platform()}",
        "wall_s": round(wall, 1),
        "convention": "offset = picture time - sound time (positive: the sound leads)",
        "per_clip": [{k: c[k] for k in ("clip", "av_offset_ms", "clip_onset_ms")} for c in monitor],
    }
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")

    device = run["device"]["name"]
    print(f"{len(monitor)} of {args.clips} flash-and-click clips at {args.fps} fps measured "
          f"through {device} (PulseAudio null sink, parec on its monitor)")  # fmt: skip
    print(f"load average {load_before[0]:.2f} -> {load_after[0]:.2f} on {os.cpu_count()} CPUs; "
          f"disk busy {disk_busy:.1%} of the {wall:.0f} s run")  # fmt: skip
    print("| ms | n | min | median | p90 | p99 | max |")
    print("|---|---|---|---|---|---|---|")
    for name, s in (
        ("A/V offset, picture − sound (monitor)", result["offset_ms"]),
        ("\\|A/V offset\\| (monitor)", result["abs_offset_ms"]),
        ("clip onset after trial onset", result["clip_onset_ms"]),
        ("A/V offset, Qt-clock estimate (peer)", result["qt_clock_offset_ms"]),
    ):
        if s.get("n"):
            print(f"| {name} | {s['n']} | {s['min']:.1f} | {s['median']:.1f} | {s['p90']:.1f} "
                  f"| {s['p99']:.1f} | {s['max']:.1f} |")  # fmt: skip
    print(f"targets (median |offset| <= 20, max <= 40, onset p99 <= 100 ms): "
          f"{'met' if result['meets_targets'] else 'NOT met'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
