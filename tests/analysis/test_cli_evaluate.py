import json

import pytest

from avhead._npzfile import read_npz, write_npz
from avhead.cli import main
from avhead.errors import ModelError


def test_evaluate_prints_the_table(synthetic_model_file, synthetic_corpus, tmp_path, capsys):
    out = tmp_path / "eval.json"
    code = main(["-q", "evaluate", "--model", str(synthetic_model_file), "--corpus",
                 str(synthetic_corpus.root), "--json", str(out)])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    for name in ("AUV0", "AUV11", "AUV2", "AUV14", "overall", "AMSE", "ACC"):
        assert name in text
    doc = json.loads(out.read_text())
    assert doc["split"] == "test" and doc["n_utterances"] == 4
    assert f"{doc['acc']:7.3f}" in text


def test_evaluate_other_split_and_method(synthetic_model_file, synthetic_corpus, capsys):
    code = main(["-q", "evaluate", "--model", str(synthetic_model_file), "--corpus",
                 str(synthetic_corpus.root), "--split", "train", "--method", "mmse"])  # fmt: skip
    assert code == 0
    assert "mmse on split 'train': 12 utterances" in capsys.readouterr().out


def test_evaluate_smoothed(synthetic_model_file, synthetic_corpus, tmp_path, capsys):
    out = tmp_path / "eval.json"
    code = main(["-q", "evaluate", "--model", str(synthetic_model_file), "--corpus",
                 str(synthetic_corpus.root), "--smooth", "1.5", "--json", str(out)])  # fmt: skip
    assert code == 0
    assert "hmmi (init conditional), smoothed 1.5 frames on split 'test'" in capsys.readouterr().out
    assert json.loads(out.read_text())["smoothing_frames"] == 1.5


@pytest.mark.parametrize(
    ("case", "fragment"),
    [
        ("missing_corpus", "does not exist"),
        ("missing_model", "does not exist"),
        ("other_version", "expected avhead model format version 1, found 7"),
        ("bad_split", "no utterance in split 'dev'"),
        ("bad_smoothing", "smoothing (frames) must be a number >= 0, got -1.0"),
    ],
)
def test_evaluate_bad_input(
    synthetic_model_file, synthetic_corpus, tmp_path, capsys, case, fragment
):
    model, corpus, extra = str(synthetic_model_file), str(synthetic_corpus.root), []
    if case == "missing_corpus":
        corpus = str(tmp_path / "nowhere")
    elif case == "missing_model":
        model = str(tmp_path / "none.avhmm")
    elif case == "other_version":
        header, arrays = read_npz(model, fmt="avhead-model", version=1, error=ModelError, what="m")
        header = {k: v for k, v in header.items() if k not in ("format", "version")}
        model = str(tmp_path / "v7.avhmm")
        write_npz(model, fmt="avhead-model", version=7, header=header, arrays=arrays)
    elif case == "bad_split":
        extra = ["--split", "dev"]
    elif case == "bad_smoothing":
        extra = ["--smooth", "-1"]
    out = tmp_path / "res" / "eval.json"
    code = main(
        ["-q", "evaluate", "--model", model, "--corpus", corpus, "--json", str(out), *extra]
    )
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("avhead: error: ") and "\n" not in err and fragment in err
    assert not out.exists() and not out.parent.exists()
