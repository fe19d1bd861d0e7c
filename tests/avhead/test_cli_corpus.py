import json

import pytest

from avhead.cli import main
from avhead.corpus import Corpus
from tests.avhead.corpus_doubles import FakeConfig, fake_track, make_clips


@pytest.fixture
def fake_tracker(monkeypatch):
    """The CLI's tracker replaced by the test double (the real one is tested on GRID data)."""
    import avhead.corpus.build as build_module

    monkeypatch.setattr(
        build_module, "_default_tracker", lambda names, config: (fake_track, FakeConfig())
    )


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("videos")
    make_clips(folder, n=4)
    (folder / "clip0.txt").write_text("hello world\n")
    return folder


def test_build_videos_and_info(videos, tmp_path, fake_tracker, capsys):
    out = tmp_path / "corpus"
    code = main(
        ["-q", "corpus", "build", "videos", str(videos), "-o", str(out), "-j", "1", "--seed", "3"]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert f"{out}: 4 utterances" in captured.out
    corpus = Corpus.open(out)
    assert corpus.meta["split"]["seed"] == 3 and corpus.meta["source"]["kind"] == "videos"
    assert corpus.meta["split"]["method"] == "rank" and len(corpus.split("test")) == 1
    assert corpus["clip0"].info["text"] == "hello world"
    assert main(["corpus", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "transcripts: 0 with aligned words, 1 with text" in text and "total" in text
    assert main(["corpus", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["total"]["utterances"] == 4


def test_build_with_a_test_list(videos, tmp_path, fake_tracker, capsys):
    listing = tmp_path / "test.txt"
    listing.write_text("clip1\nclip3\n")
    out = tmp_path / "corpus"
    args = ["corpus", "build", "videos", str(videos), "-o", str(out), "-j", "1"]
    assert main([*args, "--test-list", str(listing), "--max-lost", "0.5"]) == 0
    corpus = Corpus.open(out)
    assert {u.id: u.split for u in corpus.utterances} == {
        "clip0": "train",
        "clip1": "test",
        "clip2": "excluded",  # 9 of 14 frames lost > 0.5
        "clip3": "test",
    }


def test_hash_split_method(videos, tmp_path, fake_tracker, capsys):
    out = tmp_path / "corpus"
    args = ["corpus", "build", "videos", str(videos), "-o", str(out), "-j", "1"]
    assert main([*args, "--split-method", "hash", "--test-fraction", "0.5"]) == 0
    split = Corpus.open(out).meta["split"]
    assert split["method"] == "hash" and split["test_fraction"] == 0.5


def test_strict_exit_code_with_a_failed_clip(videos, tmp_path, fake_tracker, capsys):
    folder = tmp_path / "v"
    folder.mkdir()
    (folder / "clip0.mp4").write_bytes((videos / "clip0.mp4").read_bytes())
    (folder / "bad.mp4").write_bytes(b"garbage" * 10)
    args = ["corpus", "build", "videos", str(folder), "-o", str(tmp_path / "c"), "-j", "1"]
    assert main([*args, "--strict"]) == 1
    err = capsys.readouterr().err
    assert "avhead: warning: skipped bad: " in err
    assert main(args) == 0  # without --strict a skipped clip is only reported


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            ["build", "videos", "{tmp}/missing", "-o", "{tmp}/c"],
            "video folder .*missing does not exist",
        ),
        (["build", "grid", "--grid-root", "{tmp}", "-o", "{tmp}/c"], "no GRID clips found in"),
        (
            ["build", "videos", "{videos}", "-o", "{tmp}/c", "--test-list", "{tmp}/no.txt"],
            r"test list .*no\.txt does not exist",
        ),
        (
            ["build", "videos", "{videos}", "-o", "{tmp}/c", "--test-fraction", "1"],
            r"test_fraction must be a number in \[0, 1\), got 1\.0",
        ),
        (["info", "{tmp}/c"], r"corpus folder .*c does not exist"),
    ],
)
def test_bad_inputs_exit_2(videos, tmp_path, fake_tracker, capsys, args, message):
    import re

    argv = [a.format(tmp=tmp_path, videos=videos) for a in args]
    assert main(["corpus", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error: ") and re.search(message, err), err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()
