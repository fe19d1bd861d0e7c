"""Reports say what they are (issue 13, point 2): SIMULATED marking, refused p-values."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.responses import load_responses, responses_from_frame
from analysis.simulate import simulate_responses
from analysis.stats import cluster_logit, gee_logit
from avhead.cli import main
from perceptual.phonetics import LabelSet


@pytest.fixture(scope="module")
def simulated_csv(tmp_path_factory):
    frame, _ = simulate_responses(n_participants=6, rng=3)
    path = tmp_path_factory.mktemp("kind") / "sim.csv"
    frame.assign(kind="simulated").to_csv(path, index=False)
    return path


def test_simulated_report_says_so_everywhere(simulated_csv, tmp_path, capsys):
    out = tmp_path / "report"
    assert (
        main(["report", "responses", str(simulated_csv), "-o", str(out), "--resamples", "200"]) == 0
    )
    printed = capsys.readouterr().out
    assert "Table 1 (6 SIMULATED participants" in printed
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "<title>Intelligibility report — SIMULATED participants</title>" in page
    assert '<p class="banner">SIMULATED: these responses come from simulated' in page
    assert "SIMULATED participants, not data. Average intelligibility" in page  # Table 1 caption
    assert "SIMULATED participants" in (out / "table1.tex").read_text(encoding="utf-8")
    assert json.loads((out / "report.json").read_text())["kind"] == "simulated"


def test_human_report_is_not_marked(simulated_csv, tmp_path, capsys):
    human = tmp_path / "human.csv"
    human.write_text(simulated_csv.read_text().replace(",simulated", ",human"))
    out = tmp_path / "report"
    assert main(["report", "responses", str(human), "-o", str(out), "--resamples", "200"]) == 0
    assert "SIMULATED" not in capsys.readouterr().out
    assert "SIMULATED" not in (out / "report.html").read_text(encoding="utf-8")
    assert json.loads((out / "report.json").read_text())["kind"] == "human"
    assert load_responses(human).kind == "human"


def test_too_few_items_give_no_interaction_p_value():
    labels = LabelSet.from_labels(["ba", "da", "fa", "ka", "pa", "ta"], name="six")
    frame, _ = simulate_responses(n_participants=20, labels=labels, rng=np.random.default_rng(4))
    responses = responses_from_frame(frame, labels=labels)
    assert responses.trials["item"].nunique() == 6
    fit = cluster_logit(responses)
    terms = fit.terms.set_index("term")
    row = terms.loc["condition x SNR"]
    assert row["df"] == 6 and np.isnan(row["p"]) and np.isnan(row["statistic"])
    assert "not tested: 6 contrasts" in row["note"] and "6 items" in row["note"], row["note"]
    assert any("no p-value for the condition x SNR test" in n for n in fit.notes)
    # the GEE (participants as clusters: 20) can still test it
    gee = gee_logit(responses).terms.set_index("term")
    assert np.isfinite(gee.loc["condition x SNR", "p"])


def test_rank_deficient_model_gives_no_p_value():
    labels = LabelSet.from_labels(["ba", "da", "fa", "ka", "pa", "ta", "ma", "sa"], name="eight")
    frame, _ = simulate_responses(n_participants=12, labels=labels, rng=5)
    drop = (frame["condition"] == "natural") & (frame["snr_db"] == frame["snr_db"].min())
    responses = responses_from_frame(frame[~drop].reset_index(drop=True), labels=labels)
    fit = gee_logit(responses)
    assert fit.terms["p"].isna().all() and fit.coefficients["p"].isna().all()
    assert any("rank-deficient" in n for n in fit.notes)


def test_report_shows_why_a_test_is_refused(tmp_path):
    from analysis.report import analyse_responses, write_response_report

    labels = LabelSet.from_labels(["ba", "da", "fa", "ka", "pa", "ta"], name="six")
    frame, _ = simulate_responses(n_participants=8, labels=labels, rng=6)
    analysis = analyse_responses(responses_from_frame(frame, labels=labels), n_resamples=200)
    write_response_report(analysis, tmp_path / "r")
    page = (tmp_path / "r" / "report.html").read_text(encoding="utf-8")
    assert "no p-value for the condition x SNR test" in page and "not tested" in page
