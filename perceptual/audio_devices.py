"""Audio output devices as Qt sees them: list, choose, describe (``avhead experiment devices``).

The experiment plays every clip through QtMultimedia. With no output device Qt plays the video
silently and says so only on the terminal, so :func:`choose_output` refuses to go on unless the
session is explicitly allowed to be silent. :class:`AudioDevice` is what the session record
stores: the device's name and id, its preferred sample rate and channels, the latency Qt
reports for it (the buffer of a :class:`QAudioSink` opened on it, in ms) and the audio backend
(Qt's version and media backend, and the sound server when one answers).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import asdict, dataclass

from avhead.errors import ConfigError

__all__ = ["AudioDevice", "list_outputs", "choose_output", "audio_backend", "format_devices"]


@dataclass(frozen=True)
class AudioDevice:
    """One audio output (``QAudioDevice``) and what Qt reports about it.

    Parameters
    ----------
    name : str
        The device's description (what Qt and the sound server call it).
    id : str
        Qt's device id.
    sample_rate : int
        Its preferred sample rate, Hz.
    channels : int
        Its preferred number of channels.
    is_default : bool
        Whether it is the system's default output.
    latency_ms : float or None, optional
        The buffer of a ``QAudioSink`` opened on it, ms (None: not measured).
    backend : str, optional
        Qt's version and media backend, and the sound server.
    """

    name: str
    id: str
    sample_rate: int
    channels: int
    is_default: bool
    latency_ms: float | None = None
    backend: str = ""

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        latency = f", latency {self.latency_ms:.0f} ms" if self.latency_ms is not None else ""
        return f"{self.name} ({self.sample_rate} Hz, {self.channels} ch{latency})"


def _core_application():
    from PySide6.QtCore import QCoreApplication

    if QCoreApplication.instance() is None:
        from perceptual.qt_messages import route_qt_messages

        route_qt_messages()
        app = QCoreApplication(["avhead"])
        _KEEP.append(app)
    return QCoreApplication.instance()


_KEEP: list = []


def audio_backend() -> str:
    """Qt's version and media backend, and the sound server's name and version if it answers.

    Returns
    -------
    str
        E.g. ``"Qt 6.12.1 multimedia (ffmpeg), sound server pulseaudio 16.1"``.
    """
    from PySide6.QtCore import qVersion

    media = os.environ.get("QT_MEDIA_BACKEND", "ffmpeg")
    text = f"Qt {qVersion()} multimedia ({media})"
    pactl = shutil.which("pactl")
    if pactl:
        try:
            out = subprocess.run(
                [pactl, "info"], capture_output=True, text=True, timeout=3, check=False
            ).stdout
        except (OSError, subprocess.SubprocessError):
            out = ""
        info = dict(
            line.split(":", 1) for line in out.splitlines() if ":" in line and line[0] != " "
        )
        name = info.get("Server Name", "").strip()
        if name:
            text += f", sound server {name} {info.get('Server Version', '').strip()}".rstrip()
    return text


def _latency_ms(device) -> float | None:
    """The buffer Qt gives a ``QAudioSink`` on ``device`` (its output latency), in ms."""
    import time

    from PySide6.QtCore import QBuffer, QByteArray, QCoreApplication, QIODevice
    from PySide6.QtMultimedia import QAudioSink

    fmt = device.preferredFormat()
    sink = QAudioSink(device, fmt)
    buffer = QBuffer()
    buffer.setData(QByteArray(bytes(fmt.bytesForDuration(100_000))))  # 100 ms of silence
    buffer.open(QIODevice.OpenModeFlag.ReadOnly)
    sink.start(buffer)
    deadline = time.monotonic() + 0.5
    while sink.bufferSize() <= 0 and time.monotonic() < deadline:
        QCoreApplication.processEvents()
        time.sleep(0.005)
    size = sink.bufferSize()
    sink.stop()
    if size <= 0:
        return None
    return fmt.durationForBytes(size) / 1000.0


def list_outputs(*, measure_latency: bool = False) -> list[AudioDevice]:
    """Every audio output Qt finds (the default first).

    Parameters
    ----------
    measure_latency : bool, optional
        Also open a ``QAudioSink`` on each to read its latency (slower).

    Returns
    -------
    list of AudioDevice
        Empty when there is no output device.
    """
    _core_application()
    from PySide6.QtMultimedia import QMediaDevices

    backend = audio_backend()
    out = []
    for device in QMediaDevices.audioOutputs():
        fmt = device.preferredFormat()
        out.append(
            AudioDevice(
                name=device.description(),
                id=bytes(device.id().data()).decode("utf-8", "replace"),
                sample_rate=int(fmt.sampleRate()),
                channels=int(fmt.channelCount()),
                is_default=bool(device.isDefault()),
                latency_ms=_latency_ms(device) if measure_latency else None,
                backend=backend,
            )
        )
    out.sort(key=lambda d: not d.is_default)
    return out


def qt_device(device: AudioDevice):
    """The ``QAudioDevice`` of ``device`` (by id), for a ``QAudioOutput``."""
    from PySide6.QtMultimedia import QMediaDevices

    for candidate in QMediaDevices.audioOutputs():
        if bytes(candidate.id().data()).decode("utf-8", "replace") == device.id:
            return candidate
    raise ConfigError(f"audio output {device.name!r} (id {device.id}) is no longer available")


def choose_output(name: str | None = None, *, allow_silent: bool = False) -> AudioDevice | None:
    """The output to play through: ``name`` (a device's name or id, or a unique part of its
    name, case-insensitive), else the default one, with its latency measured.

    Parameters
    ----------
    name : str, optional
        Device name, id or a unique part of its name; default: the default output.
    allow_silent : bool, optional
        Return ``None`` instead of raising when there is no output device.

    Returns
    -------
    AudioDevice or None
        The device with its latency, or ``None`` (no device, ``allow_silent``).

    Raises
    ------
    ConfigError
        When there is no device (and not ``allow_silent``), or ``name`` matches none or several.
    """
    devices = list_outputs()
    if not devices:
        if allow_silent:
            return None
        raise ConfigError(
            "no audio output device: the session would run silently. Connect or enable a sound "
            "card (avhead experiment devices lists what Qt finds), or pass --allow-silent to run "
            "without sound on purpose"
        )
    if name:
        wanted = name.casefold()
        exact = [d for d in devices if wanted in (d.name.casefold(), d.id.casefold())]
        matches = exact or [d for d in devices if wanted in d.name.casefold()]
        if len(matches) != 1:
            names = ", ".join(repr(d.name) for d in devices)
            found = "no device" if not matches else f"{len(matches)} devices"
            raise ConfigError(f"--audio-device {name!r} matches {found}; the outputs are: {names}")
        device = matches[0]
    else:
        device = devices[0]
    return AudioDevice(**{**device.to_dict(), "latency_ms": _latency_of(device)})


def _latency_of(device: AudioDevice) -> float | None:
    return _latency_ms(qt_device(device))


def format_devices(devices: list[AudioDevice]) -> str:
    """The table ``avhead experiment devices`` prints.

    Parameters
    ----------
    devices : list of AudioDevice
        What :func:`list_outputs` found.

    Returns
    -------
    str
        One line per device (the default marked), or a line saying there is none.
    """
    if not devices:
        return (
            "no audio output device found (Qt QMediaDevices.audioOutputs() is empty): a session "
            "would be silent"
        )
    lines = [f"{'':2}{'name':32} {'rate':>6} {'ch':>3} {'latency':>8}  id"]
    for d in devices:
        latency = f"{d.latency_ms:.0f} ms" if d.latency_ms is not None else "-"
        mark = "* " if d.is_default else "  "
        lines.append(
            f"{mark}{d.name[:32]:32} {d.sample_rate:>6} {d.channels:>3} {latency:>8}  {d.id}"
        )
    lines.append(f"(* default; backend: {devices[0].backend})")
    return "\n".join(lines)
