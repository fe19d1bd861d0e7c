"""Talking heads: Candide-3 unit values -> retargeted head -> rendered frames -> mp4 with speech.

The functions the rest of avhead (and the stimulus generator) call:

* :func:`animate_params` - an iterator of RGB frames for a parameter sequence;
* :func:`write_talking_head` - the same frames, with the speech, into an mp4;
* :func:`render_still` - one neutral frame (audio-only stimuli show it, or nothing);
* :func:`get_rig` - a rig for a head name or file, a calibration or rig file, or nothing (an
  automatic calibration), cached on disk so that the next call is fast.

``params`` is an array ``(n_frames, len(names))`` of Candide-3 animation-unit values, by default
the paper's four mouth units :data:`avhead.candide.MOUTH_UNITS` (AUV0 upper lip raiser, AUV11 jaw
drop, AUV2 lip stretcher, AUV14 lip corner depressor). Frame ``k`` shows time ``k / fps``.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from avhead.candide import MOUTH_UNITS
from avhead.errors import CalibrationError, ConfigError
from avhead.face.head_cache import CACHE_ENV, cache_dir  # noqa: F401 (re-exported)
from avhead.validation import check_int, check_number

__all__ = [
    "DEFAULT_SIZE",
    "SKIN_TONE",
    "get_rig",
    "TalkingHead",
    "animate_params",
    "write_talking_head",
    "render_still",
    "check_params",
    "read_params_csv",
]

#: Column names accepted for the time (seconds) of each row of a parameter CSV.
TIME_COLUMNS = ("time", "time_s", "t", "seconds")

_log = logging.getLogger(__name__)

DEFAULT_SIZE = (640, 480)
#: Base colour of untextured skin in rendered talking heads (RGB 0-1).
SKIN_TONE = (0.86, 0.70, 0.60)

_MEMORY: dict[tuple, object] = {}


def cached_mouth_shading(rig) -> np.ndarray:
    """:func:`avhead.face.shading.mouth_shading` of ``rig``, cached in memory and under
    :func:`cache_dir` (``shading/``): it renders the head's depth once, in a second OpenGL
    context, and imports matplotlib, which a fresh ``avhead animate`` would otherwise pay every
    time. The key hashes everything it reads (head, calibration, Candide-3's placement, the
    rig's regions and the shading code itself)."""
    from avhead import __version__
    from avhead._atomic import atomic_open
    from avhead.face import shading

    digest = hashlib.sha256()
    for part in (
        rig.head.source,
        rig.head.sha256,
        rig.calibration.to_json(),
        __version__,
        Path(shading.__file__).read_bytes(),
        np.ascontiguousarray(rig.candide_rest).tobytes(),
        np.ascontiguousarray(rig.region).tobytes(),
    ):
        digest.update(part if isinstance(part, bytes) else str(part).encode())
    key = ("shading", digest.hexdigest())
    if key in _MEMORY:
        return _MEMORY[key]
    cached = cache_dir() / "shading" / f"{digest.hexdigest()[:24]}.npy"
    colors = None
    if cached.is_file():
        try:
            colors = np.load(cached, allow_pickle=False)
        except (OSError, ValueError) as exc:
            _log.info("ignoring unreadable cached shading %s: %s", cached, exc)
        if colors is not None and colors.shape != (rig.head.n_vertices, 4):
            colors = None
    if colors is None:
        colors = shading.mouth_shading(rig)
        try:
            with atomic_open(cached, "wb") as fh:
                np.save(fh, colors, allow_pickle=False)
        except OSError as exc:
            _log.info("cannot cache the mouth shading in %s: %s", cached, exc)
    _MEMORY[key] = colors
    return colors


def check_params(params, names: Sequence[str], candide=None) -> np.ndarray:
    """``params`` as a finite float array ``(n_frames, len(names))``; errors name the problem.

    Parameters
    ----------
    params : array_like, shape (n_frames, len(names))
        Unit values (1-D when there is one name).
    names : sequence of str
        The Candide-3 units of the columns.
    candide : Candide, optional
        When given, the names are checked against its animation units.

    Returns
    -------
    ndarray, shape (n_frames, len(names))
        The values as floats.

    Raises
    ------
    ConfigError
        If ``names`` is empty, the shape is wrong, there are no frames, a value is not
        finite, or a name is not a unit of ``candide``.
    """
    names = list(names)
    if not names:
        raise ConfigError("names must list at least one Candide-3 animation unit")
    arr = np.asarray(params, dtype=float)
    if arr.ndim == 1 and len(names) == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] != len(names):
        raise ConfigError(
            f"expected parameters of shape (n_frames, {len(names)}) for units "
            f"{', '.join(names)}, got shape {arr.shape}"
        )
    if arr.shape[0] == 0:
        raise ConfigError("the parameter sequence has no frames")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise ConfigError(f"parameters must be finite; frame {bad} holds NaN or infinity")
    if candide is not None:
        for n in names:
            candide.unit_index(n)
    return arr


def read_params_csv(path, *, candide=None) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Read a parameter table of times and Candide-3 unit values.

    The CSV has a header; one column is the time in seconds (``time`` as ``avhead track``
    writes, or ``time_s`` as ``avhead invert`` writes), the columns named after Candide-3
    animation units (``AUV0``, ``AUV11``...) are the values, other columns (pose, residual,
    lost) are ignored. Times must increase.

    Parameters
    ----------
    path : str or Path
        The CSV file (UTF-8).
    candide : Candide, optional
        The face model whose unit names are recognised; default Candide-3.

    Returns
    -------
    times : ndarray, shape (n,)
        The times, in seconds.
    values : ndarray, shape (n, k)
        The unit values.
    names : tuple of str
        The k unit names.

    Raises
    ------
    ConfigError
        If the file cannot be read, lacks a time or unit column, holds a malformed or
        non-finite value, or its times do not increase.
    """
    import csv
    from pathlib import Path

    from avhead.candide import load_candide

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read parameter file {path}: {exc}") from exc
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if len(rows) < 2:
        raise ConfigError(f"{path}: expected a header row and at least one row of values")
    header = [h.strip() for h in rows[0]]
    time_cols = [i for i, h in enumerate(header) if h.lower() in TIME_COLUMNS]
    if not time_cols:
        raise ConfigError(
            f"{path}: no time column (expected one of {', '.join(TIME_COLUMNS)}; "
            f"header is {', '.join(header)})"
        )
    candide = candide or load_candide()
    unit_cols = [i for i, h in enumerate(header) if h in candide.animation_names]
    if not unit_cols:
        raise ConfigError(
            f"{path}: no column is a Candide-3 animation unit (expected e.g. "
            f"{', '.join(MOUTH_UNITS)}; header is {', '.join(header)})"
        )
    values = []
    for line, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ConfigError(
                f"{path}, line {line}: expected {len(header)} fields, found {len(row)}"
            )
        try:
            values.append([float(row[i]) for i in [time_cols[0], *unit_cols]])
        except ValueError:
            raise ConfigError(f"{path}, line {line}: expected numbers, found {row}") from None
    arr = np.asarray(values)
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{path}: values must be finite numbers")
    times = arr[:, 0]
    if len(times) > 1 and np.any(np.diff(times) <= 0):
        line = int(np.nonzero(np.diff(times) <= 0)[0][0]) + 3
        raise ConfigError(f"{path}, line {line}: times must increase")
    return times, arr[:, 1:], tuple(header[i] for i in unit_cols)


def _check_size(size) -> tuple[int, int]:
    try:
        width, height = (int(size[0]), int(size[1]))
    except (TypeError, ValueError, IndexError):
        raise ConfigError(f"size must be (width, height), got {size!r}") from None
    check_int("size width (pixels)", width, minimum=16)
    check_int("size height (pixels)", height, minimum=16)
    return width, height


def get_rig(head, *, calibration=None, candide=None, texture=None):
    """A :class:`avhead.retarget.Rig` for ``head``.

    Automatic calibrations and rigs are cached under :func:`cache_dir` (``rigs/``), keyed by the
    head file's and the calibration's hashes, and in memory for the process.

    Parameters
    ----------
    head : Rig, str or Path
        A rig (returned as is), a reference-head name, a head file, or a rig file (``.npz``).
    calibration : Calibration, str or Path, optional
        A calibration (object or JSON file) or a rig file; default: an automatic calibration.
    candide : Candide, optional
        The face model; default Candide-3 from the data folder.

    texture : str or Path, optional
        Colour image for the head's parts that have texture coordinates but no image (e.g. a
        head file whose texture is a separate JPEG).

    Returns
    -------
    Rig
        The rig.

    Raises
    ------
    HeadError
        If the head cannot be found or read.
    CalibrationError
        If a calibration or rig file is invalid or does not fit the head.
    """
    rig = _get_rig(head, calibration=calibration, candide=candide)
    if texture is not None:
        from dataclasses import replace

        from avhead.face.head import with_texture

        rig = replace(rig, head=with_texture(rig.head, texture))
    return rig


def _get_rig(head, *, calibration=None, candide=None):
    from avhead.face.calibration import Calibration, auto_calibrate, load_calibration
    from avhead.face.head import load_head
    from avhead.retarget import Rig, build_rig, load_rig

    if isinstance(head, Rig):
        return head
    if str(head).endswith(".npz") and calibration is None:
        return load_rig(head, candide=candide)
    if calibration is not None and not isinstance(calibration, Calibration):
        if str(calibration).endswith(".npz"):
            return load_rig(calibration, head=load_head(head), candide=candide)
        calibration = load_calibration(calibration)
    head_obj = load_head(head)
    cal_key = calibration.to_json() if calibration is not None else "auto"
    key = (head_obj.source, head_obj.sha256, hashlib.sha256(cal_key.encode()).hexdigest())
    if key in _MEMORY:
        return _MEMORY[key]
    folder = cache_dir() / "rigs"
    from avhead import __version__

    name = hashlib.sha256(repr((*key, __version__)).encode()).hexdigest()[:24]
    cached = folder / f"{name}.npz"
    rig = None
    if cached.is_file():
        try:
            rig = load_rig(cached, head=head_obj, candide=candide)
        except CalibrationError as exc:
            _log.info("ignoring stale cached rig %s: %s", cached, exc)
    if rig is None:
        if calibration is None:
            _log.info("calibrating Candide-3 on %s automatically", head_obj.source)
            calibration = auto_calibrate(head_obj, candide=candide)
        rig = build_rig(head_obj, calibration, candide=candide)
        try:
            rig.save(cached)
        except OSError as exc:
            _log.info("cannot cache the rig in %s: %s", cached, exc)
    _MEMORY[key] = rig
    return rig


class TalkingHead:
    """A rig with a renderer framing its face, reusable across clips.

    >>> with TalkingHead(rig, size=(640, 480)) as th:
    ...     still = th.still()
    ...     frames = list(th.frames(params))

    Parameters
    ----------
    rig : Rig, str or Path
        A rig, or what :func:`get_rig` accepts.
    size : (width, height)
        Frame size in pixels (at least 16x16); default 640x480.
    antialias : int
        Multisample anti-aliasing samples (0 = off).
    camera : Camera, optional
        Default :func:`avhead.face.render.face_camera` framing the face.
    names : sequence of str
        The Candide-3 units of the parameter sequences; default the four mouth units.
    drive : {"retarget", "blendshapes"} or BlendshapeDrive, optional
        ``"retarget"`` (the rig's operator) or ``"blendshapes"`` / a
        :class:`avhead.retarget.arkit.BlendshapeDrive` (the head's own ARKit morph targets);
        default: the calibration's ``drive`` option.
    smoothness : float
        Temporal smoothness of the blendshape solver; default 0.

    Raises
    ------
    ConfigError
        If ``size`` or ``drive`` is invalid.
    """

    def __init__(
        self,
        rig,
        *,
        size=DEFAULT_SIZE,
        antialias: int = 0,
        camera=None,
        names: Sequence[str] = MOUTH_UNITS,
        drive=None,
        smoothness: float = 0.0,
    ):
        from avhead.face.render import HeadRenderer, face_camera

        self.rig = get_rig(rig)
        self.size = _check_size(size)
        width, height = self.size
        cam = camera or face_camera(
            self.rig.calibration, self.rig.candide, aspect=width / height, fill=0.72
        )
        # the vertices the animated units can move (normals are recomputed near them only)
        basis = self.rig.unit_basis(list(names)).reshape(self.rig.candide.n_vertices, -1)
        moving_candide = np.abs(basis).sum(1) > 0
        dynamic = np.asarray(abs(self.rig.operator[:, moving_candide]).sum(1)).ravel() > 0
        self.names = tuple(names)
        # drive="blendshapes": the head's own ARKit morph targets (avhead.retarget.arkit)
        self.drive = None
        if drive is None:
            drive = str(self.rig.calibration.options.get("drive", "retarget"))
        if not isinstance(drive, str) or drive != "retarget":
            from avhead.retarget.arkit import BlendshapeDrive, check_drive

            if isinstance(drive, str):
                check_drive(drive)
                drive = BlendshapeDrive(self.rig, smoothness=smoothness, units=self.names)
            self.drive = drive
            dynamic = dynamic | drive.moving
        self.renderer = HeadRenderer(
            self.rig.head,
            size=self.size,
            camera=cam,
            antialias=antialias,
            vertex_colors=cached_mouth_shading(self.rig),
            skin_color=SKIN_TONE,
            dynamic=dynamic,
        )

    def still(self) -> np.ndarray:
        """The neutral face, ``(height, width, 3)`` uint8."""
        return self.renderer.render(self.rig.rest)

    def frames(
        self, params, *, names: Sequence[str] = MOUTH_UNITS, wireframe: bool = False
    ) -> Iterator[np.ndarray]:
        """One RGB frame per row of ``params`` (``names``: the units this head was opened for,
        or a subset); with ``wireframe``, the animated Candide-3 is drawn over each frame
        (diagnostics)."""
        arr = check_params(params, names, self.rig.candide)
        extra = set(names) - set(self.names)
        if extra:
            raise ConfigError(
                f"this talking head animates {', '.join(self.names)}; "
                f"{', '.join(sorted(extra))} would move vertices it does not update"
            )
        basis = self.rig.unit_basis(list(names))
        if wireframe:
            from avhead.face.render import draw_wireframe, triangle_edges

            edges = triangle_edges(self.rig.candide.faces)
        weights = self.drive.weights(arr, names) if self.drive is not None else None
        displacements = [basis @ row for row in arr]
        if weights is not None:
            vertices = (self.drive.vertices(w) for w in weights)
        else:
            vertices = (self.rig.rest + self.rig.operator @ d for d in displacements)
        for d, frame in zip(displacements, self.renderer.render_sequence(vertices), strict=True):
            if wireframe:
                frame = draw_wireframe(
                    frame, self.rig.candide_rest + d, edges, self.renderer.camera
                )
            yield frame

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> TalkingHead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def animate_params(
    params,
    *,
    names: Sequence[str] = MOUTH_UNITS,
    rig,
    fps: float = 25.0,
    size=DEFAULT_SIZE,
) -> Iterator[np.ndarray]:
    """Rendered RGB frames ``(height, width, 3)`` uint8, one per row of ``params``.

    Parameters
    ----------
    params : ndarray, shape (n_frames, len(names))
        Candide-3 animation-unit values per frame.
    names : sequence of str
        The units (default the four mouth units).
    rig : Rig, str or Path
        See :func:`get_rig` (a head name such as ``"lee-perry-smith"`` works).
    fps : float
        Frame rate (frames are rendered independently of it; it is checked and kept for the
        video writer's sake).
    size : (width, height)
    """
    check_number("fps", fps, above=0)
    arr = check_params(params, names)
    talking = TalkingHead(rig, size=size, names=names)
    try:
        yield from talking.frames(arr, names=names)
    finally:
        talking.close()


def write_talking_head(
    path,
    params,
    *,
    names: Sequence[str] = MOUTH_UNITS,
    rig,
    fps: float = 25.0,
    size=DEFAULT_SIZE,
    audio: np.ndarray | None = None,
    sample_rate: int | None = None,
    wireframe: bool = False,
    drive=None,
) -> Path:
    """Render ``params`` and write an H.264 mp4 (with the speech as AAC when ``audio`` is given).

    The file appears atomically: on any error nothing is left at ``path``.

    Parameters
    ----------
    path : str or Path
        The mp4 file.
    params : ndarray, shape (n_frames, len(names))
        Unit values, one row per video frame.
    names : sequence of str
        The Candide-3 units of ``params``; default the four mouth units.
    rig : Rig, str or Path
        A rig, or what :func:`get_rig` accepts.
    fps : float
        Frame rate, in frames per second; default 25.
    size : (width, height)
        Frame size in pixels (even numbers); default 640x480.
    audio : ndarray, shape (n_samples,), optional
        The speech.
    sample_rate : int, optional
        Its sample rate, in Hz (required with ``audio``).
    wireframe : bool
        Draw the animated Candide-3 over the head (diagnostics).
    drive : {"retarget", "blendshapes"} or BlendshapeDrive, optional
        ``"retarget"`` (the rig's operator) or ``"blendshapes"`` / a
        :class:`avhead.retarget.arkit.BlendshapeDrive` (the head's own ARKit morph targets);
        default: the calibration's ``drive`` option.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ConfigError
        If ``fps``, ``size`` or ``params`` is invalid, or ``audio`` comes without
        ``sample_rate``.
    """
    from avhead.video import VideoWriter

    check_number("fps", fps, above=0)
    size = _check_size(size)
    if size[0] % 2 or size[1] % 2:
        raise ConfigError(f"video size must be even (yuv420p), got {size[0]}x{size[1]}")
    arr = check_params(params, names)
    if audio is not None and sample_rate is None:
        raise ConfigError("sample_rate must be given with audio")
    from avhead._pipeline import in_background

    path = Path(path)
    with (
        TalkingHead(rig, size=size, names=names, drive=drive) as talking,
        VideoWriter(path, fps=fps, size=size, audio=audio, sample_rate=sample_rate) as writer,
        in_background(writer.write, name="encoder") as encode,  # encodes while rendering
    ):
        for frame in talking.frames(arr, names=names, wireframe=wireframe):
            encode(frame)
    return path


def render_still(rig, *, size=DEFAULT_SIZE) -> np.ndarray:
    """The head's neutral frame (mouth closed, as framed in :func:`write_talking_head`).

    Parameters
    ----------
    rig : Rig, str or Path
        A rig, or what :func:`get_rig` accepts.
    size : (width, height)
        Frame size in pixels; default 640x480.

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
        The RGB frame.
    """
    with TalkingHead(rig, size=size) as talking:
        return talking.still()
