"""The online server refuses malformed and out-of-order posts, storing nothing; the site builder.

Most checks call :class:`perceptual.web.server.SiteApp` directly (the API without HTTP); the
HTTP layer (content type, body size, non-JSON, NaN, files that are never served) is checked on
the real ``avhead experiment serve`` subprocess.
"""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from avhead.errors import ConfigError
from tests.perceptual.web_helpers import REPO, build, served, tiny_set

CODE = "P-SRV01"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("websrv")
    stimuli, _ = tiny_set(root / "set")
    return build(stimuli, root / "site")


@pytest.fixture
def app(site, tmp_path):
    from perceptual.web.server import SiteApp

    app = SiteApp(site, tmp_path / "responses.sqlite")
    yield app
    app.close()


def _counts(path: Path) -> tuple[int, int, int, int]:
    con = sqlite3.connect(path)
    try:
        return tuple(
            con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
            for t in ("sessions", "trials", "responses", "screening")
        )
    finally:
        con.close()


def _good_answers(app) -> dict:
    key = app.config["screening"]
    return {
        "headphone": [t["answer"] for t in key["headphone"]["trials"]],
        "sound": [t["answer"] for t in key["sound"]["trials"]],
    }


def _started(app, code=CODE) -> dict:
    assert app.handle("/api/start", {"participant": code, "participant_info": {"age": 30}}) == {
        "status": "new"
    }
    out = app.handle(
        "/api/screening",
        {"participant": code, "participant_info": {"age": 30}, "answers": _good_answers(app)},
    )
    assert out["passed"] and out["next"] == 0
    return out


def _trial_body(state, index, **changes) -> dict:
    trial = state["trials"][index]
    body = {
        "session": state["session"], "participant": CODE, "trial": index,
        "stimulus_id": trial["stimulus_id"], "response": "ba", "rt_ms": 812.5, "input": "key",
        "trial_onset_utc": "2026-01-05T10:00:00.123Z", "clip_onset_ms": 12.3,
        "timing_method": "requestVideoFrameCallback",
    }  # fmt: skip
    body.update(changes)
    return {k: v for k, v in body.items() if v is not _DROP}


_DROP = object()


def test_a_session_through_the_api(app):
    from perceptual.trials import plan_session

    state = _started(app)
    planned = plan_session(app.protocol, app.clips, CODE)
    assert [t["stimulus_id"] for t in state["trials"]] == [t.stimulus_id for t in planned]
    # the page learns practice labels (for feedback) but never a main trial's label
    assert all(("label" in t) == (t["role"] == "practice") for t in state["trials"])
    for i in range(3):
        ack = app.handle("/api/trial", _trial_body(state, i))
        assert ack == {"ok": True, "trial": i, "next": i + 1}
    # a reload: /api/start resumes at the first unanswered trial
    again = app.handle("/api/start", {"participant": CODE, "participant_info": {"age": 30}})
    assert again["status"] == "resumed" and again["next"] == 3 and again["answered"] == [0, 1, 2]
    for i in range(3, len(state["trials"])):
        app.handle("/api/trial", _trial_body(state, i))
    record = app.store.find_session(CODE)
    assert record.status == "completed" and record.mode == "online"
    with pytest.raises(Exception, match="already completed"):
        app.handle("/api/start", {"participant": CODE, "participant_info": {"age": 30}})


BAD_TRIALS = [
    ("not an object", lambda s: [1, 2], 400, "expected a JSON object"),
    ("missing field", lambda s: _trial_body(s, 0, rt_ms=_DROP), 400, "missing field.*rt_ms"),
    ("unknown field", lambda s: {**_trial_body(s, 0), "correct": 1}, 400, "unknown field.*correct"),
    ("trial as text", lambda s: _trial_body(s, 0, trial="0"), 400, "trial must be an integer"),
    ("trial as bool", lambda s: _trial_body(s, 0, trial=False), 400, "trial must be an integer"),
    ("rt negative", lambda s: _trial_body(s, 0, rt_ms=-1), 400, r"rt_ms must be within"),
    ("rt infinite", lambda s: _trial_body(s, 0, rt_ms=float("inf")), 400, "finite number"),
    ("rt as text", lambda s: _trial_body(s, 0, rt_ms="800"), 400, "finite number"),
    ("unknown stimulus", lambda s: _trial_body(s, 0, stimulus_id="deadbeef"), 400,
     "not a clip of this stimulus set"),
    ("unknown response", lambda s: _trial_body(s, 0, response="zu"), 400, "not one of the"),
    ("simulated input", lambda s: _trial_body(s, 0, input="simulated"), 400, "input must be"),
    ("onset not a time", lambda s: _trial_body(s, 0, trial_onset_utc="yesterday"), 400, "ISO"),
    ("onset without zone", lambda s: _trial_body(s, 0, trial_onset_utc="2026-01-05T10:00:00"),
     400, "time zone"),
    ("clip onset huge", lambda s: _trial_body(s, 0, clip_onset_ms=1e9), 400, "clip_onset_ms"),
    ("timing method", lambda s: _trial_body(s, 0, timing_method="guess"), 400, "timing_method"),
    ("out of order (ahead)", lambda s: _trial_body(s, 2), 409, "out of order.*is 0"),
    ("wrong stimulus for the trial",
     lambda s: _trial_body(s, 0, stimulus_id=s["trials"][1]["stimulus_id"]), 409, "presents"),
    ("unknown session", lambda s: _trial_body(s, 0, session="s-000000000000"), 404, "no online"),
    ("other participant", lambda s: _trial_body(s, 0, participant="P-OTHER"), 403, "is not"),
    ("participant a name", lambda s: _trial_body(s, 0, participant="Jane Doe"), 400, "pseudonym"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("what", "make", "status", "match"), BAD_TRIALS, ids=[b[0] for b in BAD_TRIALS]
)
def test_bad_trial_posts_are_refused_and_nothing_is_stored(app, what, make, status, match):
    from perceptual.web.server import ApiError

    state = _started(app)
    before = _counts(app.store.path)
    with pytest.raises(ApiError, match=match) as info:
        app.handle("/api/trial", make(state))
    assert info.value.status == status
    assert _counts(app.store.path) == before


def test_replayed_trial_is_refused(app):
    from perceptual.web.server import ApiError

    state = _started(app)
    app.handle("/api/trial", _trial_body(state, 0))
    before = _counts(app.store.path)
    with pytest.raises(ApiError, match=r"out of order.*is 1") as info:
        app.handle("/api/trial", _trial_body(state, 0, response="di"))
    assert info.value.status == 409 and _counts(app.store.path) == before
    assert app.store.to_dataframe()["response"].tolist() == ["ba"]


def test_screening_out_is_stored_and_final(app):
    from perceptual.web.server import ApiError

    answers = _good_answers(app)
    answers["headphone"] = [(a + 1) % 3 for a in answers["headphone"]]  # loudspeaker-like
    out = app.handle(
        "/api/screening", {"participant": "P-OUT01", "participant_info": {"age": 50},
                           "answers": answers, "environment": {"user_agent": "test"}},
    )  # fmt: skip
    assert out["passed"] is False and out["result"]["headphone"]["n_correct"] == 0
    row = app.store.screening("P-OUT01")
    assert row["passed"] is False and row["environment"] == {"user_agent": "test"}
    assert row["result"]["headphone"]["test"] == "woods2017-antiphase"
    assert app.store.find_session("P-OUT01") is None
    with pytest.raises(ApiError, match="did not pass the screening") as info:
        app.handle("/api/start", {"participant": "P-OUT01", "participant_info": {"age": 50}})
    assert info.value.status == 403
    with pytest.raises(ApiError, match="did not pass"):
        app.handle("/api/screening", {"participant": "P-OUT01", "participant_info": {"age": 50},
                                      "answers": _good_answers(app)})  # fmt: skip


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ({"participant": CODE, "participant_info": {}, "answers": {"headphone": [0], "sound": []}},
         "age is required"),
        ({"participant": CODE, "participant_info": {"age": "thirty"}, "answers": {}},
         "age must be an integer"),
        ({"participant": CODE, "participant_info": {"age": 3, "name": "x"}, "answers": {}},
         "unknown field"),
        ({"participant": CODE, "participant_info": {"age": 3, "hearing": "maybe"}, "answers": {}},
         "must be one of"),
        ({"participant": CODE, "participant_info": {"age": 3}, "answers": {"headphone": [0]}},
         "expected a list of 6 answers"),
        ({"participant": CODE, "participant_info": {"age": 3},
          "answers": {"headphone": ["0"] * 6, "sound": ["ba"] * 3}}, "expected int values"),
    ],
)  # fmt: skip
def test_bad_screening_posts(app, body, match):
    from perceptual.web.server import ApiError

    before = _counts(app.store.path)
    with pytest.raises(ApiError, match=match):
        app.handle("/api/screening", body)
    assert _counts(app.store.path) == before


def _post(url, body: bytes, ctype="application/json"):
    req = urllib.request.Request(url, data=body, headers={"Content-Type": ctype}, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=10) as res:
            return res.status, json.loads(res.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_http_layer_refuses_and_hides_the_manifest(site, tmp_path):
    store = tmp_path / "http.sqlite"
    with served(site, store) as url:
        assert _post(url + "api/trial", b"{}", "text/plain")[0] == 415
        assert _post(url + "api/trial", b"{not json")[0] == 400
        status, body = _post(url + "api/trial", b'{"rt_ms": NaN}')
        assert status == 400 and "NaN" in body["error"]
        assert _post(url + "api/nothing", b"{}")[0] == 404
        assert _post(url + "index.html", b"{}")[0] == 405
        for path in ("server/manifest.json", "../site.json", "server/"):
            try:
                urllib.request.urlopen(url + path, timeout=10)
                raise AssertionError(f"{path} was served")
            except urllib.error.HTTPError as exc:
                assert exc.code == 404
        with urllib.request.urlopen(url + "api/ping", timeout=10) as res:
            assert json.loads(res.read())["server"] == "avhead"
        with urllib.request.urlopen(url, timeout=10) as res:
            assert b"avhead-experiment.js" in res.read()
    assert _counts(store) == (0, 0, 0, 0)


def test_site_contents(site):
    config = json.loads((site / "site.json").read_text("utf-8"))
    manifest = json.loads((site / "server" / "manifest.json").read_text("utf-8"))
    main = {c["id"] for c in manifest["clips"] if c["role"] == "main"}
    for clip in config["clips"]:
        assert (site / clip["file"]).is_file() and clip["file"] == f"clips/{clip['id']}.mp4"
        assert ("label" in clip) == (clip["id"] not in main)
    assert not (site / "node_modules").exists()
    js = (site / "js" / "jspsych" / "jspsych.js").read_text("utf-8")
    assert "jsPsychModule" in js
    html = (site / "index.html").read_text("utf-8")
    assert "http" not in html  # nothing from a CDN
    grid = config["grid"]
    assert [r["key"] for r in grid["rows"]] == ["b", "d", "s"]  # sh -> S, as in the Qt app
    assert grid["cells"][2][0]["text"] == "ʃa"
    assert len(list((site / "screening").glob("headphone-*.wav"))) == 6


def test_headphone_trial_sounds():
    import numpy as np

    from perceptual.web.screening import headphone_trial

    wave = headphone_trial(soft=2, antiphase=0)
    n = 22050
    first, third = wave[:n], wave[-n:]
    assert np.allclose(first[:, 0], -first[:, 1])  # antiphase between the ears
    assert np.allclose(third[:, 0], third[:, 1])
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    assert 20 * np.log10(rms(third[:, 0]) / rms(first[:, 0])) == pytest.approx(-6.0, abs=0.01)
    with pytest.raises(ConfigError, match="two different positions"):
        headphone_trial(soft=1, antiphase=1)


def test_adaptive_protocols_are_refused():
    from types import SimpleNamespace

    from perceptual.web.site import check_supported

    check_supported(SimpleNamespace(name="p", randomisation="full", is_adaptive=False))
    with pytest.raises(ConfigError, match="'adaptive' cannot run online"):
        check_supported(SimpleNamespace(name="p", randomisation="adaptive", is_adaptive=True))


def test_web_cli_errors(site, tmp_path):
    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "avhead", "experiment", *args],
            capture_output=True, text=True, cwd=REPO, check=False,
        )  # fmt: skip

    out = run("web", str(tmp_path / "nope"), "-o", str(tmp_path / "s"))
    assert out.returncode == 2 and out.stderr.startswith("avhead: error:")
    assert len(out.stderr.strip().splitlines()) == 1
    out = run("web", str(site.parent / "set"), "-o", str(site))
    assert out.returncode == 2 and "already exists" in out.stderr
    out = run("serve", str(tmp_path), "-o", str(tmp_path / "r.sqlite"))
    assert out.returncode == 2 and "not an avhead site" in out.stderr
    out = run("serve", str(site), "--port", "70000")
    assert out.returncode == 2 and "--port" in out.stderr
