"""Experiment protocols: a TOML file that says what is presented, how, and to whom.

:func:`load_protocol` parses and validates a protocol file (the schema is documented in
``docs/protocols.md``) into a frozen :class:`Protocol`. Validation collects every problem it
finds and raises one :class:`~perceptual.errors.ProtocolError` that lists them, each naming the
file, the field, what was expected and what was found; unknown keys come with the nearest valid
one ("did you mean 'snrs_db'?").

Paths inside a protocol are strings resolved by :meth:`Protocol.resolve_path`: ``data:REL``
is a file of the reference-data folder (``AVHEAD_DATA``), a relative path is relative to the
folder holding the protocol file, an absolute path is used as is.
"""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path

from perceptual._protocol_schema import build_protocol
from perceptual._validate import Validator
from perceptual.errors import ProtocolError
from perceptual.protocol_spec import (
    CONDITIONS,
    NEEDS_HEAD,
    NEEDS_MODEL,
    PROTOCOL_VERSION,
    FieldSpec,
    HeadSpec,
    ModelSpec,
    NoiseSpec,
    OutputSpec,
    Protocol,
    ResponseSet,
    TokenSpec,
)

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

# --------------------------------------------------------------------------------------------
# Parsing and validation
# --------------------------------------------------------------------------------------------


def load_protocol(path: str | Path) -> Protocol:
    """Read, parse and validate a protocol TOML file.

    Parameters
    ----------
    path : str or pathlib.Path
        The protocol file.

    Returns
    -------
    Protocol
        The validated protocol; its ``sha256`` is that of the file's bytes.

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
    """Parse and validate protocol TOML ``text`` (``path`` is used in messages and paths).

    Parameters
    ----------
    text : str
        The protocol's TOML text.
    path : pathlib.Path or None, optional
        The file it came from: named in messages, and relative paths resolve against its folder.
    sha256 : str or None, optional
        Hex digest to record; None: the sha256 of ``text`` encoded as UTF-8.

    Returns
    -------
    Protocol
        The validated protocol.

    Raises
    ------
    ProtocolError
        When ``text`` is not valid TOML or breaks the schema; the message lists every problem.
    """
    where = str(path) if path is not None else "<protocol>"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(f"{where}: not valid TOML: {exc}") from exc
    if sha256 is None:
        sha256 = hashlib.sha256(text.encode("utf-8")).hexdigest()
    v = Validator(where)
    protocol = build_protocol(raw, v, path=path, sha256=sha256, text=text)
    v.raise_if_errors()
    return protocol
