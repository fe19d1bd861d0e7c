import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from avhead.candide import MOUTH_UNITS
from avhead.corpus import Corpus
from avhead.corpus.build import EXCLUDED, build_corpus, interpolate_lost, longest_run
from avhead.corpus.sources import ClipSource, video_sources
from avhead.corpus.split import SplitSpec
from avhead.errors import ConfigError, CorpusError
from tests.avhead.corpus_doubles import FPS, FakeConfig, build, fake_track, make_clips, write_clip

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("videos")
    make_clips(folder)
    return folder


def _content(root: Path) -> dict:
    """Everything a corpus holds, independent of file timestamps."""
    corpus = Corpus.open(root)
    out = {"manifest": json.loads((root / "corpus.json").read_text())}
    for utt in corpus.utterances:
        audio, rate = utt.load_audio()
        with np.load(utt.visual_path) as npz:
            out[utt.id] = (audio, rate, {k: npz[k] for k in npz.files})
    return out


def _assert_same(a: dict, b: dict) -> None:
    assert a["manifest"] == b["manifest"]
    assert set(a) == set(b)
    for key in a:
        if key == "manifest":
            continue
        (audio_a, rate_a, arrays_a), (audio_b, rate_b, arrays_b) = a[key], b[key]
        assert rate_a == rate_b
        np.testing.assert_array_equal(audio_a, audio_b)
        assert arrays_a.keys() == arrays_b.keys()
        for name in arrays_a:
            np.testing.assert_array_equal(arrays_a[name], arrays_b[name])


def test_interpolate_lost():
    values = np.array([[0.0, 10], [1, 11], [5, 5], [3, 13], [9, 9]])
    lost = np.array([True, False, True, False, True])
    out = interpolate_lost(values, lost)
    np.testing.assert_allclose(out, [[1, 11], [1, 11], [2, 12], [3, 13], [3, 13]])
    np.testing.assert_array_equal(interpolate_lost(values, np.ones(5, bool)), values)
    with pytest.raises(ConfigError, match=r"expected values \(n_frames, n_params\)"):
        interpolate_lost(values, lost[:3])


def test_longest_run():
    assert longest_run(np.array([0, 1, 1, 0, 1, 1, 1, 0], bool)) == 3
    assert longest_run(np.zeros(4, bool)) == 0
    assert longest_run(np.ones(4, bool)) == 4


def test_build_writes_the_corpus_format(videos, tmp_path):
    report = build(str(videos), str(tmp_path / "c"))
    corpus = Corpus.open(tmp_path / "c")
    assert report.n_utterances == len(corpus) == 6 and report.n_new == 6 and not report.failed
    assert corpus.fps == FPS and corpus.visual_names == ("AUV0", "AUV11", "AUV2", "AUV14")
    # one person model, from the first clip, for every clip
    person = fake_track(videos / "clip0.mp4", config=FakeConfig()).person
    assert corpus.meta["source"]["person"] == {"mode": "auto", "clip": None, "reference": "clip0"}
    with np.load(tmp_path / "c" / "person.npz") as npz:
        np.testing.assert_allclose(npz["offset"], person.offset)
    for utt in corpus.utterances:
        track = utt.load_visual()
        raw = fake_track(videos / f"{utt.id}.mp4", config=FakeConfig(), person=person)
        assert utt.n_frames == raw.times.size
        audio, rate = utt.load_audio()
        # exactly n_frames / fps of mono audio, whatever the clip's own audio length
        assert audio.shape == (round(utt.n_frames * rate / FPS),)
        np.testing.assert_array_equal(track.lost, raw.lost)
        np.testing.assert_allclose(track.units, raw.units)
        np.testing.assert_allclose(track.visual[~raw.lost], raw.units[~raw.lost, :4])
        assert tuple(track.unit_names) == raw.unit_names
        assert utt.info["lost_fraction"] == pytest.approx(raw.lost.mean())
        assert utt.info["shape_params"] == {"SU0": 0.1, "SU1": -0.2}
    # clip1 lost 2 of 13 frames: interpolated, kept; clip2 lost 9 of 14: excluded
    t1 = corpus["clip1"].load_visual()
    np.testing.assert_allclose(t1.visual[3], t1.visual[2] + (t1.visual[5] - t1.visual[2]) / 3)
    assert corpus["clip1"].split != EXCLUDED and corpus["clip2"].split == EXCLUDED
    assert corpus["clip2"].info["longest_lost_run"] == 9
    manifest = json.loads((tmp_path / "c" / "corpus.json").read_text())
    assert manifest["split"]["method"] == "rank" and manifest["split"]["max_lost"] == 0.2
    assert sum(manifest["split"]["counts"].values()) == 6


def test_person_model_choices(videos, tmp_path):
    sources = video_sources(videos)
    common = {"tracker": fake_track, "tracker_config": FakeConfig(), "jobs": 1}
    build_corpus(sources[:3], tmp_path / "own", person=None, **common)
    own = Corpus.open(tmp_path / "own")
    assert own.meta["source"]["person"] is None and not (tmp_path / "own" / "person.npz").exists()
    raw = fake_track(videos / "clip1.mp4", config=FakeConfig())  # tracked on its own
    np.testing.assert_allclose(own["clip1"].load_visual().units, raw.units)
    build_corpus(sources[:3], tmp_path / "ref2", person_clip="clip2", **common)
    ref2 = Corpus.open(tmp_path / "ref2")
    assert ref2.meta["source"]["person"] == {"mode": "auto", "clip": "clip2", "reference": "clip2"}
    np.testing.assert_allclose(ref2["clip2"].load_visual().units[0], 0.0, atol=1e-12)
    with pytest.raises(CorpusError, match="person clip 'nope' is not among the 3 clips"):
        build_corpus(sources[:3], tmp_path / "x", person_clip="nope", **common)
    with pytest.raises(ConfigError, match="person_clip names the reference clip of person='auto'"):
        build_corpus(sources[:3], tmp_path / "x", person=None, person_clip="clip0", **common)
    with pytest.raises(ConfigError, match="person must be 'auto', None or a person model"):
        build_corpus(sources[:3], tmp_path / "x", person="first", **common)
    with pytest.raises(CorpusError, match=r"was built with person = None"):
        build_corpus(sources[:3], tmp_path / "own", **common)
    assert not (tmp_path / "x").exists()


def test_parallel_build_equals_serial(videos, tmp_path):
    build(str(videos), str(tmp_path / "serial"), jobs=1)
    report = build(str(videos), str(tmp_path / "parallel"), jobs=2)
    assert report.jobs == 2
    _assert_same(_content(tmp_path / "serial"), _content(tmp_path / "parallel"))


@pytest.mark.slow
def test_killed_build_resumes_to_the_same_corpus(videos, tmp_path):
    reference = tmp_path / "reference"
    build(str(videos), str(reference))
    killed = tmp_path / "killed"
    script = (
        "from tests.avhead.corpus_doubles import build; "
        f"build({str(videos)!r}, {str(killed)!r}, jobs=2)"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=ROOT,
        start_new_session=True,
        env={**os.environ, "AVHEAD_TEST_TRACK_DELAY": "0.5"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 120
        n_done = 0
        while time.monotonic() < deadline and proc.poll() is None:
            manifest = killed / "corpus.json"
            if manifest.is_file():
                n_done = len(json.loads(manifest.read_text())["utterances"])
                if n_done >= 2:
                    break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert 2 <= n_done < 6, "the build was not caught midway"
    partial = Corpus.open(killed)  # a valid corpus of the utterances finished so far
    assert 2 <= len(partial) < 6
    report = build(str(videos), str(killed))
    assert report.n_skipped == len(partial) and report.n_new == 6 - len(partial)
    leftovers = [p for p in killed.rglob(".*") if p.is_file()]
    for tmp in leftovers:  # a temporary file of the write the kill interrupted
        tmp.unlink()
    _assert_same(_content(reference), _content(killed))


def test_rerun_skips_finished_and_reapplies_split(videos, tmp_path):
    build(str(videos), str(tmp_path / "c"))
    before = Corpus.open(tmp_path / "c")
    report = build_corpus(
        video_sources(videos),
        tmp_path / "c",
        tracker=fake_track,
        tracker_config=FakeConfig(),
        jobs=1,
        split=SplitSpec(test_ids={"clip0", "clip2"}, test_list="mine.txt"),
        description={"kind": "videos", "input": str(videos.resolve())},
    )
    assert report.n_new == 0 and report.n_skipped == 6
    after = Corpus.open(tmp_path / "c")
    assert [u.id for u in after.split("test")] == ["clip0"]  # clip2 stays excluded
    assert after["clip2"].split == EXCLUDED
    assert after.meta["split"]["method"] == "list"
    assert after.meta["source"]["person"]["reference"] == "clip0"  # kept, not re-derived
    assert [u.n_frames for u in after.utterances] == [u.n_frames for u in before.utterances]


def test_broken_clip_is_reported_and_skipped(videos, tmp_path):
    folder = tmp_path / "v"
    folder.mkdir()
    for name in ("clip0.mp4", "clip3.mp4"):
        (folder / name).write_bytes((videos / name).read_bytes())
    (folder / "broken.mp4").write_bytes(b"this is not a video" * 50)
    report = build(str(folder), str(tmp_path / "c"))
    assert set(report.failed) == {"broken"} and "cannot open" in report.failed["broken"]
    corpus = Corpus.open(tmp_path / "c")
    assert [u.id for u in corpus.utterances] == ["clip0", "clip3"]
    assert [f["id"] for f in corpus.meta["failed"]] == ["broken"]
    # a re-run retries it; once repaired it is built and leaves the failed list
    (folder / "broken.mp4").write_bytes((videos / "clip4.mp4").read_bytes())
    report = build(str(folder), str(tmp_path / "c"))
    assert not report.failed and report.n_new == 1
    assert Corpus.open(tmp_path / "c").meta["failed"] == []


def test_every_clip_broken_is_an_error(tmp_path):
    folder = tmp_path / "v"
    folder.mkdir()
    (folder / "a.mp4").write_bytes(b"\0" * 100)
    with pytest.raises(CorpusError, match=r"none of the 1 clips could be opened: a: "):
        build(str(folder), str(tmp_path / "c"))
    assert not (tmp_path / "c").exists()


def test_missing_visual_units_fail_every_clip(videos, tmp_path):
    sources = [ClipSource("clip0", videos / "clip0.mp4")]
    with pytest.raises(
        CorpusError, match=r"did not track the visual parameters \['AUV2', 'AUV14'\]"
    ):
        build_corpus(
            sources,
            tmp_path / "c",
            tracker=fake_track,
            tracker_config=FakeConfig(units=("AUV0", "AUV11")),
            jobs=1,
        )
    assert not (tmp_path / "c").exists()


def test_resume_with_other_tracker_settings_refused(videos, tmp_path):
    build(str(videos), str(tmp_path / "c"))
    with pytest.raises(CorpusError, match=r"was built with tracker = .*use a new folder"):
        build(str(videos), str(tmp_path / "c"), config=FakeConfig(units=(*MOUTH_UNITS, "AUV5")))


def test_output_folder_that_is_not_a_corpus_refused(videos, tmp_path):
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "notes.txt").write_text("mine")
    with pytest.raises(CorpusError, match=r"is not empty and holds no corpus"):
        build(str(videos), str(tmp_path / "c"))
    assert sorted(p.name for p in (tmp_path / "c").iterdir()) == ["notes.txt"]


def test_mixed_frame_rates_refused(videos, tmp_path):
    from avhead.video import write_video

    folder = tmp_path / "v"
    folder.mkdir()
    (folder / "a.mp4").write_bytes((videos / "clip0.mp4").read_bytes())
    frames = [np.zeros((32, 32, 3), np.uint8)] * 6
    write_video(
        folder / "b.mp4", frames, fps=30.0, audio=np.zeros(3200, np.float32), sample_rate=16000
    )
    with pytest.raises(CorpusError, match=r"different frame rates: 25 fps \(1 clips: a\); 30 fps"):
        build(str(folder), str(tmp_path / "c"))


def test_bad_parameters(videos, tmp_path):
    sources = video_sources(videos)
    common = {"tracker": fake_track, "tracker_config": FakeConfig()}
    with pytest.raises(ConfigError, match="jobs must be an integer >= 1, got 0"):
        build_corpus(sources, tmp_path / "c", jobs=0, **common)
    with pytest.raises(ConfigError, match=r"max_lost must be a number in \[0, 1\], got 2"):
        build_corpus(sources, tmp_path / "c", max_lost=2, **common)
    with pytest.raises(ConfigError, match=r"sample_rate must be an integer >= 1000, got 8\.5"):
        build_corpus(sources, tmp_path / "c", sample_rate=8.5, **common)
    with pytest.raises(CorpusError, match="no clips to build a corpus from"):
        build_corpus([], tmp_path / "c", **common)
    dup = [ClipSource("a", videos / "clip0.mp4"), ClipSource("a", videos / "clip1.mp4")]
    with pytest.raises(CorpusError, match="utterance id 'a' appears twice"):
        build_corpus(dup, tmp_path / "c", **common)
    with pytest.raises(CorpusError, match=r"test list names 1 clip\(s\) that are not among"):
        build_corpus(sources, tmp_path / "c", split=SplitSpec(test_ids={"nope"}), **common)
    assert not (tmp_path / "c").exists()


def test_resample_audio(videos, tmp_path):
    sources = video_sources(videos)[:1]
    build_corpus(
        sources,
        tmp_path / "c",
        tracker=fake_track,
        tracker_config=FakeConfig(),
        jobs=1,
        sample_rate=8000,
    )
    utt = Corpus.open(tmp_path / "c")["clip0"]
    audio, rate = utt.load_audio()
    assert rate == 8000 and audio.shape == (round(utt.n_frames * 8000 / FPS),)


def test_clip_without_audio_is_skipped(videos, tmp_path):
    from avhead.video import write_video

    folder = tmp_path / "v"
    folder.mkdir()
    (folder / "a.mp4").write_bytes((videos / "clip0.mp4").read_bytes())
    write_video(folder / "silent.mp4", [np.zeros((32, 32, 3), np.uint8)] * 12, fps=FPS)
    report = build(str(folder), str(tmp_path / "c"))
    assert set(report.failed) == {"silent"} and "has no audio track" in report.failed["silent"]


def test_write_clip_lost_frames_are_red(tmp_path):
    write_clip(tmp_path / "x.mp4", n_frames=5, seed=0, lost=(2,))
    track = fake_track(tmp_path / "x.mp4")
    assert track.lost.tolist() == [False, False, True, False, False]
