import subprocess
import sys

import pytest

from avhead import __version__
from avhead.cli import CORE_COMMANDS, commands, main

COMMANDS = commands()


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"avhead {__version__}"


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name, _module in COMMANDS:
        assert name in out


@pytest.mark.parametrize(("name", "_module"), COMMANDS)
def test_every_command_has_help(name, _module, capsys):
    with pytest.raises(SystemExit) as exc:
        main([name, "--help"])
    assert exc.value.code == 0
    assert "usage: avhead " + name in capsys.readouterr().out


def test_commands_come_from_the_entry_points():
    # The distribution registers its upper packages' commands; avhead's own are always there.
    names = [name for name, _module in COMMANDS]
    assert names[: len(CORE_COMMANDS)] == [name for name, _ in CORE_COMMANDS]
    for name in ("evaluate", "report", "check", "stimuli", "experiment", "protocol", "demo"):
        assert name in names


def test_help_lists_commands_in_data_flow_order(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    order = ["data", "corpus", "train", "invert", "evaluate", "animate", "stimuli", "demo"]
    positions = [out.index(f"    {name} ") for name in order]
    assert positions == sorted(positions)


def test_a_registered_command_appears_and_cannot_shadow_a_core_one(monkeypatch):
    import importlib.metadata as md

    fake = [
        md.EntryPoint(name="hello", value="tests.avhead._cli_plugin", group="avhead.commands"),
        md.EntryPoint(name="train", value="tests.avhead._cli_plugin", group="avhead.commands"),
    ]
    monkeypatch.setattr(
        md, "entry_points", lambda group: fake if group == "avhead.commands" else []
    )
    found = dict(commands())
    assert found["hello"] == "tests.avhead._cli_plugin"
    assert found["train"] == "avhead.cli.train"
    assert main(["hello"]) == 7


def test_unknown_command_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2


def test_python_dash_m_runs():
    result = subprocess.run(
        [sys.executable, "-m", "avhead", "--version"], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0 and result.stdout.startswith("avhead ")
