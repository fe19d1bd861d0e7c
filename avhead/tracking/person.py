"""A person model: the shape parameters and neutral texture learned when a track starts.

Tracking every clip of one speaker with the same :class:`PersonModel` (from one clip whose
first frame is neutral) makes the animation-unit values comparable across clips: the same
mesh shape and the same neutral reference, instead of a fresh shape fit and a fresh "this frame
is neutral" assumption per clip. It also lets a clip start on a non-neutral frame: the mouth
units of the first frame are then fitted instead of assumed zero.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avhead._atomic import atomic_path
from avhead.errors import TrackingError

__all__ = ["PersonModel", "PERSON_FORMAT", "PERSON_VERSION"]

PERSON_FORMAT = "avhead-person"
PERSON_VERSION = 1


@dataclass(frozen=True, eq=False)
class PersonModel:
    """Shape parameters σ and the neutral shape-free texture of one person.

    ``texture`` is the normalised texture (as the tracker's appearance mean), for the reference
    texture of ``texture_width``, ``texture_top`` and ``channels`` of the tracker configuration
    it was made with; a tracker configured otherwise cannot use it.

    Parameters
    ----------
    shape_params : ndarray, shape (n_shape_units,)
        Candide-3 shape parameters σ.
    texture : ndarray
        The neutral normalised shape-free texture.
    texture_width : int
        Width of the reference texture, in pixels.
    channels : str
        Texture channels (``"gray"`` or ``"gray+redness"``).
    texture_top : float or None
        Top of the texture's part of the mesh (None: the whole mesh).
    source : str
        Where the model was made from.
    """

    shape_params: np.ndarray
    texture: np.ndarray
    texture_width: int
    channels: str
    texture_top: float | None = None
    source: str = ""

    def save(self, path: str | Path) -> None:
        """Write an ``.npz`` file (atomically)."""
        with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                format=np.array(PERSON_FORMAT),
                version=np.array(PERSON_VERSION),
                shape_params=np.asarray(self.shape_params, dtype=np.float64),
                texture=np.asarray(self.texture, dtype=np.float32),
                texture_width=np.array(self.texture_width),
                channels=np.array(self.channels),
                texture_top=np.array(np.nan if self.texture_top is None else self.texture_top),
                source=np.array(self.source),
            )

    @classmethod
    def load(cls, path: str | Path) -> PersonModel:
        """Read a file written by :meth:`save`."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                data = {k: npz[k] for k in npz.files}
        except (OSError, ValueError, EOFError) as exc:
            raise TrackingError(f"cannot read person model {path}: {exc}") from exc
        if str(data.get("format", "")) != PERSON_FORMAT:
            raise TrackingError(
                f"{path}: expected a person model (format {PERSON_FORMAT!r}), found "
                f"{str(data.get('format', 'no format field'))!r}"
            )
        if int(data.get("version", -1)) != PERSON_VERSION:
            raise TrackingError(
                f"{path}: expected person model version {PERSON_VERSION}, found "
                f"{int(data.get('version', -1))}"
            )
        return cls(
            shape_params=np.asarray(data["shape_params"], dtype=np.float64),
            texture=np.asarray(data["texture"], dtype=np.float64),
            texture_width=int(data["texture_width"]),
            channels=str(data["channels"]),
            texture_top=None if np.isnan(top := float(data["texture_top"])) else top,
            source=str(data.get("source", "")),
        )
