"""What the model observer sees and hears: the two streams of clips and of training tokens.

*Visual stream.* The mouth units (``AUV0, AUV11, AUV2, AUV14``) measured by the project's
Candide-3 tracker (:func:`avhead.tracking.track_video`) on the clip's own decoded frames, for
the rendered head as for the natural video, so that rendering and retargeting defects count.
Every clip of one face is tracked with one person model, so that its units share one zero:

- the natural talker: the person model made on the first frames of a source recording of the
  talker (a GRID sentence starts in silence, with the mouth at rest);
- the head: the person model made on an ``audio_only`` clip showing the still neutral head
  (``show = "still_head"``), else on the first synthetic clip's first frame.

A clip in which no face is found (``audio_only`` with ``show = "blank"``) gives a still mouth
(zeros). Results are cached as ``<cache>/visual/<clip sha256>.npz``; clips whose decoded
pictures are identical (a token's condition at every SNR) are tracked once.

*Audio stream.* 11 MFCCs (:func:`avhead.features.audio_features`, no context) at 100 frames/s
over the token's span of the clip's sound, with their first differences.

Both streams cover the token's frames only (the manifest's ``lead_frames`` / ``token_frames``),
as the protocol defines them; the noise lead and lag carry no speech.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np

from analysis.errors import AnalysisError
from avhead._atomic import atomic_path
from avhead.candide import MOUTH_UNITS

__all__ = [
    "AUDIO_FPS",
    "VISUAL_VERSION",
    "audio_stream",
    "track_clip_frames",
    "VisualCache",
    "person_digest",
]

_log = logging.getLogger(__name__)

AUDIO_FPS = 100.0
VISUAL_VERSION = 1


def audio_stream(y: np.ndarray, *, sample_rate: float) -> np.ndarray:
    """MFCC frames (11 coefficients + deltas) of a mono waveform: shape (T, 22).

    Parameters
    ----------
    y : ndarray
        Mono waveform.
    sample_rate : float
        Its rate.

    Returns
    -------
    ndarray
        Shape (T, 22).
    """
    from analysis.observer.recognisers import with_deltas
    from avhead.features import FeatureConfig, audio_features

    config = FeatureConfig(context=0)
    return with_deltas(
        audio_features(np.asarray(y, np.float64), sr=sample_rate, fps=AUDIO_FPS, config=config)
    )


def person_digest(person) -> str:
    """A short digest of a person model (its shape and neutral texture).

    Parameters
    ----------
    person : PersonModel or None
        The person model.

    Returns
    -------
    str
        16 hex digits, or ``none``.
    """
    if person is None:
        return "none"
    h = hashlib.sha256(np.asarray(person.shape_params, np.float64).tobytes())
    h.update(np.asarray(person.texture, np.float32).tobytes())
    return h.hexdigest()[:16]


def _frames_digest(frames: np.ndarray) -> str:
    h = hashlib.sha256(str(frames.shape).encode())
    h.update(np.ascontiguousarray(frames).tobytes())
    return h.hexdigest()


def track_clip_frames(frames: np.ndarray, *, fps: float, person=None) -> dict[str, np.ndarray]:
    """Track the mouth units through ``frames``; a clip without a face gives a still mouth.

    Parameters
    ----------
    frames : ndarray
        RGB frames (n, h, w, 3).
    fps : float
        Their rate.
    person : PersonModel or None, optional
        The face's person model.

    Returns
    -------
    dict
        ``units``, ``lost``, ``face`` (and ``person``).
    """
    import cv2

    from avhead.tracking import FaceNotFoundError, TrackingError, track_video

    cv2.setNumThreads(1)
    try:
        result = track_video(frames, fps=fps, person=person)
    except FaceNotFoundError:
        n = frames.shape[0]
        return {"units": np.zeros((n, 4)), "lost": np.ones(n, bool), "face": np.array(False)}
    except TrackingError as exc:
        if "no face" in str(exc):
            n = frames.shape[0]
            return {"units": np.zeros((n, 4)), "lost": np.ones(n, bool), "face": np.array(False)}
        raise
    return {
        "units": np.asarray(result.visual(list(MOUTH_UNITS)), np.float64),
        "lost": np.asarray(result.lost, bool),
        "face": np.array(True),
        "person": result.person,
    }


class VisualCache:
    """Tracked mouth units of clips, on disk under ``folder/visual/<sha256>.npz``.

    Parameters
    ----------
    folder : str or Path
        The cache folder.
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder) / "visual"
        self._by_frames: dict[str, dict[str, np.ndarray]] = {}

    def _path(self, sha256: str) -> Path:
        return self.folder / f"{sha256}.npz"

    def get(self, sha256: str, person_key: str) -> dict[str, np.ndarray] | None:
        path = self._path(sha256)
        if not path.is_file():
            return None
        try:
            with np.load(path, allow_pickle=False) as npz:
                if int(npz["version"]) != VISUAL_VERSION or str(npz["person"]) != person_key:
                    return None
                return {"units": npz["units"], "lost": npz["lost"], "face": npz["face"]}
        except (OSError, KeyError, ValueError) as exc:
            _log.warning("ignoring unreadable cache file %s: %s", path, exc)
            return None

    def put(self, sha256: str, person_key: str, value: dict[str, np.ndarray]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(self._path(sha256), suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(
                fh,
                version=np.array(VISUAL_VERSION),
                person=np.array(person_key),
                units=value["units"],
                lost=value["lost"],
                face=value["face"],
            )

    def measure(self, clip, *, person, person_key: str) -> dict[str, np.ndarray]:
        """The clip's tracked units (from the cache, or tracked and cached)."""
        from avhead.errors import VideoError
        from avhead.video import read_video

        found = self.get(clip.sha256, person_key)
        if found is not None:
            return found
        try:
            frames, _times, fps = read_video(clip.path)
        except VideoError as exc:
            raise AnalysisError(f"cannot decode clip {clip.file}: {exc}") from exc
        key = person_key + _frames_digest(frames)
        value = self._by_frames.get(key)
        if value is None:
            value = track_clip_frames(frames, fps=fps, person=person)
            value = {k: value[k] for k in ("units", "lost", "face")}
            self._by_frames[key] = value
        self.put(clip.sha256, person_key, value)
        return value
