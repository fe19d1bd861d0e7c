"""``avhead experiment import``: jsPsych data saved by a hosting platform into the response store.

The site writes its records into jsPsych's data (``trial_type`` ``avhead-session``,
``avhead-screening``, ``avhead-trial``); JATOS (``jatos.submitResultData``), Pavlovia (its
jsPsych plugin saves ``jsPsych.data.get().csv()``) and the page's own download save them as JSON
or CSV. The import reads either, and refuses the whole file (nothing stored) when anything does
not fit:

- the data's stimulus-set digest is not the digest of the given set's manifest
  (:func:`perceptual.web.site.stimulus_digest`), or its protocol is another one;
- a participant code is invalid or already in the store;
- the screening answers do not give the outcome the page recorded (the pass rules are applied
  again here, from the protocol's seed);
- a trial is not the one :func:`perceptual.trials.plan_session` plans at that position for the
  code, the answered trials are not 0, 1, 2, ... in order, or a field has the wrong type.

Each participant then becomes a session with ``mode = 'online'`` (completed when every planned
trial is answered, else interrupted), or a ``screening`` row only when screened out.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from perceptual.errors import StoreError

__all__ = ["read_jspsych", "import_jspsych"]

INPUTS = ("mouse", "key")


def read_jspsych(path: str | Path) -> list[dict[str, Any]]:
    """The records of a jsPsych data file: a JSON array (or one array per line) or a CSV.

    Parameters
    ----------
    path : str or pathlib.Path
        A ``.json`` or ``.csv`` file.

    Returns
    -------
    list of dict
        One record per jsPsych trial (CSV: values as strings, empty cells as None).

    Raises
    ------
    StoreError
        When the file is missing, unreadable, of another suffix, or not an array of objects.
    """
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except FileNotFoundError:
        raise StoreError(f"jsPsych data file {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StoreError(f"cannot read {path}: {exc}") from exc
    if path.suffix.lower() == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        return [{k: (None if v == "" else v) for k, v in r.items() if k is not None} for r in rows]
    if path.suffix.lower() != ".json":
        raise StoreError(f"{path}: expected jsPsych data as .json or .csv, got {path.suffix!r}")
    try:
        data = json.loads(text)
        chunks = [data]
    except ValueError:
        try:  # JATOS exports several results as one JSON array per line
            chunks = [json.loads(line) for line in text.splitlines() if line.strip()]
        except ValueError as exc:
            raise StoreError(f"{path}: not JSON ({exc})") from None
    records: list[dict[str, Any]] = []
    for chunk in chunks:
        if not isinstance(chunk, list) or not all(isinstance(r, dict) for r in chunk):
            raise StoreError(f"{path}: expected a JSON array of jsPsych trial objects")
        records.extend(chunk)
    return records


@dataclass
class _Participant:
    code: str
    session: dict | None = None
    screening: dict | None = None
    trials: dict[int, dict] = field(default_factory=dict)


def _int(value: Any, what: str) -> int:
    if isinstance(value, bool):
        raise StoreError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, int):
        return value
    if isinstance(value, str) and value.strip().lstrip("-").isdigit():
        return int(value)
    if isinstance(value, float) and value.is_integer():
        return int(value)
    raise StoreError(f"{what} must be an integer, got {value!r}")


def _float(value: Any, what: str, *, allow_null: bool = False) -> float | None:
    if value is None and allow_null:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise StoreError(f"{what} must be a number, got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(number):
        raise StoreError(f"{what} must be a finite number, got {value!r}")
    return number


def _bool(value: Any, what: str) -> bool:
    if isinstance(value, bool):
        return value
    if value in ("true", "True", "1", 1):
        return True
    if value in ("false", "False", "0", 0):
        return False
    raise StoreError(f"{what} must be true or false, got {value!r}")


def _json(value: Any, what: str) -> Any:
    if not isinstance(value, str):
        raise StoreError(f"{what} must be a JSON text, got {value!r}")
    try:
        return json.loads(value)
    except ValueError as exc:
        raise StoreError(f"{what} is not JSON ({exc})") from None


def _manifest_folder(stimuli: Path) -> Path:
    if (stimuli / "site.json").is_file():
        return stimuli / "server"
    if (stimuli / "manifest.json").is_file():
        return stimuli
    raise StoreError(f"{stimuli} is neither a stimulus set (manifest.json) nor a site (site.json)")


def import_jspsych(path: str | Path, *, stimuli: str | Path, store: str | Path) -> str:
    """Import a jsPsych data file into ``store``; returns a one-line summary.

    Parameters
    ----------
    path : str or pathlib.Path
        jsPsych data (``.json`` or ``.csv``), as :func:`read_jspsych`.
    stimuli : str or pathlib.Path
        The stimulus set the data was collected with, or its built site.
    store : str or pathlib.Path
        The response store file (created when absent).

    Returns
    -------
    str
        Participants imported (completed, interrupted, screened out) and trials.

    Raises
    ------
    StoreError
        When anything in the file does not fit (see the module's description); nothing is
        stored then.
    """
    from perceptual.protocol import parse_protocol
    from perceptual.store import ResponseStore, validate_participant_id
    from perceptual.trials import ClipSpec, participant_seed, plan_session
    from perceptual.web.screening import score_screening, screening_key
    from perceptual.web.site import stimulus_digest

    path, stimuli = Path(path), Path(stimuli)
    folder = _manifest_folder(stimuli)
    digest = stimulus_digest(folder)
    manifest = json.loads((folder / "manifest.json").read_text("utf-8"))
    protocol = parse_protocol((manifest.get("protocol") or {}).get("text", ""))
    clips = [ClipSpec.from_clip(c) for c in manifest.get("clips", [])]
    labels = set(protocol.response.labels)
    key = screening_key(protocol)

    people: dict[str, _Participant] = {}
    for n, record in enumerate(read_jspsych(path)):
        kind = record.get("trial_type")
        if kind not in ("avhead-session", "avhead-screening", "avhead-trial"):
            continue
        where = f"{path}: record {n}"
        code = record.get("participant")
        try:
            validate_participant_id(code)
        except StoreError as exc:
            raise StoreError(f"{where}: {exc}") from None
        person = people.setdefault(code, _Participant(code))
        if kind == "avhead-session":
            person.session = person.session or record
        elif kind == "avhead-screening":
            person.screening = person.screening or record
        else:
            index = _int(record.get("trial"), f"{where}: trial")
            if index in person.trials and person.trials[index] != record:
                raise StoreError(f"{where}: participant {code} answered trial {index} twice")
            person.trials[index] = record
    if not people:
        raise StoreError(f"{path}: no avhead records (trial_type avhead-...) in this file")

    plans = {}
    for code, person in people.items():
        what = f"{path}: participant {code}"
        if person.session is None:
            raise StoreError(f"{what}: no avhead-session record")
        theirs = person.session.get("stimuli_sha256")
        if theirs != digest:
            raise StoreError(
                f"{what}: the data was collected with the stimulus set of manifest sha256 "
                f"{str(theirs)[:12]}..., but {folder / 'manifest.json'} has sha256 {digest[:12]}..."
            )
        if person.session.get("protocol_sha256") != protocol.sha256:
            raise StoreError(f"{what}: collected with another protocol (sha256 "
                             f"{str(person.session.get('protocol_sha256'))[:12]}...)")  # fmt: skip
        if person.screening is None:
            raise StoreError(f"{what}: no avhead-screening record")
        answers = {
            "headphone": _json(
                person.screening.get("headphone_answers_json"), f"{what}: headphone"
            ),
            "sound": _json(person.screening.get("sound_answers_json"), f"{what}: sound"),
        }
        try:
            result = score_screening(key, answers)
        except Exception as exc:
            raise StoreError(f"{what}: {exc}") from None
        claimed = _bool(person.screening.get("passed"), f"{what}: passed")
        if claimed != result["passed"]:
            raise StoreError(f"{what}: the page recorded passed={claimed} but the screening "
                             f"answers give passed={result['passed']}")  # fmt: skip
        person.screening = {**person.screening, "_result": result}
        if person.trials and not result["passed"]:
            raise StoreError(f"{what}: screened out, yet the data holds trials")
        plan = plan_session(protocol, clips, code)
        indices = sorted(person.trials)
        if indices != list(range(len(indices))):
            raise StoreError(f"{what}: the answered trials are {indices[:8]}..., not 0, 1, 2, ...")
        for index in indices:
            row = person.trials[index]
            at = f"{what} trial {index}"
            if index >= len(plan):
                raise StoreError(f"{at}: the plan has only {len(plan)} trials")
            if row.get("stimulus_id") != plan[index].stimulus_id:
                raise StoreError(
                    f"{at}: stimulus {row.get('stimulus_id')!r} is not the planned "
                    f"{plan[index].stimulus_id!r} (perceptual.trials order)"
                )
            if row.get("response") not in labels:
                raise StoreError(f"{at}: response {row.get('response')!r} is not a label")
            if row.get("input") not in INPUTS:
                raise StoreError(f"{at}: input must be mouse or key, got {row.get('input')!r}")
            rt = _float(row.get("rt_ms"), f"{at}: rt_ms")
            if rt < 0:
                raise StoreError(f"{at}: rt_ms must be >= 0, got {rt}")
            _float(row.get("clip_onset_ms"), f"{at}: clip_onset_ms", allow_null=True)
            for name in ("trial_onset_utc", "response_utc"):
                if not isinstance(row.get(name), str):
                    raise StoreError(f"{at}: {name} must be an ISO-8601 time")
        plans[code] = plan

    counts = {"completed": 0, "interrupted": 0, "screened out": 0}
    n_trials = 0
    with ResponseStore(store) as db:
        for code in people:
            if db.find_session(code) is not None or db.screening(code) is not None:
                raise StoreError(f"{path}: participant {code} is already in {db.path}; nothing "
                                 "was imported")  # fmt: skip
        for code, person in people.items():
            info = _json(person.session.get("participant_info_json") or "{}", f"{code}: info")
            env = _json(person.session.get("environment_json") or "{}", f"{code}: environment")
            result = person.screening["_result"]
            db.record_screening(
                code, passed=result["passed"], result=result, protocol_sha256=protocol.sha256,
                stimuli_sha256=digest, participant_info=info, environment=env, mode="online",
                t_utc=person.screening.get("completed_utc"),
            )  # fmt: skip
            if not result["passed"]:
                counts["screened out"] += 1
                continue
            record = db.create_session(
                participant=code, trials=plans[code], protocol_name=protocol.name,
                protocol_sha256=protocol.sha256, stimuli_sha256=digest,
                stimuli_path=str(stimuli.resolve()),
                seed=participant_seed(protocol.seed, code), randomisation=protocol.randomisation,
                response_labels=protocol.response.labels, participant_info=info, mode="online",
                created_utc=person.session.get("created_utc"),
            )  # fmt: skip
            db.log_event(record.session, "import", f"{path.name}")
            for index in sorted(person.trials):
                row = person.trials[index]
                db.record_response(
                    record.session, index, response=row["response"],
                    rt_ms=float(row["rt_ms"]), input=row["input"],
                    trial_onset_utc=row["trial_onset_utc"],
                    clip_onset_ms=_float(row.get("clip_onset_ms"), "clip_onset_ms",
                                         allow_null=True),
                    response_utc=row["response_utc"],
                )  # fmt: skip
                n_trials += 1
            done = len(person.trials) == len(plans[code])
            db.set_status(record.session, "completed" if done else "interrupted",
                          detail=f"imported {len(person.trials)} trials")  # fmt: skip
            counts["completed" if done else "interrupted"] += 1
    parts = ", ".join(f"{v} {k}" for k, v in counts.items() if v)
    return f"imported {len(people)} participants ({parts}), {n_trials} trials -> {store}"
