"""The stimulus-set format: writer, loader, verify (perceptual.stimulus_set)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from perceptual.errors import StimulusError
from perceptual.stimulus_set import (
    StimulusSetWriter,
    load_stimulus_set,
    sha256_file,
)

ROOT = Path(__file__).resolve().parents[2]


def _make_set(root: Path, n: int = 4) -> list[dict]:
    text = (ROOT / "protocols" / "grid-letters.toml").read_text(encoding="utf-8")
    writer = StimulusSetWriter(
        root,
        {
            "protocol": {"name": "grid-letters", "sha256": "ab" * 32, "text": text},
            "model_sha256": "cd" * 32,
            "head": "lee-perry-smith",
            "seeds": {"protocol": 1025},
            "created": "2026-01-01T00:00:00+00:00",
            "avhead_version": "0.1.0",
            "plan": {"n_main": n - 1, "n_practice": 1},
        },
    )
    rows = []
    for i in range(n):
        cid = f"{i:02d}deadbeef"
        file = writer.clip_file(cid)
        path = root / file
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(bytes([i]) * (100 + i))
        rows.append(
            {
                "id": cid,
                "file": file,
                "sha256": sha256_file(path),
                "size_bytes": path.stat().st_size,
                "duration_s": 1.5,
                "n_frames": 37,
                "role": "practice" if i == 0 else "main",
                "condition": "natural",
                "snr_db": -10.0,
                "label": "b",
                "token": f"bbaf{i}n:b",
                "measured_snr_db": -10.01,
                "whole_clip_snr_db": -12.5,
                "speech_level_dbfs": -30.0,
                "noise_level_dbfs": -20.0,
                "gain_db": 0.0,
                "noise_seed": 7 + i,
                "face_box": [1, 2, 3, 4],
            }
        )
    writer.write(rows[::-1])
    return rows


def test_roundtrip(tmp_path):
    rows = _make_set(tmp_path)
    stim = load_stimulus_set(tmp_path)
    assert len(stim) == 4 and [c.id for c in stim] == sorted(r["id"] for r in rows)
    assert stim.protocol_name == "grid-letters" and stim.head == "lee-perry-smith"
    assert len(stim.main) == 3 and len(stim.practice) == 1
    clip = stim[rows[1]["id"]]
    assert clip.path == tmp_path / "clips" / f"{rows[1]['id']}.mp4"
    assert clip.measured_snr_db == pytest.approx(-10.01) and clip.noise_seed == 8
    assert clip.extra["face_box"] == [1, 2, 3, 4]
    assert stim.protocol().name == "grid-letters"
    report = stim.verify()
    assert report.ok, report.summary()
    assert "OK, 4 files" in report.summary()
    with open(tmp_path / "manifest.csv", newline="", encoding="utf-8") as fh:
        table = list(csv.DictReader(fh))
    assert [r["id"] for r in table] == [c.id for c in stim]
    assert table[0]["condition"] == "natural" and float(table[0]["snr_db"]) == -10.0
    with pytest.raises(StimulusError, match=r"has no clip 'nope'"):
        stim["nope"]


def test_verify_reports_missing_altered_unexpected(tmp_path):
    rows = _make_set(tmp_path)
    (tmp_path / rows[1]["file"]).unlink()
    altered = tmp_path / rows[2]["file"]
    data = bytearray(altered.read_bytes())
    data[0] ^= 0xFF  # same size, other bytes
    altered.write_bytes(bytes(data))
    (tmp_path / "clips" / "stray.mp4").write_bytes(b"x")
    with pytest.raises(StimulusError, match=r"1 clip files missing: clips/01deadbeef.mp4"):
        load_stimulus_set(tmp_path)
    stim = load_stimulus_set(tmp_path, check_files=False)
    report = stim.verify()
    assert not report.ok
    assert report.missing == (rows[1]["file"],)
    assert report.altered == (rows[2]["file"],)
    assert report.unexpected == ("clips/stray.mp4",)
    assert "1 missing, 1 altered, 1 unexpected" in report.summary()
    # without hashes, only sizes are compared: the same-size alteration goes unseen
    assert stim.verify(hashes=False).altered == ()


def test_size_change_detected_on_load(tmp_path):
    rows = _make_set(tmp_path)
    with open(tmp_path / rows[3]["file"], "ab") as fh:
        fh.write(b"more")
    with pytest.raises(StimulusError, match=r"1 clip files of another size: clips/03"):
        load_stimulus_set(tmp_path)


def test_count_problem(tmp_path):
    _make_set(tmp_path)
    meta = json.loads((tmp_path / "manifest.json").read_text())
    meta["plan"]["n_main"] = 5
    (tmp_path / "manifest.json").write_text(json.dumps(meta))
    report = load_stimulus_set(tmp_path).verify()
    assert not report.ok and "the plan has 5 main clips, the manifest lists 3" in report.summary()


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda m: m.update(format="other"), r"expected format 'avhead-stimuli'"),
        (lambda m: m.update(version=9), r"format version 1, found 9"),
        (lambda m: m.update(protocol={"name": "x"}), r"'protocol' must hold name, sha256"),
        (lambda m: m.update(clips={}), r"'clips' must be a list"),
        (lambda m: m["clips"][0].pop("sha256"), r"clips\[0\]: missing field 'sha256'"),
        (lambda m: m["clips"][0].update(role="warmup"), r"role' must be main or practice"),
        (lambda m: m["clips"][0].update(file="../x.mp4"), r"must be a path inside the set"),
        (lambda m: m["clips"][0].update(snr_db="loud"), r"clips\[0\]: malformed field"),
        (lambda m: m["clips"].append(dict(m["clips"][0])), r"appears twice"),
    ],
)
def test_bad_manifests(tmp_path, mutate, match):
    _make_set(tmp_path)
    meta = json.loads((tmp_path / "manifest.json").read_text())
    mutate(meta)
    (tmp_path / "manifest.json").write_text(json.dumps(meta))
    with pytest.raises(StimulusError, match=match):
        load_stimulus_set(tmp_path)


def test_not_a_set(tmp_path):
    with pytest.raises(StimulusError, match=r"does not exist"):
        load_stimulus_set(tmp_path / "none")
    with pytest.raises(StimulusError, match=r"expected a manifest manifest.json"):
        load_stimulus_set(tmp_path)
    (tmp_path / "manifest.json").write_text("{")
    with pytest.raises(StimulusError, match=r"not valid JSON"):
        load_stimulus_set(tmp_path)


def test_writer_rejects_incomplete(tmp_path):
    with pytest.raises(StimulusError, match=r"needs a 'plan' field"):
        StimulusSetWriter(tmp_path, {"protocol": {}})
    writer = StimulusSetWriter(tmp_path, {"protocol": {}, "plan": {}})
    with pytest.raises(StimulusError, match=r"lacks 'sha256'"):
        writer.write([{"id": "a", "file": "clips/a.mp4"}])
    assert not (tmp_path / "manifest.json").exists()


def test_manifest_without_sizes(tmp_path):
    rows = _make_set(tmp_path)
    meta = json.loads((tmp_path / "manifest.json").read_text())
    for clip in meta["clips"]:
        del clip["size_bytes"]
    (tmp_path / "manifest.json").write_text(json.dumps(meta))
    with open(tmp_path / rows[1]["file"], "ab") as fh:
        fh.write(b"x")
    stim = load_stimulus_set(tmp_path)  # no sizes recorded: no size check on load
    assert stim[rows[1]["id"]].size_bytes == -1
    assert stim.verify().altered == (rows[1]["file"],)  # the hash still catches it
