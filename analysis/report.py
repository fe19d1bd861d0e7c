"""The responses report: Table 1, Fig. 6, C_V with intervals, confusions, feature transmission,
the regression, in one folder with a self-contained HTML page.

:func:`analyse_responses` computes everything; :func:`write_response_report` writes the folder
atomically (see :func:`avhead.validation.atomic_folder`). Files (``REPORT/``):

- ``report.html``: everything, images embedded (base64);
- ``report.json``: the numbers (Table 1, C_V intervals, settings);
- ``table1.{md,tex,csv,html}``: Table 1, C_A C_N C_S C_V per SNR (C_S from audio);
- ``table1_synthetic_true.{md,tex,csv,html}``: the same with C_S from the true parameters;
- ``table1_consonant.{md,tex,csv,html}``: Table 1 with consonant-only scoring;
- ``fig6.{png,pdf}``: scores vs SNR, mean ± sd (the paper's Fig. 6);
- ``cv.png``: C_V with BCa intervals and per-participant values;
- ``confusions_snr<S>.png``: consonant confusion heatmaps per SNR;
- ``features.png``: relative information transmitted per feature;
- ``scores.csv``, ``cv.csv``, ``per_participant.csv``, ``cv_participants.csv``,
  ``features.csv``, ``confusions.csv``, ``items.csv``, ``regression.csv``,
  ``regression_terms.csv``, ``contrasts.csv``: the tables behind the figures.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import logging
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import tables
from analysis.confusion import confusion_matrices, feature_scores
from analysis.errors import AnalysisError
from analysis.figure_workers import FigureWorkers
from analysis.intelligibility import IntelligibilityScores, intelligibility_scores
from analysis.manifest import Manifest, check_responses
from analysis.report_builder import ReportBuilder, html_page
from analysis.responses import CONDITIONS, Responses
from analysis.stats import RegressionResult, cluster_logit, gee_logit
from avhead import __version__
from avhead._atomic import atomic_write_text
from avhead.validation import atomic_folder, sha256_file
from perceptual.phonetics import phonetic_table

__all__ = ["ResponseAnalysis", "analyse_responses", "write_response_report", "MARKER"]

_log = logging.getLogger(__name__)

MARKER = "report.json"
REPORT_FORMAT = "avhead-response-report"
REPORT_VERSION = 1

_HEAD_MD = {"C_A": "C_A", "C_N": "C_N", "C_S": "C_S", "C_V": "C_V", "snr_db": "SNR"}
_HEAD_TEX = {
    "C_A": "$C_A$",
    "C_N": "$C_N$",
    "C_S": "$C_S$",
    "C_V": "$C_V$",
    "snr_db": "SNR",
}
_HEAD_HTML = {
    "C_A": "C<sub>A</sub>",
    "C_N": "C<sub>N</sub>",
    "C_S": "C<sub>S</sub>",
    "C_V": "C<sub>V</sub>",
    "snr_db": "SNR",
}


def _snr_label(value: object) -> str:
    v = float(value)  # type: ignore[arg-type]
    return "no noise" if np.isinf(v) else f"{v:g} dB"


@dataclass(frozen=True)
class ResponseAnalysis:
    """Everything the responses report shows.

    Parameters
    ----------
    responses : Responses
        The validated responses.
    scores : dict of str to IntelligibilityScores
        Scores per scoring rule (``"syllable"``, and ``"consonant"`` when the labels split and
        have vowels).
    features : pandas.DataFrame or None
        :func:`analysis.confusion.feature_scores`, None when the labels do not split.
    confusions : dict or None
        Consonant confusion matrices per (condition, SNR), None when the labels do not split.
    regressions : dict of str to RegressionResult or str
        ``"cluster"`` and ``"gee"`` fits, or the reason a fit failed.
    items : pandas.DataFrame
        Proportion correct per stimulus label (rows) and condition (columns).
    manifest : Manifest or None
        The stimulus manifest the responses were checked against.
    notes : list of str, optional
        Notes for the report.
    seconds : float, optional
        Time the analysis took, in seconds.
    thresholds : ThresholdAnalysis or None, optional
        Psychometric fits, thresholds and visual benefit in dB, or None when they failed.
    """

    responses: Responses
    scores: dict[str, IntelligibilityScores]
    features: pd.DataFrame | None
    confusions: dict[tuple[str, float], pd.DataFrame] | None
    regressions: dict[str, RegressionResult | str]
    items: pd.DataFrame
    manifest: Manifest | None
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0
    #: Psychometric fits, thresholds and visual benefit in dB
    #: (:class:`analysis.threshold_report.ThresholdAnalysis`), or None when they failed.
    thresholds: object | None = None


def _item_table(responses: Responses) -> pd.DataFrame:
    trials = responses.trials
    table = trials.pivot_table(
        index="stimulus_label", columns="condition", values="correct", aggfunc="mean", observed=True
    )
    table = table.reindex(index=list(responses.labels.labels)).dropna(how="all")
    table = table[[c for c in CONDITIONS if c in table.columns]]
    table.index.name = "label"
    table.columns = [str(c) for c in table.columns]
    return table


def analyse_responses(
    responses: Responses,
    *,
    manifest: Manifest | None = None,
    confidence: float = 0.95,
    n_resamples: int = 9999,
    seed: int = 0,
    expand: bool = True,
    target: float = 0.7071,
    n_boot: int = 400,
    engine: str = "ml",
) -> ResponseAnalysis:
    """Compute every table of the report (scores, C_V, confusions, features, regressions).

    Also the psychometric fits per condition (``target``, ``n_boot``, ``engine``: see
    :func:`analysis.threshold_report.analyse_thresholds`).

    Parameters
    ----------
    responses : Responses
        Validated responses.
    manifest : Manifest or None, optional
        Check the responses against this stimulus manifest (:func:`check_responses`).
    confidence : float, optional
        Confidence level of the intervals (default 0.95).
    n_resamples : int, optional
        Bootstrap resamples per score interval (default 9999).
    seed : int, optional
        Seed of the bootstraps (default 0).
    expand : bool, optional
        Small-sample expansion of the score intervals (default True).
    target : float, optional
        Proportion correct of the psychometric thresholds (default 0.7071).
    n_boot : int, optional
        Bootstrap resamples of the psychometric fits (default 400).
    engine : str, optional
        Psychometric fit engine (default ``"ml"``).

    Returns
    -------
    ResponseAnalysis
        Every table of the report; fits that fail are recorded as notes or messages.

    Raises
    ------
    AnalysisError
        If the responses disagree with ``manifest``, or the scores cannot be computed.
    """
    start = time.perf_counter()
    notes: list[str] = []
    if responses.n_practice:
        notes.append(f"{responses.n_practice} practice trials were left out")
    if manifest is not None:
        notes += check_responses(responses, manifest)
    scorings = ["syllable"]
    if responses.labels.splits and responses.labels.has_vowels:
        scorings.append("consonant")
    scores = {
        s: intelligibility_scores(
            responses,
            scoring=s,
            confidence=confidence,
            n_resamples=n_resamples,
            seed=seed,
            expand=expand,
        )
        for s in scorings
    }
    for s, sc in scores.items():
        undefined = sc.cv["n_undefined"].sum() if len(sc.cv) else 0
        if undefined:
            notes.append(
                f"{s} scoring: {int(undefined)} participant x SNR cells have C_A = 1, where the "
                "per-participant C_V is undefined (left out of its mean and median)"
            )
        missing = [c for c in ("audio_only", "natural") if c not in responses.conditions]
        if missing:
            notes.append(f"no {', '.join(missing)} trials: C_V cannot be computed")
    features = confusions = None
    if responses.labels.splits:
        features = feature_scores(responses)
        confusions = confusion_matrices(responses, level="consonant")
    else:
        notes.append(
            "the response labels do not split into consonant + vowel: no consonant scoring, "
            "confusions by feature or viseme accuracy"
        )
    regressions: dict[str, RegressionResult | str] = {}
    for name, fit in (("cluster", cluster_logit), ("gee", gee_logit)):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                regressions[name] = fit(responses)
        except AnalysisError as exc:
            regressions[name] = str(exc)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
            regressions[name] = f"the fit failed: {exc}"
    from analysis.threshold_report import analyse_thresholds

    thresholds = None
    try:
        thresholds = analyse_thresholds(
            responses,
            target=target,
            n_boot=n_boot,
            confidence=confidence,
            seed=seed,
            engine=engine,
        )
    except (AnalysisError, np.linalg.LinAlgError, ValueError) as exc:
        notes.append(f"psychometric fits failed: {exc}")
    return ResponseAnalysis(
        thresholds=thresholds,
        responses=responses,
        scores=scores,
        features=features,
        confusions=confusions,
        regressions=regressions,
        items=_item_table(responses),
        manifest=manifest,
        notes=notes,
        seconds=time.perf_counter() - start,
    )


# ----------------------------------------------------------------------------------------------
# writing


def _write_table_formats(
    folder: Path, stem: str, table: pd.DataFrame, *, caption: str
) -> list[str]:
    fmt = {"snr_db": _snr_label}
    atomic_write_text(
        folder / f"{stem}.md", tables.to_markdown(table, formatters=fmt, headers=_HEAD_MD)
    )
    atomic_write_text(
        folder / f"{stem}.tex",
        tables.to_latex(
            table, formatters=fmt, headers=_HEAD_TEX, caption=caption, label=f"tab:{stem}"
        ),
    )
    atomic_write_text(folder / f"{stem}.csv", tables.to_csv(table))
    atomic_write_text(
        folder / f"{stem}.html",
        html_page(
            caption, tables.to_html(table, formatters=fmt, headers=_HEAD_HTML, caption=caption)
        ),
    )
    return [f"{stem}.{ext}" for ext in ("md", "tex", "csv", "html")]


def _title(responses: Responses) -> str:
    return "Intelligibility report" + (" — SIMULATED participants" if responses.simulated else "")


def _p_format(value: object) -> str:
    v = float(value)  # type: ignore[arg-type]
    if np.isnan(v):
        return "–"
    return "< 0.0001" if v < 1e-4 else f"{v:.4f}"


def _regression_html(name: str, result: RegressionResult | str) -> str:
    title = {
        "cluster": "Logistic regression, two-way cluster-robust (participants, items)",
        "gee": "Logistic GEE, participants as clusters (check)",
    }[name]
    out = [f"<h3>{html.escape(title)}</h3>"]
    if isinstance(result, str):
        out.append(f'<p class="note">Not fitted: {html.escape(result)}</p>')
        return "\n".join(out)
    out.append(f'<p class="note">{html.escape(result.method)}; {result.n_obs} trials.</p>')
    stat = "F" if result.test == "F" else "χ²"
    terms = result.terms.set_index("term").rename(columns={"statistic": stat})
    out.append(
        tables.to_html(
            terms,
            decimals={"df": 0, stat: 2},
            formatters={"p": _p_format},
            caption="Wald tests (condition averaged over SNRs, SNR averaged over conditions)",
        )
    )
    coef = result.coefficients.set_index("term")[["estimate", "se", "ci_low", "ci_high", "p"]]
    out.append(
        tables.to_html(
            coef,
            decimals=3,
            formatters={"p": _p_format},
            caption="Coefficients (log-odds; references audio_only and the highest SNR)",
        )
    )
    contrasts = result.contrasts.copy()
    contrasts["snr_db"] = contrasts["snr_db"].map(_snr_label)
    contrasts = contrasts.set_index(["snr_db"])[
        ["contrast", "odds_ratio", "ci_low", "ci_high", "p"]
    ]
    contrasts.index.name = "SNR"
    out.append(
        tables.to_html(
            contrasts,
            decimals=3,
            formatters={"p": _p_format, "contrast": str, "SNR": str},
            caption="Condition contrasts per SNR (odds ratios, 95 % intervals)",
        )
    )
    if result.notes:
        out.append('<p class="note">Fit notes: ' + html.escape("; ".join(result.notes)) + "</p>")
    return "\n".join(out)


def _scores_table(scores: IntelligibilityScores) -> pd.DataFrame:
    s = scores.summary.copy()
    s["SNR"] = s["snr_db"].map(_snr_label)
    s = s.set_index("SNR")[
        ["symbol", "condition", "n_participants", "mean", "sd", "ci_low", "ci_high"]
    ]
    return s.rename(columns={"n_participants": "n"})


def _cv_table(scores: IntelligibilityScores) -> pd.DataFrame:
    c = scores.cv.copy()
    c["SNR"] = c["snr_db"].map(_snr_label)
    return c.set_index("SNR")[
        [
            "synthetic",
            "cv",
            "ci_low",
            "ci_high",
            "n_participants",
            "cv_participant_mean",
            "cv_participant_median",
            "n_undefined",
        ]
    ].rename(
        columns={
            "cv": "C_V",
            "n_participants": "n",
            "cv_participant_mean": "mean of participants' C_V",
            "cv_participant_median": "median",
            "n_undefined": "undefined",
        }
    )


def _ci_name(scores: IntelligibilityScores) -> str:
    return "expanded BCa" if scores.expanded else "BCa"


def _records(frame: pd.DataFrame) -> list[dict]:
    return json.loads(frame.to_json(orient="records", double_precision=15))


def write_response_report(
    analysis: ResponseAnalysis,
    out_dir: str | os.PathLike[str],
    *,
    input_path: str | os.PathLike[str] | None = None,
    banner: str | None = None,
) -> Path:
    """Write the report folder ``out_dir`` (atomically: all of it or none of it).

    The page is the sections of :data:`SECTIONS`, in order; the data files (tables as CSV)
    and ``report.json`` are written beside it.

    Parameters
    ----------
    analysis : ResponseAnalysis
        The result of :func:`analyse_responses`.
    out_dir : str or os.PathLike
        The report folder, created or replaced (only a folder this function wrote).
    input_path : str, os.PathLike or None, optional
        The responses file, recorded (with its sha256) in ``report.json``.
    banner : str or None, optional
        E.g. ``"MODEL OBSERVER"``: heads the page, every table caption and every figure, so a
        report of answers that did not come from people says so in every file.

    Returns
    -------
    pathlib.Path
        ``out_dir``.

    Raises
    ------
    AnalysisError
        If ``out_dir`` is a file or a non-empty folder without ``report.json``.
    """
    out_dir = Path(out_dir)
    with atomic_folder(out_dir, marker=MARKER, error=AnalysisError) as tmp, FigureWorkers() as w:
        title = f"{banner}: intelligibility report" if banner else _title(analysis.responses)
        report = ReportBuilder(tmp, title=title, workers=w)
        table1 = _table1_variants(analysis)
        if banner:
            table1 = [(stem, f"{banner}: {cap}", t1) for stem, cap, t1 in table1]
            add_figure = report.add_figure

            def marked(fig, stem, **kwargs):
                fig.text(
                    0.005,
                    0.005,
                    banner,
                    ha="left",
                    va="bottom",
                    fontsize=9,
                    color="#a00",
                    weight="bold",
                )
                return add_figure(fig, stem, **kwargs)

            report.add_figure = marked
            report.add_title()
            report.add_banner(
                f"{banner}: these answers come from a recogniser, not from people; they are no "
                "estimate of human intelligibility."
            )
            report.add_title = lambda text=None: None  # the overview's title is already there
        for stem, cap, t1 in table1:
            report.files += _write_table_formats(tmp, stem, t1, caption=cap)
            if banner:  # markdown tables carry no caption: the banner goes above
                md = tmp / f"{stem}.md"
                atomic_write_text(md, f"{banner}\n\n" + md.read_text(encoding="utf-8"))
        report.add_csvs(_data_tables(analysis))
        for section in SECTIONS:
            section(report, analysis, table1)
        created = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
        report.finish(
            footer_html=f'<p class="note">avhead {html.escape(__version__)}, {created}. '
            f"Files: {', '.join(html.escape(f) for f in report.files)}.</p>"
        )
        summary = _summary(analysis, table1, created=created, input_path=input_path)
        summary["banner"] = banner
        summary["files"] = sorted([*report.files, MARKER])
        atomic_write_text(tmp / MARKER, json.dumps(summary, indent=2, allow_nan=True) + "\n")
    return out_dir


Table1Variants = list[tuple[str, str, pd.DataFrame]]


def _table1_variants(analysis: ResponseAnalysis) -> Table1Variants:
    """(file stem, caption, table) of each Table 1 the responses support."""
    responses = analysis.responses
    out = []
    for stem, scoring, synthetic, caption in (
        ("table1", "syllable", "synthetic_audio", "C_S from the speech-driven animation"),
        ("table1_synthetic_true", "syllable", "synthetic_true", "C_S from the true parameters"),
        ("table1_consonant", "consonant", "synthetic_audio", "consonant-only scoring"),
    ):
        sc = analysis.scores.get(scoring)
        if sc is None or (synthetic not in responses.conditions and stem != "table1"):
            continue
        cap = (
            f"{'SIMULATED participants, not data. ' if responses.simulated else ''}"
            "Average intelligibility scores C_A, C_N, C_S and relative visual contribution "
            f"C_V per SNR ({caption}; {len(responses.participants)} "
            f"{'simulated ' if responses.simulated else ''}participants)"
        )
        out.append((stem, cap, sc.table1(synthetic=synthetic)))
    return out


def _data_tables(analysis: ResponseAnalysis) -> dict[str, pd.DataFrame]:
    """The CSV files behind the figures and tables."""
    scores = analysis.scores
    csvs = {
        "scores.csv": pd.concat([sc.summary.assign(scoring=k) for k, sc in scores.items()]),
        "cv.csv": pd.concat([sc.cv.assign(scoring=k) for k, sc in scores.items()]),
        "per_participant.csv": pd.concat(
            [sc.per_participant.assign(scoring=k) for k, sc in scores.items()]
        ),
        "cv_participants.csv": pd.concat(
            [sc.cv_participants.assign(scoring=k) for k, sc in scores.items()]
        ),
        "items.csv": analysis.items.reset_index(),
    }
    if analysis.features is not None:
        csvs["features.csv"] = analysis.features
    if analysis.confusions is not None:
        csvs["confusions.csv"] = pd.concat(
            [
                m.stack().rename("count").reset_index().assign(condition=c, snr_db=s)
                for (c, s), m in analysis.confusions.items()
            ]
        )[["condition", "snr_db", "stimulus", "response", "count"]]
    fits = {k: v for k, v in analysis.regressions.items() if not isinstance(v, str)}
    if fits:
        csvs["regression.csv"] = pd.concat(
            [r.coefficients.assign(model=k) for k, r in fits.items()]
        )
        csvs["regression_terms.csv"] = pd.concat(
            [r.terms.assign(model=k, test=r.test) for k, r in fits.items()]
        )
        csvs["contrasts.csv"] = pd.concat([r.contrasts.assign(model=k) for k, r in fits.items()])
    return csvs


# -- the sections of the page, in order ---------------------------------------------------


def _section_overview(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    responses = analysis.responses
    main = analysis.scores["syllable"]
    report.add_title()
    if responses.simulated:
        report.add_banner(
            "SIMULATED: these responses come from simulated participants (a model observer), "
            "not from people. The numbers test the analysis and the set-up; they are not "
            "results about intelligibility."
        )
    src = html.escape(Path(responses.source).name)
    proto = ""
    if analysis.manifest is not None:
        m = analysis.manifest
        proto = (
            f" Stimuli: <code>{html.escape(str(m.path))}</code>, protocol "
            f"<code>{html.escape(m.protocol_name)}</code> "
            f"(sha256 {html.escape(m.protocol_sha256[:12])}…)."
        )
    name = responses.labels.name
    report.add_html(
        f"<p>Responses: <code>{src}</code> — {len(responses.participants)} participants, "
        f"{len(responses.trials)} main trials, conditions {', '.join(responses.conditions)}, "
        f"SNRs {', '.join(_snr_label(s) for s in responses.snrs_db)}, "
        f"{len(responses.labels.labels)} response labels"
        f"{' (' + html.escape(name) + ')' if name else ''}.{proto}</p>"
    )
    report.add_note(
        "Scores are proportions correct per participant, averaged over "
        "participants (sd over participants, ddof = 1). C<sub>V</sub> = 1 − (C<sub>N</sub> − "
        "C<sub>S</sub>) / (1 − C<sub>A</sub>) (eq. 8) from the means, as in the paper; "
        f"intervals: {main.confidence:.0%} BCa bootstrap over participants "
        f"({main.n_resamples} resamples, seed {main.seed}"
        + (", with the small-sample expansion" if main.expanded else "")
        + "), paired (a participant's conditions are resampled together)."
    )


def _section_presentation(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    """The methods table of how the sessions were presented (stores of the GUI only)."""
    from analysis.store import presentation_rows, read_presentation

    path = Path(analysis.responses.source)
    if path.suffix.lower() not in (".sqlite", ".db") or not path.is_file():
        return
    frame = presentation_rows(read_presentation(path))
    if frame.empty:
        report.add_note("Presentation: not recorded (level not calibrated).")
        return
    report.add_section("Methods: presentation")
    if frame["audio output"].str.startswith("SILENT").any():
        report.add_note("<b>Some sessions were silent</b> (no audio device).")
    report.add_table(frame, caption="Audio output, presentation level and A/V offset per session")


def _section_table1(report: ReportBuilder, analysis: ResponseAnalysis, table1) -> None:
    report.add_section("Table 1")
    for _stem, cap, t1 in table1:
        report.add_table(t1, caption=cap, formatters={"snr_db": _snr_label}, headers=_HEAD_HTML)


def _section_scores(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    from analysis import figures

    report.add_section("Scores (Fig. 6)")
    main = analysis.scores["syllable"]
    curves = analysis.thresholds.fits.pooled if analysis.thresholds is not None else None
    report.add_figure(
        figures.plot_scores(main, curves=curves),
        "fig6",
        alt="Fig. 6: intelligibility scores vs SNR",
        formats=("png", "pdf"),
    )
    for scoring, sc in analysis.scores.items():
        report.add_table(
            _scores_table(sc),
            decimals={"n": 0},
            formatters={"symbol": str, "condition": str, "SNR": str},
            caption=f"Scores per condition, {scoring} scoring (mean, sd, "
            f"{sc.confidence:.0%} {_ci_name(sc)} interval of the mean)",
        )
    if "consonant" in analysis.scores:
        report.add_figure(
            figures.plot_scores(analysis.scores["consonant"]),
            "fig6_consonant",
            alt="scores, consonant-only scoring",
        )


def _section_cv(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    from analysis import figures

    main = analysis.scores["syllable"]
    if not len(main.cv):
        return
    report.add_section("Relative visual contribution C<sub>V</sub>")
    report.add_figure(figures.plot_cv(main), "cv", alt="C_V with intervals")
    for scoring, sc in analysis.scores.items():
        report.add_table(
            _cv_table(sc),
            decimals={"n": 0, "undefined": 0},
            formatters={"synthetic": str, "SNR": str},
            caption=f"C_V per SNR, {scoring} scoring: from the means with its "
            f"{sc.confidence:.0%} {_ci_name(sc)} interval, and the mean / median "
            "of the participants' own C_V",
        )


def _section_confusions(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    from analysis import figures

    if analysis.features is None:
        return
    responses = analysis.responses
    report.add_section("Confusions and information transmitted")
    report.add_note(
        "Consonant confusions pooled over participants; information "
        "transmitted (Miller &amp; Nicely 1955) relative to the stimulus-feature entropy; "
        "the viseme row is viseme-class accuracy and transmission."
    )
    report.add_figure(
        figures.plot_feature_transmission(analysis.features),
        "features",
        alt="information transmitted per feature",
    )
    feats = analysis.features.copy()
    feats["SNR"] = feats["snr_db"].map(_snr_label)
    for value, cap in (
        ("accuracy", "Accuracy per level (viseme: viseme-class accuracy)"),
        ("relative", "Relative information transmitted T/H"),
    ):
        frame = feats.pivot_table(
            index=["level", "SNR"], columns="condition", values=value, sort=False
        )
        frame = frame[[c for c in CONDITIONS if c in frame.columns]]
        frame.index = [f"{a}, {b}" for a, b in frame.index]
        frame.index.name = "level, SNR"
        report.add_table(frame, decimals=3, caption=cap)
    if analysis.confusions is not None:
        for snr in responses.snrs_db:
            mats = {c: analysis.confusions[(c, snr)] for c in responses.conditions}
            fig = figures.plot_confusions(
                mats, title=f"Consonant confusions at {_snr_label(snr)} (rows: stimulus)"
            )
            report.add_figure(fig, f"confusions_snr{snr:g}", alt=f"confusions at {snr:g} dB")


def _section_timing(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    """Clip-onset distribution per mode (lab / online), when the responses carry it."""
    from analysis.timing import clip_onset_summary, plot_clip_onsets

    trials = analysis.responses.trials
    summary = clip_onset_summary(trials)
    if summary.empty:
        return
    report.add_section("Presentation timing")
    report.add_note(
        "Delay from each trial's onset to its clip's first frame, ms: lab sessions measured by "
        "the Qt player, online sessions by the browser (<code>requestVideoFrameCallback</code>)."
    )
    report.add_csvs({"timing.csv": summary})
    report.add_table(summary.set_index("mode"), decimals=1, caption="Clip onset (ms)")
    report.add_figure(plot_clip_onsets(trials), "timing", alt="clip onset distribution per mode")


def _section_items(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    report.add_section("Items")
    items = analysis.items.copy()
    table = phonetic_table()
    items.index = [f"{x} /{table.ipa(x)}/" for x in items.index]
    items.index.name = "label"
    report.add_table(items, decimals=3, caption="Proportion correct per item (all SNRs)")


def _section_statistics(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    report.add_section("Statistics")
    for name, result in analysis.regressions.items():
        report.add_html(_regression_html(name, result))


def _section_thresholds(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    if analysis.thresholds is None:
        return
    from analysis.threshold_report import threshold_section

    report.add_note("Fig. 6 draws the pooled psychometric fits (below) through the points.")
    threshold_section(report, analysis.thresholds, with_figure=False)


def _section_notes(report: ReportBuilder, analysis: ResponseAnalysis, _table1) -> None:
    report.add_list("Notes", analysis.notes)


#: The sections of the responses report, in page order: ``section(report, analysis, table1)``.
SECTIONS = (
    _section_overview,
    _section_presentation,
    _section_table1,
    _section_scores,
    _section_thresholds,
    _section_cv,
    _section_confusions,
    _section_timing,
    _section_items,
    _section_statistics,
    _section_notes,
)


def _summary(analysis: ResponseAnalysis, table1, *, created: str, input_path) -> dict:
    """The numbers of the report (``report.json``), without its file list."""
    responses = analysis.responses
    main = analysis.scores["syllable"]
    return {
        "format": REPORT_FORMAT,
        "version": REPORT_VERSION,
        "created": created,
        "avhead_version": __version__,
        "kind": responses.kind or "unknown",
        "source": str(responses.source),
        "source_sha256": sha256_file(Path(input_path)) if input_path else None,
        "manifest": str(analysis.manifest.path) if analysis.manifest else None,
        "n_participants": len(responses.participants),
        "n_trials": len(responses.trials),
        "n_practice_dropped": responses.n_practice,
        "labels": list(responses.labels.labels),
        "conditions": list(responses.conditions),
        "snrs_db": list(responses.snrs_db),
        "bootstrap": {
            "method": "BCa, expanded" if main.expanded else "BCa",
            "confidence": main.confidence,
            "n_resamples": main.n_resamples,
            "seed": main.seed,
        },
        "table1": {stem: _records(t1.reset_index()) for stem, _cap, t1 in table1},
        "cv": {k: _records(sc.cv) for k, sc in analysis.scores.items()},
        "thresholds": (
            _records(analysis.thresholds.fits.threshold_table())
            if analysis.thresholds is not None
            else None
        ),
        "benefit": (
            _records(analysis.thresholds.fits.benefit) if analysis.thresholds is not None else None
        ),
        "notes": analysis.notes,
    }
