"""``avhead protocol check``."""

from __future__ import annotations

from pathlib import Path

from avhead.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_check_valid(capsys):
    assert main(["protocol", "check", str(ROOT / "protocols" / "grid-letters.toml")]) == 0
    out = capsys.readouterr().out
    assert "grid-letters" in out and "is valid" in out and "B D F J K M P S T" in out


def test_check_invalid(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nseed = 1\nsnrs_db = [-50]\n', encoding="utf-8")
    assert main(["protocol", "check", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("avhead: error:") and "[-40, 40]" in err and err.count("\n") == 1


def test_check_strict_missing_files(tmp_path, capsys):
    text = (ROOT / "protocols" / "terissi2011.toml").read_text(encoding="utf-8")
    path = tmp_path / "t.toml"
    path.write_text(text, encoding="utf-8")
    assert main(["protocol", "check", str(path)]) == 0
    assert "warning: tokens.path" in capsys.readouterr().out
    assert main(["protocol", "check", "--strict", str(path)]) == 2
    assert "does not exist" in capsys.readouterr().err
