"""Psychometric fits: maximum likelihood, thresholds, bootstrap intervals, visual benefit,
the threshold report for adaptive designs and the threshold section of the Table-1 report."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.psychometric import (
    fit_batch,
    fit_conditions,
    fit_psychometric,
    inverse_psi,
    is_adaptive_design,
    psi,
    tracks,
)
from analysis.responses import responses_from_frame

G = 1.0 / 9
LABELS = ["b", "d", "f", "j", "k", "m", "p", "s", "t"]


def test_the_fit_is_the_maximum_of_the_likelihood(rng):
    from scipy.optimize import minimize

    x = np.arange(-20.0, 1.0, 2.0)
    n = np.full(x.size, 8)
    k = rng.binomial(n, psi(x, alpha=-10, beta=2.5, guess=G, lapse=0.03))
    fit = fit_batch(x, k, n, guess=G)

    def nll(t):
        p = np.clip(psi(x, alpha=t[0], beta=np.exp(t[1]), guess=G, lapse=t[2]), 1e-12, 1)
        return -np.sum(k * np.log(p) + (n - k) * np.log1p(-p + 1e-15))

    best = min(
        (
            minimize(
                nll,
                [a, np.log(b), 0.02],
                method="L-BFGS-B",
                bounds=[(-60, 30), (np.log(0.05), np.log(60)), (0, 0.1)],
            )
            for a in (-15, -10, -5)
            for b in (1, 3, 8)
        ),
        key=lambda r: r.fun,
    )
    assert fit["loglik"][0] >= -best.fun - 1e-6
    assert fit["alpha"][0] == pytest.approx(best.x[0], abs=0.05)


def test_spread_and_lapse_can_be_fixed_per_fit(rng):
    x = np.arange(-20.0, 1.0, 2.0)
    n = np.full((3, x.size), 10)
    k = rng.binomial(n, psi(x, alpha=-10, beta=2.5, guess=G, lapse=0.02))
    fit = fit_batch(x, k, n, guess=G, beta=np.array([1.0, 2.5, 6.0]), lapse=0.05)
    assert list(fit["beta"]) == pytest.approx([1.0, 2.5, 6.0])
    assert list(fit["lapse"]) == pytest.approx([0.05] * 3)
    free = fit_batch(x, k, n, guess=G)
    assert (free["loglik"] >= fit["loglik"] - 1e-9).all()  # fixing can only lower the optimum


def test_thresholds_slope_and_lapse_recover_a_known_curve(rng):
    snr = np.repeat(np.arange(-24.0, 3.0, 3.0), 60)
    ok = rng.random(snr.size) < psi(snr, alpha=-12.0, beta=2.0, guess=G, lapse=0.02)
    fit = fit_psychometric(snr, ok, guess=G, target=0.75, n_boot=300, seed=1)
    true_75 = inverse_psi(0.75, alpha=-12.0, beta=2.0, guess=G, lapse=0.02)
    true_50 = inverse_psi(G + 0.5 * (1 - G), alpha=-12.0, beta=2.0, guess=G, lapse=0.02)
    assert fit.threshold == pytest.approx(true_75, abs=0.6)
    assert fit.threshold_50 == pytest.approx(true_50, abs=0.6)
    assert fit.slope == pytest.approx((1 - G - 0.02) / 8.0, rel=0.2)
    for name, truth in (("threshold", true_75), ("threshold_50", true_50)):
        lo, hi = fit.ci[name]
        assert lo < truth < hi and hi - lo < 3.0
    assert 0 <= fit.ci["lapse"][0] <= fit.lapse <= fit.ci["lapse"][1] <= 0.1
    assert 0.01 < fit.p_deviance <= 1.0  # the true family fits
    # Data that a logistic cannot describe (non-monotone) give a small p-value.
    bad = np.where(snr > -6, rng.random(snr.size) < 0.3, ok)
    assert fit_psychometric(snr, bad, guess=G, n_boot=200).p_deviance < 0.05


@pytest.mark.parametrize(
    ("snr", "correct", "kw", "message"),
    [
        ([], [], {}, r"expected equal, non-empty SNR and correct arrays, got 0 and 0"),
        ([0.0, np.inf], [True, True], {}, r"every SNR must be finite"),
        ([0.0, 1.0], [True, False], {"target": 0.05}, r"expected 0 < guess \(0.111\) < target"),
        ([0.0, 1.0], [True, False], {"engine": "probit"}, r"engine must be 'ml' or 'psignifit'"),
    ],
)
def test_bad_fit_inputs_are_refused(snr, correct, kw, message):
    with pytest.raises(AnalysisError, match=message):
        fit_psychometric(snr, correct, guess=G, **kw)


def _responses(rng, *, adaptive: bool, n_part=6, shift_sd=1.0):
    """Simulated trials with known curves; adaptive: a crude per-participant staircase."""
    curves = {"audio_only": (-8.0, 2.5), "natural": (-16.0, 2.5), "synthetic_audio": (-11.0, 2.5)}
    rows = []
    for p in range(n_part):
        shift = rng.normal(0, shift_sd)
        for cond, (a, b) in curves.items():
            if adaptive:
                level, snrs, oks = 0.0, [], []
                for _ in range(80):
                    ok = rng.random() < psi(level, alpha=a + shift, beta=b, guess=G, lapse=0.02)
                    snrs.append(level)
                    oks.append(ok)
                    level = level - 2.0 if ok else level + 4.0
            else:
                snrs = list(np.repeat([-20.0, -15.0, -10.0, -5.0, 0.0], 18))
                oks = list(
                    rng.random(len(snrs))
                    < psi(np.array(snrs), alpha=a + shift, beta=b, guess=G, lapse=0.02)
                )
            for i, (s, ok) in enumerate(zip(snrs, oks, strict=True)):
                label = LABELS[i % 9]
                wrong = LABELS[(i + 1) % 9]
                rows.append(
                    {
                        "participant": f"P{p:02d}",
                        "condition": cond,
                        "snr_db": s,
                        "stimulus_label": label,
                        "response": label if ok else wrong,
                        "trial": len(rows),
                    }
                )
    return responses_from_frame(pd.DataFrame(rows), labels="grid-letters"), curves


def test_condition_fits_and_the_visual_benefit_recover_the_simulated_differences(rng):
    responses, curves = _responses(rng, adaptive=False, n_part=10)
    assert not is_adaptive_design(responses)
    fits = fit_conditions(responses, target=0.75, n_boot=200, seed=0)
    assert set(fits.pooled) == set(curves)
    assert len(fits.per_participant) == 30
    for cond, (a, b) in curves.items():
        truth = float(inverse_psi(0.75, alpha=a, beta=b, guess=G, lapse=0.02))
        assert fits.pooled[cond].threshold == pytest.approx(truth, abs=1.2)
    ben = fits.benefit.set_index("contrast")
    assert ben.loc["SRT_A - SRT_N", "benefit_db"] == pytest.approx(8.0, abs=1.0)
    lo, hi = ben.loc["SRT_A - SRT_N", ["low", "high"]]
    assert lo < ben.loc["SRT_A - SRT_N", "benefit_db"] < hi
    ratio = ben.loc["ratio (from audio) = (SRT_A - SRT_S) / (SRT_A - SRT_N)", "benefit_db"]
    assert ratio == pytest.approx(3.0 / 8.0, abs=0.15)
    per = fits.benefit_participants
    assert len(per) == 20 and per["low"].lt(per["benefit_db"]).all()
    table = fits.threshold_table()
    assert list(table["condition"]) == list(curves) and (table["n_participants"] == 10).all()


def test_adaptive_designs_are_recognised_and_their_tracks_mark_reversals(rng):
    responses, _ = _responses(rng, adaptive=True, n_part=2)
    assert is_adaptive_design(responses)
    t = tracks(responses)
    one = t[(t["participant"] == "P00") & (t["condition"] == "natural")]
    snr = one["snr_db"].to_numpy()
    d = np.sign(np.diff(snr))
    expected = [i for i in range(1, len(d)) if d[i] != d[i - 1]]
    assert list(np.flatnonzero(one["reversal"].to_numpy())) == expected


def test_the_cli_writes_a_threshold_report_for_an_adaptive_store(rng, tmp_path, capsys):
    from avhead.cli import main

    responses, _ = _responses(rng, adaptive=True, n_part=4)
    csv = tmp_path / "adaptive.csv"
    responses.trials.drop(columns=["item", "correct"]).to_csv(csv, index=False)
    out = tmp_path / "rep"
    code = main(
        ["report", "responses", str(csv), "-o", str(out), "--boot", "100", "--target", "0.75"]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "Adaptive design" in printed and "SRT_A - SRT_N" in printed
    for name in (
        "thresholds.md",
        "thresholds.tex",
        "benefit.csv",
        "fig6.png",
        "tracks.png",
        "fits.csv",
        "report.html",
    ):
        assert (out / name).is_file(), name
    summary = json.loads((out / "report.json").read_text())
    assert summary["design"] == "adaptive" and summary["settings"]["target"] == 0.75
    assert len(summary["thresholds"]) == 3
    code = main(["report", "responses", str(csv), "-o", str(tmp_path / "bad"), "--target", "0.05"])
    assert code == 2
    assert "target proportion correct must lie between the guess rate" in capsys.readouterr().err


@pytest.mark.slow
def test_the_table1_report_gains_thresholds_and_fitted_curves(rng, tmp_path):
    from analysis.report import analyse_responses, write_response_report

    responses, _ = _responses(rng, adaptive=False, n_part=5)
    analysis = analyse_responses(responses, n_resamples=200, n_boot=100)
    assert analysis.thresholds is not None
    out = write_response_report(analysis, tmp_path / "rep")
    assert (out / "thresholds.md").is_file() and (out / "benefit.md").is_file()
    assert "Thresholds (psychometric fits)" in (out / "report.html").read_text()
    summary = json.loads((out / "report.json").read_text())
    assert {r["condition"] for r in summary["thresholds"]} == {
        "audio_only",
        "natural",
        "synthetic_audio",
    }


@pytest.mark.slow
def test_psignifit_agrees_with_the_maximum_likelihood_fit(rng):
    pytest.importorskip("psignifit")
    snr = np.repeat(np.arange(-24.0, 3.0, 3.0), 40)
    ok = rng.random(snr.size) < psi(snr, alpha=-12.0, beta=2.0, guess=G, lapse=0.02)
    ml = fit_psychometric(snr, ok, guess=G, n_boot=0)
    ps = fit_psychometric(snr, ok, guess=G, engine="psignifit")
    assert ps.engine == "psignifit"
    assert ps.threshold == pytest.approx(ml.threshold, abs=1.0)
    assert ps.ci["alpha"][0] < ps.alpha < ps.ci["alpha"][1]
