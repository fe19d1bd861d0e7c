"""Screenshots of every screen of the experiment in a real X11 window, with real sound.

Starts an Xvfb server (1920x1080) and a private PulseAudio daemon with a null sink, then runs the
real-window driver of the test suite (``tests/perceptual/real_window_driver.py``: experimenter
screen with the calibration noise and the level entry, a silent variant, participant form with a
refused name, instructions, a trial, practice feedback, practice done, response grid, break,
the close confirmation, the saved-session screen, the resume screen, welcome back, the end) once
per window size, saving ``experiment-<screen>-<W>x<H>.png``::

    AVHEAD_DATA=../shared/data python benchmarks/experiment_demo_set.py /tmp/demo \\
        --conditions natural --practice 2 --break-every 6
    python benchmarks/experiment_screens.py /tmp/demo -o docs/images --sizes 1280x720 1920x1080
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DRIVER = ROOT / "tests" / "perceptual" / "real_window_driver.py"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("stimuli")
    parser.add_argument("-o", "--output", default=str(ROOT / "docs" / "images"))
    parser.add_argument("--sizes", nargs="+", default=["1280x720", "1920x1080"])
    args = parser.parse_args(argv)

    from benchmarks.experiment_sync import _start_xvfb
    from perceptual.pulse import PrivatePulse

    xvfb, display = _start_xvfb()
    Path(args.output).mkdir(parents=True, exist_ok=True)
    try:
        with PrivatePulse() as pulse, tempfile.TemporaryDirectory() as tmp:
            env = {**os.environ, **pulse.env, "DISPLAY": display, "QT_QPA_PLATFORM": "xcb"}
            env.update(PYTHONPATH=str(ROOT), QT_LOGGING_RULES="qt.multimedia.*=false")
            for size in args.sizes:
                store, out = Path(tmp) / f"{size}.sqlite", Path(tmp) / f"{size}.json"
                done = subprocess.run(
                    [sys.executable, str(DRIVER), args.stimuli, str(store), str(out),
                     "--size", size, "--screenshots", args.output],
                    env=env, capture_output=True, text=True, cwd=ROOT,
                )  # fmt: skip
                if done.returncode != 0:
                    print(done.stderr[-3000:], file=sys.stderr)
                    return 1
                result = json.loads(out.read_text())
                offsets = [m.get("av_offset_ms") for m in result["meter"]]
                print(f"{size}: {len(result['screenshots'])} screens, window {result['window']} "
                      f"on screen {result['screen']}; {len(offsets)} trials measured")  # fmt: skip
                for name in result["screenshots"]:
                    print(f"  {Path(args.output) / name}")
    finally:
        xvfb.terminate()
        xvfb.wait(5)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
