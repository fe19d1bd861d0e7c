"""The Qt (PySide6) experiment GUI of ``avhead experiment run``.

Importing this package does not import Qt; :func:`run_experiment` and the modules
:mod:`perceptual.gui.window`, :mod:`perceptual.gui.widgets` and :mod:`perceptual.gui.player` do.
"""

from __future__ import annotations

from typing import Any

__all__ = ["run_experiment"]


def run_experiment(**kwargs: Any) -> int:
    """Open the experiment window and run Qt's event loop (see :func:`perceptual.gui.app.run`)."""
    from perceptual.gui.app import run

    return run(**kwargs)
