"""Clip playback for the experiment: preloaded QMediaPlayers, a painted video view, onset timing.

:class:`ClipPlayer` keeps two :class:`QMediaPlayer` slots: while one plays the current clip,
the other loads the next one (:meth:`ClipPlayer.preload`), so :meth:`ClipPlayer.play` only has
to start an already opened, already demuxed file. Video frames go through a
:class:`QVideoSink` to :class:`VideoView`, a plain widget that paints the latest frame (so it
also renders offscreen and in ``QWidget.grab()``), and reports the wall-clock time at which
each frame was actually painted.

Timing, per clip (:class:`PlaybackReport`), all in milliseconds on ``time.perf_counter``:

- ``onset_ms``: from :meth:`ClipPlayer.play` (the trial onset) to the first painted frame,
  minus that frame's timestamp; for a clip without video, to the start of the media clock.
- ``av_offset_ms``: the video's origin (median over painted frames of paint time − frame
  timestamp) minus the media clock's origin (lower envelope over ``positionChanged`` samples of
  emission time − position). With an audio device the media clock is the audio clock, so this
  is how late the picture runs behind the sound; without one (this machine) the clock is
  Qt's system clock and the figure is the video's lag behind the nominal timeline.
- ``load_wait_ms``: time :meth:`~ClipPlayer.play` had to wait for the file to load (0 when the
  clip was preloaded in time).
"""

from __future__ import annotations

import logging
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

from PySide6.QtCore import QObject, QPointF, QRectF, QSize, Qt, QTimer, QUrl, Signal, Slot
from PySide6.QtGui import QColor, QImage, QPainter, QPen
from PySide6.QtMultimedia import QAudioOutput, QMediaPlayer, QVideoFrame, QVideoSink
from PySide6.QtWidgets import QSizePolicy, QWidget

__all__ = ["ClipPlayer", "PlaybackReport", "VideoView"]

_log = logging.getLogger(__name__)

#: How long after a clip's expected end the player ends it itself (ms), and the duration assumed
#: for a clip not loaded yet when it is started.
WATCHDOG_MS = 3000
WATCHDOG_UNKNOWN_MS = 10000


@dataclass(frozen=True)
class PlaybackReport:
    """How one clip was presented (see the module docstring for the definitions)."""

    path: str
    onset_ms: float | None
    av_offset_ms: float | None
    load_wait_ms: float
    n_frames: int
    duration_ms: float
    #: ``perf_counter`` (s) of the trial onset, and of the video's origin (paint time − pts)
    t_play_s: float | None = None
    video_origin_s: float | None = None
    #: how ``onset_ms`` and ``av_offset_ms`` were measured: "qt clock" (the player's own
    #: estimate) or "monitor" (a recording of the sound device, :mod:`perceptual.presentation`)
    measured_by: str = "qt clock"


class VideoView(QWidget):
    """Paints the current video frame (aspect kept, centred), a fixation cross, or nothing."""

    def __init__(self, parent: QWidget | None = None, *, background: QColor | None = None):
        super().__init__(parent)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setMinimumSize(QSize(160, 120))
        self._background = background or QColor(128, 128, 128)
        self._image: QImage | None = None
        self._image_pts_us: int | None = None
        self._painted_pts: int | None = None
        self._mode = "blank"
        self.scale = 0.8  # largest share of the widget's height (and width) the video may use
        self.paint_listener = None  # callable(pts_us, perf_counter_s) after a new frame is painted

    @property
    def mode(self) -> str:
        return self._mode

    def show_fixation(self) -> None:
        self._mode, self._image = "fixation", None
        self.update()

    def show_blank(self) -> None:
        self._mode, self._image = "blank", None
        self.update()

    def show_video(self) -> None:
        self._mode = "video"
        self.update()

    def set_frame(self, image: QImage | None, pts_us: int | None) -> None:
        self._image, self._image_pts_us = image, pts_us
        self._painted_pts = None
        self.update()

    def video_rect(self) -> QRectF:
        """Where the current frame is drawn (aspect ratio kept)."""
        if self._image is None or self._image.isNull():
            return QRectF()
        w, h = self.width() * self.scale, self.height() * self.scale
        iw, ih = self._image.width(), self._image.height()
        k = min(w / iw, h / ih)
        dw, dh = iw * k, ih * k
        return QRectF((self.width() - dw) / 2, (self.height() - dh) / 2, dw, dh)

    def paintEvent(self, event) -> None:
        painter = QPainter(self)
        painter.fillRect(self.rect(), self._background)
        if self._mode == "fixation":
            size = max(12.0, min(self.width(), self.height()) * 0.05)
            pen = QPen(QColor(20, 20, 20))
            pen.setWidthF(max(2.0, size / 8))
            painter.setPen(pen)
            c = QPointF(self.width() / 2, self.height() / 2)
            painter.drawLine(c - QPointF(size, 0), c + QPointF(size, 0))
            painter.drawLine(c - QPointF(0, size), c + QPointF(0, size))
        elif self._mode == "video" and self._image is not None and not self._image.isNull():
            painter.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform)
            painter.drawImage(self.video_rect(), self._image)
        painter.end()
        if (
            self._mode == "video"
            and self._image is not None
            and self.paint_listener is not None
            and self._painted_pts != self._image_pts_us
        ):
            self._painted_pts = self._image_pts_us
            self.paint_listener(self._image_pts_us, time.perf_counter())


def _has_output_device() -> bool:
    from PySide6.QtMultimedia import QMediaDevices

    return not QMediaDevices.defaultAudioOutput().isNull()


class _Relay(QObject):
    """Receives one slot's media signals for the player, in the GUI thread.

    A QObject receiver (not a lambda) so that a signal emitted by a media thread, such as the
    sink's frames, is queued to the GUI thread instead of running Python there: a media thread
    waiting for the GIL while the GUI thread waits for that thread froze a session once.
    """

    def __init__(self, owner: ClipPlayer, slot: _Slot) -> None:
        super().__init__(owner)
        self._owner, self._slot = owner, slot

    @Slot(QMediaPlayer.MediaStatus)
    def status(self, status) -> None:
        self._owner._on_status(self._slot, status)

    @Slot(QMediaPlayer.Error, str)
    def error(self, error, text: str) -> None:
        self._owner._on_error(self._slot, error, text)

    @Slot("qlonglong")
    def position(self, position_ms: int) -> None:
        self._owner._on_position(self._slot, position_ms)

    @Slot(QVideoFrame)
    def frame(self, frame: QVideoFrame) -> None:
        self._owner._on_frame(self._slot, frame)


class _Slot:
    """One QMediaPlayer with its sink and audio output."""

    def __init__(self, owner: ClipPlayer, index: int, *, audio: bool) -> None:
        self.index = index
        self.owner = owner
        self.player = QMediaPlayer(owner)
        self.sink = QVideoSink(owner)
        self.player.setVideoSink(self.sink)
        # No audio output without an output device: a media backend with an audio output
        # runs an audio renderer, whose teardown in its own thread can deadlock with the GUI
        # thread over Python's GIL (the renderer disconnects from the Python-wrapped output);
        # with no device there is nothing to hear, and the clock is the system's either way.
        self.audio: QAudioOutput | None = None
        if audio:
            self.attach_audio()
        self.path: str | None = None
        self.loaded = False
        self.failed: str | None = None
        self.relay: _Relay | None = None

    def attach_audio(self) -> QAudioOutput:
        """The slot's audio output, created (full volume) and attached on first use."""
        if self.audio is None:
            self.audio = QAudioOutput(self.owner)
            self.audio.setVolume(1.0)
            self.player.setAudioOutput(self.audio)
        return self.audio


class ClipPlayer(QObject):
    """Plays clips into a :class:`VideoView`, with one clip preloaded ahead (see module doc)."""

    #: emitted when a clip has played to its end, with its :class:`PlaybackReport`
    finished = Signal(object)
    #: emitted with a one-line message when a clip cannot be played
    failed = Signal(str)

    def __init__(self, view: VideoView, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.view = view
        view.paint_listener = self._on_painted
        audio = _has_output_device()
        self._slots = [_Slot(self, 0, audio=audio), _Slot(self, 1, audio=audio)]
        queued = Qt.ConnectionType.QueuedConnection
        for slot in self._slots:
            relay = slot.relay = _Relay(self, slot)
            slot.player.mediaStatusChanged.connect(relay.status)
            slot.player.errorOccurred.connect(relay.error)
            slot.player.positionChanged.connect(relay.position)
            slot.sink.videoFrameChanged.connect(relay.frame, queued)  # from the decoder's thread
        self._active: _Slot | None = None
        self._warming: _Slot | None = None
        self._warm_frames = 0
        # A clip whose end never comes (a status change the media backend did not emit, seen
        # under load) must not stall a session: it is ended this long after its expected end.
        self._watchdog = QTimer(self)
        self._watchdog.setSingleShot(True)
        self._watchdog.timeout.connect(self._on_watchdog)
        self._reset_measurement()

    def set_audio_device(self, device) -> None:
        """Play through ``device`` (a ``QAudioDevice``) instead of the default output."""
        for slot in self._slots:
            slot.attach_audio().setDevice(device)

    # -- loading ------------------------------------------------------------------------------

    def preload(self, path: str | Path) -> None:
        """Open ``path`` in the idle slot so that a later :meth:`play` starts at once."""
        path = str(Path(path).resolve())
        if any(s.path == path and s.failed is None for s in self._slots):
            return
        slot = next(s for s in self._slots if s is not self._active)
        self._load(slot, path)

    def warm_up(self, path: str | Path) -> None:
        """Play ``path`` once, muted and unpainted, then rewind it: the first trial then does
        not pay for starting the decoders and the video pipeline (measured: the first clip's
        picture came ~0.8 s late under X11 without this)."""
        path = str(Path(path).resolve())
        slot = next(s for s in self._slots if s is not self._active)
        if slot.path != path or slot.failed is not None:
            self._load(slot, path)
        self._warming, self._warm_frames = slot, 0
        if slot.audio is not None:
            slot.audio.setMuted(True)
        if slot.loaded:
            slot.player.play()

    @property
    def warming(self) -> bool:
        return self._warming is not None

    def _end_warm_up(self) -> None:
        slot, self._warming = self._warming, None
        if slot is not None:
            slot.player.pause()
            slot.player.setPosition(0)
            if slot.audio is not None:
                slot.audio.setMuted(False)

    def is_ready(self, path: str | Path) -> bool:
        path = str(Path(path).resolve())
        return any(s.path == path and s.loaded for s in self._slots)

    def _load(self, slot: _Slot, path: str) -> None:
        slot.player.stop()
        slot.path, slot.loaded, slot.failed = path, False, None
        slot.player.setSource(QUrl.fromLocalFile(path))

    # -- playing ------------------------------------------------------------------------------

    def play(self, path: str | Path) -> None:
        """Start ``path`` now (the trial onset is this call); waits for loading if needed."""
        path = str(Path(path).resolve())
        if self._warming is not None:
            self._end_warm_up()
        self._reset_measurement()
        self._t_play = time.perf_counter()
        slot = next((s for s in self._slots if s.path == path and s.failed is None), None)
        if slot is None:
            slot = next(s for s in self._slots if s is not self._active)
            self._load(slot, path)
        self._active = slot
        self.view.set_frame(None, None)
        self.view.show_video()
        duration = slot.player.duration() if slot.loaded else 0
        self._watchdog.start((duration if duration > 0 else WATCHDOG_UNKNOWN_MS) + WATCHDOG_MS)
        if slot.loaded:
            self._start(slot)
        # else: _on_status starts it on LoadedMedia

    def stop(self) -> None:
        """Stop the current clip (no report is emitted)."""
        self._watchdog.stop()
        if self._active is not None:
            self._active.player.stop()
            self._active = None
        self._reset_measurement()

    def shutdown(self) -> None:
        """Stop every slot and release its file (call before the player is destroyed)."""
        self.stop()
        for slot in self._slots:
            slot.player.stop()
            slot.player.setSource(QUrl())
            slot.path, slot.loaded, slot.failed = None, False, None

    @property
    def frame_shown(self) -> bool:
        """Whether the current clip's first frame has been painted."""
        return self._first_paint is not None

    @property
    def playing(self) -> bool:
        return self._active is not None and self._t_start is not None

    def _start(self, slot: _Slot) -> None:
        self._t_start = time.perf_counter()
        duration = slot.player.duration()
        if duration > 0:  # known now, if the clip was still loading when it was played
            self._watchdog.start(duration + WATCHDOG_MS)
        slot.player.setPosition(0)
        slot.player.play()

    def _reset_measurement(self) -> None:
        self._t_play: float | None = None
        self._t_start: float | None = None
        self._frame_origins: list[float] = []  # paint time - pts, s
        self._clock_origins: list[float] = []  # emission time - position, s
        self._first_paint: float | None = None
        self._first_pts_us: int | None = None
        self._has_video = False

    # -- Qt signal handlers -------------------------------------------------------------------

    def _on_status(self, slot: _Slot, status: QMediaPlayer.MediaStatus) -> None:
        S = QMediaPlayer.MediaStatus
        if status == S.LoadedMedia and not slot.loaded:
            slot.loaded = True
            slot.player.pause()  # opens the decoders; keeps position at 0
            if slot is self._warming:
                slot.player.play()
            elif slot is self._active and self._t_start is None:
                self._start(slot)
        elif status == S.EndOfMedia and slot is self._warming:
            self._end_warm_up()
        elif status == S.EndOfMedia and slot is self._active and self._t_start is not None:
            self._finish(slot)
        elif status == S.InvalidMedia:
            self._on_error(slot, None, f"cannot decode {slot.path}")

    def _on_watchdog(self) -> None:
        slot = self._active
        if slot is None:
            return
        _log.warning(
            "clip %s did not report its end %.1f s after it was started: ended by the watchdog",
            slot.path,
            (time.perf_counter() - (self._t_play or time.perf_counter())),
        )
        slot.player.pause()
        self._finish(slot)

    def _on_error(self, slot: _Slot, error, text: str) -> None:
        slot.failed = text or str(error)
        _log.error("clip %s: %s", slot.path, slot.failed)
        if slot is self._active:
            self._watchdog.stop()
            self._active = None
            self.failed.emit(f"cannot play {slot.path}: {slot.failed}")

    def _on_frame(self, slot: _Slot, frame: QVideoFrame) -> None:
        if slot is self._warming:
            self._warm_frames += 1
            if self._warm_frames >= 3:
                self._end_warm_up()
            return
        if slot is not self._active or self._t_start is None or not frame.isValid():
            return
        self._has_video = True
        self.view.set_frame(frame.toImage(), int(frame.startTime()))

    def _on_painted(self, pts_us: int | None, t: float) -> None:
        if self._t_start is None or pts_us is None or pts_us < 0:
            return
        if self._first_paint is None:
            self._first_paint, self._first_pts_us = t, pts_us
        self._frame_origins.append(t - pts_us / 1e6)

    def _on_position(self, slot: _Slot, position_ms: int) -> None:
        if slot is self._active and self._t_start is not None and position_ms > 0:
            self._clock_origins.append(time.perf_counter() - position_ms / 1000.0)

    def _finish(self, slot: _Slot) -> None:
        self._watchdog.stop()
        t_end = time.perf_counter()
        t_play = self._t_play if self._t_play is not None else t_end
        load_wait = (self._t_start - t_play) * 1000.0 if self._t_start else 0.0
        clock0 = min(self._clock_origins) if self._clock_origins else None
        video0 = statistics.median(self._frame_origins) if self._frame_origins else None
        if self._first_paint is not None:
            onset = (self._first_paint - t_play) * 1000.0 - self._first_pts_us / 1e3
        elif clock0 is not None:
            onset = (clock0 - t_play) * 1000.0
        else:
            onset = None
        av = None if video0 is None or clock0 is None else (video0 - clock0) * 1000.0
        report = PlaybackReport(
            path=slot.path or "",
            onset_ms=onset,
            av_offset_ms=av,
            load_wait_ms=load_wait,
            n_frames=len(self._frame_origins),
            duration_ms=(t_end - t_play) * 1000.0,
            t_play_s=t_play,
            video_origin_s=video0,
        )
        self._active = None
        self._reset_measurement()
        self.finished.emit(report)
