"""Protocol parsing and validation (perceptual.protocol)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from perceptual.errors import ProtocolError
from perceptual.protocol import CONDITIONS, load_protocol, parse_protocol

ROOT = Path(__file__).resolve().parents[2]

MINIMAL = """
name = "mini"
seed = 1
snrs_db = [-10]
conditions = ["audio_only", "natural"]
[response]
labels = ["b", "d"]
[tokens]
source = "folder"
path = "clips"
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_paper_protocol():
    p = load_protocol(ROOT / "protocols" / "terissi2011.toml")
    assert p.name == "terissi2011"
    assert len(p.response.labels) == 27
    assert p.response.rows == ("b", "d", "f", "k", "m", "p", "s", "t", "sh")
    assert p.response.columns == ("a", "i", "u")
    assert p.response.text("shi") == "ʃi" and p.response.text("ba") == "ba"
    assert p.conditions == CONDITIONS
    assert p.snrs_db == (-10.0, -15.0, -20.0)
    assert p.participants == 20
    assert p.n_main_trials == 27 * 4 * 3
    grid = p.response.grid()
    assert len(grid) == 9 and all(len(row) == 3 for row in grid) and grid[8][1] == "shi"
    data = (ROOT / "protocols" / "terissi2011.toml").read_bytes()
    assert p.sha256 == hashlib.sha256(data).hexdigest()
    assert p.needs_model and p.needs_head
    assert {f.name for f in p.participant_fields} >= {"age", "gender"}


def test_grid_letters_protocol():
    p = load_protocol(ROOT / "protocols" / "grid-letters.toml")
    assert p.response.labels == ("b", "d", "f", "j", "k", "m", "p", "s", "t")
    assert p.response.rows == () and p.response.columns == ()
    assert p.response.grid() == [["b", "d", "f"], ["j", "k", "m"], ["p", "s", "t"]]
    assert p.conditions == CONDITIONS and p.snrs_db == (-10.0, -15.0, -20.0)
    assert p.tokens.source == "grid" and p.tokens.speaker == "s1"
    assert dict(p.tokens.words)["j"] == "j"


def test_minimal_defaults(tmp_path):
    p = load_protocol(_write(tmp_path, MINIMAL))
    assert p.repetitions == 1 and p.randomisation == "full"
    assert p.practice_trials == 0 and p.break_every == 0
    assert p.noise.type == "speech_shaped" and p.noise.snr_reference == "active_level"
    assert p.output.width % 2 == 0
    assert p.resolve_path("clips") == tmp_path / "clips"
    assert p.resolve_path("/abs/x") == Path("/abs/x")
    assert not p.needs_model and not p.needs_head


def test_data_path(tmp_path, monkeypatch):
    monkeypatch.setenv("AVHEAD_DATA", str(tmp_path))
    p = load_protocol(_write(tmp_path, MINIMAL))
    assert p.resolve_path("data:grid/s1") == tmp_path.resolve() / "grid" / "s1"


def test_head_drive(tmp_path):
    text = MINIMAL.replace("[tokens]", "[head]\nname = 'h'\ndrive = 'blendshapes'\n[tokens]", 1)
    assert load_protocol(_write(tmp_path, text)).head.drive == "blendshapes"
    assert load_protocol(_write(tmp_path, MINIMAL)).head.drive == ""  # the calibration's


def test_list_grid_near_square():
    text = MINIMAL.replace('["b", "d"]', '["a", "b", "c", "d", "e"]')
    grid = parse_protocol(text).response.grid()
    assert grid == [["a", "b", "c"], ["d", "e"]]


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("snrs_db = [-10]", "snr_db = [-10]", r"unknown key 'snr_db'.*did you mean 'snrs_db'"),
        ("seed = 1", 'seed = "one"', r"seed must be an integer, got string 'one'"),
        ("snrs_db = [-10]", "snrs_db = [-45]", r"snrs_db must be within \[-40, 40\] dB, got -45"),
        ("snrs_db = [-10]", "snrs_db = [41.5]", r"within \[-40, 40\] dB, got 41.5"),
        ("snrs_db = [-10]", "snrs_db = []", r"at least one SNR"),
        ("snrs_db = [-10]", "snrs_db = [-10, -10]", r"SNR twice"),
        ("snrs_db = [-10]", 'snrs_db = ["-10"]', r"snrs_db must be a list of numbers"),
        ('"natural"]', '"natual"]', r"unknown condition 'natual' \(did you mean 'natural'\?"),
        (
            '"natural"]',
            '"synthetic_audio"]\n[head]\nname = "h"',
            r"condition 'synthetic_audio' needs an AV-HMM: add \[model\] path",
        ),
        ('"natural"]', '"synthetic_true"]', r"condition 'synthetic_true' needs a head"),
        ('name = "mini"', "", r"missing required key name"),
        ('name = "mini"', 'name = "my test"', r"name must be a non-empty ASCII name"),
        ('source = "folder"', 'source = "gird"', r"tokens.source must be one of grid, folder.*"),
        ('labels = ["b", "d"]', 'labels = ["b", "b"]', r"response.labels lists an entry twice"),
        ('labels = ["b", "d"]', 'labels = ["ʃa"]', r"entry 'ʃa' must be a non-empty ASCII id"),
        ('labels = ["b", "d"]', 'rows = ["b"]', r"needs both rows and columns"),
        ('labels = ["b", "d"]', 'labels = ["b"]\nrows = ["b"]', r"both labels and rows"),
        ('labels = ["b", "d"]', 'labels = ["b"]\ndisplay = { x = "X" }', r"display has key 'x'"),
        ('path = "clips"', 'path = "c"\nmargin_before_s = -1', r"margin_before_s must be >= 0"),
        ('path = "clips"', "", r"missing required key tokens.path"),
        ('path = "clips"', 'path = "c"\nlabelling = "csv"', r'labelling = "csv" needs tokens.csv'),
        ('path = "clips"', 'path = "c"\npattern = "(x"', r"tokens.pattern is not a valid regular"),
        ('path = "clips"', 'path = "c"\npattern = "x"', r"named group \(\?P<label>"),
        ("seed = 1", "seed = 1\nversion = 2", r"version must be 1"),
        ("seed = 1", "seed = 1\nrandomisation = 'blocked'", r"randomisation must be one of"),
        ("[tokens]", "[output]\nwidth = 321\n[tokens]", r"output.width must be even"),
        ("[tokens]", "[output]\nbackground = [1, 2]\n[tokens]", r"output.background must be"),
        ("[tokens]", "[noise]\ntype = 'pink'\n[tokens]", r"noise.type must be one of"),
        ("[tokens]", "[noise]\nlevel_dbfs = 3\n[tokens]", r"noise.level_dbfs must be <= 0"),
        ("[tokens]", "[noise]\nlead = 1\n[tokens]", r"unknown key 'lead'.*'lead_s'"),
        ("seed = 1", "seed = 1\nnoise = 3", r"noise must be a table, got integer"),
        ("[tokens]", "[audio_only]\nshow = 'still_head'\n[tokens]", r"show = \"still_head\""),
        ("[tokens]", "[practice]\ntrials = 2\ncondition = 'synthetic_true'\n[tokens]", r"not one"),
        ("[tokens]", "[[participant_fields]]\nname = 'x'\nkind = 'choice'\n[tokens]", "no choi"),
        ("[tokens]", "[tokenz]", r"unknown key 'tokenz' in the top level.*'tokens'"),
        ("[tokens]", "[head]\nname = 'h'\ndrive = 'morph'\n[tokens]", r"head.drive must be one of"),
    ],
)
def test_bad_protocols(tmp_path, old, new, match):
    assert old in MINIMAL
    path = _write(tmp_path, MINIMAL.replace(old, new, 1))
    with pytest.raises(ProtocolError, match=match) as info:
        load_protocol(path)
    assert str(path) in str(info.value)


def test_several_problems_listed(tmp_path):
    text = MINIMAL.replace("seed = 1", 'seed = "x"\nrepetitions = 0')
    with pytest.raises(ProtocolError, match=r"2 problems: \(1\) seed.*\(2\) repetitions"):
        load_protocol(_write(tmp_path, text))


def test_not_toml_and_missing(tmp_path):
    with pytest.raises(ProtocolError, match=r"not valid TOML"):
        load_protocol(_write(tmp_path, "name = "))
    with pytest.raises(ProtocolError, match=r"does not exist"):
        load_protocol(tmp_path / "nope.toml")
    bad = tmp_path / "latin.toml"
    bad.write_bytes(b'name = "\xe9"')
    with pytest.raises(ProtocolError, match=r"not UTF-8"):
        load_protocol(bad)


def test_head_texture_is_read_and_part_of_the_head_fingerprint(tmp_path):
    from perceptual._synthesis import head_fingerprint
    from perceptual.errors import StimulusError
    from tests.perceptual.experiment_helpers import protocol_text

    head = tmp_path / "head.obj"
    head.write_text("v 0 0 0\n")
    text = protocol_text().replace(
        '[head]\nname = "lee-perry-smith"', f'[head]\nname = "{head}"\ntexture = "skin.jpg"'
    )
    path = tmp_path / "p.toml"
    path.write_text(text)
    protocol = load_protocol(path)
    assert protocol.head.texture == "skin.jpg"
    with pytest.raises(StimulusError, match=r"head texture .*skin.jpg does not exist"):
        head_fingerprint(protocol, str(head))
    (tmp_path / "skin.jpg").write_bytes(b"one")
    first = head_fingerprint(protocol, str(head))
    (tmp_path / "skin.jpg").write_bytes(b"two")
    assert head_fingerprint(protocol, str(head)) != first  # a new texture: new clips
    bad = text.replace('texture = "skin.jpg"', "texture = 3")
    with pytest.raises(ProtocolError, match="texture"):
        parse_protocol(bad, path=path)
