"""``avhead observe``: score a stimulus set with the model observer and write its report.

Outputs (``OUT/``, every file marked MODEL OBSERVER; docs/observer.md describes them):

- ``posteriors.csv``: per main clip the audio-visual decision and posterior over the response
  set (``p_*``), the visual-only (``pv_*``) and audio-only (``pa_*``) posteriors and decisions;
- ``responses.csv``: the decisions as a response table (one pseudo-participant per token);
- ``table1.md``, ``observer.md``, ``summary.json``: objective C_A, C_N, C_S (both synthetic
  variants), C_V per SNR with percentile bootstrap intervals over tokens; visual-only accuracy
  per condition and viseme class; audio accuracy per SNR; cross-validated recogniser accuracy;
- ``visual_only.csv``, ``audio.csv``, ``confusions_visual.csv``: the tables in full;
- ``report/``: the responses report of :mod:`analysis.report` on the decisions, bannered.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.errors import AnalysisError
from avhead._atomic import atomic_write_text

__all__ = ["BANNER", "ObserveResult", "observe_stimuli", "bootstrap_table1", "visual_only_table"]

_log = logging.getLogger(__name__)

BANNER = "MODEL OBSERVER"
CONDITIONS = ("audio_only", "natural", "synthetic_audio", "synthetic_true")
SUMMARY_FORMAT = "avhead-observer-summary"


@dataclass(frozen=True)
class ObserveResult:
    """What ``avhead observe`` wrote.

    Parameters
    ----------
    out_dir : Path
        The output folder.
    trials : DataFrame
        Per-clip rows.
    summary : dict
        ``summary.json``.
    """

    out_dir: Path
    trials: pd.DataFrame
    summary: dict


def _cv(c_a: float, c_n: float, c_s: float) -> float:
    return float("nan") if c_a >= 1.0 else 1.0 - (c_n - c_s) / (1.0 - c_a)


def bootstrap_table1(
    trials: pd.DataFrame, *, n_resamples: int = 2000, seed: int = 0, confidence: float = 0.95
) -> pd.DataFrame:
    """C_A, C_N, C_S (both variants), C_V per SNR, percentile bootstrap over tokens (paired).

    Parameters
    ----------
    trials : DataFrame
        Per-clip rows with ``correct``.
    n_resamples : int, optional
        Bootstrap resamples.
    seed : int, optional
        Seed.
    confidence : float, optional
        Interval level.

    Returns
    -------
    DataFrame
        One row per SNR.
    """
    tokens = sorted(trials["token"].unique())
    tindex = {t: i for i, t in enumerate(tokens)}
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(tokens), size=(n_resamples, len(tokens)))
    counts = np.stack([np.bincount(d, minlength=len(tokens)) for d in draws])  # (B, n_tok)
    alpha = (1.0 - confidence) / 2.0
    rows = []
    for snr in sorted(trials["snr_db"].unique(), reverse=True):
        cell = trials[trials["snr_db"] == snr]
        acc: dict[str, tuple[float, np.ndarray]] = {}
        for cond in CONDITIONS:
            sub = cell[cell["condition"] == cond]
            if sub.empty:
                continue
            hits = np.zeros(len(tokens))
            n = np.zeros(len(tokens))
            for tok, ok in zip(sub["token"], sub["correct"], strict=True):
                hits[tindex[tok]] += ok
                n[tindex[tok]] += 1
            point = hits.sum() / n.sum()
            with np.errstate(invalid="ignore", divide="ignore"):
                boot = (counts @ hits) / (counts @ n)
            acc[cond] = (point, boot)
        row = {"snr_db": float(snr)}
        for cond, sym in (
            ("audio_only", "C_A"),
            ("natural", "C_N"),
            ("synthetic_audio", "C_S"),
            ("synthetic_true", "C_S_true"),
        ):
            if cond in acc:
                p, b = acc[cond]
                row[sym] = p
                row[f"{sym}_lo"], row[f"{sym}_hi"] = np.nanquantile(b, [alpha, 1 - alpha])
        for cond, sym in (("synthetic_audio", "C_V"), ("synthetic_true", "C_V_true")):
            if all(c in acc for c in ("audio_only", "natural", cond)):
                ca, cn, cs = (acc[c] for c in ("audio_only", "natural", cond))
                row[sym] = _cv(ca[0], cn[0], cs[0])
                with np.errstate(invalid="ignore", divide="ignore"):
                    boot = 1.0 - (cn[1] - cs[1]) / (1.0 - ca[1])
                boot = boot[np.isfinite(boot)]
                lo, hi = np.quantile(boot, [alpha, 1 - alpha]) if boot.size else (np.nan, np.nan)
                row[f"{sym}_lo"], row[f"{sym}_hi"] = lo, hi
        rows.append(row)
    return pd.DataFrame(rows)


def _viseme_of(labels) -> dict[str, str]:
    from perceptual.phonetics import LabelSet

    ls = LabelSet.from_labels(labels)
    if not ls.splits:
        return {lab: lab for lab in labels}
    table = ls.feature_of("viseme")
    return {lab: table[ls.consonant[lab]] for lab in labels}


def visual_only_table(
    trials: pd.DataFrame, labels, *, n_resamples: int = 2000, seed: int = 0
) -> pd.DataFrame:
    """Visual-only accuracy per condition and viseme class (bilabial first), over tokens.

    The picture of a (token, condition) is the same at every SNR, so each token counts once
    per condition. ``accuracy``: the visual decision is the label; ``viseme_accuracy``: it is
    in the stimulus's viseme class (labels tied for best share the credit, so a still mouth
    scores chance). Percentile bootstrap intervals over tokens.

    Parameters
    ----------
    trials : DataFrame
        Per-clip rows.
    labels : sequence of str
        The response labels.
    n_resamples : int, optional
        Bootstrap resamples.
    seed : int, optional
        Seed.

    Returns
    -------
    DataFrame
        One row per condition and viseme class.
    """
    from analysis.observer.observer import _class_order

    vis = _viseme_of(labels)
    one = trials.sort_values("snr_db", ascending=False).drop_duplicates(["token", "condition"])
    best = one["visual_best"].astype(str).str.split()
    one = one.assign(
        viseme=one["label"].map(vis),
        ok=one["visual_credit"].astype(float),
        ok_class=[
            sum(vis[b] == vis[lab] for b in bs) / len(bs)
            for bs, lab in zip(best, one["label"], strict=True)
        ],
    )
    rng = np.random.default_rng(seed)
    rows = []
    for cond in [c for c in CONDITIONS if c in set(one["condition"])]:
        sub = one[one["condition"] == cond]
        for cls in ["all", *_class_order(set(sub["viseme"]))]:
            part = sub if cls == "all" else sub[sub["viseme"] == cls]
            row = {"condition": cond, "viseme": cls, "n_tokens": len(part)}
            for col, name in (("ok", "accuracy"), ("ok_class", "viseme_accuracy")):
                x = part[col].to_numpy(float)
                boot = x[rng.integers(0, x.size, size=(n_resamples, x.size))].mean(axis=1)
                row[name] = float(x.mean())
                row[f"{name}_lo"], row[f"{name}_hi"] = np.quantile(boot, [0.025, 0.975])
            rows.append(row)
    chance = 1.0 / len(labels)
    table = pd.DataFrame(rows)
    table["chance"] = chance
    table["viseme_chance"] = table["viseme"].map(
        lambda c: 1.0 if c == "all" else sum(v == c for v in vis.values()) / len(labels)
    )
    return table


def audio_table(trials: pd.DataFrame, *, n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """Audio-only recogniser accuracy per SNR (the audio decisions of the audio-only clips)."""
    rng = np.random.default_rng(seed)
    rows = []
    sub = trials[trials["condition"] == "audio_only"]
    if sub.empty:
        sub = trials.drop_duplicates(["token", "snr_db"])
    for snr in sorted(sub["snr_db"].unique(), reverse=True):
        x = (
            sub.loc[sub["snr_db"] == snr, "audio_decision"]
            == sub.loc[sub["snr_db"] == snr, "label"]
        ).to_numpy(float)
        boot = x[rng.integers(0, x.size, size=(n_resamples, x.size))].mean(axis=1)
        lo, hi = np.quantile(boot, [0.025, 0.975])
        rows.append(
            {
                "snr_db": float(snr),
                "n_tokens": x.size,
                "accuracy": x.mean(),
                "accuracy_lo": lo,
                "accuracy_hi": hi,
            }
        )
    return pd.DataFrame(rows)


def _fmt(v, lo=None, hi=None) -> str:
    if v is None or not np.isfinite(v):
        return "–"
    if lo is None:
        return f"{v:.3f}"
    return f"{v:.3f} [{lo:.2f}, {hi:.2f}]"


def table1_markdown(t1: pd.DataFrame, *, title: str) -> str:
    cols = [c for c in ("C_A", "C_N", "C_S", "C_V", "C_S_true", "C_V_true") if c in t1.columns]
    lines = [
        f"{BANNER}: {title}",
        "",
        "| SNR | " + " | ".join(cols) + " |",
        "|---:|" + "---:|" * len(cols),
    ]
    for _, r in t1.iterrows():
        cells = [_fmt(r[c], r.get(f"{c}_lo"), r.get(f"{c}_hi")) for c in cols]
        lines.append(f"| {r['snr_db']:g} dB | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def visual_markdown(table: pd.DataFrame) -> str:
    lines = [
        f"{BANNER}: visual-only accuracy (label / viseme class), 95 % intervals over tokens",
        "",
        "| condition | viseme | tokens | accuracy | viseme-class accuracy | chance |",
        "|:--|:--|--:|--:|--:|--:|",
    ]
    for _, r in table.iterrows():
        lines.append(
            f"| {r['condition']} | {r['viseme']} | {r['n_tokens']} | "
            f"{_fmt(r['accuracy'], r['accuracy_lo'], r['accuracy_hi'])} | "
            f"{_fmt(r['viseme_accuracy'], r['viseme_accuracy_lo'], r['viseme_accuracy_hi'])} | "
            f"{r['chance']:.3f} / {r['viseme_chance']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def observe_stimuli(
    stimuli: str | Path,
    out_dir: str | Path,
    *,
    cache: str | Path | None = None,
    settings=None,
    report: bool = True,
) -> ObserveResult:
    """Train the model observer for a stimulus set, score every main clip, write ``out_dir``.

    Parameters
    ----------
    stimuli : str or Path
        The stimulus set.
    out_dir : str or Path
        Output folder.
    cache : str, Path or None, optional
        Cache folder (default STIMULI/observer-cache).
    settings : ObserverSettings or None, optional
        Settings.
    report : bool, optional
        Also write the report folder.

    Returns
    -------
    ObserveResult
        What was written.
    """
    from analysis.observer.normalise import centre_clips, centre_tokens
    from analysis.observer.observer import (
        ObserverSettings,
        fit_observer,
        measure_clips,
        natural_person,
        outside,
        prepare_training,
        protocol_tokens,
        score_clips,
        too_few,
    )
    from analysis.observer.recognisers import stratified_folds
    from avhead.errors import AvheadError
    from perceptual.stimulus_set import load_stimulus_set

    settings = settings or ObserverSettings()
    try:
        stimulus_set = load_stimulus_set(stimuli)
        protocol = stimulus_set.protocol()
    except AvheadError as exc:
        raise AnalysisError(f"avhead observe: {exc}") from exc
    if not stimulus_set.main:
        raise AnalysisError(f"stimulus set {stimuli} has no main clips")
    cache = Path(cache) if cache is not None else Path(stimuli) / "observer-cache"
    snrs = sorted({float(c.snr_db) for c in stimulus_set.main})
    bad = [s for s in snrs if not np.isfinite(s)]
    if bad:
        raise AnalysisError(f"stimulus set {stimuli}: clean clips (SNR inf) are not supported")
    train_snrs = sorted(set(snrs) | {float(s) for s in settings.curve_snrs})
    labels = tuple(protocol.response.labels)
    pool = protocol_tokens(protocol)
    held_out = outside(pool, stimulus_set.clips)
    short = too_few(held_out, labels)
    mode = settings.training
    if mode == "auto":
        mode = "cross-validation" if short else "held-out"
    if mode == "held-out" and short:
        raise AnalysisError(
            f"protocol {protocol.name}: the model observer needs at least 2 natural training "
            f"tokens per label outside the stimulus set; found too few for {', '.join(short)} "
            "(cross-validation by token needs none)"
        )
    person = natural_person(pool[0])
    streams = measure_clips(stimulus_set, cache=cache, settings=settings, person_natural=person)
    centred = settings.visual_normalisation == "face-mean"
    visual_means: dict[str, list[float]] = {}
    if centred:
        streams, means = centre_clips(streams)
        visual_means = {face: mean.tolist() for face, mean in means.items()}
    if mode == "held-out":
        tokens = prepare_training(
            protocol, held_out, cache=cache, snrs=train_snrs, settings=settings, person=person
        )
        if centred:
            tokens, mean = centre_tokens(tokens)
            visual_means["training"] = mean.tolist()
        observer = fit_observer(tokens, labels, settings)
        trials = score_clips(observer, streams)
        recognisers = dict(observer.summary, training="held-out")
        training_ids = [t.id for t in tokens]
    else:
        # cross-validation by token: each fold of the set's tokens is scored by recognisers
        # trained on every token sharing no utterance with it (the other stimuli included)
        features = prepare_training(
            protocol, pool, cache=cache, snrs=train_snrs, settings=settings, person=person
        )
        if centred:
            features, mean = centre_tokens(features)
            visual_means["training"] = mean.tolist()
        by_id = {f.id: f for f in features}
        set_tokens = sorted({c.token: c.label for c in stimulus_set.main}.items())
        fold_of = dict(
            zip(
                [t for t, _ in set_tokens],
                stratified_folds(
                    [lab for _, lab in set_tokens], n_folds=settings.n_folds, seed=settings.seed
                ),
                strict=True,
            )
        )
        parts, summaries = [], []
        for fold in sorted(set(fold_of.values())):
            clips = [c for c in stimulus_set.main if fold_of[c.token] == fold]
            train = outside(pool, clips)
            short = too_few(train, labels)
            if short:
                raise AnalysisError(
                    f"protocol {protocol.name}: cross-validation by token leaves too few "
                    f"training tokens for {', '.join(short)}"
                )
            observer = fit_observer([by_id[t.id] for t in train], labels, settings)
            summaries.append(observer.summary)
            ids = {c.id for c in clips}
            parts.append(score_clips(observer, [s for s in streams if s.clip.id in ids]))
        trials = pd.concat(parts, ignore_index=True)
        recognisers = dict(summaries[0], training="cross-validation by token", folds=summaries)
        training_ids = sorted(by_id)
    trials["correct"] = trials["decision"] == trials["label"]
    t1 = bootstrap_table1(trials, seed=settings.seed)
    vis = visual_only_table(trials, labels, seed=settings.seed)
    aud = audio_table(trials, seed=settings.seed)
    one = trials.drop_duplicates(["token", "condition"])
    conf_v = pd.crosstab(
        [one["condition"], one["label"]], one["visual_decision"].replace("", "(tie)")
    )
    summary = {
        "format": SUMMARY_FORMAT,
        "version": 1,
        "banner": BANNER,
        "stimuli": str(stimuli),
        "protocol": protocol.name,
        "model_sha256": stimulus_set.model_sha256,
        "head": stimulus_set.head,
        "degraded": stimulus_set.meta.get("degrade") if stimulus_set.meta else None,
        "n_clips": len(trials),
        "n_tokens": int(trials["token"].nunique()),
        "settings": {
            k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(settings).items()
        },
        "recognisers": recognisers,
        "visual_means": visual_means,
        "training_tokens": training_ids,
        "table1": t1.to_dict(orient="records"),
        "visual_only": vis.to_dict(orient="records"),
        "audio": aud.to_dict(orient="records"),
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "posteriors.csv", trials.to_csv(index=False, lineterminator="\n"))
    responses = pd.DataFrame(
        {
            "participant": "model-observer:" + trials["token"].astype(str),
            "condition": trials["condition"],
            "snr_db": trials["snr_db"],
            "stimulus_label": trials["label"],
            "response": trials["decision"],
            "token": trials["token"],
            "stimulus_id": trials["clip"],
            "kind": "simulated",
        }
    )
    atomic_write_text(out / "responses.csv", responses.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(out / "visual_only.csv", vis.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(out / "audio.csv", aud.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(out / "confusions_visual.csv", conf_v.to_csv(lineterminator="\n"))
    table1 = table1_markdown(t1, title="objective Table 1, 95 % percentile intervals over tokens")
    atomic_write_text(out / "table1.md", table1)
    text = table1 + "\n" + visual_markdown(vis) + "\n" + recogniser_markdown(observer.summary, aud)
    text += means_markdown(visual_means)
    atomic_write_text(out / "observer.md", text)
    atomic_write_text(
        out / "summary.json", json.dumps(_finite(summary), indent=1, default=_json_default) + "\n"
    )
    if report:
        _write_report(out, protocol, stimulus_set)
    return ObserveResult(out, trials, summary)


def recogniser_markdown(summary: dict, audio: pd.DataFrame) -> str:
    lines = [
        f"{BANNER}: recognisers ({summary.get('training', 'held-out')} training; "
        f"cross-validated on {summary['n_training_tokens']} natural "
        f"training tokens, {summary['n_folds']} folds)",
        "",
    ]
    v = summary["visual"]
    classes = list(next(iter(v[k] for k in v if k != "chosen"))["cv_accuracy_by_viseme"])
    lines += ["| visual | all | " + " | ".join(classes) + " |", "|:--|--:|" + "--:|" * len(classes)]
    for k, r in v.items():
        if k == "chosen":
            continue
        mark = " (chosen)" if v["chosen"] == k else ""
        lines.append(
            f"| {k}{mark}: label | {r['cv_accuracy']:.3f} | "
            + " | ".join(f"{r['cv_accuracy_by_viseme'][c]:.3f}" for c in classes)
            + " |"
        )
        lines.append(
            f"| {k}{mark}: viseme class | | "
            + " | ".join(f"{r['cv_viseme_class_accuracy'][c]:.3f}" for c in classes)
            + " |"
        )
    a = summary["audio"]
    snrs = list(next(iter(a[k] for k in a if k != "chosen")))
    lines += [
        "",
        "| audio | " + " | ".join(f"{s} dB" for s in snrs) + " |",
        "|:--|" + "--:|" * len(snrs),
    ]
    for k, r in a.items():
        if k == "chosen":
            continue
        mark = " (chosen)" if a["chosen"] == k else ""
        lines.append(f"| {k}{mark} | " + " | ".join(f"{r[s]:.3f}" for s in snrs) + " |")
    f = summary["fusion"]
    lines.append(
        "| λ (fusion, CV accuracy) | "
        + " | ".join(f"{f[s]['lambda']:.2f} ({f[s]['cv_accuracy']:.3f})" for s in snrs)
        + " |"
    )
    if not audio.empty:
        lines += [
            "",
            "Audio recogniser on the set's audio-only clips (95 % intervals over tokens):",
            "",
        ]
        for _, r in audio.iterrows():
            value = _fmt(r["accuracy"], r["accuracy_lo"], r["accuracy_hi"])
            lines.append(f"- {r['snr_db']:g} dB: {value}")
    return "\n".join(lines) + "\n"


def means_markdown(means: dict[str, list[float]]) -> str:
    """The per-face unit means the visual recogniser did not see, and the head's offset."""
    if not means:
        return ""
    from avhead.candide import MOUTH_UNITS as names

    lines = [
        "",
        "Mouth-unit means per face, subtracted before visual recognition (face-mean "
        "normalisation):",
        "",
        "| face | " + " | ".join(names) + " |",
        "|:--|" + "--:|" * len(names),
    ]
    rows = [(face, means[face]) for face in ("training", "natural", "head") if face in means]
    if "natural" in means and "head" in means:
        offset = [h - n for h, n in zip(means["head"], means["natural"], strict=True)]
        rows.append(("head − natural (retargeting / rendering offset)", offset))
    lines += [f"| {face} | " + " | ".join(f"{v:+.3f}" for v in m) + " |" for face, m in rows]
    return "\n".join(lines) + "\n"


def _finite(value):
    """NaN and infinities as null (strict JSON), recursively."""
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    return value


def _json_default(value):
    if isinstance(value, np.integer | np.bool_):
        return value.item()
    if isinstance(value, np.floating):
        return None if not np.isfinite(value) else float(value)
    return str(value)


def _write_report(out: Path, protocol, stimulus_set) -> None:
    import shutil

    from analysis.report import analyse_responses, write_response_report
    from analysis.responses import load_responses

    responses = load_responses(out / "responses.csv", labels=list(protocol.response.labels))
    analysis = analyse_responses(responses, n_resamples=1999)
    shutil.rmtree(out / "report", ignore_errors=True)
    write_response_report(analysis, out / "report", input_path=out / "responses.csv", banner=BANNER)
