import pytest

from avhead.corpus import Word
from avhead.corpus.sources import grid_sources, video_sources
from avhead.corpus.transcripts import find_transcript, read_transcript, read_word_csv
from avhead.errors import CorpusError


def test_csv_with_and_without_header(tmp_path):
    (tmp_path / "a.csv").write_text('start,end,word\n0.10,0.30,hello\n0.30,0.52,"big, world"\n')
    (tmp_path / "b.csv").write_text("0,0.5,one\n\n0.5,1.0,two\n")
    assert read_word_csv(tmp_path / "a.csv") == (
        Word(0.1, 0.3, "hello"),
        Word(0.3, 0.52, "big, world"),
    )
    assert [w.word for w in read_word_csv(tmp_path / "b.csv")] == ["one", "two"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0,0.5\n", r"line 1: expected 3 fields start,end,word, found 2"),
        ("0,x,one\n", r"line 1: expected times in seconds, found '0' and 'x'"),
        ("0,0.5,one\n0.2,0.6,two\n", r"line 2: times must be >= 0 and increase"),
        ("0.5,0.2,one\n", r"line 1: times must be >= 0 and increase, found 0\.5-0\.2"),
        ("0,0.5,\n", r"line 1: the word is empty"),
        ("start,end,word\n", r"no words in the alignment"),
    ],
)
def test_bad_csv(tmp_path, text, message):
    (tmp_path / "x.csv").write_text(text)
    with pytest.raises(CorpusError, match=message):
        read_word_csv(tmp_path / "x.csv")


def test_transcript_kinds_and_priority(tmp_path):
    (tmp_path / "a.txt").write_text("  bin blue\n at f two   now\n")
    t = read_transcript(tmp_path / "a.txt")
    assert t.kind == "txt" and t.text == "bin blue at f two now" and t.words == ()
    (tmp_path / "a.align").write_text("0 1000 sil\n1000 5000 bin\n5000 9000 blue\n")
    assert find_transcript(tmp_path, "a") == tmp_path / "a.align"
    t = read_transcript(tmp_path / "a.align")
    assert t.kind == "align" and t.text == "bin blue" and t.words[0] == Word(0.04, 0.2, "bin")
    assert find_transcript(tmp_path, "zzz") is None
    (tmp_path / "e.txt").write_text(" \n")
    with pytest.raises(CorpusError, match=r"transcript .*e\.txt is empty"):
        read_transcript(tmp_path / "e.txt")
    with pytest.raises(CorpusError, match=r"expected a file ending in \.align, \.csv, \.txt"):
        read_transcript(tmp_path / "a.srt")


def test_video_sources(tmp_path):
    (tmp_path / "b.MP4").write_bytes(b"x")
    (tmp_path / "a.mov").write_bytes(b"x")
    (tmp_path / ".hidden.mp4").write_bytes(b"x")
    (tmp_path / "notes.md").write_text("x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "c.mkv").write_bytes(b"x")
    (tmp_path / "a.csv").write_text("0,0.4,hi\n")
    sources = video_sources(tmp_path)
    assert [s.id for s in sources] == ["a", "b"]
    assert sources[0].words == (Word(0.0, 0.4, "hi"),) and sources[0].text == "hi"
    assert sources[1].text is None and sources[1].transcript is None
    assert [s.id for s in video_sources(tmp_path, recursive=True)] == ["a", "b", "c"]
    assert [s.id for s in video_sources(tmp_path, suffixes=["mkv"], recursive=True)] == ["c"]
    elsewhere = tmp_path / "transcripts"
    elsewhere.mkdir()
    (elsewhere / "b.txt").write_text("hello there")
    by_folder = video_sources(tmp_path, transcripts=elsewhere)
    assert by_folder[0].text is None and by_folder[1].text == "hello there"


def test_video_sources_errors(tmp_path):
    with pytest.raises(CorpusError, match=r"video folder .*missing does not exist"):
        video_sources(tmp_path / "missing")
    (tmp_path / "f.mp4").write_bytes(b"x")
    with pytest.raises(CorpusError, match=r"f\.mp4 is not a folder"):
        video_sources(tmp_path / "f.mp4")
    with pytest.raises(CorpusError, match=r"transcript folder .*nope does not exist"):
        video_sources(tmp_path, transcripts=tmp_path / "nope")
    (tmp_path / "f.avi").write_bytes(b"x")
    with pytest.raises(CorpusError, match=r"two videos would get the utterance id 'f'"):
        video_sources(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CorpusError, match=r"no videos in .*empty: expected files ending in"):
        video_sources(empty)
    (tmp_path / "f.csv").write_text("0,1\n")
    (tmp_path / "f.avi").unlink()
    with pytest.raises(CorpusError, match=r"f\.csv, line 1: expected 3 fields"):
        video_sources(tmp_path)


def test_grid_sources(data_dir):
    sources = grid_sources(data_dir / "grid", speaker="s1")
    assert len(sources) == 250
    first = sources[0]
    assert first.path.suffix == ".mpg" and first.transcript.suffix == ".align"
    assert len(first.words) == 6 and first.text == " ".join(w.word for w in first.words)


def test_grid_sources_missing_speaker(tmp_path):
    with pytest.raises(CorpusError, match=r"no GRID clips found in .*s9/video"):
        grid_sources(tmp_path, speaker="s9")
