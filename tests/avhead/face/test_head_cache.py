"""The parsed-head cache: a second load reads the cache, equal to a parse; any change to the
file, its folder, the roles or the up axis parses again; a damaged entry or a read-only cache
never stops a load."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from avhead.face import head as head_module
from avhead.face.head import load_head

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def candide(data_dir):
    from avhead.candide import load_candide

    return load_candide(data_dir / "candide3/candide3.wfm")


@pytest.fixture
def head_file(tmp_path, candide):
    from tests.avhead._synthetic_heads import synthetic_head

    folder = tmp_path / "head"
    folder.mkdir()
    return synthetic_head(folder, candide)


@pytest.fixture
def parses(monkeypatch, tmp_path):
    """Counts the real parses; the cache in a folder of the test's own."""
    monkeypatch.setenv("AVHEAD_CACHE", str(tmp_path / "cache"))
    calls = []
    real = head_module._read_parts

    def counting(path):
        calls.append(path)
        return real(path)

    monkeypatch.setattr(head_module, "_read_parts", counting)
    return calls


def _same(a, b):
    assert [p.name for p in a.parts] == [p.name for p in b.parts]
    assert a.roles == b.roles and a.sha256 == b.sha256
    for p, q in zip(a.parts, b.parts, strict=True):
        np.testing.assert_array_equal(p.vertices, q.vertices)
        np.testing.assert_array_equal(p.faces, q.faces)
        np.testing.assert_array_equal(p.normals, q.normals)
        for key in ("uv", "texture", "weld"):
            x, y = getattr(p, key), getattr(q, key)
            assert (x is None) == (y is None), key
            if x is not None:
                np.testing.assert_array_equal(x, y)
        assert p.color == q.color and p.material == q.material
    np.testing.assert_array_equal(a.weld, b.weld)


def test_a_second_load_reads_the_cache_and_equals_a_parse(head_file, parses):
    first = load_head(head_file)
    second = load_head(head_file)
    assert len(parses) == 1
    _same(first, second)
    assert list((head_file.parent.parent / "cache" / "heads").glob("*.npz"))


def test_a_changed_file_folder_roles_or_up_parses_again(head_file, parses):
    load_head(head_file)
    load_head(head_file, roles={"Scalp": "other"})
    assert len(parses) == 2
    load_head(head_file, up=(0.0, 0.0, 1.0))
    assert len(parses) == 3
    sibling = next(p for p in head_file.parent.iterdir() if p != head_file)
    os.utime(sibling, ns=(1, 1))  # e.g. the MTL or the texture image edited
    load_head(head_file)
    assert len(parses) == 4
    load_head(head_file)
    assert len(parses) == 4


def test_a_damaged_entry_is_parsed_again_and_replaced(head_file, parses):
    reference = load_head(head_file)
    (entry,) = (head_file.parent.parent / "cache" / "heads").glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:100])
    again = load_head(head_file)
    assert len(parses) == 2
    _same(reference, again)
    load_head(head_file)
    assert len(parses) == 2  # the entry was written anew


def test_a_read_only_cache_still_loads(head_file, tmp_path):
    """In a fresh process without root's override of file modes: the head loads, uncached."""
    from tests.test_bad_inputs import _without_dac_override

    cache = tmp_path / "ro-cache"
    cache.mkdir()
    cache.chmod(0o555)
    code = (
        "import sys; from avhead.face.head import load_head; "
        "print(len(load_head(sys.argv[1]).parts), len(load_head(sys.argv[1]).parts))"
    )
    env = {**os.environ, "AVHEAD_CACHE": str(cache), "PYTHONPATH": str(ROOT)}
    try:
        done = subprocess.run(
            _without_dac_override([sys.executable, "-c", code, str(head_file)]),
            capture_output=True, text=True, env=env, timeout=120,
        )  # fmt: skip
    finally:
        cache.chmod(0o755)
    assert done.returncode == 0, done.stderr
    n = len(load_head(head_file).parts)
    assert done.stdout.split() == [str(n), str(n)]
    assert not list(cache.rglob("*.npz"))


def test_the_cache_never_holds_a_head_that_failed(tmp_path, parses):
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    for _ in range(2):
        with pytest.raises(Exception, match="not a finite point"):
            load_head(bad)
    assert not list((tmp_path / "cache").rglob("*.npz"))
    shutil.rmtree(tmp_path / "cache", ignore_errors=True)
