import json

import pytest

from analysis import figures
from analysis.errors import AnalysisError
from analysis.intelligibility import intelligibility_scores
from analysis.manifest import check_responses, load_manifest, manifest_labels
from analysis.report import analyse_responses, write_response_report
from analysis.responses import load_responses, responses_from_frame

TABLE_FILES = [
    f"table1{s}.{e}"
    for s in ("", "_synthetic_true", "_consonant")
    for e in ("md", "tex", "csv", "html")
]


@pytest.fixture(scope="module")
def analysis_result(responses):
    return analyse_responses(responses, n_resamples=999)


def test_report_folder(tmp_path, analysis_result, responses):
    out = write_response_report(analysis_result, tmp_path / "rep")
    names = {p.name for p in out.iterdir()}
    assert set(TABLE_FILES) <= names
    assert {
        "report.html",
        "report.json",
        "fig6.png",
        "fig6.pdf",
        "cv.png",
        "features.png",
        "confusions_snr-10.png",
        "confusions_snr-15.png",
        "confusions_snr-20.png",
        "scores.csv",
        "regression.csv",
        "contrasts.csv",
    } <= names
    assert not any(n.startswith(".") for n in names)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".rep")]  # no temp left
    summary = json.loads((out / "report.json").read_text())
    assert summary["format"] == "avhead-response-report"
    assert summary["n_participants"] == 20 and summary["n_trials"] == 6480
    assert sorted(summary["files"]) == sorted(names)
    t1 = intelligibility_scores(responses, n_resamples=999).table1()
    rows = summary["table1"]["table1"]
    assert [r["snr_db"] for r in rows] == [-10.0, -15.0, -20.0]
    assert rows[1]["C_V"] == pytest.approx(t1.loc[-15.0, "C_V"])
    md = (out / "table1.md").read_text()
    assert md.splitlines()[0].split("|")[1:-1] == [
        " SNR    ",
        " C_A    ",
        " C_N    ",
        " C_S    ",
        " C_V    ",
    ]
    assert f"{t1.loc[-20.0, 'C_A']:.4f}" in md and "-20 dB" in md
    tex = (out / "table1.tex").read_text()
    assert r"\begin{tabular}{lrrrr}" in tex and "$C_V$" in tex and r"\toprule" in tex
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 6
    assert "http://" not in html and "https://" not in html and 'src="fig' not in html
    assert "Wald tests" in html and "C<sub>V</sub>" in html
    assert (out / "fig6.pdf").read_bytes().startswith(b"%PDF")
    assert (out / "fig6.png").read_bytes().startswith(b"\x89PNG")


def test_report_is_replaced_atomically(tmp_path, analysis_result, monkeypatch):
    out = tmp_path / "rep"
    write_response_report(analysis_result, out)
    before = (out / "report.json").read_text()

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(figures, "plot_feature_transmission", broken)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_response_report(analysis_result, out)
    assert (out / "report.json").read_text() == before  # the old report is untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]  # no half-written folder
    monkeypatch.undo()
    write_response_report(analysis_result, out)  # a good run replaces it
    assert json.loads((out / "report.json").read_text())["created"]


def test_refuses_foreign_folder(tmp_path, analysis_result):
    foreign = tmp_path / "home"
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("precious")
    with pytest.raises(AnalysisError, match="not a report this command wrote"):
        write_response_report(analysis_result, foreign)
    assert (foreign / "thesis.tex").read_text() == "precious"
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(AnalysisError, match="is not a folder"):
        write_response_report(analysis_result, afile)


def test_empty_folder_is_fine(tmp_path, analysis_result):
    (tmp_path / "empty").mkdir()
    write_response_report(analysis_result, tmp_path / "empty")
    assert (tmp_path / "empty" / "report.html").is_file()


def test_report_without_consonants(tmp_path):
    import pandas as pd

    rows = [
        (p, c, s, lab, lab if (i + j) % 3 else "other")
        for i, p in enumerate(["a", "b", "c", "d"])
        for c in ("audio_only", "natural", "synthetic_audio")
        for s in (-10.0, -20.0)
        for j, lab in enumerate(["yes", "other", "maybe"])
    ]
    frame = pd.DataFrame(
        rows, columns=["participant", "condition", "snr_db", "stimulus_label", "response"]
    )
    r = responses_from_frame(frame, labels="yes,other,maybe")
    analysis = analyse_responses(r, n_resamples=200)
    assert analysis.features is None and analysis.confusions is None
    assert any("do not split" in n for n in analysis.notes)
    out = write_response_report(analysis, tmp_path / "rep")
    names = {p.name for p in out.iterdir()}
    assert "table1.md" in names and "table1_consonant.md" not in names
    assert "table1_synthetic_true.md" not in names


def _manifest(tmp_path, frame, *, break_one=False):
    clips = (
        frame[["stimulus_id", "condition", "snr_db", "stimulus_label", "token"]]
        .drop_duplicates("stimulus_id")
        .rename(columns={"stimulus_id": "id", "stimulus_label": "label"})
    )
    records = clips.to_dict("records")
    for k, clip in enumerate(records):
        clip["role"] = "main"
        clip["file"] = f"clips/{clip['id']}.mp4"
        clip["measured_snr_db"] = clip["snr_db"] + 0.01 * (k % 3)
    if break_one:
        records[0]["label"] = "zu" if records[0]["label"] != "zu" else "ba"
    data = {
        "format": "avhead-stimuli",
        "version": 1,
        "protocol": {
            "name": "paper",
            "sha256": "ab" * 32,
            "text": '[response]\nconsonants = ["b","d","f","k","m","p","s","t","sh"]\n'
            'vowels = ["a","i","u"]\n',
        },
        "clips": records,
    }
    path = tmp_path / "manifest.json"
    path.write_text(json.dumps(data))
    return path


def test_manifest_checks(tmp_path, simulated, responses):
    frame, _ = simulated
    manifest = load_manifest(_manifest(tmp_path, frame))
    assert len(manifest.main_clips) == 324 and manifest.protocol_name == "paper"
    labels = manifest_labels(manifest)
    assert labels is not None and len(labels.labels) == 27
    notes = check_responses(responses, manifest)
    assert any("every stimulus_id matches" in n for n in notes)
    assert any("measured SNR" in n for n in notes)
    short = responses_from_frame(frame[frame["trial"] > 10], source="short.csv")
    assert any(
        "fewer trials than the 324 main clips" in n for n in check_responses(short, manifest)
    )


def test_manifest_mismatch(tmp_path, simulated, responses):
    manifest = load_manifest(_manifest(tmp_path, simulated[0], break_one=True))
    with pytest.raises(AnalysisError, match=r"disagree with the manifest .* on stimulus_label"):
        check_responses(responses, manifest)


def test_unknown_stimulus_id(tmp_path, simulated):
    frame = simulated[0].copy()
    path = _manifest(tmp_path, frame)
    frame.loc[5, "stimulus_id"] = "nope"
    r = responses_from_frame(frame, source="r.csv")
    with pytest.raises(AnalysisError, match=r"stimulus_id 'nope' .* not in the manifest"):
        check_responses(r, load_manifest(path))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{", "not valid JSON"),
        ('{"format": "x"}', "expected format 'avhead-stimuli'"),
        ('{"format": "avhead-stimuli", "version": 2}', "expected version 1"),
        ('{"format": "avhead-stimuli", "version": 1, "clips": []}', "non-empty list"),
        (
            '{"format": "avhead-stimuli", "version": 1, "clips": [{"id": "a"}]}',
            r"clips\[0\] lacks role",
        ),
        (
            '{"format": "avhead-stimuli", "version": 1, "clips": [{"id": "a", "role": "main", '
            '"condition": "tv", "snr_db": 1, "label": "ba"}]}',
            "unknown condition 'tv'",
        ),
        (
            '{"format": "avhead-stimuli", "version": 1, "clips": [{"id": "a", "role": "main", '
            '"condition": "natural", "snr_db": "loud", "label": "ba"}]}',
            "non-numeric SNR",
        ),
        (
            '{"format": "avhead-stimuli", "version": 1, "clips": [{"id": "a", "role": "main", '
            '"condition": "natural", "snr_db": null, "label": "ba"}]}',
            "has no snr_db",
        ),
        (
            '{"format": "avhead-stimuli", "version": 1, "clips": ['
            '{"id": "a", "role": "main", "condition": "natural", "snr_db": 1, "label": "ba"},'
            '{"id": "a", "role": "main", "condition": "natural", "snr_db": 1, "label": "ba"}]}',
            "appears twice",
        ),
    ],
)
def test_bad_manifest(tmp_path, content, message):
    path = tmp_path / "manifest.json"
    path.write_text(content)
    with pytest.raises(AnalysisError, match=message):
        load_manifest(tmp_path)  # the folder works too


def test_missing_manifest(tmp_path):
    with pytest.raises(AnalysisError, match="does not exist"):
        load_manifest(tmp_path / "nope.json")


def test_load_csv_and_report_roundtrip(tmp_path, responses_csv):
    r = load_responses(responses_csv)
    analysis = analyse_responses(r, n_resamples=200)
    out = write_response_report(analysis, tmp_path / "r2", input_path=responses_csv)
    summary = json.loads((out / "report.json").read_text())
    assert len(summary["source_sha256"]) == 64


def test_report_modes_follow_umask(tmp_path, analysis_result):
    import os

    old = os.umask(0o022)
    try:
        out = write_response_report(analysis_result, tmp_path / "rep")
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o755
    assert (out / "report.html").stat().st_mode & 0o777 == 0o644
