"""``avhead track``: CSV and overlay output, person models, bad input -> exit 2, nothing written."""

import csv

import numpy as np
import pytest

from avhead.cli import main


@pytest.fixture(scope="module")
def clip(data_dir, tmp_path_factory):
    """The first 25 frames of a GRID clip, with its audio, as a small mp4."""
    from avhead.video import read_clip, write_video

    source = data_dir / "grid" / "s1" / "video" / "bbaf2n.mpg"
    if not source.is_file():
        pytest.skip(f"GRID clip {source} not in the data folder")
    c = read_clip(source, max_frames=25)
    path = tmp_path_factory.mktemp("clip") / "short.mp4"
    n_samples = int(25 / c.fps * c.sample_rate)
    write_video(path, c.frames, fps=c.fps, audio=c.audio[:n_samples], sample_rate=c.sample_rate)
    return path


def test_track_writes_csv_overlay_and_person(clip, tmp_path, capsys):
    from avhead.video import probe

    out, overlay, person = tmp_path / "p.csv", tmp_path / "o.mp4", tmp_path / "person.npz"
    code = main(
        ["-q", "track", str(clip), "-o", str(out), "--overlay", str(overlay),
         "--save-person", str(person)]
    )  # fmt: skip
    assert code == 0
    assert "25 frames, 0 lost" in capsys.readouterr().out
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:7] == ["time", "rx", "ry", "rz", "scale", "tx", "ty"]
    assert rows[0][-2:] == ["residual", "lost"] and len(rows) == 26
    info = probe(overlay)
    assert (info.width, info.height, info.n_frames) == (720, 576, 25) and info.has_audio
    # The saved person model tracks the clip again, with the chosen units.
    out2 = tmp_path / "p2.csv"
    assert main(["-q", "track", str(clip), "-o", str(out2), "--person", str(person)]) == 0
    assert main(["-q", "track", str(clip), "-o", str(out2), "--units", "AUV11,AUV2"]) == 0
    with open(out2, newline="") as fh:
        header = next(csv.reader(fh))
    assert header[7:9] == ["AUV11", "AUV2"]


def _no_outputs(tmp_path, names):
    return not any((tmp_path / n).exists() for n in names) and not list(tmp_path.glob(".*"))


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--units", "AUV11,NOPE"], "no animation unit 'NOPE'"),
        (["--units", ","], "--units"),
        (["--overlay-scale", "0"], "--overlay-scale"),
        (["--texture-width", "3"], "texture_width"),
        (["--person", "missing.npz"], "cannot read person model"),
    ],
)
def test_bad_options_exit_2(clip, tmp_path, capsys, extra, match):
    out = tmp_path / "p.csv"
    code = main(["-q", "track", str(clip), "-o", str(out), "--overlay", str(tmp_path / "o.mp4"),
                 *extra])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error:") and match in err and "Traceback" not in err
    assert _no_outputs(tmp_path, ["p.csv", "o.mp4"])


def test_missing_unreadable_and_faceless_video_exit_2(tmp_path, capsys, data_dir):
    from avhead.video import write_video

    out = tmp_path / "p.csv"
    assert main(["-q", "track", str(tmp_path / "none.mpg"), "-o", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    garbage = tmp_path / "garbage.mpg"
    garbage.write_bytes(b"\x00\x01garbage" * 500)
    assert main(["-q", "track", str(garbage), "-o", str(out)]) == 2
    assert "cannot track" in capsys.readouterr().err
    noise = np.random.default_rng(0).integers(0, 256, (30, 96, 128, 3), dtype=np.uint8)
    faceless = tmp_path / "faceless.mp4"
    write_video(faceless, noise, fps=25)
    overlay = tmp_path / "o.mp4"
    assert main(["-q", "track", str(faceless), "-o", str(out), "--overlay", str(overlay)]) == 2
    assert "no face found" in capsys.readouterr().err
    assert not out.exists() and not overlay.exists()


def test_overlay_must_be_mp4(clip, tmp_path, capsys):
    code = main(["-q", "track", str(clip), "-o", str(tmp_path / "p.csv"),
                 "--overlay", str(tmp_path / "o.avi")])  # fmt: skip
    assert code == 2 and ".mp4" in capsys.readouterr().err
