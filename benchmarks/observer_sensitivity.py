"""Does the model observer notice broken syntheses? (docs/observer.md, "Sensitivity").

Builds the stimulus set of a protocol with a model, and the same set four more times with a
deliberately broken synthesis (``avhead stimuli build --degrade``: lips that never close,
parameters 200 ms late, frozen at rest, time-reversed), scores every set with ``avhead
observe`` (one shared cache: the natural and audio-only clips are the same bytes in every set
and are tracked once), and tabulates, for each synthesis, the visual-only accuracy of both
synthetic conditions and C_S / C_V, with the paired bootstrap interval (over tokens) of the
drop from the real synthesis. Also: natural against synthetic-from-audio visual-only accuracy,
audio-only visual accuracy against chance, and the audio recogniser's accuracy against SNR.

    AVHEAD_DATA=... python benchmarks/observer_sensitivity.py --model MODEL \\
        [--protocol protocols/grid-letters.toml] [--real STIMULI] --work DIR
    AVHEAD_DATA=... python benchmarks/observer_sensitivity.py --folds 5 --corpus CORPUS \\
        --per-label 3 --work DIR

With ``--folds K`` the benchmark cross-fits: the sentences holding a token of the response set
are dealt into K folds (balanced per label, seeded), and for each fold an AV-HMM is trained on
the corpus without that fold's sentences (``avhead train``, the README's N=28 M=5 t_c=3) and
the fold's set is built from them with that model (``max_per_label = --per-label``). Every
token is then unseen by the model that synthesises it, and the K sets together hold K times
the tokens of one set: the intervals are over all of them (the tokens are pooled).

Besides accuracy (0/1 per trial, or equal credit among tied labels), each synthesis is scored
by the **posterior of the true label** (the observer's probability for the right answer, a
proper score that moves before the decision flips; visual-only, and audio-visual over the SNRs).

Writes ``benchmarks/results/observer_sensitivity.json`` and prints the tables (markdown).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
VARIANTS = ("real", "lips-open", "delay", "frozen", "reversed")
SYNTHETIC = ("synthetic_audio", "synthetic_true")


def _avhead(*args: str) -> None:
    cmd = [sys.executable, "-m", "avhead", "-q", *args]
    print("$", " ".join(cmd[2:]), flush=True)
    subprocess.run(cmd, check=True)


def _per_token(post: pd.DataFrame, condition: str, column: str) -> pd.Series:
    sub = post[post["condition"] == condition]
    return sub.groupby("token")[column].mean()


def _paired(real: pd.Series, other: pd.Series, *, rng, n=4000) -> tuple[float, float, float]:
    """Mean drop real - other over tokens, with a 95 % percentile bootstrap interval."""
    tokens = sorted(set(real.index) & set(other.index))
    d = real.loc[tokens].to_numpy(float) - other.loc[tokens].to_numpy(float)
    boot = d[rng.integers(0, d.size, size=(n, d.size))].mean(axis=1)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    return float(d.mean()), float(lo), float(hi)


def _true_posterior(post: pd.DataFrame, prefix: str) -> pd.Series:
    """The posterior of each trial's true label (columns ``<prefix><label>``)."""
    values = np.full(len(post), np.nan)
    for label in post["label"].unique():
        rows = (post["label"] == label).to_numpy()
        values[rows] = post.loc[rows, f"{prefix}{label}"].to_numpy(float)
    return pd.Series(values, index=post.index)


def _pooled_table1(post: pd.DataFrame, *, rng, n: int = 4000) -> list[dict]:
    """C_A, C_N, C_S, C_V (and the synthetic_true variants) per SNR from pooled decisions,
    with 95 % percentile intervals over tokens (a token's conditions resampled together)."""
    from analysis.intelligibility import visual_contribution

    post = post.assign(correct=(post["decision"] == post["label"]).astype(float))
    rows = []
    for snr, sub in post.groupby("snr_db"):
        wide = sub.pivot_table(index="token", columns="condition", values="correct")
        wide = wide.dropna()
        cols = {
            "C_A": "audio_only", "C_N": "natural", "C_S": "synthetic_audio",
            "C_S_true": "synthetic_true",
        }  # fmt: skip
        arr = wide[[cols[k] for k in cols]].to_numpy(float)
        boot = arr[rng.integers(0, len(arr), size=(n, len(arr)))].mean(axis=1)

        def cv(m, s_col):
            return visual_contribution(c_a=m[..., 0], c_n=m[..., 1], c_s=m[..., s_col])

        mean = arr.mean(axis=0)
        row = {"snr_db": float(snr), "n_tokens": len(arr)}
        for i, key in enumerate(cols):
            row[key] = float(mean[i])
            row[key + "_lo"], row[key + "_hi"] = (
                float(x) for x in np.quantile(boot[:, i], [0.025, 0.975])
            )
        for key, col in (("C_V", 2), ("C_V_true", 3)):
            row[key] = float(cv(mean, col))
            values = np.asarray(cv(boot, col), dtype=float)
            values = values[np.isfinite(values)]
            row[key + "_lo"], row[key + "_hi"] = (
                float(x) for x in np.quantile(values, [0.025, 0.975])
            )
        rows.append(row)
    return rows


def _make_folds(args, work: Path) -> list[tuple[Path, Path, Path, None]]:
    """Per fold: (model, protocol, work folder, None), trained and written when missing."""
    import tomllib

    protocol_text = Path(args.protocol).read_text()
    spec = tomllib.loads(protocol_text)
    words = {str(w).lower(): label for label, w in spec["tokens"]["words"].items()}
    corpus = Path(args.corpus)
    doc = json.loads((corpus / "corpus.json").read_text())
    by_label: dict[str, list[str]] = {}
    for utt in doc["utterances"]:
        found = {words[w[2].lower()] for w in utt.get("words", []) if w[2].lower() in words}
        for label in found:
            by_label.setdefault(label, []).append(utt["id"])
    rng = np.random.default_rng(args.seed)
    fold_of: dict[str, int] = {}
    for label in sorted(by_label):
        ids = sorted(set(by_label[label]) - set(fold_of))
        start = int(rng.integers(args.folds))
        for i, j in enumerate(rng.permutation(len(ids))):
            fold_of[ids[j]] = (start + i) % args.folds
    folds = []
    for k in range(args.folds):
        fold_work = work / f"fold{k}"
        fold_corpus = fold_work / "corpus"
        fold_corpus.mkdir(parents=True, exist_ok=True)
        for entry in corpus.iterdir():  # the tracked data is shared, only the split differs
            link = fold_corpus / entry.name
            if entry.name != "corpus.json" and not link.exists():
                link.symlink_to(entry.resolve())
        test = sorted(u for u, f in fold_of.items() if f == k)
        (fold_work / "test.txt").write_text("".join(f"{u}\n" for u in test))
        fold_doc = dict(doc)
        fold_doc["split"] = {"method": "list", "test_list": str(fold_work / "test.txt")}
        fold_doc["utterances"] = [
            {**u, "split": "test" if fold_of.get(u["id"]) == k else "train"}
            for u in doc["utterances"]
        ]
        text = json.dumps(fold_doc, indent=1) + "\n"
        manifest = fold_corpus / "corpus.json"
        if not manifest.is_file() or manifest.read_text() != text:
            manifest.write_text(text)
        model = fold_work / "model.avhmm"
        if not model.is_file():
            _avhead("train", "--corpus", str(fold_corpus), "-o", str(model))
        protocol = fold_work / "protocol.toml"
        fold_text, count = re.subn(
            r"(?m)^max_per_label\s*=\s*\d+", f"max_per_label = {args.per_label}", protocol_text
        )
        if count != 1:
            raise SystemExit(f"{args.protocol}: expected one max_per_label line, found {count}")
        protocol.write_text(fold_text)
        folds.append((model, protocol, fold_work, None))
    return folds


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", help="the AV-HMM (without --folds)")
    parser.add_argument("--folds", type=int, default=1, help="cross-fit over K folds")
    parser.add_argument("--corpus", help="with --folds: the tracked corpus (corpus.json)")
    parser.add_argument(
        "--per-label", type=int, default=4, help="with --folds: tokens per label per fold"
    )
    parser.add_argument("--seed", type=int, default=0, help="with --folds: dealing seed")
    parser.add_argument("--protocol", default=str(REPO / "protocols" / "grid-letters.toml"))
    parser.add_argument("--real", help="an already built set of the protocol with the model")
    parser.add_argument("--work", required=True)
    parser.add_argument(
        "--output", default=str(REPO / "benchmarks/results/observer_sensitivity.json")
    )
    args = parser.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    cache = work / "observer-cache"
    started = time.perf_counter()
    if args.folds > 1:
        if not args.corpus:
            parser.error("--folds needs --corpus")
        folds = _make_folds(args, work)
    else:
        if not args.model:
            parser.error("--model is needed (or --folds K --corpus C)")
        folds = [(Path(args.model), Path(args.protocol), work, args.real)]
    posts, summaries = {v: [] for v in VARIANTS}, {v: [] for v in VARIANTS}
    for k, (model, protocol, fold_work, real_set) in enumerate(folds):
        for variant in VARIANTS:
            stimuli = (
                Path(real_set) if variant == "real" and real_set else fold_work / f"sets/{variant}"
            )
            if not (stimuli / "manifest.json").is_file():
                extra = [] if variant == "real" else ["--degrade", variant]
                _avhead(
                    "stimuli", "build", str(protocol), "--model", str(model), "-o", str(stimuli),
                    *extra,
                )  # fmt: skip
            out = fold_work / f"observe/{variant}"
            if not (out / "summary.json").is_file():
                _avhead(
                    "observe", str(stimuli), "-o", str(out), "--cache", str(cache), "--no-report"
                )
            post = pd.read_csv(out / "posteriors.csv")
            post["fold"] = k
            posts[variant].append(post)
            summaries[variant].append(json.loads((out / "summary.json").read_text()))
    posts = {v: pd.concat(p, ignore_index=True) for v, p in posts.items()}
    for post in posts.values():
        post["p_true"] = _true_posterior(post, "p_")
        post["pv_true"] = _true_posterior(post, "pv_")
    rng = np.random.default_rng(0)
    rows = []
    real = posts["real"]
    real["correct"] = real["decision"] == real["label"]
    for variant in VARIANTS:
        post = posts[variant]
        post["correct"] = post["decision"] == post["label"]
        for cond in SYNTHETIC:
            row = {"synthesis": variant, "condition": cond}
            vis = _per_token(post, cond, "visual_credit")
            row["visual_accuracy"] = float(vis.mean())
            acc = _per_token(post, cond, "correct")
            row["av_accuracy"] = float(acc.mean())
            pv = _per_token(post, cond, "pv_true")
            pav = _per_token(post, cond, "p_true")
            row["visual_p_true"], row["av_p_true"] = float(pv.mean()), float(pav.mean())
            row["n_tokens"] = int(vis.size)
            if variant != "real":
                row["visual_drop"] = _paired(_per_token(real, cond, "visual_credit"), vis, rng=rng)
                row["av_drop"] = _paired(_per_token(real, cond, "correct"), acc, rng=rng)
                row["visual_p_drop"] = _paired(_per_token(real, cond, "pv_true"), pv, rng=rng)
                row["av_p_drop"] = _paired(_per_token(real, cond, "p_true"), pav, rng=rng)
            rows.append(row)
    t1 = (
        {v: summaries[v][0]["table1"] for v in VARIANTS}
        if len(folds) == 1
        else {v: _pooled_table1(posts[v], rng=rng) for v in VARIANTS}
    )
    nat = _per_token(real, "natural", "visual_credit")
    syn = _per_token(real, "synthetic_audio", "visual_credit")
    aud = _per_token(real, "audio_only", "visual_credit")
    checks = {
        "natural_minus_synthetic_audio_visual": _paired(nat, syn, rng=rng),
        "audio_only_visual_accuracy": float(aud.mean()),
        "chance": 1.0 / len(summaries["real"][0]["recognisers"]["training_tokens_per_label"]),
        "audio_cv_by_snr": [
            {k: v for k, v in s["recognisers"]["audio"].items() if k != "chosen"}
            for s in summaries["real"]
        ],
        "audio_on_clips": [s["audio"] for s in summaries["real"]],
        "recognisers": [s["recognisers"] for s in summaries["real"]],
    }
    result = {
        "benchmark": "observer_sensitivity",
        "protocol": os.path.relpath(args.protocol, REPO),
        "model": os.path.basename(args.model) if args.folds == 1 else None,
        "folds": args.folds,
        "per_label": args.per_label if args.folds > 1 else None,
        "tokens": int(posts["real"]["token"].nunique()),
        "rows": rows,
        "table1": t1,
        "checks": checks,
        "seconds": round(time.perf_counter() - started, 1),
        "load_average": os.getloadavg(),
        "cpu_count": os.cpu_count(),
    }
    Path(args.output).write_text(json.dumps(result, indent=1, default=str) + "\n")

    def iv(t):
        return f"{t[0]:+.3f} [{t[1]:+.2f}, {t[2]:+.2f}]"

    for title, (vis, vis_drop, av, av_drop) in {
        "accuracy": ("visual_accuracy", "visual_drop", "av_accuracy", "av_drop"),
        "P(true)": ("visual_p_true", "visual_p_drop", "av_p_true", "av_p_drop"),
    }.items():
        print(
            f"\n| synthesis | condition | visual-only {title} | drop (paired 95 % CI) "
            f"| AV {title} (all SNRs) | drop (paired 95 % CI) |"
        )
        print("|:--|:--|--:|--:|--:|--:|")
        for r in rows:
            vd = iv(r[vis_drop]) if vis_drop in r else "–"
            ad = iv(r[av_drop]) if av_drop in r else "–"
            print(
                f"| {r['synthesis']} | {r['condition']} | {r[vis]:.3f} | {vd} "
                f"| {r[av]:.3f} | {ad} |"
            )
    print("\n| synthesis | SNR | C_S | C_V | C_S (true) | C_V (true) |")
    print("|:--|--:|--:|--:|--:|--:|")
    for v in VARIANTS:
        for r in t1[v]:
            cells = [
                f"{r[k]:.3f} [{r[k + '_lo']:.2f}, {r[k + '_hi']:.2f}]"
                for k in ("C_S", "C_V", "C_S_true", "C_V_true")
            ]
            print(f"| {v} | {r['snr_db']:g} dB | " + " | ".join(cells) + " |")
    diff = iv(checks["natural_minus_synthetic_audio_visual"])
    print(f"\nnatural - synthetic_audio visual accuracy: {diff}")
    aud_v, chance = checks["audio_only_visual_accuracy"], checks["chance"]
    print(f"audio-only visual accuracy {aud_v:.3f} (chance {chance:.3f})")
    for k, cv in enumerate(checks["audio_cv_by_snr"]):
        print(f"audio recogniser (fold {k}), cross-validated accuracy by SNR:", cv)
    print(f"{result['tokens']} tokens in {args.folds} fold(s)")
    print(f"wrote {args.output} in {result['seconds']} s (load average {result['load_average']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
