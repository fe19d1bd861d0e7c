"""Figures saved by forked children: same bytes as in-process, failures named, nothing left running.

The forking path needs a process with one thread, which a pytest-xdist worker is not, so those
checks run a script in a fresh interpreter.
"""

import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest

from analysis.figure_workers import FigureWorkers
from analysis.report_builder import ReportBuilder

REPO = Path(__file__).resolve().parents[2]


def _figure():
    from analysis.figures import new_figure

    fig = new_figure(3, 2)
    ax = fig.subplots()
    ax.plot([0, 1, 0.5])
    ax.set_title("a line")
    return fig


def _run(script: str, tmp_path: Path) -> subprocess.CompletedProcess:
    code = textwrap.dedent(script)
    return subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_no_fork_while_other_threads_run():
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        assert not FigureWorkers(max_workers=2).forking
    finally:
        stop.set()
        thread.join()
    assert not FigureWorkers(max_workers=1).forking


def test_in_process_save_raises_at_once(tmp_path):
    def broken(fig, stem, *, formats):
        raise ValueError(f"cannot write {stem}")

    workers = FigureWorkers(max_workers=1)
    with pytest.raises(ValueError, match="cannot write"):
        workers.submit(broken, _figure(), tmp_path / "x", formats=("png",))


def test_report_builder_embeds_a_figure_written_by_its_workers(tmp_path):
    with FigureWorkers(max_workers=1) as workers:
        report = ReportBuilder(tmp_path, title="t", workers=workers)
        report.add_figure(_figure(), "line", alt="a line")
        report.finish()
    page = (tmp_path / "report.html").read_text()
    assert 'alt="a line" src="data:image/png;base64,' in page
    assert (tmp_path / "line.png").stat().st_size > 1000


FORKED = """
    import os, sys, time
    from pathlib import Path
    sys.path.insert(0, os.getcwd())
    from analysis.figure_workers import FigureWorkers
    from analysis.figures import new_figure, save_figure
    from analysis.errors import AnalysisError

    out = Path(sys.argv[1])
    def figure(k):
        fig = new_figure(3, 2)
        ax = fig.subplots()
        ax.plot([0, k, 0.5])
        return fig

    workers = FigureWorkers(max_workers=2)
    assert workers.forking
    with workers:
        for k in range(3):
            workers.submit(save_figure, figure(k), out / f"fork{k}", formats=("png", "pdf"))
    for k in range(3):
        save_figure(figure(k), out / f"inline{k}", formats=("png", "pdf"))
    print("saved")

    def broken(fig, stem, *, formats):
        raise ValueError("no room for " + Path(stem).name)
    def killed(fig, stem, *, formats):
        os.kill(os.getpid(), 9)
    workers = FigureWorkers(max_workers=2)
    workers.submit(broken, figure(0), out / "broken", formats=("png",))
    workers.submit(killed, figure(0), out / "killed", formats=("png",))
    workers.submit(save_figure, figure(1), out / "fine", formats=("png",))
    try:
        workers.wait()
    except AnalysisError as exc:
        print("error:", exc)

    def slow(fig, stem, *, formats):
        time.sleep(60)
        save_figure(fig, stem, formats=formats)
    started = time.monotonic()
    try:
        with FigureWorkers(max_workers=2) as workers:
            workers.submit(slow, figure(0), out / "slow", formats=("png",))
            raise KeyError("the report failed")
    except KeyError:
        pass
    print(f"stopped in {time.monotonic() - started:.1f} s")
    try:
        os.waitpid(-1, os.WNOHANG)
        print("children left")
    except ChildProcessError:
        print("no children left")
"""


def test_forked_saves_match_in_process_bytes_and_report_failures(tmp_path):
    result = _run(FORKED, tmp_path)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0] == "saved"
    for k in range(3):
        for ext in ("png", "pdf"):
            forked = (tmp_path / f"fork{k}.{ext}").read_bytes()
            assert forked == (tmp_path / f"inline{k}.{ext}").read_bytes(), (k, ext)
    error = lines[1]
    assert error.startswith("error: 2 figure(s) could not be saved")
    assert "figure broken: ValueError: no room for broken" in error
    assert "figure killed: killed by signal 9" in error
    assert (tmp_path / "fine.png").is_file()
    assert not (tmp_path / "broken.png").exists() and not (tmp_path / "slow.png").exists()
    seconds = float(lines[2].split()[2])
    assert seconds < 30, lines[2]
    assert lines[3] == "no children left"
    assert not list(tmp_path.glob("*.tmp*")), sorted(p.name for p in tmp_path.iterdir())


def test_a_failed_child_fails_the_report_folder_and_leaves_the_old_one(tmp_path):
    script = """
    import os, sys
    from pathlib import Path
    sys.path.insert(0, os.getcwd())
    from analysis.figure_workers import FigureWorkers
    from analysis.figures import new_figure
    from analysis.report_builder import ReportBuilder
    from analysis.errors import AnalysisError
    from avhead.validation import atomic_folder

    out = Path(sys.argv[1]) / "report"
    def broken(fig, stem, *, formats):
        raise OSError(28, "No space left on device")
    for attempt in ("good", "bad"):
        try:
            with atomic_folder(out, marker="m") as tmp, FigureWorkers(max_workers=2) as w:
                report = ReportBuilder(tmp, title=attempt, workers=w)
                fig = new_figure(2, 2)
                fig.subplots().plot([0, 1])
                report.add_figure(fig, "f", alt="f", save=None if attempt == "good" else broken)
                report.add_file("m", attempt)
                report.finish()
            print(attempt, "written")
        except AnalysisError as exc:
            print(attempt, "refused:", exc)
    """
    result = _run(script, tmp_path)
    assert result.returncode == 0, result.stderr
    good, bad = result.stdout.splitlines()
    assert good == "good written"
    assert bad.startswith("bad refused: 1 figure(s) could not be saved: figure f: OSError")
    assert (tmp_path / "report" / "m").read_text() == "good"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_a_child_dies_with_a_killed_report(tmp_path):
    import os
    import time

    script = """
    import os, sys, time
    from pathlib import Path
    sys.path.insert(0, os.getcwd())
    from analysis.figure_workers import FigureWorkers
    from analysis.figures import new_figure

    def slow(fig, stem, *, formats):
        time.sleep(60)
    workers = FigureWorkers(max_workers=2)
    workers.submit(slow, new_figure(2, 2), Path(sys.argv[1]) / "slow", formats=("png",))
    print(workers._running[0][0], flush=True)
    time.sleep(0.5)  # the child has asked to die with its parent by now
    os.kill(os.getpid(), 9)
    """
    # not _run: the child holds the pipes open, and waiting for them would wait for the child
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(script), str(tmp_path)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    child = int(proc.stdout.readline())
    assert proc.wait(timeout=60) == -9
    proc.stdout.close()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(child, 9)
        raise AssertionError(f"figure child {child} outlived its killed parent")
