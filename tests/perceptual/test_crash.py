"""Crash safety: a session process killed with SIGKILL at random trials loses no answered trial."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from perceptual.session import resume_session, start_session
from perceptual.store import ResponseStore
from perceptual.trials import participant_seed, plan_trials
from tests.perceptual.experiment_helpers import clip_specs, labels_of

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs SIGKILL")

ROOT = Path(__file__).resolve().parents[2]
DRIVER = Path(__file__).with_name("crash_driver.py")
N_KILLS = 12


def _child(store, seed):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen(
        [sys.executable, str(DRIVER), str(store), "P01", str(seed)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip


def _check(store_path, reported):
    """Every reported answer is stored; answers are contiguous; the file is intact."""
    with ResponseStore(store_path, create=False) as store:
        assert store.integrity_check() == "ok"
        record = store.find_session("P01")
        frame = store.to_dataframe()
        stored = dict(zip(frame["trial"], frame["response"], strict=True))
        assert list(stored) == list(range(len(stored)))  # no gap
        for index, label in reported.items():
            assert stored.get(index) == label, (index, label, stored.get(index))
        # At most the one response in flight at the kill is stored without having been reported.
        assert len(stored) - len(reported) in (0, 1)
        first = store.first_unanswered(record.session)
        assert first == (len(stored) if len(stored) < record.n_trials else None)
        if first is not None:
            assert resume_session(store, "P01").current.index == first
        return stored


def test_sigkill_at_random_trials_loses_nothing(tmp_path, rng):
    store_path = tmp_path / "r.sqlite"
    trials = plan_trials(clips=clip_specs(), seed=participant_seed(1, "P01"), practice_trials=2)
    with ResponseStore(store_path) as store:
        start_session(
            store, participant="P01", trials=trials, protocol_name="tiny", protocol_sha256="a",
            stimuli_sha256="b", stimuli_path="/", seed=1, randomisation="full",
            response_labels=labels_of(),
        )  # fmt: skip
    reported: dict[int, str] = {}
    kills = 0
    for run in range(N_KILLS):
        stored = _check(store_path, reported)
        reported = {i: stored[i] for i in stored}  # what the next run resumes from
        proc = _child(store_path, seed=run)
        start = proc.stdout.readline().split()
        assert start == ["START", str(len(reported))], (start, proc.stderr.read())
        target = int(rng.integers(1, 4))
        for _ in range(target):
            line = proc.stdout.readline().split()
            index, label = int(line[0]), line[1]
            reported[index] = label
        time.sleep(float(rng.uniform(0.0, 0.006)))  # land anywhere, mid-commit included
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        for line in proc.stdout.read().split("\n"):  # reported before dying, still in the pipe
            if line:
                index, label = line.split()
                reported[int(index)] = label
        proc.stdout.close()
        proc.stderr.close()
        assert proc.returncode == -signal.SIGKILL
        kills += 1
    assert kills >= 10
    stored = _check(store_path, reported)
    assert len(stored) >= N_KILLS  # every run answered at least one trial
    # A last run finishes the session; nothing was lost or answered twice.
    proc = _child(store_path, seed=99)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    lines = out.split("\n")
    assert lines[0] == f"START {len(stored)}"
    for line in lines[1:]:
        if line and line != "DONE":
            index, label = line.split()
            reported[int(index)] = label
    final = _check(store_path, reported)
    assert list(final) == list(range(len(trials)))
    with ResponseStore(store_path, create=False) as store:
        assert store.find_session("P01").status == "completed"
