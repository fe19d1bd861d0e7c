"""Training a :class:`~avhead.model.SpeechModel` from a corpus (its ``train`` split).

For every utterance the audio is turned into frame-synchronous features at the corpus frame
rate (exactly ``n_frames`` of them, the length of its visual track), the features of all
training utterances are standardised with their pooled statistics, and the AV-HMM is fitted
to the sequences ``[standardised audio; standardised visual]``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from avhead._progress import progress
from avhead.corpus.format import Corpus, Utterance
from avhead.errors import ConfigError, CorpusError
from avhead.features import FeatureConfig, Standardization, audio_features
from avhead.hmm import AVHMM
from avhead.model import SpeechModel
from avhead.validation import check_int, check_number, check_option

__all__ = [
    "TrainingSettings",
    "UtteranceFeatures",
    "utterance_features",
    "corpus_features",
    "visual_columns",
    "train_model",
    "fit_speech_model",
    "DEFAULT_COVARIANCE_FLOOR",
]

_log = logging.getLogger(__name__)

#: Default covariance floor of speech-model training, relative to the data variance of each
#: feature (eigenvalues in standardised coordinates). Chosen by cross-validation on the GRID s1
#: training split (``benchmarks/paper_tuning.py``, ``docs/model_quality.md``): with the generic
#: 1e-3 of :class:`avhead.hmm.AVHMM` the paper's N = 28, M = 5, t_c = 3 full-covariance model
#: over-fits 15,000 frames (CV ACC 0.33); with 1.0 it reaches 0.83.
DEFAULT_COVARIANCE_FLOOR = 1.0


@dataclass(frozen=True)
class TrainingSettings:
    """How the AV-HMM of a speech model is trained (everything but the data and the features).

    Parameters
    ----------
    n_states, n_mixtures : int
        N and M of the AV-HMM (>= 1).
    covariance : {"full", "diag"}
    n_iter : int
        Maximum EM iterations (>= 1).
    tol : float
        Stop when the relative log-likelihood change is below this (>= 0; 0 runs every
        iteration).
    covariance_floor : float
        Eigenvalue floor relative to the data variance (> 0); defaults to
        :data:`DEFAULT_COVARIANCE_FLOOR` (1.0), not the estimator's generic 1e-3: on a corpus of
        minutes of speech a full-covariance model with 77 audio dimensions otherwise over-fits.
    transition_floor : float
        Lower bound of initial and transition probabilities (in [0, 1)).
    random_state : int
        Seed of the k-means start.
    """

    n_states: int = 28
    n_mixtures: int = 5
    covariance: str = "full"
    n_iter: int = 30
    tol: float = 1e-4
    covariance_floor: float = DEFAULT_COVARIANCE_FLOOR
    transition_floor: float = 1e-5
    random_state: int = 0

    def __post_init__(self) -> None:
        for name in ("n_states", "n_mixtures", "n_iter"):
            check_int(name, getattr(self, name), minimum=1)
        check_option("covariance", self.covariance, ("full", "diag"))
        check_number("tol", self.tol, minimum=0)
        check_number("covariance_floor", self.covariance_floor, above=0)
        check_number("transition_floor", self.transition_floor, minimum=0, below=1)
        check_int("random_state", self.random_state)

    def to_dict(self) -> dict:
        """JSON-compatible form (stored in the model's metadata)."""
        return asdict(self)

    def estimator(self, *, verbose: bool = False) -> AVHMM:
        """The unfitted :class:`avhead.hmm.AVHMM` these settings describe."""
        return AVHMM(
            self.n_states,
            self.n_mixtures,
            self.covariance,
            n_iter=self.n_iter,
            tol=self.tol,
            covariance_floor=self.covariance_floor,
            transition_floor=self.transition_floor,
            random_state=self.random_state,
            verbose=verbose,
        )


@dataclass(frozen=True, eq=False)
class UtteranceFeatures:
    """Unstandardised audio features and visual parameters of one utterance.

    Parameters
    ----------
    id : str
        The utterance id.
    audio : ndarray, shape (n_frames, n_audio)
        Audio features (:func:`avhead.features.audio_features`).
    visual : ndarray, shape (n_frames, n_visual)
        Visual parameters, one row per video frame.
    """

    id: str
    audio: np.ndarray  # (n_frames, n_audio)
    visual: np.ndarray  # (n_frames, n_visual)


def visual_columns(corpus: Corpus, names: Sequence[str]) -> list[int]:
    """Column indices of ``names`` in the corpus's visual arrays.

    Parameters
    ----------
    corpus : Corpus
        The corpus.
    names : sequence of str
        Visual parameter names.

    Returns
    -------
    list of int
        The index of each name in ``corpus.visual_names``.

    Raises
    ------
    CorpusError
        If the corpus lacks some of the names.
    """
    missing = [n for n in names if n not in corpus.visual_names]
    if missing:
        raise CorpusError(
            f"corpus {corpus.root} has visual parameters {list(corpus.visual_names)}, "
            f"the model needs {list(names)} (missing {missing})"
        )
    return [corpus.visual_names.index(n) for n in names]


def utterance_features(
    utt: Utterance, *, config: FeatureConfig, columns: Sequence[int] | None = None
) -> UtteranceFeatures:
    """Audio features (``n_frames`` of them) and visual parameters of one utterance.

    Parameters
    ----------
    utt : Utterance
        The corpus utterance.
    config : FeatureConfig
        Audio feature configuration.
    columns : sequence of int, optional
        Visual columns to keep (see :func:`visual_columns`); default all.

    Returns
    -------
    UtteranceFeatures
        The unstandardised features.

    Raises
    ------
    CorpusError
        If the visual parameters hold NaN or infinite values (or the utterance's files cannot
        be read).
    """
    y, sr = utt.load_audio()
    _check_duration(utt, y.shape[0] / sr)
    audio = audio_features(y, sr=sr, fps=utt.fps, n_frames=utt.n_frames, config=config)
    visual = utt.load_visual().visual
    if columns is not None:
        visual = visual[:, list(columns)]
    if not np.all(np.isfinite(visual)):
        raise CorpusError(f"utterance {utt.id!r}: visual parameters hold NaN or infinite values")
    return UtteranceFeatures(utt.id, audio, visual)


def _check_duration(utt: Utterance, audio_s: float) -> None:
    """Refuse an utterance whose frames, at the manifest's fps, do not span its audio."""
    video_s = utt.n_frames / utt.fps
    if abs(video_s - audio_s) > max(2.0 / utt.fps, 0.1 * max(video_s, audio_s)):
        raise CorpusError(
            f"utterance {utt.id!r}: {utt.n_frames} frames at the manifest's {utt.fps:g} fps "
            f"last {video_s:.2f} s, but its audio lasts {audio_s:.2f} s: the corpus fps does "
            "not match its recordings"
        )


def _check_not_constant(visual: np.ndarray, visual_names: Sequence[str]) -> None:
    """Refuse visual parameters that never change (nothing to learn; NaN scores later)."""
    spread = np.ptp(visual, axis=0) if len(visual) else np.zeros(len(visual_names))
    still = [name for name, s in zip(visual_names, spread, strict=True) if not s > 0]
    if still:
        raise CorpusError(
            f"visual parameter(s) {', '.join(still)} are constant over every training frame: "
            "the model cannot learn them and AMSE / ACC would be undefined (was the face "
            "tracked? check the corpus with 'avhead corpus info')"
        )


def corpus_features(
    corpus: Corpus, *, split: str | None, config: FeatureConfig, verbose: bool = False
) -> list[UtteranceFeatures]:
    """Features of every utterance of a split (with a progress bar if ``verbose``).

    Parameters
    ----------
    corpus : Corpus
        The corpus.
    split : str or None
        The split (e.g. ``"train"``); None for every utterance.
    config : FeatureConfig
        Audio feature configuration.
    verbose : bool
        Show a progress bar.

    Returns
    -------
    list of UtteranceFeatures
        One entry per utterance of the split, in corpus order.
    """
    utts = corpus.split(split)
    if verbose:
        utts = progress(utts, desc=f"features ({split or 'all'})", unit="utt")
    return [utterance_features(u, config=config) for u in utts]


def train_model(
    corpus: Corpus | str | Path,
    *,
    settings: TrainingSettings | None = None,
    config: FeatureConfig | None = None,
    split: str = "train",
    verbose: bool = False,
) -> SpeechModel:
    """Train a speech-to-visual model on a corpus split.

    Parameters
    ----------
    corpus : Corpus or path
        The corpus, or its folder (opened with :meth:`Corpus.open`).
    settings : TrainingSettings, optional
        N, M, covariance type, EM limits, floors and seed (default ``TrainingSettings()``: the
        paper's N = 28, M = 5, full covariances).
    config : FeatureConfig, optional
        Audio feature configuration (default ``FeatureConfig()``: 11 MFCCs, context ±3).
    split : str
        The corpus split to train on.
    verbose : bool
        Progress bars (features, EM iterations).

    Returns
    -------
    SpeechModel
        The trained model (standardisations, AV-HMM and training metadata).

    Raises
    ------
    ConfigError
        If ``settings`` or ``config`` has the wrong type.
    CorpusError
        If the split has no utterances or its data are invalid.
    """
    settings = _settings(settings)
    if not isinstance(corpus, Corpus):
        corpus = Corpus.open(corpus)
    config = FeatureConfig() if config is None else config
    if not isinstance(config, FeatureConfig):
        raise ConfigError(f"config must be a FeatureConfig, got {type(config).__name__}")
    tic = time.perf_counter()
    feats = corpus_features(corpus, split=split, config=config, verbose=verbose)
    return fit_speech_model(
        feats,
        config=config,
        visual_names=corpus.visual_names,
        fps=corpus.fps,
        settings=settings,
        verbose=verbose,
        metadata={
            "corpus": str(corpus.root),
            "corpus_source": corpus.meta.get("source", {}),
            "split": split,
        },
        started=tic,
    )


def _settings(settings) -> TrainingSettings:
    settings = TrainingSettings() if settings is None else settings
    if not isinstance(settings, TrainingSettings):
        raise ConfigError(f"settings must be TrainingSettings, got {type(settings).__name__}")
    return settings


def fit_speech_model(
    feats: Sequence[UtteranceFeatures],
    *,
    config: FeatureConfig,
    visual_names: Sequence[str],
    fps: float,
    settings: TrainingSettings | None = None,
    verbose: bool = False,
    metadata: dict | None = None,
    started: float | None = None,
) -> SpeechModel:
    """Fit a speech-to-visual model to already computed features (see :func:`train_model`).

    Experiments that train many models on the same utterances compute the features once
    (:func:`corpus_features` or :func:`utterance_features`) and call this.

    Parameters
    ----------
    feats : sequence of UtteranceFeatures
        Unstandardised audio features (computed with ``config``) and visual parameters
        (columns ``visual_names``), one entry per training utterance.
    config : FeatureConfig
        The configuration the audio features were computed with (stored in the model).
    visual_names : sequence of str
        Names of the visual columns.
    fps : float
        Frame rate of the features.
    settings : TrainingSettings, optional
        As for :func:`train_model`.
    verbose : bool
        A progress bar over EM iterations.
    metadata : dict, optional
        Extra JSON-compatible training information stored in the model.
    started : float, optional
        ``time.perf_counter()`` at the start of the work (for the recorded training time).

    Returns
    -------
    SpeechModel
        The trained model.

    Raises
    ------
    ConfigError
        If ``settings`` or ``config`` has the wrong type or the features' shapes do not match
        ``config`` and ``visual_names``.
    CorpusError
        If ``feats`` is empty or the visual parameters hold NaN or infinite values.
    """
    tic = time.perf_counter() if started is None else started
    settings = _settings(settings)
    if not isinstance(config, FeatureConfig):
        raise ConfigError(f"config must be a FeatureConfig, got {type(config).__name__}")
    feats = list(feats)
    if not feats:
        raise CorpusError("no training utterances: expected at least one")
    visual_names = tuple(str(n) for n in visual_names)
    for f in feats:
        if f.audio.ndim != 2 or f.audio.shape[1] != config.n_audio:
            raise ConfigError(
                f"utterance {f.id!r}: expected audio features of shape (n_frames, "
                f"{config.n_audio}) for the feature configuration, got {f.audio.shape}"
            )
        if f.visual.shape != (len(f.audio), len(visual_names)):
            raise ConfigError(
                f"utterance {f.id!r}: expected visual parameters of shape "
                f"({len(f.audio)}, {len(visual_names)}), got {f.visual.shape}"
            )
    audio = np.concatenate([f.audio for f in feats])
    visual = np.concatenate([f.visual for f in feats])
    lengths = np.array([len(f.audio) for f in feats])
    if not np.all(np.isfinite(visual)):
        raise CorpusError("training visual parameters hold NaN or infinite values")
    _check_not_constant(visual, visual_names)
    audio_std = Standardization.fit(audio)
    visual_std = Standardization.fit(visual)
    X = np.hstack([audio_std.apply(audio), visual_std.apply(visual)])
    _log.info(
        "training on %d utterances, %d frames, %d features (%d audio + %d visual)",
        len(feats),
        len(X),
        X.shape[1],
        audio.shape[1],
        visual.shape[1],
    )
    hmm = settings.estimator(verbose=verbose).fit(X, lengths)
    meta = dict(metadata or {})
    meta.update(
        {
            "utterances": [f.id for f in feats],
            "n_frames": len(X),
            **{k: v for k, v in settings.to_dict().items() if k not in ("n_iter", "tol")},
            "random_state": str(settings.random_state),
            "em": hmm.monitor_.to_dict(),
            "train_log_likelihood_per_frame": hmm.monitor_.history[-1] / len(X),
            "seconds": round(time.perf_counter() - tic, 3),
        }
    )
    return SpeechModel(
        hmm=hmm.params_,
        feature_config=config,
        audio_standardization=audio_std,
        visual_standardization=visual_std,
        visual_names=visual_names,
        fps=fps,
        metadata=meta,
    )
