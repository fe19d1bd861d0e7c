"""Reading a response store by its documented schema (docs/experiment.md)."""

import json
import sqlite3

import pytest

from analysis.errors import AnalysisError
from analysis.responses import load_responses
from avhead.cli import main

SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE sessions (
    session TEXT PRIMARY KEY, participant TEXT NOT NULL UNIQUE, kind TEXT NOT NULL,
    protocol_name TEXT NOT NULL, protocol_sha256 TEXT NOT NULL, stimuli_sha256 TEXT NOT NULL,
    stimuli_path TEXT NOT NULL, seed INTEGER NOT NULL, randomisation TEXT NOT NULL,
    response_labels TEXT NOT NULL, participant_info TEXT NOT NULL, app_version TEXT NOT NULL,
    n_trials INTEGER NOT NULL, created_utc TEXT NOT NULL, status TEXT NOT NULL, ended_utc TEXT);
CREATE TABLE trials (
    session TEXT NOT NULL, trial INTEGER NOT NULL, role TEXT NOT NULL, main_index INTEGER,
    block INTEGER NOT NULL, repetition INTEGER NOT NULL, stimulus_id TEXT NOT NULL,
    stimulus_file TEXT NOT NULL, condition TEXT NOT NULL, snr_db REAL,
    stimulus_label TEXT NOT NULL, token TEXT NOT NULL, break_before INTEGER NOT NULL,
    PRIMARY KEY (session, trial));
CREATE TABLE responses (
    session TEXT NOT NULL, trial INTEGER NOT NULL, participant TEXT NOT NULL,
    stimulus_id TEXT NOT NULL, response TEXT NOT NULL, correct INTEGER NOT NULL,
    rt_ms REAL NOT NULL, input TEXT NOT NULL, trial_onset_utc TEXT NOT NULL,
    clip_onset_ms REAL, av_offset_ms REAL, response_utc TEXT NOT NULL, app_version TEXT NOT NULL,
    protocol_sha256 TEXT NOT NULL, PRIMARY KEY (session, trial));
CREATE TABLE events (id INTEGER PRIMARY KEY, session TEXT NOT NULL, t_utc TEXT NOT NULL,
    kind TEXT NOT NULL, detail TEXT NOT NULL DEFAULT '');
"""

LABELS = [c + v for c in ("b", "d", "f", "k", "m", "p", "s", "t", "sh") for v in ("a", "i", "u")]


def make_store(path, frame, *, kinds=None, protocols=None, version="1", labels=None, answered=None):
    con = sqlite3.connect(path)
    con.executescript(SCHEMA)
    con.executemany(
        "INSERT INTO meta VALUES (?, ?)", [("format", "avhead-responses"), ("version", version)]
    )
    for k, (participant, rows) in enumerate(frame.groupby("participant", sort=True)):
        session = f"S{k}"
        kind = (kinds or {}).get(participant, "human")
        sha = (protocols or {}).get(participant, "ab" * 32)
        con.execute(
            "INSERT INTO sessions VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (
                session,
                participant,
                kind,
                "terissi2011",
                sha,
                "cd" * 32,
                "/stimuli",
                1,
                "full",
                json.dumps(labels or LABELS),
                "{}",
                "0.1",
                len(rows) + 1,
                f"2026-01-0{k % 9 + 1}",
                "completed",
                None,
            ),
        )
        # one practice trial first
        con.execute(
            "INSERT INTO trials VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (
                session,
                1,
                "practice",
                None,
                0,
                0,
                "prac",
                "clips/prac.mp4",
                "natural",
                None,
                "ba",
                "ba",
                0,
            ),
        )
        con.execute(
            "INSERT INTO responses VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
            (
                session,
                1,
                participant,
                "prac",
                "da",
                0,
                900.0,
                "mouse",
                "t",
                None,
                None,
                "t",
                "0.1",
                sha,
            ),
        )
        for i, row in enumerate(rows.itertuples(), start=2):
            con.execute(
                "INSERT INTO trials VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    session,
                    i,
                    "main",
                    i - 2,
                    0,
                    0,
                    row.stimulus_id,
                    "clips/x.mp4",
                    row.condition,
                    row.snr_db,
                    row.stimulus_label,
                    row.token,
                    0,
                ),
            )
            if answered is not None and i - 2 >= answered:
                continue  # planned, not answered yet
            con.execute(
                "INSERT INTO responses VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (
                    session,
                    i,
                    participant,
                    row.stimulus_id,
                    row.response,
                    int(row.correct),
                    row.rt_ms,
                    "mouse",
                    "t",
                    None,
                    None,
                    "t",
                    "0.1",
                    sha,
                ),
            )
    con.commit()
    con.close()
    return path


@pytest.fixture
def small(simulated):
    frame, _ = simulated
    return frame[frame["participant"].isin(["P01", "P02", "P03", "P04"])]


def test_read_store(tmp_path, small):
    path = make_store(tmp_path / "r.sqlite", small)
    before = path.read_bytes()
    r = load_responses(path)
    assert path.read_bytes() == before  # read-only
    assert len(r.trials) == len(small) and r.n_practice == 4
    assert r.labels.name == "terissi2011" and len(r.labels.labels) == 27
    assert r.participants == ("P01", "P02", "P03", "P04")
    mine = r.trials.sort_values(["participant", "trial"])["response"].tolist()
    theirs = small.sort_values(["participant", "trial"])["response"].tolist()
    assert mine == theirs


def test_unanswered_trials_are_left_out(tmp_path, small):
    r = load_responses(make_store(tmp_path / "r.sqlite", small, answered=100))
    assert len(r.trials) == 4 * 100


def test_store_report_cli(tmp_path, small, capsys):
    path = make_store(tmp_path / "r.sqlite", small)
    assert (
        main(
            [
                "report",
                "responses",
                str(path),
                "-o",
                str(tmp_path / "rep"),
                "--resamples",
                "200",
                "-q",
            ]
        )
        == 0
    )
    assert "Table 1 (4 participants" in capsys.readouterr().out


def test_not_a_store(tmp_path):
    path = tmp_path / "x.sqlite"
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE t (a)")
    con.commit()
    con.close()
    with pytest.raises(AnalysisError, match="not an avhead response store"):
        load_responses(path)


def test_wrong_version(tmp_path, small):
    with pytest.raises(AnalysisError, match="version '3' is not supported"):
        load_responses(make_store(tmp_path / "r.sqlite", small, version="3"))


def test_mixed_kinds(tmp_path, small):
    path = make_store(tmp_path / "r.sqlite", small, kinds={"P02": "simulated"})
    with pytest.raises(AnalysisError, match="mixes human and simulated sessions"):
        load_responses(path)
    assert load_responses(path, kind="simulated").participants == ("P02",)
    assert len(load_responses(path, kind="human").participants) == 3
    with pytest.raises(AnalysisError, match="kind must be one of"):
        load_responses(path, kind="robot")


def test_cli_mixed_kinds(tmp_path, small, capsys):
    path = make_store(tmp_path / "r.sqlite", small, kinds={"P02": "simulated"})
    assert main(["report", "responses", str(path), "-o", str(tmp_path / "rep")]) == 2
    assert "--kind" in capsys.readouterr().err
    assert not (tmp_path / "rep").exists()


def test_mixed_protocols(tmp_path, small):
    path = make_store(tmp_path / "r.sqlite", small, protocols={"P03": "ef" * 32})
    with pytest.raises(AnalysisError, match="different protocols"):
        load_responses(path)


def test_store_labels_are_enforced(tmp_path, small):
    path = make_store(tmp_path / "r.sqlite", small, labels=[x for x in LABELS if x != "ba"])
    with pytest.raises(
        AnalysisError, match=r"outside the response set terissi2011 .*session S\d trial"
    ):
        load_responses(path)


def test_empty_store(tmp_path, small):
    path = make_store(tmp_path / "r.sqlite", small.iloc[:0])
    with pytest.raises(AnalysisError, match="holds no sessions"):
        load_responses(path)


def test_corrupt_sqlite(tmp_path):
    path = tmp_path / "r.sqlite"
    path.write_bytes(b"SQLite format 3\x00" + b"\xff" * 200)
    with pytest.raises(AnalysisError, match=r"r\.sqlite"):
        load_responses(path)


def test_csv_kind_filter(tmp_path, small):
    frame = small.assign(
        kind=["human" if p != "P02" else "simulated" for p in small["participant"]]
    )
    path = tmp_path / "r.csv"
    frame.to_csv(path, index=False)
    assert load_responses(path, kind="simulated").participants == ("P02",)
    with pytest.raises(AnalysisError, match="no rows of kind 'robot'"):
        load_responses(path, kind="robot")
    small.to_csv(path, index=False)
    with pytest.raises(AnalysisError, match="has no kind column"):
        load_responses(path, kind="human")
