"""How speech is turned into visual parameters: the conversion settings as one object.

A :class:`Conversion` names the estimator (HMM inversion, the paper's eq. 3, or one of the two
baselines), HMMI's start and iteration limits, and an optional smoothing of the estimate. It is
what :meth:`avhead.model.SpeechModel.visual_from_audio`, the model evaluation and the stimulus
generator take, and what ``avhead invert``, ``evaluate``, ``check`` and ``report model`` fill from
one option group (:func:`avhead.cli.options.add_conversion_options`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields

from avhead.errors import ConfigError
from avhead.validation import check_int, check_number, check_option

__all__ = ["Conversion", "METHODS", "INIT_METHODS"]

#: audio-to-visual conversions: HMM inversion (eq. 3), MMSE, Viterbi mapping
METHODS = ("hmmi", "mmse", "viterbi")
#: HMMI's starting sequence: the audio-only conditional mean, or random (the paper's)
INIT_METHODS = ("conditional", "random")


@dataclass(frozen=True)
class Conversion:
    """Settings of the audio-to-visual conversion.

    Parameters
    ----------
    method : {"hmmi", "mmse", "viterbi"}
        HMM inversion (the paper's), the MMSE conditional expectation, or the Viterbi mapping.
    init : {"conditional", "random"}
        HMMI's starting sequence (ignored by the baselines).
    n_iter : int
        HMMI's iteration limit (>= 1).
    tol : float
        HMMI's tolerance: the largest change of a visual parameter, in standard deviations.
    random_state : int
        Seed of the random HMMI start.
    smoothing : float
        Standard deviation (frames) of a Gaussian smoothing of the estimate along time
        (:func:`avhead.hmm.inversion.smooth_trajectory`); 0 is none, the paper's method.
    """

    method: str = "hmmi"
    init: str = "conditional"
    n_iter: int = 30
    tol: float = 1e-3
    random_state: int = 0
    smoothing: float = 0.0

    def __post_init__(self) -> None:
        check_option("method", self.method, METHODS)
        check_option("init", self.init, INIT_METHODS)
        check_int("n_iter", self.n_iter, minimum=1)
        check_number("tol", self.tol, minimum=0)
        check_number("smoothing (frames)", self.smoothing, minimum=0)
        check_int("random_state", self.random_state)

    def to_dict(self) -> dict:
        """JSON-compatible form (for baselines, manifests and results)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping, *, where: str = "conversion") -> Conversion:
        """The inverse of :meth:`to_dict`; unknown keys are an error naming ``where``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(
                f"{where}: unknown conversion settings {unknown}; known: {sorted(known)}"
            )
        return cls(**dict(data))
