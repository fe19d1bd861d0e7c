"""The model-quality regression check: AMSE / ACC on the held-out split against a baseline.

A baseline is a small JSON file (``format = "avhead-model-baseline"``, ``version = 1``) holding
the settings of the evaluation (split, conversion method, HMMI init, visual parameter names) and
its results (AMSE and ACC overall and per parameter, mean over utterances; the pooled values for
information). :func:`compare` recomputes nothing: it compares a fresh
:class:`analysis.model_eval.ModelEvaluation` with the baseline and flags a *regression* when AMSE
rose or ACC fell by more than the tolerance (absolute). Overall values are always checked;
per-parameter values only when a parameter tolerance is given.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.errors import AnalysisError
from avhead import __version__
from avhead._atomic import atomic_write_text

__all__ = [
    "BASELINE_FORMAT",
    "BASELINE_VERSION",
    "CheckRow",
    "CheckResult",
    "baseline_from_evaluation",
    "load_baseline",
    "write_baseline",
    "compare",
]

BASELINE_FORMAT = "avhead-model-baseline"
BASELINE_VERSION = 1
SETTINGS = ("split", "method", "init")


def _finite(x: Any) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def baseline_from_evaluation(evaluation, *, model_sha256: str | None = None) -> dict[str, Any]:
    """The baseline record of an evaluation.

    Parameters
    ----------
    evaluation : ModelEvaluation
        The evaluation (:func:`analysis.model_eval.evaluate_model`).
    model_sha256 : str or None, optional
        Hex sha256 of the model file, recorded as is.

    Returns
    -------
    dict
        The JSON-able baseline: format, version, provenance, settings and the AMSE/ACC figures.
    """
    d = evaluation.to_dict()
    return {
        "format": BASELINE_FORMAT,
        "version": BASELINE_VERSION,
        "created": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
        "avhead_version": __version__,
        "model": d["model"],
        "model_sha256": model_sha256,
        "corpus": d["corpus"],
        "split": d["split"],
        "method": d["method"],
        "init": d["init"],
        "visual_names": d["visual_names"],
        "n_utterances": d["n_utterances"],
        "n_frames": d["n_frames"],
        "aggregation": d["aggregation"],
        "amse": d["amse"],
        "acc": d["acc"],
        "amse_per_parameter": d["amse_per_parameter"],
        "acc_per_parameter": d["acc_per_parameter"],
        "pooled": d["pooled"],
    }


def load_baseline(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a baseline file.

    Parameters
    ----------
    path : str or os.PathLike
        The baseline JSON file.

    Returns
    -------
    dict
        The baseline record.

    Raises
    ------
    AnalysisError
        If the file is missing, not JSON, of another format or version, lacks a field, or its
        AMSE/ACC are not numbers.
    """
    path = Path(path)
    if not path.is_file():
        raise AnalysisError(f"baseline {path} does not exist (create it with --update-baseline)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"baseline {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != BASELINE_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise AnalysisError(f"baseline {path}: expected format {BASELINE_FORMAT!r}, got {found!r}")
    if data.get("version") != BASELINE_VERSION:
        raise AnalysisError(
            f"baseline {path}: expected version {BASELINE_VERSION}, got {data.get('version')!r}"
        )
    for key in (
        *SETTINGS,
        "visual_names",
        "amse",
        "acc",
        "amse_per_parameter",
        "acc_per_parameter",
    ):
        if key not in data:
            raise AnalysisError(f"baseline {path} lacks {key!r}")
    for key in ("amse", "acc"):
        value = data[key]
        if value is not None and not isinstance(value, int | float):
            raise AnalysisError(f"baseline {path}: {key} must be a number, got {value!r}")
    return data


def write_baseline(path: str | os.PathLike[str], baseline: dict[str, Any]) -> Path:
    """Write a baseline atomically, with portable model and corpus paths.

    Its model and corpus paths are recorded relative to the baseline's folder (or to the
    reference-data folder), so that it means the same elsewhere.

    Parameters
    ----------
    path : str or os.PathLike
        The baseline JSON file to write.
    baseline : dict
        The record (:func:`baseline_from_evaluation`); not modified.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from avhead.data import portable_path

    path = Path(path)
    baseline = dict(baseline)
    for key in ("model", "corpus"):
        if baseline.get(key):
            baseline[key] = portable_path(baseline[key], base=path.parent)
    atomic_write_text(path, json.dumps(baseline, indent=2, sort_keys=False) + "\n")
    return path


@dataclass(frozen=True)
class CheckRow:
    """One compared value.

    Parameters
    ----------
    metric : str
        ``"AMSE"`` or ``"ACC"``.
    parameter : str
        A visual parameter or ``"overall"``.
    baseline : float or None
        The baseline's value (None: not recorded or not finite).
    current : float or None
        The evaluation's value (None: undefined).
    tolerance : float or None
        Allowed worsening; None: shown, not enforced.
    status : str
        ``"ok"``, ``"REGRESSION"``, ``"improved"``, ``"new"`` or ``"undefined"``.
    """

    metric: str  # "AMSE" or "ACC"
    parameter: str  # a visual parameter or "overall"
    baseline: float | None
    current: float | None
    tolerance: float | None  # None: shown, not enforced
    status: str  # "ok", "REGRESSION", "improved", "new", "undefined"

    @property
    def change(self) -> float | None:
        if self.baseline is None or self.current is None:
            return None
        return self.current - self.baseline


@dataclass(frozen=True)
class CheckResult:
    """The comparison of an evaluation with a baseline.

    Parameters
    ----------
    rows : tuple of CheckRow
        Every compared value: overall, then per parameter, for AMSE and ACC.
    settings : dict
        The evaluation's settings (split, method, ...) and its sizes.
    """

    rows: tuple[CheckRow, ...]
    settings: dict[str, Any]

    @property
    def regressed(self) -> bool:
        return any(r.status == "REGRESSION" for r in self.rows)

    def table(self) -> str:
        """Plain-text table of every compared value."""
        width = max(9, *(len(r.parameter) for r in self.rows))

        def f(x: float | None, signed: bool = False) -> str:
            if x is None:
                return "–".rjust(8)
            return f"{x:+8.4f}" if signed else f"{x:8.4f}"

        lines = [
            f"{'metric':6} {'parameter':<{width}} {'baseline':>8} {'current':>8} {'change':>8} "
            f"{'tol':>7}  status"
        ]
        for r in self.rows:
            tol = "–" if r.tolerance is None else f"{r.tolerance:.4f}"
            lines.append(
                f"{r.metric:6} {r.parameter:<{width}} {f(r.baseline)} {f(r.current)} "
                f"{f(r.change, True)} {tol:>7}  {r.status}"
            )
        return "\n".join(lines)


def _status(metric: str, base: float | None, cur: float | None, tol: float | None) -> str:
    if cur is None:
        return "undefined"
    if base is None:
        return "new"
    worse = (cur - base) if metric == "AMSE" else (base - cur)
    if tol is not None and worse > tol:
        return "REGRESSION"
    if tol is not None and worse < -tol:
        return "improved"
    return "ok"


def compare(
    evaluation,
    baseline: dict[str, Any],
    *,
    tolerance: float = 0.01,
    parameter_tolerance: float | None = None,
) -> CheckResult:
    """Compare an evaluation with a baseline (see the module docstring).

    Parameters
    ----------
    evaluation : ModelEvaluation
        The current evaluation.
    baseline : dict
        A baseline record (:func:`load_baseline`).
    tolerance : float, optional
        Allowed worsening of the overall AMSE and ACC (default 0.01).
    parameter_tolerance : float or None, optional
        Allowed worsening per parameter; None: per-parameter values are shown, not enforced.

    Returns
    -------
    CheckResult
        The compared values and their status.

    Raises
    ------
    AnalysisError
        when the evaluation's split, method, init or visual parameters differ from the
        baseline's (the numbers would not be comparable), or a tolerance is negative.
    """
    if not (isinstance(tolerance, int | float) and tolerance >= 0):
        raise AnalysisError(f"tolerance must be a number >= 0, got {tolerance!r}")
    if parameter_tolerance is not None and not parameter_tolerance >= 0:
        raise AnalysisError(f"parameter tolerance must be >= 0, got {parameter_tolerance!r}")
    current = evaluation.to_dict()
    for key in SETTINGS:
        if baseline[key] != current[key]:
            raise AnalysisError(
                f"the baseline was computed with {key} {baseline[key]!r}, this evaluation uses "
                f"{current[key]!r}; use the same settings or --update-baseline"
            )
    if list(baseline["visual_names"]) != list(current["visual_names"]):
        raise AnalysisError(
            f"the baseline has visual parameters {', '.join(baseline['visual_names'])}, the "
            f"model {', '.join(current['visual_names'])}"
        )
    rows = []
    for metric, key in (("AMSE", "amse"), ("ACC", "acc")):
        base, cur = _finite_or_none(baseline[key]), _finite_or_none(current[key])
        rows.append(
            CheckRow(metric, "overall", base, cur, tolerance, _status(metric, base, cur, tolerance))
        )
        for name in current["visual_names"]:
            base = _finite_or_none(baseline[f"{key}_per_parameter"].get(name))
            cur = _finite_or_none(current[f"{key}_per_parameter"].get(name))
            rows.append(
                CheckRow(
                    metric,
                    name,
                    base,
                    cur,
                    parameter_tolerance,
                    _status(metric, base, cur, parameter_tolerance),
                )
            )
    settings = {k: current[k] for k in (*SETTINGS, "n_utterances", "n_frames")}
    return CheckResult(rows=tuple(rows), settings=settings)


def _finite_or_none(x: Any) -> float | None:
    try:
        return _finite(x)
    except (TypeError, ValueError):
        return None
