import pytest

from avhead._atomic import atomic_open, atomic_write_text


def test_replaces_target(tmp_path):
    target = tmp_path / "model.json"
    target.write_text("old")
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert [p.name for p in tmp_path.iterdir()] == ["model.json"]


def test_failure_leaves_target_untouched(tmp_path):
    target = tmp_path / "model.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["model.json"]


def test_written_files_get_the_umask_mode(tmp_path):
    import os
    import stat

    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "shared.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "shared.json").stat().st_mode) == 0o640


def test_an_explicit_mode_wins_over_the_umask(tmp_path):
    import stat

    from avhead._atomic import atomic_path

    with atomic_path(tmp_path / "private.csv", mode=0o600) as tmp:
        tmp.write_text("participant data")
    assert stat.S_IMODE((tmp_path / "private.csv").stat().st_mode) == 0o600
