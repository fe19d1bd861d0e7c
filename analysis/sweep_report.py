"""The table and the heatmap of a sweep (:mod:`analysis.sweep`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from avhead._atomic import atomic_path

__all__ = ["results_table", "plot_heatmap", "METRICS"]

#: Per method, the columns of the table (besides the per-combination ones).
METRICS = ("amse", "acc", "amse_pooled", "acc_pooled", "seconds")


def results_table(records: Sequence[dict[str, Any]], methods: Sequence[str]):
    """One row per combination (a pandas DataFrame), sorted by covariance, N, M, t_c.

    Parameters
    ----------
    records : sequence of dict
        Sweep records (:func:`analysis.sweep.load_results`).
    methods : sequence of str
        Conversion methods whose scores become columns.

    Returns
    -------
    pandas.DataFrame
        Columns ``n_states, n_mixtures, context, covariance``, ``status``, training and
        held-out figures, ``<method>_<metric>`` per method, sizes, ``total_seconds`` and
        ``error``; empty when there is no record.
    """
    import pandas as pd

    rows = []
    for r in records:
        row: dict[str, Any] = dict(r["point"])
        row["status"] = r.get("status")
        train, test = r.get("train", {}), r.get("test", {})
        row["train_seconds"] = train.get("seconds")
        row["em_iterations"] = train.get("em_iterations")
        row["converged"] = train.get("converged")
        row["train_log_likelihood_per_frame"] = train.get("log_likelihood_per_frame")
        row["test_log_likelihood_per_frame"] = test.get("log_likelihood_per_frame")
        for m in methods:
            scores = r.get("methods", {}).get(m, {})
            for metric in METRICS:
                row[f"{m}_{metric}"] = scores.get(metric)
        row["n_train_frames"] = train.get("n_frames")
        row["n_test_frames"] = test.get("n_frames")
        row["total_seconds"] = r.get("seconds")
        row["error"] = r.get("error", "")
        rows.append(row)
    columns = ["n_states", "n_mixtures", "context", "covariance"]
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    table = table.sort_values(["covariance", "n_states", "n_mixtures", "context"])
    return table.reset_index(drop=True)[[*columns, *(c for c in table.columns if c not in columns)]]


def _grid(table, method: str, metric: str, covariance: str, states, pairs):
    import numpy as np

    grid = np.full((len(states), len(pairs)), np.nan)
    rows = table[(table["status"] == "ok") & (table["covariance"] == covariance)]
    for _, r in rows.iterrows():
        value = r.get(f"{method}_{metric}")
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
        grid[states.index(r["n_states"]), pairs.index((r["n_mixtures"], r["context"]))] = value
    return grid


def plot_heatmap(table, path: str | Path, *, methods: Sequence[str], title: str = "") -> Path:
    """ACC and AMSE per method (columns) and covariance type (rows); N down, (M, t_c) across.

    Each metric has one colour scale for all its panels; the best cell of each panel is framed
    in red; a dash marks a combination that failed.

    Parameters
    ----------
    table : pandas.DataFrame
        :func:`results_table`'s table.
    path : str or pathlib.Path
        The image file to write.
    methods : sequence of str
        Methods shown, one column of panels each.
    title : str, optional
        Figure title.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    states = sorted(int(n) for n in table["n_states"].unique())
    pairs = sorted(
        {(int(m), int(t)) for m, t in zip(table["n_mixtures"], table["context"], strict=True)}
    )
    covariances = [c for c in ("full", "diag") if c in set(table["covariance"])]
    metrics = (("acc", "viridis", np.nanargmax), ("amse", "viridis_r", np.nanargmin))
    panels = [(metric, cov) for metric, _, _ in metrics for cov in covariances]
    grids = {
        (method, metric, cov): _grid(table, method, metric, cov, states, pairs)
        for method in methods
        for metric, cov in panels
    }
    fig, axes = plt.subplots(
        len(panels),
        len(methods),
        figsize=(
            len(methods) * max(4.0, 0.6 * len(pairs) + 1.8),
            len(panels) * (0.45 * len(states) + 1.3) + 0.5,
        ),
        squeeze=False,
        constrained_layout=True,
    )
    labels = [f"M={m}\ntc={t}" for m, t in pairs]
    for metric, cmap, better in metrics:
        stacked = np.stack([g for (_, mt, _), g in grids.items() if mt == metric])
        lo = float(np.nanmin(stacked)) if np.isfinite(stacked).any() else 0.0
        hi = float(np.nanmax(stacked)) if np.isfinite(stacked).any() else 1.0
        for cov in covariances:
            row = panels.index((metric, cov))
            for col, method in enumerate(methods):
                ax = axes[row][col]
                grid = grids[method, metric, cov]
                image = ax.imshow(grid, cmap=cmap, aspect="auto", vmin=lo, vmax=hi)
                fig.colorbar(image, ax=ax, shrink=0.9)
                finite = np.isfinite(grid)
                for i, j in np.ndindex(grid.shape):
                    if not finite[i, j]:
                        ax.text(j, i, "–", ha="center", va="center", fontsize=8, color="0.5")
                        continue
                    shade = (grid[i, j] - lo) / (hi - lo) if hi > lo else 0.5
                    dark = shade < 0.55 if metric == "acc" else shade > 0.45
                    ax.text(
                        j,
                        i,
                        f"{grid[i, j]:.2f}",
                        ha="center",
                        va="center",
                        fontsize=7,
                        color="white" if dark else "black",
                    )
                if finite.any():
                    bi, bj = np.unravel_index(better(grid), grid.shape)
                    ax.add_patch(
                        plt.Rectangle((bj - 0.5, bi - 0.5), 1, 1, fill=False, edgecolor="red", lw=2)
                    )
                ax.set_xticks(range(len(pairs)), labels, fontsize=7)
                ax.set_yticks(range(len(states)), [str(n) for n in states], fontsize=8)
                ax.set_ylabel("N (states)", fontsize=8)
                if row == len(panels) - 1:
                    ax.set_xlabel("M (mixtures), tc (context)", fontsize=8)
                direction = "higher" if metric == "acc" else "lower"
                ax.set_title(
                    f"{method} {metric.upper()}, {cov} covariance ({direction} is better)",
                    fontsize=8,
                )
    if title:
        fig.suptitle(title, fontsize=10)
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
    return path
