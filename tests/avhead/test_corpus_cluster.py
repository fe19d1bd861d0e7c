"""``corpus build --scheduler``: tracking on a Dask cluster (a LocalCluster on 127.0.0.1)."""

from __future__ import annotations

import pytest

from avhead.cli import main
from avhead.corpus.build import build_corpus
from avhead.corpus.sources import video_sources
from avhead.errors import CorpusError
from tests.avhead.corpus_doubles import FakeConfig, build, fake_track, make_clips
from tests.avhead.test_corpus_build import _assert_same, _content

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address="127.0.0.1:0",
    ) as c:
        yield c


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    folder = tmp_path_factory.mktemp("videos")
    make_clips(folder)
    return folder


@pytest.mark.slow
def test_cluster_build_equals_local_and_resumes(videos, tmp_path, cluster):
    build(str(videos), str(tmp_path / "local"), jobs=1)
    sources = video_sources(videos)
    common = {
        "tracker": fake_track,
        "tracker_config": FakeConfig(),
        "description": {"kind": "videos", "input": str(videos.resolve())},
    }
    address = cluster.scheduler_address
    assert address.startswith("tcp://127.0.0.1:")
    report = build_corpus(sources, tmp_path / "cluster", scheduler=address, person="auto", **common)
    assert report.n_new == 6 and report.jobs == 2 and not report.failed
    _assert_same(_content(tmp_path / "local"), _content(tmp_path / "cluster"))
    # the resume rule is the same: a partial corpus (built locally) is finished on the cluster
    build_corpus(sources[:3], tmp_path / "partial", jobs=1, **common)
    report = build_corpus(sources, tmp_path / "partial", scheduler=address, **common)
    assert report.n_skipped == 3 and report.n_new == 3


def test_cli_scheduler(videos, tmp_path, cluster, capsys, monkeypatch):
    # the CLI tracks with the real tracker: a scheduler that is not there is a one-line error
    out = tmp_path / "c"
    code = main(["corpus", "build", "videos", str(videos), "-o", str(out),
                 "--scheduler", "tcp://127.0.0.1:9"])  # fmt: skip
    assert not out.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "cannot connect to the Dask scheduler at tcp://127.0.0.1:9" in err[0]
    code = main(["corpus", "build", "videos", str(videos), "-o", str(out), "--jobs", "2",
                 "--scheduler", cluster.scheduler_address])  # fmt: skip
    assert code == 2 and "cannot be used with --scheduler" in capsys.readouterr().err


def test_unreachable_scheduler_leaves_nothing(videos, tmp_path):
    with pytest.raises(CorpusError, match=r"cannot connect to the Dask scheduler"):
        build_corpus(
            video_sources(videos), tmp_path / "none", tracker=fake_track,
            tracker_config=FakeConfig(), scheduler="tcp://127.0.0.1:9", connect_timeout=1,
        )  # fmt: skip
    assert not (tmp_path / "none").exists()
