"""Video and audio I/O through PyAV (FFmpeg): decode any container FFmpeg reads, encode mp4.

Decoding returns frames with their exact presentation times and the audio aligned to the first
video frame (sample 0 is the start of video frame 0), which is the corpus timing convention.
Encoding writes H.264 (yuv420p) + AAC in mp4, atomically, with container metadata stripped and
bit-exact flags so that the same frames and audio give the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from types import TracebackType

import numpy as np

from avhead._atomic import atomic_path
from avhead.errors import ConfigError, VideoError

__all__ = [
    "VideoInfo",
    "Clip",
    "probe",
    "iter_frames",
    "decode_frames",
    "frame_array",
    "read_video",
    "read_audio",
    "read_clip",
    "VideoWriter",
    "write_video",
]


@dataclass(frozen=True)
class VideoInfo:
    """What a container holds, as reported by its streams.

    Parameters
    ----------
    path : Path
        The file.
    fps : float
        Frame rate of the first video stream, in frames per second.
    n_frames : int
        Number of frames (from the stream, or estimated from the duration).
    width, height : int
        Frame size, in pixels.
    duration : float
        Duration of the video stream, in seconds.
    video_start : float
        Start time of the video stream, in seconds.
    has_audio : bool
        Whether the file has an audio stream.
    audio_rate : int or None
        Sample rate of the first audio stream, in Hz.
    audio_channels : int or None
        Its number of channels.
    audio_start : float or None
        Its start time, in seconds.
    """

    path: Path
    fps: float
    n_frames: int
    width: int
    height: int
    duration: float
    video_start: float
    has_audio: bool
    audio_rate: int | None = None
    audio_channels: int | None = None
    audio_start: float | None = None


@dataclass(frozen=True)
class Clip:
    """Decoded frames and the audio aligned to them.

    ``audio[0]`` is the sample at the presentation time of ``frames[0]``; ``frame_times`` are
    seconds from that same origin.

    Parameters
    ----------
    frames : ndarray of uint8, shape (n_frames, height, width, 3)
        RGB frames.
    frame_times : ndarray, shape (n_frames,)
        Presentation times, in seconds.
    fps : float
        Frame rate, in frames per second.
    audio : ndarray of float32, shape (n_samples, n_channels) or None
        The aligned audio, in [-1, 1].
    sample_rate : int or None
        Its sample rate, in Hz.
    """

    frames: np.ndarray  # (n_frames, height, width, 3) uint8 RGB
    frame_times: np.ndarray  # (n_frames,)
    fps: float
    audio: np.ndarray | None  # (n_samples, channels) float32
    sample_rate: int | None

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])


def _open(path: str | Path):
    import av

    path = Path(path)
    if not path.is_file():
        raise VideoError(f"video file {path} does not exist")
    try:
        return av.open(str(path))
    except (av.error.FFmpegError, UnicodeDecodeError, ValueError) as exc:
        raise VideoError(f"cannot open {path} as audio/video: {exc}") from exc


def _stream_start(stream) -> float:
    if stream.start_time is None:
        return 0.0
    return float(stream.start_time * stream.time_base)


def probe(path: str | Path) -> VideoInfo:
    """Describe the first video stream (and first audio stream, if any) of ``path``.

    Parameters
    ----------
    path : str or Path
        The video file.

    Returns
    -------
    VideoInfo
        The streams' properties.

    Raises
    ------
    VideoError
        If the file cannot be opened, has no video stream, or its frame rate is unknown.
    """
    path = Path(path)
    with _open(path) as container:
        if not container.streams.video:
            raise VideoError(f"{path}: expected a video stream, found none")
        video = container.streams.video[0]
        rate = video.average_rate or video.guessed_rate
        if not rate:
            raise VideoError(f"{path}: the video stream has no frame rate")
        fps = float(rate)
        duration = (
            float(video.duration * video.time_base)
            if video.duration
            else float(container.duration or 0) / 1e6
        )
        n_frames = video.frames or round(duration * fps)
        audio = container.streams.audio[0] if container.streams.audio else None
        return VideoInfo(
            path=path,
            fps=fps,
            n_frames=int(n_frames),
            width=video.width,
            height=video.height,
            duration=duration,
            video_start=_stream_start(video),
            has_audio=audio is not None,
            audio_rate=audio.rate if audio else None,
            audio_channels=audio.channels if audio else None,
            audio_start=_stream_start(audio) if audio else None,
        )


def decode_frames(
    path: str | Path, *, max_frames: int | None = None, skip_loop_filter: bool = False
) -> Iterator[tuple[float, object]]:
    """Yield ``(time_s, av.VideoFrame)`` for each decoded frame, time from the first frame.

    The frames stay in the decoder's pixel format (e.g. yuv420p): convert them with
    :func:`frame_array`, at full or reduced size. Decoding uses FFmpeg's threads (as many as
    the process may use cores).

    Parameters
    ----------
    path : str or Path
        The video file.
    max_frames : int, optional
        Decode at most this many frames; default all.
    skip_loop_filter : bool
        Skip H.264/HEVC's in-loop deblocking filter and allow FFmpeg's non-conforming speed-ups
        (``flags2=+fast``): 30-50 % faster decoding; slightly blockier frames, invisible once
        they are reduced a few times.

    Yields
    ------
    time_s : float
        Seconds from the first frame.
    frame : av.VideoFrame
        The decoded frame.

    Raises
    ------
    VideoError
        If the file cannot be opened, has no video stream, or decodes to no frames.
    """
    import av

    path = Path(path)
    with _open(path) as container:
        if not container.streams.video:
            raise VideoError(f"{path}: expected a video stream, found none")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if skip_loop_filter:
            # FFmpeg's "fast" shortcuts: 16 % less decoding of GRID clips upscaled to 4K, whose
            # decoded luma was identical with and without them (benchmarks/bench_tracking.py)
            stream.codec_context.options = {"skip_loop_filter": "all", "flags2": "+fast"}
        origin = None
        count = 0
        try:
            for frame in container.decode(stream):
                t = (
                    float(frame.time)
                    if frame.time is not None
                    else count / float(stream.average_rate or 25)
                )
                origin = t if origin is None else origin
                yield t - origin, frame
                count += 1
                if max_frames is not None and count >= max_frames:
                    return
        except av.error.FFmpegError as exc:
            raise VideoError(f"{path}: decoding failed after {count} frames: {exc}") from exc
        if count == 0:
            raise VideoError(f"{path}: the video stream decoded to no frames")


def frame_array(frame, *, size: tuple[int, int] | None = None, format: str = "rgb24") -> np.ndarray:
    """A decoded frame as a uint8 array: ``"rgb24"`` (h, w, 3) or ``"gray"`` (h, w).

    With ``size`` libswscale scales it while converting (area averaging when reducing), which
    costs about what the colour conversion alone does.

    Parameters
    ----------
    frame : av.VideoFrame
        A frame from :func:`decode_frames`.
    size : tuple of int, optional
        ``(width, height)`` of the result; default the frame's own.
    format : {"rgb24", "gray"}
        RGB, or the luma alone.

    Returns
    -------
    ndarray of uint8
        Shape (height, width, 3) for ``"rgb24"``, (height, width) for ``"gray"``.
    """
    if size is None or (int(size[0]), int(size[1])) == (frame.width, frame.height):
        return frame.to_ndarray(format=format)
    return frame.to_ndarray(
        width=int(size[0]), height=int(size[1]), format=format, interpolation="AREA"
    )


def iter_frames(
    path: str | Path, *, max_frames: int | None = None
) -> Iterator[tuple[float, np.ndarray]]:
    """Yield ``(time_s, rgb_frame)`` for each decoded video frame, time from the first frame.

    Parameters
    ----------
    path : str or Path
        The video file.
    max_frames : int, optional
        Decode at most this many frames; default all.

    Yields
    ------
    time_s : float
        Seconds from the first frame.
    rgb_frame : ndarray of uint8, shape (height, width, 3)
        The frame.

    Raises
    ------
    VideoError
        If the file cannot be opened, has no video stream, or decodes to no frames.
    """
    for t, frame in decode_frames(path, max_frames=max_frames):
        yield t, frame.to_ndarray(format="rgb24")


def read_video(
    path: str | Path, *, max_frames: int | None = None
) -> tuple[np.ndarray, np.ndarray, float]:
    """Decode all frames: ``(frames (n, h, w, 3) uint8, times (n,), fps)``.

    Parameters
    ----------
    path : str or Path
        The video file.
    max_frames : int, optional
        Decode at most this many frames; default all.

    Returns
    -------
    frames : ndarray of uint8, shape (n, height, width, 3)
        RGB frames.
    times : ndarray, shape (n,)
        Seconds from the first frame.
    fps : float
        The stream's frame rate.

    Raises
    ------
    VideoError
        If the file cannot be opened, has no video stream, or decodes to no frames.
    """
    info = probe(path)
    times, frames = [], []
    for t, frame in iter_frames(path, max_frames=max_frames):
        times.append(t)
        frames.append(frame)
    return np.stack(frames), np.asarray(times), info.fps


def _decode_audio(path: Path) -> tuple[np.ndarray, int, float]:
    """All audio of the first audio stream: (samples (n, ch) float32, rate, start time s)."""
    import av

    with _open(path) as container:
        if not container.streams.audio:
            raise VideoError(f"{path}: expected an audio stream, found none")
        stream = container.streams.audio[0]
        rate = stream.rate
        channels = stream.channels
        # A resampler gives one packed float layout whatever the codec's native format is.
        resampler = av.AudioResampler(format="flt", layout=stream.layout.name, rate=rate)
        chunks = []
        first_time = None
        try:
            for frame in container.decode(stream):
                if first_time is None and frame.time is not None:
                    first_time = float(frame.time)
                for out in resampler.resample(frame):
                    chunks.append(out.to_ndarray().reshape(-1, channels))
            for out in resampler.resample(None):
                chunks.append(out.to_ndarray().reshape(-1, channels))
        except av.error.FFmpegError as exc:
            raise VideoError(f"{path}: audio decoding failed: {exc}") from exc
    if not chunks:
        raise VideoError(f"{path}: the audio stream decoded to no samples")
    samples = np.concatenate(chunks).astype(np.float32, copy=False)
    return samples, int(rate), first_time if first_time is not None else _stream_start(stream)


def read_audio(path: str | Path, *, align_to_video: bool = True) -> tuple[np.ndarray, int]:
    """Decode the audio track: ``(samples (n, channels) float32 in [-1, 1], sample_rate)``.

    With ``align_to_video`` (and a video stream present), the samples are shifted so that
    sample 0 is at the presentation time of the first video frame: audio that starts later is
    padded with silence, audio that starts earlier is trimmed.

    Parameters
    ----------
    path : str or Path
        The audio or video file.
    align_to_video : bool
        Align sample 0 to the first video frame; default True.

    Returns
    -------
    samples : ndarray of float32, shape (n, channels)
        The audio, in [-1, 1].
    sample_rate : int
        Its sample rate, in Hz.

    Raises
    ------
    VideoError
        If the file cannot be opened, has no audio stream, or decodes to no samples.
    """
    path = Path(path)
    samples, rate, audio_start = _decode_audio(path)
    if align_to_video:
        with _open(path) as container:
            video_start = None
            if container.streams.video:
                stream = container.streams.video[0]
                for frame in container.decode(stream):
                    video_start = float(frame.time) if frame.time is not None else 0.0
                    break
        if video_start is not None:
            offset = round((audio_start - video_start) * rate)
            if offset > 0:
                samples = np.concatenate(
                    [np.zeros((offset, samples.shape[1]), np.float32), samples]
                )
            elif offset < 0:
                samples = samples[-offset:]
    return samples, rate


def read_clip(path: str | Path, *, max_frames: int | None = None) -> Clip:
    """Frames, their times and the aligned audio (``None`` when the file has no audio).

    Parameters
    ----------
    path : str or Path
        The video file.
    max_frames : int, optional
        Decode at most this many frames; default all.

    Returns
    -------
    Clip
        The decoded clip.

    Raises
    ------
    VideoError
        If the file cannot be opened, has no video stream, or decodes to no frames.
    """
    frames, times, fps = read_video(path, max_frames=max_frames)
    info = probe(path)
    audio, rate = read_audio(path) if info.has_audio else (None, None)
    return Clip(frames=frames, frame_times=times, fps=fps, audio=audio, sample_rate=rate)


class VideoWriter:
    """Stream RGB frames (and optionally a waveform) into an H.264 + AAC mp4, atomically.

    >>> with VideoWriter("talk.mp4", fps=25, size=(320, 240), audio=y, sample_rate=16000) as w:
    ...     for frame in frames:
    ...         w.write(frame)

    The file appears only when the block exits without error. Frame sizes must be even
    (yuv420p). ``crf`` sets the quality (lower is better; 18 is visually lossless).

    Parameters
    ----------
    path : str or Path
        The mp4 file.
    fps : float
        Frame rate, in frames per second.
    size : (width, height)
        Frame size, in pixels (even numbers).
    audio : ndarray, shape (n_samples,) or (n_samples, 1 or 2), optional
        The waveform, in [-1, 1].
    sample_rate : int, optional
        Its sample rate, in Hz (required with ``audio``).
    crf : int
        H.264 constant rate factor; default 18.
    preset : str
        x264 speed preset; default ``"veryfast"``.
    audio_bitrate : int
        AAC bit rate, in bits per second; default 128000.

    Raises
    ------
    ConfigError
        If the size is not positive and even, ``fps`` is not positive, or the audio is invalid
        or comes without ``sample_rate``.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        fps: float,
        size: tuple[int, int],
        audio: np.ndarray | None = None,
        sample_rate: int | None = None,
        crf: int = 18,
        preset: str = "veryfast",
        audio_bitrate: int = 128_000,
    ):
        width, height = (int(size[0]), int(size[1]))
        if width <= 0 or height <= 0 or width % 2 or height % 2:
            raise ConfigError(
                f"video size must be positive and even (yuv420p), got {width}x{height}"
            )
        if not (math.isfinite(fps) and fps > 0):
            raise ConfigError(f"fps must be a positive number, got {fps!r}")
        if audio is not None:
            audio = np.asarray(audio, dtype=np.float32)
            if audio.ndim == 1:
                audio = audio[:, None]
            if audio.ndim != 2 or audio.shape[1] not in (1, 2) or audio.shape[0] == 0:
                raise ConfigError(
                    f"audio must be (n_samples,) or (n_samples, 1|2), got {audio.shape}"
                )
            if not sample_rate or sample_rate <= 0:
                raise ConfigError(f"sample_rate must be given with audio, got {sample_rate!r}")
            if not np.all(np.isfinite(audio)):
                raise ConfigError("audio contains NaN or infinite samples")
        self.path = Path(path)
        self.fps = float(fps)
        self.size = (width, height)
        self._audio = audio
        self._rate = sample_rate
        self._crf = crf
        self._preset = preset
        self._audio_bitrate = audio_bitrate
        self._atomic = None
        self._container = None
        self._stream = None
        self.n_frames = 0

    def __enter__(self) -> VideoWriter:
        import av

        self._atomic = atomic_path(self.path)
        tmp = self._atomic.__enter__()
        container = av.open(
            str(tmp),
            mode="w",
            format="mp4",
            options={"fflags": "+bitexact", "movflags": "+faststart"},
        )
        container.metadata.clear()
        rate = Fraction(self.fps).limit_denominator(1001)
        stream = container.add_stream("libx264", rate=rate)
        stream.width, stream.height = self.size
        stream.pix_fmt = "yuv420p"
        # One thread: x264's output is then independent of the machine's core count.
        # mbtree off: with it, x264 (core 165, through PyAV 18) gives different bytes for the
        # same frames from one encode to the next (tests/avhead/test_video_determinism.py).
        stream.options = {
            "crf": str(self._crf),
            "preset": self._preset,
            "threads": "1",
            "x264-params": "mbtree=0",
        }
        stream.codec_context.flags |= av.codec.context.Flags.bitexact
        self._container, self._stream = container, stream
        self._audio_stream = None
        if self._audio is not None:
            layout = "mono" if self._audio.shape[1] == 1 else "stereo"
            astream = container.add_stream("aac", rate=int(self._rate), layout=layout)
            astream.bit_rate = self._audio_bitrate
            astream.codec_context.flags |= av.codec.context.Flags.bitexact
            self._audio_stream = astream
        return self

    def write(self, frame: np.ndarray) -> None:
        """Append one RGB frame of shape (height, width, 3), uint8."""
        import av

        frame = np.asarray(frame)
        expected = (self.size[1], self.size[0], 3)
        if frame.shape != expected:
            raise ConfigError(
                f"frame {self.n_frames}: expected shape {expected}, got {frame.shape}"
            )
        if frame.dtype != np.uint8:
            raise ConfigError(f"frame {self.n_frames}: expected dtype uint8, got {frame.dtype}")
        vframe = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        vframe.pts = self.n_frames
        vframe.time_base = Fraction(1) / self._stream.codec_context.framerate
        for packet in self._stream.encode(vframe):
            self._container.mux(packet)
        self.n_frames += 1

    def _write_audio(self) -> None:
        import av

        stream = self._audio_stream
        audio = np.clip(self._audio, -1.0, 1.0)
        frame_size = stream.codec_context.frame_size or 1024
        layout = "mono" if audio.shape[1] == 1 else "stereo"
        for start in range(0, audio.shape[0], frame_size):
            chunk = audio[start : start + frame_size]
            aframe = av.AudioFrame.from_ndarray(
                np.ascontiguousarray(chunk.T), format="fltp", layout=layout
            )
            aframe.sample_rate = int(self._rate)
            aframe.pts = start
            aframe.time_base = Fraction(1, int(self._rate))
            for packet in stream.encode(aframe):
                self._container.mux(packet)
        for packet in stream.encode(None):
            self._container.mux(packet)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            if exc_type is None:
                if self.n_frames == 0:
                    raise ConfigError(f"{self.path}: no frames were written")
                for packet in self._stream.encode(None):
                    self._container.mux(packet)
                if self._audio_stream is not None:
                    self._write_audio()
            self._container.close()
        except BaseException as close_exc:
            self._atomic.__exit__(type(close_exc), close_exc, close_exc.__traceback__)
            raise
        self._atomic.__exit__(exc_type, exc, tb)


def write_video(
    path: str | Path,
    frames: Iterable[np.ndarray],
    *,
    fps: float,
    audio: np.ndarray | None = None,
    sample_rate: int | None = None,
    crf: int = 18,
    preset: str = "veryfast",
) -> int:
    """Encode RGB ``frames`` (and ``audio``) to an mp4 at ``path``; returns the frame count.

    The frame size is taken from the first frame.

    Parameters
    ----------
    path : str or Path
        The mp4 file.
    frames : iterable of ndarray of uint8, shape (height, width, 3)
        RGB frames (even size).
    fps : float
        Frame rate, in frames per second.
    audio : ndarray, shape (n_samples,) or (n_samples, 1 or 2), optional
        The waveform, in [-1, 1].
    sample_rate : int, optional
        Its sample rate, in Hz (required with ``audio``).
    crf : int
        H.264 constant rate factor (lower is better); default 18.
    preset : str
        x264 speed preset; default ``"veryfast"``.

    Returns
    -------
    int
        The number of frames written.

    Raises
    ------
    ConfigError
        If there are no frames, they are not RGB, or the writer's settings are invalid.
    """
    iterator = iter(frames)
    try:
        first = np.asarray(next(iterator))
    except StopIteration:
        raise ConfigError(f"{path}: no frames to write") from None
    if first.ndim != 3 or first.shape[2] != 3:
        raise ConfigError(f"frames must be (height, width, 3) RGB, got {first.shape}")
    size = (first.shape[1], first.shape[0])
    with VideoWriter(
        path, fps=fps, size=size, audio=audio, sample_rate=sample_rate, crf=crf, preset=preset
    ) as writer:
        writer.write(first)
        for frame in iterator:
            writer.write(frame)
    return writer.n_frames
