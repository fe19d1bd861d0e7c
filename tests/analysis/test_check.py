import json

import pytest

from analysis.check import baseline_from_evaluation, compare, load_baseline, write_baseline
from analysis.errors import AnalysisError
from analysis.model_eval import evaluate_model
from avhead.cli import main


@pytest.fixture(scope="module")
def evaluation(synthetic_model_file, synthetic_corpus):
    return evaluate_model(synthetic_model_file, synthetic_corpus, split="test")


@pytest.fixture
def args(synthetic_model_file, synthetic_corpus, tmp_path):
    baseline = tmp_path / "baseline.json"
    return baseline, [
        "check",
        "--model",
        str(synthetic_model_file),
        "--corpus",
        str(synthetic_corpus.root),
        "--baseline",
        str(baseline),
        "-q",
    ]


def _shift(baseline, amse=0.0, acc=0.0, parameter=None):
    b = json.loads(json.dumps(baseline))
    if parameter is None:
        b["amse"] += amse
        b["acc"] += acc
    else:
        b["amse_per_parameter"][parameter] += amse
        b["acc_per_parameter"][parameter] += acc
    return b


def test_compare_with_itself(evaluation):
    base = baseline_from_evaluation(evaluation)
    result = compare(evaluation, base)
    assert not result.regressed
    assert {r.status for r in result.rows} == {"ok"}
    assert len(result.rows) == 2 * (1 + 4)
    assert "AMSE" in result.table() and "AUV14" in result.table()


def test_regressions_and_improvements(evaluation):
    base = baseline_from_evaluation(evaluation)
    # the baseline was better: current AMSE is 0.05 higher -> regression
    worse = compare(evaluation, _shift(base, amse=-0.05), tolerance=0.01)
    assert worse.regressed
    row = next(r for r in worse.rows if r.metric == "AMSE" and r.parameter == "overall")
    assert row.status == "REGRESSION" and row.change == pytest.approx(0.05)
    # ACC fell by 0.05 -> regression; within a 0.1 tolerance it is fine
    assert compare(evaluation, _shift(base, acc=0.05), tolerance=0.01).regressed
    assert not compare(evaluation, _shift(base, acc=0.05), tolerance=0.1).regressed
    better = compare(evaluation, _shift(base, acc=-0.05), tolerance=0.01)
    assert not better.regressed
    assert any(r.status == "improved" for r in better.rows)
    # per-parameter changes are only enforced with a parameter tolerance
    shifted = _shift(base, acc=0.2, parameter="AUV2")
    assert not compare(evaluation, shifted).regressed
    assert compare(evaluation, shifted, parameter_tolerance=0.05).regressed


def test_settings_must_match(evaluation):
    base = baseline_from_evaluation(evaluation)
    with pytest.raises(AnalysisError, match="computed with method 'mmse'"):
        compare(evaluation, {**base, "method": "mmse"})
    with pytest.raises(AnalysisError, match="visual parameters"):
        compare(evaluation, {**base, "visual_names": ["a", "b", "c", "d"]})
    with pytest.raises(AnalysisError, match="tolerance must be"):
        compare(evaluation, base, tolerance=-1)


def test_baseline_file(tmp_path, evaluation):
    path = write_baseline(tmp_path / "b.json", baseline_from_evaluation(evaluation))
    assert load_baseline(path)["acc"] == pytest.approx(evaluation.acc)
    for content, message in (
        ("{", "not valid JSON"),
        ('{"format": "x"}', "expected format 'avhead-model-baseline'"),
        ('{"format": "avhead-model-baseline", "version": 9}', "expected version 1"),
        ('{"format": "avhead-model-baseline", "version": 1}', "lacks 'split'"),
    ):
        path.write_text(content)
        with pytest.raises(AnalysisError, match=message):
            load_baseline(path)
    with pytest.raises(AnalysisError, match="does not exist"):
        load_baseline(tmp_path / "none.json")


def test_cli_check_cycle(args, capsys):
    baseline, argv = args
    assert main(argv) == 2  # no baseline yet
    assert "--update-baseline" in capsys.readouterr().err
    assert main([*argv, "--update-baseline"]) == 0
    assert "baseline written" in capsys.readouterr().out
    data = json.loads(baseline.read_text())
    assert data["split"] == "test" and data["method"] == "hmmi"
    assert main(argv) == 0  # same model, same numbers
    out = capsys.readouterr().out
    assert "OK" in out and "REGRESSION" not in out
    # pretend the baseline model was much better
    data["acc"] += 0.1
    baseline.write_text(json.dumps(data))
    assert main(argv) == 1
    assert "REGRESSION beyond tolerance: ACC overall" in capsys.readouterr().out
    assert main([*argv, "--tolerance", "0.2"]) == 0
    capsys.readouterr()
    assert main([*argv, "--update-baseline"]) == 0  # accept the new values
    assert main(argv) == 0


def test_cli_check_bad_inputs(args, tmp_path, capsys):
    baseline, argv = args
    assert main([*argv, "--update-baseline"]) == 0
    capsys.readouterr()
    assert main([*argv, "--method", "mmse"]) == 2
    assert "computed with method 'hmmi'" in capsys.readouterr().err
    assert main([*argv, "--tolerance", "-1"]) == 2
    bad_model = [*argv]
    bad_model[2] = str(tmp_path / "none.avhmm")
    assert main(bad_model) == 2
    baseline.write_text("not json")
    assert main(argv) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_cli_check_warns_on_training_data(args, capsys):
    baseline, argv = args
    assert main([*argv, "--split", "train", "--update-baseline"]) == 0
    assert "WARNING: 12 evaluated utterances were used to train" in capsys.readouterr().out
    assert len(json.loads(baseline.read_text())["training_overlap"]) == 12
    assert main(argv) == 0  # the baseline's split is used
    assert "WARNING" in capsys.readouterr().out
