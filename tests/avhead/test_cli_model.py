"""``avhead train`` and ``avhead invert``: success paths and every bad input (exit 2, no file)."""

import numpy as np
import pytest
import soundfile as sf

from avhead._npzfile import read_npz, write_npz
from avhead.cli import main
from avhead.errors import ModelError
from avhead.model import load_model


def assert_one_line_error(capsys, *fragments):
    err = capsys.readouterr().err.strip()
    assert err.startswith("avhead: error: ") and "\n" not in err, err
    for fragment in fragments:
        assert fragment in err, err


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir())


def test_train(synthetic_corpus, tmp_path, capsys):
    out = tmp_path / "talker.avhmm"
    code = main(
        [
            "-q", "train", "--corpus", str(synthetic_corpus.root), "--states", "3",
            "--mixtures", "1", "--context", "1", "--iterations", "4", "-o", str(out),
        ]
    )  # fmt: skip
    assert code == 0
    assert f"wrote {out}" in capsys.readouterr().out
    model = load_model(out)
    assert model.hmm.n_states == 3 and model.hmm.n_mixtures == 1 and model.n_audio == 33
    assert len(model.metadata["em"]["history"]) <= 4
    assert model.metadata["covariance_floor"] == 1.0  # the speech-model default
    assert model.metadata["transition_floor"] == 1e-5
    assert leftovers(tmp_path) == ["talker.avhmm"]
    other = tmp_path / "floors.avhmm"
    assert main(["-q", "train", "--corpus", str(synthetic_corpus.root), "--states", "3",
                 "--mixtures", "1", "--context", "0", "--iterations", "2", "--covariance-floor",
                 "0.01", "--transition-floor", "0", "-o", str(other)]) == 0  # fmt: skip
    meta = load_model(other).metadata
    assert meta["covariance_floor"] == 0.01 and meta["transition_floor"] == 0.0


def test_train_reports_progress_per_iteration(synthetic_corpus, tmp_path, capsys):
    out = tmp_path / "m"
    args = ["--states", "2", "--mixtures", "1", "--context", "0", "--iterations", "3"]
    code = main(
        ["train", "--corpus", str(synthetic_corpus.root), *args, "--tol", "0", "-o", str(out)]
    )
    assert code == 0
    err = capsys.readouterr().err
    assert "EM" in err and "3/3" in err and "loglik=" in err
    assert (tmp_path / "m.avhmm").is_file()


@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (["--corpus", "{tmp}/missing"], ["corpus folder", "does not exist"]),
        (["--corpus", "{tmp}"], ["is not a corpus"]),
        (["--corpus", "{corpus}", "--split", "dev"], ["no utterance in split 'dev'"]),
        (
            ["--corpus", "{corpus}", "--states", "40", "--mixtures", "30"],
            ["need at least 1200 frames"],
        ),
        (
            ["--corpus", "{corpus}", "--covariance-floor", "0"],
            ["covariance_floor must be a number > 0"],
        ),
        (
            ["--corpus", "{corpus}", "--states", "4", "--transition-floor", "0.5"],
            ["transition_floor must be in [0, 1/n_states) = [0, 0.25), got 0.5"],
        ),
    ],
)
def test_train_bad_input(synthetic_corpus, tmp_path, capsys, args, fragments):
    out = tmp_path / "out" / "m.avhmm"
    args = [a.format(tmp=tmp_path, corpus=synthetic_corpus.root) for a in args]
    assert main(["-q", "train", *args, "--context", "0", "-o", str(out)]) == 2
    assert_one_line_error(capsys, *fragments)
    assert not out.exists() and not (tmp_path / "out").exists()


def test_train_output_is_a_folder(synthetic_corpus, tmp_path, capsys):
    (tmp_path / "dir.avhmm").mkdir()
    assert (
        main(
            [
                "-q",
                "train",
                "--corpus",
                str(synthetic_corpus.root),
                "-o",
                str(tmp_path / "dir.avhmm"),
            ]
        )
        == 2
    )
    assert_one_line_error(capsys, "is a folder")


def test_invert(synthetic_corpus, synthetic_model_file, tmp_path, capsys):
    utt = synthetic_corpus.split("test")[0]
    out = tmp_path / "params.csv"
    for method in ("hmmi", "mmse", "viterbi"):
        assert main(["invert", str(utt.audio_path), "--model", str(synthetic_model_file),
                     "-o", str(out), "--method", method]) == 0  # fmt: skip
        assert "wrote" in capsys.readouterr().out
        header = out.read_text().splitlines()[0]
        assert header == "time_s,AUV0,AUV11,AUV2,AUV14"
        table = np.loadtxt(out, delimiter=",", skiprows=1)
        assert table.shape == (utt.n_frames, 5)
        np.testing.assert_allclose(table[:, 0], np.arange(utt.n_frames) / 25.0, atol=1e-6)
        true = utt.load_visual().visual
        assert np.corrcoef(true[:, 1], table[:, 2])[0, 1] > 0.8  # jaw drop
    assert leftovers(tmp_path) == ["params.csv"]


def test_invert_other_rate_and_a_wav(synthetic_corpus, synthetic_model_file, tmp_path, capsys):
    y, sr = synthetic_corpus.utterances[0].load_audio()
    wav = tmp_path / "speech.wav"
    sf.write(wav, y, sr)
    out = tmp_path / "p30.csv"
    assert main(["-q", "invert", str(wav), "--model", str(synthetic_model_file), "-o", str(out),
                 "--fps", "30", "--init", "random"]) == 0  # fmt: skip
    rows = out.read_text().splitlines()[1:]
    assert len(rows) == int(len(y) / sr * 30)


def test_invert_smoothed(synthetic_corpus, synthetic_model_file, tmp_path):
    utt = synthetic_corpus.split("test")[0]
    tables = {}
    for smooth in ("0", "2"):
        out = tmp_path / f"p{smooth}.csv"
        assert main(["-q", "invert", str(utt.audio_path), "--model", str(synthetic_model_file),
                     "-o", str(out), "--smooth", smooth]) == 0  # fmt: skip
        tables[smooth] = np.loadtxt(out, delimiter=",", skiprows=1)[:, 1:]
    rough = np.abs(np.diff(tables["0"], axis=0)).sum()
    assert np.abs(np.diff(tables["2"], axis=0)).sum() < 0.8 * rough


def make_version_2(model_file, target):
    header, arrays = read_npz(model_file, fmt="avhead-model", version=1, error=ModelError, what="m")
    header = {k: v for k, v in header.items() if k not in ("format", "version")}
    write_npz(target, fmt="avhead-model", version=2, header=header, arrays=arrays)


@pytest.mark.parametrize(
    ("case", "fragments"),
    [
        ("missing_model", ["model file", "does not exist"]),
        ("other_version", ["expected avhead model format version 1, found 2"]),
        ("corrupt_model", ["is not a readable avhead model file"]),
        ("missing_audio", ["audio file", "does not exist"]),
        ("not_audio", ["not.wav"]),
        ("empty_audio", ["empty (0 bytes)"]),
        ("bad_fps", ["--fps must be a number > 0"]),
        ("bad_smoothing", ["smoothing (frames) must be a number >= 0, got -0.5"]),
    ],
)
def test_invert_bad_input(
    synthetic_corpus, synthetic_model_file, tmp_path, capsys, case, fragments
):
    audio = str(synthetic_corpus.utterances[0].audio_path)
    model = str(synthetic_model_file)
    extra = []
    if case == "missing_model":
        model = str(tmp_path / "none.avhmm")
    elif case == "other_version":
        model = str(tmp_path / "v2.avhmm")
        make_version_2(synthetic_model_file, model)
    elif case == "corrupt_model":
        model = tmp_path / "bad.avhmm"
        model.write_bytes(synthetic_model_file.read_bytes()[:500])
    elif case == "missing_audio":
        audio = str(tmp_path / "none.wav")
    elif case == "not_audio":
        audio = tmp_path / "not.wav"
        audio.write_text("this is text, not sound\n" * 20)
    elif case == "empty_audio":
        audio = tmp_path / "empty.wav"
        audio.write_bytes(b"")
    elif case == "bad_fps":
        extra = ["--fps", "0"]
    elif case == "bad_smoothing":
        extra = ["--smooth", "-0.5"]
    out = tmp_path / "result" / "params.csv"
    assert main(["-q", "invert", str(audio), "--model", str(model), "-o", str(out), *extra]) == 2
    assert_one_line_error(capsys, *fragments)
    assert not out.exists() and not out.parent.exists()
