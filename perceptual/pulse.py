"""A private PulseAudio server with a null sink, and a recorder of a sink's monitor.

Used by the test suite and ``benchmarks/experiment_sync.py`` to measure what the experiment
really sent to an audio device, and by ``avhead experiment run --record-monitor`` on a lab
computer whose sound server is PulseAudio (or PipeWire's pulse layer):

- :class:`PrivatePulse` starts ``pulseaudio`` with its own runtime and state folder, a null
  sink (``module-null-sink``) as the default sink and a native-protocol socket, and stops it
  by its PID. :attr:`PrivatePulse.env` is what a client (Qt, ``parec``) needs to use it.
- :class:`MonitorRecorder` runs ``parec`` on a source (``avnull.monitor``) in raw mode and reads
  its output in a thread, time-stamping every chunk with :func:`time.perf_counter`. The sample
  clock is mapped to ``perf_counter`` by the lower envelope of (arrival time − samples so far
  / rate) over nearby chunks: a chunk can arrive late, never early. :meth:`~MonitorRecorder.time_of`
  gives the wall time at which a sample was played into the sink.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from avhead.errors import ConfigError

__all__ = ["PrivatePulse", "MonitorRecorder", "pulse_available"]

_CONFIG = """\
load-module module-null-sink sink_name={sink} rate={rate} channels={channels}
load-module module-native-protocol-unix auth-anonymous=1
set-default-sink {sink}
"""


def pulse_available() -> str | None:
    """Whether ``pulseaudio`` and ``parec`` are installed.

    Returns
    -------
    str or None
        ``None`` when both are, else what is missing and how to install it.
    """
    missing = [b for b in ("pulseaudio", "parec") if shutil.which(b) is None]
    if missing:
        return (
            f"{' and '.join(missing)} not installed (Debian: apt-get install pulseaudio "
            "pulseaudio-utils)"
        )
    return None


class PrivatePulse:
    """``pulseaudio`` with a null sink, in its own temporary folder (a context manager).

    Parameters
    ----------
    sink : str, optional
        The null sink's name (its monitor is ``<sink>.monitor``).
    rate : int, optional
        The sink's sample rate, Hz.
    channels : int, optional
        The sink's number of channels.
    """

    def __init__(self, *, sink: str = "avnull", rate: int = 48000, channels: int = 2) -> None:
        self.sink, self.rate, self.channels = sink, int(rate), int(channels)
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._proc: subprocess.Popen | None = None
        self.folder: Path | None = None

    @property
    def monitor(self) -> str:
        return f"{self.sink}.monitor"

    @property
    def env(self) -> dict[str, str]:
        """Environment variables that point a PulseAudio client at this server."""
        assert self.folder is not None, "server not started"
        return {
            "PULSE_RUNTIME_PATH": str(self.folder),
            "PULSE_STATE_PATH": str(self.folder),
            "PULSE_SERVER": f"unix:{self.folder / 'native'}",
            "PULSE_COOKIE": str(self.folder / "cookie"),
        }

    def start(self, timeout_s: float = 10.0) -> PrivatePulse:
        problem = pulse_available()
        if problem:
            raise ConfigError(f"cannot start a private PulseAudio server: {problem}")
        self._tmp = tempfile.TemporaryDirectory(prefix="avhead-pulse-")
        self.folder = Path(self._tmp.name)
        config = self.folder / "default.pa"
        config.write_text(
            _CONFIG.format(sink=self.sink, rate=self.rate, channels=self.channels),
            encoding="utf-8",
        )
        env = {**os.environ, **self.env, "HOME": str(self.folder)}
        env.pop("DISPLAY", None)  # no X11 bell / session modules
        self._log = open(self.folder / "pulseaudio.log", "wb")  # noqa: SIM115
        self._proc = subprocess.Popen(
            ["pulseaudio", "-n", "-F", str(config), "--daemonize=no", "--exit-idle-time=-1",
             "--log-target=stderr"],
            env=env, stdout=self._log, stderr=subprocess.STDOUT,
        )  # fmt: skip
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                break
            ok = subprocess.run(
                ["pactl", "list", "short", "sinks"], env=env, capture_output=True, text=True
            )
            if ok.returncode == 0 and self.sink in ok.stdout:
                return self
            time.sleep(0.1)
        log = (self.folder / "pulseaudio.log").read_text(errors="replace")[-500:]
        self.stop()
        raise ConfigError(f"the private PulseAudio server did not start: {log.strip()}")

    def stop(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.send_signal(signal.SIGTERM)
            try:
                self._proc.wait(5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(5)
        self._proc = None
        if getattr(self, "_log", None) is not None:
            self._log.close()
            self._log = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        self.folder = None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def __enter__(self) -> PrivatePulse:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class MonitorRecorder:
    """Record a PulseAudio source with ``parec`` and map its samples to ``perf_counter``.

    Parameters
    ----------
    source : str, optional
        The source to record (a sink's monitor; default the default sink's).
    rate : int, optional
        Sample rate of the recording, Hz.
    channels : int, optional
        Channels of the recording.
    env : dict, optional
        Extra environment for ``parec`` (e.g. :attr:`PrivatePulse.env`).
    latency_ms : int, optional
        The latency ``parec`` asks the server for (small: chunks arrive often).
    """

    def __init__(
        self,
        source: str = "@DEFAULT_MONITOR@",
        *,
        rate: int = 48000,
        channels: int = 2,
        env: dict[str, str] | None = None,
        latency_ms: int = 5,
    ) -> None:
        self.source, self.rate, self.channels = source, int(rate), int(channels)
        self._env = {**os.environ, **(env or {})}
        self.latency_ms = int(latency_ms)
        self._proc: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._chunks: list[np.ndarray] = []
        self._arrivals: list[tuple[float, int]] = []  # (perf_counter, samples so far)
        self._n = 0
        self._pending = b""

    def start(self, timeout_s: float = 5.0) -> MonitorRecorder:
        if shutil.which("parec") is None:
            raise ConfigError("parec not installed (Debian: apt-get install pulseaudio-utils)")
        self._proc = subprocess.Popen(
            ["parec", f"--device={self.source}", "--raw", "--format=s16le",
             f"--rate={self.rate}", f"--channels={self.channels}",
             f"--latency-msec={self.latency_ms}"],
            env=self._env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0,
        )  # fmt: skip
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while self.n_samples < self.rate // 10:  # 100 ms recorded: the stream runs
            if self._proc.poll() is not None or time.monotonic() > deadline:
                err = self._proc.stderr.read().decode(errors="replace") if self._proc.stderr else ""
                self.stop()
                raise ConfigError(f"cannot record {self.source} with parec: {err.strip()}")
            time.sleep(0.01)
        return self

    def _read(self) -> None:
        frame = 2 * self.channels
        stream = self._proc.stdout
        while True:
            data = stream.read(4096)
            t = time.perf_counter()
            if not data:
                return
            data = self._pending + data
            usable = len(data) - len(data) % frame
            self._pending = data[usable:]
            if not usable:
                continue
            samples = np.frombuffer(data[:usable], dtype="<i2").reshape(-1, self.channels)
            with self._lock:
                self._chunks.append(samples)
                self._n += len(samples)
                self._arrivals.append((t, self._n))

    @property
    def n_samples(self) -> int:
        with self._lock:
            return self._n

    def time_of(self, sample: float, *, window_s: float = 10.0) -> float:
        """``perf_counter`` time at which ``sample`` (index from the start) reached the source."""
        with self._lock:
            arr = np.asarray(self._arrivals, dtype=np.float64)
        if arr.size == 0:
            raise ConfigError(f"nothing recorded from {self.source} yet")
        near = np.abs(arr[:, 1] - sample) <= window_s * self.rate
        if not near.any():
            near[:] = True
        origin = np.min(arr[near, 0] - arr[near, 1] / self.rate)
        return float(origin + sample / self.rate)

    def sample_at(self, t: float) -> float:
        """The (fractional) sample index played at ``perf_counter`` time ``t``."""
        guess = (t - self.time_of(0)) * self.rate
        return float(guess - (self.time_of(guess) - t) * self.rate)

    def wait_for(self, sample: float, timeout_s: float = 2.0) -> bool:
        """Wait until ``sample`` has been recorded; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while self.n_samples <= sample:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def samples(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Recorded samples ``[start, stop)`` as float32 in [-1, 1], shape (n, channels)."""
        with self._lock:
            data = np.concatenate(self._chunks) if self._chunks else np.zeros((0, self.channels))
            self._chunks = [data] if len(data) else []
        stop = len(data) if stop is None else min(int(stop), len(data))
        start = max(0, int(start))
        return data[start:stop].astype(np.float32) / 32768.0

    def save(self, path: str | Path) -> Path:
        """Write everything recorded so far to a WAV file (atomically)."""
        import soundfile as sf

        from avhead._atomic import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            sf.write(str(tmp), self.samples(), self.rate, format="WAV", subtype="PCM_16")
        return path

    def stop(self) -> None:
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.terminate()
                try:
                    self._proc.wait(5)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait(5)
            self._proc = None
        if self._thread is not None:
            self._thread.join(5)
            self._thread = None

    def __enter__(self) -> MonitorRecorder:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
