"""The floors of the distribution: avhead < perceptual < analysis, and no import circles.

avhead must not name perceptual or analysis in any form (imports, ``importlib`` strings, entry
points it reads by name); perceptual must not name analysis. Within each package, the modules'
imports (top-level and deferred ones inside functions alike) form no cycle.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# An import statement, or a module path in a string ("perceptual.cli.x", 'analysis.report').
_NAMES = {
    pkg: re.compile(
        rf"^\s*(?:import|from)\s+{pkg}\b|[\"']{pkg}(?:\.[A-Za-z_][A-Za-z_0-9]*)+[\"']|"
        rf"import_module\(\s*[\"']{pkg}\b",
        re.M,
    )
    for pkg in ("perceptual", "analysis")
}


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _offenders(package: str, upper: str) -> list[str]:
    return [
        f"{path.relative_to(ROOT)}:{text[: m.start()].count(chr(10)) + 1}: {m.group(0).strip()}"
        for path in _sources(package)
        for text in [path.read_text(encoding="utf-8")]
        for m in _NAMES[upper].finditer(text)
    ]


@pytest.mark.parametrize(
    ("package", "upper"),
    [("avhead", "perceptual"), ("avhead", "analysis"), ("perceptual", "analysis")],
)
def test_a_lower_package_never_names_an_upper_one(package, upper):
    assert _offenders(package, upper) == []


def test_the_check_itself_sees_imports_and_strings(tmp_path, monkeypatch):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "a.py").write_text(
        "import os\nfrom analysis.report import x\n"
        "def f():\n    import importlib\n    importlib.import_module('analysis.cli.y')\n"
        'COMMANDS = (("report", "analysis.cli.report"),)\n'
        "'''prose about the analysis package is fine'''\n"
    )
    monkeypatch.setattr(f"{__name__}.ROOT", tmp_path)
    found = _offenders("pkg", "analysis")
    assert len(found) == 3, found


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph(package: str) -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in _sources(package)}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                continue
            for target in targets:
                # A module may import its own parent package (``from avhead.hmm import X``).
                if target in modules and target != name and not name.startswith(target + "."):
                    graph[name].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    import networkx as nx

    return [
        sorted(c) for c in nx.simple_cycles(nx.DiGraph([(a, b) for a in graph for b in graph[a]]))
    ]


@pytest.mark.parametrize("package", ["avhead", "perceptual", "analysis"])
def test_no_import_circles(package):
    assert _cycles(_import_graph(package)) == []


def test_the_cycle_finder_finds_one():
    assert _cycles({"p.a": {"p.b"}, "p.b": {"p.a"}, "p.c": set()}) == [["p.a", "p.b"]]


def test_every_condition_of_the_protocol_has_a_frame_generator():
    # stimulus_plan trusts CONDITIONS instead of importing perceptual.conditions (no circle).
    from perceptual.conditions import CONDITION_FRAMES
    from perceptual.protocol import CONDITIONS

    assert set(CONDITION_FRAMES) == set(CONDITIONS)
