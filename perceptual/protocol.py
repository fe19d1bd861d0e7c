"""Experiment protocols: a TOML file that says what is presented, how, and to whom.

:func:`load_protocol` parses and validates a protocol file (the schema is documented in
``docs/protocols.md``) into a frozen :class:`Protocol`. Validation collects every problem it
finds and raises one :class:`~avhead.errors.ProtocolError` that lists them, each naming the
file, the field, what was expected and what was found; unknown keys come with the nearest valid
one ("did you mean 'snrs_db'?").

Paths inside a protocol are strings resolved by :meth:`Protocol.resolve_path`: ``data:REL``
is a file of the reference-data folder (``AVHEAD_DATA``), a relative path is relative to the
folder holding the protocol file, an absolute path is used as is.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from avhead.errors import ProtocolError

__all__ = [
    "CONDITIONS",
    "NEEDS_MODEL",
    "NEEDS_HEAD",
    "PROTOCOL_VERSION",
    "ResponseSet",
    "FieldSpec",
    "NoiseSpec",
    "OutputSpec",
    "HeadSpec",
    "TokenSpec",
    "ModelSpec",
    "Protocol",
    "load_protocol",
    "parse_protocol",
]

PROTOCOL_VERSION = 1
CONDITIONS = ("audio_only", "natural", "synthetic_audio", "synthetic_true")
NEEDS_MODEL = frozenset({"synthetic_audio"})
NEEDS_HEAD = frozenset({"synthetic_audio", "synthetic_true"})
SNR_RANGE_DB = (-40.0, 40.0)
RANDOMISATIONS = ("full", "blocked_by_snr")
FIELD_KINDS = ("text", "int", "choice")
NOISE_TYPES = ("speech_shaped", "white")
SNR_REFERENCES = ("active_level", "rms")
LEVEL_REFERENCES = ("noise", "speech", "mixture")
AUDIO_ONLY_SHOWS = ("still_head", "blank")
TOKEN_SOURCES = ("grid", "folder")
FOLDER_LABELLING = ("filename", "csv")


# --------------------------------------------------------------------------------------------
# The protocol object
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ResponseSet:
    """The response alternatives: a consonant x vowel grid, or a plain list of labels.

    ``labels`` are ASCII ids (``"ba"``, ``"shi"``); for a grid they are ``row + column`` in
    row-major order. ``display`` maps every label to the text shown on its button.
    """

    labels: tuple[str, ...]
    rows: tuple[str, ...] = ()
    columns: tuple[str, ...] = ()
    display: Mapping[str, str] = field(default_factory=dict)

    def grid(self) -> list[list[str]]:
        """Labels laid out as rows x columns; a plain list is laid out near-square."""
        if self.rows and self.columns:
            return [[r + c for c in self.columns] for r in self.rows]
        n_cols = max(1, math.ceil(math.sqrt(len(self.labels))))
        return [list(self.labels[i : i + n_cols]) for i in range(0, len(self.labels), n_cols)]

    def text(self, label: str) -> str:
        """The button text of ``label``."""
        return self.display.get(label, label)


@dataclass(frozen=True)
class FieldSpec:
    """A field of the participant dialog."""

    name: str
    label: str
    kind: str  # "text" | "int" | "choice"
    choices: tuple[str, ...] = ()
    required: bool = True


@dataclass(frozen=True)
class NoiseSpec:
    """How the masking noise is made and mixed (see :mod:`perceptual.noise`)."""

    type: str = "speech_shaped"
    snr_reference: str = "active_level"
    level_reference: str = "noise"
    level_dbfs: float = -20.0
    lead_s: float = 0.5
    lag_s: float = 0.5
    ramp_s: float = 0.05
    peak_limit_dbfs: float = -1.0


@dataclass(frozen=True)
class OutputSpec:
    """Size, rate and encoding of the clips."""

    width: int = 320
    height: int = 320
    fps: float = 25.0
    sample_rate: int = 44100
    crf: int = 18
    audio_bitrate: int = 128000
    background: tuple[int, int, int] = (128, 128, 128)
    face_margin: float = 0.35


@dataclass(frozen=True)
class HeadSpec:
    """The head that the synthetic conditions (and a still audio-only screen) show."""

    name: str = ""
    calibration: str = ""

    @property
    def given(self) -> bool:
        return bool(self.name)


@dataclass(frozen=True)
class TokenSpec:
    """Where the syllable tokens come from (see :mod:`perceptual.tokens`)."""

    source: str
    path: str
    speaker: str = "s1"
    words: Mapping[str, str] = field(default_factory=dict)
    margin_before_s: float = 0.05
    margin_after_s: float = 0.05
    max_per_label: int = 0
    labelling: str = "filename"
    csv: str = ""
    pattern: str = r"^(?P<label>[A-Za-z]+)"
    extensions: tuple[str, ...] = (".mp4", ".mov", ".mkv", ".avi", ".mpg", ".webm")
    corpus: str = ""
    exclude_training: bool = True


@dataclass(frozen=True)
class ModelSpec:
    """The AV-HMM used by the synthetic-from-audio condition."""

    path: str = ""

    @property
    def given(self) -> bool:
        return bool(self.path)


@dataclass(frozen=True)
class Protocol:
    """A validated experiment protocol (fields documented in ``docs/protocols.md``)."""

    name: str
    sha256: str
    response: ResponseSet
    conditions: tuple[str, ...]
    snrs_db: tuple[float, ...]
    repetitions: int
    randomisation: str
    practice_trials: int
    practice_feedback: bool
    break_every: int
    participants: int
    participant_fields: tuple[FieldSpec, ...]
    seed: int
    instructions: str
    description: str = ""
    practice_condition: str = "natural"
    practice_snr_db: float | None = None
    audio_only_show: str = "blank"
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    output: OutputSpec = field(default_factory=OutputSpec)
    head: HeadSpec = field(default_factory=HeadSpec)
    tokens: TokenSpec | None = None
    model: ModelSpec = field(default_factory=ModelSpec)
    path: Path | None = None
    text: str = ""

    @property
    def base_dir(self) -> Path:
        """Folder that relative paths of the protocol are resolved against."""
        return self.path.parent if self.path is not None else Path.cwd()

    def resolve_path(self, value: str) -> Path:
        """Resolve a path string of the protocol (``data:REL``, relative or absolute)."""
        return resolve_protocol_path(value, self.base_dir)

    @property
    def needs_model(self) -> bool:
        return any(c in NEEDS_MODEL for c in self.conditions)

    @property
    def needs_head(self) -> bool:
        return any(c in NEEDS_HEAD for c in self.conditions) or (
            "audio_only" in self.conditions and self.audio_only_show == "still_head"
        )

    @property
    def n_main_trials(self) -> int:
        """Trials per participant if every label has one token (tokens x conditions x SNRs)."""
        return (
            len(self.response.labels) * len(self.conditions) * len(self.snrs_db) * self.repetitions
        )


def resolve_protocol_path(value: str, base_dir: Path) -> Path:
    """``data:REL`` -> the data folder; relative -> ``base_dir``; absolute -> itself."""
    if value.startswith("data:"):
        from avhead.data import data_dir

        return data_dir() / value[len("data:") :]
    path = Path(value).expanduser()
    return path if path.is_absolute() else (base_dir / path)


# --------------------------------------------------------------------------------------------
# Parsing and validation
# --------------------------------------------------------------------------------------------


def load_protocol(path: str | Path) -> Protocol:
    """Read, parse and validate a protocol TOML file.

    Raises
    ------
    ProtocolError
        When the file is missing, is not valid TOML, or breaks the schema; the message lists
        every problem found.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ProtocolError(f"protocol file {path} does not exist") from None
    except OSError as exc:
        raise ProtocolError(f"cannot read protocol file {path}: {exc}") from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"{path}: not UTF-8 text ({exc})") from exc
    return parse_protocol(text, path=path, sha256=hashlib.sha256(data).hexdigest())


def parse_protocol(text: str, *, path: Path | None = None, sha256: str | None = None) -> Protocol:
    """Parse and validate protocol TOML ``text`` (``path`` is used in messages and paths)."""
    where = str(path) if path is not None else "<protocol>"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{where}: not valid TOML: {exc}") from exc
    if sha256 is None:
        sha256 = hashlib.sha256(text.encode("utf-8")).hexdigest()
    v = _Validator(where)
    protocol = _build(raw, v, path=path, sha256=sha256, text=text)
    v.raise_if_errors()
    assert protocol is not None
    return protocol


class _Validator:
    """Collects problems; each ``get`` checks one key's type and range."""

    def __init__(self, where: str):
        self.where = where
        self.errors: list[str] = []

    def error(self, message: str) -> None:
        self.errors.append(message)

    def raise_if_errors(self) -> None:
        if not self.errors:
            return
        if len(self.errors) == 1:
            raise ProtocolError(f"{self.where}: {self.errors[0]}")
        listing = "; ".join(f"({i}) {e}" for i, e in enumerate(self.errors, 1))
        raise ProtocolError(f"{self.where}: {len(self.errors)} problems: {listing}")

    def check_keys(self, table: Mapping[str, Any], allowed: tuple[str, ...], section: str) -> None:
        for key in table:
            if key not in allowed:
                near = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                self.error(
                    f"unknown key {key!r} in {section}{hint}; valid keys: {', '.join(allowed)}"
                )

    def table(self, raw: Mapping[str, Any], key: str, section: str) -> dict[str, Any]:
        value = raw.get(key, {})
        if not isinstance(value, dict):
            self.error(f"{_name(section, key)} must be a table, got {_kind(value)} {value!r}")
            return {}
        return value

    def get(
        self,
        table: Mapping[str, Any],
        key: str,
        section: str,
        kind: str,
        default: Any = None,
        *,
        required: bool = False,
        choices: tuple[str, ...] | None = None,
        minimum: float | None = None,
        maximum: float | None = None,
        check: Callable[[Any], str | None] | None = None,
    ) -> Any:
        name = _name(section, key)
        if key not in table:
            if required:
                self.error(f"missing required key {name}")
            return default
        value = table[key]
        converted = _convert(value, kind)
        if converted is _BAD:
            self.error(f"{name} must be {_KIND_TEXT[kind]}, got {_kind(value)} {value!r}")
            return default
        if choices is not None and converted not in choices:
            near = difflib.get_close_matches(str(converted), choices, n=1, cutoff=0.5)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            self.error(f"{name} must be one of {', '.join(choices)}, got {converted!r}{hint}")
            return default
        if minimum is not None and converted < minimum:
            self.error(f"{name} must be >= {minimum:g}, got {converted!r}")
            return default
        if maximum is not None and converted > maximum:
            self.error(f"{name} must be <= {maximum:g}, got {converted!r}")
            return default
        if check is not None:
            problem = check(converted)
            if problem:
                self.error(f"{name} {problem}")
                return default
        return converted


_BAD = object()
_KIND_TEXT = {
    "str": "a string",
    "int": "an integer",
    "float": "a number",
    "bool": "true or false",
    "str_list": "a list of strings",
    "float_list": "a list of numbers",
    "int_list": "a list of integers",
    "str_map": "a table of strings",
}


def _convert(value: Any, kind: str) -> Any:
    if kind == "str":
        return value if isinstance(value, str) else _BAD
    if kind == "bool":
        return value if isinstance(value, bool) else _BAD
    if kind == "int":
        return value if isinstance(value, int) and not isinstance(value, bool) else _BAD
    if kind == "float":
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value) if math.isfinite(value) else _BAD
        return _BAD
    if kind == "str_list":
        if isinstance(value, list) and all(isinstance(x, str) for x in value):
            return tuple(value)
        return _BAD
    if kind == "int_list":
        if isinstance(value, list) and all(
            isinstance(x, int) and not isinstance(x, bool) for x in value
        ):
            return tuple(value)
        return _BAD
    if kind == "float_list":
        if isinstance(value, list) and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            for x in value
        ):
            return tuple(float(x) for x in value)
        return _BAD
    if kind == "str_map":
        if isinstance(value, dict) and all(isinstance(x, str) for x in value.values()):
            return dict(value)
        return _BAD
    raise AssertionError(kind)


def _kind(value: Any) -> str:
    return {
        str: "string",
        bool: "boolean",
        int: "integer",
        float: "number",
        list: "list",
        dict: "table",
    }.get(type(value), type(value).__name__)


def _name(section: str, key: str) -> str:
    return f"{section}.{key}" if section else key


def _ascii_id(value: str) -> str | None:
    if not value or not value.isascii() or not all(ch.isalnum() or ch == "_" for ch in value):
        return "must be a non-empty ASCII id (letters, digits, _)"
    return None


TOP_KEYS = (
    "version",
    "name",
    "description",
    "seed",
    "participants",
    "conditions",
    "snrs_db",
    "repetitions",
    "randomisation",
    "instructions",
    "response",
    "practice",
    "breaks",
    "participant_fields",
    "audio_only",
    "noise",
    "output",
    "head",
    "tokens",
    "model",
)
RESPONSE_KEYS = ("rows", "columns", "labels", "display")
PRACTICE_KEYS = ("trials", "feedback", "condition", "snr_db")
BREAK_KEYS = ("every",)
FIELD_KEYS = ("name", "label", "kind", "choices", "required")
AUDIO_ONLY_KEYS = ("show",)
NOISE_KEYS = (
    "type",
    "snr_reference",
    "level_reference",
    "level_dbfs",
    "lead_s",
    "lag_s",
    "ramp_s",
    "peak_limit_dbfs",
)
OUTPUT_KEYS = (
    "width",
    "height",
    "fps",
    "sample_rate",
    "crf",
    "audio_bitrate",
    "background",
    "face_margin",
)
HEAD_KEYS = ("name", "calibration")
TOKEN_KEYS = (
    "source",
    "path",
    "speaker",
    "words",
    "margin_before_s",
    "margin_after_s",
    "max_per_label",
    "labelling",
    "csv",
    "pattern",
    "extensions",
    "corpus",
    "exclude_training",
)
MODEL_KEYS = ("path",)


def _build(
    raw: dict[str, Any], v: _Validator, *, path: Path | None, sha256: str, text: str
) -> Protocol | None:
    v.check_keys(raw, TOP_KEYS, "the top level")
    version = v.get(raw, "version", "", "int", PROTOCOL_VERSION)
    if version != PROTOCOL_VERSION:
        v.error(
            f"version must be {PROTOCOL_VERSION} (this avhead's protocol format), got {version}"
        )
    name = v.get(raw, "name", "", "str", "", required=True, check=_ascii_name)
    description = v.get(raw, "description", "", "str", "")
    seed = v.get(raw, "seed", "", "int", 0, required=True, minimum=0)
    participants = v.get(raw, "participants", "", "int", 1, minimum=1)
    conditions = v.get(raw, "conditions", "", "str_list", CONDITIONS, check=_check_conditions)
    snrs = v.get(raw, "snrs_db", "", "float_list", (), required=True, check=_check_snrs)
    repetitions = v.get(raw, "repetitions", "", "int", 1, minimum=1)
    randomisation = v.get(raw, "randomisation", "", "str", "full", choices=RANDOMISATIONS)
    instructions = v.get(raw, "instructions", "", "str", _DEFAULT_INSTRUCTIONS)

    response = _response(v.table(raw, "response", ""), v)

    practice = v.table(raw, "practice", "")
    v.check_keys(practice, PRACTICE_KEYS, "[practice]")
    practice_trials = v.get(practice, "trials", "practice", "int", 0, minimum=0)
    practice_feedback = v.get(practice, "feedback", "practice", "bool", True)
    practice_condition = v.get(
        practice, "condition", "practice", "str", "natural", choices=CONDITIONS
    )
    practice_snr = v.get(
        practice, "snr_db", "practice", "float", None, check=lambda x: _check_snrs((x,))
    )

    breaks = v.table(raw, "breaks", "")
    v.check_keys(breaks, BREAK_KEYS, "[breaks]")
    break_every = v.get(breaks, "every", "breaks", "int", 0, minimum=0)

    fields = _participant_fields(raw.get("participant_fields", []), v)

    audio_only = v.table(raw, "audio_only", "")
    v.check_keys(audio_only, AUDIO_ONLY_KEYS, "[audio_only]")
    show = v.get(audio_only, "show", "audio_only", "str", "blank", choices=AUDIO_ONLY_SHOWS)

    noise = _noise(v.table(raw, "noise", ""), v)
    output = _output(v.table(raw, "output", ""), v)

    head_t = v.table(raw, "head", "")
    v.check_keys(head_t, HEAD_KEYS, "[head]")
    head = HeadSpec(
        name=v.get(head_t, "name", "head", "str", ""),
        calibration=v.get(head_t, "calibration", "head", "str", ""),
    )
    model_t = v.table(raw, "model", "")
    v.check_keys(model_t, MODEL_KEYS, "[model]")
    model = ModelSpec(path=v.get(model_t, "path", "model", "str", ""))

    tokens = _tokens(raw.get("tokens"), v, response)

    protocol = Protocol(
        name=name,
        sha256=sha256,
        response=response,
        conditions=tuple(conditions),
        snrs_db=tuple(snrs),
        repetitions=repetitions,
        randomisation=randomisation,
        practice_trials=practice_trials,
        practice_feedback=practice_feedback,
        break_every=break_every,
        participants=participants,
        participant_fields=fields,
        seed=seed,
        instructions=instructions,
        description=description,
        practice_condition=practice_condition,
        practice_snr_db=practice_snr,
        audio_only_show=show,
        noise=noise,
        output=output,
        head=head,
        tokens=tokens,
        model=model,
        path=path,
        text=text,
    )
    # Cross-field rules.
    for cond in protocol.conditions:
        if cond in NEEDS_MODEL and not model.given:
            v.error(
                f'condition {cond!r} needs an AV-HMM: add [model] path = "..." '
                "(or remove the condition)"
            )
        if cond in NEEDS_HEAD and not head.given:
            v.error(
                f'condition {cond!r} needs a head: add [head] name = "..." '
                "(a reference-head name or a file)"
            )
    if "audio_only" in protocol.conditions and show == "still_head" and not head.given:
        v.error('[audio_only] show = "still_head" needs a head: add [head] name = "..."')
    if practice_trials and practice_condition not in protocol.conditions:
        v.error(
            f"practice.condition {practice_condition!r} is not one of the protocol's "
            f"conditions ({', '.join(protocol.conditions)})"
        )
    return protocol


def _ascii_name(value: str) -> str | None:
    ok = value and value.isascii() and all(ch.isalnum() or ch in "-_." for ch in value)
    return None if ok else "must be a non-empty ASCII name (letters, digits, - _ .)"


def _check_conditions(values: tuple[str, ...]) -> str | None:
    if not values:
        return "must list at least one condition"
    for c in values:
        if c not in CONDITIONS:
            near = difflib.get_close_matches(c, CONDITIONS, n=1, cutoff=0.5)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            return f"has unknown condition {c!r}{hint}; valid: {', '.join(CONDITIONS)}"
    if len(set(values)) != len(values):
        return f"lists a condition twice: {list(values)}"
    return None


def _check_snrs(values: tuple[float, ...]) -> str | None:
    if not values:
        return "must list at least one SNR"
    lo, hi = SNR_RANGE_DB
    for s in values:
        if not lo <= s <= hi:
            return f"must be within [{lo:g}, {hi:g}] dB, got {s:g}"
    if len(set(values)) != len(values):
        return f"lists an SNR twice: {list(values)}"
    return None


def _response(t: dict[str, Any], v: _Validator) -> ResponseSet:
    v.check_keys(t, RESPONSE_KEYS, "[response]")
    rows = v.get(t, "rows", "response", "str_list", ())
    columns = v.get(t, "columns", "response", "str_list", ())
    labels = v.get(t, "labels", "response", "str_list", ())
    display = v.get(t, "display", "response", "str_map", {})
    if labels and (rows or columns):
        v.error("[response] gives both labels and rows/columns: use one of the two")
    elif not labels and not (rows and columns):
        if rows or columns:
            v.error("[response] needs both rows and columns for a grid (or a plain labels list)")
        else:
            v.error("[response] needs rows and columns (a grid) or labels (a plain list)")
    for part, values in (("rows", rows), ("columns", columns), ("labels", labels)):
        for item in values:
            problem = _ascii_id(item)
            if problem:
                v.error(f"response.{part} entry {item!r} {problem}")
        if len(set(values)) != len(values):
            v.error(f"response.{part} lists an entry twice: {list(values)}")
    if rows and columns and not labels:
        labels = tuple(r + c for r in rows for c in columns)
        if len(set(labels)) != len(labels):
            v.error(f"response rows x columns give the same label twice: {list(labels)}")
        shown = {
            r + c: display.get(r + c, display.get(r, r) + display.get(c, c))
            for r in rows
            for c in columns
        }
        unknown = set(display) - set(rows) - set(columns) - set(labels)
    else:
        shown = {lab: display.get(lab, lab) for lab in labels}
        unknown = set(display) - set(labels)
    for key in sorted(unknown):
        near = difflib.get_close_matches(key, [*labels, *rows, *columns], n=1, cutoff=0.5)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        v.error(f"response.display has key {key!r} that is no label, row or column{hint}")
    return ResponseSet(
        labels=tuple(labels),
        rows=tuple(rows) if not t.get("labels") else (),
        columns=tuple(columns) if not t.get("labels") else (),
        display=MappingProxyType(shown),
    )


def _participant_fields(value: Any, v: _Validator) -> tuple[FieldSpec, ...]:
    if not isinstance(value, list) or not all(isinstance(x, dict) for x in value):
        v.error(
            "participant_fields must be an array of tables ([[participant_fields]]), "
            f"got {_kind(value)}"
        )
        return ()
    out = []
    names: set[str] = set()
    for i, t in enumerate(value):
        section = f"participant_fields[{i}]"
        v.check_keys(t, FIELD_KEYS, section)
        name = v.get(t, "name", section, "str", f"field{i}", required=True, check=_ascii_id)
        kind = v.get(t, "kind", section, "str", "text", choices=FIELD_KINDS)
        choices = v.get(t, "choices", section, "str_list", ())
        if kind == "choice" and not choices:
            v.error(f'{section} has kind = "choice" but no choices')
        if kind != "choice" and choices:
            v.error(f'{section} has choices but kind = {kind!r} (use kind = "choice")')
        if name in names:
            v.error(f"{section}.name {name!r} is used by another field")
        names.add(name)
        out.append(
            FieldSpec(
                name=name,
                label=v.get(t, "label", section, "str", name),
                kind=kind,
                choices=choices,
                required=v.get(t, "required", section, "bool", True),
            )
        )
    return tuple(out)


def _noise(t: dict[str, Any], v: _Validator) -> NoiseSpec:
    v.check_keys(t, NOISE_KEYS, "[noise]")
    d = NoiseSpec()
    s = "noise"
    return NoiseSpec(
        type=v.get(t, "type", s, "str", d.type, choices=NOISE_TYPES),
        snr_reference=v.get(t, "snr_reference", s, "str", d.snr_reference, choices=SNR_REFERENCES),
        level_reference=v.get(
            t, "level_reference", s, "str", d.level_reference, choices=LEVEL_REFERENCES
        ),
        level_dbfs=v.get(t, "level_dbfs", s, "float", d.level_dbfs, minimum=-80.0, maximum=0.0),
        lead_s=v.get(t, "lead_s", s, "float", d.lead_s, minimum=0.0, maximum=10.0),
        lag_s=v.get(t, "lag_s", s, "float", d.lag_s, minimum=0.0, maximum=10.0),
        ramp_s=v.get(t, "ramp_s", s, "float", d.ramp_s, minimum=0.0, maximum=2.0),
        peak_limit_dbfs=v.get(
            t, "peak_limit_dbfs", s, "float", d.peak_limit_dbfs, minimum=-40.0, maximum=0.0
        ),
    )


def _output(t: dict[str, Any], v: _Validator) -> OutputSpec:
    v.check_keys(t, OUTPUT_KEYS, "[output]")
    d = OutputSpec()
    s = "output"

    def even(x: int) -> str | None:
        return None if x % 2 == 0 else f"must be even (H.264 yuv420p), got {x}"

    background = v.get(t, "background", s, "int_list", d.background)
    if len(background) != 3 or not all(0 <= c <= 255 for c in background):
        v.error(f"output.background must be [r, g, b] with values 0-255, got {list(background)}")
        background = d.background
    return OutputSpec(
        width=v.get(t, "width", s, "int", d.width, minimum=16, maximum=3840, check=even),
        height=v.get(t, "height", s, "int", d.height, minimum=16, maximum=2160, check=even),
        fps=v.get(t, "fps", s, "float", d.fps, minimum=1.0, maximum=120.0),
        sample_rate=v.get(t, "sample_rate", s, "int", d.sample_rate, minimum=8000, maximum=96000),
        crf=v.get(t, "crf", s, "int", d.crf, minimum=0, maximum=51),
        audio_bitrate=v.get(
            t, "audio_bitrate", s, "int", d.audio_bitrate, minimum=32000, maximum=512000
        ),
        background=tuple(background),
        face_margin=v.get(t, "face_margin", s, "float", d.face_margin, minimum=0.0, maximum=3.0),
    )


def _tokens(value: Any, v: _Validator, response: ResponseSet) -> TokenSpec | None:
    if value is None:
        v.error('missing required table [tokens] (source = "grid" or "folder")')
        return None
    if not isinstance(value, dict):
        v.error(f"tokens must be a table, got {_kind(value)}")
        return None
    t = value
    v.check_keys(t, TOKEN_KEYS, "[tokens]")
    s = "tokens"
    source = v.get(t, "source", s, "str", "folder", required=True, choices=TOKEN_SOURCES)
    d = TokenSpec(source=source, path="")
    default_path = "data:grid" if source == "grid" else ""
    path = v.get(t, "path", s, "str", default_path, required=source == "folder")
    words = v.get(t, "words", s, "str_map", {})
    for label in words:
        if label not in response.labels:
            near = difflib.get_close_matches(label, response.labels, n=1, cutoff=0.5)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            v.error(f"tokens.words has key {label!r} that is not a response label{hint}")
    labelling = v.get(t, "labelling", s, "str", d.labelling, choices=FOLDER_LABELLING)
    csv = v.get(t, "csv", s, "str", "")
    if source == "folder" and labelling == "csv" and not csv:
        v.error('tokens.labelling = "csv" needs tokens.csv = "FILE.csv"')
    pattern = v.get(t, "pattern", s, "str", d.pattern, check=_check_pattern)
    extensions = v.get(t, "extensions", s, "str_list", d.extensions)
    return TokenSpec(
        source=source,
        path=path,
        speaker=v.get(t, "speaker", s, "str", d.speaker, check=_ascii_id),
        words=MappingProxyType(dict(words)),
        margin_before_s=v.get(
            t, "margin_before_s", s, "float", d.margin_before_s, minimum=0.0, maximum=2.0
        ),
        margin_after_s=v.get(
            t, "margin_after_s", s, "float", d.margin_after_s, minimum=0.0, maximum=2.0
        ),
        max_per_label=v.get(t, "max_per_label", s, "int", d.max_per_label, minimum=0),
        labelling=labelling,
        csv=csv,
        pattern=pattern,
        extensions=tuple(e.lower() if e.startswith(".") else "." + e.lower() for e in extensions),
        corpus=v.get(t, "corpus", s, "str", ""),
        exclude_training=v.get(t, "exclude_training", s, "bool", d.exclude_training),
    )


def _check_pattern(value: str) -> str | None:
    import re

    try:
        compiled = re.compile(value)
    except re.error as exc:
        return f"is not a valid regular expression ({exc})"
    if "label" not in compiled.groupindex:
        return "must contain a named group (?P<label>...)"
    return None


_DEFAULT_INSTRUCTIONS = (
    "You will see and hear short syllables in noise. After each one, click the syllable you "
    "perceived (or press its key). If you are not sure, guess."
)
