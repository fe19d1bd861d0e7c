"""Presentation timing in a report: when each clip actually started, lab beside online.

``clip_onset_ms`` is stored per trial by both front ends: the Qt app measures the first painted
frame after the trial onset (``docs/experiment.md``, *Timing*); the browser takes
``performance.now()`` at the first frame via ``requestVideoFrameCallback`` minus the trial
onset (``docs/online.md``). This module summarises its distribution per ``mode`` (``lab`` /
``online``) and draws it, so that an online study's report shows how far browsers were from the
lab's timing.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

__all__ = ["clip_onset_summary", "plot_clip_onsets"]

MODES = ("lab", "online")


def _onsets(trials: pd.DataFrame) -> pd.DataFrame:
    if "clip_onset_ms" not in trials.columns:
        return pd.DataFrame(columns=["mode", "clip_onset_ms"])
    mode = trials["mode"] if "mode" in trials.columns else pd.Series("lab", index=trials.index)
    frame = pd.DataFrame({"mode": mode.astype(str), "clip_onset_ms": trials["clip_onset_ms"]})
    return frame.dropna(subset=["clip_onset_ms"])


def clip_onset_summary(trials: pd.DataFrame) -> pd.DataFrame:
    """Per mode: trials measured, participants, min, median, p90, p99, max of ``clip_onset_ms``.

    Empty when no trial has a measured onset (e.g. simulated participants).

    Parameters
    ----------
    trials : pandas.DataFrame
        Trial table with a ``clip_onset_ms`` column (ms); ``mode`` (default ``"lab"``) and
        ``participant`` are used when present.

    Returns
    -------
    pandas.DataFrame
        One row per mode (``lab``, ``online``, then any other), columns ``mode``, ``n_trials``,
        ``n_participants`` (NaN without a ``participant`` column), ``min``, ``median``, ``p90``,
        ``p99``, ``max`` (ms).
    """
    frame = _onsets(trials)
    rows = []
    for mode in [m for m in MODES if m in set(frame["mode"])] + sorted(
        set(frame["mode"]) - set(MODES)
    ):
        values = frame.loc[frame["mode"] == mode, "clip_onset_ms"].to_numpy(float)
        n_participants = (
            trials.loc[frame.index[frame["mode"] == mode], "participant"].nunique()
            if "participant" in trials.columns
            else np.nan
        )
        rows.append(
            {
                "mode": mode,
                "n_trials": len(values),
                "n_participants": n_participants,
                "min": values.min(),
                "median": float(np.median(values)),
                "p90": float(np.percentile(values, 90)),
                "p99": float(np.percentile(values, 99)),
                "max": values.max(),
            }
        )
    return pd.DataFrame(
        rows, columns=["mode", "n_trials", "n_participants", "min", "median", "p90", "p99", "max"]
    )


def plot_clip_onsets(trials: pd.DataFrame):
    """Histograms of ``clip_onset_ms``, one per mode, on a shared axis (a Figure).

    Parameters
    ----------
    trials : pandas.DataFrame
        Trial table with a ``clip_onset_ms`` column (ms) and optionally ``mode``.

    Returns
    -------
    matplotlib.figure.Figure
        Empty axes when no trial has a measured onset.
    """
    from analysis.figures import new_figure

    frame = _onsets(trials)
    fig = new_figure(6.4, 3.2)
    ax = fig.add_subplot(1, 1, 1)
    if frame.empty:
        return fig
    values = frame["clip_onset_ms"].to_numpy(float)
    low, high = float(np.min(values)), float(np.max(values))
    bins = np.linspace(low, high if high > low else low + 1.0, 31)
    colours = {"lab": "#3a6fd8", "online": "#d8703a"}
    for mode, group in frame.groupby("mode", sort=False):
        ax.hist(group["clip_onset_ms"], bins=bins, alpha=0.6, label=f"{mode} (n={len(group)})",
                color=colours.get(str(mode)))  # fmt: skip
    ax.set_xlabel("clip onset after the trial onset (ms)")
    ax.set_ylabel("trials")
    ax.legend(frameon=False)
    return fig
