"""What one package takes from another is public: no ``_private`` module or name crosses.

Every ``import`` and ``from ... import`` statement of ``obsgym``, ``baselines`` and
``train`` (module level or inside functions) is read with :mod:`ast`; one that names
another of the three packages may not go through a module, or import a name, whose
name starts with an underscore.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
PACKAGES = ("obsgym", "baselines", "train")


def private_crossings(source: str, package: str) -> list[str]:
    """The imports in ``source`` (a module of ``package``) of another package's private parts."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            targets = [(alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            targets = [(node.module, alias.name) for alias in node.names]
        else:
            continue
        for module, name in targets:
            parts = module.split(".")
            if parts[0] not in PACKAGES or parts[0] == package:
                continue
            private = [part for part in parts if part.startswith("_")]
            if name is not None and name.startswith("_"):
                private.append(name)
            if private:
                what = module if name is None else f"{module} import {name}"
                found.append(f"line {node.lineno}: {what}")
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_no_private_module_or_name_is_imported_across_packages(package: str) -> None:
    crossings = {
        str(path.relative_to(ROOT)): found
        for path in sorted((ROOT / package).rglob("*.py"))
        if (found := private_crossings(path.read_text(encoding="utf-8"), package))
    }
    assert crossings == {}


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from baselines._validation import as_positive_int", 1),
        ("import obsgym.envs._core as core", 1),
        ("def f():\n    from obsgym.envs.vector import _helper", 1),
        ("from baselines.validation import as_positive_int", 0),
        ("from obsgym.envs import EstimateCore", 0),
        ("from train._private import x", 0),  # the package's own private module
        ("from ._core import x", 0),  # relative: always the package's own
    ],
)
def test_the_scan_finds_private_crossings(source: str, expected: int) -> None:
    """The scan can fail: it flags planted private imports, and only those."""
    assert len(private_crossings(source, "train")) == expected
