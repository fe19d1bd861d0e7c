import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.sweep import (
    SweepPoint,
    SweepSettings,
    local_cluster,
    run_point,
    run_sweep,
    sweep_grid,
)
from avhead.cli import main
from avhead.errors import ConfigError, CorpusError
from avhead.training import DEFAULT_COVARIANCE_FLOOR

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = SweepSettings(n_iter=3)
TIMING = ("seconds", "host")


@pytest.fixture(scope="module")
def tiny_corpus(tmp_path_factory):
    from avhead.synthetic import make_synthetic_corpus

    root = tmp_path_factory.mktemp("sweep") / "corpus"
    make_synthetic_corpus(root, n_utterances=8, duration_s=(1.2, 1.6), random_state=3)
    return root


@pytest.fixture(scope="module")
def cluster():
    """One local cluster on 127.0.0.1 shared by the tests that pass ``scheduler=``."""
    with local_cluster(2) as cluster:
        yield cluster


def _scores(record: dict) -> dict:
    """A record without its timings and host."""
    out = {}
    for key, value in record.items():
        if key in TIMING:
            continue
        out[key] = _scores(value) if isinstance(value, dict) else value
    return out


def _numbers(table: pd.DataFrame) -> pd.DataFrame:
    return table[[c for c in table.columns if not c.endswith("seconds")]]


def test_sweep_grid():
    points = sweep_grid([16, 8, 8], [2], [3, 0], ["full", "diag"])
    assert len(points) == 8 and points[0] == SweepPoint(8, 2, 0, "diag")
    assert SweepPoint(28, 5, 3).key == "N28_M5_tc3_full"
    assert SweepPoint(28, 5, 5).cost() > SweepPoint(28, 5, 3).cost() > SweepPoint(28, 2, 3).cost()
    with pytest.raises(ConfigError, match="states must be integers >= 1, got 0"):
        sweep_grid([0], [2], [3])
    with pytest.raises(ConfigError, match="context must be integers >= 0, got -1"):
        sweep_grid([2], [2], [-1])
    with pytest.raises(ConfigError, match="mixtures: give at least one value"):
        sweep_grid([2], [], [1])
    with pytest.raises(ConfigError, match=r"covariance must be among \('full', 'diag'\)"):
        sweep_grid([2], [2], [1], ["spherical"])
    with pytest.raises(ConfigError, match=r"methods must be among .*got \['best'\]"):
        SweepSettings(methods=("hmmi", "best"))
    with pytest.raises(ConfigError, match="init must be one of"):
        SweepSettings(init="zeros")
    with pytest.raises(ConfigError, match="covariance_floor must be a number > 0, got 0"):
        SweepSettings(covariance_floor=0)
    assert SweepSettings().covariance_floor == DEFAULT_COVARIANCE_FLOOR


def test_tiny_sweep_on_a_local_cluster(tiny_corpus, tmp_path):
    points = sweep_grid([2, 3], [1], [0, 1])
    out = tmp_path / "sweep"
    report = run_sweep(tiny_corpus, points, out, settings=SETTINGS, n_workers=2)
    assert report.n_new == 4 and report.n_skipped == 0 and not report.failed
    assert report.scheduler.startswith("tcp://127.0.0.1:")
    table = pd.read_csv(out / "results.csv")
    assert len(table) == 4 and (table["status"] == "ok").all()
    assert list(table[["n_states", "context"]].itertuples(index=False, name=None)) == [
        (2, 0),
        (2, 1),
        (3, 0),
        (3, 1),
    ]
    for method in ("hmmi", "mmse", "viterbi"):
        assert table[f"{method}_acc"].between(-1, 1).all()
        assert (table[f"{method}_amse"] > 0).all()
    assert table["em_iterations"].between(1, 3).all()
    assert table["test_log_likelihood_per_frame"].notna().all()
    assert (out / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the cluster computed exactly what one process computes
    record = json.loads((out / "points" / "N3_M1_tc1_full.json").read_text())
    direct = run_point(str(tiny_corpus.resolve()), SweepPoint(3, 1, 1), SETTINGS)
    assert _scores(record) == _scores(json.loads(json.dumps(direct)))


def test_resume_skips_finished_combinations(tiny_corpus, tmp_path, cluster):
    out = tmp_path / "sweep"
    address = cluster.scheduler_address
    first = run_sweep(
        tiny_corpus, sweep_grid([2], [1], [0, 1]), out, settings=SETTINGS, scheduler=address
    )
    assert first.n_new == 2
    before = {p.name: p.read_bytes() for p in (out / "points").iterdir()}
    # a larger grid on the same folder runs only what is missing
    seen = []
    report = run_sweep(
        tiny_corpus,
        sweep_grid([2, 3], [1], [0, 1]),
        out,
        settings=SETTINGS,
        scheduler=address,
        on_record=lambda r: seen.append(r["key"]),
    )
    assert report.n_skipped == 2 and report.n_new == 2
    assert sorted(seen) == ["N3_M1_tc0_full", "N3_M1_tc1_full"]
    for name, data in before.items():
        assert (out / "points" / name).read_bytes() == data
    assert len(pd.read_csv(out / "results.csv")) == 4
    again = run_sweep(
        tiny_corpus, sweep_grid([2, 3], [1], [0, 1]), out, settings=SETTINGS, scheduler=address
    )
    assert again.n_new == 0 and again.n_skipped == 4
    spec = json.loads((out / "sweep.json").read_text())
    assert len(spec["points"]) == 4 and spec["settings"]["n_iter"] == 3


def test_failed_combination_recorded_and_retried(tiny_corpus, tmp_path, cluster):
    out = tmp_path / "sweep"
    # 60 x 5 Gaussians cannot be fitted to the few hundred training frames
    points = [SweepPoint(2, 1, 0), SweepPoint(2, 1, 0, "diag"), SweepPoint(60, 5, 0)]
    report = run_sweep(
        tiny_corpus, points, out, settings=SETTINGS, scheduler=cluster.scheduler_address
    )
    assert set(report.failed) == {"N60_M5_tc0_full"}
    assert "need at least 300 frames" in report.failed["N60_M5_tc0_full"]
    table = pd.read_csv(out / "results.csv")
    assert table["status"].tolist() == ["ok", "ok", "failed"]  # diag first, then full
    assert table["covariance"].tolist() == ["diag", "full", "full"]
    assert (out / "points" / "N60_M5_tc0_full.failed.json").is_file()
    assert report.heatmap is not None and report.heatmap.stat().st_size > 10_000
    again = run_sweep(
        tiny_corpus, points, out, settings=SETTINGS, scheduler=cluster.scheduler_address
    )
    assert again.n_new == 1 and set(again.failed) == {"N60_M5_tc0_full"}


@pytest.mark.slow
def test_killed_sweep_resumes_to_the_same_table(tiny_corpus, tmp_path, cluster):
    reference = tmp_path / "reference"
    grid = ["--states", "2,3", "--mixtures", "1", "--context", "0,1,2", "--n-iter", "3"]
    run_sweep(
        tiny_corpus,
        sweep_grid([2, 3], [1], [0, 1, 2]),
        reference,
        settings=SETTINGS,
        scheduler=cluster.scheduler_address,
    )
    killed = tmp_path / "killed"
    argv = ["-q", "sweep", "--corpus", str(tiny_corpus), *grid, "--workers", "1", "-o", str(killed)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "avhead", *argv],
        cwd=ROOT,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and proc.poll() is None:
            folder = killed / "points"
            if folder.is_dir() and len(list(folder.glob("*.json"))) >= 1:
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    n_done = len(list((killed / "points").glob("*.json")))
    assert 1 <= n_done < 6, "the sweep was not caught midway"
    resume = ["sweep", "--corpus", str(tiny_corpus), *grid, "-o", str(killed)]
    assert main([*resume, "--scheduler", cluster.scheduler_address]) == 0
    resumed = pd.read_csv(killed / "results.csv")
    assert len(resumed) == 6
    pd.testing.assert_frame_equal(
        _numbers(resumed), _numbers(pd.read_csv(reference / "results.csv"))
    )


def test_bad_inputs(tiny_corpus, tmp_path):
    points = [SweepPoint(2, 1, 0)]
    with pytest.raises(
        AnalysisError, match=r"cannot connect to the Dask scheduler at tcp://127\.0\.0\.1:9"
    ):
        run_sweep(
            tiny_corpus,
            points,
            tmp_path / "a",
            settings=SETTINGS,
            scheduler="tcp://127.0.0.1:9",
            connect_timeout=1.0,
        )
    with pytest.raises(ConfigError, match="the sweep has no combination to run"):
        run_sweep(tiny_corpus, [], tmp_path / "b")
    with pytest.raises(CorpusError, match=r"corpus folder .*nope does not exist"):
        run_sweep(tmp_path / "nope", points, tmp_path / "c")
    with pytest.raises(CorpusError, match="has no utterance in split 'dev'"):
        run_sweep(tiny_corpus, points, tmp_path / "d", settings=SweepSettings(test_split="dev"))
    (tmp_path / "e").mkdir()
    (tmp_path / "e" / "mine.txt").write_text("x")
    with pytest.raises(AnalysisError, match=r"is not empty and holds no sweep\.json"):
        run_sweep(tiny_corpus, points, tmp_path / "e")
    for name in "abcd":
        assert not (tmp_path / name).exists()


def test_resume_with_other_settings_refused(tiny_corpus, tmp_path, cluster):
    out = tmp_path / "sweep"
    points = [SweepPoint(2, 1, 0)]
    run_sweep(tiny_corpus, points, out, settings=SETTINGS, scheduler=cluster.scheduler_address)
    with pytest.raises(AnalysisError, match="holds a sweep with another settings"):
        run_sweep(tiny_corpus, points, out, settings=SweepSettings(n_iter=4))


def test_cli_bad_inputs_exit_2(tiny_corpus, tmp_path, capsys):
    base = ["sweep", "--corpus", str(tiny_corpus), "-o", str(tmp_path / "s")]
    assert main([*base, "--states", "0"]) == 2
    assert "states must be integers >= 1, got 0" in capsys.readouterr().err
    assert main([*base, "--methods", "best"]) == 2
    assert main([*base, "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"]) == 2
    assert "--workers sizes the local cluster" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([*base, "--states", "a,b"])
    assert exc.value.code == 2
    assert "expected comma-separated integers, got 'a,b'" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
