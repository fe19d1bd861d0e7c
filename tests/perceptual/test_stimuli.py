"""The stimulus generator end to end, on tiny synthetic recordings (perceptual.stimuli)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from avhead.cli import main
from perceptual.errors import ProtocolError, StimulusError
from perceptual.stimuli import build_stimuli, load_stimulus_set, plan_build

from ._media import tiny_protocol, write_tiny_project

PROTOCOL = tiny_protocol(noise_type="speech_shaped")


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    return write_tiny_project(tmp_path_factory.mktemp("stimproj"), PROTOCOL)


@pytest.fixture(scope="module")
def built(project) -> Path:
    out = project / "set"
    result = build_stimuli(project / "tiny.toml", out, jobs=1)
    assert result.n_clips == 2 * 2 * 2 * 2 + 1 and result.n_rendered == result.n_clips
    return out


def _hashes(folder: Path) -> dict[str, str]:
    return {c.id: c.sha256 for c in load_stimulus_set(folder)}


def test_manifest_and_clips(built):
    import av

    from avhead.video import read_clip

    stim = load_stimulus_set(built)
    assert stim.verify().ok
    assert len(stim.main) == 16 and len(stim.practice) == 1
    assert stim.protocol().name == "tiny" and stim.plan["n_tokens"] == 4
    assert stim.reference_noise is not None and stim.reference_noise.path.is_file()
    import soundfile as sf

    from perceptual.noise import rms_db

    ref, rate = sf.read(stim.reference_noise.path)
    assert rate == 16000 and ref.size == 10 * 16000
    assert rms_db(ref[rate:-rate]) == pytest.approx(stim.reference_noise.level_dbfs, abs=0.1)
    assert stim.reference_noise.level_dbfs == pytest.approx(-20.0)
    # opaque, unique names: nothing about the label, condition or SNR
    for clip in stim:
        assert re.fullmatch(r"clips/[0-9a-f]{20}\.mp4", clip.file)
        assert clip.measured_snr_db == pytest.approx(clip.snr_db, abs=0.2)
        assert clip.whole_clip_snr_db < clip.measured_snr_db
        assert clip.noise_level_dbfs == pytest.approx(-20.0, abs=0.01)
    assert {(c.label, c.condition, c.snr_db) for c in stim.main} == {
        (lab, cond, snr)
        for lab in ("ba", "da")
        for cond in ("audio_only", "natural")
        for snr in (-5.0, -15.0)
    }
    # container metadata carries nothing but the brand
    clip = stim.main[0]
    with av.open(str(clip.path)) as c:
        assert set(c.metadata) <= {"major_brand", "minor_version", "compatible_brands"}
        for s in c.streams:
            assert set(s.metadata) <= {"language", "handler_name", "vendor_id"}
    # frame count and duration; audio-only frames are blank
    decoded = read_clip(clip.path)
    assert decoded.n_frames == clip.n_frames
    assert clip.duration_s == pytest.approx(clip.n_frames / 25.0)
    ao = next(c for c in stim.main if c.condition == "audio_only")
    frames = read_clip(ao.path).frames
    assert np.abs(frames.astype(int) - 128).max() <= 2


def test_conditions_share_the_audio(built):
    from avhead.video import read_audio

    stim = load_stimulus_set(built)
    by_key: dict = {}
    for c in stim.main:
        by_key.setdefault((c.token, c.snr_db), []).append(c)
    for group in by_key.values():
        assert {c.condition for c in group} == {"audio_only", "natural"}
        a, b = (read_audio(c.path)[0] for c in group)
        np.testing.assert_array_equal(a, b)
        assert len({c.noise_seed for c in group}) == 1
    seeds = {c.noise_seed for c in stim.main}
    assert len(seeds) == 4 * 2  # one noise sample per (token, SNR)


def test_rerun_skips_and_repairs(built, project):
    before = _hashes(built)
    again = build_stimuli(project / "tiny.toml", built, jobs=1)
    assert again.n_rendered == 0 and again.n_skipped == 17
    victim = sorted(before)[3]
    (built / "clips" / f"{victim}.mp4").unlink()
    # left-overs of a killed build: a temporary file and a clip of another plan
    (built / "clips" / f".{victim}.mp4.tmp123.mp4").write_bytes(b"partial")
    (built / "clips" / "0123456789abcdef0123.mp4").write_bytes(b"stale")
    repaired = build_stimuli(project / "tiny.toml", built, jobs=1)
    assert repaired.n_rendered == 1
    assert _hashes(built) == before
    assert load_stimulus_set(built).verify().ok


@pytest.mark.slow
def test_parallel_build_gives_the_same_bytes(built, project, tmp_path):
    out = tmp_path / "par"
    build_stimuli(project / "tiny.toml", out, jobs=2)
    assert _hashes(out) == _hashes(built)


def test_folder_of_another_protocol_refused(built, project, tmp_path):
    other = tmp_path / "other.toml"
    other.write_text(
        PROTOCOL.replace('name = "tiny"', 'name = "other"').replace(
            'path = "rec"', f'path = "{project / "rec"}"'
        ),
        encoding="utf-8",
    )
    with pytest.raises(StimulusError, match=r"holds the stimulus set of protocol 'tiny'"):
        build_stimuli(other, built, jobs=1)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "thesis.pdf").write_bytes(b"%PDF")
    with pytest.raises(StimulusError, match=r"not empty and holds no stimulus set"):
        build_stimuli(other, foreign, jobs=1)
    assert sorted(p.name for p in foreign.iterdir()) == ["thesis.pdf"]


def test_plan_is_deterministic(project):
    a = plan_build(project / "tiny.toml")
    b = plan_build(project / "tiny.toml")
    assert [c.id for c in a.clips] == [c.id for c in b.clips]
    assert [c.noise_seed for c in a.clips] == [c.noise_seed for c in b.clips]
    assert a.gain_db == 0.0 and a.n_practice == 1
    # with a spare token per label, the practice clip uses one the main trials don't
    main_tokens = {c.token.id for c in a.clips if c.role == "main"}
    assert {c.token.id for c in a.clips if c.role == "practice"}.isdisjoint(main_tokens)


def test_loud_presentation_gets_one_gain(project, tmp_path):
    text = PROTOCOL.replace("[noise]", "[noise]\nlevel_dbfs = -3.0\npeak_limit_dbfs = -1.0")
    path = project / "loud.toml"
    path.write_text(text, encoding="utf-8")
    plan = plan_build(path)
    assert plan.gain_db < 0 and plan.max_peak_dbfs == pytest.approx(-1.0)
    levels = {round(c.noise_level_dbfs, 6) for c in plan.clips}
    assert len(levels) == 1 and levels.pop() == pytest.approx(-3.0 + plan.gain_db, abs=0.01)


def test_synthetic_conditions_need_their_inputs(project):
    text = PROTOCOL.replace('"natural"]', '"natural", "synthetic_audio"]')
    path = project / "syn.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ProtocolError, match=r"'synthetic_audio' needs an AV-HMM"):
        plan_build(path)
    path.write_text(text + '[head]\nname = "h.glb"\n[model]\npath = "none.avhmm"\n')
    with pytest.raises(StimulusError, match=r"AV-HMM file .*none.avhmm does not exist"):
        plan_build(path)


def test_cli_build_and_verify(built, project, tmp_path, capsys):
    out = tmp_path / "cli"
    shutil.copytree(built, out)
    assert main(["stimuli", "verify", str(out)]) == 0
    assert "OK, 18 files verified" in capsys.readouterr().out
    clip = sorted((out / "clips").iterdir())[0]
    data = bytearray(clip.read_bytes())
    data[-10] ^= 1
    clip.write_bytes(bytes(data))
    (sorted((out / "clips").iterdir())[1]).unlink()
    assert main(["stimuli", "verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert "1 missing, 1 altered" in text and f"altered:    clips/{clip.name}" in text
    assert main(["stimuli", "verify", str(tmp_path / "none")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["stimuli", "build", str(project / "tiny.toml"), "-o", str(out), "-q"]) == 0
    assert "2 rendered, 15 already there" in capsys.readouterr().out
    assert main(["stimuli", "verify", str(out)]) == 0
    assert main(["stimuli", "build", str(project / "tiny.toml"), "-o", str(out), "-j", "0"]) == 2
    assert "--jobs must be an integer >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_killed_build_restarts_to_the_same_set(built, project, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    root = Path(__file__).resolve().parents[2]
    cmd = [
        sys.executable,
        "-m",
        "avhead",
        "-q",
        "stimuli",
        "build",
        str(project / "tiny.toml"),
        "-o",
        str(out),
        "-j",
        "1",
    ]
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.Popen(cmd, cwd=root, env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        done = list((out / "clips").glob("[0-9a-f]*.mp4")) if (out / "clips").is_dir() else []
        if len(done) >= 5:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists()  # a partial set has no manifest
    with pytest.raises(StimulusError, match="expected a manifest"):
        load_stimulus_set(out)
    result = build_stimuli(project / "tiny.toml", out, jobs=1)
    assert 0 < result.n_rendered < 17
    assert _hashes(out) == _hashes(built)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["plan"]["n_main"] == 16


def test_missing_pipeline_parts_are_named(project, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: (
            None if name in ("avhead.tracking", "avhead.face.render") else real(name, *a)
        ),
    )
    text = PROTOCOL.replace('"natural"]', '"natural", "synthetic_true"]') + '[head]\nname = "h"\n'
    path = project / "true.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(
        StimulusError,
        match=r"synthetic_true need parts of the synthesis pipeline this installation lacks: "
        r"avhead.tracking \(the Candide-3 face tracker\), .*avhead.face.render",
    ):
        plan_build(path)


def test_practice_prefers_spare_tokens():
    from perceptual.protocol import parse_protocol
    from perceptual.stimulus_plan import _pick_practice
    from perceptual.tokens import Token

    text = PROTOCOL.replace("trials = 1", "trials = 4")
    protocol = parse_protocol(text)

    def tok(i, label):
        return Token(f"t{i}", label, Path("x"), f"t{i}")

    spare = [tok(0, "ba"), tok(1, "ba"), tok(2, "da")]
    main = [tok(3, "ba"), tok(4, "da")]
    picked = _pick_practice(protocol, spare, main)
    assert len(picked) == 4
    assert set(picked[:3]) == set(spare)  # every spare token before any main one
    assert {t.label for t in picked[:2]} == {"ba", "da"}  # new labels first
    assert picked[3] in main
    assert _pick_practice(protocol, [], [tok(5, "ba")]) == [tok(5, "ba")] * 4  # cycles
    assert (
        _pick_practice(parse_protocol(PROTOCOL.replace("trials = 1", "trials = 0")), spare, main)
        == []
    )
