"""The perceptual regression check: ``avhead check --stimuli PROTOCOL --model M --baseline B``.

Builds a (small) stimulus set of ``PROTOCOL`` with the current model and head, scores it with
the model observer and compares two kinds of figures with a committed baseline:

- ``visual_bilabial_synthetic_audio``: visual-only viseme-class accuracy of the bilabial tokens
  (/b m p/) in the speech-driven synthetic condition (does the head still close its lips?);
- ``cv_<SNR>dB``: the objective C_V (eq. 8, ``synthetic_audio``) at each SNR.

A drop of any of them by more than the tolerance is a regression (exit 1). Other figures
(natural and ``synthetic_true`` visual accuracy, C_A, C_N, C_S) are shown, not checked. The
whole chain is deterministic (seeded noise, tracking and training), so an unchanged model and
head reproduce the baseline exactly.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from analysis.errors import AnalysisError
from avhead._atomic import atomic_write_text

__all__ = [
    "BASELINE_FORMAT",
    "checked_metrics",
    "shown_metrics",
    "StimulusComparison",
    "compare_stimulus_metrics",
    "load_stimulus_baseline",
    "run_stimulus_check",
]

BASELINE_FORMAT = "avhead-stimulus-baseline"
BASELINE_VERSION = 1


def _num(value) -> float:
    return math.nan if value is None else float(value)


def _visual(summary: dict, condition: str, viseme: str, column: str) -> float:
    for row in summary["visual_only"]:
        if row["condition"] == condition and row["viseme"] == viseme:
            return _num(row.get(column))
    return math.nan


def checked_metrics(summary: dict) -> dict[str, float]:
    """The figures the check compares (see the module docstring).

    Parameters
    ----------
    summary : dict
        ``summary.json`` of ``avhead observe``.

    Returns
    -------
    dict
        Figure name -> value.
    """
    out = {
        "visual_bilabial_synthetic_audio": _visual(
            summary, "synthetic_audio", "bilabial", "viseme_accuracy"
        )
    }
    for row in summary["table1"]:
        out[f"cv_{row['snr_db']:g}dB"] = _num(row.get("C_V"))
    return out


def shown_metrics(summary: dict) -> dict[str, float]:
    """The figures the check prints but does not compare.

    Parameters
    ----------
    summary : dict
        ``summary.json`` of ``avhead observe``.

    Returns
    -------
    dict
        Figure name -> value.
    """
    out = {}
    for cond in ("natural", "synthetic_true", "synthetic_audio"):
        out[f"visual_all_{cond}"] = _visual(summary, cond, "all", "accuracy")
    out["visual_bilabial_natural"] = _visual(summary, "natural", "bilabial", "viseme_accuracy")
    out["visual_bilabial_synthetic_true"] = _visual(
        summary, "synthetic_true", "bilabial", "viseme_accuracy"
    )
    for row in summary["table1"]:
        for sym in ("C_A", "C_N", "C_S", "C_S_true"):
            if sym in row:
                out[f"{sym}_{row['snr_db']:g}dB"] = _num(row[sym])
    return out


@dataclass(frozen=True)
class StimulusComparison:
    """The checked figures of a stimulus-level check against its baseline.

    Parameters
    ----------
    rows : tuple
        (name, baseline, current, status) per figure.
    """

    rows: tuple[tuple[str, float, float, str], ...]  # name, baseline, current, status

    @property
    def regressed(self) -> bool:
        return any(r[3] == "REGRESSION" for r in self.rows)

    def table(self) -> str:
        lines = [
            f"{'figure (MODEL OBSERVER)':36s} {'baseline':>9s} {'current':>9s} "
            f"{'change':>8s}  status"
        ]
        for name, base, cur, status in self.rows:
            change = cur - base if math.isfinite(cur) and math.isfinite(base) else math.nan
            lines.append(f"{name:36s} {base:9.3f} {cur:9.3f} {change:+8.3f}  {status}")
        return "\n".join(lines)


def compare_stimulus_metrics(
    baseline: dict[str, float], current: dict[str, float], *, tolerance: float
) -> StimulusComparison:
    """Checked figures: ``REGRESSION`` when current < baseline − tolerance (or it vanished).

    Parameters
    ----------
    baseline : dict
        Figure name -> baseline value.
    current : dict
        Figure name -> current value.
    tolerance : float
        Allowed drop (absolute, >= 0).

    Returns
    -------
    StimulusComparison
        One row per figure.
    """
    if not tolerance >= 0:
        raise AnalysisError(f"the tolerance must be >= 0, got {tolerance!r}")
    rows = []
    for name, base in baseline.items():
        cur = float(current.get(name, math.nan))
        base = float(base)
        if not math.isfinite(base):
            status = "not checked"
        elif not math.isfinite(cur) or cur < base - tolerance:
            status = "REGRESSION"
        elif cur > base + tolerance:
            status = "improved"
        else:
            status = "ok"
        rows.append((name, base, cur, status))
    missing = sorted(set(current) - set(baseline))
    rows += [(name, math.nan, float(current[name]), "new (not in baseline)") for name in missing]
    return StimulusComparison(tuple(rows))


def load_stimulus_baseline(path: str | Path) -> dict:
    """Read and check a stimulus-check baseline file.

    Parameters
    ----------
    path : str or Path
        The JSON file.

    Returns
    -------
    dict
        Its contents.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AnalysisError(
            f"baseline {path} does not exist (write one with --update-baseline)"
        ) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise AnalysisError(f"cannot read the baseline {path}: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != BASELINE_FORMAT:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise AnalysisError(
            f"{path}: expected a stimulus-check baseline (format {BASELINE_FORMAT!r}), "
            f"found {found!r}"
        )
    if data.get("version") != BASELINE_VERSION:
        raise AnalysisError(
            f"{path}: expected baseline version {BASELINE_VERSION}, found {data.get('version')!r}"
        )
    if not isinstance(data.get("checked"), dict) or not data["checked"]:
        raise AnalysisError(f"{path}: field 'checked' must map figure names to numbers")
    return data


def run_stimulus_check(
    *,
    protocol: str | Path,
    model: str | Path,
    baseline: str | Path,
    work: str | Path,
    tolerance: float = 0.1,
    update: bool = False,
    head: str | None = None,
    degrade: str | None = None,
    settings=None,
    jobs: int | None = None,
    echo=print,
) -> int:
    """Build, observe, compare; returns the exit code (0 ok / baseline written, 1 regression).

    Parameters
    ----------
    protocol : str or Path
        The protocol of the small set.
    model : str or Path
        The AV-HMM.
    baseline : str or Path
        The baseline JSON.
    work : str or Path
        Folder of the set, the observer's cache and output.
    tolerance : float, optional
        Allowed drop of each checked figure (default 0.1).
    update : bool, optional
        Write the baseline instead of comparing.
    head : str or None, optional
        Head override.
    degrade : str or None, optional
        A deliberately broken synthesis (:mod:`perceptual.degrade`).
    settings : ObserverSettings or None, optional
        Observer settings (default 3 noise draws, no audio curve).
    jobs : int or None, optional
        Build workers.
    echo : callable, optional
        Where the lines go (default print).

    Returns
    -------
    int
        The exit code: 0 ok or baseline written, 1 regression.
    """
    from analysis.observer.observer import ObserverSettings
    from analysis.observer.run import observe_stimuli
    from perceptual.protocol import load_protocol
    from perceptual.stimuli import build_stimuli

    settings = settings or ObserverSettings(n_draws=3, curve_snrs=())
    if tolerance < 0:
        raise AnalysisError(f"--tolerance must be >= 0, got {tolerance}")
    if not Path(model).is_file():
        raise AnalysisError(f"model {model} does not exist")
    baseline_path = Path(baseline)
    previous = None
    if baseline_path.exists() or not update:
        try:
            previous = load_stimulus_baseline(baseline_path)
        except AnalysisError:
            if not update:
                raise
    proto = load_protocol(protocol)
    work = Path(work)
    name = f"stimuli-{degrade}" if degrade else "stimuli"
    build_stimuli(proto, work / name, model=model, head=head, jobs=jobs, degrade=degrade)
    result = observe_stimuli(
        work / name,
        work / f"observe-{degrade or 'real'}",
        cache=work / "observer-cache",
        settings=settings,
        report=False,
    )
    checked = checked_metrics(result.summary)
    shown = shown_metrics(result.summary)
    echo(
        f"MODEL OBSERVER stimulus check: protocol {proto.name}, {result.summary['n_clips']} clips"
        f" of {result.summary['n_tokens']} tokens"
        + (f", DELIBERATELY BROKEN synthesis ({degrade})" if degrade else "")
    )
    if update:
        if degrade:
            raise AnalysisError("--update-baseline with --degrade would record a broken synthesis")
        data = {
            "format": BASELINE_FORMAT,
            "version": BASELINE_VERSION,
            "protocol": proto.name,
            "protocol_sha256": proto.sha256,
            "settings": {
                "n_draws": settings.n_draws,
                "n_folds": settings.n_folds,
                "seed": settings.seed,
                "visual_normalisation": settings.visual_normalisation,
            },
            "tolerance": tolerance,
            "checked": {k: None if not math.isfinite(v) else v for k, v in checked.items()},
            "shown": {k: None if not math.isfinite(v) else v for k, v in shown.items()},
            "recognisers": result.summary["recognisers"],
        }
        atomic_write_text(baseline_path, json.dumps(data, indent=1, default=_nan_none) + "\n")
        echo(f"baseline written to {baseline_path}")
        echo(compare_stimulus_metrics(checked, checked, tolerance=tolerance).table())
        return 0
    if previous.get("protocol_sha256") not in (None, proto.sha256):
        raise AnalysisError(
            f"baseline {baseline_path} was made with another version of protocol "
            f"{previous.get('protocol')!r}; its figures are not comparable (--update-baseline)"
        )
    base = {k: (math.nan if v is None else float(v)) for k, v in previous["checked"].items()}
    comparison = compare_stimulus_metrics(base, checked, tolerance=tolerance)
    echo(comparison.table())
    for key, value in shown.items():
        echo(f"  shown: {key} = {value:.3f}")
    if comparison.regressed:
        bad = [r[0] for r in comparison.rows if r[3] == "REGRESSION"]
        echo(f"REGRESSION beyond tolerance {tolerance}: {', '.join(bad)}")
        return 1
    echo("OK")
    return 0


def _nan_none(value):
    return None if isinstance(value, float) and not math.isfinite(value) else str(value)
