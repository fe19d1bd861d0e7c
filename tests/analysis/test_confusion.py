import numpy as np
import pandas as pd
import pytest

from analysis.confusion import (
    confusion_matrices,
    confusion_matrix,
    feature_scores,
    transmitted_information,
)
from analysis.errors import AnalysisError
from analysis.responses import responses_from_frame


def test_identity_transmits_everything():
    t, h, rel = transmitted_information(np.eye(4) * 10)
    assert t == pytest.approx(2.0) and h == pytest.approx(2.0) and rel == pytest.approx(1.0)


def test_independent_transmits_nothing():
    t, h, rel = transmitted_information(np.full((3, 3), 5))
    assert t == pytest.approx(0.0, abs=1e-12)
    assert h == pytest.approx(np.log2(3))
    assert rel == pytest.approx(0.0, abs=1e-12)


def test_known_two_by_two():
    # p = [[.4, .1], [.1, .4]]: T = 1 - H_b(0.2) bits
    t, h, rel = transmitted_information([[40, 10], [10, 40]])
    hb = -(0.2 * np.log2(0.2) + 0.8 * np.log2(0.8))
    assert t == pytest.approx(1 - hb)
    assert h == pytest.approx(1.0)
    assert rel == pytest.approx(1 - hb)


def test_single_stimulus_class_has_no_relative():
    t, h, rel = transmitted_information([[3, 2]])
    assert t == 0 and h == 0 and np.isnan(rel)


def test_bad_counts():
    with pytest.raises(AnalysisError, match="non-negative"):
        transmitted_information([[1, -1], [0, 1]])
    with pytest.raises(AnalysisError, match="2-D"):
        transmitted_information([1, 2])


def _responses(pairs, condition="audio_only", snr=-10):
    return responses_from_frame(
        pd.DataFrame(
            [("p1", condition, snr, s, r) for s, r in pairs],
            columns=["participant", "condition", "snr_db", "stimulus_label", "response"],
        ),
        labels="cv27",
    )


def test_voicing_flips_are_wrong_but_informative():
    # every voiced consonant heard as its voiceless partner and back: voicing accuracy 0, yet the
    # response predicts the stimulus's voicing perfectly (Miller & Nicely measure information).
    pairs = [("ba", "pa"), ("pa", "ba"), ("da", "ta"), ("ta", "da")] * 5
    fs = feature_scores(_responses(pairs)).set_index("level")
    assert fs.loc["voicing", "accuracy"] == 0
    assert fs.loc["voicing", "relative"] == pytest.approx(1.0)
    # place and viseme are kept by those confusions
    assert fs.loc["place", "accuracy"] == 1 and fs.loc["viseme", "accuracy"] == 1
    assert fs.loc["consonant", "accuracy"] == 0
    assert fs.loc["vowel", "accuracy"] == 1


def test_viseme_accuracy_counts_bilabials_together():
    pairs = [("ba", "pa"), ("ma", "ba"), ("fa", "fa"), ("ka", "ta"), ("sha", "sa")]
    fs = feature_scores(_responses(pairs)).set_index("level")
    # b->p, m->b, f->f, k->t (both alveolar_velar) right; sh->s wrong
    assert fs.loc["viseme", "accuracy"] == pytest.approx(4 / 5)
    assert fs.loc["consonant", "accuracy"] == pytest.approx(1 / 5)
    assert 0 < fs.loc["viseme", "chance"] < 1


def test_confusion_matrix_counts(responses):
    m = confusion_matrix(responses, level="consonant", condition="natural", snr_db=-15)
    trials = responses.trials
    cell = trials[(trials["condition"] == "natural") & (trials["snr_db"] == -15)]
    assert m.to_numpy().sum() == len(cell)
    assert list(m.index) == ["b", "d", "f", "k", "m", "p", "s", "t", "sh"]
    n_b_as_p = ((cell["stimulus_consonant"] == "b") & (cell["response_consonant"] == "p")).sum()
    assert m.loc["b", "p"] == n_b_as_p
    syl = confusion_matrix(responses, level="syllable")
    assert syl.shape == (27, 27) and syl.to_numpy().sum() == len(trials)
    voicing = confusion_matrix(responses, level="voicing")
    assert list(voicing.index) == ["voiced", "voiceless"]


def test_confusion_matrices_cover_every_cell(responses):
    mats = confusion_matrices(responses)
    assert len(mats) == 4 * 3
    assert sum(m.to_numpy().sum() for m in mats.values()) == len(responses.trials)


def test_feature_scores_shape(responses):
    fs = feature_scores(responses)
    assert set(fs["level"]) == {"consonant", "vowel", "voicing", "place", "manner", "viseme"}
    assert len(fs) == 6 * 4 * 3
    assert ((fs["relative"] >= 0) & (fs["relative"] <= 1)).all()
    # vision helps: natural transmits more place information than audio alone
    place = fs[fs["level"] == "place"].set_index(["condition", "snr_db"])["relative"]
    assert place["natural"].mean() > place["audio_only"].mean()


def test_bad_level_and_condition(responses):
    with pytest.raises(AnalysisError, match="level must be one of"):
        confusion_matrix(responses, level="tone")
    with pytest.raises(AnalysisError, match="unknown condition 'video'"):
        confusion_matrix(responses, condition="video")


def test_labels_that_do_not_split():
    r = responses_from_frame(
        pd.DataFrame(
            [("p1", "natural", -10, "yes", "hello")],
            columns=["participant", "condition", "snr_db", "stimulus_label", "response"],
        ),
        labels="yes,hello",
    )
    assert confusion_matrix(r, level="syllable").loc["yes", "hello"] == 1
    with pytest.raises(AnalysisError, match="need labels that split"):
        confusion_matrix(r, level="place")
    with pytest.raises(AnalysisError, match="need labels that split"):
        feature_scores(r)


def test_grid_letters_have_no_vowel_level():
    r = responses_from_frame(
        pd.DataFrame(
            [("p1", "natural", -10, "b", "p"), ("p1", "natural", -10, "j", "j")],
            columns=["participant", "condition", "snr_db", "stimulus_label", "response"],
        )
    )
    assert "vowel" not in set(feature_scores(r)["level"])
    with pytest.raises(AnalysisError, match="has no vowels"):
        confusion_matrix(r, level="vowel")
