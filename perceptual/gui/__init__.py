"""The Qt (PySide6) experiment GUI of ``avhead experiment run``.

Importing this package does not import Qt; :func:`run_experiment` and the modules
:mod:`perceptual.gui.window`, :mod:`perceptual.gui.widgets` and :mod:`perceptual.gui.player` do.
"""

from __future__ import annotations

import os
from typing import Any

# Qt's FFmpeg backend prints every opened file's stream layout to stderr; keep stderr for real
# problems (set QT_LOGGING_RULES yourself to see them). Must happen before Qt is imported.
os.environ.setdefault("QT_LOGGING_RULES", "qt.multimedia.*=false")

__all__ = ["run_experiment"]


def run_experiment(**kwargs: Any) -> int:
    """Open the experiment window and run Qt's event loop (see :func:`perceptual.gui.app.run`)."""
    from perceptual.gui.app import run

    return run(**kwargs)
