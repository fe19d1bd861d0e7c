"""A small validator for TOML tables: typed keys with ranges, unknown keys with suggestions.

Problems are collected (not raised one by one) so that a file's every mistake is reported at
once, each naming the field, what was expected and what was found.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping
from typing import Any

from perceptual.errors import ProtocolError

__all__ = ["Validator", "kind_name", "field_name"]


class Validator:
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
            self.error(
                f"{field_name(section, key)} must be a table, got {kind_name(value)} {value!r}"
            )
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
        name = field_name(section, key)
        if key not in table:
            if required:
                self.error(f"missing required key {name}")
            return default
        value = table[key]
        converted = _convert(value, kind)
        if converted is _BAD:
            self.error(f"{name} must be {_KIND_TEXT[kind]}, got {kind_name(value)} {value!r}")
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


def kind_name(value: Any) -> str:
    return {
        str: "string",
        bool: "boolean",
        int: "integer",
        float: "number",
        list: "list",
        dict: "table",
    }.get(type(value), type(value).__name__)


def field_name(section: str, key: str) -> str:
    return f"{section}.{key}" if section else key
