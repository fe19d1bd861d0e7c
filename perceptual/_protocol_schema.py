"""The protocol schema (version 1): keys, types, ranges and cross-field rules.

:func:`build_protocol` turns a parsed TOML document into a
:class:`~perceptual.protocol_spec.Protocol`, recording every problem in a
:class:`~avhead.validation.Validator`. The schema is documented in ``docs/protocols.md``.
"""

from __future__ import annotations

import difflib
from pathlib import Path
from types import MappingProxyType
from typing import Any

from avhead.validation import Validator, kind_name
from perceptual.adaptive import ADAPTIVE_METHODS, AdaptiveSpec
from perceptual.protocol_spec import (
    AUDIO_ONLY_SHOWS,
    CONDITIONS,
    FIELD_KINDS,
    FOLDER_LABELLING,
    LEVEL_REFERENCES,
    NEEDS_HEAD,
    NEEDS_MODEL,
    NOISE_TYPES,
    PROCEDURES,
    PROTOCOL_VERSION,
    RANDOMISATIONS,
    SNR_RANGE_DB,
    SNR_REFERENCES,
    TOKEN_CHOICE,
    TOKEN_SOURCES,
    TOKEN_TRIM,
    FieldSpec,
    HeadSpec,
    ModelSpec,
    NoiseSpec,
    OutputSpec,
    Protocol,
    ResponseSet,
    TokenSpec,
)

__all__ = ["build_protocol"]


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
    "procedure",
    "adaptive",
)
ADAPTIVE_KEYS = (
    "method",
    "target",
    "start_snr_db",
    "min_snr_db",
    "max_snr_db",
    "snr_step_db",
    "max_trials",
    "stop_reversals",
    "down",
    "step_db",
    "initial_step_db",
    "initial_reversals",
    "threshold_reversals",
    "quest_spreads_db",
    "quest_lapse",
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
HEAD_KEYS = ("name", "calibration", "fill", "drive", "texture")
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
    "trim",
    "trim_before_s",
    "trim_after_s",
    "trim_length_s",
    "choose",
)
MODEL_KEYS = ("path",)


def build_protocol(
    raw: dict[str, Any], v: Validator, *, path: Path | None, sha256: str, text: str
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
    n_errors = len(v.errors)
    conditions = v.get(raw, "conditions", "", "str_list", CONDITIONS, check=_check_conditions)
    # a bad condition list is reported once, not again as what its default would need
    conditions_ok = len(v.errors) == n_errors
    procedure = v.get(raw, "procedure", "", "str", "fixed", choices=PROCEDURES)
    adaptive_raw = v.table(raw, "adaptive", "")
    if procedure == "adaptive":
        if "snrs_db" in raw:
            v.error(
                'snrs_db must not be given when procedure = "adaptive": the SNRs are the grid '
                "[adaptive] min_snr_db to max_snr_db in snr_step_db steps"
            )
        if "repetitions" in raw or "randomisation" in raw:
            v.error(
                'repetitions and randomisation do not apply when procedure = "adaptive" (the '
                "tracks are interleaved at random; [adaptive] max_trials sets their length)"
            )
        snrs = ()
    else:
        if adaptive_raw:
            v.error(
                '[adaptive] is given but procedure is not "adaptive" (add procedure = "adaptive")'
            )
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
        texture=v.get(head_t, "texture", "head", "str", ""),
        fill=v.get(head_t, "fill", "head", "float", HeadSpec().fill, minimum=0.1, maximum=3.0),
        drive=v.get(head_t, "drive", "head", "str", "", choices=("retarget", "blendshapes")),
    )
    model_t = v.table(raw, "model", "")
    v.check_keys(model_t, MODEL_KEYS, "[model]")
    model = ModelSpec(path=v.get(model_t, "path", "model", "str", ""))

    tokens = _tokens(raw.get("tokens"), v, response)
    adaptive = None
    if procedure == "adaptive":
        adaptive = _adaptive(adaptive_raw, v, n_labels=len(response.labels))
        if adaptive is not None:
            snrs = tuple(float(x) for x in adaptive.grid)
            problem = _check_snrs(snrs)
            if problem:
                v.error(f"the adaptive SNR grid {problem}")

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
        procedure=procedure,
        adaptive=adaptive,
    )
    # Cross-field rules (only over a condition list that is itself valid).
    for cond in protocol.conditions if conditions_ok else ():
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
    if not conditions_ok:
        return protocol
    if "audio_only" in protocol.conditions and show == "still_head" and not head.given:
        v.error('[audio_only] show = "still_head" needs a head: add [head] name = "..."')
    if practice_trials and practice_condition not in protocol.conditions:
        v.error(
            f"practice.condition {practice_condition!r} is not one of the protocol's "
            f"conditions ({', '.join(protocol.conditions)})"
        )
    return protocol


def _adaptive(t: dict[str, Any], v: Validator, *, n_labels: int) -> AdaptiveSpec | None:
    v.check_keys(t, ADAPTIVE_KEYS, "[adaptive]")
    d = AdaptiveSpec()
    s = "adaptive"
    spec = AdaptiveSpec(
        method=v.get(t, "method", s, "str", d.method, choices=ADAPTIVE_METHODS),
        target=v.get(t, "target", s, "float", d.target, minimum=0.0, maximum=1.0),
        start_snr_db=v.get(t, "start_snr_db", s, "float", d.start_snr_db),
        min_snr_db=v.get(t, "min_snr_db", s, "float", d.min_snr_db, minimum=-40.0, maximum=40.0),
        max_snr_db=v.get(t, "max_snr_db", s, "float", d.max_snr_db, minimum=-40.0, maximum=40.0),
        snr_step_db=v.get(t, "snr_step_db", s, "float", d.snr_step_db, minimum=0.1, maximum=20.0),
        max_trials=v.get(t, "max_trials", s, "int", d.max_trials, minimum=5, maximum=1000),
        stop_reversals=v.get(t, "stop_reversals", s, "int", d.stop_reversals, minimum=0),
        down=v.get(t, "down", s, "int", d.down, minimum=1, maximum=5),
        step_db=v.get(t, "step_db", s, "float", d.step_db, minimum=0.1, maximum=20.0),
        initial_step_db=v.get(
            t, "initial_step_db", s, "float", d.initial_step_db, minimum=0.1, maximum=40.0
        ),
        initial_reversals=v.get(t, "initial_reversals", s, "int", d.initial_reversals, minimum=0),
        threshold_reversals=v.get(
            t, "threshold_reversals", s, "int", d.threshold_reversals, minimum=2
        ),
        quest_spreads_db=tuple(v.get(t, "quest_spreads_db", s, "float_list", d.quest_spreads_db)),
        quest_lapse=v.get(t, "quest_lapse", s, "float", d.quest_lapse, minimum=0.0, maximum=0.2),
    )
    for problem in spec.problems(n_labels=n_labels):
        v.error(problem)
    return spec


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


def _response(t: dict[str, Any], v: Validator) -> ResponseSet:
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


def _participant_fields(value: Any, v: Validator) -> tuple[FieldSpec, ...]:
    if not isinstance(value, list) or not all(isinstance(x, dict) for x in value):
        v.error(
            "participant_fields must be an array of tables ([[participant_fields]]), "
            f"got {kind_name(value)}"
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


def _noise(t: dict[str, Any], v: Validator) -> NoiseSpec:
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


def _output(t: dict[str, Any], v: Validator) -> OutputSpec:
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


def _tokens(value: Any, v: Validator, response: ResponseSet) -> TokenSpec | None:
    if value is None:
        v.error('missing required table [tokens] (source = "grid" or "folder")')
        return None
    if not isinstance(value, dict):
        v.error(f"tokens must be a table, got {kind_name(value)}")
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
        trim=v.get(t, "trim", s, "str", d.trim, choices=TOKEN_TRIM),
        trim_before_s=v.get(
            t, "trim_before_s", s, "float", d.trim_before_s, minimum=0.0, maximum=2.0
        ),
        trim_after_s=v.get(t, "trim_after_s", s, "float", d.trim_after_s, minimum=0.0, maximum=2.0),
        trim_length_s=v.get(
            t, "trim_length_s", s, "float", d.trim_length_s, minimum=0.0, maximum=10.0
        ),
        choose=v.get(t, "choose", s, "str", d.choose, choices=TOKEN_CHOICE),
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
