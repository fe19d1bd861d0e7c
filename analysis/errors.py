"""The errors of the analysis package.

They derive from :class:`avhead.errors.AvheadError`, so the ``avhead`` command prints them as one
line and exits with code 2, like every other error a user can cause.
"""

from __future__ import annotations

from avhead.errors import AvheadError

__all__ = ["AnalysisError"]


class AnalysisError(AvheadError):
    """Responses or evaluation results are malformed for analysis."""
