"""The paper's model-quality figures (AMSE, ACC; section 6.1, Fig. 5) on GRID speaker s1.

    nice -n 10 python benchmarks/paper_numbers.py --corpus /work/cache/corpus-s1

Trains (or reuses, from ``--models``, default ``/work/cache/models``) the AV-HMMs below on
the corpus's ``train`` split and scores them on its ``test`` split, which nothing else
reads (choices were made by ``benchmarks/paper_tuning.py`` on the training split):

- ``paper``: N = 28, M = 5, t_c = 3, full covariances, the paper's audio features, with the
  covariance floor chosen by cross-validation (``FLOOR``); k-means seeds 0, 1, 2;
- ``paper-floor1e-3``: the same with the former default floor 1e-3 (over-fitted);
- ``diag``: diagonal covariances, for contrast (floors ``FLOOR`` and 1e-3);
- ``paper-no-lost``: ``paper`` without the training clips that have lost tracker frames;

each with HMM inversion from the random start (the paper's) and from the conditional start,
MMSE and Viterbi, and the MMSE estimate smoothed by a Gaussian of ``SMOOTH`` frames (not in
the paper). AMSE (eq. 6) and ACC (eq. 7) per parameter and overall, aggregated as the mean
over utterances of per-utterance values (eqs. 6-7 per utterance; the headline), pooled over
all test frames, and over groups of 3 consecutive test utterances concatenated (as the
paper's Fig. 5 shows 3 sentences). ``--noperson-corpus`` adds the same model trained and
scored on a corpus tracked without the person model.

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
    ROOT,
    FeatureStore,
    Hyper,
    get_model,
    split_ids,
)

from analysis.metrics import acc, amse, utterance_scores
from avhead._atomic import atomic_write_text
from avhead.corpus.format import Corpus
from avhead.features import FeatureConfig
from avhead.model import SpeechModel

_log = logging.getLogger("paper_numbers")

#: covariance floor of the paper's configuration, chosen by benchmarks/paper_tuning.py
FLOOR = 1.0
#: Gaussian smoothing (frames) of the "smoothed" rows, chosen by benchmarks/paper_tuning.py
SMOOTH = 1.0
SEEDS = (0, 1, 2)
METHODS = (
    ("hmmi", "random", 0.0, "HMMI, random start (paper)"),
    ("hmmi", "conditional", 0.0, "HMMI, conditional start"),
    ("mmse", "conditional", 0.0, "MMSE"),
    ("viterbi", "conditional", 0.0, "Viterbi"),
    ("mmse", "conditional", SMOOTH, f"MMSE + smoothing {SMOOTH:g} frame (+)"),
)
FIG_UTTERANCES = 3


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d

    return x if sigma <= 0 else gaussian_filter1d(x, sigma, axis=0, mode="nearest")


def estimates(model: SpeechModel, feats, method: str, init: str, sigma: float):
    return [
        _smooth(model.visual_from_features(f.audio, method=method, init=init), sigma) for f in feats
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
    return {
        "mean": {
            "acc": float(acc(true, est)),
            "amse": float(amse(true, est)),
            "acc_per_parameter": named(acc(true, est, per_parameter=True)),
            "amse_per_parameter": named(amse(true, est, per_parameter=True)),
            "acc_sem": float(np.std(np.nanmean(per_utt_acc, axis=1)) / np.sqrt(len(true))),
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


def evaluate_all(name, model, store, test_ids, extra=None) -> dict:
    feats = store.get(model.feature_config, test_ids)
    true = [f.visual for f in feats]
    rows = {}
    for method, init, sigma, label in METHODS:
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
            f"{m['covariance']}, floor {m['covariance_floor']:g}, seed {m['random_state']})"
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
    if doc.get("seed_spread"):
        s = doc["seed_spread"]
        lines += [
            "",
            f"Seeds {s['seeds']} of `paper` (k-means start), MMSE: ACC {s['acc_mean']:.3f} "
            f"± {s['acc_sd']:.3f}, AMSE {s['amse_mean']:.3f} ± {s['amse_sd']:.3f} (mean ± sd "
            f"over seeds); standard error of the mean ACC over test utterances "
            f"{s['acc_sem']:.3f}.",
        ]
    return "\n".join(lines) + "\n"


def figure(model: SpeechModel, corpus: Corpus, ids: list[str], out: Path, method) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from avhead.training import utterance_features

    waves, true, est, bounds = [], [], [], [0.0]
    sr_out = 11025
    for utt_id in ids:
        utt = corpus[utt_id]
        y, sr = utt.load_audio()
        from avhead.features.io import resample

        y = resample(y, orig_sr=sr, target_sr=sr_out) if sr != sr_out else y
        n = round(utt.n_frames / corpus.fps * sr_out)
        waves.append(np.pad(y, (0, max(0, n - len(y))))[:n])
        f = utterance_features(utt, config=model.feature_config)
        true.append(f.visual)
        est.append(estimates(model, [f], *method[:3])[0])
        bounds.append(bounds[-1] + utt.n_frames / corpus.fps)
    wave = np.concatenate(waves)
    t_true, t_est = np.concatenate(true), np.concatenate(est)
    t = (np.arange(len(t_true)) + 0.5) / corpus.fps
    labels = {
        "AUV0": "AUV0 upper lip raiser",
        "AUV11": "AUV11 jaw drop",
        "AUV2": "AUV2 lip stretcher",
        "AUV14": "AUV14 lip corner depressor",
    }
    fig, axes = plt.subplots(5, 1, figsize=(9.0, 8.0), sharex=True)
    axes[0].plot(np.arange(len(wave)) / sr_out, wave, color="0.3", lw=0.4)
    axes[0].set_ylabel("speech")
    axes[0].set_yticks([])
    per = [utterance_scores(a, b)[1] for a, b in zip(true, est, strict=True)]
    for i, utt_id in enumerate(ids):
        axes[0].text(
            (bounds[i] + bounds[i + 1]) / 2,
            1.02,
            f"{utt_id}: " + " ".join(w.word for w in corpus[utt_id].words),
            transform=axes[0].get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    for r, ax in enumerate(axes[1:]):
        name = model.visual_names[r]
        ax.plot(t, t_true[:, r], color="black", lw=1.6, label="true (tracked)")
        ax.plot(t, t_est[:, r], color="tab:red", lw=1.2, label="estimated from speech")
        ax.set_ylabel(labels.get(name, name), fontsize=8)
        ax.grid(alpha=0.3)
        accs = ", ".join(f"{p[r]:.2f}" for p in per)
        ax.text(
            0.995,
            0.96,
            f"ACC per sentence {accs}",
            transform=ax.transAxes,
            ha="right",
            va="top",
            fontsize=7,
            color="0.25",
        )
    for ax in axes:
        for b in bounds[1:-1]:
            ax.axvline(b, color="0.6", lw=0.8, ls=":")
    axes[-1].set_xlabel("time (s)")
    handles, names = axes[1].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.suptitle(
        f"Held-out GRID s1 sentences {', '.join(ids)}: {method[3] if len(method) > 3 else ''}",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.03, 1, 0.97))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=72)
    plt.close(fig)
    return {
        "file": str(out.relative_to(ROOT)) if out.is_relative_to(ROOT) else str(out),
        "utterances": ids,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--corpus", default="/work/cache/corpus-s1")
    ap.add_argument("--models", default=str(DEFAULT_MODELS), help="model cache folder")
    ap.add_argument("--retrain", action="store_true", help="ignore cached models")
    ap.add_argument(
        "--noperson-corpus", help="a corpus of the same clips tracked without a person model"
    )
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/paper_numbers"))
    ap.add_argument("--figure", default=str(ROOT / "docs/images/fig5.png"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    logging.getLogger("avhead").setLevel(logging.WARNING)
    corpus = Corpus.open(args.corpus)
    store = FeatureStore(corpus)
    train, test = split_ids(corpus, "train"), split_ids(corpus, "test")
    models_dir = Path(args.models)
    paper_cfg = FeatureConfig()
    paper = Hyper(covariance_floor=FLOOR)
    runs = [("paper", train, paper_cfg, replace(paper, random_state=s), {}) for s in SEEDS]
    runs += [
        ("paper-floor1e-3", train, paper_cfg, Hyper(covariance_floor=1e-3), {}),
        ("diag", train, paper_cfg, Hyper(covariance="diag", covariance_floor=FLOOR), {}),
        ("diag-floor1e-3", train, paper_cfg, Hyper(covariance="diag", covariance_floor=1e-3), {}),
    ]
    lost = lost_clips(corpus, train)
    if lost:
        kept = [i for i in train if i not in lost]
        runs.append(("paper-no-lost", kept, paper_cfg, paper, {"left_out": lost}))
    docs = []
    fitted = {}
    for name, ids, cfg, hyper, extra in runs:
        model = get_model(name, store, ids, cfg, hyper, models_dir=models_dir, retrain=args.retrain)
        fitted[(name, hyper.random_state)] = model
        doc = evaluate_all(name, model, store, test, extra)
        docs.append(doc)
        mm = doc["results"]["mmse/conditional"]["mean"]
        print(
            f"{name:18s} seed {hyper.random_state}: MMSE ACC {mm['acc']:.3f} AMSE {mm['amse']:.3f}",
            flush=True,
        )
    if args.noperson_corpus:
        other = Corpus.open(args.noperson_corpus)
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
                split_ids(other, "test"),
                {"corpus": str(other.root)},
            )
        )
    seed_docs = [d for d in docs if d["name"] == "paper"]
    accs = [d["results"]["mmse/conditional"]["mean"]["acc"] for d in seed_docs]
    amses = [d["results"]["mmse/conditional"]["mean"]["amse"] for d in seed_docs]
    test_feats = store.get(paper_cfg, test)
    doc = {
        "corpus": str(corpus.root),
        "paper": PAPER,
        "visual_names": list(corpus.visual_names),
        "n_train": len(train),
        "n_test": len(test),
        "n_test_frames": int(sum(len(f.visual) for f in test_feats)),
        "test_ids": test,
        "floor": FLOOR,
        "smoothing_frames": SMOOTH,
        "aggregations": {
            "mean": "mean over test utterances of per-utterance values (eqs. 6-7 per utterance)",
            "pooled": "eqs. 6-7 once over all test frames",
            "triples": (
                "mean over groups of 3 consecutive test utterances (sorted ids), concatenated"
            ),
        },
        "seed_spread": {
            "seeds": list(SEEDS),
            "method": "mmse",
            "acc_mean": float(np.mean(accs)),
            "acc_sd": float(np.std(accs)),
            "amse_mean": float(np.mean(amses)),
            "amse_sd": float(np.std(amses)),
            "acc_sem": seed_docs[0]["results"]["mmse/conditional"]["mean"]["acc_sem"],
        },
        "models": docs,
    }
    if args.figure:
        fig_ids = test[:FIG_UTTERANCES]
        doc["figure"] = figure(
            fitted[("paper", 0)],
            corpus,
            fig_ids,
            Path(args.figure),
            ("mmse", "conditional", SMOOTH, f"MMSE + smoothing {SMOOTH:g} frame"),
        )
    base = Path(args.out)
    atomic_write_text(base.with_suffix(".json"), json.dumps(doc, indent=1) + "\n")
    md = markdown(doc)
    atomic_write_text(base.with_suffix(".md"), md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
