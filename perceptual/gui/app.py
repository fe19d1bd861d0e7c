"""Start the experiment application: a QApplication and one :class:`ExperimentWindow`."""

from __future__ import annotations

import logging
import os
import sys
from typing import Any

from avhead.errors import ConfigError
from perceptual.qt_messages import route_qt_messages
from perceptual.store import ResponseStore

__all__ = ["run", "ensure_application", "check_display", "FIRST_SCREEN_ENV"]

_log = logging.getLogger(__name__)

#: Set to a PNG file name, ``avhead experiment run`` saves its first painted screen there,
#: prints ``first screen painted: FILE`` on stderr and quits: how the start-up benchmark
#: (``benchmarks/bench_commands.py``) knows when the participant would see the window.
FIRST_SCREEN_ENV = "AVHEAD_FIRST_SCREEN"


def _quit_after_first_paint(app, window, png: str) -> None:
    """Once ``window`` has been painted (its first paint event handled), save what it shows to
    ``png``, say so on stderr and quit the event loop."""
    from PySide6.QtCore import QEvent, QObject, QTimer

    class _FirstPaint(QObject):
        done = False

        def eventFilter(self, obj, event):  # Qt's name
            if event.type() == QEvent.Type.Paint and not self.done:
                self.done = True
                QTimer.singleShot(0, finish)  # after this paint event has been handled
            return False

    def finish() -> None:
        window.grab().save(png)
        print(f"first screen painted: {png}", file=sys.stderr, flush=True)
        app.quit()

    watcher = _FirstPaint(window)
    window.installEventFilter(watcher)
    window._first_paint_watcher = watcher  # kept alive with the window


def _dispose(window) -> None:
    """Delete ``window`` now: a caller that runs several sessions in one process (a test
    suite, a notebook) must not find the last one's window, timers and players still alive."""
    from PySide6.QtCore import QCoreApplication, QEvent

    if window.isVisible():
        window.force_close()
    window.deleteLater()
    QCoreApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)


def check_display() -> None:
    """Raise a clear error when Qt would find no screen (instead of Qt aborting the process)."""
    if os.environ.get("QT_QPA_PLATFORM") or not sys.platform.startswith("linux"):
        return
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    raise ConfigError(
        "no display for the experiment window (neither DISPLAY nor WAYLAND_DISPLAY is set): run "
        "it on the lab computer's desktop, or set QT_QPA_PLATFORM=offscreen for a headless try"
    )


def ensure_application():
    """The running QApplication, created if needed."""
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance()
    if app is None:
        route_qt_messages()
        app = QApplication([sys.argv[0] if sys.argv else "avhead"])
        app.setApplicationName("avhead experiment")
    return app


def run(
    *,
    protocol: Any,
    stimulus_set: Any,
    store: ResponseStore,
    participant: str | None = None,
    resume: bool = False,
    fullscreen: bool = False,
    timing: Any = None,
    experimenter_screen: bool = True,
    size: tuple[int, int] = (1280, 720),
    resume_hint: str = "",
    audio_device: Any = None,
    silent: bool = False,
    meter: Any = None,
) -> int:
    """Show the window and run until it is closed.

    Returns 0 when the session was completed (or never started), 3 when it was interrupted
    (Quit, or the window closed): then the exact resume command is printed on stderr.
    """
    app = ensure_application()
    from PySide6.QtCore import QCoreApplication, QEvent

    from perceptual.gui.window import ExperimentWindow

    window = ExperimentWindow(
        protocol=protocol,
        stimulus_set=stimulus_set,
        store=store,
        participant=participant,
        resume=resume,
        timing=timing,
        experimenter_screen=experimenter_screen,
        resume_hint=resume_hint,
        audio_device=audio_device,
        silent=silent,
        meter=meter,
    )
    window.resize(*size)
    first_screen = os.environ.get(FIRST_SCREEN_ENV)
    if first_screen:
        _quit_after_first_paint(app, window, first_screen)
    if fullscreen:
        window.showFullScreen()
    else:
        window.show()
    window.raise_()
    window.activateWindow()  # keyboard focus from the start (also without a window manager)
    code = app.exec()
    # Qt's quit() closes the windows first, and the last one closing posts a second Quit
    # event that exec() no longer handles: delivered later, outside exec(), it makes every
    # event loop of this thread return at once (a later session's clips would never end).
    QCoreApplication.removePostedEvents(app, QEvent.Type.Quit)
    session, resume_command = window.session, window.resume_command()
    _dispose(window)
    if session is not None:
        done, total = session.progress()
        _log.info("participant %s: %d of %d trials answered", session.participant, done, total)
        if meter is not None:
            summary = meter.summary()
            store.set_presentation(session.session_id, "monitor_sync", summary)
            _log.info("measured through the monitor: %s", summary)
        if not session.finished:
            print(
                f"avhead: session of {session.participant} interrupted after {done} of {total} "
                f"trials; resume it with:\n  {resume_command}",
                file=sys.stderr,
            )
            return 3
    return int(code)
