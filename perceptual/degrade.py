"""Deliberately broken syntheses: what the model observer and ``avhead check`` must catch.

``avhead stimuli build --degrade KIND`` renders both synthetic conditions from a damaged mouth
parameter track (the natural and audio-only clips are unchanged). A degraded set says so in its
manifest (``degrade``) and its clip ids differ from the real set's. For diagnostics only: such a
set is never for participants.

- ``lips-open``: lips that never close: AUV0 and AUV11 never below their typical speaking
  opening, the median over the frames where the unit is in the open half of its range (a
  median over the whole clip would be the closed rest of the silence around the token, and
  change nothing), so bilabial closures vanish;
- ``delay``: the parameters 200 ms late (the first frame held);
- ``frozen``: every parameter at rest (0): a still face;
- ``reversed``: the parameter track played backwards in time.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from perceptual.errors import StimulusError

__all__ = ["DEGRADATIONS", "degrade_parameters", "speaking_opening"]

DEGRADATIONS = ("lips-open", "delay", "frozen", "reversed")
DELAY_S = 0.2


def speaking_opening(track: np.ndarray) -> float:
    """The typical opening of one unit's track: the median over the frames in the open half
    of its range (above the midpoint of its minimum and maximum).

    Parameters
    ----------
    track : ndarray, shape (n_frames,)
        One unit's values.

    Returns
    -------
    float
        The opening; the track's value when it does not move.
    """
    track = np.asarray(track, dtype=np.float64)
    middle = 0.5 * (track.min() + track.max())
    return float(np.median(track[track >= middle]))


def degrade_parameters(
    params: np.ndarray, *, kind: str, names: Sequence[str], fps: float
) -> np.ndarray:
    """The damaged track ``kind`` of ``params`` (shape (n_frames, n_visual), columns ``names``).

    Parameters
    ----------
    params : ndarray
        Shape (n_frames, n_visual).
    kind : str
        One of :data:`DEGRADATIONS`.
    names : sequence of str
        The columns' unit names.
    fps : float
        Frame rate.

    Returns
    -------
    ndarray
        The damaged track, same shape.
    """
    p = np.array(params, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != len(names):
        raise StimulusError(
            f"degrade: expected parameters of shape (n_frames, {len(names)}), got {p.shape}"
        )
    if kind == "lips-open":
        for name in ("AUV0", "AUV11"):
            if name in names:
                col = list(names).index(name)
                p[:, col] = np.maximum(p[:, col], speaking_opening(p[:, col]))
        return p
    if kind == "delay":
        shift = round(DELAY_S * fps)
        idx = np.clip(np.arange(p.shape[0]) - shift, 0, p.shape[0] - 1)
        return p[idx]
    if kind == "frozen":
        return np.zeros_like(p)
    if kind == "reversed":
        return p[::-1].copy()
    raise StimulusError(f"unknown degradation {kind!r}; expected one of {', '.join(DEGRADATIONS)}")
