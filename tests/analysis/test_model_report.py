import dataclasses
import json

import numpy as np
import pytest

from analysis.errors import AnalysisError
from analysis.model_eval import evaluate_model
from analysis.model_report import (
    metrics_table,
    per_utterance_table,
    plot_fig5,
    plot_utterance_distribution,
    write_model_report,
)
from avhead.cli import main


@pytest.fixture(scope="module")
def evaluation(synthetic_model_file, synthetic_corpus):
    return evaluate_model(synthetic_model_file, synthetic_corpus, split="test")


def test_metrics_table(evaluation):
    table = metrics_table(evaluation)
    assert list(table.index) == ["AUV0", "AUV11", "AUV2", "AUV14", "overall"]
    assert table.loc["overall", "AMSE"] == pytest.approx(evaluation.amse)
    assert table.loc["overall", "ACC"] == pytest.approx(evaluation.acc)
    assert table.loc["AUV11", "ACC*"] == pytest.approx(evaluation.pooled()["acc_per_parameter"][1])
    np.testing.assert_allclose(table["ACC"].iloc[:4], evaluation.acc_per_parameter)


def test_per_utterance_table(evaluation):
    per = per_utterance_table(evaluation)
    assert list(per["utterance"]) == list(evaluation.utterance_ids)
    assert per["acc"].mean() == pytest.approx(evaluation.acc)
    np.testing.assert_allclose(per["amse_AUV2"], evaluation.amse_per_utterance[:, 2])


def test_report_folder(tmp_path, evaluation, synthetic_corpus):
    out = write_model_report(evaluation, tmp_path / "rep", corpus=synthetic_corpus)
    names = {p.name for p in out.iterdir()}
    assert {
        "report.html",
        "report.json",
        "metrics.md",
        "metrics.tex",
        "metrics.csv",
        "metrics.html",
        "per_utterance.csv",
        "utterances.png",
        "fig5.png",
        "fig5.pdf",
    } == names
    summary = json.loads((out / "report.json").read_text())
    assert summary["format"] == "avhead-model-report"
    assert summary["acc"] == pytest.approx(evaluation.acc)
    assert len(summary["model_sha256"]) == 64
    assert 1 <= len(summary["fig5_utterances"]) <= 3
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 2
    assert "overall" in (out / "metrics.md").read_text()


def test_fig5_utterance_choice(evaluation, synthetic_corpus):
    ids = list(evaluation.utterance_ids)
    _fig, chosen = plot_fig5(evaluation, synthetic_corpus, utterances=[ids[-1]])
    assert chosen == [ids[-1]]
    _fig, chosen = plot_fig5(evaluation, synthetic_corpus)
    assert chosen == ids[: len(chosen)] and len(chosen) == 3  # 2-3 s utterances: three fit
    with pytest.raises(AnalysisError, match="not in the evaluated split"):
        plot_fig5(evaluation, synthetic_corpus, utterances=["nope"])


def test_cli_model_report(tmp_path, synthetic_model_file, synthetic_corpus, capsys):
    out = tmp_path / "rep"
    code = main(
        [
            "report",
            "model",
            "--model",
            str(synthetic_model_file),
            "--corpus",
            str(synthetic_corpus.root),
            "-o",
            str(out),
            "-q",
        ]
    )
    assert code == 0
    assert "overall" in capsys.readouterr().out
    assert (out / "fig5.png").is_file()


def test_cli_model_report_needs_both(tmp_path, synthetic_model_file, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["report", "model", "--model", str(synthetic_model_file), "-o", str(tmp_path / "r")])
    assert exc.value.code == 2
    assert "required: --corpus" in capsys.readouterr().err
    # the model's options belong to the model action only
    with pytest.raises(SystemExit) as exc:
        main(["report", "responses", "r.csv", "--model", "m", "-o", str(tmp_path / "r")])
    assert exc.value.code == 2
    assert "unrecognized arguments: --model m" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_cli_model_report_bad_inputs(tmp_path, synthetic_model_file, synthetic_corpus, capsys):
    out = tmp_path / "r"
    code = main(
        [
            "report",
            "model",
            "--model",
            str(tmp_path / "none.avhmm"),
            "--corpus",
            str(synthetic_corpus.root),
            "-o",
            str(out),
        ]
    )
    assert code == 2
    assert capsys.readouterr().err.startswith("avhead: error:")
    code = main(
        [
            "report",
            "model",
            "--model",
            str(synthetic_model_file),
            "--corpus",
            str(tmp_path),
            "-o",
            str(out),
        ]
    )
    assert code == 2
    code = main(
        [
            "report",
            "model",
            "--model",
            str(synthetic_model_file),
            "--corpus",
            str(synthetic_corpus.root),
            "--utterances",
            "nope",
            "-o",
            str(out),
        ]
    )
    assert code == 2
    assert "not in the evaluated split" in capsys.readouterr().err
    assert not out.exists()


def test_training_overlap_is_flagged(tmp_path, synthetic_model_file, synthetic_corpus, capsys):
    from analysis.model_report import model_training_utterances, training_overlap

    trained_on = model_training_utterances(synthetic_model_file)
    assert trained_on == [u.id for u in synthetic_corpus.split("train")]
    held_out = evaluate_model(synthetic_model_file, synthetic_corpus, split="test")
    assert training_overlap(held_out, trained_on) == []
    assert training_overlap(held_out, None) == []
    out = tmp_path / "rep"
    argv = ["report", "model", "--model", str(synthetic_model_file), "--corpus"]
    argv += [str(synthetic_corpus.root), "--split", "all", "-o", str(out), "-q"]
    assert main(argv) == 0
    assert (
        "WARNING: 12 of the 16 evaluated utterances were used to train" in capsys.readouterr().out
    )
    assert "were used to train the model" in (out / "report.html").read_text()
    assert len(json.loads((out / "report.json").read_text())["training_overlap"]) == 12


def test_utterance_distribution_keeps_outliers_from_squashing_the_boxes(evaluation):
    fig = plot_utterance_distribution(evaluation)
    amse_axis = fig.axes[0]
    assert "drawn as" not in amse_axis.get_title()
    top = amse_axis.get_ylim()[1]
    assert top >= np.nanmax(evaluation.amse_per_utterance) >= 0

    amse = evaluation.amse_per_utterance.copy()
    amse[0, 1] = 50.0 * np.nanmax(amse)  # one utterance with a nearly still parameter
    fig = plot_utterance_distribution(dataclasses.replace(evaluation, amse_per_utterance=amse))
    amse_axis = fig.axes[0]
    assert "values above" in amse_axis.get_title()
    assert amse_axis.get_ylim()[1] < amse[0, 1] / 5
