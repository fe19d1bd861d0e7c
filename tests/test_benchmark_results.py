"""Recorded benchmark results mean the same on every checkout: no machine's absolute paths."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = sorted((ROOT / "benchmarks" / "results").glob("**/*.json"))


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield from _strings(k)
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


@pytest.mark.parametrize("path", RESULTS, ids=lambda p: p.name)
def test_results_record_no_absolute_paths(path):
    data = json.loads(path.read_text(encoding="utf-8"))
    absolute = [s for s in _strings(data) if s.startswith(("/", "~")) and "/" in s[1:]]
    assert absolute == [], f"{path.name} records absolute paths: {absolute[:3]}"


def test_portable_path(tmp_path, monkeypatch):
    from avhead.data import portable_path

    monkeypatch.setenv("AVHEAD_DATA", str(tmp_path / "data"))
    assert portable_path(tmp_path / "data" / "grid" / "x.mpg", base=ROOT) == "data:grid/x.mpg"
    assert portable_path(ROOT / "docs" / "a.md", base=ROOT) == "docs/a.md"
    assert portable_path(ROOT.parent / "cache" / "c", base=ROOT) == "../cache/c"
    monkeypatch.delenv("AVHEAD_DATA")
    assert portable_path("rel/file", base=Path.cwd()) == "rel/file"


def test_a_baseline_records_its_paths_relative_to_itself(tmp_path, monkeypatch):
    from analysis.check import write_baseline

    monkeypatch.delenv("AVHEAD_DATA", raising=False)
    out = write_baseline(
        tmp_path / "ci" / "baseline.json",
        {"model": str(tmp_path / "models" / "m.avhmm"), "corpus": str(tmp_path / "corpus")},
    )
    data = json.loads(out.read_text())
    assert data == {"model": "../models/m.avhmm", "corpus": "../corpus"}
