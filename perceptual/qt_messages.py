"""Qt's own messages (warnings such as "No audio device detected") routed to :mod:`logging`."""

from __future__ import annotations

import logging

__all__ = ["route_qt_messages"]


def route_qt_messages() -> None:
    """Send Qt's own messages to :mod:`logging` (logger ``qt``) instead of the terminal, so that
    a refusal stays one ``avhead: error:`` line; warnings stay visible with ``-v``."""
    from PySide6.QtCore import QtMsgType, qInstallMessageHandler

    levels = {
        QtMsgType.QtDebugMsg: logging.DEBUG,
        QtMsgType.QtInfoMsg: logging.DEBUG,
        QtMsgType.QtWarningMsg: logging.INFO,
        QtMsgType.QtCriticalMsg: logging.WARNING,
        QtMsgType.QtFatalMsg: logging.ERROR,
    }
    qt_log = logging.getLogger("qt")

    def handler(kind, context, message):
        qt_log.log(levels.get(kind, logging.INFO), "%s", message)

    _HANDLER[:] = [handler]
    qInstallMessageHandler(handler)


_HANDLER: list = []
