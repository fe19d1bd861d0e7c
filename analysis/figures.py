"""Figures of the responses report: Fig. 6, C_V with intervals, confusion heatmaps, information
transmitted per feature.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot state, no
display) and saved atomically with :func:`save_figure`.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.intelligibility import IntelligibilityScores
from avhead._atomic import atomic_path
from perceptual.phonetics import phonetic_table

__all__ = [
    "CONDITION_STYLE",
    "CONDITION_NAMES",
    "new_figure",
    "save_figure",
    "figure_png_bytes",
    "plot_scores",
    "plot_cv",
    "plot_confusions",
    "plot_feature_transmission",
    "plot_psychometric",
    "plot_tracks",
]

#: Line styles per condition: the paper's Fig. 6 (C_A grey dashed, C_N black dashed, C_S red
#: solid) plus the synthetic-from-true-parameters condition as red dotted.
CONDITION_STYLE: Mapping[str, Mapping[str, object]] = {
    "audio_only": {
        "color": "0.55",
        "linestyle": "--",
        "marker": "s",
        "label": "$C_A$ audio only",
    },
    "natural": {"color": "black", "linestyle": "--", "marker": "o", "label": "$C_N$ natural"},
    "synthetic_audio": {
        "color": "red",
        "linestyle": "-",
        "marker": "^",
        "label": "$C_S$ synthetic (from audio)",
    },
    "synthetic_true": {
        "color": "firebrick",
        "linestyle": ":",
        "marker": "v",
        "markerfacecolor": "white",
        "label": "$C_S$ synthetic (true parameters)",
    },
}


#: Plain condition names for legends that are not about the C_* scores.
CONDITION_NAMES: Mapping[str, str] = {
    "audio_only": "audio only",
    "natural": "natural video",
    "synthetic_audio": "synthetic (from audio)",
    "synthetic_true": "synthetic (true parameters)",
}


def new_figure(width: float, height: float):
    """A Figure on the Agg canvas (works without a display, independent of pyplot).

    Parameters
    ----------
    width, height : float
        Figure size, in inches (at 100 dpi, constrained layout).

    Returns
    -------
    matplotlib.figure.Figure
        The empty figure.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(
    fig, stem: str | os.PathLike[str], *, formats: Sequence[str] = ("png",), dpi: int = 120
) -> list[Path]:
    """Save ``fig`` as ``stem.png`` (and ``stem.pdf``...) atomically; returns the paths.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    stem : str or os.PathLike
        Path without suffix; each format's suffix replaces any it has.
    formats : sequence of str, optional
        File formats (default ``("png",)``).
    dpi : int, optional
        Resolution of raster formats (default 120).

    Returns
    -------
    list of pathlib.Path
        The files written, one per format.
    """
    stem = Path(stem)
    paths = []
    for fmt in formats:
        path = stem.with_suffix("." + fmt)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, metadata=_metadata(fmt))
        paths.append(path)
    return paths


def _metadata(fmt: str) -> dict[str, object]:
    # Reproducible files: no creation date in PDFs, fixed software tag.
    if fmt == "pdf":
        return {"CreationDate": None, "Creator": "avhead"}
    if fmt == "png":
        return {"Software": "avhead"}
    return {}


def figure_png_bytes(fig, *, dpi: int = 110) -> bytes:
    """PNG bytes of ``fig`` (for embedding in HTML).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    dpi : int, optional
        Resolution (default 110).

    Returns
    -------
    bytes
        The PNG file's bytes.
    """
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata=_metadata("png"))
    return buf.getvalue()


def _snr_ticks(ax, snrs: Sequence[float]) -> None:
    finite = [s for s in snrs if np.isfinite(s)]
    ax.set_xticks(finite)
    ax.set_xticklabels([f"{s:g}" for s in finite])
    if finite:
        span = max(finite) - min(finite) or 5.0
        ax.set_xlim(min(finite) - 0.12 * span, max(finite) + 0.12 * span)
    ax.set_xlabel("SNR (dB)")


def plot_scores(
    scores: IntelligibilityScores, *, title: str | None = None, curves: Mapping | None = None
):
    """Fig. 6: mean score ± sd over participants vs SNR, one line per condition.

    ``curves`` (condition -> a fit with ``.curve(x)``, e.g. a pooled
    :class:`analysis.psychometric.PsychometricFit`) draws the fitted psychometric functions
    through the points instead of joining them with straight lines.

    Parameters
    ----------
    scores : IntelligibilityScores
        The scores to plot.
    title : str or None, optional
        Figure title; None: a default naming the scoring and number of participants.
    curves : Mapping or None, optional
        Condition -> fitted curve, as above.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig = new_figure(6.0, 4.7)
    ax = fig.add_subplot()
    summary = scores.summary
    conditions = [c for c in CONDITION_STYLE if c in set(summary["condition"])]
    snrs = sorted(summary["snr_db"].unique())
    span = (max(snrs) - min(snrs)) if len(snrs) > 1 else 5.0
    offsets = np.linspace(-0.025, 0.025, len(conditions)) * span if len(conditions) > 1 else [0.0]
    for offset, condition in zip(offsets, conditions, strict=True):
        cell = summary[summary["condition"] == condition].sort_values("snr_db")
        style = dict(CONDITION_STYLE[condition])
        fit = curves.get(condition) if curves else None
        if fit is not None:
            finite = [s for s in snrs if np.isfinite(s)]
            lo, hi = min(finite), max(finite)
            pad = 0.12 * ((hi - lo) or 5.0)
            xs = np.linspace(lo - pad, hi + pad, 200)
            ax.plot(xs, fit.curve(xs), color=style["color"], linestyle=style["linestyle"], lw=1.6)
            style["linestyle"] = "none"
        ax.errorbar(
            cell["snr_db"] + offset,
            cell["mean"],
            yerr=cell["sd"].fillna(0),
            capsize=3,
            linewidth=1.6,
            markersize=6,
            **style,
        )
    _snr_ticks(ax, snrs)
    ax.set_ylabel("intelligibility score (proportion correct)")
    ax.set_ylim(0, 1.05)
    ax.grid(True, axis="y", alpha=0.3)
    # below the axes: inside, any corner can hide a point (a low C_A at the highest SNR)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=9, frameon=False)
    n = int(summary["n_participants"].max()) if len(summary) else 0
    ax.set_title(
        title or f"Intelligibility, {scores.scoring} scoring (mean ± sd, {n} participants)",
        fontsize=11,
    )
    return fig


def plot_cv(scores: IntelligibilityScores, *, clip: tuple[float, float] = (-1.0, 1.5)):
    """C_V (eq. 8 from the means) per SNR with its bootstrap interval; participants' C_V in grey.

    Parameters
    ----------
    scores : IntelligibilityScores
        The scores whose C_V is plotted.
    clip : tuple of float, optional
        (low, high) range the participants' values are clipped to (default (-1, 1.5)).

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig = new_figure(6.0, 4.2)
    ax = fig.add_subplot()
    cv = scores.cv
    snrs = sorted(scores.summary["snr_db"].unique())
    span = (max(snrs) - min(snrs)) if len(snrs) > 1 else 5.0
    rng = np.random.default_rng(0)
    synthetic = [c for c in ("synthetic_audio", "synthetic_true") if c in set(cv["synthetic"])]
    clipped = 0
    for k, condition in enumerate(synthetic):
        offset = (k - (len(synthetic) - 1) / 2) * 0.06 * span
        part = scores.cv_participants[scores.cv_participants["synthetic"] == condition]
        values = part["cv"].to_numpy()
        shown = np.clip(values, *clip)
        clipped += int(np.sum((values < clip[0]) | (values > clip[1])))
        ax.scatter(
            part["snr_db"] + offset + rng.uniform(-0.012, 0.012, len(part)) * span,
            shown,
            s=10,
            color="0.6",
            alpha=0.7,
            zorder=1,
            label="per participant" if k == 0 else None,
        )
        cell = cv[cv["synthetic"] == condition].sort_values("snr_db")
        style = CONDITION_STYLE[condition]
        lower = (cell["cv"] - cell["ci_low"]).to_numpy()
        upper = (cell["ci_high"] - cell["cv"]).to_numpy()
        ax.errorbar(
            cell["snr_db"] + offset,
            cell["cv"],
            yerr=np.vstack([np.nan_to_num(lower), np.nan_to_num(upper)]),
            color=style["color"],
            linestyle=style["linestyle"],
            marker=style["marker"],
            markerfacecolor=style.get("markerfacecolor", style["color"]),
            capsize=4,
            linewidth=1.6,
            zorder=3,
            label=f"$C_V$ {'from audio' if condition == 'synthetic_audio' else 'true parameters'}"
            f" ({scores.confidence:.0%} {'expanded BCa' if scores.expanded else 'BCa'})",
        )
    ax.axhline(1.0, color="black", linewidth=0.8, alpha=0.5)
    ax.axhline(0.0, color="black", linewidth=0.8, alpha=0.5)
    _snr_ticks(ax, snrs)
    ax.set_ylim(clip[0] - 0.05, clip[1] + 0.05)
    ax.set_ylabel("relative visual contribution $C_V$")
    note = f" ({clipped} participant values clipped to the axis)" if clipped else ""
    ax.set_title(f"$C_V$, {scores.scoring} scoring{note}", fontsize=11)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    return fig


def plot_confusions(matrices: Mapping[str, pd.DataFrame], *, title: str, ipa: bool = True):
    """Row-normalised confusion heatmaps, one panel per condition (counts written in the cells).

    Parameters
    ----------
    matrices : Mapping[str, pandas.DataFrame]
        Panel name (a condition) -> confusion counts (:func:`analysis.confusion.confusion_matrix`).
    title : str
        Figure title.
    ipa : bool, optional
        Label consonants by their IPA symbols (default True).

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    table = phonetic_table()
    names = list(matrices)
    n = len(names)
    ncols = n if n <= 2 else 2 if n == 4 else min(n, 3)
    nrows = -(-n // ncols)
    size = max(len(m) for m in matrices.values())
    panel = 0.36 * size + 1.0
    fig = new_figure(panel * ncols + 1.2, panel * nrows + 0.6)
    grid = fig.subplots(nrows, ncols, squeeze=False)
    fig.get_layout_engine().set(hspace=0.06)  # keeps a lower panel's title off the upper ticks
    axes = list(grid.ravel())
    for ax in axes[n:]:
        ax.set_visible(False)
    axes = axes[:n]
    image = None
    for k, (ax, name) in enumerate(zip(axes, names, strict=True)):
        counts = matrices[name]
        values = counts.to_numpy(dtype=float)
        totals = values.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            prop = np.where(totals > 0, values / np.where(totals > 0, totals, 1), np.nan)
        image = ax.imshow(prop, cmap="Blues", vmin=0, vmax=1, aspect="equal")
        ticks = [
            table.ipa(str(x)) if ipa and str(x) in table.consonants else str(x)
            for x in counts.index
        ]
        ax.set_xticks(range(len(ticks)), ticks, fontsize=8, rotation=90 if size > 12 else 0)
        ax.set_yticks(range(len(ticks)), ticks, fontsize=8)
        if k // ncols == nrows - 1:
            ax.set_xlabel("response", fontsize=9)
        if k % ncols == 0:
            ax.set_ylabel("stimulus", fontsize=9)
        ax.set_title(name.replace("_", " "), fontsize=10)
        if size <= 12:
            for i in range(values.shape[0]):
                for j in range(values.shape[1]):
                    if values[i, j]:
                        ax.text(
                            j,
                            i,
                            f"{int(values[i, j])}",
                            ha="center",
                            va="center",
                            fontsize=7,
                            color="white" if prop[i, j] > 0.6 else "black",
                            in_layout=False,
                        )
    if image is not None:
        bar = fig.colorbar(image, ax=list(axes), shrink=0.8, pad=0.01)
        bar.set_label("proportion of the stimulus row", fontsize=8)
        bar.ax.tick_params(labelsize=7)
    fig.suptitle(title, fontsize=11)
    return fig


def plot_feature_transmission(features: pd.DataFrame, *, levels: Sequence[str] | None = None):
    """Relative information transmitted (T / H) vs SNR, one panel per feature.

    Parameters
    ----------
    features : pandas.DataFrame
        :func:`analysis.confusion.feature_scores`'s table.
    levels : sequence of str or None, optional
        Levels to plot, one panel each; None: every level of ``features`` but ``vowel``.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    levels = list(levels or [x for x in dict.fromkeys(features["level"]) if x != "vowel"])
    fig = new_figure(2.6 * len(levels) + 0.6, 3.4)
    axes = fig.subplots(1, len(levels), squeeze=False, sharey=True)[0]
    snrs = sorted(features["snr_db"].unique())
    for ax, level in zip(axes, levels, strict=True):
        part = features[features["level"] == level]
        for condition, style in CONDITION_STYLE.items():
            cell = part[part["condition"] == condition].sort_values("snr_db")
            if cell.empty:
                continue
            style = {**style, "label": CONDITION_NAMES[condition]}
            ax.plot(cell["snr_db"], cell["relative"], linewidth=1.4, markersize=5, **style)
        _snr_ticks(ax, snrs)
        ax.set_title(level, fontsize=10)
        ax.set_ylim(0, 1.05)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].set_ylabel("relative information transmitted $T/H$")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    return fig


def plot_psychometric(fits, *, title: str | None = None):
    """Fitted psychometric functions over the pooled data, thresholds marked (Fig. 6, fitted).

    ``fits`` is :class:`analysis.psychometric.ConditionFits`. Points: the proportion correct of
    all participants' trials at each SNR, their area proportional to the number of trials.
    Curves: the pooled fits. At the target proportion correct each condition's threshold is
    marked with its 95 % interval.

    Parameters
    ----------
    fits : ConditionFits
        Pooled and per-participant fits per condition.
    title : str or None, optional
        Figure title; None: a default.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    fig = new_figure(6.4, 4.4)
    ax = fig.add_subplot()
    pooled = fits.pooled
    xs_all = np.concatenate([f.x[f.n > 0] for f in pooled.values()]) if pooled else np.zeros(1)
    lo, hi = float(xs_all.min()), float(xs_all.max())
    pad = 0.05 * ((hi - lo) or 5.0)
    xs = np.linspace(lo - pad, hi + pad, 300)
    n_max = max((float(f.n.max()) for f in pooled.values()), default=1.0)
    for i, (cond, fit) in enumerate(
        sorted(pooled.items(), key=lambda kv: list(CONDITION_STYLE).index(kv[0]))
    ):
        style = dict(CONDITION_STYLE.get(cond, {"color": "C0", "linestyle": "-", "marker": "o"}))
        label = CONDITION_NAMES.get(cond, cond)
        used = fit.n > 0
        ax.scatter(
            fit.x[used],
            fit.k[used] / fit.n[used],
            s=8 + 70 * fit.n[used] / n_max,
            color=style["color"],
            marker=style.get("marker", "o"),
            alpha=0.55,
            linewidths=0,
        )
        thr = fit.threshold
        ax.plot(
            xs,
            fit.curve(xs),
            color=style["color"],
            linestyle=style["linestyle"],
            lw=1.8,
            label=f"{label}: {thr:.1f} dB",
        )
        lo_t, hi_t = fit.ci.get("threshold", (np.nan, np.nan))
        y = fit.target - 0.025 * (i - 1.5)
        if np.isfinite(thr):
            ax.errorbar(
                [thr],
                [y],
                xerr=[[thr - lo_t], [hi_t - thr]] if np.isfinite(lo_t) else None,
                color=style["color"],
                marker="|",
                markersize=10,
                capsize=3,
                lw=1.2,
            )
    ax.axhline(fits.target, color="0.6", lw=0.8, linestyle=":")
    ax.axhline(fits.guess, color="0.75", lw=0.8, linestyle="-")
    ax.text(xs[0], fits.guess + 0.01, f"chance 1/{round(1 / fits.guess)}", fontsize=8, color="0.4")
    ax.text(xs[0], fits.target + 0.01, f"target {fits.target:.3g}", fontsize=8, color="0.4")
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("SNR (dB)")
    ax.set_ylabel("proportion correct")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(
        loc="lower right", fontsize=8, frameon=True, title="threshold at target", title_fontsize=8
    )
    n_p = len({p for (_, p) in fits.per_participant})
    ax.set_title(title or f"Psychometric functions, pooled over {n_p} participants", fontsize=11)
    return fig


def plot_tracks(
    tracks: pd.DataFrame,
    *,
    participants: Sequence[str] | None = None,
    max_participants: int = 3,
    thresholds: Mapping[tuple[str, str], float] | None = None,
):
    """Adaptive tracks: SNR against trial, one row per participant, one column per condition.

    Filled markers are correct answers, open ones wrong; reversals are ringed in black.
    ``thresholds`` ((condition, participant) -> dB) draws each track's fitted threshold.

    Parameters
    ----------
    tracks : pandas.DataFrame
        One row per trial with ``participant, condition, step, snr_db, correct, reversal``.
    participants : sequence of str or None, optional
        Participants to show; None: all, sorted.
    max_participants : int, optional
        Most participants shown (default 3).
    thresholds : Mapping or None, optional
        (condition, participant) -> threshold in dB, drawn as a dotted line.

    Returns
    -------
    matplotlib.figure.Figure
        The figure.
    """
    parts = (
        list(participants) if participants is not None else sorted(tracks["participant"].unique())
    )
    parts = parts[:max_participants]
    conds = [c for c in CONDITION_STYLE if c in set(tracks["condition"])]
    fig = new_figure(2.6 * len(conds) + 0.4, 2.0 * len(parts) + 0.6)
    axes = fig.subplots(len(parts), len(conds), sharex=True, sharey=True, squeeze=False)
    for r, part in enumerate(parts):
        for c, cond in enumerate(conds):
            ax = axes[r, c]
            t = tracks[(tracks["participant"] == part) & (tracks["condition"] == cond)]
            col = CONDITION_STYLE[cond]["color"]
            ax.plot(t["step"], t["snr_db"], color=col, lw=1.0)
            ok = t["correct"].to_numpy(bool)
            step, snr = t["step"].to_numpy(), t["snr_db"].to_numpy()
            ax.scatter(step[ok], snr[ok], color=col, s=10, zorder=3)
            ax.scatter(step[~ok], snr[~ok], facecolors="white", edgecolors=col, s=10, zorder=3)
            rev = t["reversal"].to_numpy(bool)
            ax.scatter(
                step[rev],
                snr[rev],
                facecolors="none",
                edgecolors="black",
                s=42,
                linewidths=0.8,
                zorder=4,
            )
            if thresholds and (cond, part) in thresholds:
                ax.axhline(thresholds[(cond, part)], color="0.3", lw=0.8, linestyle=":")
            ax.grid(True, alpha=0.3)
            if r == 0:
                ax.set_title(CONDITION_NAMES[cond], fontsize=9)
            if c == 0:
                ax.set_ylabel(f"{part}\nSNR (dB)", fontsize=8)
            if r == len(parts) - 1:
                ax.set_xlabel("trial of the track", fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle(
        "Adaptive tracks (filled: correct, open: wrong, ringed: reversal"
        + (", dotted: fitted threshold)" if thresholds else ")"),
        fontsize=9,
    )
    return fig
