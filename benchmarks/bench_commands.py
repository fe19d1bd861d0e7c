"""What a user waits for: the real ``avhead`` commands, each timed as a fresh process.

    python benchmarks/bench_commands.py --demo DEMO [--runs 5] [--base BASE] [--only NAMES]
                                        [--json OUT]

``DEMO`` is the output folder of ``avhead demo`` (the README's N=28 M=5 t_c=3 model
``model.avhmm``, the grid-letters stimulus set ``stimuli/`` and the 20 simulated participants'
``responses.sqlite``). A ~3 s sentence is spoken by espeak-ng into a temporary WAV. Every
command runs through ``subprocess`` as the user would type it (``python -m avhead ...``, a new
interpreter each time), ``--runs`` times; the table gives the best and the median wall time
and the median CPU time (user + system of the process and all its threads: on a loaded machine
the wall time grows with the load, the CPU time much less) beside the in-process figure of the
same work (measured here in one warm process, after a
warm-up run) and the target:

- ``avhead --help`` (target <= 0.3 s);
- ``invert`` of the sentence (target <= 1.0 s);
- ``animate`` of the sentence at 640x480 with lee-perry-smith (<= 4 s) and ict-facekit (<= 5 s);
- ``stimuli build`` of the grid-letters set (protocols/grid-letters.toml, 220 clips) and
  ``report`` of the 20 participants: faster than the base version when ``--base`` is given;
- ``experiment run`` from the command to its first painted screen (offscreen Qt; target
  <= 2 s): the GUI saves that screen and quits when ``AVHEAD_FIRST_SCREEN`` is set, and the
  time is taken when its ``first screen painted`` line arrives on stderr.

``--base`` is another checkout of avhead with its own ``.venv`` (e.g. the current main): the
same commands run with its interpreter in the same session, alternating with this one's, so
that both see the same machine load (its ``experiment run`` has no first-screen hook and is
not timed). The output files of both are compared: the CSV of ``invert`` and the mp4 of
``animate`` should be byte-identical (the renderer now draws the parts in a fixed order; the
base's ict-facekit frames change from one process to the next, see docs/heads.md).

The frames of the rectangle renderer are also compared in one process with pyrender's own
full-frame read of the same frames (``frames_identical``).

The machine is shared: the 1-minute load average before and after each run is recorded with
every figure. Prints a table and writes JSON (default ``benchmarks/results/bench_commands.json``;
paths in it are relative to the repository or to the demo folder).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SENTENCE = "Place the blue box at the left side of the table now."
HEADS = ("lee-perry-smith", "ict-facekit")
TARGETS = {  # median wall seconds of a fresh process
    "--help": 0.3,
    "invert": 1.0,
    "animate lee-perry-smith": 4.0,
    "animate ict-facekit": 5.0,
    "experiment run (first screen)": 2.0,
}
ENV = {
    "QT_QPA_PLATFORM": "offscreen",
    "PYOPENGL_PLATFORM": "egl",
    "MPLBACKEND": "Agg",
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
}


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def speak(folder: Path) -> tuple[Path, float]:
    """The sentence, spoken by espeak-ng: (WAV, seconds)."""
    import soundfile as sf

    wav = folder / "speech.wav"
    try:
        subprocess.run(["espeak-ng", "-w", str(wav), SENTENCE], check=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        sys.exit(f"bench_commands: espeak-ng is needed to speak the test sentence ({exc})")
    info = sf.info(str(wav))
    return wav, info.frames / info.samplerate


def report_command(python: str) -> list[str]:
    """``report`` or, where responses and model reports are sub-commands, ``report responses``."""
    env = {**os.environ, **ENV}
    proc = subprocess.run(
        [python, "-m", "avhead", "report", "--help"],
        capture_output=True,
        text=True,
        env=env,
        cwd=tempfile.gettempdir(),  # not a checkout (see Command.run)
    )
    sub = "{responses,model}" in proc.stdout or "'responses'" in proc.stdout
    return ["report", "responses"] if sub else ["report"]


class Command:
    """One command line, run fresh each time; ``until`` ends the timing at a stderr line."""

    def __init__(self, name, args, *, outputs=(), until=None, fresh=(), env=None):
        self.name, self.args, self.outputs, self.until = name, list(args), list(outputs), until
        self.fresh = list(fresh)  # paths removed before each run (outputs, stores)
        self.env = env or {}

    def run(self, python: str, cwd: Path) -> dict:
        """One fresh run in ``cwd`` (not a checkout: ``python -m`` puts the working folder first
        on ``sys.path``, so a checkout there would be imported instead of the engine's own)."""
        for path in self.fresh:
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
            for extra in path.parent.glob(path.name + "-*"):  # SQLite -wal / -shm
                extra.unlink()
        env = {**os.environ, **ENV, **self.env}
        load = os.getloadavg()[0]
        cmd = [python, "-m", "avhead", *map(str, self.args)]
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        tic = time.perf_counter()
        if self.until is None:
            proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
            wall = time.perf_counter() - tic
            code, err = proc.returncode, proc.stderr
        else:
            proc = subprocess.Popen(
                cmd, cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
            )
            wall, lines = None, []
            for line in proc.stderr:
                lines.append(line)
                if wall is None and self.until in line:
                    wall = time.perf_counter() - tic
            code, err = proc.wait(), "".join(lines)
            if wall is None:
                code = code or 1
        if code != 0:
            tail = " | ".join(err.strip().splitlines()[-3:])
            raise RuntimeError(f"{self.name}: exit code {code}: {tail}")
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - usage.ru_utime) + (after.ru_stime - usage.ru_stime)
        return {
            "wall_s": wall,
            "cpu_s": cpu,  # user + system of the whole process (all its threads, to its exit)
            "load_before": load,
            "load_after": os.getloadavg()[0],
        }


def summarise(runs: list[dict]) -> dict:
    walls = [r["wall_s"] for r in runs]
    cpus = [r["cpu_s"] for r in runs]
    loads = [r["load_before"] for r in runs] + [r["load_after"] for r in runs]
    return {
        "best_s": min(walls),
        "median_s": statistics.median(walls),
        "runs_s": walls,
        "cpu_median_s": statistics.median(cpus),
        "cpu_runs_s": cpus,
        "load_min": min(loads),
        "load_max": max(loads),
        "load_mean": statistics.fmean(loads),
    }


# --------------------------------------------------------------------------- in process
def in_process(wav: Path, model_path: Path, folder: Path, runs: int) -> dict:
    """The same invert and animate work in one warm process (best of ``runs``)."""
    from avhead.face.animation import get_rig, write_talking_head
    from avhead.features import load_audio
    from avhead.model import load_model

    model = load_model(model_path)
    y, sr = load_audio(wav)
    out = {}

    def best(fn):
        fn()  # warm-up
        times = []
        for _ in range(runs):
            tic = time.perf_counter()
            fn()
            times.append(time.perf_counter() - tic)
        return {"best_s": min(times), "median_s": statistics.median(times)}

    out["invert"] = best(lambda: model.visual_from_audio(y, sample_rate=sr, fps=model.fps))
    params = model.visual_from_audio(y, sample_rate=sr, fps=model.fps)
    for head in HEADS:
        rig = get_rig(head)
        out[f"animate {head}"] = best(
            lambda rig=rig: write_talking_head(
                folder / "inproc.mp4",
                params,
                names=tuple(model.visual_names),
                rig=rig,
                fps=model.fps,
                size=(640, 480),
                audio=y,
                sample_rate=sr,
            )
        )
    return out


def frames_identical(wav: Path, model_path: Path) -> dict:
    """render_sequence's frames vs pyrender's own full-frame read, in one process."""
    import numpy as np

    from avhead.face.animation import TalkingHead, get_rig
    from avhead.features import load_audio
    from avhead.model import load_model

    model = load_model(model_path)
    y, sr = load_audio(wav)
    params = model.visual_from_audio(y, sample_rate=sr, fps=model.fps)
    result = {}
    for head in HEADS:
        rig = get_rig(head)
        with TalkingHead(rig, size=(640, 480)) as talking:
            fast = list(talking.frames(params))
            renderer = talking.renderer
            gl = renderer._renderer._renderer
            del gl._read_main_framebuffer  # pyrender's own read (colour and depth) again
            from OpenGL import GL

            renderer._renderer._platform.make_current()
            GL.glDisable(GL.GL_SCISSOR_TEST)  # whole frames
            basis = rig.unit_basis(list(talking.names))
            full = []
            for row in params:
                renderer._update_buffers(rig.rest + rig.operator @ (basis @ row))
                color, _depth = renderer._renderer.render(renderer.scene)
                full.append(np.ascontiguousarray(color[:, :, :3]))
        diff = max(
            int(np.abs(a.astype(int) - b.astype(int)).max())
            for a, b in zip(fast, full, strict=True)
        )
        result[head] = {"frames": len(fast), "identical": diff == 0, "max_abs_diff": diff}
    return result


# --------------------------------------------------------------------------- main
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--demo", required=True, type=Path, help="output folder of avhead demo")
    parser.add_argument("--runs", type=int, default=5, help="fresh processes per command (5)")
    parser.add_argument(
        "--stimuli-runs", type=int, default=5, help="runs of the (long) stimuli build (5)"
    )
    parser.add_argument("--base", type=Path, help="another avhead checkout with its own .venv")
    parser.add_argument("--only", help="comma-separated command names (default: all)")
    parser.add_argument("--json", default=str(ROOT / "benchmarks/results/bench_commands.json"))
    args = parser.parse_args(argv)
    demo = args.demo.resolve()
    model, stimuli, store = demo / "model.avhmm", demo / "stimuli", demo / "responses.sqlite"
    for path in (model, stimuli / "manifest.json", store):
        if not path.exists():
            sys.exit(f"bench_commands: {path} does not exist: run 'avhead demo -o {demo}' first")
    if "AVHEAD_DATA" not in os.environ:
        sys.exit("bench_commands: set AVHEAD_DATA (the stimuli build reads the GRID clips)")
    engines = {"this": sys.executable}
    if args.base is not None:
        engines["base"] = str(args.base.resolve() / ".venv/bin/python")
    started = time.time()
    with tempfile.TemporaryDirectory(prefix="bench_commands.") as tmp:
        tmp = Path(tmp)
        wav, seconds = speak(tmp)
        commands = {}
        for engine, python in engines.items():
            report_args = [*report_command(python), store, "--manifest", stimuli / "manifest.json"]
            report_args += ["--kind", "simulated"]
            out = tmp / engine
            out.mkdir()
            cmds = [
                Command("--help", ["--help"]),
                Command("invert", ["invert", wav, "--model", model, "-o", out / "out.csv"]),
                *(
                    Command(
                        f"animate {head}",
                        [
                            *("animate", wav, "--model", model, "--head", head, "--size"),
                            "640x480",
                            "-o",
                            out / f"talk-{head}.mp4",
                        ],
                    )
                    for head in HEADS
                ),
                Command(
                    "stimuli build",
                    [
                        "stimuli",
                        "build",
                        ROOT / "protocols/grid-letters.toml",
                        "--model",
                        model,
                        "-o",
                        out / "stimuli",
                    ],
                    fresh=[out / "stimuli"],
                ),
                Command(
                    "report",
                    [*report_args, "-o", out / "report"],
                    fresh=[out / "report"],
                ),
            ]
            if engine == "this":
                cmds.append(
                    Command(
                        "experiment run (first screen)",
                        [
                            "experiment",
                            "run",
                            stimuli,
                            "-o",
                            out / "r.sqlite",
                            "--participant",
                            "P01",
                            # a benchmark machine without a sound card (as CI's)
                            "--allow-silent",
                        ],
                        until="first screen painted",
                        fresh=[out / "r.sqlite"],
                        env={"AVHEAD_FIRST_SCREEN": str(out / "first-screen.png")},
                    )
                )
            commands[engine] = {c.name: c for c in cmds}
        names = list(commands["this"])
        if args.only:
            wanted = {n.strip() for n in args.only.split(",")}
            names = [n for n in names if n in wanted or n.split(" ")[0] in wanted or n == "--help"]
        # a first untimed run (rig and shading caches, numba cache, page cache)
        for engine, python in engines.items():
            for name in names:
                if name in commands[engine] and name not in ("stimuli build", "report", "--help"):
                    print(f"warm-up: {engine} {name} ...", flush=True)
                    commands[engine][name].run(python, tmp)
        timings: dict[str, dict[str, list]] = {e: {n: [] for n in names} for e in engines}
        for k in range(args.runs):
            for name in names:
                for engine, python in engines.items():  # alternate: the same load for both
                    if name == "stimuli build" and k >= args.stimuli_runs:
                        continue
                    if name in commands[engine]:
                        r = commands[engine][name].run(python, tmp)
                        timings[engine][name].append(r)
                        print(
                            f"run {k + 1}/{args.runs}  {engine:<4} {name:<30} {r['wall_s']:7.2f} s"
                            f"  cpu {r['cpu_s']:6.2f} s  load {r['load_before']:.2f}",
                            flush=True,
                        )
        same = {}
        if "base" in engines:
            for rel in ["out.csv", *(f"talk-{h}.mp4" for h in HEADS)]:
                a, b = tmp / "this" / rel, tmp / "base" / rel
                if a.exists() and b.exists():
                    same[rel] = sha256(a) == sha256(b)
        inproc = {}
        if any(n.startswith(("invert", "animate")) for n in names):
            print("in-process figures (one warm process) ...", flush=True)
            inproc = in_process(wav, model, tmp, args.runs)
            print("frames of the rectangle renderer vs pyrender's full read ...", flush=True)
            identical = frames_identical(wav, model)
        else:
            identical = {}
        first_screen = tmp / "this" / "first-screen.png"
        if first_screen.exists():
            (ROOT / "benchmarks/results").mkdir(parents=True, exist_ok=True)
            shutil.copy(first_screen, ROOT / "benchmarks/results/bench_commands_first_screen.png")
    result = {
        "speech_seconds": seconds,
        "sentence": SENTENCE,
        "runs": args.runs,
        "stimuli_runs": min(args.runs, args.stimuli_runs),
        "demo": {"model_sha256": sha256(model), "files": ["model.avhmm", "stimuli", "responses"]},
        "fresh_process": {
            e: {n: summarise(t) for n, t in timings[e].items() if t} for e in engines
        },
        "in_process": inproc,
        "targets_median_s": TARGETS,
        "base_outputs_identical": same,
        "frames_identical": identical,
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "env": ENV,
            "note": "shared machine: see the load averages of every figure",
        },
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "wall_seconds": time.time() - started,
    }
    this = result["fresh_process"]["this"]
    result["meets_targets"] = {n: this[n]["median_s"] <= t for n, t in TARGETS.items() if n in this}
    if "base" in engines:
        base = result["fresh_process"]["base"]
        result["faster_than_base"] = {
            n: this[n]["median_s"] < base[n]["median_s"] for n in this if n in base
        }
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    from avhead._atomic import atomic_write_text

    atomic_write_text(out, json.dumps(result, indent=1) + "\n")
    print_table(result)
    print(f"wrote {out}")
    return 0


def print_table(r: dict) -> None:
    fresh = r["fresh_process"]
    this, base = fresh["this"], fresh.get("base", {})
    print(f"\nfresh processes, best / median of {r['runs']} (speech {r['speech_seconds']:.2f} s)")
    head = f"{'command':<31} {'best':>7} {'median':>7} {'cpu':>6}  {'load':>9}"
    head += f"  {'base median':>11}" if base else ""
    print(head + f"  {'in-process':>10}  {'target':>7}")
    for name, s in this.items():
        row = f"{name:<31} {s['best_s']:7.2f} {s['median_s']:7.2f} {s['cpu_median_s']:6.2f}"
        row += f"  {s['load_min']:4.1f}-{s['load_max']:<4.1f}"
        if base:
            row += f"  {base[name]['median_s']:11.2f}" if name in base else f"  {'-':>11}"
        ip = r["in_process"].get(name)
        row += f"  {ip['best_s']:10.3f}" if ip else f"  {'-':>10}"
        target = TARGETS.get(name)
        row += f"  {f'<= {target:.1f}' if target else ('< base' if name in base else ''):>7}"
        print(row)
    for key in ("meets_targets", "faster_than_base", "base_outputs_identical", "frames_identical"):
        if r.get(key):
            print(f"{key}: {r[key]}")


if __name__ == "__main__":
    sys.exit(main())
