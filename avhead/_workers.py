"""Worker processes that die with their parent.

A command killed with SIGKILL cannot clean up: without help its worker processes would go on
with the tasks already queued to them (and keep multiprocessing's resource tracker alive).
:func:`die_with_parent` asks Linux to send the calling process SIGKILL when its parent exits
(``PR_SET_PDEATHSIG``); every pool initializer of avhead, perceptual and analysis calls it.
Elsewhere it does nothing.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys

__all__ = ["die_with_parent", "usable_cores"]

_PR_SET_PDEATHSIG = 1


def usable_cores() -> int:
    """The number of cores this process may use (its CPU affinity, not the machine's count).

    Returns
    -------
    int
        At least 1.
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def die_with_parent(sig: int = signal.SIGKILL) -> None:
    """Have this process receive ``sig`` when its parent exits (Linux); else a no-op."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import multiprocessing

    parent = multiprocessing.parent_process()  # None outside a multiprocessing child
    expected = parent.pid if parent is not None else os.getppid()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(sig))
    if os.getppid() != expected:  # the parent died before the request took effect
        os.kill(os.getpid(), sig)


def dask_setup(worker: object) -> None:
    """Dask preload hook (``preload=["avhead._workers"]``): the worker dies with its parent."""
    die_with_parent()
