"""The paper's model-quality figures (AMSE, ACC; section 6.1, Fig. 5) on GRID speaker s1.

    nice -n 10 python benchmarks/paper_numbers.py --corpus corpus-s1

Trains (or reuses, from ``--models``, default ``.cache/models``) the AV-HMMs below on
the corpus's ``train`` split and scores them on its ``test`` split, which nothing else
reads (choices were made by ``benchmarks/paper_tuning.py`` on the training split):

- ``paper``: N = 28, M = 5, t_c = 3, full covariances, the paper's audio features, with the
  covariance floor chosen by cross-validation; k-means seeds 0, 1, 2;
- ``paper-floor1e-3``: the same with the estimator's generic floor 1e-3 (over-fitted);
- ``diag``: diagonal covariances, for contrast (the chosen floor and 1e-3);
- ``best-...``: the best candidate of the cross-validation (audio features beyond the paper);
- ``paper-no-lost``: ``paper`` without the training clips that have lost tracker frames;

each with HMM inversion from the random start (the paper's) and from the conditional start,
MMSE and Viterbi, and the MMSE estimate smoothed by a Gaussian (not in the paper). The floor,
the best candidate and the smoothing width are read from
``benchmarks/results/paper_tuning.json`` (run ``paper_tuning.py`` first). AMSE (eq. 6) and
ACC (eq. 7) per parameter and overall, aggregated as the mean over utterances of
per-utterance values (eqs. 6-7 per utterance; the headline), pooled over all test frames,
and over groups of 3 consecutive test utterances concatenated (as the paper's Fig. 5 shows 3
sentences). ``--noperson-corpus`` adds the same model trained and scored on a corpus tracked
without the person model.

Writes ``benchmarks/results/paper_numbers.json`` and ``.md`` and the Fig. 5-style figure
``docs/images/fig5.png`` (waveform and the 4 parameters, true and estimated, for 3 held-out
utterances concatenated).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from paper_common import (
    DEFAULT_MODELS,
    PAPER,
    PAPER_TRAINING,
    ROOT,
    FeatureStore,
    get_model,
    split_ids,
)

from analysis.metrics import acc, amse, utterance_scores
from avhead._atomic import atomic_write_text
from avhead.conversion import Conversion
from avhead.corpus.format import Corpus
from avhead.data import portable_path
from avhead.features import FeatureConfig
from avhead.model import SpeechModel
from avhead.training import TrainingSettings

_log = logging.getLogger("paper_numbers")

TUNING = ROOT / "benchmarks/results/paper_tuning.json"
SEEDS = (0, 1, 2)
FIG_UTTERANCES = 3


def tuned() -> dict:
    """The choices made by ``paper_tuning.py`` (cross-validation on the training split)."""
    if not TUNING.is_file():
        raise SystemExit(f"{TUNING} is missing: run benchmarks/paper_tuning.py first")
    doc = json.loads(TUNING.read_text())
    best = doc["candidates"][doc["best_index"]]

    def sigma(cand):
        res = cand["results"]["mmse/conditional"]
        return float(max(res, key=lambda k: res[k]["acc"]))

    paper = next(
        c
        for c in doc["candidates"]
        if c["group"] == "floor" and c["hyper"]["covariance_floor"] == doc["chosen_floor"]
    )
    return {
        "floor": float(doc["chosen_floor"]),
        "paper_smoothing": sigma(paper),
        "best_name": best["name"],
        "best_note": best["note"],
        "best_features": FeatureConfig.from_dict(best["features"]),
        "best_hyper": TrainingSettings(**best["hyper"]),
        "best_smoothing": sigma(best),
        "best_cv": best["results"]["mmse/conditional"],
    }


def methods(sigma: float) -> tuple:
    return (
        ("hmmi", "random", 0.0, "HMMI, random start (paper)"),
        ("hmmi", "conditional", 0.0, "HMMI, conditional start"),
        ("mmse", "conditional", 0.0, "MMSE"),
        ("viterbi", "conditional", 0.0, "Viterbi"),
        ("mmse", "conditional", sigma, f"MMSE + smoothing {sigma:g} frame (+)"),
    )


def estimates(model: SpeechModel, feats, method: str, init: str, sigma: float):
    return [
        model.visual_from_features(
            f.audio, conversion=Conversion(method=method, init=init, smoothing=sigma)
        )
        for f in feats
    ]


def scores(true: list[np.ndarray], est: list[np.ndarray], names) -> dict:
    """Both aggregations plus groups of 3 utterances, per parameter and overall."""

    def named(values):
        return dict(zip(names, (float(v) for v in values), strict=True))

    per_utt_acc = np.array([utterance_scores(t, e)[1] for t, e in zip(true, est, strict=True)])
    groups = [
        (np.concatenate(true[i : i + 3]), np.concatenate(est[i : i + 3]))
        for i in range(0, len(true) - 2, 3)
    ]
    gt, ge = [g[0] for g in groups], [g[1] for g in groups]
    # diagnostic (not eq. 6): the estimate shifted to the true mean of each utterance
    shifted = [e - e.mean(axis=0) + t.mean(axis=0) for t, e in zip(true, est, strict=True)]
    return {
        "mean": {
            "acc": float(acc(true, est)),
            "amse": float(amse(true, est)),
            "acc_per_parameter": named(acc(true, est, per_parameter=True)),
            "amse_per_parameter": named(amse(true, est, per_parameter=True)),
            "acc_sem": float(np.std(np.nanmean(per_utt_acc, axis=1)) / np.sqrt(len(true))),
            "amse_offset_removed": float(amse(true, shifted)),
            "amse_offset_removed_per_parameter": named(amse(true, shifted, per_parameter=True)),
        },
        "pooled": {
            "acc": float(acc(true, est, aggregate="pooled")),
            "amse": float(amse(true, est, aggregate="pooled")),
            "acc_per_parameter": named(acc(true, est, per_parameter=True, aggregate="pooled")),
            "amse_per_parameter": named(amse(true, est, per_parameter=True, aggregate="pooled")),
        },
        "triples": {
            "n_groups": len(groups),
            "acc": float(acc(gt, ge)),
            "amse": float(amse(gt, ge)),
        },
    }


def evaluate_all(name, model, store, test_ids, smoothing, extra=None) -> dict:
    feats = store.get(model.feature_config, test_ids)
    true = [f.visual for f in feats]
    rows = {}
    for method, init, sigma, label in methods(smoothing):
        tic = time.perf_counter()
        est = estimates(model, feats, method, init, sigma)
        key = f"{method}/{init}" + (f"/smooth{sigma:g}" if sigma else "")
        rows[key] = {
            "label": label,
            "method": method,
            "init": init if method == "hmmi" else None,
            "smoothing_frames": sigma,
            "seconds": round(time.perf_counter() - tic, 2),
            **scores(true, est, model.visual_names),
        }
    meta = model.metadata
    return {
        "name": name,
        "n_train_utterances": len(meta["utterances"]),
        "n_train_frames": meta["n_frames"],
        "n_states": meta["n_states"],
        "n_mixtures": meta["n_mixtures"],
        "context": model.feature_config.context,
        "covariance": meta["covariance"],
        "covariance_floor": meta["covariance_floor"],
        "random_state": meta["random_state"],
        "em_iterations": len(meta["em"]["history"]),
        "em_converged": meta["em"]["converged"],
        "train_seconds": meta["seconds"],
        **(extra or {}),
        "results": rows,
    }


def lost_clips(corpus: Corpus, ids) -> list[str]:
    out = []
    for utt_id in ids:
        track = corpus[utt_id].load_visual()
        if track.lost is not None and np.any(track.lost):
            out.append(utt_id)
    return out


def markdown(doc: dict) -> str:
    names = doc["visual_names"]
    lines = [
        "# The paper's AMSE and ACC on GRID s1 (held-out test split)",
        "",
        f"Corpus `{doc['corpus']}`: {doc['n_train']} training and {doc['n_test']} test "
        f"utterances ({doc['n_test_frames']} test frames, 25 fps). Paper (N = 28, M = 5, "
        f"t_c = 3): AMSE {PAPER['amse']}, ACC {PAPER['acc']}.",
        "",
        "ACC, AMSE: mean over test utterances of the per-utterance values (eqs. 6-7 per "
        "utterance). ACC*, AMSE*: pooled over all test frames. ACC³, AMSE³: mean over groups "
        "of 3 consecutive test utterances concatenated (as Fig. 5 shows 3 sentences). "
        "(+): beyond the paper.",
        "",
        "| model | method | "
        + " | ".join(f"ACC {n}" for n in names)
        + " | ACC | AMSE | ACC* | AMSE* | ACC³ | AMSE³ |",
        "|---|---|" + "---:|" * (len(names) + 6),
    ]
    for m in doc["models"]:
        label = (
            f"{m['name']} (N={m['n_states']}, M={m['n_mixtures']}, t_c={m['context']}, "
            f"{m['covariance']}, floor {m['covariance_floor']:g}, seed {m['random_state']}"
            + (f"; {m['beyond_paper']} (+)" if m.get("beyond_paper") else "")
            + (f"; {m['n_test']} test utterances" if m.get("n_test") else "")
            + ")"
        )
        for r in m["results"].values():
            mean, pooled, tri = r["mean"], r["pooled"], r["triples"]
            lines.append(
                f"| {label} | {r['label']} | "
                + " | ".join(f"{mean['acc_per_parameter'][n]:.3f}" for n in names)
                + f" | **{mean['acc']:.3f}** | **{mean['amse']:.3f}** | {pooled['acc']:.3f} | "
                f"{pooled['amse']:.3f} | {tri['acc']:.3f} | {tri['amse']:.3f} |"
            )
            label = ""
    lines += ["", "AMSE per parameter (mean over utterances / pooled):", ""]
    lines.append("| model | method | " + " | ".join(names) + " |")
    lines.append("|---|---|" + "---:|" * len(names))
    for m in doc["models"]:
        label = m["name"]
        for r in m["results"].values():
            lines.append(
                f"| {label} | {r['label']} | "
                + " | ".join(
                    f"{r['mean']['amse_per_parameter'][n]:.3f} / "
                    f"{r['pooled']['amse_per_parameter'][n]:.3f}"
                    for n in names
                )
                + " |"
            )
            label = ""
    s = doc["seed_spread"]
    lines += ["", f"Seeds {s['seeds']} of `paper` (k-means start; mean ± sd over seeds):", ""]
    for key in ("hmmi/random", "hmmi/conditional", "mmse/conditional"):
        v = s[key]
        lines.append(
            f"- {key}: ACC {v['acc_mean']:.3f} ± {v['acc_sd']:.3f}, "
            f"AMSE {v['amse_mean']:.3f} ± {v['amse_sd']:.3f}"
        )
    lines += [
        "",
        f"Standard error of the mean ACC over the {doc['n_test']} test utterances (MMSE, seed "
        f"0): {s['acc_sem_mmse']:.3f}.",
        "",
        "Diagnostic (not eq. 6): AMSE after shifting each utterance's estimate to that "
        "utterance's true mean, i.e. without the per-utterance offset:",
        "",
        "| model | method | AMSE | without offset | " + " | ".join(names) + " |",
        "|---|---|---:|---:|" + "---:|" * len(names),
    ]
    for m in doc["models"]:
        label = m["name"]
        for r in m["results"].values():
            mean = r["mean"]
            lines.append(
                f"| {label} | {r['label']} | {mean['amse']:.3f} | "
                f"{mean['amse_offset_removed']:.3f} | "
                + " | ".join(f"{mean['amse_offset_removed_per_parameter'][n]:.3f}" for n in names)
                + " |"
            )
            label = ""
    return "\n".join(lines) + "\n"


def figure(corpus: Corpus, ids: list[str], out: Path, curves: list[dict]) -> dict:
    """Fig. 5 of the paper: the speech on top, the 4 parameters (true and estimated) below.

    ``curves``: dicts with ``model``, ``method``, ``init``, ``smoothing``, ``label``,
    ``color`` and ``style``, one estimated line each.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from avhead.features.io import resample
    from avhead.training import utterance_features

    sr_out = 11025
    waves, true, bounds = [], [], [0.0]
    est: list[list[np.ndarray]] = [[] for _ in curves]
    for utt_id in ids:
        utt = corpus[utt_id]
        y, sr = utt.load_audio()
        y = resample(y, orig_sr=sr, target_sr=sr_out) if sr != sr_out else y
        n = round(utt.n_frames / corpus.fps * sr_out)
        waves.append(np.pad(y, (0, max(0, n - len(y))))[:n])
        for c, curve in enumerate(curves):
            f = utterance_features(utt, config=curve["model"].feature_config)
            if c == 0:
                true.append(f.visual)
            est[c].append(
                estimates(curve["model"], [f], curve["method"], curve["init"], curve["smoothing"])[
                    0
                ]
            )
        bounds.append(bounds[-1] + utt.n_frames / corpus.fps)
    wave = np.concatenate(waves)
    t_true = np.concatenate(true)
    t = (np.arange(len(t_true)) + 0.5) / corpus.fps  # frame centres
    labels = {
        "AUV0": "AUV0\nupper lip raiser",
        "AUV11": "AUV11\njaw drop",
        "AUV2": "AUV2\nlip stretcher",
        "AUV14": "AUV14\nlip corner depr.",
    }
    names = corpus.visual_names
    fig, axes = plt.subplots(
        5, 1, figsize=(9.0, 8.5), sharex=True, gridspec_kw={"height_ratios": [0.8, 1, 1, 1, 1]}
    )
    axes[0].plot(np.arange(len(wave)) / sr_out, wave, color="0.3", lw=0.4)
    axes[0].set_ylabel("speech")
    axes[0].set_yticks([])
    for i, utt_id in enumerate(ids):
        axes[0].text(
            (bounds[i] + bounds[i + 1]) / 2,
            1.03,
            f"{utt_id}: " + " ".join(w.word for w in corpus[utt_id].words),
            transform=axes[0].get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    scores_per_curve = []
    for c in range(len(curves)):
        per = [utterance_scores(a, b)[1] for a, b in zip(true, est[c], strict=True)]
        scores_per_curve.append(per)
    for r, ax in enumerate(axes[1:]):
        ax.plot(t, t_true[:, r], color="black", lw=1.8, label="true (tracked)")
        for c, curve in enumerate(curves):
            ax.plot(
                t,
                np.concatenate(est[c])[:, r],
                curve["style"],
                color=curve["color"],
                lw=1.1,
                label=curve["label"],
            )
        ax.set_ylabel(labels.get(names[r], names[r]), fontsize=8)
        ax.grid(alpha=0.3)
        text = "   ".join(
            f"ACC {curve['short']}: " + ", ".join(f"{p[r]:.2f}" for p in scores_per_curve[c])
            for c, curve in enumerate(curves)
        )
        ax.set_title(text, fontsize=7, loc="right", pad=2, color="0.25")
    for ax in axes:
        for b in bounds[1:-1]:
            ax.axvline(b, color="0.5", lw=0.8, ls=":")
    axes[-1].set_xlabel("time (s)")
    handles, hlabels = axes[1].get_legend_handles_labels()
    fig.legend(handles, hlabels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(
        f"Held-out GRID s1 test sentences {', '.join(ids)} (the first three test ids), "
        "end to end; N = 28, M = 5, t_c = 3",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.035, 1, 0.98))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return {
        "file": str(out.relative_to(ROOT)) if out.is_relative_to(ROOT) else str(out),
        "utterances": ids,
        "curves": [
            {
                "label": curve["label"],
                "acc_per_sentence": [float(np.nanmean(p)) for p in scores_per_curve[c]],
            }
            for c, curve in enumerate(curves)
        ],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--corpus", required=True, help="the GRID s1 corpus folder")
    ap.add_argument("--models", default=str(DEFAULT_MODELS), help="model cache folder")
    ap.add_argument("--retrain", action="store_true", help="ignore cached models")
    ap.add_argument(
        "--noperson-corpus",
        help="the same clips tracked without a person model (avhead corpus build ... "
        "--person none), same split",
    )
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/paper_numbers"))
    ap.add_argument("--figure", default=str(ROOT / "docs/images/fig5.png"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    logging.getLogger("avhead").setLevel(logging.WARNING)
    choice = tuned()
    corpus = Corpus.open(args.corpus)
    store = FeatureStore(corpus)
    train, test = split_ids(corpus, "train"), split_ids(corpus, "test")
    models_dir = Path(args.models)
    paper_cfg = FeatureConfig()
    floor, sigma = choice["floor"], choice["paper_smoothing"]
    paper = replace(PAPER_TRAINING, covariance_floor=floor)
    # (name, training ids, features, hyper-parameters, smoothing of the (+) row, extra)
    runs = [("paper", train, paper_cfg, replace(paper, random_state=s), sigma, {}) for s in SEEDS]
    runs += [
        (
            "paper-floor1e-3",
            train,
            paper_cfg,
            replace(PAPER_TRAINING, covariance_floor=1e-3),
            sigma,
            {},
        ),
        (
            "diag",
            train,
            paper_cfg,
            replace(PAPER_TRAINING, covariance="diag", covariance_floor=floor),
            sigma,
            {},
        ),
        (
            "diag-floor1e-3",
            train,
            paper_cfg,
            replace(PAPER_TRAINING, covariance="diag", covariance_floor=1e-3),
            sigma,
            {},
        ),
        (
            f"best-{choice['best_name']}",
            train,
            choice["best_features"],
            choice["best_hyper"],
            choice["best_smoothing"],
            {"beyond_paper": choice["best_note"]},
        ),
    ]
    lost_train, lost_test = lost_clips(corpus, train), lost_clips(corpus, test)
    if lost_train:
        kept = [i for i in train if i not in lost_train]
        runs.append(("paper-no-lost", kept, paper_cfg, paper, sigma, {"left_out": lost_train}))
    docs, fitted = [], {}
    for name, ids, cfg, hyper, smoothing, extra in runs:
        model = get_model(name, store, ids, cfg, hyper, models_dir=models_dir, retrain=args.retrain)
        fitted[(name, hyper.random_state)] = model
        doc = evaluate_all(name, model, store, test, smoothing, extra)
        docs.append(doc)
        mm = doc["results"]["mmse/conditional"]["mean"]
        print(
            f"{name:24s} seed {hyper.random_state}: MMSE ACC {mm['acc']:.3f} AMSE {mm['amse']:.3f}",
            flush=True,
        )
    model0 = fitted[("paper", 0)]
    if lost_test:
        clean = [i for i in test if i not in lost_test]
        docs.append(
            evaluate_all(
                "paper, test without lost-frame clips",
                model0,
                store,
                clean,
                sigma,
                {"left_out_of_test": lost_test, "n_test": len(clean)},
            )
        )
    if args.noperson_corpus:
        other = Corpus.open(args.noperson_corpus)
        if split_ids(other, "test") != test:
            raise SystemExit(f"{other.root} has another test split than {corpus.root}")
        ostore = FeatureStore(other)
        model = get_model(
            "paper-noperson",
            ostore,
            split_ids(other, "train"),
            paper_cfg,
            paper,
            models_dir=models_dir,
            retrain=args.retrain,
        )
        docs.append(
            evaluate_all(
                "paper-noperson",
                model,
                ostore,
                test,
                sigma,
                {
                    "corpus": portable_path(other.root, base=ROOT),
                    "person_model": "none (per-clip first frame)",
                },
            )
        )
    seed_docs = [d for d in docs if d["name"] == "paper"]
    spread = {}
    for key in ("hmmi/random", "hmmi/conditional", "mmse/conditional"):
        accs = [d["results"][key]["mean"]["acc"] for d in seed_docs]
        amses = [d["results"][key]["mean"]["amse"] for d in seed_docs]
        spread[key] = {
            "acc_mean": float(np.mean(accs)),
            "acc_sd": float(np.std(accs)),
            "amse_mean": float(np.mean(amses)),
            "amse_sd": float(np.std(amses)),
        }
    test_feats = store.get(paper_cfg, test)
    doc = {
        "corpus": portable_path(corpus.root, base=ROOT),
        "paper": PAPER,
        "visual_names": list(corpus.visual_names),
        "n_train": len(train),
        "n_test": len(test),
        "n_test_frames": int(sum(len(f.visual) for f in test_feats)),
        "test_ids": test,
        "tuning": {
            "source": str(TUNING.relative_to(ROOT)),
            "floor": floor,
            "paper_smoothing_frames": sigma,
            "best": choice["best_name"],
            "best_note": choice["best_note"],
            "best_smoothing_frames": choice["best_smoothing"],
            "best_cv_mmse": {
                k: {"acc": v["acc"], "amse": v["amse"]} for k, v in choice["best_cv"].items()
            },
        },
        "aggregations": {
            "mean": "mean over test utterances of per-utterance values (eqs. 6-7 per utterance)",
            "pooled": "eqs. 6-7 once over all test frames",
            "triples": (
                "mean over groups of 3 consecutive test utterances (sorted ids), concatenated"
            ),
            "amse_offset_removed": (
                "diagnostic, not eq. 6: mean per-utterance AMSE after shifting each estimate "
                "to the true mean of its utterance"
            ),
        },
        "seed_spread": {
            "seeds": list(SEEDS),
            "acc_sem_mmse": seed_docs[0]["results"]["mmse/conditional"]["mean"]["acc_sem"],
            **spread,
        },
        "models": docs,
    }
    if args.figure:
        best_name = f"best-{choice['best_name']}"
        best_sigma = choice["best_smoothing"]
        curves = [
            {
                "model": model0,
                "method": "hmmi",
                "init": "random",
                "smoothing": 0.0,
                "label": "paper's method: HMMI, random start",
                "short": "HMMI-random",
                "color": "tab:red",
                "style": "-",
            },
            {
                "model": fitted[(best_name, choice["best_hyper"].random_state)],
                "method": "mmse",
                "init": "conditional",
                "smoothing": best_sigma,
                "label": f"best (+): {choice['best_note'].split(' (')[0]}, MMSE, "
                f"smoothed σ = {best_sigma:g} frame",
                "short": "best",
                "color": "tab:blue",
                "style": "--",
            },
        ]
        doc["figure"] = figure(corpus, test[:FIG_UTTERANCES], Path(args.figure), curves)
    base = Path(args.out)
    atomic_write_text(base.with_suffix(".json"), json.dumps(doc, indent=1) + "\n")
    md = markdown(doc)
    atomic_write_text(base.with_suffix(".md"), md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
