"""``avhead experiment synctest``: flash-and-click clips through the trials' own player.

:class:`SyncTestWindow` shows a fixation cross, plays one sync-test clip
(:func:`perceptual.synctest.write_sync_clip`: a white frame and a click at the same instant) with
the same :class:`~perceptual.gui.player.ClipPlayer` (two preloaded slots, painted video view,
chosen audio output) as ``experiment run``, then a short blank, and so on for every clip. A
photodiode taped on the screen's centre and a microphone at the listener's ear, recorded on two
channels, give the lab's own measurement (``avhead experiment sync-analyse``). With a ``meter``
(a recording of the output's monitor) each clip's offset is also measured in place.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QColor, QKeyEvent
from PySide6.QtWidgets import QMainWindow

from perceptual.gui.player import ClipPlayer, PlaybackReport, VideoView

__all__ = ["SyncTestWindow"]


class SyncTestWindow(QMainWindow):
    """Plays ``clips`` one after the other (see the module docstring); Esc stops."""

    def __init__(
        self,
        clips: list[Path],
        *,
        audio_device: Any = None,
        meter: Any = None,
        fixation_ms: int = 500,
        gap_ms: int = 300,
    ) -> None:
        super().__init__()
        self.setWindowTitle("avhead experiment synctest")
        self.clips = [Path(c) for c in clips]
        self.meter = meter
        self.fixation_ms, self.gap_ms = int(fixation_ms), int(gap_ms)
        self.view = VideoView(self, background=QColor(20, 20, 20))
        self.view.scale = 1.0  # the flash fills the screen's height: easy to tape a diode on
        self.setCentralWidget(self.view)
        self.player = ClipPlayer(self.view, self)
        if audio_device is not None:
            from perceptual.audio_devices import qt_device

            self.player.set_audio_device(qt_device(audio_device))
        self.player.finished.connect(self._on_finished)
        self.player.failed.connect(self._on_failed)
        self.reports: list[PlaybackReport] = []
        self.error: str | None = None
        self.done = False
        self._index = 0
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.timeout.connect(self._start_clip)

    def start(self) -> None:
        if self.clips:
            self.player.warm_up(self.clips[0])
        self._next()

    def _next(self) -> None:
        if self._index >= len(self.clips):
            self.done = True
            self.player.shutdown()
            self.close()
            return
        self.view.show_fixation()
        self._timer.start(self.fixation_ms)

    def _start_clip(self) -> None:
        self.player.play(self.clips[self._index])

    def _on_finished(self, report: PlaybackReport) -> None:
        self.view.show_blank()
        self._index += 1
        if self._index < len(self.clips):
            self.player.preload(self.clips[self._index])
        if self.meter is not None:
            report = self.meter.measure(report)
        self.reports.append(report)
        QTimer.singleShot(self.gap_ms, self._next)

    def _on_failed(self, message: str) -> None:
        self.error = message
        self.player.shutdown()
        self.close()

    def keyPressEvent(self, event: QKeyEvent) -> None:
        if event.key() == Qt.Key.Key_Escape:
            self.error = f"stopped by Esc after {len(self.reports)} of {len(self.clips)} clips"
            self.player.shutdown()
            self.close()
        else:
            super().keyPressEvent(event)
