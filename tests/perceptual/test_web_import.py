"""``avhead experiment import``: jsPsych records into the store, and every refusal (nothing stored).

The records are written here the way the site writes them (``avhead-session``,
``avhead-screening``, ``avhead-trial``, among jsPsych's own rows); the browser test imports a file
the real page downloaded.
"""

from __future__ import annotations

import csv
import json
import sqlite3
import subprocess
import sys

import pytest

from avhead.errors import ConfigError
from perceptual.errors import StoreError
from tests.perceptual.web_helpers import REPO, tiny_set


@pytest.fixture(scope="module")
def stimuli(tmp_path_factory):
    folder, _ = tiny_set(tmp_path_factory.mktemp("webimp") / "set")
    return folder


def _protocol_and_plan(stimuli, code):
    from perceptual.protocol import parse_protocol
    from perceptual.trials import ClipSpec, plan_session

    manifest = json.loads((stimuli / "manifest.json").read_text("utf-8"))
    protocol = parse_protocol(manifest["protocol"]["text"])
    return protocol, plan_session(
        protocol, [ClipSpec.from_clip(c) for c in manifest["clips"]], code
    )


def records(stimuli, code="P-IMP01", *, n=None, passed=True, digest=None):
    """What the page stores for one participant (plus jsPsych's own rows)."""
    from perceptual.web.screening import screening_key
    from perceptual.web.site import stimulus_digest

    protocol, plan = _protocol_and_plan(stimuli, code)
    key = screening_key(protocol)
    head = [t["answer"] for t in key["headphone"]["trials"]]
    if not passed:
        head = [(a + 1) % 3 for a in head]
    out = [
        {"trial_type": "html-button-response", "trial_index": 0, "rt": 500, "response": 0},
        {"trial_type": "avhead-session", "participant": code, "mode": "online",
         "participant_info_json": json.dumps({"age": 22}), "protocol_name": protocol.name,
         "protocol_sha256": protocol.sha256, "stimuli_sha256": digest or stimulus_digest(stimuli),
         "created_utc": "2026-01-05T09:59:00.000Z", "environment_json": "{}"},
        {"trial_type": "avhead-screening", "participant": code,
         "headphone_answers_json": json.dumps(head),
         "sound_answers_json": json.dumps([t["answer"] for t in key["sound"]["trials"]]),
         "passed": passed, "completed_utc": "2026-01-05T10:00:00.000Z"},
    ]  # fmt: skip
    if passed:
        for t in plan[: len(plan) if n is None else n]:
            out.append(
                {"trial_type": "avhead-trial", "participant": code, "trial": t.index,
                 "stimulus_id": t.stimulus_id, "response": t.label, "rt_ms": 700.5,
                 "input": "mouse", "trial_onset_utc": "2026-01-05T10:01:00.000Z",
                 "response_utc": "2026-01-05T10:01:02.000Z", "clip_onset_ms": 14.5,
                 "timing_method": "requestVideoFrameCallback"}
            )  # fmt: skip
    return out


def _write(path, rows):
    path.write_text(json.dumps(rows), "utf-8")
    return path


def _import(path, stimuli, store):
    from perceptual.web.importer import import_jspsych

    return import_jspsych(path, stimuli=stimuli, store=store)


def test_json_import_complete_partial_and_screened_out(stimuli, tmp_path):
    from perceptual.store import ResponseStore

    rows = (
        records(stimuli)
        + records(stimuli, "P-IMP02", n=3)
        + records(stimuli, "P-IMP03", passed=False)
    )
    summary = _import(_write(tmp_path / "d.json", rows), stimuli, tmp_path / "s.sqlite")
    assert summary.startswith(
        "imported 3 participants (1 completed, 1 interrupted, 1 screened out)"
    )
    with ResponseStore(tmp_path / "s.sqlite", create=False) as store:
        one, two = store.find_session("P-IMP01"), store.find_session("P-IMP02")
        assert one.status == "completed" and two.status == "interrupted"
        assert one.mode == two.mode == "online" and one.created_utc == "2026-01-05T09:59:00.000Z"
        assert store.first_unanswered(two.session) == 3
        assert store.find_session("P-IMP03") is None
        assert store.screening("P-IMP03")["passed"] is False
        frame = store.to_dataframe()
    assert frame["correct"].eq(1).all() and set(frame["mode"]) == {"online"}


def test_csv_import(stimuli, tmp_path):
    rows = records(stimuli)
    columns = sorted({k for r in rows for k in r})
    with open(tmp_path / "d.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, columns)
        writer.writeheader()
        for r in rows:  # jsPsych writes true/false and empty cells
            writer.writerow({k: str(v).lower() if isinstance(v, bool) else v for k, v in r.items()})
    summary = _import(tmp_path / "d.csv", stimuli, tmp_path / "s.sqlite")
    assert "1 completed" in summary


def _mutate(rows, kind, index, **changes):
    hits = [r for r in rows if r["trial_type"] == kind]
    hits[index].update(changes)
    return rows


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda s: records(s, digest="0" * 64), "manifest sha256 000000000000"),
        (lambda s: _mutate(records(s), "avhead-session", 0, protocol_sha256="ab" * 32),
         "another protocol"),
        (lambda s: [r for r in records(s) if r.get("trial") != 2],
         r"answered trials are \[0, 1, 3"),
        (lambda s: _mutate(records(s), "avhead-trial", 3,
                           stimulus_id=records(s)[-1]["stimulus_id"]), "not the planned"),
        (lambda s: _mutate(records(s), "avhead-trial", 1, response="zu"), "not a label"),
        (lambda s: _mutate(records(s), "avhead-trial", 1, rt_ms="fast"), "must be a number"),
        (lambda s: _mutate(records(s), "avhead-trial", 1, input="simulated"), "mouse or key"),
        (lambda s: _mutate(records(s), "avhead-screening", 0, passed=False), "give passed=True"),
        (lambda s: _mutate(records(s), "avhead-screening", 0, headphone_answers_json="[1]"),
         "expected a list of 6"),
        (lambda s: [r for r in records(s) if r["trial_type"] != "avhead-session"],
         "no avhead-session"),
        (lambda s: [*records(s), {**records(s)[5], "response": "di"}], "answered trial 2 twice"),
        (lambda s: _mutate(records(s), "avhead-trial", 0, participant="Jane Doe"), "pseudonym"),
    ],
)  # fmt: skip
def test_bad_files_are_refused_whole(stimuli, tmp_path, make, match):
    good = records(stimuli, "P-IMP09")
    rows = good + make(stimuli)  # a good participant first: it must not be stored either
    store = tmp_path / "s.sqlite"
    with pytest.raises(StoreError, match=match):
        _import(_write(tmp_path / "d.json", rows), stimuli, store)
    if store.exists():
        con = sqlite3.connect(store)
        assert con.execute("SELECT COUNT(*) FROM sessions").fetchone()[0] == 0
        con.close()


def test_participant_already_in_store_and_bad_files(stimuli, tmp_path):
    path = _write(tmp_path / "d.json", records(stimuli))
    _import(path, stimuli, tmp_path / "s.sqlite")
    with pytest.raises(StoreError, match="already in"):
        _import(path, stimuli, tmp_path / "s.sqlite")
    (tmp_path / "x.txt").write_text("[]")
    with pytest.raises(StoreError, match=r"expected jsPsych data as \.json or \.csv"):
        _import(tmp_path / "x.txt", stimuli, tmp_path / "t.sqlite")
    _write(tmp_path / "k.json", [{"trial_type": "html-keyboard-response"}])
    with pytest.raises(StoreError, match="no avhead records"):
        _import(tmp_path / "k.json", stimuli, tmp_path / "t.sqlite")
    (tmp_path / "b.json").write_text("{oops")
    with pytest.raises(StoreError, match="not JSON"):
        _import(tmp_path / "b.json", stimuli, tmp_path / "t.sqlite")
    with pytest.raises(StoreError, match="neither a stimulus set"):
        _import(path, tmp_path, tmp_path / "t.sqlite")


def test_cli_import_error_is_one_line(stimuli, tmp_path):
    path = _write(tmp_path / "d.json", records(stimuli, digest="f" * 64))
    out = subprocess.run(
        [sys.executable, "-m", "avhead", "experiment", "import", str(path), "--stimuli",
         str(stimuli), "-o", str(tmp_path / "s.sqlite")],
        capture_output=True, text=True, cwd=REPO, check=False,
    )  # fmt: skip
    assert out.returncode == 2
    assert out.stderr.startswith("avhead: error:") and len(out.stderr.strip().splitlines()) == 1


def test_version1_store_is_upgraded_in_place(tmp_path):
    from perceptual import store as store_module
    from perceptual.store import ResponseStore
    from perceptual.trials import Trial

    path = tmp_path / "old.sqlite"
    schema_v1 = store_module._SCHEMA.replace(
        ",\n    mode             TEXT NOT NULL DEFAULT 'lab' CHECK (mode IN ('lab', 'online'))", ""
    )
    assert "mode" not in schema_v1.split("CREATE TABLE trials")[0]
    con = sqlite3.connect(path)
    con.executescript(schema_v1)
    con.execute("INSERT INTO meta VALUES ('format', 'avhead-responses'), ('version', '1')")
    con.execute(
        "INSERT INTO sessions VALUES ('s-1', 'P01', 'human', 'tiny', 'p', 'm', '/x', 1, 'full', "
        "'[\"ba\"]', '{}', '0', 1, '2026-01-01T00:00:00+00:00', 'running', NULL)"
    )
    con.commit()
    con.close()
    with ResponseStore(path, create=False) as store:
        assert store.find_session("P01").mode == "lab"
        store.record_screening("P02", passed=False, result={}, protocol_sha256="p",
                               stimuli_sha256="m")  # fmt: skip
        trial = Trial(0, "main", 0, 1, 0, "c1", "clips/c1.mp4", "natural", -5.0, "ba", "t")
        store.create_session(
            participant="P03", trials=[trial], protocol_name="tiny", protocol_sha256="p",
            stimuli_sha256="m", stimuli_path="/x", seed=1, randomisation="full",
            response_labels=["ba"], mode="online",
        )  # fmt: skip
        # a bad argument is a ConfigError, as everywhere (the validation kit)
        with pytest.raises(ConfigError, match="mode must be one of lab, online"):
            store.create_session(
                participant="P04", trials=[trial], protocol_name="tiny", protocol_sha256="p",
                stimuli_sha256="m", stimuli_path="/x", seed=1, randomisation="full",
                response_labels=["ba"], mode="remote",
            )  # fmt: skip
    con = sqlite3.connect(path)
    assert con.execute("SELECT value FROM meta WHERE key = 'version'").fetchone()[0] == "2"
    con.close()
