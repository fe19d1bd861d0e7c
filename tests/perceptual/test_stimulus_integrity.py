"""A stimulus set that cannot be altered unnoticed (issue 13, point 1).

The manifest is sealed (sha256 of its canonical form, written at build time); ``verify`` checks
the seal and every clip against the protocol's plan; sessions record the digest and ``report``
refuses responses collected with another manifest; a re-run writes the same manifest bytes.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from avhead.cli import main
from perceptual.stimuli import build_stimuli
from perceptual.stimulus_set import load_stimulus_set, manifest_digest

from ._media import tiny_protocol, write_tiny_project

ROOT = Path(__file__).resolve().parents[2]

PROTOCOL = tiny_protocol(snrs_db=(-10.0, -15.0))


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    return write_tiny_project(tmp_path_factory.mktemp("integrity"), PROTOCOL)


@pytest.fixture(scope="module")
def built(project) -> Path:
    out = project / "set"
    build_stimuli(project / "tiny.toml", out, jobs=1)
    return out


def _copy(built: Path, tmp_path: Path) -> Path:
    out = tmp_path / "copy"
    shutil.copytree(built, out)
    return out


def _edit(folder: Path, change, *, reseal: bool) -> None:
    path = folder / "manifest.json"
    meta = json.loads(path.read_text(encoding="utf-8"))
    change(meta)
    if reseal:  # a careful forger recomputes the seal: the plan check must still catch it
        meta["seal"]["sha256"] = manifest_digest(meta)
    path.write_text(json.dumps(meta, indent=1), encoding="utf-8")


def _first(meta: dict, **where) -> dict:
    return next(c for c in meta["clips"] if all(c[k] == v for k, v in where.items()))


def test_verify_says_what_it_checked(built, capsys):
    assert main(["stimuli", "verify", str(built)]) == 0
    out = capsys.readouterr().out
    assert "OK, 18 files verified (files: sizes and sha256; manifest: seal" in out
    assert main(["stimuli", "verify", "--fast", str(built)]) == 0
    out = capsys.readouterr().out
    assert "(files: sizes only, no sha256; manifest: seal" in out and "and sha256" not in out


@pytest.mark.parametrize("reseal", [False, True])
def test_relabelled_condition_fails_verify(built, tmp_path, capsys, reseal):
    out = _copy(built, tmp_path)
    _edit(
        out, lambda m: _first(m, condition="audio_only").update(condition="natural"), reseal=reseal
    )
    assert main(["stimuli", "verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert re.search(r"expected 2 clips in each .*natural at -1[05] dB has 3", text), text
    assert ("was altered after the build" in text) is not reseal


@pytest.mark.parametrize("reseal", [False, True])
def test_changed_snr_fails_verify(built, tmp_path, capsys, reseal):
    out = _copy(built, tmp_path)
    _edit(out, lambda m: _first(m, snr_db=-10.0, role="main").update(snr_db=-5.0), reseal=reseal)
    assert main(["stimuli", "verify", str(out)]) == 1
    assert "SNR -5 dB is not one of the protocol's (-10, -15 dB)" in capsys.readouterr().out


def test_practice_clips_must_be_the_planned_ones(built, tmp_path, capsys):
    out = _copy(built, tmp_path)
    _edit(out, lambda m: _first(m, role="practice").update(condition="audio_only"), reseal=True)
    assert main(["stimuli", "verify", str(out)]) == 1
    assert "practice clip in audio_only" in capsys.readouterr().out


def test_altered_manifest_is_refused_on_load(built, tmp_path):
    from perceptual.errors import StimulusError

    out = _copy(built, tmp_path)
    _edit(out, lambda m: m["clips"][0].update(measured_snr_db=-3.0), reseal=False)
    with pytest.raises(StimulusError, match="was altered after the build"):
        load_stimulus_set(out)


def test_rerun_leaves_the_manifest_byte_identical(built, project, tmp_path):
    out = _copy(built, tmp_path)
    before = (out / "manifest.json").read_bytes()
    natural = [c for c in json.loads(before)["clips"] if c["condition"] == "natural"]
    assert natural and all("face_box" in c and "face_detected" in c for c in natural)
    result = build_stimuli(project / "tiny.toml", out, jobs=1)
    assert result.n_rendered == 0
    assert (out / "manifest.json").read_bytes() == before


@pytest.mark.slow
def test_killed_build_gives_the_manifest_of_a_clean_build(project, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SOURCE_DATE_EPOCH": "1700000000"}
    clean = tmp_path / "clean"
    killed = tmp_path / "killed"
    base = [sys.executable, "-m", "avhead", "-q", "stimuli", "build", str(project / "tiny.toml")]
    subprocess.run([*base, "-o", str(clean), "-j", "1"], cwd=ROOT, env=env, check=True)
    proc = subprocess.Popen([*base, "-o", str(killed), "-j", "1"], cwd=ROOT, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if (killed / "clips").is_dir() and len(list((killed / "clips").glob("[0-9a-f]*"))) >= 9:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    subprocess.run([*base, "-o", str(killed), "-j", "1"], cwd=ROOT, env=env, check=True)
    assert (killed / "manifest.json").read_bytes() == (clean / "manifest.json").read_bytes()


def test_report_refuses_responses_of_another_manifest(built, project, tmp_path, capsys):
    store = tmp_path / "r.sqlite"
    assert main(["-q", "experiment", "simulate", str(built), "-o", str(store)]) == 0
    report = ["-q", "report", "responses", str(store), "--resamples", "200"]
    assert main([*report, "-o", str(tmp_path / "ok"), "--manifest", str(built)]) == 0
    capsys.readouterr()
    # the same protocol built again another day: same clip ids, another manifest
    other = tmp_path / "other"
    os.environ["SOURCE_DATE_EPOCH"] = "1600000000"
    try:
        build_stimuli(project / "tiny.toml", other, jobs=1)
    finally:
        del os.environ["SOURCE_DATE_EPOCH"]
    assert main([*report, "-o", str(tmp_path / "no"), "--manifest", str(other)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not collected with this stimulus set" in err[0]
    assert not (tmp_path / "no").exists()
    # a manifest edited after the build
    forged = _copy(built, tmp_path)
    _edit(forged, lambda m: _first(m, role="main").update(snr_db=-5.0), reseal=False)
    assert main([*report, "-o", str(tmp_path / "no"), "--manifest", str(forged)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "was altered after the stimuli were built" in err[0]
