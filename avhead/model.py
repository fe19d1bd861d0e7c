"""The speech-to-visual model bundle: AV-HMM + feature configuration + standardisations.

A :class:`SpeechModel` is everything needed to turn a waveform into visual parameters:

    model = load_model("talker.avhmm")
    visual = model.visual_from_audio(y, sample_rate=sr, fps=25)   # (n_frames, n_visual)

File format (``.avhmm``): an ``.npz`` archive (no pickles) whose ``header`` entry is JSON with
``format = "avhead-model"``, ``version = 1``, the HMM's covariance type, the feature
configuration, both standardisations, the visual parameter names, the training frame rate
and free-form training metadata; the arrays ``hmm_startprob``, ``hmm_transmat``,
``hmm_weights``, ``hmm_means`` and ``hmm_covars`` hold the AV-HMM over standardised
``[audio; visual]`` features. Writes are atomic.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avhead._npzfile import read_npz, write_npz
from avhead.conversion import METHODS, Conversion
from avhead.errors import ConfigError, ModelError
from avhead.features import FeatureConfig, Standardization, audio_features
from avhead.hmm.params import HMMParams

__all__ = ["SpeechModel", "load_model", "METHODS", "MODEL_FORMAT", "MODEL_VERSION", "SUFFIX"]

_log = logging.getLogger(__name__)
MODEL_FORMAT = "avhead-model"
MODEL_VERSION = 1
SUFFIX = ".avhmm"


@dataclass(frozen=True, eq=False)
class SpeechModel:
    """A trained speech-to-visual model.

    Parameters
    ----------
    hmm : HMMParams
        The AV-HMM over standardised features, audio first (``n_audio`` then ``n_visual``).
    feature_config : FeatureConfig
        How the audio features were computed.
    audio_standardization, visual_standardization : Standardization
        Training-set statistics mapping features to the HMM's units.
    visual_names : tuple of str
        Names of the visual parameters, in order (e.g. AUV0, AUV11, AUV2, AUV14).
    fps : float
        Frame rate of the training data (the HMM's dynamics are per frame at this rate).
    metadata : dict
        JSON-compatible training information (corpus, sizes, EM history, versions...).

    Raises
    ------
    ModelError
        If the feature counts of the HMM, the standardisations and the names disagree, or
        ``fps`` is not a positive number.
    """

    hmm: HMMParams
    feature_config: FeatureConfig
    audio_standardization: Standardization
    visual_standardization: Standardization
    visual_names: tuple[str, ...]
    fps: float
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "visual_names", tuple(str(n) for n in self.visual_names))
        n_audio, n_visual = self.feature_config.n_audio, len(self.visual_names)
        if n_visual == 0:
            raise ModelError("a speech model needs at least one visual parameter name")
        if self.hmm.n_features != n_audio + n_visual:
            raise ModelError(
                f"the AV-HMM has {self.hmm.n_features} features, expected {n_audio} audio "
                f"(feature configuration) + {n_visual} visual ({', '.join(self.visual_names)})"
            )
        for name, std, n in (
            ("audio", self.audio_standardization, n_audio),
            ("visual", self.visual_standardization, n_visual),
        ):
            if std.n_dims != n:
                raise ModelError(
                    f"the {name} standardisation has {std.n_dims} dimensions, expected {n}"
                )
        if not (isinstance(self.fps, int | float) and np.isfinite(self.fps) and self.fps > 0):
            raise ModelError(f"fps must be a positive number, got {self.fps!r}")

    @property
    def n_audio(self) -> int:
        return self.feature_config.n_audio

    @property
    def n_visual(self) -> int:
        return len(self.visual_names)

    # -- conversion -----------------------------------------------------------------------
    def visual_from_features(
        self,
        o_a: np.ndarray,
        *,
        conversion: Conversion | None = None,
        start: np.ndarray | None = None,
    ) -> np.ndarray:
        """Visual parameters (original units) from *unstandardised* audio features.

        Parameters
        ----------
        o_a : ndarray, shape (n_frames, n_audio)
            As :func:`avhead.features.audio_features` computes them with ``feature_config``.
        conversion : Conversion, optional
            Estimator and its settings; default ``Conversion()`` (HMMI from the conditional
            mean, 30 iterations, no smoothing).
        start : ndarray, shape (n_frames, n_visual), optional
            HMMI's starting sequence in original units (instead of ``conversion.init``).

        Returns
        -------
        ndarray, shape (n_frames, n_visual)
        """
        from avhead.hmm.inversion import (
            invert_visual,
            mmse_visual,
            smooth_trajectory,
            viterbi_visual,
        )

        conversion = Conversion() if conversion is None else conversion
        if not isinstance(conversion, Conversion):
            raise ConfigError(f"conversion must be a Conversion, got {type(conversion).__name__}")
        x_a = self.audio_standardization.apply(o_a)
        if x_a.ndim != 2:
            raise ConfigError(f"expected audio features of shape (n_frames, {self.n_audio})")
        if conversion.method == "hmmi":
            init = conversion.init if start is None else self.visual_standardization.apply(start)
            x_v = invert_visual(
                x_a,
                self.hmm,
                n_visual=self.n_visual,
                init=init,
                n_iter=conversion.n_iter,
                tol=conversion.tol,
                random_state=conversion.random_state,
            )
        elif conversion.method == "mmse":
            x_v = mmse_visual(x_a, self.hmm, n_visual=self.n_visual)
        else:
            x_v = viterbi_visual(x_a, self.hmm, n_visual=self.n_visual)
        if conversion.smoothing:
            x_v = smooth_trajectory(x_v, sigma=conversion.smoothing)
        return self.visual_standardization.invert(x_v)

    def visual_from_audio(
        self,
        waveform: np.ndarray,
        *,
        sample_rate: float,
        fps: float | None = None,
        n_frames: int | None = None,
        conversion: Conversion | None = None,
    ) -> np.ndarray:
        """Visual parameters for every video frame of a waveform, in original units.

        Parameters
        ----------
        waveform : ndarray, shape (n_samples,)
            Mono speech; sample 0 is the start of video frame 0.
        sample_rate : float
            Its sample rate (resampled to the feature rate as needed).
        fps : float, optional
            Video frame rate of the output; default the training rate :attr:`fps`. Another
            rate works (features are frame-synchronous at any rate) but the HMM's dynamics
            were learned per frame at :attr:`fps`.
        n_frames : int, optional
            Number of frames; default the whole frames the waveform spans.
        conversion : Conversion, optional
            See :meth:`visual_from_features`.

        Returns
        -------
        ndarray, shape (n_frames, n_visual)
        """
        fps = self.fps if fps is None else fps
        if isinstance(fps, int | float) and fps > 0 and abs(fps - self.fps) > 0.01 * self.fps:
            _log.warning(
                "converting at %.3g fps with a model trained at %.3g fps: its dynamics are "
                "per frame at the training rate",
                fps,
                self.fps,
            )
        o_a = audio_features(
            waveform, sr=sample_rate, fps=fps, n_frames=n_frames, config=self.feature_config
        )
        return self.visual_from_features(o_a, conversion=conversion)

    # -- storage --------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the model atomically to ``path`` (``.avhmm`` appended if missing)."""
        path = Path(path)
        if path.suffix != SUFFIX:
            path = path.with_name(path.name + SUFFIX)
        from avhead import __version__

        header = {
            "covariance_type": self.hmm.covariance_type,
            "feature_config": self.feature_config.to_dict(),
            "audio_standardization": self.audio_standardization.to_dict(),
            "visual_standardization": self.visual_standardization.to_dict(),
            "visual_names": list(self.visual_names),
            "fps": float(self.fps),
            "metadata": self.metadata,
            "avhead_version": __version__,
        }
        try:
            write_npz(
                path,
                fmt=MODEL_FORMAT,
                version=MODEL_VERSION,
                header=header,
                arrays=self.hmm.to_arrays("hmm_"),
            )
        except (TypeError, ValueError) as exc:
            raise ModelError(
                f"cannot save the model to {path}: metadata is not JSON ({exc})"
            ) from exc
        return path

    @classmethod
    def load(cls, path: str | Path) -> SpeechModel:
        """Read a model file; :class:`ModelError` names the file and what is wrong."""
        header, arrays = read_npz(
            path, fmt=MODEL_FORMAT, version=MODEL_VERSION, error=ModelError, what="avhead model"
        )
        hmm = HMMParams.from_arrays(
            arrays, str(header.get("covariance_type")), prefix="hmm_", where=str(path)
        )
        try:
            return cls(
                hmm=hmm,
                feature_config=FeatureConfig.from_dict(header["feature_config"]),
                audio_standardization=Standardization.from_dict(header["audio_standardization"]),
                visual_standardization=Standardization.from_dict(header["visual_standardization"]),
                visual_names=tuple(header["visual_names"]),
                fps=header["fps"],
                metadata=dict(header.get("metadata") or {}),
            )
        except KeyError as exc:
            raise ModelError(f"{path}: the model header lacks the field {exc}") from exc
        except (ConfigError, ModelError, TypeError, ValueError) as exc:
            raise ModelError(f"{path}: inconsistent model file ({exc})") from exc


def load_model(path: str | Path) -> SpeechModel:
    """Load a :class:`SpeechModel` from an ``.avhmm`` file.

    Parameters
    ----------
    path : str or Path
        The model file.

    Returns
    -------
    SpeechModel
        The model.

    Raises
    ------
    ModelError
        If the file cannot be read, is not an avhead model of a supported version, or is
        inconsistent.
    """
    return SpeechModel.load(path)
