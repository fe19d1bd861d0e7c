"""Shared pieces of ``paper_numbers.py`` and ``paper_tuning.py``: features, splits, model cache.

Not a benchmark itself. Models are cached under ``--models`` (default ``.cache/models``)
by a key that hashes everything they depend on (training utterance ids and their files'
sizes and modification times, the feature configuration, the HMM hyper-parameters and the
code version), so re-running a script reuses them and any change retrains.
"""

from __future__ import annotations

import hashlib
import json
import logging
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis.model_eval import ModelEvaluation, evaluate_features  # noqa: E402
from avhead.conversion import Conversion  # noqa: E402
from avhead.corpus.format import Corpus  # noqa: E402
from avhead.features import FeatureConfig  # noqa: E402
from avhead.model import SpeechModel, load_model  # noqa: E402
from avhead.training import (  # noqa: E402
    TrainingSettings,
    UtteranceFeatures,
    fit_speech_model,
    utterance_features,
)

_log = logging.getLogger("paper")
DEFAULT_MODELS = ROOT / ".cache" / "models"
PAPER = {"amse": 0.47, "acc": 0.81}


#: The paper scripts' training settings: the estimator's generic covariance floor (1e-3), since the
#: scripts compare floors explicitly (avhead train's default, 1.0, was chosen by them).
PAPER_TRAINING = TrainingSettings(covariance_floor=1e-3)


@dataclass
class FeatureStore:
    """Features of a corpus's utterances, computed once per feature configuration."""

    corpus: Corpus
    _memo: dict[str, dict[str, UtteranceFeatures]] = field(default_factory=dict)

    def get(self, config: FeatureConfig, ids: Sequence[str]) -> list[UtteranceFeatures]:
        key = json.dumps(config.to_dict(), sort_keys=True)
        memo = self._memo.setdefault(key, {})
        missing = [i for i in ids if i not in memo]
        if missing:
            columns = [self.corpus.visual_names.index(n) for n in self.corpus.visual_names]
            for utt_id in missing:
                memo[utt_id] = utterance_features(
                    self.corpus[utt_id], config=config, columns=columns
                )
        return [memo[i] for i in ids]


def split_ids(corpus: Corpus, split: str) -> list[str]:
    return [u.id for u in corpus.split(split)]


def validation_split(ids: Sequence[str], *, fraction: float = 0.2, seed: str = "val"):
    """Deterministic (fit, validation) partition of training ids by hashing each id."""
    fit, val = [], []
    for utt_id in ids:
        digest = hashlib.sha256(f"{seed}:{utt_id}".encode()).digest()
        u = int.from_bytes(digest[:8], "big") / 2**64
        (val if u < fraction else fit).append(utt_id)
    return fit, val


def _code_version() -> str:
    """Hash of the sources that change what a trained model is."""
    h = hashlib.sha256()
    for rel in ("avhead/hmm", "avhead/training.py", "avhead/features"):
        path = ROOT / rel
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        for f in files:
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


def model_key(
    corpus: Corpus, ids: Sequence[str], config: FeatureConfig, hyper: TrainingSettings
) -> str:
    files = []
    for utt_id in ids:
        utt = corpus[utt_id]
        for p in (utt.audio_path, utt.visual_path):
            st = p.stat()
            files.append([p.name, st.st_size, st.st_mtime_ns])
    doc = {
        "ids": list(ids),
        "files": files,
        "features": config.to_dict(),
        "hyper": hyper.to_dict(),
        "code": _code_version(),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def get_model(
    name: str,
    store: FeatureStore,
    ids: Sequence[str],
    config: FeatureConfig,
    hyper: TrainingSettings,
    *,
    models_dir: Path = DEFAULT_MODELS,
    retrain: bool = False,
) -> SpeechModel:
    """Train (or load the cached) model ``name`` on the utterances ``ids``."""
    key = model_key(store.corpus, ids, config, hyper)
    path = Path(models_dir) / f"{name}-{key}.avhmm"
    if path.is_file() and not retrain:
        _log.info("reusing %s", path)
        return load_model(path)
    feats = store.get(config, ids)
    _log.info("training %s on %d utterances (%s)", name, len(feats), hyper)
    model = fit_speech_model(
        feats,
        config=config,
        visual_names=store.corpus.visual_names,
        fps=store.corpus.fps,
        settings=hyper,
        metadata={"corpus": str(store.corpus.root), "name": name, "key": key},
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    model.save(path)
    return model


def evaluate(
    model: SpeechModel,
    store: FeatureStore,
    ids: Sequence[str],
    *,
    conversion: Conversion,
    split: str = "",
) -> ModelEvaluation:
    feats = store.get(model.feature_config, ids)
    return evaluate_features(model, feats, fps=store.corpus.fps, conversion=conversion, split=split)


def summary(ev: ModelEvaluation) -> dict[str, Any]:
    """Headline figures of an evaluation: both aggregations, per parameter and overall."""
    pooled = ev.pooled()
    names = ev.visual_names
    return {
        "n_utterances": len(ev.utterance_ids),
        "n_frames": ev.n_frames,
        "mean": {
            "amse": float(ev.amse),
            "acc": float(ev.acc),
            "amse_per_parameter": dict(zip(names, map(float, ev.amse_per_parameter), strict=True)),
            "acc_per_parameter": dict(zip(names, map(float, ev.acc_per_parameter), strict=True)),
            "acc_sem": float(
                np.nanstd(np.nanmean(ev.acc_per_utterance, axis=1)) / np.sqrt(len(ev.utterance_ids))
            ),
        },
        "pooled": {
            "amse": float(pooled["amse"]),
            "acc": float(pooled["acc"]),
            "amse_per_parameter": dict(
                zip(names, map(float, pooled["amse_per_parameter"]), strict=True)
            ),
            "acc_per_parameter": dict(
                zip(names, map(float, pooled["acc_per_parameter"]), strict=True)
            ),
        },
    }
