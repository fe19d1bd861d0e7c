"""The public API is documented in numpydoc: every public function and class (``__all__`` of a
public module) has a summary, its parameters and, for functions that return, a Returns section.

``make docs`` builds the reference from these docstrings (docs/api).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import pytest

numpydoc_validate = pytest.importorskip("numpydoc.validate", reason="numpydoc is not installed")

#: GL08 no docstring, SS01 no summary, PR01 a parameter not documented, PR02 a documented
#: parameter that does not exist, RT01 no Returns section.
CHECKS = {"GL08", "SS01", "PR01", "PR02", "RT01"}


def _public_objects():
    for package in ("avhead", "perceptual", "analysis"):
        root = importlib.import_module(package)
        for info in pkgutil.walk_packages(root.__path__, package + "."):
            parts = info.name.split(".")
            if any(p.startswith("_") for p in parts[1:]) or "cli" in parts or "gui" in parts:
                continue
            module = importlib.import_module(info.name)
            for name in getattr(module, "__all__", ()):
                obj = getattr(module, name, None)
                if (inspect.isfunction(obj) or inspect.isclass(obj)) and (
                    obj.__module__ == info.name
                ):
                    yield f"{info.name}.{name}"


PUBLIC = sorted(set(_public_objects()))


def test_the_public_api_is_found():
    assert len(PUBLIC) > 300
    assert (
        "avhead.conversion.Conversion" in PUBLIC and "analysis.report.analyse_responses" in PUBLIC
    )


@pytest.mark.parametrize("name", PUBLIC)
def test_numpydoc_sections(name):
    errors = [f"{c}: {m}" for c, m in numpydoc_validate.validate(name)["errors"] if c in CHECKS]
    assert errors == [], name
