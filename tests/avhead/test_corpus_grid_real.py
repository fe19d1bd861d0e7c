"""The real CLI path: GRID clips through the real face tracker (needs AVHEAD_DATA)."""

import json

import numpy as np
import pytest

from avhead.cli import main
from avhead.corpus import Corpus

pytestmark = pytest.mark.realdata


@pytest.fixture
def two_clip_grid(data_dir, tmp_path):
    """A GRID folder holding two s1 clips (links to the reference data)."""
    root = tmp_path / "grid"
    for sub in ("video", "align"):
        (root / "s1" / sub).mkdir(parents=True)
    for clip_id in ("bbaf2n", "bbal6n"):
        (root / "s1" / "video" / f"{clip_id}.mpg").symlink_to(
            data_dir / "grid" / "s1" / "video" / f"{clip_id}.mpg"
        )
        (root / "s1" / "align" / f"{clip_id}.align").symlink_to(
            data_dir / "grid" / "s1" / "align" / f"{clip_id}.align"
        )
    return root


def test_build_grid_with_the_real_tracker(two_clip_grid, tmp_path, capsys):
    out = tmp_path / "corpus"
    args = ["-q", "corpus", "build", "grid", "--grid-root", str(two_clip_grid), "-o", str(out)]
    code = main([*args, "-j", "1"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert f"{out}: 2 utterances" in captured.out
    corpus = Corpus.open(out)
    assert [u.id for u in corpus.utterances] == ["bbaf2n", "bbal6n"] and corpus.fps == 25.0
    assert corpus.meta["source"]["person"]["reference"] == "bbaf2n"
    assert (out / "person.npz").is_file()
    for utt in corpus.utterances:
        assert utt.n_frames == 75
        audio, rate = utt.load_audio()
        assert rate == 44100 and audio.shape == (3 * 44100,)  # 2.978 s padded to 75 / 25 s
        assert utt.info["audio_adjust_s"] == pytest.approx(0.022, abs=0.002)
        assert len(utt.words) == 6 and utt.info["text"].startswith("bin blue")
        track = utt.load_visual()
        assert track.visual.shape == (75, 4) and np.isfinite(track.visual).all()
        assert track.lost.shape == (75,) and track.pose.shape == (75, 6)
    assert main(["corpus", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["total"]["frames"] == 150


def test_tracker_config_option(two_clip_grid, tmp_path, capsys):
    base = ["corpus", "build", "grid", "--grid-root", str(two_clip_grid), "-j", "1"]
    assert main([*base, "-o", str(tmp_path / "a"), "--tracker-config", '{"frobnicate": 1}']) == 2
    assert "unknown setting(s) ['frobnicate']" in capsys.readouterr().err
    assert main([*base, "-o", str(tmp_path / "a"), "--tracker-config", "{not json"]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    assert main([*base, "-o", str(tmp_path / "a"), "--tracker-config", "nofile.json"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert not (tmp_path / "a").exists()
    settings = tmp_path / "tracker.json"
    settings.write_text(json.dumps({"texture_width": 48}))
    args = [*base, "-q", "-o", str(tmp_path / "b"), "--tracker-config", str(settings)]
    assert main(args) == 0
    config = Corpus.open(tmp_path / "b").meta["source"]["tracker"]["config"]
    assert config["texture_width"] == 48 and config["units"] == ["AUV0", "AUV11", "AUV2", "AUV14"]
