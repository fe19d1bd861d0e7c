"""Choices for the paper's model on GRID s1, made by cross-validation on the TRAINING split only.

    nice -n 10 python benchmarks/paper_tuning.py --corpus corpus-s1 [--only NAME ...]

The training utterances of the corpus are cut into 5 folds by hashing their ids; every
candidate configuration is trained on 4 folds and scored on the fifth, 5 times, so that
each training utterance is predicted once by a model that did not see it. The test split is
never read. Scores are AMSE (eq. 6) and ACC (eq. 7) as the mean over utterances of the
per-utterance values (the headline aggregation) and pooled over all frames, per method
(HMMI from the random and the conditional start, MMSE, Viterbi) and with the estimate
smoothed afterwards (a Gaussian of 0.5-2 frames; not in the paper). The candidates change
one thing at a time from the paper's configuration (N = 28, M = 5, t_c = 3, full
covariances, 11 MFCCs): the covariance floor, N, M, t_c, EM iterations, the transition
floor, diagonal covariances, smoothing of the training targets, and a few audio-feature
settings beyond the paper (labelled), then those that helped, combined. Results go to
``benchmarks/results/paper_tuning.json`` and ``.md``; per-fold predictions are cached
under ``.cache/paper-cv`` so that an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paper_common import (
    PAPER_TRAINING,
    ROOT,
    FeatureStore,
    model_key,
    split_ids,
)

from analysis.metrics import acc, amse
from avhead._atomic import atomic_write_text
from avhead.conversion import Conversion
from avhead.corpus.format import Corpus
from avhead.data import portable_path
from avhead.features import FeatureConfig
from avhead.training import TrainingSettings, UtteranceFeatures, fit_speech_model

_log = logging.getLogger("paper_tuning")
N_FOLDS = 5
METHODS = (("hmmi", "random"), ("hmmi", "conditional"), ("mmse", "conditional"), ("viterbi", ""))
SMOOTHING = (0.0, 0.5, 1.0, 1.5, 2.0)
CACHE = ROOT / ".cache" / "paper-cv"


@dataclass(frozen=True)
class Candidate:
    name: str
    group: str
    note: str
    features: FeatureConfig = field(default_factory=FeatureConfig)
    hyper: TrainingSettings = PAPER_TRAINING
    target_smoothing: float = 0.0  # Gaussian σ (frames) applied to the training visual tracks
    beyond_paper: bool = False


FLOORS = (1e-3, 1e-2, 0.1, 0.3, 0.5, 1.0, 2.0)


def floor_candidates() -> list[Candidate]:
    """Stage 1: the paper's configuration with covariance floors from 1e-3 (the old default)."""
    return [
        Candidate(
            f"paper-floor{f:g}",
            "floor",
            f"paper's configuration, covariance floor {f:g} x data variance",
            hyper=replace(PAPER_TRAINING, covariance_floor=f),
        )
        for f in FLOORS
    ]


def candidates(floor: float) -> list[Candidate]:
    """Stage 2: one change at a time from the paper's configuration with the chosen floor."""
    out = []
    for f in (1e-3, 0.1, 0.5, 1.0):
        out.append(
            Candidate(
                f"diag-floor{f:g}",
                "diag",
                f"diagonal covariances, floor {f:g}",
                hyper=replace(PAPER_TRAINING, covariance="diag", covariance_floor=f),
            )
        )
    base = replace(PAPER_TRAINING, covariance_floor=floor)
    fl = f"floor {floor:g}"
    for n in (8, 16, 40):
        out.append(Candidate(f"N{n}", "N", f"N = {n} ({fl})", hyper=replace(base, n_states=n)))
    for m in (1, 2, 7):
        out.append(Candidate(f"M{m}", "M", f"M = {m} ({fl})", hyper=replace(base, n_mixtures=m)))
    for tc in (0, 1, 2, 5, 7):
        out.append(
            Candidate(f"tc{tc}", "t_c", f"t_c = {tc} ({fl})", FeatureConfig(context=tc), base)
        )
    for n_iter in (3, 10):
        out.append(
            Candidate(
                f"iter{n_iter}",
                "EM",
                f"at most {n_iter} EM iterations ({fl})",
                hyper=replace(base, n_iter=n_iter),
            )
        )
    out.append(
        Candidate(
            "tol1e-5",
            "EM",
            f"tol 1e-5, 60 iterations ({fl})",
            hyper=replace(base, tol=1e-5, n_iter=60),
        )
    )
    for tf in (0.0, 1e-3):
        out.append(
            Candidate(
                f"transfloor{tf:g}",
                "transition floor",
                f"transition floor {tf:g} ({fl})",
                hyper=replace(base, transition_floor=tf),
            )
        )
    for seed in (1, 2):
        out.append(
            Candidate(
                f"seed{seed}",
                "seed",
                f"k-means seed {seed} ({fl})",
                hyper=replace(base, random_state=seed),
            )
        )
    out.append(
        Candidate(
            "targets-smoothed1",
            "visual targets",
            f"training visual tracks smoothed (Gaussian 1 frame; {fl})",
            hyper=base,
            target_smoothing=1.0,
            beyond_paper=True,
        )
    )
    for name, note, cfg in (
        ("mels40", "40 mel bands", FeatureConfig(n_mels=40)),
        ("window60ms", "60 ms analysis window", FeatureConfig(window_s=0.06)),
        ("no-preemphasis", "no pre-emphasis", FeatureConfig(preemphasis=0.0)),
        ("mfcc13", "13 MFCCs", FeatureConfig(n_mfcc=13)),
    ):
        out.append(
            Candidate(name, "audio features", f"{note} ({fl})", cfg, base, beyond_paper=True)
        )
    return out


def combined_candidates(floor: float) -> list[Candidate]:
    """Stage 3: the audio-feature changes that helped in stage 2, combined (beyond the paper)."""
    base = replace(PAPER_TRAINING, covariance_floor=floor)
    fl = f"floor {floor:g}"
    out = []
    for name, note, cfg, hyper in (
        (
            "mfcc13-window60ms",
            "13 MFCCs, 60 ms window",
            FeatureConfig(n_mfcc=13, window_s=0.06),
            base,
        ),
        ("mfcc16", "16 MFCCs", FeatureConfig(n_mfcc=16), base),
        ("mfcc20-mels40", "20 MFCCs, 40 mel bands", FeatureConfig(n_mfcc=20, n_mels=40), base),
        (
            "mfcc16-window60ms",
            "16 MFCCs, 60 ms window",
            FeatureConfig(n_mfcc=16, window_s=0.06),
            base,
        ),
    ):
        out.append(Candidate(name, "combined", f"{note} ({fl})", cfg, hyper, beyond_paper=True))
    return out


def folds(ids: list[str]) -> list[int]:
    out = []
    for utt_id in ids:
        digest = hashlib.sha256(f"cv:{utt_id}".encode()).digest()
        out.append(int(int.from_bytes(digest[:8], "big") / 2**64 * N_FOLDS))
    return out


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return x if sigma <= 0 else gaussian_filter1d(x, sigma, axis=0, mode="nearest")


def fold_predictions(
    cand: Candidate, store: FeatureStore, fit_ids: list[str], held_ids: list[str]
) -> dict[str, list[np.ndarray]]:
    """Estimates of every method on the held-out fold (cached on disk)."""
    key = model_key(store.corpus, fit_ids, cand.features, cand.hyper)
    key += (
        f"-t{cand.target_smoothing:g}-" + hashlib.sha256("".join(held_ids).encode()).hexdigest()[:8]
    )
    path = CACHE / f"{cand.name}-{key}.npz"
    if path.is_file():
        with np.load(path) as npz:
            return {
                f"{m}/{i}": [npz[f"{m}/{i}/{j}"] for j in range(len(held_ids))] for m, i in METHODS
            }
    feats = store.get(cand.features, fit_ids)
    if cand.target_smoothing > 0:
        feats = [
            UtteranceFeatures(f.id, f.audio, _smooth(f.visual, cand.target_smoothing))
            for f in feats
        ]
    model = fit_speech_model(
        feats,
        config=cand.features,
        visual_names=store.corpus.visual_names,
        fps=store.corpus.fps,
        settings=cand.hyper,
    )
    held = store.get(cand.features, held_ids)
    out: dict[str, list[np.ndarray]] = {}
    for method, init in METHODS:
        out[f"{method}/{init}"] = [
            model.visual_from_features(
                f.audio, conversion=Conversion(method=method, init=init or "conditional")
            )
            for f in held
        ]
    CACHE.mkdir(parents=True, exist_ok=True)
    arrays = {f"{k}/{j}": a for k, v in out.items() for j, a in enumerate(v)}
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)
    return out


def score(true: list[np.ndarray], est: list[np.ndarray]) -> dict:
    return {
        "acc": float(acc(true, est)),
        "amse": float(amse(true, est)),
        "acc_pooled": float(acc(true, est, aggregate="pooled")),
        "amse_pooled": float(amse(true, est, aggregate="pooled")),
        "acc_per_parameter": [float(v) for v in acc(true, est, per_parameter=True)],
        "amse_per_parameter": [float(v) for v in amse(true, est, per_parameter=True)],
    }


def run_candidate(cand: Candidate, store: FeatureStore, ids: list[str]) -> dict:
    fold_of = folds(ids)
    true_by_id = {f.id: f.visual for f in store.get(cand.features, ids)}
    est_by_method: dict[str, dict[str, np.ndarray]] = {f"{m}/{i}": {} for m, i in METHODS}
    tic = time.perf_counter()
    for k in range(N_FOLDS):
        fit_ids = [i for i, f in zip(ids, fold_of, strict=True) if f != k]
        held_ids = [i for i, f in zip(ids, fold_of, strict=True) if f == k]
        preds = fold_predictions(cand, store, fit_ids, held_ids)
        for name, arrays in preds.items():
            est_by_method[name].update(zip(held_ids, arrays, strict=True))
    true = [true_by_id[i] for i in ids]
    results = {}
    for name, by_id in est_by_method.items():
        est = [by_id[i] for i in ids]
        results[name] = {f"{s:g}": score(true, [_smooth(e, s) for e in est]) for s in SMOOTHING}
    return {
        "name": cand.name,
        "group": cand.group,
        "note": cand.note,
        "beyond_paper": cand.beyond_paper,
        "features": cand.features.to_dict(),
        "hyper": cand.hyper.to_dict(),
        "target_smoothing": cand.target_smoothing,
        "seconds": round(time.perf_counter() - tic, 1),
        "results": results,
    }


def markdown(doc: dict) -> str:
    lines = [
        "# Cross-validated choices for the paper's model (GRID s1, training split only)",
        "",
        f"{doc['n_utterances']} training utterances, {N_FOLDS} folds; test split not used. "
        "ACC/AMSE: mean over utterances of per-utterance values; ACC*/AMSE*: pooled over "
        "all frames. HMMI-r: random start (the paper's); HMMI-c: conditional start. "
        "'smoothed': MMSE estimate smoothed by a Gaussian of 1 frame (not in the paper). "
        "(+) marks settings beyond the paper's definition.",
        "",
        "| candidate | HMMI-r ACC | HMMI-c ACC | MMSE ACC | Viterbi ACC | MMSE AMSE | MMSE ACC* "
        "| MMSE AMSE* | smoothed ACC | smoothed AMSE |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in doc["candidates"]:
        r = c["results"]
        mm, sm = r["mmse/conditional"]["0"], r["mmse/conditional"]["1"]
        name = c["note"] + (" (+)" if c["beyond_paper"] else "")
        lines.append(
            f"| {name} | {r['hmmi/random']['0']['acc']:.3f} | "
            f"{r['hmmi/conditional']['0']['acc']:.3f} | {mm['acc']:.3f} | "
            f"{r['viterbi/']['0']['acc']:.3f} | {mm['amse']:.3f} | {mm['acc_pooled']:.3f} | "
            f"{mm['amse_pooled']:.3f} | {sm['acc']:.3f} | {sm['amse']:.3f} |"
        )
    lines += ["", "Smoothing the MMSE estimate of the best candidate (Gaussian σ in frames):", ""]
    best = doc["candidates"][doc["best_index"]]
    lines.append("| σ | ACC | AMSE | ACC* | AMSE* |")
    lines.append("|---:|---:|---:|---:|---:|")
    for s, v in best["results"]["mmse/conditional"].items():
        lines.append(
            f"| {s} | {v['acc']:.3f} | {v['amse']:.3f} | {v['acc_pooled']:.3f} | "
            f"{v['amse_pooled']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--corpus", required=True, help="the GRID s1 corpus folder")
    ap.add_argument("--only", nargs="*", help="run only these candidates (by name)")
    ap.add_argument("--floor", type=float, help="floor of stage 2 (default: the best of stage 1)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/paper_tuning"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    logging.getLogger("avhead").setLevel(logging.WARNING)
    corpus = Corpus.open(args.corpus)
    store = FeatureStore(corpus)
    ids = split_ids(corpus, "train")
    docs: list[dict] = []

    def run(cands: list[Candidate]) -> None:
        for cand in cands:
            if args.only and cand.name not in args.only:
                continue
            doc = run_candidate(cand, store, ids)
            res = doc["results"]
            mm = res["mmse/conditional"]
            print(
                f"{cand.name:22s} HMMI-r {res['hmmi/random']['0']['acc']:.3f} "
                f"HMMI-c {res['hmmi/conditional']['0']['acc']:.3f} "
                f"MMSE ACC {mm['0']['acc']:.3f} AMSE {mm['0']['amse']:.3f} "
                f"(pooled {mm['0']['acc_pooled']:.3f}/{mm['0']['amse_pooled']:.3f}) "
                f"smoothed1 {mm['1']['acc']:.3f}/{mm['1']['amse']:.3f}  [{doc['seconds']:.0f} s]",
                flush=True,
            )
            docs.append(doc)

    def mmse_acc(doc: dict) -> float:
        return doc["results"]["mmse/conditional"]["0"]["acc"]

    run(floor_candidates())
    stage1 = [d for d in docs if d["group"] == "floor"]
    floor = args.floor
    if floor is None:
        floor = max(stage1, key=mmse_acc)["hyper"]["covariance_floor"] if stage1 else 0.5
    print(f"stage 2 from covariance floor {floor:g}", flush=True)
    run(candidates(floor))
    run(combined_candidates(floor))
    if args.only:
        return 0
    best = max(range(len(docs)), key=lambda i: mmse_acc(docs[i]))
    out = {
        "corpus": portable_path(corpus.root, base=ROOT),
        "split": "train",
        "n_utterances": len(ids),
        "n_folds": N_FOLDS,
        "fold_rule": "int(sha256('cv:' + id)[:8 bytes] / 2**64 * 5)",
        "aggregation": {
            "acc/amse": "mean over utterances of per-utterance values",
            "acc_pooled/amse_pooled": "pooled over all frames",
        },
        "smoothing_sigmas_frames": list(SMOOTHING),
        "chosen_floor": floor,
        "best_index": best,
        "best_by": "MMSE ACC, no smoothing",
        "candidates": docs,
    }
    base = Path(args.out)
    atomic_write_text(base.with_suffix(".json"), json.dumps(out, indent=None) + "\n")
    atomic_write_text(base.with_suffix(".md"), markdown(out))
    print(f"wrote {base.with_suffix('.json')} and .md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
