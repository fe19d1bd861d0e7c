import pytest

from avhead.corpus.grid import list_grid_clips, read_alignment, sentence_from_id
from avhead.errors import CorpusError

ALIGN = (
    "0 23750 sil\n23750 29500 bin\n29500 34000 blue\n34000 35500 at\n35500 41000 f\n"
    "41000 47250 two\n47250 53000 now\n53000 74500 sil\n"
)


def test_read_alignment(tmp_path):
    path = tmp_path / "bbaf2n.align"
    path.write_text(ALIGN)
    words = read_alignment(path)
    assert [w.word for w in words] == ["bin", "blue", "at", "f", "two", "now"]
    assert words[3].start == pytest.approx(35500 / 25000) and words[3].end == pytest.approx(1.64)
    assert len(read_alignment(path, include_silence=True)) == 8


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0 100 sil\n100 x bin\n", r"line 2: expected 'start end word' with integer times"),
        ("0 100 sil\n50 40 bin\n", r"line 2: times must increase"),
        ("0 100 sil\n", r"no words in the alignment"),
    ],
)
def test_bad_alignment(tmp_path, text, message):
    path = tmp_path / "x.align"
    path.write_text(text)
    with pytest.raises(CorpusError, match=message):
        read_alignment(path)


def test_sentence_from_id():
    assert sentence_from_id("bbaf2n") == ("bin", "blue", "at", "f", "two", "now")
    with pytest.raises(CorpusError, match="'w' is not a valid letter"):
        sentence_from_id("bbaw2n")
    with pytest.raises(CorpusError, match="must have 6 characters"):
        sentence_from_id("bbaf2")


def test_missing_alignment(tmp_path):
    (tmp_path / "s1" / "video").mkdir(parents=True)
    (tmp_path / "s1" / "align").mkdir()
    (tmp_path / "s1" / "video" / "bbaf2n.mpg").write_bytes(b"")
    with pytest.raises(CorpusError, match=r"1 GRID clips .* have no alignment"):
        list_grid_clips(tmp_path)
    with pytest.raises(CorpusError, match="no GRID clips found"):
        list_grid_clips(tmp_path, speaker="s2")


@pytest.mark.realdata
def test_reference_clips_follow_the_grammar(data_dir):
    clips = list_grid_clips(data_dir / "grid")
    assert len(clips) == 250
    for clip in clips:
        assert clip.sentence == sentence_from_id(clip.id), clip.id
    letter = clips[0].word_at("letter")
    assert letter.word == clips[0].id[3] and letter.end > letter.start
