"""The errors of the perceptual package (protocols, stimulus sets, the response store, labels).

They derive from :class:`avhead.errors.AvheadError`, so the ``avhead`` command prints them as one
line and exits with code 2, like every other error a user can cause.
"""

from __future__ import annotations

from avhead.errors import AvheadError

__all__ = ["ProtocolError", "StimulusError", "StoreError", "VocabularyError"]


class ProtocolError(AvheadError):
    """An experiment protocol (TOML) is invalid."""


class StimulusError(AvheadError):
    """A stimulus set or its manifest is missing, incomplete or altered."""


class StoreError(AvheadError):
    """The response store cannot be opened, is corrupted, or a request conflicts with it."""


class VocabularyError(AvheadError):
    """A response label, response set or phonetic table is unknown or malformed."""
