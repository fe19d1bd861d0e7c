"""``avhead recordings check``: is a folder of a lab's own recordings fit to track and to test?

Per clip, before a day of tracking: container, codecs, resolution, frame rate (and whether all
clips share one), duration, audio rate and channels, audio peak and clipping, the recording's own
noise floor and SNR (:mod:`avhead.activity`), the face in the first frames, its size against the
tracker's minimum, the head-pose range (the clip is tracked, up to ``max_seconds``, at the
working resolution), lighting (clipped highlights, strong side shadows) and whether the clip
starts at rest with the mouth closed. Every item is ``ok``, ``warn`` or ``fail`` with the
README's recording advice when it is not ``ok``; a clip with any ``fail`` is unusable.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avhead.errors import AvheadError, ConfigError

__all__ = [
    "ADVICE",
    "MIN_FACE_SCALE",
    "CheckItem",
    "ClipCheck",
    "check_clip",
    "check_recordings",
    "format_table",
]

_log = logging.getLogger(__name__)

#: Smallest face the tracker needs, in pixels per Candide-3 unit (the shape-free texture is 64
#: pixels across the face's 1.22 units: below ~52 the texture is interpolated; GRID has 75-80).
MIN_FACE_SCALE = 52.0

#: The README's recording advice ("1. Record a talker"), by check item.
ADVICE: dict[str, str] = {
    "container": "use a file FFmpeg reads with one video and one audio track (mp4, mov, mkv)",
    "resolution": "record 320x240 or more; the whole face visible with 150 px or more between "
    "the ears",
    "fps": "record every clip at one frame rate, 25 or 30 fps (50, 60 and 29.97 work too)",
    "duration": "one sentence or syllable per clip, a few seconds, with half a second of rest "
    "before and after the speech",
    "audio": "record sound with the video: 44.1 kHz or more, mono or stereo",
    "clipping": "lower the microphone gain: peaks should stay below -3 dBFS",
    "level": "raise the microphone gain or move the microphone closer: speech should reach "
    "-30 dBFS or more (peaks between -20 and -3 dBFS)",
    "snr": "use a close microphone in a quiet room (no fans, no traffic): the background "
    "should be 30 dB or more below the speech",
    "face": "frontal face, well and evenly lit, in view from the first frame",
    "face_size": "move the camera closer or zoom in: the face should be 150 px or more wide",
    "pose": "keep the head roughly still and frontal (within about 10 degrees)",
    "tracking": "frontal face, even light, plain background, nothing in front of the mouth",
    "highlights": "soften or lower the light or the exposure: no burnt-out skin",
    "shadows": "light the face evenly from the front (two lamps, or a reflector on the "
    "darker side): no hard side shadows",
    "start": "begin every clip with half a second of rest, mouth closed, before speaking (the "
    "tracker takes the first frame as neutral)",
}

STATUSES = ("ok", "warn", "fail")


@dataclass(frozen=True)
class CheckItem:
    """One check of one clip.

    Parameters
    ----------
    name : str
        The item (a key of :data:`ADVICE`).
    status : {"ok", "warn", "fail"}
        The verdict.
    value : str
        What was measured, as text.
    detail : dict, optional
        The numbers (JSON values).
    advice : str, optional
        The README's recording advice when it is not ok.
    """

    name: str
    status: str
    value: str
    detail: dict[str, Any] = field(default_factory=dict)
    advice: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "value": self.value,
            "detail": self.detail,
            **({"advice": self.advice} if self.advice else {}),
        }


def _item(name: str, status: str, value: str, **detail) -> CheckItem:
    return CheckItem(name, status, value, detail, ADVICE[name] if status != "ok" else "")


@dataclass(frozen=True)
class ClipCheck:
    """All checks of one clip.

    Parameters
    ----------
    path : Path
        The clip.
    items : tuple of CheckItem
        Its checks.
    info : dict
        What was read about it (container, codecs, size, rate, ...).
    """

    path: Path
    items: tuple[CheckItem, ...]
    info: dict[str, Any]

    @property
    def status(self) -> str:
        worst = max((STATUSES.index(i.status) for i in self.items), default=0)
        return STATUSES[worst]

    @property
    def usable(self) -> bool:
        return self.status != "fail"

    def item(self, name: str) -> CheckItem | None:
        return next((i for i in self.items if i.name == name), None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "clip": self.path.name,
            "path": str(self.path),
            "status": self.status,
            "usable": self.usable,
            "info": self.info,
            "checks": {i.name: i.to_dict() for i in self.items},
        }


# ------------------------------------------------------------------------------------------
# Audio
# ------------------------------------------------------------------------------------------


def _audio_items(y: np.ndarray, rate: int, channels: int) -> tuple[list[CheckItem], dict]:
    from avhead.activity import frame_levels, speech_segments

    items = []
    status = "ok" if rate >= 16000 and channels in (1, 2) else "warn"
    if rate < 8000 or channels not in (1, 2):
        status = "fail"
    items.append(
        _item("audio", status, f"{rate} Hz, {channels} ch", sample_rate=rate, channels=channels)
    )
    mono = y.mean(axis=1) if y.ndim == 2 else y
    peak = float(np.abs(y).max()) if y.size else 0.0
    peak_db = 20 * math.log10(peak) if peak > 0 else -math.inf
    # Clipping: peaks at full scale, and many samples at that ceiling (flat tops; after lossy
    # coding they are no longer exactly at 1.0, so "near the peak" counts)
    fraction = float((np.abs(y) >= 0.98 * peak).mean()) if y.size and peak_db > -1 else 0.0
    status = "ok" if peak_db <= -1 else ("warn" if fraction < 1e-3 else "fail")
    items.append(
        _item(
            "clipping",
            status,
            f"peak {peak_db:.1f} dBFS, {100 * fraction:.3f} % clipped",
            peak_dbfs=round(peak_db, 2) if math.isfinite(peak_db) else None,
            clipped_fraction=fraction,
        )
    )
    levels = frame_levels(mono, sample_rate=rate)
    speech = levels.speech_db
    status = "ok" if speech >= -30 else "warn"
    if speech < -50:
        status = "fail"
    items.append(_item("level", status, f"speech {speech:.1f} dBFS", speech_dbfs=round(speech, 2)))
    snr = levels.snr_db
    status = "ok" if snr >= 30 else ("warn" if snr >= 20 else "fail")
    items.append(
        _item(
            "snr",
            status,
            f"floor {levels.floor_db:.1f} dBFS, SNR {snr:.1f} dB",
            noise_floor_dbfs=round(levels.floor_db, 2),
            snr_db=round(snr, 2),
        )
    )
    segments = speech_segments(mono, sample_rate=rate)
    onset = segments[0][0] if segments else None
    return items, {"speech_onset_s": onset, "speech_segments": len(segments)}


# ------------------------------------------------------------------------------------------
# Video
# ------------------------------------------------------------------------------------------


def _lighting(rgb: np.ndarray, face: tuple[int, int, int, int]) -> list[CheckItem]:
    import cv2

    x, y, w, h = face
    # the skin between the eyebrows and the chin, without hair and background
    box = rgb[y + h // 5 : y + h - h // 10, x + w // 6 : x + w - w // 6]
    gray = cv2.cvtColor(np.ascontiguousarray(box), cv2.COLOR_RGB2GRAY).astype(float)
    highlights = float((gray >= 250).mean())
    status = "ok" if highlights < 0.02 else ("warn" if highlights < 0.10 else "fail")
    items = [
        _item(
            "highlights",
            status,
            f"{100 * highlights:.1f} % of the face clipped",
            clipped_fraction=round(highlights, 4),
        )
    ]
    half = gray.shape[1] // 2
    left, right = float(gray[:, :half].mean()), float(gray[:, half:].mean())
    ratio = min(left, right) / max(left, right, 1e-6)
    status = "ok" if ratio >= 0.75 else ("warn" if ratio >= 0.5 else "fail")
    items.append(
        _item(
            "shadows",
            status,
            f"darker side {100 * ratio:.0f} % of the brighter",
            side_ratio=round(ratio, 3),
            mean_luma=round(float(gray.mean()), 1),
        )
    )
    return items


def _video_items(
    path: Path, fps: float, max_seconds: float, tracker_config
) -> tuple[list[CheckItem], dict]:
    from avhead.tracking import FaceNotFoundError, TrackerConfig, track_video
    from avhead.tracking.detect import detect_landmarks, fit_initial
    from avhead.tracking.tracker import _default_candide
    from avhead.tracking.working import DETECTION_SIDE, SourceFrame, WorkingFrame
    from avhead.video import decode_frames

    config = tracker_config if tracker_config is not None else TrackerConfig()
    items: list[CheckItem] = []
    info: dict[str, Any] = {}
    found = None
    for index, (_t, frame) in enumerate(decode_frames(path, max_frames=config.init_frames)):
        source = SourceFrame(frame)
        det = min(1.0, DETECTION_SIDE / min(source.width, source.height))
        small = WorkingFrame.of(source.width, source.height, det)
        rgb = source.array(small.size)
        try:
            landmarks = detect_landmarks(rgb, min_face=config.min_face)
        except FaceNotFoundError:
            continue
        found = (index, rgb, landmarks, small.factor)
        break
    if found is None:
        items.append(
            _item("face", "fail", f"no face in the first {config.init_frames} frames", frame=None)
        )
        return items, info
    index, rgb, landmarks, det = found
    status = "ok" if index == 0 and landmarks.eyes_detected else "warn"
    value = f"frame {index}" + ("" if landmarks.eyes_detected else ", eyes not found")
    items.append(
        _item("face", status, value, frame=index, eyes=landmarks.eyes_detected,
              mouth=landmarks.mouth_detected)
    )  # fmt: skip
    pose, _ = fit_initial(_default_candide(), landmarks, fit_shape=False)
    scale = float(pose[3]) / det
    width_px = landmarks.face[2] / det
    status = (
        "ok" if scale >= MIN_FACE_SCALE else ("warn" if scale >= 0.75 * MIN_FACE_SCALE else "fail")
    )
    items.append(
        _item(
            "face_size",
            status,
            f"{width_px:.0f} px wide, {scale:.0f} px/unit (min {MIN_FACE_SCALE:.0f})",
            face_width_px=round(width_px, 1),
            scale_px_per_unit=round(scale, 2),
            minimum_px_per_unit=MIN_FACE_SCALE,
        )
    )
    items += _lighting(rgb, landmarks.face)
    try:
        result = track_video(path, config=config, max_frames=max(1, round(max_seconds * fps)))
    except AvheadError as exc:
        items.append(_item("tracking", "fail", " ".join(str(exc).split())[:200]))
        return items, info
    lost = float(result.lost.mean())
    status = "ok" if lost <= 0.02 else ("warn" if lost <= 0.2 else "fail")
    items.append(
        _item(
            "tracking",
            status,
            f"{100 * lost:.1f} % of {result.n_frames} frames lost",
            lost_fraction=round(lost, 4),
            frames=result.n_frames,
            working_factor=round(result.working_factor, 4),
        )
    )
    good = ~result.lost if (~result.lost).any() else np.ones(result.n_frames, bool)
    angles = np.degrees(result.pose[good, :3])
    span = angles.max(axis=0) - angles.min(axis=0)
    largest = float(np.abs(angles).max())
    status = "ok" if largest <= 10 else ("warn" if largest <= 20 else "fail")
    items.append(
        _item(
            "pose",
            status,
            f"pitch/yaw/roll range {span[0]:.0f}/{span[1]:.0f}/{span[2]:.0f} deg, "
            f"max {largest:.0f} deg",
            range_deg=span.round(2).tolist(),
            max_abs_deg=round(largest, 2),
            translation_range_px=(
                result.pose[good, 4:].max(axis=0) - result.pose[good, 4:].min(axis=0)
            )
            .round(1)
            .tolist(),
        )
    )
    names = list(result.unit_names)
    if "AUV11" in names:
        jaw = result.units[good, names.index("AUV11")]
        info["jaw_min"] = float(jaw.min())
    return items, info


def _start_item(audio_info: dict, video_info: dict, fps: float) -> CheckItem:
    onset = audio_info.get("speech_onset_s")
    jaw_min = video_info.get("jaw_min")
    problems = []
    if onset is not None and onset < 0.3:
        problems.append(f"speech starts at {onset:.2f} s")
    if jaw_min is not None and jaw_min < -0.15:
        problems.append(f"the jaw closes {abs(jaw_min):.2f} below the first frame later")
    status = "warn" if problems else "ok"
    value = (
        "; ".join(problems)
        if problems
        else ("rest before the speech" + (f" ({onset:.2f} s)" if onset is not None else ""))
    )
    return _item("start", status, value, speech_onset_s=onset, jaw_min=jaw_min)


# ------------------------------------------------------------------------------------------
# Clips and folders
# ------------------------------------------------------------------------------------------


def _container(path: Path) -> dict[str, Any]:
    import av

    from avhead.video import _open

    with _open(path) as container:
        video = container.streams.video[0] if container.streams.video else None
        audio = container.streams.audio[0] if container.streams.audio else None
        return {
            "container": container.format.name,
            "video_codec": video.codec_context.name if video is not None else None,
            "audio_codec": audio.codec_context.name if audio is not None else None,
            "pix_fmt": video.codec_context.pix_fmt if video is not None else None,
            "av": av.__version__,
        }


def check_clip(
    path: str | Path, *, max_seconds: float = 10.0, tracker_config=None, track: bool = True
) -> ClipCheck:
    """Check one recording (see the module docstring).

    Parameters
    ----------
    path : str or Path
        The clip.
    max_seconds : float
        Track at most this many seconds for the pose range.
    tracker_config : TrackerConfig, optional
        The tracker's settings.
    track : bool
        Check the face, pose, lighting and start (else format and sound only).

    Returns
    -------
    ClipCheck
        Never raises for a bad clip: what cannot be read is a ``fail`` item.
    """
    from avhead.video import probe, read_audio

    path = Path(path)
    items: list[CheckItem] = []
    info: dict[str, Any] = {}
    try:
        info.update(_container(path))
        video = probe(path)
    except AvheadError as exc:
        items.append(_item("container", "fail", " ".join(str(exc).split())[:200]))
        return ClipCheck(path, tuple(items), info)
    info.update(
        width=video.width, height=video.height, fps=round(video.fps, 4),
        duration_s=round(video.duration, 3), n_frames=video.n_frames,
        audio_rate=video.audio_rate, audio_channels=video.audio_channels,
    )  # fmt: skip
    items.append(
        _item(
            "container",
            "ok" if video.has_audio else "fail",
            f"{info['container']}: {info['video_codec']}"
            + (f" + {info['audio_codec']}" if video.has_audio else ", no audio track"),
        )
    )
    short = min(video.width, video.height)
    status = "ok" if short >= 240 else ("warn" if short >= 160 else "fail")
    items.append(_item("resolution", status, f"{video.width}x{video.height}"))
    status = "ok" if 0.5 <= video.duration <= 60 else "warn"
    if video.duration <= 0.1:
        status = "fail"
    items.append(_item("duration", status, f"{video.duration:.2f} s, {video.n_frames} frames"))
    audio_info: dict[str, Any] = {}
    if video.has_audio:
        try:
            y, rate = read_audio(path)
            audio_items, audio_info = _audio_items(y, rate, y.shape[1])
            items += audio_items
        except AvheadError as exc:
            items.append(_item("audio", "fail", " ".join(str(exc).split())[:200]))
    video_info: dict[str, Any] = {}
    if track:
        try:
            video_items, video_info = _video_items(path, video.fps, max_seconds, tracker_config)
            items += video_items
        except AvheadError as exc:
            items.append(_item("face", "fail", " ".join(str(exc).split())[:200]))
        items.append(_start_item(audio_info, video_info, video.fps))
    info.update({k: v for k, v in {**audio_info, **video_info}.items() if v is not None})
    return ClipCheck(path, tuple(items), info)


def check_recordings(
    paths: Sequence[str | Path],
    *,
    max_seconds: float = 10.0,
    tracker_config=None,
    track: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> list[ClipCheck]:
    """Check every clip, then whether they share one frame rate (an ``fps`` item each).

    Parameters
    ----------
    paths : sequence of str or Path
        The clips.
    max_seconds, tracker_config, track
        See :func:`check_clip`.
    progress : callable, optional
        Called as ``progress(done, total)`` after each clip.

    Returns
    -------
    list of ClipCheck
        One per clip, in order.

    Raises
    ------
    ConfigError
        No clips, or a bad ``max_seconds``.
    """
    if not paths:
        raise ConfigError("no recordings to check")
    if not (isinstance(max_seconds, int | float) and max_seconds > 0):
        raise ConfigError(f"max_seconds must be a positive number, got {max_seconds!r}")
    checks = []
    for i, path in enumerate(paths):
        checks.append(
            check_clip(path, max_seconds=max_seconds, tracker_config=tracker_config, track=track)
        )
        if progress is not None:
            progress(i + 1, len(paths))
    rates = [c.info.get("fps") for c in checks if c.info.get("fps")]
    common = max(set(rates), key=rates.count) if rates else None
    out = []
    for c in checks:
        fps = c.info.get("fps")
        if fps is None:
            out.append(c)
            continue
        same = common is not None and abs(fps - common) <= 1e-3 * common
        status = "ok" if same else "fail"
        value = f"{fps:g} fps" + ("" if same else f" (the others: {common:g} fps)")
        item = _item("fps", status, value, fps=fps, common_fps=common)
        items = list(c.items)
        items.insert(2, item)
        out.append(ClipCheck(c.path, tuple(items), c.info))
    return out


_COLUMNS = (
    ("clip", None),
    ("size", "resolution"),
    ("fps", "fps"),
    ("s", "duration"),
    ("audio", "audio"),
    ("peak/clip", "clipping"),
    ("SNR", "snr"),
    ("face", "face"),
    ("px/unit", "face_size"),
    ("pose", "pose"),
    ("lost", "tracking"),
    ("light", None),
    ("start", "start"),
    ("verdict", None),
)
_MARK = {"ok": "", "warn": " ?", "fail": " !"}


def _cell(check: ClipCheck, header: str, name: str | None) -> str:
    if header == "clip":
        return check.path.name
    if header == "verdict":
        return {"ok": "ok", "warn": "usable", "fail": "UNUSABLE"}[check.status]
    if header == "light":
        parts = [check.item("highlights"), check.item("shadows")]
        parts = [p for p in parts if p is not None]
        if not parts:
            return "-"
        worst = max(parts, key=lambda p: STATUSES.index(p.status))
        return worst.status + _MARK[worst.status]
    item = check.item(name)
    if item is None:
        return "-"
    d = item.detail
    short = {
        "resolution": lambda: item.value,
        "fps": lambda: f"{d.get('fps', 0):g}",
        "duration": lambda: f"{check.info.get('duration_s', 0):.1f}",
        "audio": lambda: f"{d.get('sample_rate', 0) // 1000}k/{d.get('channels', 0)}",
        "clipping": lambda: f"{d['peak_dbfs']:.1f}" if d.get("peak_dbfs") is not None else "-inf",
        "snr": lambda: f"{d.get('snr_db', 0):.0f} dB",
        "face": lambda: "yes" if d.get("frame") is not None else "no",
        "face_size": lambda: f"{d.get('scale_px_per_unit', 0):.0f}",
        "pose": lambda: f"{d.get('max_abs_deg', 0):.0f} deg",
        "tracking": lambda: f"{100 * d.get('lost_fraction', 0):.0f} %",
        "start": lambda: "rest" if item.status == "ok" else "speech",
    }.get(name, lambda: item.status)
    try:
        text = short()
    except (KeyError, TypeError, ValueError):
        text = item.status
    return text + _MARK[item.status]


def format_table(checks: Sequence[ClipCheck]) -> str:
    """The summary table (``?`` warn, ``!`` fail), then the advice for every problem.

    Parameters
    ----------
    checks : sequence of ClipCheck
        From :func:`check_recordings`.

    Returns
    -------
    str
        The text.
    """
    rows = [[h for h, _ in _COLUMNS]]
    rows += [[_cell(c, h, n) for h, n in _COLUMNS] for c in checks]
    widths = [max(len(r[i]) for r in rows) for i in range(len(_COLUMNS))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    advice_lines = []
    for c in checks:
        for item in c.items:
            if item.status != "ok":
                advice_lines.append(
                    f"{c.path.name}: {item.name} {item.status}: {item.value} -> {item.advice}"
                )
    n_bad = sum(not c.usable for c in checks)
    n_warn = sum(c.status == "warn" for c in checks)
    summary = (
        f"{len(checks)} clip(s): {len(checks) - n_bad - n_warn} ok, {n_warn} usable with "
        f"warnings, {n_bad} unusable"
    )
    return "\n".join([*lines, "", summary, *advice_lines])
