"""Objective evaluation of a speech-to-visual model on a corpus split (AMSE, ACC).

>>> result = evaluate_model("talker.avhmm", "corpus/", split="test")   # doctest: +SKIP
>>> print(result.table())                                              # doctest: +SKIP

Every utterance of the split is converted from its audio alone (``model.visual_from_audio``
at the corpus frame rate, exactly ``n_frames`` frames) and compared with its visual track.
Results are per utterance and parameter, aggregated two ways (see :mod:`analysis.metrics`):
``"mean"`` over utterances of per-utterance values (the headline figures) and ``"pooled"``
over all frames. The trajectories are kept for plots.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from analysis.errors import AnalysisError
from analysis.metrics import acc, amse, utterance_scores
from avhead._progress import progress
from avhead.conversion import Conversion
from avhead.corpus.format import Corpus
from avhead.model import SpeechModel, load_model
from avhead.training import UtteranceFeatures, utterance_features, visual_columns

__all__ = ["Trajectory", "ModelEvaluation", "evaluate_model", "evaluate_features"]

_log = logging.getLogger(__name__)


def _nanmean(a, axis=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN column stays NaN
        return np.nanmean(a, axis=axis)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """True and estimated visual parameters of one utterance, shape (n_frames, n_visual).

    Parameters
    ----------
    id : str
        Utterance id.
    true : numpy.ndarray, shape (n_frames, n_visual)
        The tracked visual parameters.
    estimated : numpy.ndarray, shape (n_frames, n_visual)
        The parameters estimated from the audio.
    fps : float
        Frame rate, in frames per second.
    """

    id: str
    true: np.ndarray
    estimated: np.ndarray
    fps: float

    @property
    def times(self) -> np.ndarray:
        """Start time of every frame in seconds."""
        return np.arange(len(self.true)) / self.fps


@dataclass(frozen=True, eq=False)
class ModelEvaluation:
    """AMSE and ACC of a model on a corpus split.

    Parameters
    ----------
    visual_names : tuple of str
        Names of the visual parameters.
    utterance_ids : tuple of str
        The utterances evaluated, in order.
    amse_per_utterance, acc_per_utterance : ndarray, shape (n_utterances, n_visual)
        Eqs. 6-7 per utterance and parameter (NaN where undefined: constant trajectory).
    trajectories : tuple of Trajectory
        True and estimated trajectories of every utterance.
    method, init, split : str
        Conversion method, its initialisation, and the corpus split evaluated.
    model_path, corpus_path : str, optional
        The model file and corpus folder ('' when not recorded).
    smoothing : float, optional
        Gaussian smoothing of the estimates (frames; 0: none).
    extra : dict, optional
        Further fields, added to :meth:`to_dict`'s output.
    """

    visual_names: tuple[str, ...]
    utterance_ids: tuple[str, ...]
    amse_per_utterance: np.ndarray
    acc_per_utterance: np.ndarray
    trajectories: tuple[Trajectory, ...]
    method: str
    init: str
    split: str
    model_path: str = ""
    corpus_path: str = ""
    smoothing: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    # aggregated over utterances ("mean" aggregation: the headline figures)
    @property
    def amse_per_parameter(self) -> np.ndarray:
        return _nanmean(self.amse_per_utterance, axis=0)

    @property
    def acc_per_parameter(self) -> np.ndarray:
        return _nanmean(self.acc_per_utterance, axis=0)

    @property
    def amse(self) -> float:
        """Mean over utterances of the per-utterance AMSE."""
        return float(_nanmean(self.amse_per_parameter))

    @property
    def acc(self) -> float:
        """Mean over utterances of the per-utterance ACC."""
        return float(_nanmean(self.acc_per_parameter))

    # pooled over all frames of the split
    def pooled(self) -> dict[str, Any]:
        true = [t.true for t in self.trajectories]
        est = [t.estimated for t in self.trajectories]
        return {
            "amse": amse(true, est, aggregate="pooled"),
            "acc": acc(true, est, aggregate="pooled"),
            "amse_per_parameter": amse(true, est, aggregate="pooled", per_parameter=True),
            "acc_per_parameter": acc(true, est, aggregate="pooled", per_parameter=True),
        }

    @property
    def n_frames(self) -> int:
        return int(sum(len(t.true) for t in self.trajectories))

    def to_dict(self) -> dict[str, Any]:
        """JSON-compatible summary (NaN becomes None); trajectories are not included."""

        def clean(a):
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(a)]

        pooled = self.pooled()
        return {
            "method": self.method,
            "init": self.init,
            "smoothing_frames": self.smoothing,
            "split": self.split,
            "model": self.model_path,
            "corpus": self.corpus_path,
            "visual_names": list(self.visual_names),
            "n_utterances": len(self.utterance_ids),
            "n_frames": self.n_frames,
            "aggregation": "mean over utterances of per-utterance values",
            "amse": clean([self.amse])[0],
            "acc": clean([self.acc])[0],
            "amse_per_parameter": dict(
                zip(self.visual_names, clean(self.amse_per_parameter), strict=True)
            ),
            "acc_per_parameter": dict(
                zip(self.visual_names, clean(self.acc_per_parameter), strict=True)
            ),
            "pooled": {
                "aggregation": "pooled over all frames",
                "amse": clean([pooled["amse"]])[0],
                "acc": clean([pooled["acc"]])[0],
                "amse_per_parameter": dict(
                    zip(self.visual_names, clean(pooled["amse_per_parameter"]), strict=True)
                ),
                "acc_per_parameter": dict(
                    zip(self.visual_names, clean(pooled["acc_per_parameter"]), strict=True)
                ),
            },
            "per_utterance": [
                {
                    "id": uid,
                    "n_frames": len(traj.true),
                    "amse": dict(zip(self.visual_names, clean(a), strict=True)),
                    "acc": dict(zip(self.visual_names, clean(c), strict=True)),
                }
                for uid, traj, a, c in zip(
                    self.utterance_ids,
                    self.trajectories,
                    self.amse_per_utterance,
                    self.acc_per_utterance,
                    strict=True,
                )
            ],
            **self.extra,
        }

    def table(self) -> str:
        """Plain-text table: AMSE and ACC per parameter and overall, both aggregations."""
        pooled = self.pooled()
        head = (
            f"{self.method}{' (init ' + self.init + ')' if self.method == 'hmmi' else ''}"
            f"{f', smoothed {self.smoothing:g} frames' if self.smoothing else ''} on "
            f"split {self.split!r}: {len(self.utterance_ids)} utterances, {self.n_frames} frames"
        )
        width = max(8, *(len(n) for n in self.visual_names))
        lines = [
            head,
            f"{'parameter':<{width}}  {'AMSE':>7}  {'ACC':>7}  {'AMSE*':>7}  {'ACC*':>7}",
        ]
        rows = list(
            zip(
                self.visual_names,
                self.amse_per_parameter,
                self.acc_per_parameter,
                pooled["amse_per_parameter"],
                pooled["acc_per_parameter"],
                strict=True,
            )
        )
        rows.append(("overall", self.amse, self.acc, pooled["amse"], pooled["acc"]))
        for name, *values in rows:
            lines.append(f"{name:<{width}}  " + "  ".join(f"{v:7.3f}" for v in values))
        lines.append(
            "AMSE, ACC: mean over utterances of per-utterance values; "
            "AMSE*, ACC*: pooled over all frames"
        )
        return "\n".join(lines)


def evaluate_model(
    model: SpeechModel | str | Path,
    corpus: Corpus | str | Path,
    *,
    split: str = "test",
    conversion: Conversion | None = None,
    show_progress: bool = False,
) -> ModelEvaluation:
    """Convert every utterance of ``split`` from its audio and score it against its visual track.

    Parameters
    ----------
    model : SpeechModel or path to an ``.avhmm`` file
    corpus : Corpus or path to a corpus folder
    split : str
        Corpus split (``"all"`` for every utterance).
    conversion : Conversion, optional
        Estimator and its settings (default ``Conversion()``: HMMI from the conditional mean).
    show_progress : bool
        A progress bar over utterances.

    Returns
    -------
    ModelEvaluation
    """
    conversion = _conversion(conversion)
    model_path = ""
    if not isinstance(model, SpeechModel):
        model_path = str(model)
        model = load_model(model)
    if not isinstance(corpus, Corpus):
        corpus = Corpus.open(corpus)
    columns = visual_columns(corpus, model.visual_names)
    utts = corpus.split(split)
    if show_progress:
        utts = progress(utts, desc=f"evaluate ({conversion.method})", unit="utt")

    def features():
        for utt in utts:
            if utt.n_frames < 2:
                _log.warning("utterance %r has %d frame(s): skipped", utt.id, utt.n_frames)
                continue
            yield utterance_features(utt, config=model.feature_config, columns=columns)

    result = evaluate_features(
        model, features(), fps=corpus.fps, conversion=conversion, split=split
    )
    if not result.utterance_ids:
        raise AnalysisError(f"split {split!r} of corpus {corpus.root} has no utterance to score")
    return replace(result, model_path=model_path, corpus_path=str(corpus.root))


def _conversion(conversion) -> Conversion:
    if conversion is None:
        return Conversion()
    if not isinstance(conversion, Conversion):
        raise AnalysisError(f"conversion must be a Conversion, got {type(conversion).__name__}")
    return conversion


def evaluate_features(
    model: SpeechModel,
    feats: Iterable[UtteranceFeatures],
    *,
    fps: float,
    conversion: Conversion | None = None,
    split: str = "",
) -> ModelEvaluation:
    """Score a model on utterances whose features are already computed.

    Parameters
    ----------
    model : SpeechModel
    feats : iterable of UtteranceFeatures
        Unstandardised audio features computed with ``model.feature_config`` and the true
        visual parameters (columns ``model.visual_names``), as
        :func:`avhead.training.utterance_features` returns them.
    fps : float
        Their frame rate (for the trajectories' times).
    conversion : Conversion, optional
        As for :func:`evaluate_model`.
    split : str
        A label for the set (stored in the result).

    Returns
    -------
    ModelEvaluation
        Its ``utterance_ids`` is empty when ``feats`` was.
    """
    conversion = _conversion(conversion)
    ids, amse_rows, acc_rows, trajectories = [], [], [], []
    for f in feats:
        if f.visual.shape != (len(f.audio), model.n_visual):
            raise AnalysisError(
                f"utterance {f.id!r}: expected true visual parameters of shape "
                f"({len(f.audio)}, {model.n_visual}), got {f.visual.shape}"
            )
        est = model.visual_from_features(f.audio, conversion=conversion)
        a, c = utterance_scores(f.visual, est)
        ids.append(f.id)
        amse_rows.append(a)
        acc_rows.append(c)
        trajectories.append(Trajectory(f.id, f.visual, est, fps))
    shape = (0, model.n_visual)
    return ModelEvaluation(
        visual_names=model.visual_names,
        utterance_ids=tuple(ids),
        amse_per_utterance=np.array(amse_rows).reshape(-1, model.n_visual)
        if ids
        else np.empty(shape),
        acc_per_utterance=np.array(acc_rows).reshape(-1, model.n_visual)
        if ids
        else np.empty(shape),
        trajectories=tuple(trajectories),
        method=conversion.method,
        init=conversion.init,
        split=split,
        smoothing=float(conversion.smoothing),
    )
