"""The data registry and ``avhead data list | check | fetch`` (HTTP only on 127.0.0.1)."""

from __future__ import annotations

import functools
import hashlib
import http.server
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

import avhead.data as data
from avhead.cli import main
from avhead.errors import DataError

REPO = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- helpers


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # keep pytest output clean
        pass


@pytest.fixture
def http_server():
    """Start a server on 127.0.0.1 serving a folder: ``serve(folder) -> base URL``."""
    servers = []

    def serve(folder: Path) -> str:
        handler = functools.partial(_QuietHandler, directory=str(folder))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        servers.append(server)
        return f"http://127.0.0.1:{server.server_address[1]}"

    yield serve
    for server in servers:
        server.shutdown()
        server.server_close()


def _unused_port() -> int:
    server = http.server.HTTPServer(("127.0.0.1", 0), _QuietHandler)
    port = server.server_address[1]
    server.server_close()
    return port


def _make_registry(source: Path, files: dict[str, bytes], *, url_base: str = "") -> data.Registry:
    """Write ``files`` under ``source`` and return a registry of them (two datasets)."""
    datasets = {
        name: data.Dataset(
            name=name,
            folder=name,
            title=f"test set {name}",
            licence="CC0",
            citation="nobody",
            homepage="http://127.0.0.1/",
            needed_by="tests",
        )
        for name in ("alpha", "beta")
    }
    entries = []
    for rel, content in files.items():
        path = source / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
        entries.append(
            data.DataFile(
                path=rel,
                dataset=datasets[rel.split("/")[0]],
                size=len(content),
                sha256=hashlib.sha256(content).hexdigest(),
                url=f"{url_base}/{rel}" if url_base else "http://127.0.0.1:9/unused",
                url_kind="raw",
            )
        )
    return data.Registry(datasets=datasets, files=tuple(entries))


@pytest.fixture
def small_registry(tmp_path, rng, monkeypatch):
    """A registry of four small random files; their pristine copy is in ``tmp_path/source``."""
    source = tmp_path / "source"
    files = {
        "alpha/a.bin": rng.bytes(3000),
        "alpha/sub/b.txt": b"hello\n" * 50,
        "beta/c.bin": rng.bytes(70_000),
        "beta/d.bin": rng.bytes(10),
    }
    reg = _make_registry(source, files)
    monkeypatch.setattr(data, "registry", lambda: reg)
    monkeypatch.delenv(data.MIRROR_ENV, raising=False)
    return reg, source


def _listing(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


# --------------------------------------------------------------------------- the registry


def test_registry_lists_every_dataset_with_sources():
    reg = data.registry()
    assert set(reg.datasets) == {"candide3", "grid-s1", "lee-perry-smith", "ict-facekit"}
    paths = [f.path for f in reg.files]
    assert len(paths) == len(set(paths))
    for entry in reg.files:
        assert len(entry.sha256) == 64 and int(entry.sha256, 16) >= 0
        assert entry.size > 0
        assert entry.path.startswith(entry.dataset.folder + "/")
        assert entry.licence and entry.citation
        assert entry.url_kind in ("raw", "inferred", "landing", "derived")
        if entry.downloadable:
            assert entry.url.startswith("https://raw.githubusercontent.com/")
    grid = reg.select(["grid-s1"])
    assert sum(f.path.endswith(".mpg") for f in grid) == 250
    assert sum(f.path.endswith(".align") for f in grid) == 250
    clip = next(f for f in grid if f.path == "grid/s1/video/bbaf2n.mpg")
    assert clip.url == (
        "https://raw.githubusercontent.com/TVR28/LipNet/"
        "7cdd534e95aa989d9ce61c8739c64563bc496d01/data/s1/bbaf2n.mpg"
    )
    wfm = next(f for f in reg.files if f.path == "candide3/candide3.wfm")
    assert wfm.sha256 == "dae5bff4f3d3e9eacbee31f128d23b32e62d191faf15a7b49e381b1ed1841064"
    assert "f871f72cd0f36827e5829c2d248e2740693fb598" in wfm.url
    glb = next(f for f in reg.files if f.path.endswith("LeePerrySmith.glb"))
    assert glb.sha256 == "402b8a8ac9f03232e6d64b5962929703a069daf99d3c49ac8eb0e48bedc9c576"
    assert {f.url_kind for f in reg.files if not f.downloadable} == {"landing", "derived"}


def test_unknown_dataset_is_a_clear_error(capsys):
    with pytest.raises(DataError, match="unknown dataset 'nope': expected one of candide3"):
        data.registry().select(["nope"])
    assert main(["data", "check", "nope"]) == 2
    assert "unknown dataset 'nope'" in capsys.readouterr().err


def test_registry_matches_the_reference_folder(data_dir):
    """The shipped JSON is what the generator script makes from the reference folder."""
    result = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "make_data_registry.py"), str(data_dir), "--check"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert data.check(root=data_dir).passed


def test_data_path_names_the_missing_file(tmp_path, monkeypatch):
    monkeypatch.setenv(data.DATA_ENV, str(tmp_path))
    assert data.data_dir() == tmp_path.resolve()
    with pytest.raises(
        DataError, match=r"'candide3/candide3.wfm' not found .* 'avhead data fetch'"
    ):
        data.data_path("candide3/candide3.wfm")


# --------------------------------------------------------------------------- list and check


def test_list_shows_datasets_licences_and_presence(small_registry, tmp_path, capsys):
    _reg, source = small_registry
    (source / "beta" / "d.bin").unlink()
    assert main(["data", "list", "--data-dir", str(source)]) == 0
    out = capsys.readouterr().out
    assert f"data folder: {source}" in out
    alpha = next(line for line in out.splitlines() if line.startswith("alpha"))
    beta = next(line for line in out.splitlines() if line.startswith("beta"))
    assert "CC0" in alpha and alpha.endswith("all")
    assert beta.split()[1] == "2" and beta.endswith("1 (1 missing)")


def test_check_passes_on_a_pristine_copy(small_registry, capsys):
    _reg, source = small_registry
    assert main(["data", "check", "--data-dir", str(source)]) == 0
    assert "all 4 files present and verified" in capsys.readouterr().out


def test_check_detects_a_modified_and_a_missing_file(small_registry, capsys):
    _reg, source = small_registry
    target = source / "beta" / "c.bin"
    content = bytearray(target.read_bytes())
    content[1234] ^= 0xFF  # same size, different bytes: only the hash can tell
    target.write_bytes(bytes(content))
    (source / "alpha" / "sub" / "b.txt").unlink()
    assert main(["data", "check", "--data-dir", str(source)]) == 1
    out = capsys.readouterr().out
    assert "corrupted  beta/c.bin: sha256" in out
    assert "missing    alpha/sub/b.txt" in out
    assert "1 missing, 1 corrupted, 2 ok of 4" in out
    # one dataset only: alpha has just the missing file
    assert main(["data", "check", "alpha", "--data-dir", str(source)]) == 1
    out = capsys.readouterr().out
    assert "alpha/sub/b.txt" in out and "beta/c.bin" not in out


def test_check_reports_a_wrong_size(small_registry):
    _reg, source = small_registry
    with open(source / "alpha" / "a.bin", "ab") as fh:
        fh.write(b"x")
    result = data.check(root=source)
    assert [(e.path, d) for e, d in result.corrupted] == [
        ("alpha/a.bin", "size 3001 bytes, expected 3000")
    ]


# --------------------------------------------------------------------------- fetch


def test_fetch_from_a_local_http_mirror(small_registry, tmp_path, http_server, capsys):
    _reg, source = small_registry
    url = http_server(source)
    dest = tmp_path / "dest"
    assert main(["data", "fetch", "--data-dir", str(dest), "--mirror", url]) == 0
    assert "4 downloaded, 0 already present" in capsys.readouterr().out
    assert _listing(dest) == _listing(source)
    for rel in _listing(source):
        assert (dest / rel).read_bytes() == (source / rel).read_bytes()
    assert main(["data", "check", "--data-dir", str(dest)]) == 0
    # nothing left to do the second time
    assert main(["data", "fetch", "--data-dir", str(dest), "--mirror", url]) == 0
    assert "0 downloaded, 4 already present" in capsys.readouterr().out


def test_fetch_uses_each_files_url_and_the_mirror_env(tmp_path, rng, http_server, monkeypatch):
    served = tmp_path / "served"
    served.mkdir()
    url = http_server(served)
    reg = _make_registry(served, {"alpha/x.bin": rng.bytes(500)}, url_base=url)
    monkeypatch.setattr(data, "registry", lambda: reg)
    monkeypatch.delenv(data.MIRROR_ENV, raising=False)
    result = data.fetch(root=tmp_path / "d1")
    assert [e.path for e in result.downloaded] == ["alpha/x.bin"]
    # a mirror set in the environment wins over the registry URLs
    mirror = tmp_path / "mirror"
    shutil.copytree(served, mirror)
    monkeypatch.setenv(data.MIRROR_ENV, http_server(mirror))
    (served / "alpha" / "x.bin").unlink()  # the upstream URL would now fail
    result = data.fetch(root=tmp_path / "d2")
    assert [e.path for e in result.downloaded] == ["alpha/x.bin"]


def test_fetch_from_a_mirror_folder(small_registry, tmp_path):
    _reg, source = small_registry
    dest = tmp_path / "dest"
    result = data.fetch(["beta"], root=dest, mirror=str(source))
    assert sorted(e.path for e in result.downloaded) == ["beta/c.bin", "beta/d.bin"]
    assert _listing(dest) == ["beta/c.bin", "beta/d.bin"]
    with pytest.raises(DataError, match=r"mirror folder .*nowhere does not exist"):
        data.fetch(root=dest, mirror=str(tmp_path / "nowhere"))
    with pytest.raises(DataError, match="expected an http"):
        data.fetch(root=dest, mirror="ftp://127.0.0.1/data")


def test_fetch_rejects_a_corrupted_download(small_registry, tmp_path, http_server, capsys):
    _reg, source = small_registry
    served = tmp_path / "served"
    shutil.copytree(source, served)
    bad = served / "beta" / "c.bin"
    content = bytearray(bad.read_bytes())
    content[10] ^= 0x01
    bad.write_bytes(bytes(content))
    dest = tmp_path / "dest"
    code = main(["data", "fetch", "-q", "--data-dir", str(dest), "--mirror", http_server(served)])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("avhead: error: 1 of 4 files")
    assert "beta/c.bin: downloaded bytes do not match the registry" in err
    assert "discarded" in err
    # the corrupted file is not in place, nor any temporary file; the good ones are
    assert _listing(dest) == ["alpha/a.bin", "alpha/sub/b.txt", "beta/d.bin"]


def test_fetch_replaces_a_corrupted_local_file(small_registry, tmp_path, http_server):
    _reg, source = small_registry
    dest = tmp_path / "dest"
    shutil.copytree(source, dest)
    (dest / "alpha" / "a.bin").write_bytes(b"garbage")
    result = data.fetch(root=dest, mirror=http_server(source))
    assert [e.path for e in result.downloaded] == ["alpha/a.bin"]
    assert len(result.present) == 3
    assert data.check(root=dest).passed


def test_fetch_reports_http_errors(small_registry, tmp_path, http_server, capsys):
    _reg, source = small_registry
    served = tmp_path / "served"
    shutil.copytree(source, served)
    (served / "alpha" / "a.bin").unlink()
    dest = tmp_path / "dest"
    assert main(["data", "fetch", "--data-dir", str(dest), "--mirror", http_server(served)]) == 2
    err = capsys.readouterr().err
    assert "alpha/a.bin: HTTP 404 from http://127.0.0.1:" in err
    assert not (dest / "alpha" / "a.bin").exists()


def test_fetch_from_an_unreachable_server_exits_2(small_registry, tmp_path, capsys):
    dest = tmp_path / "dest"
    port = _unused_port()
    mirror = f"http://127.0.0.1:{port}"
    code = main(["data", "fetch", "-q", "--data-dir", str(dest), "--mirror", mirror])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"avhead: error: cannot reach 127.0.0.1:{port} to fetch" in err
    assert "--mirror" in err
    assert not dest.exists() or _listing(dest) == []


def test_fetch_into_an_unwritable_folder_exits_2(small_registry, tmp_path, http_server, capsys):
    _reg, source = small_registry
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code = main(["data", "fetch", "--data-dir", str(blocker), "--mirror", http_server(source)])
    assert code == 2
    assert "cannot write" in capsys.readouterr().err
    assert blocker.read_text() == "not a folder"


def test_files_without_upstream_download_need_a_mirror(tmp_path, rng, monkeypatch, capsys):
    source = tmp_path / "source"
    reg = _make_registry(source, {"alpha/report.pdf": rng.bytes(100)})
    manual = data.DataFile(**{**reg.files[0].__dict__, "url_kind": "landing"})
    reg = data.Registry(datasets=reg.datasets, files=(manual,))
    monkeypatch.setattr(data, "registry", lambda: reg)
    monkeypatch.delenv(data.MIRROR_ENV, raising=False)
    dest = tmp_path / "dest"
    assert main(["data", "fetch", "--data-dir", str(dest)]) == 1
    out = capsys.readouterr().out
    assert "not fetched  alpha/report.pdf: no upstream download (landing" in out
    assert main(["data", "fetch", "--data-dir", str(dest), "--mirror", str(source)]) == 0
    assert (dest / "alpha" / "report.pdf").read_bytes() == (
        source / "alpha/report.pdf"
    ).read_bytes()


def test_fetch_real_candide3_from_a_local_copy(data_dir, tmp_path, http_server, monkeypatch):
    """The real registry entries, served from a temporary copy of the reference files."""
    monkeypatch.delenv(data.MIRROR_ENV, raising=False)
    served = tmp_path / "served"
    shutil.copytree(data_dir / "candide3", served / "candide3")
    dest = tmp_path / "dest"
    result = data.fetch(["candide3"], root=dest, mirror=http_server(served))
    assert sorted(e.path for e in result.downloaded) == [
        "candide3/Candide-3_report_LiTH-ISY-R-2326.pdf",
        "candide3/candide3.wfm",
    ]
    assert data.check(["candide3"], root=dest).passed
