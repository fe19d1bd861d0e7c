"""What a lab gets from ``pip install avhead``: the wheel carries the protocol templates and data
tables, registers every command, and a study can start from it outside any checkout.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OPENCV_BUILDS = (
    "opencv-python",
    "opencv-python-headless",
    "opencv-contrib-python",
    "opencv-contrib-python-headless",
)


def test_one_opencv_build_the_contrib_one():
    # The builds share the cv2 package: a second one beside contrib would overwrite its files.
    installed = sorted(
        {d.metadata["Name"].lower() for d in metadata.distributions()} & set(OPENCV_BUILDS)
    )
    assert installed == ["opencv-contrib-python-headless"]
    import cv2

    assert hasattr(cv2, "ximgproc")  # a contrib module
    assert Path(cv2.data.haarcascades, "haarcascade_frontalface_default.xml").is_file()


def test_the_checkout_protocols_folder_is_the_packaged_one():
    from perceptual.templates import template_names, templates_dir

    assert (ROOT / "protocols").resolve() == templates_dir().resolve()
    assert {"terissi2011", "grid-letters"} <= set(template_names())


def test_protocol_new_and_its_bad_inputs(tmp_path, capsys):
    from avhead.cli import main

    out = tmp_path / "study" / "test.toml"
    assert main(["protocol", "new", "terissi2011", "-o", str(out)]) == 0
    assert main(["protocol", "check", str(out)]) == 0
    assert "protocol terissi2011" in capsys.readouterr().out
    cases = [
        (["protocol", "new", "terisi2011", "-o", str(tmp_path / "x.toml")], "unknown protocol"),
        (["protocol", "new", "terissi2011", "-o", str(out)], "exists: give another name"),
        (["protocol", "new", "terissi2011", "-o", str(tmp_path)], "is a folder"),
        (["protocol", "new", "terissi2011", "-o", str(tmp_path / "x.txt")], "ending in .toml"),
    ]
    for argv, fragment in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("avhead: error: ") and fragment in err and err.count("\n") == 1
    assert main(["protocol", "new", "grid-letters", "-o", str(out), "--force"]) == 0
    assert 'name = "grid-letters"' in out.read_text(encoding="utf-8")
    assert not list(out.parent.glob(".*"))  # no temporary file left behind


def _run(argv, **kwargs):
    result = subprocess.run(argv, capture_output=True, text=True, timeout=600, **kwargs)
    assert result.returncode == 0, f"{argv}\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(out), str(ROOT)])
    (path,) = out.glob("avhead-*.whl")
    return path


@pytest.mark.slow
def test_the_wheel_carries_templates_tables_and_commands(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    for needed in (
        "perceptual/protocols/terissi2011.toml",
        "perceptual/protocols/grid-letters.toml",
        "perceptual/protocols/grid-letters-test.txt",
        "perceptual/data/phonetics.toml",
    ):
        assert needed in names
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "[avhead.commands]" in text and "experiment = perceptual.cli.experiment" in text


@pytest.mark.slow
def test_a_study_starts_from_the_installed_wheel(wheel, tmp_path):
    """Install the wheel into a fresh environment (its dependencies borrowed from this one, so
    the test needs no network) and follow the README's protocol steps outside the checkout."""
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    site = next((venv / "lib").glob("python3*/site-packages"))
    # Dependencies from the test environment's site-packages, after the new environment's own
    # (a plain path: that folder's .pth files, among them the checkout's editable install, are
    # not run, so avhead comes from the wheel).
    (site / "zz_avhead_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install",
          "--quiet", "--no-deps", "--no-index", str(wheel)])  # fmt: skip
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    study = tmp_path / "lab"
    study.mkdir()

    def avhead(*args):
        return _run([str(venv / "bin" / "avhead"), *args], cwd=study, env=env).stdout

    where = _run([str(venv / "bin" / "python"), "-c", "import avhead, perceptual, analysis;"
                  "print(avhead.__file__, perceptual.__file__, analysis.__file__)"],
                 cwd=study, env=env).stdout  # fmt: skip
    assert str(ROOT) not in where and where.count(str(site)) == 3
    listing = avhead("--help")
    for command in ("corpus", "train", "stimuli", "experiment", "report", "check", "demo"):
        assert f"    {command} " in listing
    assert "terissi2011" in avhead("protocol", "list")
    avhead("protocol", "new", "terissi2011", "-o", "study/test.toml")
    assert "protocol terissi2011" in avhead("protocol", "check", "study/test.toml")
