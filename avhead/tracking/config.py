"""The tracker's parameters, validated when a :class:`TrackerConfig` is made."""

from __future__ import annotations

from dataclasses import dataclass, fields

from avhead.candide import MOUTH_UNITS
from avhead.errors import TrackerConfigError
from avhead.tracking.appearance import ROBUST_LOSSES
from avhead.validation import check_int, check_number, check_option

__all__ = ["TrackerConfig", "CHANNELS"]

#: Texture channels: luminance only, or luminance and lip redness (CIE a*).
CHANNELS = ("gray", "gray+redness")


@dataclass(frozen=True)
class TrackerConfig:
    """Parameters of the appearance-based Candide-3 tracker (see docs/tracking.md).

    The optimisation is Levenberg-Marquardt with IRLS weights.

    Parameters
    ----------
    units : tuple of str
        Animation units in the state, after the pose (default the four mouth units AUV0,
        AUV11, AUV2, AUV14).
    texture_width : int
        Width in pixels of the shape-free reference texture (its height follows the mesh's
        aspect), in [16, 512]; default 64.
    texture_top : float or None
        Only the triangles at or below this Candide-3 height are in the texture (0.4:
        eyebrows and below, no forehead or hair; None: the whole mesh).
    channels : {"gray", "gray+redness"}
        Texture channels.
    smoothing : float
        Gaussian blur (σ, frame pixels) before sampling.
    max_iterations : int
        Optimisation iterations per frame, in [1, 200].
    tolerance : float
        Stop when no vertex moves more than this many pixels.
    loss : {"huber", "geman-mcclure", "none"}
        Robust loss of the texture residuals.
    loss_scale : float
        Scale of the loss, in standard deviations.
    unit_prior : float
        Standard deviation of a zero-mean Gaussian prior on each unit value.
    unit_bounds : tuple of float
        ``(low, high)``: every unit is kept in this range.
    learning_rate : float
        Forgetting rate of the appearance model's recursive mean/variance.
    variance_init : float
        Initial pixel variance, in units of the normalised texture.
    variance_floor : float
        Lower bound of the pixel variances, in units of the normalised texture.
    fit_shape : bool
        Fit the mouth shape units to the first frame.
    min_face : float
        Smallest face, as a fraction of the frame's shorter side.
    init_frames : int
        How many leading frames :func:`~avhead.tracking.track_video` searches for a face.
    lost_residual : float
        A frame whose texture RMS error exceeds this is lost.
    max_rotation : float
        Largest plausible rotation, in radians.
    scale_range : tuple of float
        Plausible scales, relative to the initial scale.
    reinitialise : bool
        Re-detect the face after a loss.
    working_scale : float or None
        The face size, in pixels per Candide-3 unit, at which the tracker works (GRID's is
        about 78, where it is validated): a video whose face is larger is reduced (by
        libswscale while decoding) until the face has this size, tracked there, and the pose
        reported in the video's own pixels. Frames are only reduced when that makes them
        smaller than 0.8 times; None tracks every video at its own resolution. Default 80.
    skip_loop_filter : bool
        When frames are reduced at least 2 times, skip the decoder's deblocking filter (faster;
        its effect is gone after the reduction).

    Raises
    ------
    TrackerConfigError
        If a field has the wrong type or is out of range.
    """

    units: tuple[str, ...] = MOUTH_UNITS
    texture_width: int = 64
    texture_top: float | None = 0.4
    channels: str = "gray"
    smoothing: float = 1.0
    max_iterations: int = 12
    tolerance: float = 0.02
    loss: str = "huber"
    loss_scale: float = 2.0
    unit_prior: float = 1.0
    unit_bounds: tuple[float, float] = (-1.0, 2.0)
    learning_rate: float = 0.05
    variance_init: float = 0.04
    variance_floor: float = 0.0025
    fit_shape: bool = True
    min_face: float = 0.2
    init_frames: int = 25
    lost_residual: float = 0.8
    max_rotation: float = 0.7
    scale_range: tuple[float, float] = (0.5, 2.0)
    reinitialise: bool = True
    working_scale: float | None = 80.0
    skip_loop_filter: bool = True

    def __post_init__(self) -> None:
        units = self.units
        if isinstance(units, str) or not all(isinstance(u, str) and u for u in units):
            raise TrackerConfigError(
                f"TrackerConfig.units must be a sequence of animation-unit names, got {units!r}"
            )
        object.__setattr__(self, "units", tuple(units))
        if len(set(self.units)) != len(self.units):
            raise TrackerConfigError(f"TrackerConfig.units has duplicates: {self.units}")
        check_option("TrackerConfig.channels", self.channels, CHANNELS, error=TrackerConfigError)
        check_option("TrackerConfig.loss", self.loss, ROBUST_LOSSES, error=TrackerConfigError)
        ints = {"texture_width": (16, 512), "max_iterations": (1, 200), "init_frames": (1, 10000)}
        for name, (lo, hi) in ints.items():
            check_int(
                f"TrackerConfig.{name}",
                getattr(self, name),
                minimum=lo,
                maximum=hi,
                error=TrackerConfigError,
            )
        positive = {
            "tolerance": None,
            "loss_scale": None,
            "unit_prior": None,
            "learning_rate": 1.0,
            "variance_init": None,
            "variance_floor": None,
            "min_face": None,
            "lost_residual": None,
            "max_rotation": None,
        }
        for name, maximum in positive.items():
            check_number(
                f"TrackerConfig.{name}",
                getattr(self, name),
                above=0,
                maximum=maximum,
                below=1 if name == "min_face" else None,
                error=TrackerConfigError,
            )
        if self.texture_top is not None:
            check_number(
                "TrackerConfig.texture_top (a Candide-3 height, or None)",
                self.texture_top,
                above=-0.8,
                finite=False,
                error=TrackerConfigError,
            )
        check_number(
            "TrackerConfig.smoothing (pixels)",
            self.smoothing,
            minimum=0,
            maximum=10,
            error=TrackerConfigError,
        )
        for name in ("unit_bounds", "scale_range"):
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise TrackerConfigError(
                    f"TrackerConfig.{name} must be a pair (low, high), got {value!r}"
                ) from None
            if not lo < hi:
                raise TrackerConfigError(
                    f"TrackerConfig.{name} must have low < high, got {value!r}"
                )
            object.__setattr__(self, name, (lo, hi))
        if self.working_scale is not None:
            check_number(
                "TrackerConfig.working_scale (a face size in pixels per Candide-3 unit, or None)",
                self.working_scale,
                minimum=20,
                maximum=1000,
                error=TrackerConfigError,
            )
        if not isinstance(self.skip_loop_filter, bool):
            raise TrackerConfigError(
                f"TrackerConfig.skip_loop_filter must be true or false, got "
                f"{self.skip_loop_filter!r}"
            )
        check_number(
            "TrackerConfig.scale_range low",
            self.scale_range[0],
            above=0,
            error=TrackerConfigError,
        )

    def to_dict(self) -> dict:
        """The parameters as plain Python values (for JSON provenance records)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out
