"""Per-face mean normalisation of the visual stream (the visual counterpart of cepstral mean
normalisation).

Each face is tracked with its own person model, so its mouth units share one zero, but not the
talker's: the rendered head opens its mouth more, in tracked units, than the talker does for
the same parameters (a retargeting and rendering gain), and a recogniser trained on the
talker's tokens then sees every head token shifted out of its domain and answers one label for
all of them. Subtracting each face's mean over the token frames of its own moving clips (the
training tokens, the natural clips, the head's clips: three means) puts the faces on one
zero; what is left is the shape of the movement within a token, which is what tells the
letters apart. The means are no labels' information and are reported (``visual_means`` of the
summary), so a head's offset from the natural clips stays visible.

Still mouths (an ``audio_only`` clip, a head frozen at rest) neither enter a mean nor change:
the recogniser never sees them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from analysis.observer.recognisers import with_deltas
from avhead.candide import MOUTH_UNITS

__all__ = ["NORMALISATIONS", "face_of", "face_means", "centre_clips", "centre_tokens"]

#: ``face-mean`` (default) or ``none``
NORMALISATIONS = ("face-mean", "none")
_N_UNITS = len(MOUTH_UNITS)  # the visual stream's first columns; deltas follow


def face_of(condition: str) -> str:
    """Whose face a clip of ``condition`` shows: ``natural`` (the talker) or ``head``.

    Parameters
    ----------
    condition : str
        A stimulus condition.

    Returns
    -------
    str
        ``natural`` or ``head``.
    """
    return "natural" if condition == "natural" else "head"


def face_means(streams: Sequence) -> dict[str, np.ndarray]:
    """Per face, the mean units over the token frames of its moving clips.

    A token's clips at its several SNRs show the same pictures, so each (token, condition)
    counts once.

    Parameters
    ----------
    streams : sequence of ClipStreams
        The clips (:func:`analysis.observer.observer.measure_clips`).

    Returns
    -------
    dict
        ``natural`` / ``head`` -> mean units, shape (4,); a face without a moving clip is absent.
    """
    frames: dict[str, list[np.ndarray]] = {}
    seen = set()
    for s in streams:
        key = (s.clip.token, s.clip.condition)
        if s.still or key in seen or not len(s.units):
            continue
        seen.add(key)
        frames.setdefault(face_of(s.clip.condition), []).append(np.asarray(s.units, np.float64))
    return {face: np.concatenate(parts).mean(axis=0) for face, parts in frames.items()}


def centre_clips(streams: Sequence) -> tuple[list, dict[str, np.ndarray]]:
    """The clips with their face's mean subtracted from the units (deltas unchanged).

    Parameters
    ----------
    streams : sequence of ClipStreams
        The clips.

    Returns
    -------
    list of ClipStreams
        Centred copies (still clips as they were).
    dict
        The means (:func:`face_means`).
    """
    means = face_means(streams)
    out = []
    for s in streams:
        mean = means.get(face_of(s.clip.condition))
        if s.still or mean is None:
            out.append(s)
            continue
        units = np.asarray(s.units, np.float64) - mean
        out.append(dataclasses.replace(s, units=units, visual=with_deltas(units)))
    return out, means


def centre_tokens(tokens: Sequence) -> tuple[list, np.ndarray]:
    """Training tokens with their pooled mean subtracted from the units (deltas unchanged).

    Parameters
    ----------
    tokens : sequence of TrainingToken
        Natural training tokens; ``visual`` holds units then deltas.

    Returns
    -------
    list of TrainingToken
        Centred copies.
    ndarray
        The mean units, shape (4,).
    """
    mean = np.concatenate([np.asarray(t.visual)[:, :_N_UNITS] for t in tokens]).mean(axis=0)
    centred = []
    for t in tokens:
        visual = np.asarray(t.visual, np.float64).copy()
        visual[:, :_N_UNITS] -= mean
        centred.append(dataclasses.replace(t, visual=visual))
    return centred, mean
