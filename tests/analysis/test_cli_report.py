import json

from avhead.cli import main


def test_report_command(tmp_path, responses_csv, capsys):
    out = tmp_path / "report"
    code = main(
        ["report", "responses", str(responses_csv), "-o", str(out), "--resamples", "500", "-q"]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "Table 1 (20 participants, 6480 trials)" in printed
    assert "-15 dB" in printed and "report.html" in printed
    summary = json.loads((out / "report.json").read_text())
    assert summary["bootstrap"]["n_resamples"] == 500


def test_report_command_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("participant,condition,snr_db,stimulus_label,response\np1,tv,-10,ba,ba\n")
    out = tmp_path / "report"
    assert main(["report", "responses", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error: unknown condition") and "line 2" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [bad]


def test_report_command_missing_file(tmp_path, capsys):
    assert main(["report", "responses", str(tmp_path / "none.csv"), "-o", str(tmp_path / "r")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_report_command_labels_option(tmp_path, capsys):
    csv = tmp_path / "r.csv"
    csv.write_text(
        "participant,condition,snr_db,stimulus_label,response\n"
        + "".join(f"p{k},natural,-10,ba,{'ba' if k % 2 else 'da'}\n" for k in range(4))
        + "".join(f"p{k},audio_only,-10,ba,da\n" for k in range(4))
    )
    assert (
        main(["report", "responses", str(csv), "-o", str(tmp_path / "o"), "--labels", "nope", "-q"])
        == 2
    )
    assert "unknown response set 'nope'" in capsys.readouterr().err
    code = main(
        [
            "report",
            "responses",
            str(csv),
            "-o",
            str(tmp_path / "o"),
            "--labels",
            "ba,da",
            "--resamples",
            "200",
            "-q",
        ]
    )
    assert code == 0


def test_report_command_bad_manifest(tmp_path, responses_csv, capsys):
    manifest = tmp_path / "m.json"
    manifest.write_text("{}")
    assert (
        main(
            [
                "report",
                "responses",
                str(responses_csv),
                "-o",
                str(tmp_path / "o"),
                "--manifest",
                str(manifest),
            ]
        )
        == 2
    )
    assert "expected format 'avhead-stimuli'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_report_command_plain_bca(tmp_path, responses_csv):
    out = tmp_path / "report"
    code = main(
        [
            "report",
            "responses",
            str(responses_csv),
            "-o",
            str(out),
            "--resamples",
            "200",
            "--no-expand",
            "-q",
        ]
    )
    assert code == 0
    assert json.loads((out / "report.json").read_text())["bootstrap"]["method"] == "BCa"


def test_the_old_spelling_still_works_with_a_note(tmp_path, responses_csv, capsys):
    out = tmp_path / "report"
    assert main(["report", str(responses_csv), "-o", str(out), "--resamples", "200", "-q"]) == 0
    err = capsys.readouterr().err
    assert "'avhead report RESPONSES' is deprecated; write 'avhead report responses" in err
    assert (out / "report.html").is_file()


def test_a_file_named_model_is_a_responses_file_under_the_new_spelling(
    tmp_path, capsys, monkeypatch
):
    (tmp_path / "model").write_text("participant,condition,snr_db,stimulus_label,response\n")
    monkeypatch.chdir(tmp_path)
    assert main(["report", "responses", "model", "-o", str(tmp_path / "r")]) == 2
    assert "model" in capsys.readouterr().err
