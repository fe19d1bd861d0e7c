"""Figures saved in forked processes, so that a report's figures render on every core.

Rendering (Agg) is most of what ``avhead report`` spends after its analysis: a confusion figure
with a few hundred cell counts takes most of a second to draw, and drawing holds the GIL, so
threads cannot share it. A forked child already holds the built figure (copy-on-write: nothing
is pickled), draws and writes it, and exits; the report goes on building the next section in
the meantime. The files are the same bytes as when saved in the process itself.

Forking is only safe in a process with a single thread (a lock held by another thread at the
fork stays locked in the child), so :class:`FigureWorkers` saves in-process whenever other
threads run (a GUI, a test runner's workers), on one core, or where ``fork`` does not exist.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from analysis.errors import AnalysisError
from avhead._workers import die_with_parent, usable_cores

__all__ = ["FigureWorkers"]

_MESSAGE_LIMIT = 2000


class FigureWorkers:
    """Save figures in up to ``max_workers`` forked children; :meth:`wait` before using the files.

    A context manager: leaving it by an exception stops and reaps the children still running
    (so none writes into a folder that is being removed); leaving it normally waits for them.

    Parameters
    ----------
    max_workers : int or None, optional
        Children at once (default: the available cores). ``0`` or ``1`` saves in-process.
    """

    def __init__(self, max_workers: int | None = None):
        self.max_workers = usable_cores() if max_workers is None else int(max_workers)
        self._running: list[tuple[int, int, str]] = []  # (pid, read end of its pipe, stem)
        self._failures: list[str] = []

    @property
    def forking(self) -> bool:
        """Whether :meth:`submit` forks now (False: it saves in this process)."""
        return self.max_workers > 1 and hasattr(os, "fork") and threading.active_count() == 1

    def submit(
        self,
        save: Callable[..., object],
        fig,
        stem: str | os.PathLike[str],
        *,
        formats: Sequence[str],
    ) -> None:
        """``save(fig, stem, formats=formats)``, in a child when :attr:`forking`.

        In-process, an error of ``save`` is raised here; from a child it is raised by
        :meth:`wait` as :class:`~analysis.errors.AnalysisError` naming the figure.
        """
        if not self.forking:
            save(fig, stem, formats=formats)
            return
        while len(self._running) >= self.max_workers:
            self._reap(self._running.pop(0))
        read_end, write_end = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: save, report a failure through the pipe, never return
            code = 1
            try:
                os.close(read_end)
                die_with_parent()  # a report killed outright leaves no child drawing on
                save(fig, stem, formats=formats)
                code = 0
            except BaseException as exc:
                message = f"{type(exc).__name__}: {exc}".encode("utf-8", "replace")
                with contextlib.suppress(OSError):
                    os.write(write_end, message[:_MESSAGE_LIMIT])
            finally:
                os._exit(code)  # no atexit handlers, no second flush of the parent's buffers
        os.close(write_end)
        self._running.append((pid, read_end, Path(stem).name))

    def wait(self) -> None:
        """Wait for every child; raise :class:`~analysis.errors.AnalysisError` if one failed."""
        while self._running:
            self._reap(self._running.pop(0))
        if self._failures:
            failures, self._failures = self._failures, []
            raise AnalysisError(
                f"{len(failures)} figure(s) could not be saved: " + "; ".join(failures)
            )

    def _reap(self, child: tuple[int, int, str]) -> None:
        pid, read_end, stem = child
        chunks = []
        try:
            while chunk := os.read(read_end, 4096):
                chunks.append(chunk)
        finally:
            os.close(read_end)
        _, status = os.waitpid(pid, 0)
        code = os.waitstatus_to_exitcode(status)
        if code != 0:
            said = b"".join(chunks).decode("utf-8", "replace").strip()
            how = said or (f"killed by signal {-code}" if code < 0 else f"exit status {code}")
            self._failures.append(f"figure {stem}: {how}")

    def _stop(self) -> None:
        for pid, _read_end, _stem in self._running:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
        running, self._running = self._running, []
        for child in running:
            self._reap(child)
        self._failures = []

    def __enter__(self) -> FigureWorkers:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._stop()
        else:
            self.wait()
