"""``avhead experiment serve``: the site on 127.0.0.1, every posted trial committed to the store.

The server (Python's :mod:`http.server`, one request at a time, so one SQLite connection in one
thread) serves the static site and a small JSON API the page talks to:

- ``GET /api/ping``: ``{"server": "avhead", ...}``, so that the page knows it is served.
- ``POST /api/start``: participant code + fields; ``new`` (screening comes next, nothing stored
  yet), or ``resumed`` with the stored trial list and the answered trials; refused (HTTP 403 /
  409) for a screened-out or completed code.
- ``POST /api/screening``: the raw screening answers; the pass rules are applied here and the
  outcome is stored (``screening`` table); when passed, the session is created with the list
  :func:`perceptual.trials.plan_session` plans for the code.
- ``POST /api/trial``: one answer, validated (types, session, participant, the trial must be the
  first unanswered one, its stimulus id the planned one, the response a label), then committed
  by :meth:`perceptual.session.Session.record` (``synchronous=FULL``) *before* the 200 reply:
  the page moves on only after that reply.
- ``POST /api/event``: a break screen was shown (logged as a ``break`` event).

Anything else is refused with an HTTP error and a JSON ``{"error": ...}``; nothing is stored then.
``server/`` (the manifest copy, with the labels) is never served.
"""

from __future__ import annotations

import json
import logging
import math
import sys
from datetime import datetime
from http.server import HTTPServer, SimpleHTTPRequestHandler
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

from avhead import __version__
from avhead.errors import AvheadError, ConfigError
from perceptual.errors import StoreError

__all__ = ["SiteApp", "ApiError", "make_server", "serve"]

_log = logging.getLogger(__name__)

PUBLIC = ("index.html", "config.js", "site.json", "favicon.ico")
PUBLIC_DIRS = ("js/", "css/", "clips/", "calibration/", "screening/")
MAX_BODY = 64 * 1024
MAX_RT_MS = 3_600_000.0
INPUTS = ("mouse", "key")
TIMING_METHODS = ("requestVideoFrameCallback", "playing-event")
EVENT_KINDS = ("break",)


class ApiError(Exception):
    """A refused request: HTTP status and a one-line reason.

    Parameters
    ----------
    status : int
        HTTP status code of the reply (e.g. 400, 404, 409).
    message : str
        One-line reason, sent to the page.
    """

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def _require_keys(body: Any, required: set[str], optional: set[str], what: str) -> dict:
    if not isinstance(body, dict):
        raise ApiError(400, f"{what}: expected a JSON object, got {type(body).__name__}")
    keys = set(body)
    missing = sorted(required - keys)
    unknown = sorted(keys - required - optional)
    if missing:
        raise ApiError(400, f"{what}: missing field(s) {', '.join(missing)}")
    if unknown:
        raise ApiError(400, f"{what}: unknown field(s) {', '.join(unknown)}")
    return body


def _string(body: dict, key: str, *, max_len: int = 200) -> str:
    value = body[key]
    if not isinstance(value, str) or not value or len(value) > max_len:
        raise ApiError(400, f"{key} must be a non-empty string of at most {max_len} characters, "
                            f"got {value!r}")  # fmt: skip
    return value


def _number(body: dict, key: str, low: float, high: float, *, allow_null: bool) -> float | None:
    value = body.get(key)
    if value is None and allow_null:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ApiError(400, f"{key} must be a finite number, got {value!r}")
    if not low <= value <= high:
        raise ApiError(400, f"{key} must be within [{low:g}, {high:g}], got {value!r}")
    return float(value)


def _utc(body: dict, key: str) -> str:
    value = _string(body, key, max_len=40)
    try:
        parsed = datetime.fromisoformat(value.replace("Z", "+00:00"))
    except ValueError:
        raise ApiError(400, f"{key} must be an ISO-8601 time, got {value!r}") from None
    if parsed.tzinfo is None:
        raise ApiError(400, f"{key} must carry a time zone (UTC), got {value!r}")
    return value


class SiteApp:
    """The API over one response store and one built site (no HTTP here: testable directly).

    Parameters
    ----------
    site : str or pathlib.Path
        A site built by :func:`perceptual.web.site.build_site`.
    store_path : str or pathlib.Path
        The response store file (created when absent).

    Raises
    ------
    ConfigError
        When ``site`` is not a site, or its manifest's protocol is not the one it was built from.
    StoreError
        When ``store_path`` cannot be opened as a response store.
    """

    def __init__(self, site: str | Path, store_path: str | Path) -> None:
        from perceptual.protocol import parse_protocol
        from perceptual.store import ResponseStore
        from perceptual.trials import ClipSpec
        from perceptual.web.site import load_site

        self.site = Path(site).resolve()
        self.config, manifest = load_site(self.site)
        protocol_entry = manifest.get("protocol") or {}
        self.protocol = parse_protocol(protocol_entry.get("text", ""))
        if self.protocol.sha256 != self.config["protocol"]["sha256"]:
            raise ConfigError(
                f"{self.site}: the manifest's protocol (sha256 {self.protocol.sha256[:12]}...) is "
                "not the one the site was built from; rebuild the site"
            )
        self.clips = [ClipSpec.from_clip(c) for c in manifest.get("clips", [])]
        self.clip_ids = {c.id for c in self.clips}
        self.stimuli_sha256 = self.config["stimuli_sha256"]
        self.store = ResponseStore(store_path)
        self.fields = {f.name: f for f in self.protocol.participant_fields}

    def close(self) -> None:
        self.store.close()

    # -- helpers ------------------------------------------------------------------------------

    def _participant(self, body: dict) -> str:
        from perceptual.store import validate_participant_id

        value = body["participant"]
        try:
            return validate_participant_id(value)
        except StoreError as exc:
            raise ApiError(400, str(exc)) from None

    def _participant_info(self, body: dict) -> dict:
        info = body["participant_info"]
        if not isinstance(info, dict):
            raise ApiError(400, f"participant_info must be an object, got {info!r}")
        unknown = sorted(set(info) - set(self.fields))
        if unknown:
            raise ApiError(400, f"participant_info: unknown field(s) {', '.join(unknown)}")
        for name, spec in self.fields.items():
            value = info.get(name)
            if value is None or value == "":
                if spec.required:
                    raise ApiError(400, f"participant_info: {name} is required")
                info.pop(name, None)
                continue
            if spec.kind == "int" and (isinstance(value, bool) or not isinstance(value, int)):
                raise ApiError(400, f"participant_info: {name} must be an integer, got {value!r}")
            if spec.kind == "choice" and value not in spec.choices:
                raise ApiError(
                    400, f"participant_info: {name} must be one of {list(spec.choices)}, got "
                         f"{value!r}"
                )  # fmt: skip
            if spec.kind == "text" and (not isinstance(value, str) or len(value) > 200):
                raise ApiError(400, f"participant_info: {name} must be a text of at most 200 "
                                    f"characters, got {value!r}")  # fmt: skip
        return info

    def _public_trials(self, trials) -> list[dict]:
        return [
            {
                "index": t.index, "role": t.role, "main_index": t.main_index, "block": t.block,
                "break_before": t.break_before, "stimulus_id": t.stimulus_id,
                "stimulus_file": t.stimulus_file,
                **({"label": t.label} if t.role == "practice" else {}),
            }
            for t in trials
        ]  # fmt: skip

    def _state(self, session) -> dict:
        return {
            "session": session.session_id,
            "trials": self._public_trials(session.trials),
            "answered": sorted(session._answered),
            "next": None if session.current is None else session.current.index,
        }

    def _online_session(self, body: dict):
        from perceptual.session import Session

        session_id = _string(body, "session", max_len=40)
        participant = self._participant(body) if "participant" in body else None
        record = self.store.get_session(session_id)
        if record is None or record.mode != "online":
            raise ApiError(404, f"no online session {session_id!r} in this store")
        if participant is not None and record.participant != participant:
            raise ApiError(403, f"session {session_id} is not participant {participant}'s")
        return Session(self.store, record)

    # -- endpoints ----------------------------------------------------------------------------

    def ping(self) -> dict:
        return {
            "server": "avhead", "version": __version__, "protocol": self.protocol.name,
            "stimuli_sha256": self.stimuli_sha256,
        }  # fmt: skip

    def start(self, body: Any) -> dict:
        from perceptual.session import resume_session

        body = _require_keys(body, {"participant", "participant_info"}, set(), "start")
        participant = self._participant(body)
        self._participant_info(body)
        screened = self.store.screening(participant)
        if screened is not None and not screened["passed"]:
            raise ApiError(403, f"participant {participant} did not pass the screening and cannot "
                                "take part again")  # fmt: skip
        existing = self.store.find_session(participant)
        if existing is None:
            return {"status": "new"}
        if existing.status == "completed":
            raise ApiError(409, f"participant {participant} has already completed the session")
        if existing.mode != "online":
            raise ApiError(409, f"participant {participant} has a lab session in this store")
        for what, theirs, ours in (
            ("protocol", existing.protocol_sha256, self.protocol.sha256),
            ("stimulus set", existing.stimuli_sha256, self.stimuli_sha256),
        ):
            if theirs != ours:
                raise ApiError(409, f"participant {participant}'s session was started with "
                                    f"another {what}")  # fmt: skip
        session = resume_session(self.store, participant)
        return {"status": "resumed", **self._state(session)}

    def screening(self, body: Any) -> dict:
        from perceptual.session import start_session
        from perceptual.trials import participant_seed, plan_session
        from perceptual.web.screening import score_screening

        body = _require_keys(
            body, {"participant", "participant_info", "answers"}, {"environment"}, "screening"
        )
        participant = self._participant(body)
        info = self._participant_info(body)
        environment = body.get("environment") or {}
        if not isinstance(environment, dict) or len(json.dumps(environment)) > 4096:
            raise ApiError(400, "environment must be an object of at most 4 kB")
        if self.store.find_session(participant) is not None:
            raise ApiError(409, f"participant {participant} already has a session")
        previous = self.store.screening(participant)
        if previous is not None and not previous["passed"]:
            raise ApiError(403, f"participant {participant} did not pass the screening")
        if previous is None:
            try:
                result = score_screening(self.config["screening"], body["answers"])
            except ConfigError as exc:
                raise ApiError(400, str(exc)) from None
            self.store.record_screening(
                participant, passed=result["passed"], result=result,
                protocol_sha256=self.protocol.sha256, stimuli_sha256=self.stimuli_sha256,
                participant_info=info, environment=environment, mode="online",
            )  # fmt: skip
            if not result["passed"]:
                _log.info("participant %s screened out", participant)
                return {"passed": False, "result": result}
        session = start_session(
            self.store,
            participant=participant,
            trials=plan_session(self.protocol, self.clips, participant),
            protocol_name=self.protocol.name,
            protocol_sha256=self.protocol.sha256,
            stimuli_sha256=self.stimuli_sha256,
            stimuli_path=str(self.site),
            seed=participant_seed(self.protocol.seed, participant),
            randomisation=self.protocol.randomisation,
            response_labels=self.protocol.response.labels,
            participant_info=info,
            mode="online",
        )
        return {"passed": True, "status": "started", **self._state(session)}

    def trial(self, body: Any) -> dict:
        body = _require_keys(
            body,
            {"session", "participant", "trial", "stimulus_id", "response", "rt_ms", "input",
             "trial_onset_utc"},
            {"clip_onset_ms", "timing_method"},
            "trial",
        )  # fmt: skip
        index = body["trial"]
        if isinstance(index, bool) or not isinstance(index, int):
            raise ApiError(400, f"trial must be an integer, got {index!r}")
        stimulus_id = _string(body, "stimulus_id", max_len=64)
        if stimulus_id not in self.clip_ids:
            raise ApiError(400, f"stimulus_id {stimulus_id!r} is not a clip of this stimulus set")
        response = _string(body, "response", max_len=64)
        if response not in self.protocol.response.labels:
            raise ApiError(400, f"response {response!r} is not one of the protocol's labels")
        rt_ms = _number(body, "rt_ms", 0.0, MAX_RT_MS, allow_null=False)
        if body["input"] not in INPUTS:
            raise ApiError(400, f"input must be one of {', '.join(INPUTS)}, got {body['input']!r}")
        onset_utc = _utc(body, "trial_onset_utc")
        clip_onset = _number(body, "clip_onset_ms", -10_000.0, 60_000.0, allow_null=True)
        method = body.get("timing_method")
        if method is not None and method not in TIMING_METHODS:
            raise ApiError(400, f"timing_method must be one of {', '.join(TIMING_METHODS)} or "
                                f"null, got {method!r}")  # fmt: skip
        session = self._online_session(body)
        current = session.current
        if current is None:
            raise ApiError(409, f"session {session.session_id} is complete")
        if index != current.index:
            raise ApiError(409, f"trial {index} is out of order: the next unanswered trial of "
                                f"session {session.session_id} is {current.index}")  # fmt: skip
        if stimulus_id != current.stimulus_id:
            raise ApiError(409, f"trial {index} presents stimulus {current.stimulus_id}, not "
                                f"{stimulus_id}")  # fmt: skip
        stored = session.record(
            response, rt_ms=rt_ms, input=body["input"], trial_onset_utc=onset_utc,
            clip_onset_ms=clip_onset,
        )  # fmt: skip
        if method != "requestVideoFrameCallback":
            session.log_event("clip_timing", f"trial {index}: {method or 'not measured'}")
        return {"ok": True, "trial": stored.trial, "next": None if session.current is None
                else session.current.index}  # fmt: skip

    def event(self, body: Any) -> dict:
        body = _require_keys(body, {"session", "kind"}, {"detail", "participant"}, "event")
        if body["kind"] not in EVENT_KINDS:
            raise ApiError(400, f"event kind must be one of {', '.join(EVENT_KINDS)}, got "
                                f"{body['kind']!r}")  # fmt: skip
        detail = body.get("detail") or ""
        if not isinstance(detail, str) or len(detail) > 200:
            raise ApiError(400, "detail must be a text of at most 200 characters")
        session = self._online_session(body)
        session.log_event(body["kind"], detail)
        return {"ok": True}

    def handle(self, path: str, body: Any) -> dict:
        routes = {"/api/start": self.start, "/api/screening": self.screening,
                  "/api/trial": self.trial, "/api/event": self.event}  # fmt: skip
        if path not in routes:
            raise ApiError(404, f"no API endpoint {path}")
        try:
            return routes[path](body)
        except StoreError as exc:
            raise ApiError(409, str(exc)) from None


def _handler(app: SiteApp):
    class Handler(SimpleHTTPRequestHandler):
        server_version = "avhead"
        protocol_version = "HTTP/1.0"

        def __init__(self, *args, **kwargs):
            super().__init__(*args, directory=str(app.site), **kwargs)

        def log_message(self, format: str, *args) -> None:
            _log.debug("%s %s", self.address_string(), format % args)

        def end_headers(self) -> None:
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            super().end_headers()

        def _json(self, status: int, payload: dict) -> None:
            data = json.dumps(payload).encode("utf-8")
            self.send_response(status)
            self.send_header("Content-Type", "application/json; charset=utf-8")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def do_GET(self) -> None:
            path = unquote(urlsplit(self.path).path)
            if path == "/api/ping":
                self._json(200, app.ping())
                return
            rel = path.lstrip("/") or "index.html"
            if ".." in Path(rel).parts or not (
                rel in PUBLIC or any(rel.startswith(d) for d in PUBLIC_DIRS)
            ):
                self._json(404, {"error": f"not found: {path}"})
                return
            if path == "/":
                self.path = "/index.html"
            super().do_GET()

        def do_HEAD(self) -> None:
            self.do_GET()

        def do_POST(self) -> None:
            path = urlsplit(self.path).path
            try:
                if not path.startswith("/api/"):
                    raise ApiError(405, f"POST is only accepted by /api/..., not {path}")
                ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip()
                if ctype != "application/json":
                    raise ApiError(415, f"expected Content-Type application/json, got {ctype!r}")
                try:
                    length = int(self.headers.get("Content-Length") or "")
                except ValueError:
                    raise ApiError(411, "Content-Length is required") from None
                if not 0 < length <= MAX_BODY:
                    raise ApiError(413, f"the body must be 1..{MAX_BODY} bytes, got {length}")
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw.decode("utf-8"), parse_constant=_refuse_constant)
                except (UnicodeDecodeError, ValueError) as exc:
                    raise ApiError(400, f"the body is not JSON: {exc}") from None
                payload = app.handle(path, body)
            except ApiError as exc:
                _log.warning("refused %s: %s %s", path, exc.status, exc)
                self._json(exc.status, {"error": str(exc)})
                return
            except AvheadError as exc:
                _log.error("refused %s: %s", path, exc)
                self._json(400, {"error": str(exc)})
                return
            self._json(200, payload)

    return Handler


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def make_server(site: str | Path, store: str | Path, *, host: str = "127.0.0.1", port: int = 8000):
    """An :class:`http.server.HTTPServer` for ``site`` writing into ``store`` (not started).

    Parameters
    ----------
    site : str or pathlib.Path
        A built site folder.
    store : str or pathlib.Path
        The response store file (created when absent).
    host : str
        Address to listen on (default loopback).
    port : int
        TCP port (default 8000; 0 picks a free one).

    Returns
    -------
    http.server.HTTPServer
        The server, with its :class:`SiteApp` as ``app``.

    Raises
    ------
    ConfigError
        When the site cannot be loaded or the address cannot be listened on.
    StoreError
        When ``store`` cannot be opened as a response store.
    """
    app = SiteApp(site, store)
    try:
        server = HTTPServer((host, int(port)), _handler(app))
    except OSError as exc:
        app.close()
        raise ConfigError(f"cannot listen on {host}:{port}: {exc}") from exc
    server.app = app  # type: ignore[attr-defined]
    return server


def serve(
    site: str | Path, store: str | Path, *, host: str = "127.0.0.1", port: int = 8000
) -> None:
    """Serve until interrupted (Ctrl-C); prints the address.

    Parameters
    ----------
    site : str or pathlib.Path
        A built site folder.
    store : str or pathlib.Path
        The response store file (created when absent).
    host : str
        Address to listen on (default loopback; others are warned about).
    port : int
        TCP port (default 8000).
    """
    server = make_server(site, store, host=host, port=port)
    address = f"http://{server.server_address[0]}:{server.server_address[1]}/"
    if host not in ("127.0.0.1", "localhost", "::1"):
        _log.warning("listening on %s, not loopback: anyone who can reach it can post data", host)
    print(f"serving {Path(site)} at {address} -> {store} (Ctrl-C to stop)", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        server.server_close()
        server.app.close()  # type: ignore[attr-defined]
