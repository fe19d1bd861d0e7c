"""Overlap producing items with consuming them: a consumer in one background thread.

Rendering a talking head and encoding its frames are both heavy, and the encoder (PyAV/x264
and swscale) releases the GIL: :func:`in_background` runs ``consume(item)`` for each item in
order on one worker thread while the caller produces the next, with a bounded queue between
them (so memory stays at ``depth`` frames). An exception in the worker is raised in the
caller, at the next :meth:`Background.put` or when the block ends; an exception in the caller
stops the worker without consuming the rest.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable, Iterator
from typing import Any

from avhead.errors import ConfigError

__all__ = ["Background", "in_background"]

_STOP = object()


class Background:
    """A worker thread calling ``consume(item)`` for every :meth:`put` item, in order."""

    def __init__(self, consume: Callable[[Any], object], *, depth: int = 8, name: str = "worker"):
        if depth < 1:
            raise ConfigError(f"background queue depth must be >= 1, got {depth!r}")
        self._consume = consume
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._abort = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            if self._error is not None or self._abort.is_set():
                continue  # drain: the caller will learn of the error
            try:
                self._consume(item)
            except BaseException as exc:  # handed to the caller's thread
                self._error = exc

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def put(self, item: Any) -> None:
        """Queue ``item`` (blocks while ``depth`` items wait); raises the worker's error."""
        self._raise()
        self._queue.put(item)

    def close(self, *, abort: bool = False) -> None:
        """Wait for the queued items (or drop them with ``abort``); raise the worker's error."""
        if abort:
            self._abort.set()
        self._queue.put(_STOP)
        self._thread.join()
        if not abort:
            self._raise()


@contextlib.contextmanager
def in_background(
    consume: Callable[[Any], object], *, depth: int = 8, name: str = "worker"
) -> Iterator[Callable[[Any], None]]:
    """``with in_background(writer.write) as put: put(frame) ...`` (see the module doc)."""
    worker = Background(consume, depth=depth, name=name)
    try:
        yield worker.put
    except BaseException:
        worker.close(abort=True)
        raise
    worker.close()
