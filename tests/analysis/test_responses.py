import logging

import pandas as pd
import pytest

from analysis.errors import AnalysisError
from analysis.responses import CONDITIONS, load_responses, responses_from_frame
from perceptual.phonetics import named_label_set


def _write(tmp_path, text, name="r.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


HEADER = "participant,condition,snr_db,stimulus_label,response\n"


def test_load_csv(responses_csv, simulated):
    frame, _ = simulated
    r = load_responses(responses_csv)
    assert len(r.trials) == len(frame) == 20 * 27 * 4 * 3
    assert r.labels.name == "cv27"
    assert r.conditions == CONDITIONS
    assert r.snrs_db == (-10.0, -15.0, -20.0)
    assert r.participants[0] == "P01" and len(r.participants) == 20
    assert (r.trials["correct"] == (frame["response"] == frame["stimulus_label"])).all()
    assert set(r.trials.columns) >= {
        "item",
        "trial",
        "rt_ms",
        "token",
        "stimulus_consonant",
        "response_consonant",
        "correct_consonant",
        "stimulus_vowel",
        "response_vowel",
    }
    # a consonant is right whenever the syllable is
    assert (r.trials["correct_consonant"] | ~r.trials["correct"]).all()


def test_minimal_csv_with_spaces_and_bom(tmp_path):
    path = tmp_path / "r.csv"
    path.write_bytes(
        ("\ufeff" + HEADER + "p1, natural, -10, shi, shi\np1,audio_only,-10,ba,da\n").encode()
    )
    r = load_responses(path)
    assert r.trials["correct"].tolist() == [True, False]
    assert r.trials["stimulus_consonant"].tolist() == ["sh", "b"]
    assert r.trials["item"].tolist() == ["shi", "ba"]


def test_missing_file(tmp_path):
    with pytest.raises(AnalysisError, match="does not exist"):
        load_responses(tmp_path / "nope.csv")


def test_empty_file(tmp_path):
    with pytest.raises(AnalysisError, match="empty file"):
        load_responses(_write(tmp_path, ""))


def test_header_only(tmp_path):
    with pytest.raises(AnalysisError, match="no trials"):
        load_responses(_write(tmp_path, HEADER))


def test_missing_columns(tmp_path):
    path = _write(tmp_path, "participant,condition,snr_db\np1,natural,-10\n")
    with pytest.raises(
        AnalysisError, match=r"r\.csv: missing column\(s\) stimulus_label, response"
    ):
        load_responses(path)


def test_unknown_condition_names_line(tmp_path):
    path = _write(tmp_path, HEADER + "p1,natural,-10,ba,ba\np1,video,-10,ba,ba\n")
    with pytest.raises(
        AnalysisError,
        match=r"unknown condition in .*r\.csv, column 'condition': line 3 \('video'\)",
    ):
        load_responses(path)


def test_response_outside_set(tmp_path):
    path = _write(tmp_path, HEADER + "p1,natural,-10,ba,ba\np1,natural,-10,ba,zo\n")
    with pytest.raises(
        AnalysisError, match=r"response outside the response set cv27 .* column 'response': line 3"
    ):
        load_responses(path)


def test_stimulus_outside_explicit_set(tmp_path):
    path = _write(tmp_path, HEADER + "p1,natural,-10,ba,ba\np1,natural,-10,zo,ba\n")
    with pytest.raises(AnalysisError, match=r"stimulus_label outside .* line 3 \('zo'\)"):
        load_responses(path, labels="cv27")


def test_cannot_infer_set(tmp_path):
    path = _write(tmp_path, HEADER + "p1,natural,-10,zo,zo\n")
    with pytest.raises(AnalysisError, match="cannot infer the response set"):
        load_responses(path)


def test_non_numeric_snr(tmp_path):
    path = _write(tmp_path, HEADER + "p1,natural,-10,ba,ba\np1,natural,loud,ba,ba\n")
    with pytest.raises(AnalysisError, match=r"expected a number in .*'snr_db': line 3 \('loud'\)"):
        load_responses(path)


def test_nan_snr_rejected(tmp_path):
    path = _write(tmp_path, HEADER + "p1,natural,nan,ba,ba\n")
    with pytest.raises(AnalysisError, match="expected a number"):
        load_responses(path)


def test_empty_cells(tmp_path):
    path = _write(tmp_path, HEADER + "p1,natural,-10,ba,\n")
    with pytest.raises(AnalysisError, match=r"empty response in .*'response': line 2"):
        load_responses(path)
    path = _write(tmp_path, HEADER + "p1,natural,,ba,ba\n")
    with pytest.raises(AnalysisError, match=r"empty snr_db in .*line 2"):
        load_responses(path)


def test_many_bad_rows_are_summarised(tmp_path):
    rows = "".join("p1,nat,-10,ba,ba\n" for _ in range(8))
    with pytest.raises(AnalysisError, match=r"line 6 \('nat'\) and 3 more"):
        load_responses(_write(tmp_path, HEADER + rows))


def test_practice_rows_dropped(tmp_path):
    text = (
        "participant,condition,snr_db,stimulus_label,response,role\n"
        "p1,natural,-10,ba,da,practice\np1,natural,-10,ba,ba,main\np1,natural,-10,da,da,\n"
    )
    r = load_responses(_write(tmp_path, text))
    assert len(r.trials) == 2 and r.n_practice == 1


def test_bad_role(tmp_path):
    text = "participant,condition,snr_db,stimulus_label,response,role\np1,natural,-10,ba,ba,test\n"
    with pytest.raises(AnalysisError, match=r"expected role main or practice in .*line 2"):
        load_responses(_write(tmp_path, text))


def test_only_practice(tmp_path):
    text = (
        "participant,condition,snr_db,stimulus_label,response,role\np1,natural,-10,ba,ba,practice\n"
    )
    with pytest.raises(AnalysisError, match="only practice trials"):
        load_responses(_write(tmp_path, text))


def test_non_numeric_rt(tmp_path):
    text = "participant,condition,snr_db,stimulus_label,response,rt_ms\np1,natural,-10,ba,ba,fast\n"
    with pytest.raises(AnalysisError, match=r"expected a number in .*'rt_ms': line 2"):
        load_responses(_write(tmp_path, text))


def test_stored_correct_disagreement_is_logged(tmp_path, caplog):
    text = (
        "participant,condition,snr_db,stimulus_label,response,correct\n"
        "p1,natural,-10,ba,ba,1\np1,natural,-10,ba,da,1\n"
    )
    with caplog.at_level(logging.WARNING):
        r = load_responses(_write(tmp_path, text))
    assert r.trials["correct"].tolist() == [True, False]
    assert "disagrees" in caplog.text and "line 3" in caplog.text


def test_grid_letters_inferred(tmp_path):
    r = load_responses(_write(tmp_path, HEADER + "p1,natural,-10,j,j\np1,natural,-10,b,d\n"))
    assert r.labels.name == "grid-letters"
    assert "stimulus_vowel" not in r.trials.columns
    assert r.trials["stimulus_consonant"].tolist() == ["j", "b"]


def test_explicit_label_list(tmp_path):
    r = load_responses(_write(tmp_path, HEADER + "p1,natural,-10,yes,no\n"), labels="yes,no")
    assert r.labels.labels == ("yes", "no")
    assert not r.labels.splits
    assert "correct_consonant" not in r.trials.columns


def test_protocol_like_object(tmp_path):
    class ResponseSet:
        labels = ("ba", "da")

    r = load_responses(_write(tmp_path, HEADER + "p1,natural,-10,ba,da\n"), labels=ResponseSet())
    assert r.labels.labels == ("ba", "da")


def test_frame_input_row_numbers():
    frame = pd.DataFrame(
        {
            "participant": ["p1", "p1"],
            "condition": ["natural", "natural"],
            "snr_db": [-10.0, float("nan")],
            "stimulus_label": ["ba", "ba"],
            "response": ["ba", "ba"],
        }
    )
    with pytest.raises(AnalysisError, match=r"empty snr_db in mine, column 'snr_db': row 2"):
        responses_from_frame(frame, source="mine")


def test_label_set_object_passthrough(simulated):
    cv27 = named_label_set("cv27")
    r = responses_from_frame(simulated[0], labels=cv27)
    assert r.labels is cv27
