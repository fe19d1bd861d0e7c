"""The validation kit: argument checks with one message style, versioned JSON, digests, folders.

Every package (avhead, perceptual, analysis) checks its arguments and files with these helpers,
so that a bad argument raises the same error class (:class:`~avhead.errors.ConfigError`)
everywhere and every message reads the same way::

    jobs must be an integer >= 1, got 0
    method must be one of hmmi, mmse, viterbi, got 'hmm' (did you mean 'hmmi'?)
    test_fraction must be a number in [0, 1), got 1.5

* :func:`check_option`, :func:`check_int`, :func:`check_number`: one argument each; they return
  the checked value (an ``int`` / ``float``) or raise ``error`` (ConfigError by default);
* :func:`read_versioned_json` / :func:`check_format`: a JSON document with ``format`` and
  ``version`` fields, read and checked with the file named in every message;
* :func:`sha256_file`, :func:`sha256_bytes`, :func:`sha256_text`: hex digests;
* :func:`atomic_folder`: write a whole folder next to its target, then swap it in;
* :class:`Validator`: collects every problem of a TOML table (typed keys with ranges, unknown
  keys with suggestions) and raises them together.
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
import json
import math
import numbers
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

from avhead.errors import AvheadError, ConfigError

__all__ = [
    "check_option",
    "check_int",
    "check_number",
    "suggest",
    "read_versioned_json",
    "check_format",
    "sha256_file",
    "sha256_bytes",
    "json_digest",
    "sha256_text",
    "atomic_folder",
    "Validator",
    "kind_name",
    "field_name",
]

ErrorType = type[AvheadError]


# --------------------------------------------------------------------------------------------
# One argument
# --------------------------------------------------------------------------------------------


def suggest(value: object, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest choice, or an empty string.

    Parameters
    ----------
    value : object
        The value given.
    choices : iterable of str
        The allowed values.

    Returns
    -------
    str
        The suggestion, with a leading space, or ``""`` when no choice is close.
    """
    near = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1, cutoff=0.5)
    return f" (did you mean {near[0]!r}?)" if near else ""


def check_option(
    name: str, value: Any, choices: Iterable[Any], *, error: ErrorType = ConfigError
) -> Any:
    """``value`` if it is one of ``choices``, else ``error`` naming them (with a suggestion).

    Parameters
    ----------
    name : str
        The argument's name in the message (``"--method"``, ``"scoring"``).
    value : object
        The value given.
    choices : iterable
        The allowed values.
    error : type, optional
        The exception class (default :class:`~avhead.errors.ConfigError`).

    Returns
    -------
    object
        ``value``.
    """
    choices = tuple(choices)
    if value not in choices:
        listing = ", ".join(str(c) for c in choices)
        raise error(f"{name} must be one of {listing}, got {value!r}{suggest(value, choices)}")
    return value


def _range_text(minimum, maximum, above, below) -> str:
    low = f"[{minimum:g}" if minimum is not None else (f"({above:g}" if above is not None else "")
    high = f"{maximum:g}]" if maximum is not None else (f"{below:g})" if below is not None else "")
    if low and high:
        return f" in {low}, {high}"
    if low:
        return f" >= {minimum:g}" if minimum is not None else f" > {above:g}"
    if high:
        return f" <= {maximum:g}" if maximum is not None else f" < {below:g}"
    return ""


def _in_range(x, minimum, maximum, above, below) -> bool:
    return not (
        (minimum is not None and x < minimum)
        or (maximum is not None and x > maximum)
        or (above is not None and x <= above)
        or (below is not None and x >= below)
    )


def check_int(
    name: str,
    value: Any,
    *,
    minimum: int | None = None,
    maximum: int | None = None,
    error: ErrorType = ConfigError,
) -> int:
    """``int(value)`` when it is an integer (not a bool) in ``[minimum, maximum]``.

    Parameters
    ----------
    name : str
        The argument's name in the message.
    value : object
        The value given (a Python or numpy integer).
    minimum, maximum : int, optional
        Inclusive bounds.
    error : type, optional
        The exception class (default :class:`~avhead.errors.ConfigError`).

    Returns
    -------
    int
    """
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not ok or not _in_range(value, minimum, maximum, None, None):
        raise error(
            f"{name} must be an integer{_range_text(minimum, maximum, None, None)}, got {value!r}"
        )
    return int(value)


def check_number(
    name: str,
    value: Any,
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    above: float | None = None,
    below: float | None = None,
    finite: bool = True,
    error: ErrorType = ConfigError,
) -> float:
    """``float(value)`` when it is a real number in the range.

    Parameters
    ----------
    name : str
        The argument's name in the message.
    value : object
        The value given (not a bool, never NaN).
    minimum, maximum : float, optional
        Inclusive bounds.
    above, below : float, optional
        Exclusive bounds.
    finite : bool
        Refuse infinities (default); ``False`` accepts them.
    error : type, optional
        The exception class (default :class:`~avhead.errors.ConfigError`).

    Returns
    -------
    float
    """
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    x = float(value) if ok else math.nan
    ok = ok and not math.isnan(x) and (math.isfinite(x) or not finite)
    if not ok or not _in_range(x, minimum, maximum, above, below):
        raise error(
            f"{name} must be a number{_range_text(minimum, maximum, above, below)}, got {value!r}"
        )
    return x


# --------------------------------------------------------------------------------------------
# Versioned JSON documents
# --------------------------------------------------------------------------------------------


def check_format(
    data: Any,
    *,
    format: str,
    version: int | str,
    where: str | os.PathLike[str],
    what: str = "",
    error: ErrorType = ConfigError,
) -> dict[str, Any]:
    """``data`` if it is an object whose ``format`` and ``version`` are the expected ones.

    Parameters
    ----------
    data : object
        A parsed JSON document.
    format : str
        The expected ``format`` field.
    version : int or str
        The expected ``version`` field.
    where : str or path
        The file or source named in the message.
    what : str, optional
        What the document is ("corpus", "baseline"), for the message.
    error : type, optional
        The exception class (default :class:`~avhead.errors.ConfigError`).

    Returns
    -------
    dict
    """
    what = f"{what} " if what else ""
    if not isinstance(data, Mapping) or data.get("format") != format:
        found = data.get("format") if isinstance(data, Mapping) else type(data).__name__
        raise error(f"{where}: expected {what}format {format!r}, found {found!r}")
    if data.get("version") != version:
        raise error(
            f"{where}: expected {what}format version {version}, found {data.get('version')!r} "
            f"(this avhead reads version {version})"
        )
    return dict(data)


def read_versioned_json(
    path: str | os.PathLike[str],
    *,
    format: str,
    version: int | str,
    what: str = "",
    error: ErrorType = ConfigError,
) -> dict[str, Any]:
    """Read the JSON object in ``path`` and check its ``format`` and ``version`` fields.

    Parameters
    ----------
    path : path
        The JSON file (a missing file, a folder or invalid JSON is ``error``).
    format, version, what, error
        As for :func:`check_format`.

    Returns
    -------
    dict
    """
    path = Path(path)
    label = f"{what} {path}" if what else str(path)
    if not path.exists():
        raise error(f"{label} does not exist")
    if not path.is_file():
        raise error(f"{label} is a folder, not a file" if path.is_dir() else f"{label} is no file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{label}: not valid JSON ({exc})") from None
    return check_format(data, format=format, version=version, where=path, what=what, error=error)


# --------------------------------------------------------------------------------------------
# Digests
# --------------------------------------------------------------------------------------------


def sha256_file(
    path: str | os.PathLike[str],
    *,
    chunk: int = 1 << 20,
    on_bytes: Callable[[int], object] | None = None,
) -> str:
    """Hex sha256 of a file's bytes.

    Parameters
    ----------
    path : path
        The file.
    chunk : int
        Bytes read at a time.
    on_bytes : callable, optional
        Called with the size of each chunk read (e.g. a progress bar's ``update``).

    Returns
    -------
    str
        64 hex digits.
    """
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
            if on_bytes is not None:
                on_bytes(len(block))
    return h.hexdigest()


def json_digest(data: Mapping[str, Any], *, exclude: Iterable[str] = ()) -> str:
    """sha256 of a JSON object's canonical form (keys sorted, no spaces, UTF-8).

    Keys in ``exclude`` (at the top level) are left out, e.g. the field that stores the digest.
    The same object read back from its JSON file gives the same digest.

    Parameters
    ----------
    data : mapping
        A JSON-compatible object.
    exclude : iterable of str, optional
        Top-level keys to leave out.

    Returns
    -------
    str
        The hex digest.
    """
    skip = set(exclude)
    body = {k: v for k, v in data.items() if k not in skip}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return sha256_text(text)


def sha256_bytes(data: bytes) -> str:
    """Hex sha256 of ``data``.

    Parameters
    ----------
    data : bytes
        The bytes to hash.

    Returns
    -------
    str
        The hex digest.
    """
    return hashlib.sha256(data).hexdigest()


def sha256_text(text: str) -> str:
    """Hex sha256 of ``text`` encoded as UTF-8.

    Parameters
    ----------
    text : str
        The text to hash.

    Returns
    -------
    str
        The hex digest.
    """
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------------------------
# Atomic folders
# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def atomic_folder(
    target: str | os.PathLike[str], *, marker: str, error: ErrorType = ConfigError
) -> Iterator[Path]:
    """Yield an empty temporary folder; on success it replaces ``target``.

    An interrupted or failed run leaves the previous folder (or nothing) in place, never a
    half-written one. An existing folder is only replaced when it holds ``marker`` (a file every
    folder written this way contains, so that ``-o ~`` cannot delete a home folder) or is empty.
    A parent folder that cannot be written is ``error``, not a PermissionError.

    Parameters
    ----------
    target : path
        The folder to create or replace.
    marker : str
        A file name that every folder written this way contains (checked before replacing).
    error : type, optional
        The exception class of refusals (default :class:`~avhead.errors.ConfigError`).

    Yields
    ------
    pathlib.Path
        The empty temporary folder to fill.
    """
    target = Path(target)
    if target.exists():
        if not target.is_dir():
            raise error(f"output {target} exists and is not a folder")
        if any(target.iterdir()) and not (target / marker).is_file():
            raise error(
                f"output folder {target} is not empty and holds no {marker}, so it is not a "
                "folder this command wrote; choose another folder or empty it"
            )
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    except OSError as exc:
        raise error(
            f"cannot write the output {target}: {exc.strerror or exc} in {target.parent}"
        ) from None
    try:
        yield tmp
        _publish_modes(tmp)
        if not (tmp / marker).is_file():
            raise error(f"internal: the new folder for {target} lacks {marker}")
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            old.rmdir()
            os.replace(target, old)
        try:
            os.replace(tmp, target)
        except BaseException:
            if old is not None:
                os.replace(old, target)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _publish_modes(folder: Path) -> None:
    """Give the new folder and its files the modes a plain ``mkdir`` / ``open`` would (umask)."""
    umask = os.umask(0)
    os.umask(umask)
    folder.chmod(0o777 & ~umask)
    for path in folder.rglob("*"):
        path.chmod((0o777 if path.is_dir() else 0o666) & ~umask)


# --------------------------------------------------------------------------------------------
# TOML tables: every problem at once
# --------------------------------------------------------------------------------------------


class Validator:
    """Collects problems of one file; each ``get`` checks one key's type and range.

    ``error`` is the class :meth:`raise_if_errors` raises (e.g. ProtocolError for protocols).

    Parameters
    ----------
    where : str
        The file (or ``<protocol>``) named in every message.
    error : type, optional
        The exception class :meth:`raise_if_errors` raises.
    """

    def __init__(self, where: str, *, error: ErrorType = ConfigError):
        self.where = where
        self.error_class = error
        self.errors: list[str] = []

    def error(self, message: str) -> None:
        self.errors.append(message)

    def raise_if_errors(self) -> None:
        if not self.errors:
            return
        if len(self.errors) == 1:
            raise self.error_class(f"{self.where}: {self.errors[0]}")
        listing = "; ".join(f"({i}) {e}" for i, e in enumerate(self.errors, 1))
        raise self.error_class(f"{self.where}: {len(self.errors)} problems: {listing}")

    def check_keys(self, table: Mapping[str, Any], allowed: tuple[str, ...], section: str) -> None:
        for key in table:
            if key not in allowed:
                self.error(
                    f"unknown key {key!r} in {section}{suggest(key, allowed)}; "
                    f"valid keys: {', '.join(allowed)}"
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
            self.error(
                f"{name} must be one of {', '.join(choices)}, got {converted!r}"
                f"{suggest(converted, choices)}"
            )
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
    """The TOML name of a value's type (string, integer, number, table...).

    Parameters
    ----------
    value : object
        A parsed TOML value.

    Returns
    -------
    str
        Its type's name in the TOML vocabulary.
    """
    return {
        str: "string",
        bool: "boolean",
        int: "integer",
        float: "number",
        list: "list",
        dict: "table",
    }.get(type(value), type(value).__name__)


def field_name(section: str, key: str) -> str:
    """``section.key`` (or ``key`` at the top level).

    Parameters
    ----------
    section : str
        The table's dotted name (``""`` at the top level).
    key : str
        The key.

    Returns
    -------
    str
        The field's full name, as messages give it.
    """
    return f"{section}.{key}" if section else key
