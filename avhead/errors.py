"""The exception root of avhead, and the errors of its synthesis half.

Every error a user can cause derives from :class:`AvheadError`, in every package of the
distribution: the packages built on avhead define their own errors on this root. Messages name
the file, field or parameter, what was expected and what was found, so that the CLI can print
them as one line (``avhead: error: ...``) and exit with code 2.
"""

from __future__ import annotations

__all__ = [
    "AvheadError",
    "ConfigError",
    "DataError",
    "AudioError",
    "VideoError",
    "ModelError",
    "ConvergenceError",
    "CorpusError",
    "TrackingError",
    "TrackerConfigError",
    "HeadError",
    "CalibrationError",
    "RenderError",
]


class AvheadError(Exception):
    """Root of every error raised on bad input or an impossible request."""


class ConfigError(AvheadError, ValueError):
    """A parameter or option has an invalid value or type."""


class DataError(AvheadError):
    """A reference data file is missing, corrupted or cannot be fetched."""


class AudioError(AvheadError):
    """An audio file or waveform cannot be used (empty, non-finite, wrong channel count...)."""


class VideoError(AvheadError):
    """A video file cannot be decoded or encoded."""


class ModelError(AvheadError):
    """A model file is unreadable, of another format version, or inconsistent with its input."""


class ConvergenceError(ModelError):
    """Training produced a degenerate model that cannot be repaired by regularisation."""


class CorpusError(AvheadError):
    """A corpus folder or manifest is malformed."""


class TrackingError(AvheadError):
    """The face tracker cannot initialise or run on the given video."""


class TrackerConfigError(TrackingError, ConfigError):
    """A tracker parameter has an invalid value (both a tracking and a configuration error)."""


class HeadError(AvheadError):
    """A head model file cannot be loaded or lacks what is needed (geometry, UVs...)."""


class CalibrationError(AvheadError):
    """A calibration or rig file is malformed or does not match its head."""


class RenderError(AvheadError):
    """The offscreen renderer cannot be created or fails."""
