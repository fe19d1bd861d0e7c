"""The model-quality report: AMSE and ACC (eqs. 6, 7) per parameter and overall, their
distribution over utterances, and a Fig. 5-style plot (waveform on top, the visual parameters true
vs estimated below).

:func:`write_model_report` takes an :class:`analysis.model_eval.ModelEvaluation` and writes
(atomically, see :mod:`analysis._folder`)::

    REPORT/
      report.html                self-contained (images embedded)
      report.json                ModelEvaluation.to_dict() + format, model hash, files
      metrics.{md,tex,csv,html}  rows: parameters + overall; columns AMSE, ACC (mean over
                                 utterances), AMSE*, ACC* (pooled over frames)
      per_utterance.csv          AMSE and ACC of every utterance and parameter
      utterances.png             per-utterance distribution of AMSE and ACC
      fig5.{png,pdf}             waveform + true vs estimated trajectories of a few utterances
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import html
import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import tables
from analysis._folder import atomic_folder
from analysis.errors import AnalysisError
from avhead import __version__
from avhead._atomic import atomic_write_text

__all__ = [
    "MODEL_REPORT_FORMAT",
    "metrics_table",
    "per_utterance_table",
    "plot_fig5",
    "plot_utterance_distribution",
    "write_model_report",
    "training_overlap",
    "model_training_utterances",
]

MODEL_REPORT_FORMAT = "avhead-model-report"
MARKER = "report.json"

#: Descriptions of the default Candide-3 mouth parameters (section 6.1, DESIGN.md).
PARAMETER_TITLES = {
    "AUV0": "AUV0 upper lip raiser",
    "AUV11": "AUV11 jaw drop",
    "AUV2": "AUV2 lip stretcher",
    "AUV14": "AUV14 lip corner depressor",
}


def metrics_table(evaluation) -> pd.DataFrame:
    """AMSE / ACC per parameter and overall: mean over utterances and pooled over frames.

    Parameters
    ----------
    evaluation : ModelEvaluation
        The evaluation (:func:`analysis.model_eval.evaluate_model`).

    Returns
    -------
    pandas.DataFrame
        Index ``parameter`` (each visual parameter, then ``overall``); float columns ``AMSE``,
        ``ACC`` (mean over utterances) and ``AMSE*``, ``ACC*`` (pooled over frames).
    """
    pooled = evaluation.pooled()
    table = pd.DataFrame(
        {
            "AMSE": [*evaluation.amse_per_parameter, evaluation.amse],
            "ACC": [*evaluation.acc_per_parameter, evaluation.acc],
            "AMSE*": [*np.atleast_1d(pooled["amse_per_parameter"]), pooled["amse"]],
            "ACC*": [*np.atleast_1d(pooled["acc_per_parameter"]), pooled["acc"]],
        },
        index=pd.Index([*evaluation.visual_names, "overall"], name="parameter"),
    )
    return table.astype(float)


def per_utterance_table(evaluation) -> pd.DataFrame:
    """One row per utterance: frames, AMSE and ACC overall and per parameter.

    Parameters
    ----------
    evaluation : ModelEvaluation
        The evaluation (:func:`analysis.model_eval.evaluate_model`).

    Returns
    -------
    pandas.DataFrame
        Columns ``utterance, n_frames, amse, acc``, then ``amse_<name>`` and ``acc_<name>`` per
        visual parameter.
    """
    with np.errstate(invalid="ignore"):
        rows = {
            "utterance": list(evaluation.utterance_ids),
            "n_frames": [len(t.true) for t in evaluation.trajectories],
            "amse": _rowmean(evaluation.amse_per_utterance),
            "acc": _rowmean(evaluation.acc_per_utterance),
        }
    for k, name in enumerate(evaluation.visual_names):
        rows[f"amse_{name}"] = evaluation.amse_per_utterance[:, k]
    for k, name in enumerate(evaluation.visual_names):
        rows[f"acc_{name}"] = evaluation.acc_per_utterance[:, k]
    return pd.DataFrame(rows)


def _rowmean(a: np.ndarray) -> np.ndarray:
    out = np.full(a.shape[0], np.nan)
    ok = np.isfinite(a).any(axis=1)
    out[ok] = np.nanmean(a[ok], axis=1)
    return out


def plot_utterance_distribution(evaluation):
    """Box plots (with every utterance as a dot) of per-utterance AMSE and ACC, per parameter.

    Parameters
    ----------
    evaluation : ModelEvaluation
        The evaluation (:func:`analysis.model_eval.evaluate_model`).

    Returns
    -------
    matplotlib.figure.Figure
        The figure (AMSE and ACC panels).
    """
    from analysis.figures import new_figure

    names = [*evaluation.visual_names, "overall"]
    per = per_utterance_table(evaluation)
    fig = new_figure(1.5 + 0.85 * len(names) * 2, 3.8)
    axes = fig.subplots(1, 2, squeeze=False)[0]
    rng = np.random.default_rng(0)
    for ax, metric, label in (
        (axes[0], "amse", "AMSE (eq. 6), lower is better"),
        (axes[1], "acc", "ACC (eq. 7), higher is better"),
    ):
        data = [per[f"{metric}_{n}"].to_numpy() for n in evaluation.visual_names]
        data.append(per[metric].to_numpy())
        data = [d[np.isfinite(d)] for d in data]
        ax.boxplot(
            data,
            positions=range(len(names)),
            widths=0.55,
            showfliers=False,
            medianprops={"color": "red"},
        )
        # AMSE has no upper bound: one utterance with a nearly still parameter (tiny variance in
        # eq. 6) would squash every box, so such values are drawn as triangles at the top.
        top = np.inf
        if metric == "amse":
            top = max([1.0, *(4.0 * float(np.median(d)) for d in data if len(d))])
        n_clipped = 0
        for k, values in enumerate(data):
            jitter = k + rng.uniform(-0.15, 0.15, len(values))
            above = values > top
            n_clipped += int(above.sum())
            ax.scatter(jitter[~above], values[~above], s=9, color="0.35", alpha=0.6, zorder=3)
            if above.any():
                ax.scatter(
                    jitter[above], np.full(above.sum(), top), s=22, marker="^", color="0.2",
                    zorder=3,
                )  # fmt: skip
        ax.set_xticks(range(len(names)), names, fontsize=8)
        if n_clipped:
            label += f"\n({n_clipped} values above {top:.2g} drawn as ▲ at the top)"
        ax.set_title(label, fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
        finite = [float(d.min()) for d in data if len(d)]
        if metric == "acc":
            ax.set_ylim(max(-1.0, min(finite, default=0.0) - 0.05), 1.02)
        else:
            ax.set_ylim(0, top * 1.04)
    fig.suptitle(
        f"Per-utterance scores, {len(evaluation.utterance_ids)} utterances of split "
        f"{evaluation.split!r} ({evaluation.method})",
        fontsize=11,
    )
    return fig


def plot_fig5(evaluation, corpus, *, utterances: Sequence[str] | None = None, max_seconds=12.0):
    """Fig. 5: waveform of a few utterances (concatenated) on top, true vs estimated below.

    ``utterances`` picks them by id; by default the first held-out utterances, as many as fit in
    ``max_seconds`` (at least one, at most three, like the paper's three sentences).

    Parameters
    ----------
    evaluation : ModelEvaluation
        The evaluation (:func:`analysis.model_eval.evaluate_model`).
    corpus : Corpus
        The corpus holding the utterances' audio (looked up by id).
    utterances : sequence of str or None, optional
        Utterance ids to show; None: the default above.
    max_seconds : float, optional
        Total duration the default choice fits in (default 12 s).

    Returns
    -------
    fig : matplotlib.figure.Figure
        The figure.
    chosen : list of str
        The utterance ids shown.

    Raises
    ------
    AnalysisError
        If an utterance is not in the evaluated split, or the utterances have different
        sample rates.
    """
    from analysis.figures import new_figure

    by_id = {t.id: t for t in evaluation.trajectories}
    if utterances:
        missing = [u for u in utterances if u not in by_id]
        if missing:
            raise AnalysisError(
                f"utterance(s) {', '.join(missing)} not in the evaluated split "
                f"{evaluation.split!r} (it has {', '.join(list(by_id)[:5])}...)"
            )
        chosen = list(utterances)
    else:
        chosen, total = [], 0.0
        for t in evaluation.trajectories:
            seconds = len(t.true) / t.fps
            if chosen and (len(chosen) == 3 or total + seconds > max_seconds):
                break
            chosen.append(t.id)
            total += seconds
    waves, true, est, bounds = [], [], [], [0.0]
    sr = None
    for uid in chosen:
        traj = by_id[uid]
        y, rate = corpus[uid].load_audio()
        y = np.asarray(y, dtype=float)
        if y.ndim > 1:
            y = y.mean(axis=1)
        if sr is None:
            sr = rate
        elif rate != sr:
            raise AnalysisError(f"utterances of different sample rates ({sr} and {rate} Hz)")
        # keep exactly the frames' span of audio so the panels share one time axis
        n = round(len(traj.true) / traj.fps * rate)
        y = np.pad(y[:n], (0, max(0, n - len(y))))
        waves.append(y)
        true.append(traj.true)
        est.append(traj.estimated)
        bounds.append(bounds[-1] + len(traj.true) / traj.fps)
    fps = by_id[chosen[0]].fps
    wave = np.concatenate(waves)
    names = evaluation.visual_names
    fig = new_figure(9.0, 1.5 + 1.35 * (len(names) + 1))
    axes = fig.subplots(len(names) + 1, 1, sharex=True, squeeze=False)[:, 0]
    t_audio = np.arange(len(wave)) / sr
    step = max(1, len(wave) // 20000)  # a few tens of thousands of points are plenty
    axes[0].plot(t_audio[::step], wave[::step], color="0.3", linewidth=0.5)
    axes[0].set_ylabel("audio", fontsize=9)
    axes[0].set_yticks([])
    from analysis.metrics import utterance_scores

    for k, name in enumerate(names):
        ax = axes[k + 1]
        for j, (start, t, e) in enumerate(zip(bounds[:-1], true, est, strict=True)):
            # one line per utterance: no line joins the end of one to the start of the next
            times = start + (np.arange(len(t)) + 0.5) / fps
            ax.plot(times, t[:, k], color="black", linewidth=1.2, label="true" if j == 0 else None)
            ax.plot(
                times,
                e[:, k],
                color="red",
                linewidth=1.2,
                linestyle="--",
                label="estimated" if j == 0 else None,
            )
        ax.set_ylabel(name, fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.25)
        low, high = ax.get_ylim()  # headroom so that the curves stay clear of the label and legend
        ax.set_ylim(low, high + 0.25 * (high - low))
        ax.text(
            0.005,
            0.96,
            PARAMETER_TITLES.get(name, name),
            transform=ax.transAxes,
            fontsize=8,
            va="top",
            color="0.25",
            bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none", "pad": 1.5},
            zorder=5,
        )
    for ax in axes:
        for b in bounds[1:-1]:
            ax.axvline(b, color="0.5", linestyle=":", linewidth=0.9)
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_xlim(0, bounds[-1])
    axes[1].legend(loc="upper right", fontsize=8, ncol=2, frameon=False)
    amse_r, acc_r = [], []
    for t, e in zip(true, est, strict=True):
        a, c = utterance_scores(t, e)
        amse_r.append(np.nanmean(a))
        acc_r.append(np.nanmean(c))
    fig.suptitle(
        f"{', '.join(chosen)}: AMSE {np.mean(amse_r):.3f}, ACC {np.mean(acc_r):.3f} "
        f"({evaluation.method})",
        fontsize=11,
    )
    return fig, chosen


def training_overlap(evaluation, training_utterances: Sequence[str] | None) -> list[str]:
    """Evaluated utterances that are among the model's training utterances (sorted).

    Parameters
    ----------
    evaluation : ModelEvaluation
        The evaluation (:func:`analysis.model_eval.evaluate_model`).
    training_utterances : sequence of str or None
        The model's training utterance ids; None or empty: none known.

    Returns
    -------
    list of str
        The overlapping ids, sorted.
    """
    if not training_utterances:
        return []
    return sorted(set(evaluation.utterance_ids) & {str(u) for u in training_utterances})


def model_training_utterances(model_path: str | os.PathLike[str]) -> list[str] | None:
    """The utterance ids a model file records as its training data, or None if it does not.

    Parameters
    ----------
    model_path : str or os.PathLike
        The AV-HMM file.

    Returns
    -------
    list of str or None
        The ids in the model's ``utterances`` metadata, or None.
    """
    from avhead.model import load_model

    ids = load_model(model_path).metadata.get("utterances")
    return [str(u) for u in ids] if isinstance(ids, list) else None


def _sha256(path: str) -> str | None:
    p = Path(path)
    if not p.is_file():
        return None
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_model_report(
    evaluation,
    out_dir: str | os.PathLike[str],
    *,
    corpus=None,
    utterances: Sequence[str] | None = None,
    training_utterances: Sequence[str] | None = None,
) -> Path:
    """Write the model-quality report folder (all or nothing).

    ``corpus`` (a :class:`avhead.corpus.format.Corpus`) supplies the waveforms for Fig. 5; by
    default the evaluation's ``corpus_path`` is opened. ``training_utterances`` (the ids the model
    was trained on, e.g. ``model.metadata["utterances"]``) makes the report flag evaluated
    utterances the model has seen (see :func:`training_overlap`).

    Parameters
    ----------
    evaluation : ModelEvaluation
        The evaluation (:func:`analysis.model_eval.evaluate_model`).
    out_dir : str or os.PathLike
        The report folder, created or replaced (only a folder this function wrote).
    corpus : Corpus, optional
        Supplies the Fig. 5 waveforms (see above).
    utterances : sequence of str or None, optional
        Utterances of Fig. 5 (see :func:`plot_fig5`).
    training_utterances : sequence of str or None, optional
        The model's training utterance ids.

    Returns
    -------
    pathlib.Path
        ``out_dir``, holding the metric tables, figures, ``report.html`` and ``report.json``.

    Raises
    ------
    AnalysisError
        If ``out_dir`` is a file or a non-empty folder without ``report.json``, or Fig. 5
        cannot be drawn (see :func:`plot_fig5`).
    """
    from analysis.figures import save_figure
    from analysis.report_builder import embedded_image as _img
    from analysis.report_builder import html_page as _html_page
    from avhead.corpus.format import Corpus

    if corpus is None:
        corpus = Corpus.open(evaluation.corpus_path)
    out_dir = Path(out_dir)
    overlap = training_overlap(evaluation, training_utterances)
    table = metrics_table(evaluation)
    per = per_utterance_table(evaluation)
    files: list[str] = []
    caption = (
        f"AMSE and ACC of {Path(evaluation.model_path).name or 'the model'} ({evaluation.method}) "
        f"on split {evaluation.split!r}: {len(evaluation.utterance_ids)} utterances, "
        f"{evaluation.n_frames} frames. AMSE, ACC: mean over utterances of per-utterance values; "
        "AMSE*, ACC*: pooled over all frames"
    )
    with atomic_folder(out_dir, marker=MARKER) as tmp:
        fmt = {"parameter": str}
        atomic_write_text(tmp / "metrics.md", tables.to_markdown(table, decimals=4, formatters=fmt))
        atomic_write_text(
            tmp / "metrics.tex",
            tables.to_latex(table, decimals=4, formatters=fmt, caption=caption, label="tab:model"),
        )
        atomic_write_text(tmp / "metrics.csv", tables.to_csv(table))
        table_html = tables.to_html(table, decimals=4, formatters=fmt, caption=caption)
        atomic_write_text(tmp / "metrics.html", _html_page("Model metrics", table_html))
        atomic_write_text(tmp / "per_utterance.csv", per.to_csv(index=False, lineterminator="\n"))
        files += [f"metrics.{e}" for e in ("md", "tex", "csv", "html")] + ["per_utterance.csv"]

        fig = plot_utterance_distribution(evaluation)
        save_figure(fig, tmp / "utterances", formats=("png",))
        fig5, chosen = plot_fig5(evaluation, corpus, utterances=utterances)
        save_figure(fig5, tmp / "fig5", formats=("png", "pdf"))
        files += ["utterances.png", "fig5.png", "fig5.pdf"]

        worst = per.sort_values("amse", ascending=False).head(5).set_index("utterance")
        worst = worst[["n_frames", "amse", "acc"]]
        created = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
        body = [
            "<h1>Model report</h1>",
            f"<p>Model <code>{html.escape(evaluation.model_path)}</code>, corpus "
            f"<code>{html.escape(evaluation.corpus_path)}</code>, split "
            f"<code>{html.escape(evaluation.split)}</code>, conversion "
            f"<code>{html.escape(evaluation.method)}</code>"
            + (
                f" (init <code>{html.escape(evaluation.init)}</code>)"
                if evaluation.method == "hmmi"
                else ""
            )
            + ".</p>",
            '<p class="note">AMSE (eq. 6): mean squared error of each parameter normalised by the '
            "variance of its true trajectory; ACC (eq. 7): Pearson correlation of true and "
            "estimated trajectories; both averaged over the parameters. The paper reports AMSE "
            "0.47 and ACC 0.81 (N = 28, M = 5, t<sub>c</sub> = 3, its own speaker).</p>",
            *(
                [
                    f'<p class="warning"><strong>{len(overlap)} of the '
                    f"{len(evaluation.utterance_ids)} evaluated utterances were used to train "
                    f"the model</strong> ({html.escape(', '.join(overlap))}): these scores are "
                    "not held-out scores.</p>"
                ]
                if overlap
                else []
            ),
            "<h2>AMSE and ACC</h2>",
            table_html,
            "<h2>Per utterance</h2>",
            _img(tmp / "utterances.png", "per-utterance AMSE and ACC"),
            tables.to_html(
                worst,
                decimals={"n_frames": 0, "amse": 4, "acc": 4},
                formatters={"utterance": str},
                caption="The five utterances with the highest AMSE",
            ),
            "<h2>Fig. 5</h2>",
            f'<p class="note">Utterances {html.escape(", ".join(chosen))} (dotted lines separate '
            "them); parameters are drawn at the frame centres.</p>",
            _img(tmp / "fig5.png", "Fig. 5: waveform and visual parameters"),
            f'<p class="note">avhead {html.escape(__version__)}, {created}.</p>',
        ]
        atomic_write_text(tmp / "report.html", _html_page("Model report", "\n".join(body)))
        files.append("report.html")
        summary = {
            "format": MODEL_REPORT_FORMAT,
            "version": 1,
            "created": created,
            "avhead_version": __version__,
            "model_sha256": _sha256(evaluation.model_path) if evaluation.model_path else None,
            "fig5_utterances": chosen,
            "training_overlap": overlap if training_utterances is not None else None,
            **evaluation.to_dict(),
            "files": sorted([*files, MARKER]),
        }
        atomic_write_text(tmp / MARKER, json.dumps(summary, indent=2) + "\n")
    return out_dir
