"""The catalogue of bad inputs and faults (docs/errors.md): each one handled like a Unix tool.

One test per case of issue 13, point 3: the command prints one line ``avhead: error: ...`` and
exits with 2 (or warns, or exits quietly on a closed pipe), never a traceback; and a command
killed with SIGKILL leaves no worker process behind (checked through the process tree).
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from avhead.cli import main
from avhead.errors import CorpusError
from perceptual.errors import ProtocolError
from tests.perceptual._media import tiny_protocol, write_tiny_project

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}

TINY_PROTOCOL = tiny_protocol()

# The fake tracker of the corpus tests stands in for the real one in a subprocess.
_FAKE_CORPUS_CLI = (
    "import sys, avhead.corpus.build as b; "
    "from tests.avhead.corpus_doubles import FakeConfig, fake_track; "
    "b._default_tracker = lambda names, config: (fake_track, FakeConfig()); "
    "from avhead.cli import main; sys.exit(main(sys.argv[1:]))"
)


def _one_line_error(err: str, *fragments: str) -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("avhead: error: "), err
    for fragment in fragments:
        assert fragment in lines[0], err


def _run(args, *, unprivileged: bool = False, **kwargs) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "avhead", *args]
    if args and args[0] == "--fake-tracker":
        cmd = [sys.executable, "-c", _FAKE_CORPUS_CLI, *args[1:]]
    if unprivileged:
        cmd = _without_dac_override(cmd)
    return subprocess.run(
        cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300, **kwargs
    )


def _without_dac_override(cmd: list[str]) -> list[str]:
    """Run ``cmd`` without the capabilities that let root ignore file modes."""
    if os.geteuid() != 0:
        return cmd  # an ordinary user: mode bits apply already
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("setpriv (util-linux) is needed to drop CAP_DAC_OVERRIDE as root")
    caps = "-dac_override,-dac_read_search"
    return [setpriv, f"--bounding-set={caps}", f"--inh-caps={caps}", "--", *cmd]


@pytest.fixture
def read_only(tmp_path) -> Path:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    probe = subprocess.run(
        _without_dac_override(["/bin/sh", "-c", f"touch {folder}/probe"]), capture_output=True
    )
    if probe.returncode == 0:
        folder.chmod(0o755)
        pytest.skip("this machine lets the test user write into a read-only folder")
    yield folder
    folder.chmod(0o755)


@pytest.fixture(scope="module")
def tiny_project(tmp_path_factory) -> Path:
    return write_tiny_project(tmp_path_factory.mktemp("tiny"), TINY_PROTOCOL)


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> Path:
    from tests.avhead.corpus_doubles import make_clips

    folder = tmp_path_factory.mktemp("videos")
    make_clips(folder, n=4)
    return folder


@pytest.fixture(scope="module")
def responses_csv(tmp_path_factory) -> Path:
    from analysis.simulate import simulate_responses

    frame, _ = simulate_responses(n_participants=4, rng=1)
    path = tmp_path_factory.mktemp("responses") / "responses.csv"
    frame.to_csv(path, index=False)
    return path


def _write_corpus(root: Path, *, fps: float, audio_fps: float, constant: bool = False) -> Path:
    """A tiny corpus: 4 utterances, audio as long as ``n_frames`` at ``audio_fps``."""
    from avhead.corpus.format import CorpusWriter

    rng = np.random.default_rng(0)
    writer = CorpusWriter(root, fps=fps, visual_names=("AUV0", "AUV11", "AUV2", "AUV14"))
    for i in range(4):
        n = 40
        audio = 0.1 * rng.standard_normal(round(n / audio_fps * 11025)).astype(np.float32)
        visual = np.zeros((n, 4)) if constant else rng.standard_normal((n, 4))
        writer.add(
            f"u{i}",
            audio=audio,
            sample_rate=11025,
            visual=visual,
            split="test" if i == 3 else "train",
        )
    return root


# --------------------------------------------------------------------------------------------
# A read-only output folder: one line, exit 2 (run without CAP_DAC_OVERRIDE)
# --------------------------------------------------------------------------------------------


def test_read_only_corpus_build(read_only, videos):
    proc = _run(
        ["--fake-tracker", "-q", "corpus", "build", "videos", str(videos), "-o", f"{read_only}/c"],
        unprivileged=True,
    )
    assert proc.returncode == 2, proc.stderr
    _one_line_error(proc.stderr, "Permission denied", str(read_only))


def test_read_only_invert(read_only, synthetic_corpus, synthetic_model_file):
    speech = synthetic_corpus.utterances[0].audio_path
    args = ["invert", str(speech), "--model", str(synthetic_model_file), "-o", f"{read_only}/x.csv"]
    proc = _run(args, unprivileged=True)
    assert proc.returncode == 2, proc.stderr
    _one_line_error(proc.stderr, "Permission denied")


def test_read_only_stimuli_build(read_only, tiny_project):
    args = ["-q", "stimuli", "build", str(tiny_project / "tiny.toml"), "-o", f"{read_only}/set"]
    proc = _run(args, unprivileged=True)
    assert proc.returncode == 2, proc.stderr
    _one_line_error(proc.stderr, "Permission denied")


def test_read_only_check_update_baseline(read_only, synthetic_corpus, synthetic_model_file):
    args = ["-q", "check", "--model", str(synthetic_model_file), "--corpus"]
    args += [str(synthetic_corpus.root), "--baseline", f"{read_only}/b.json", "--update-baseline"]
    proc = _run(args, unprivileged=True)
    assert proc.returncode == 2, proc.stderr
    _one_line_error(proc.stderr, "Permission denied")


def test_read_only_report(read_only, responses_csv):
    args = [
        "report",
        "responses",
        str(responses_csv),
        "-o",
        f"{read_only}/report",
        "--resamples",
        "200",
    ]
    proc = _run(args, unprivileged=True)
    assert proc.returncode == 2, proc.stderr
    _one_line_error(proc.stderr, "Permission denied")
    assert not (read_only / "report").exists()


def test_read_only_experiment_simulate(read_only, tmp_path):
    from tests.perceptual.experiment_helpers import make_stimulus_set

    stimuli, _ = make_stimulus_set(tmp_path / "set")
    args = ["-q", "experiment", "simulate", str(stimuli), "-o", f"{read_only}/r.sqlite"]
    proc = _run(args, unprivileged=True)
    assert proc.returncode == 2, proc.stderr
    _one_line_error(proc.stderr)


# --------------------------------------------------------------------------------------------
# Other bad inputs
# --------------------------------------------------------------------------------------------


def test_demo_output_is_a_file(tmp_path, capsys):
    target = tmp_path / "out.txt"
    target.write_text("not a folder\n")
    assert main(["demo", "-o", str(target)]) == 2
    _one_line_error(capsys.readouterr().err, "exists and is not a folder")
    assert target.read_text() == "not a folder\n"


def _nan_head(path: Path) -> Path:
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=2)
    text = mesh.export(file_type="obj").splitlines()
    k = next(i for i, line in enumerate(text) if line.startswith("v "))
    text[k + 5] = "v nan 0.1 0.2"
    path.write_text("\n".join(text) + "\n")
    return path


def test_head_with_a_nan_vertex(tmp_path, capsys, synthetic_model_file, synthetic_corpus):
    head = _nan_head(tmp_path / "nan.obj")
    assert main(["fit", "--auto", str(head), "-o", str(tmp_path / "c.json")]) == 2
    _one_line_error(capsys.readouterr().err, "nan.obj", "vertex 5", "not a finite point")
    speech = str(synthetic_corpus.utterances[0].audio_path)
    out = str(tmp_path / "a.mp4")
    code = main(
        ["animate", speech, "--model", str(synthetic_model_file), "--head", str(head), "-o", out]
    )
    assert code == 2
    _one_line_error(capsys.readouterr().err, "nan.obj", "vertex 5")


def test_icosphere_head_refused_alike_by_fit_and_animate(
    tmp_path, capsys, synthetic_model_file, synthetic_corpus, data_dir
):
    import trimesh

    head = tmp_path / "ball.obj"
    head.write_text(trimesh.creation.icosphere(subdivisions=3).export(file_type="obj"))
    assert main(["fit", "--auto", str(head), "-o", str(tmp_path / "c.json")]) == 2
    fit_err = capsys.readouterr().err
    _one_line_error(fit_err, "ball.obj", "a head needs")
    assert not (tmp_path / "c.json").exists()
    speech = str(synthetic_corpus.utterances[0].audio_path)
    out = str(tmp_path / "a.mp4")
    code = main(
        ["animate", speech, "--model", str(synthetic_model_file), "--head", str(head), "-o", out]
    )
    assert code == 2
    animate_err = capsys.readouterr().err
    _one_line_error(animate_err, "ball.obj", "a head needs")
    assert animate_err.split("(")[0] == fit_err.split("(")[0]  # the same first cause


def test_closed_pipe_exits_quietly(synthetic_corpus):
    read_end, write_end = os.pipe()
    os.close(read_end)  # like `| head` that has already gone
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "avhead", "corpus", "info", str(synthetic_corpus.root)],
            cwd=ROOT,
            env=ENV,
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write_end)
    assert proc.stderr == "" and proc.returncode == 141


def test_model_file_that_is_not_a_model(tmp_path, capsys, synthetic_corpus):
    bad = tmp_path / "m.avhmm"
    bad.write_bytes(pickle.dumps({"not": "a model"}))
    speech = str(synthetic_corpus.utterances[0].audio_path)
    assert main(["invert", speech, "--model", str(bad), "-o", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    _one_line_error(err, "m.avhmm", "not a numpy archive")
    assert "allow_pickle" not in err


def test_constant_visual_features_refused_at_training(tmp_path, capsys):
    corpus = _write_corpus(tmp_path / "c", fps=25.0, audio_fps=25.0, constant=True)
    args = ["-q", "train", "--corpus", str(corpus), "-o", str(tmp_path / "m.avhmm")]
    assert main([*args, "--states", "2", "--mixtures", "1", "--context", "1"]) == 2
    _one_line_error(capsys.readouterr().err, "AUV0, AUV11, AUV2, AUV14", "constant")
    assert not (tmp_path / "m.avhmm").exists()


def test_corpus_fps_that_disagrees_with_its_audio(tmp_path, capsys):
    corpus = _write_corpus(tmp_path / "c", fps=50.0, audio_fps=25.0)
    args = ["-q", "train", "--corpus", str(corpus), "-o", str(tmp_path / "m.avhmm")]
    assert main([*args, "--states", "2", "--mixtures", "1", "--context", "1"]) == 2
    _one_line_error(capsys.readouterr().err, "50 fps", "does not match its recordings")


def test_corpus_fps_that_disagrees_with_the_model(tmp_path, capsys, synthetic_model_file):
    corpus = _write_corpus(tmp_path / "c", fps=30.0, audio_fps=30.0)
    args = ["-q", "evaluate", "--model", str(synthetic_model_file), "--corpus", str(corpus)]
    assert main([*args, "--split", "test"]) == 2
    _one_line_error(capsys.readouterr().err, "30 fps", "25 fps")


@pytest.fixture
def fake_tracker(monkeypatch):
    import avhead.corpus.build as build_module
    from tests.avhead.corpus_doubles import FakeConfig, fake_track

    monkeypatch.setattr(
        build_module, "_default_tracker", lambda names, config: (fake_track, FakeConfig())
    )


def test_continued_build_re_tracks_a_truncated_visual_file(videos, tmp_path, fake_tracker):
    from avhead.corpus import Corpus

    out = tmp_path / "corpus"
    assert main(["-q", "corpus", "build", "videos", str(videos), "-o", str(out)]) == 0
    victim = out / "visual" / "clip0.npz"
    victim.write_bytes(victim.read_bytes()[:50])  # truncated, as by a full disk
    assert main(["-q", "corpus", "build", "videos", str(videos), "-o", str(out)]) == 0
    corpus = Corpus.open(out)
    assert corpus["clip0"].load_visual().visual.shape[0] == corpus["clip0"].n_frames


def test_failed_clip_in_the_only_test_slot_warns(videos, tmp_path, fake_tracker, capsys):
    folder = tmp_path / "videos"
    shutil.copytree(videos, folder)
    (folder / "broken.mp4").write_bytes(b"not a video")
    test_list = tmp_path / "test.txt"
    test_list.write_text("broken\n")
    args = ["corpus", "build", "videos", str(folder), "-o", str(tmp_path / "c")]
    main([*args, "--test-list", str(test_list)])
    err = capsys.readouterr().err
    assert "the test split" in err and "is empty: its clip(s) broken failed" in err, err


def test_8khz_audio_warns_about_the_missing_band(tmp_path, capsys):
    import soundfile as sf

    path = tmp_path / "phone.wav"
    t = np.arange(8000) / 8000
    sf.write(path, (0.2 * np.sin(2 * np.pi * 300 * t)).astype(np.float32), 8000)
    import avhead.features.io as io

    io._WARNED_UPSAMPLING.clear()
    assert main(["features", str(path), "-o", str(tmp_path / "f.npy")]) == 0
    assert "the band above 4000 Hz is missing" in capsys.readouterr().err


def test_paths_of_the_wrong_kind_say_what_they_are(tmp_path, capsys, synthetic_corpus):
    file = tmp_path / "file.txt"
    file.write_text("x")
    assert main(["corpus", "info", str(file)]) == 2
    _one_line_error(capsys.readouterr().err, "is a file, not a corpus folder")
    speech = str(synthetic_corpus.utterances[0].audio_path)
    assert main(["invert", speech, "--model", str(tmp_path), "-o", str(tmp_path / "x.csv")]) == 2
    _one_line_error(capsys.readouterr().err, "is a folder")


def test_condition_typo_reports_the_first_cause_only():
    from perceptual.protocol import parse_protocol

    text = TINY_PROTOCOL.replace('"audio_only", "natural"', '"audio_only", "natral"')
    with pytest.raises(ProtocolError) as info:
        parse_protocol(text)
    message = str(info.value)
    assert "did you mean 'natural'" in message and "needs a head" not in message
    assert "problems" not in message  # one problem, not three


def test_data_check_of_a_missing_folder_is_one_line(tmp_path, capsys):
    assert main(["data", "check", "--data-dir", str(tmp_path / "missing")]) == 1
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "does not exist" in out[0]


def test_check_against_a_baseline_of_another_split(
    tmp_path, capsys, synthetic_corpus, synthetic_model_file
):
    baseline = tmp_path / "b.json"
    args = ["-q", "check", "--model", str(synthetic_model_file), "--baseline", str(baseline)]
    assert main([*args, "--corpus", str(synthetic_corpus.root), "--update-baseline"]) == 0
    other = tmp_path / "other"
    shutil.copytree(synthetic_corpus.root, other)
    meta = json.loads((other / "corpus.json").read_text())
    moved = next(u for u in meta["utterances"] if u["split"] == "train")
    moved["split"] = "test"  # the split was redrawn
    (other / "corpus.json").write_text(json.dumps(meta))
    capsys.readouterr()
    assert main([*args, "--corpus", str(other)]) == 2
    _one_line_error(capsys.readouterr().err, "other utterances", moved["id"])


def test_error_starts_its_own_line_after_a_progress_bar(tmp_path, capsys, monkeypatch):
    import avhead.corpus.format as fmt
    from avhead._progress import progress

    def failing_open(root):  # a command that fails while its progress bar is drawn
        bar = progress(total=10, desc="reading")
        bar.update(3)
        raise CorpusError(f"{root}: broken in the middle")

    monkeypatch.setattr(fmt.Corpus, "open", staticmethod(failing_open))
    assert main(["corpus", "info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "reading" in err  # the bar was shown
    segments = err.replace("\r", "\n").splitlines()
    hits = [s for s in segments if "avhead: error:" in s]
    assert hits and all(s.startswith("avhead: error:") for s in hits), err


# --------------------------------------------------------------------------------------------
# SIGKILL: no worker outlives its command
# --------------------------------------------------------------------------------------------


def _workers(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in _alive(procs):
        try:
            if "spawn_main" in " ".join(p.cmdline()):
                out.append(p)
        except psutil.Error:
            pass
    return out


def _describe(p: psutil.Process) -> str:
    try:
        return f"{p.pid}: {' '.join(p.cmdline())[-80:]}"
    except psutil.Error:
        return str(p.pid)


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for p in procs:
        try:
            if p.is_running() and p.status() != psutil.STATUS_ZOMBIE:
                out.append(p)
        except psutil.Error:
            pass
    return out


def _kill_and_check(cmd: list[str], *, n_workers: int, env=None, timeout: float = 120) -> None:
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env or ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    parent = psutil.Process(proc.pid)
    deadline = time.monotonic() + timeout
    descendants: list[psutil.Process] = []
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            descendants = parent.children(recursive=True)
        except psutil.NoSuchProcess:
            break
        if len(_workers(descendants)) >= n_workers:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the command ended before its workers could be seen"
    assert len(descendants) >= n_workers, [p.name() for p in descendants]
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 30
    while _alive(descendants) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = _alive(descendants)
    described = [_describe(p) for p in left]
    for p in left:  # clean up before failing
        with contextlib.suppress(psutil.Error):
            p.kill()
    assert not left, described


def test_sigkill_of_corpus_build_leaves_no_worker(videos, tmp_path):
    env = {**ENV, "AVHEAD_TEST_TRACK_DELAY": "2"}
    cmd = [sys.executable, "-c", _FAKE_CORPUS_CLI, "-q", "corpus", "build", "videos"]
    cmd += [str(videos), "-o", str(tmp_path / "c"), "-j", "2"]
    _kill_and_check(cmd, n_workers=2, env=env)


def test_sigkill_of_stimuli_build_leaves_no_worker(tiny_project, tmp_path):
    cmd = [sys.executable, "-m", "avhead", "-q", "stimuli", "build"]
    cmd += [str(tiny_project / "tiny.toml"), "-o", str(tmp_path / "set"), "-j", "2"]
    _kill_and_check(cmd, n_workers=2)


def test_sigkill_of_sweep_leaves_no_worker(synthetic_corpus, tmp_path):
    cmd = [sys.executable, "-m", "avhead", "-q", "sweep", "--corpus", str(synthetic_corpus.root)]
    cmd += ["-o", str(tmp_path / "sw"), "--states", "2,3", "--mixtures", "1", "--context", "1"]
    cmd += ["--workers", "2"]
    _kill_and_check(cmd, n_workers=2)
