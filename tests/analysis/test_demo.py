"""The demo pipeline at a reduced size: every stage of `make demo` fits together."""

import json
import tomllib

import pytest

from analysis.demo import REPO_PROTOCOLS, DemoConfig, _reduced_protocol, _to_toml
from avhead.cli import main


@pytest.mark.parametrize("name", ["grid-letters.toml", "terissi2011.toml"])
def test_protocol_toml_round_trip(name):
    data = tomllib.loads((REPO_PROTOCOLS / name).read_text(encoding="utf-8"))
    assert tomllib.loads(_to_toml(data)) == data


def test_reduced_protocol_keeps_only_the_chosen_labels(tmp_path):
    config = DemoConfig(output=tmp_path, labels=("f", "m"), snrs_db=(-10.0,), participants=2)
    path = _reduced_protocol(
        config, tmp_path / "grid", tmp_path / "protocol.toml", tmp_path / "m.avhmm"
    )
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    assert data["response"]["labels"] == ["f", "m"]
    assert set(data["response"]["display"]) == {"f", "m"}
    assert set(data["tokens"]["words"]) == {"f", "m"}
    assert data["snrs_db"] == [-10.0] and data["participants"] == 2
    assert data["tokens"]["path"] == str(tmp_path / "grid")
    assert data["model"] == {"path": str(tmp_path / "m.avhmm")}
    from perceptual.protocol import load_protocol

    assert load_protocol(path).response.labels == ("f", "m")


def test_bad_options_exit_2(tmp_path, capsys):
    assert main(["demo", "-o", str(tmp_path), "--jobs", "0"]) == 2
    assert "--jobs must be an integer >= 1, got 0" in capsys.readouterr().err
    assert main(["demo", "-o", str(tmp_path), "--protocol", str(tmp_path / "none.toml")]) == 2
    assert "none.toml not found" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.realdata
def test_small_demo_runs_every_stage_then_caches(data_dir, tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--small", "-o", str(out), "--jobs", "2", "-q"]) == 0
    first = capsys.readouterr().out
    for stage in (
        "build the GRID s1 corpus",
        "train the AV-HMM",
        "AMSE / ACC",
        "animate lee-perry-smith, ict-facekit",
        "build the stimulus set",
        "simulated participants",
        "model report",
        "Table-1 report",
    ):
        assert stage in first, stage
    assert "Table 1 (simulated participants)" in first and "C_V" in first
    for path in (
        "corpus/corpus.json",
        "model.avhmm",
        "talk-lee-perry-smith.mp4",
        "talk-ict-facekit.mp4",
        "stimuli/manifest.json",
        "responses.sqlite",
        "report/report.html",
        "report-model/report.html",
    ):
        assert (out / path).exists(), path
    manifest = json.loads((out / "stimuli" / "manifest.json").read_text())
    assert {c["condition"] for c in manifest["clips"]} == {
        "audio_only",
        "natural",
        "synthetic_audio",
        "synthetic_true",
    }

    # A second run reuses every cached stage.
    assert main(["demo", "--small", "-o", str(out), "--jobs", "2", "-q"]) == 0
    second = capsys.readouterr().out
    assert second.count("up to date, skipped") == 8
