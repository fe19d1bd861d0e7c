"""The four conditions: each is a function from a :class:`TokenContext` to a clip's frames.

The frames cover the whole clip: the noise lead, the token, the noise lag (lead and lag hold the
token's first and last picture). All conditions of a (token, SNR) share the same audio, so they
differ only in what is seen (``docs/stimuli.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from perceptual.protocol import Protocol
from perceptual.stimulus_plan import TokenPlan
from perceptual.tokens import TokenMedia

__all__ = [
    "TokenContext",
    "CONDITION_FRAMES",
    "frames_audio_only",
    "frames_natural",
    "frames_synthetic_audio",
    "frames_synthetic_true",
]


# --------------------------------------------------------------------------------------------
# Conditions: frames of a whole clip
# --------------------------------------------------------------------------------------------


@dataclass
class TokenContext:
    """What a condition function needs to make the frames of one token's clips.

    Parameters
    ----------
    protocol : Protocol
        The protocol being built.
    plan : TokenPlan
        The token's timing (lead, token and lag frames).
    media : TokenMedia
        The token's decoded frames and audio.
    model_path : pathlib.Path or None, optional
        The AV-HMM file (synthetic-from-audio condition).
    head : str, optional
        The head to render (synthetic conditions, still audio-only screen).
    info : dict, optional
        Per-condition notes for the manifest, filled in by the condition functions.
    degrade : str
        A deliberately broken synthesis (:mod:`perceptual.degrade`), empty for none.

    """

    protocol: Protocol
    plan: TokenPlan
    media: TokenMedia
    model_path: Path | None = None
    head: str = ""
    degrade: str = ""  # a deliberately broken synthesis (perceptual.degrade), "" for none
    info: dict[str, Any] = field(default_factory=dict)  # per-condition notes for the manifest

    @property
    def size(self) -> tuple[int, int]:
        return self.protocol.output.width, self.protocol.output.height

    def hold(self, frames: np.ndarray) -> np.ndarray:
        """Extend the token's frames over the noise lead and lag (first/last frame held)."""
        n = self.plan.token_frames
        if frames.shape[0] != n:
            idx = np.minimum(np.arange(n), frames.shape[0] - 1)
            frames = frames[idx]
        lead = np.repeat(frames[:1], self.plan.lead_frames, axis=0)
        lag = np.repeat(frames[-1:], self.plan.lag_frames, axis=0)
        return np.concatenate([lead, frames, lag])


def frames_audio_only(ctx: TokenContext) -> np.ndarray:
    """A blank frame of the background colour, or the still neutral head, for the whole clip.

    Parameters
    ----------
    ctx : TokenContext
        The token and the protocol.

    Returns
    -------
    numpy.ndarray, shape (n_frames, height, width, 3)
        uint8 RGB frames covering the whole clip (lead, token and lag).
    """
    w, h = ctx.size
    if ctx.protocol.audio_only_show == "still_head":
        from perceptual._synthesis import still_head_frame

        frame = still_head_frame(ctx)
    else:
        frame = np.empty((h, w, 3), np.uint8)
        frame[:] = np.asarray(ctx.protocol.output.background, np.uint8)
    return np.repeat(frame[None], ctx.plan.n_frames, axis=0)


def frames_natural(ctx: TokenContext) -> np.ndarray:
    """The original video, cut to a stable face box and scaled to the output size.

    Parameters
    ----------
    ctx : TokenContext
        The token and the protocol.

    Returns
    -------
    numpy.ndarray, shape (n_frames, height, width, 3)
        uint8 RGB frames covering the whole clip (lead, token and lag).
    """
    from perceptual.facecrop import crop_frames, stable_face_box

    w, h = ctx.size
    box = stable_face_box(ctx.media.frames, aspect=w / h, margin=ctx.protocol.output.face_margin)
    ctx.info["natural"] = {"face_box": box.as_list(), "face_detected": box.detected}
    return ctx.hold(crop_frames(ctx.media.frames, box, size=(w, h)))


def frames_synthetic_audio(ctx: TokenContext) -> np.ndarray:
    """The head animated by HMM inversion of the clean token audio.

    Parameters
    ----------
    ctx : TokenContext
        The token and the protocol.

    Returns
    -------
    numpy.ndarray, shape (n_frames, height, width, 3)
        uint8 RGB frames covering the whole clip (lead, token and lag).
    """
    from perceptual._synthesis import synthetic_from_audio

    return ctx.hold(synthetic_from_audio(ctx))


def frames_synthetic_true(ctx: TokenContext) -> np.ndarray:
    """The head animated by the mouth parameters tracked on the original video.

    Parameters
    ----------
    ctx : TokenContext
        The token and the protocol.

    Returns
    -------
    numpy.ndarray, shape (n_frames, height, width, 3)
        uint8 RGB frames covering the whole clip (lead, token and lag).
    """
    from perceptual._synthesis import synthetic_from_tracking

    return ctx.hold(synthetic_from_tracking(ctx))


CONDITION_FRAMES: dict[str, Callable[[TokenContext], np.ndarray]] = {
    "audio_only": frames_audio_only,
    "natural": frames_natural,
    "synthetic_audio": frames_synthetic_audio,
    "synthetic_true": frames_synthetic_true,
}
