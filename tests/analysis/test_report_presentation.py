"""The report's methods table of how each session was presented (audio output, level, sync)."""

import json
import sqlite3

import pytest

from analysis.store import presentation_rows, read_presentation
from avhead.cli import main
from tests.analysis.test_store import make_store

PRESENTATION = """
CREATE TABLE presentation (id INTEGER PRIMARY KEY, session TEXT NOT NULL, t_utc TEXT NOT NULL,
    key TEXT NOT NULL, value TEXT NOT NULL);
"""


@pytest.fixture
def small(simulated):
    frame, _ = simulated
    return frame[frame["participant"].isin(["P01", "P02", "P03"])]


def _add(path, rows):
    con = sqlite3.connect(path)
    con.executescript(PRESENTATION)
    con.executemany(
        "INSERT INTO presentation (session, t_utc, key, value) VALUES (?, 't', ?, ?)",
        [(s, k, json.dumps(v)) for s, k, v in rows],
    )
    con.commit()
    con.close()


@pytest.mark.slow  # a whole report (~20 s)
def test_methods_table_names_level_silence_and_sync(tmp_path, small):
    path = make_store(tmp_path / "r.sqlite", small)
    device = {"name": "USB Audio", "sample_rate": 48000, "channels": 2, "latency_ms": 21.3}
    _add(path, [
        ("S0", "audio", {**device, "silent": False}),
        ("S0", "level", {"calibrated": True, "db_spl": 65.0, "weighting": "A"}),
        ("S0", "sync_check", {"n": 20, "median_ms": 12.5}),
        ("S1", "audio", {"silent": True}),
        ("S1", "level", {"calibrated": False}),
        ("S2", "level", {"calibrated": True, "db_spl": 60.0, "weighting": "A"}),
        ("S2", "level", {"calibrated": True, "db_spl": 62.5, "weighting": "Z"}),  # the latest
    ])  # fmt: skip
    table = presentation_rows(read_presentation(path)).set_index("participant")
    assert table.loc["P01", "presentation level"] == "65.0 dB SPL (A-weighted)"
    assert table.loc["P01", "audio output"] == "USB Audio (48000 Hz, 2 ch, latency 21 ms)"
    assert table.loc["P01", "audio-video offset"].startswith("median 12.5 ms over 20 (photodiode")
    assert table.loc["P02", "audio output"].startswith("SILENT")
    assert table.loc["P02", "presentation level"] == "level not calibrated"
    assert table.loc["P03", "presentation level"] == "62.5 dB SPL (Z-weighted)"
    assert main(["report", str(path), "-o", str(tmp_path / "rep"), "--resamples", "200", "-q"]) == 0
    html = (tmp_path / "rep" / "report.html").read_text(encoding="utf-8")
    assert "Methods: presentation" in html and "level not calibrated" in html
    assert "Some sessions were silent" in html and "65.0 dB SPL (A-weighted)" in html


class _Page:
    """Records what a report section adds (a stand-in for ReportBuilder)."""

    def __init__(self):
        self.parts = []

    def add_note(self, html):
        self.parts.append(("note", html))

    def add_section(self, html):
        self.parts.append(("section", html))

    def add_table(self, frame, *, caption, **_):
        self.parts.append(("table", caption))


def _section(source):
    from types import SimpleNamespace

    from analysis.report import _section_presentation

    page = _Page()
    _section_presentation(page, SimpleNamespace(responses=SimpleNamespace(source=source)), None)
    return page.parts


def test_a_store_without_the_table_says_level_not_calibrated(tmp_path, small):
    path = make_store(tmp_path / "r.sqlite", small)
    assert read_presentation(path) == {}
    assert _section(str(path)) == [("note", "Presentation: not recorded (level not calibrated).")]
    assert _section(str(tmp_path / "responses.csv")) == []  # a CSV has no such table
