"""Thresholds in dB: psychometric fits, visual benefit, tracks — a report of their own or a
section of the Table-1 report.

For an adaptive design (:func:`analysis.psychometric.is_adaptive_design`) ``avhead report``
writes :func:`write_threshold_report`'s folder:

=====================================  =========================================================
``report.html``, ``report.json``       everything; the numbers and settings
``thresholds.{md,tex,csv,html}``       per condition: threshold at the target and at 50 % above
                                       chance, slope, lapse (pooled fit, 95 % intervals), the
                                       participants' mean threshold, goodness of fit
``benefit.{md,tex,csv,html}``          SRT_A − SRT_N, SRT_A − SRT_S (both synthetic variants),
                                       their ratio; mean over participants, 95 % intervals
``benefit_participants.csv``           the same per participant
``fits.csv``                           every fit (pooled and per participant)
``fig6.{png,pdf}``                     fitted curves over the pooled data points
``tracks.png``                         SNR against trial per track, reversals marked
``tracks.csv``                         the tracks behind it
=====================================  =========================================================

For a fixed-SNR design the Table-1 report gains the same tables (:func:`threshold_section`) and
draws the fitted curves in Fig. 6.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import logging
import os
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import tables
from analysis.errors import AnalysisError
from analysis.psychometric import (
    DEFAULT_TARGET,
    ConditionFits,
    fit_conditions,
    is_adaptive_design,
    tracks,
)
from analysis.responses import Responses
from avhead import __version__
from avhead._atomic import atomic_write_text
from avhead.validation import atomic_folder

__all__ = [
    "ThresholdAnalysis",
    "analyse_thresholds",
    "write_threshold_report",
    "threshold_section",
    "protocol_target",
    "threshold_display",
    "benefit_display",
]

_log = logging.getLogger(__name__)
MARKER = "report.json"
_ENGINES = {
    "ml": "maximum likelihood",
    "psignifit": "psignifit 4 (pooled) and maximum likelihood (participants)",
}

_NAMES = {
    "audio_only": "audio only (SRT_A)",
    "natural": "natural (SRT_N)",
    "synthetic_audio": "synthetic from audio (SRT_S)",
    "synthetic_true": "synthetic from true parameters",
}


@dataclass(frozen=True)
class ThresholdAnalysis:
    """Psychometric fits, thresholds and visual benefit of a set of responses.

    Parameters
    ----------
    responses : Responses
        The validated responses.
    fits : ConditionFits
        Pooled and per-participant fits and the visual benefit.
    adaptive : bool
        Whether the design is adaptive (SNRs differ between participants or conditions).
    tracks : pandas.DataFrame
        :func:`analysis.psychometric.tracks` for an adaptive design, else empty.
    settings : dict, optional
        ``target, n_boot, confidence, seed, engine`` of the analysis.
    seconds : float, optional
        Time the analysis took, in seconds.
    """

    responses: Responses
    fits: ConditionFits
    adaptive: bool
    tracks: pd.DataFrame
    settings: dict = field(default_factory=dict)
    seconds: float = 0.0


def protocol_target(manifest) -> float | None:
    """The ``[adaptive] target`` of the protocol inside a manifest (None when there is none).

    Parameters
    ----------
    manifest : Manifest or None
        A stimulus manifest (:func:`analysis.manifest.load_manifest`).

    Returns
    -------
    float or None
        The target (0.7071 when the table omits it); None when the protocol text is absent,
        not TOML, not adaptive, or its target is not a number.
    """
    text = getattr(manifest, "protocol_text", None) if manifest is not None else None
    if not text:
        return None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return None
    table = data.get("adaptive")
    if data.get("procedure") != "adaptive" or not isinstance(table, dict):
        return None
    value = table.get("target", DEFAULT_TARGET)
    return float(value) if isinstance(value, int | float) else None


def analyse_thresholds(
    responses: Responses,
    *,
    target: float = DEFAULT_TARGET,
    n_boot: int = 400,
    confidence: float = 0.95,
    seed: int = 0,
    engine: str = "ml",
) -> ThresholdAnalysis:
    """Fit every condition (pooled and per participant) and compute the visual benefit.

    Parameters
    ----------
    responses : Responses
        Validated responses.
    target : float, optional
        Proportion correct of the thresholds, between the guess rate and 1 (default 0.7071).
    n_boot : int, optional
        Parametric-bootstrap data sets per fit (default 400).
    confidence : float, optional
        Level of the intervals (default 0.95).
    seed : int, optional
        Seed of the bootstraps (default 0).
    engine : {"ml", "psignifit"}, optional
        Engine of the pooled fits (default ``"ml"``).

    Returns
    -------
    ThresholdAnalysis
        The fits, the design kind and (adaptive) the tracks.

    Raises
    ------
    AnalysisError
        If ``target`` is out of range, no trial has a finite SNR, or ``engine`` is unknown.
    """
    start = time.perf_counter()
    guess = 1.0 / len(responses.labels.labels)
    if not guess < target < 1.0:
        raise AnalysisError(
            f"the target proportion correct must lie between the guess rate 1/"
            f"{len(responses.labels.labels)} = {guess:.3f} and 1, got {target:g}"
        )
    fits = fit_conditions(
        responses, target=target, n_boot=n_boot, confidence=confidence, seed=seed, engine=engine
    )
    adaptive = is_adaptive_design(responses)
    return ThresholdAnalysis(
        responses=responses,
        fits=fits,
        adaptive=adaptive,
        tracks=tracks(responses) if adaptive else pd.DataFrame(),
        settings={
            "target": target,
            "n_boot": n_boot,
            "confidence": confidence,
            "seed": seed,
            "engine": engine,
        },
        seconds=time.perf_counter() - start,
    )


def _interval(lo: float, hi: float, digits: int = 1) -> str:
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "–"
    return f"[{lo:.{digits}f}, {hi:.{digits}f}]"


def threshold_display(fits: ConditionFits) -> pd.DataFrame:
    """The threshold table as shown (strings with intervals), one row per condition.

    Parameters
    ----------
    fits : ConditionFits
        The fits.

    Returns
    -------
    pandas.DataFrame
        Index ``condition`` (display names); text columns for the thresholds, slope and lapse
        with their intervals, the participants' mean threshold, deviance p and trials.
    """
    t = fits.threshold_table()
    rows = []
    for r in t.itertuples():
        rows.append(
            {
                "condition": _NAMES.get(r.condition, r.condition),
                f"threshold at {fits.target:.3g} (dB)": f"{r.threshold:.1f} "
                + _interval(r.threshold_low, r.threshold_high),
                "threshold 50 % above chance (dB)": f"{r.threshold_50:.1f} "
                + _interval(r.threshold_50_low, r.threshold_50_high),
                "slope (%/dB)": f"{100 * r.slope:.1f} "
                + _interval(100 * r.slope_low, 100 * r.slope_high),
                "lapse": f"{r.lapse:.3f} " + _interval(r.lapse_low, r.lapse_high, 3),
                "participants' mean threshold (sd)": f"{r.participants_mean_threshold:.1f} "
                f"({r.participants_sd_threshold:.1f})",
                "deviance p": "–" if not np.isfinite(r.p_deviance) else f"{r.p_deviance:.2f}",
                "trials": str(int(r.n_trials)),
            }
        )
    return pd.DataFrame(rows).set_index("condition")


def benefit_display(fits: ConditionFits) -> pd.DataFrame:
    """The visual-benefit table as shown (strings with intervals), one row per contrast.

    Parameters
    ----------
    fits : ConditionFits
        The fits.

    Returns
    -------
    pandas.DataFrame
        Index ``visual benefit`` (the contrast); text columns mean, interval, sd over
        participants and participants.
    """
    rows = []
    for r in fits.benefit.itertuples():
        is_ratio = r.contrast.startswith("ratio")
        digits = 2 if is_ratio else 1
        rows.append(
            {
                "visual benefit": r.contrast,
                "mean": f"{r.benefit_db:.{digits}f}" + ("" if is_ratio else " dB"),
                f"{95}% interval": _interval(r.low, r.high, digits),
                "sd over participants": "–" if not np.isfinite(r.sd) else f"{r.sd:.1f} dB",
                "participants": str(int(r.n_participants)),
            }
        )
    return pd.DataFrame(rows).set_index("visual benefit")


def threshold_section(report, analysis: ThresholdAnalysis, *, with_figure: bool = True) -> None:
    """Add the threshold tables, files and (``with_figure``) Fig. 6 and the tracks to ``report``.

    ``report`` is an :class:`analysis.report_builder.ReportBuilder`.

    Parameters
    ----------
    report : ReportBuilder
        The report being built (files are written to its folder).
    analysis : ThresholdAnalysis
        The result of :func:`analyse_thresholds`.
    with_figure : bool, optional
        Add the fitted psychometric functions figure (default True).
    """
    from analysis import figures

    fits = analysis.fits
    tmp = report.folder
    n_p = len({p for (_, p) in fits.per_participant})
    shown = threshold_display(fits)
    cap = (
        f"Thresholds per condition: pooled psychometric fit (logistic in dB, guess rate 1/"
        f"{round(1 / fits.guess)} fixed, lapse free in [0, 0.1]; 95 % parametric-bootstrap "
        f"intervals), the mean (sd) of the {n_p} participants' own thresholds, and the deviance's "
        "bootstrap p-value (small: the function does not describe the data)"
    )
    report.files += _write_formats(tmp, "thresholds", shown, caption=cap)
    ben = benefit_display(fits)
    ben_cap = (
        f"Visual benefit in dB: the audio-only threshold minus the audio-visual one, per "
        f"participant (own fits), then the mean over the {n_p} participants with a 95 % BCa "
        "bootstrap interval over participants (small-sample expanded); ratio = (SRT_A − SRT_S) / "
        "(SRT_A − SRT_N), the share of the natural face's benefit the head gives"
    )
    if len(ben):
        report.files += _write_formats(tmp, "benefit", ben, caption=ben_cap)
    report.add_csvs(
        {
            "fits.csv": fits.table(),
            "thresholds_numeric.csv": fits.threshold_table(),
            "benefit_numeric.csv": fits.benefit,
            "benefit_participants.csv": fits.benefit_participants,
        }
    )
    report.add_section("Thresholds (psychometric fits)")
    if with_figure:
        report.add_figure(
            figures.plot_psychometric(fits),
            "fig6",
            alt="fitted psychometric functions",
            formats=("png", "pdf"),
        )
    report.add_table(shown, caption=cap, formatters=_as_text(shown))
    if len(ben):
        report.add_section("Visual benefit in dB")
        report.add_table(ben, caption=ben_cap, formatters=_as_text(ben))
    if analysis.adaptive and len(analysis.tracks):
        thr = {key: f.threshold for key, f in fits.per_participant.items()}
        report.add_section("Adaptive tracks")
        report.add_figure(
            figures.plot_tracks(analysis.tracks, thresholds=thr), "tracks", alt="adaptive tracks"
        )
        report.add_csvs({"tracks.csv": analysis.tracks})


def _as_text(frame: pd.DataFrame) -> dict:
    """Formatters that print the (already formatted) cells as they are."""
    return dict.fromkeys(map(str, frame.columns), str)


def _write_formats(tmp: Path, stem: str, frame: pd.DataFrame, *, caption: str) -> list[str]:
    atomic_write_text(
        tmp / f"{stem}.md",
        f"{caption}\n\n" + tables.to_markdown(frame, formatters=_as_text(frame)) + "\n",
    )
    atomic_write_text(
        tmp / f"{stem}.tex",
        tables.to_latex(frame, caption=caption, formatters=_as_text(frame)) + "\n",
    )
    atomic_write_text(
        tmp / f"{stem}.html",
        tables.to_html(frame, caption=caption, formatters=_as_text(frame)) + "\n",
    )
    atomic_write_text(
        tmp / f"{stem}.csv", frame.reset_index().to_csv(index=False, lineterminator="\n")
    )
    return [f"{stem}.{ext}" for ext in ("md", "tex", "html", "csv")]


def write_threshold_report(
    analysis: ThresholdAnalysis,
    out_dir: str | os.PathLike[str],
    *,
    input_path: str | os.PathLike[str] | None = None,
) -> Path:
    """The report folder of an adaptive design (atomically).

    Parameters
    ----------
    analysis : ThresholdAnalysis
        The result of :func:`analyse_thresholds`.
    out_dir : str or os.PathLike
        The report folder, created or replaced (only a folder this function wrote).
    input_path : str, os.PathLike or None, optional
        The responses file, whose sha256 is recorded in ``report.json``.

    Returns
    -------
    pathlib.Path
        ``out_dir``.

    Raises
    ------
    AnalysisError
        If ``out_dir`` is a file or a non-empty folder without ``report.json``.
    """
    import hashlib

    from analysis.figure_workers import FigureWorkers
    from analysis.report_builder import ReportBuilder

    out_dir = Path(out_dir)
    responses = analysis.responses
    with atomic_folder(out_dir, marker=MARKER, error=AnalysisError) as tmp, FigureWorkers() as w:
        report = ReportBuilder(tmp, title="Speech-in-noise thresholds", workers=w)
        report.add_title()
        n_p = len(responses.participants)
        report.add_html(
            f"<p>Responses: <code>{html.escape(Path(responses.source).name)}</code> — {n_p} "
            f"participants, {len(responses.trials)} main trials, conditions "
            f"{', '.join(responses.conditions)}, {len(responses.labels.labels)} response labels; "
            f"{'adaptive tracks' if analysis.adaptive else 'fixed SNRs'}; target proportion "
            f"correct {analysis.fits.target:.3g}; fits by "
            f"{_ENGINES[analysis.settings.get('engine', 'ml')]}"
            f" with {analysis.settings.get('n_boot')} parametric-bootstrap resamples.</p>"
        )
        threshold_section(report, analysis)
        created = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
        report.finish(
            footer_html=f'<p class="note">avhead {html.escape(__version__)}, {created}. Files: '
            f"{', '.join(html.escape(f) for f in report.files)}.</p>"
        )
        sha = hashlib.sha256(Path(input_path).read_bytes()).hexdigest() if input_path else None
        summary = {
            "format": "avhead-threshold-report",
            "version": 1,
            "created": created,
            "avhead_version": __version__,
            "source": str(responses.source),
            "source_sha256": sha,
            "design": "adaptive" if analysis.adaptive else "fixed",
            "n_participants": n_p,
            "n_trials": len(responses.trials),
            "settings": analysis.settings,
            "thresholds": _records(analysis.fits.threshold_table()),
            "benefit": _records(analysis.fits.benefit),
            "files": sorted([*report.files, MARKER]),
        }
        atomic_write_text(tmp / MARKER, json.dumps(summary, indent=2, allow_nan=True) + "\n")
    return out_dir


def _records(frame: pd.DataFrame) -> list[dict]:
    return json.loads(frame.to_json(orient="records"))
