"""Every public function and class documents each of its parameters (python-control style)."""

from __future__ import annotations

import importlib
import inspect

import pytest

MODULES = (
    "baselines.observability",
    "baselines.luenberger",
    "baselines.kalman_designs",
    "baselines.kalman_filters",
    "baselines.robust",
    "baselines.metrics",
    "baselines.hinf",
    "baselines.multirate",
    "baselines.mcv",
    "obsgym.plants",
    "obsgym.presets",
    "obsgym.sensing",
    "obsgym.draws",
    "obsgym.noise",
    "obsgym.outliers",
    "obsgym.excitation",
    "obsgym.scenarios",
    "obsgym.reference",
)


def _public_callables():
    for name in MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError:
            continue
        for attr in getattr(module, "__all__", ()):
            obj = getattr(module, attr)
            if getattr(obj, "__module__", None) != name:
                continue
            if inspect.isclass(obj) or inspect.isfunction(obj):
                yield f"{name}.{attr}", obj


def _undocumented(obj) -> list[str]:
    target = obj.__init__ if inspect.isclass(obj) else obj
    try:
        params = inspect.signature(target).parameters
    except (TypeError, ValueError):
        return []
    doc = (inspect.getdoc(obj) or "") + (inspect.getdoc(target) if inspect.isclass(obj) else "")
    missing = []
    for pname, param in params.items():
        if pname in ("self", "cls") or param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
            continue
        if pname.startswith("_"):
            continue
        if pname not in doc:
            missing.append(pname)
    return missing


@pytest.mark.parametrize(
    ("qualname", "obj"), list(_public_callables()), ids=lambda v: v if isinstance(v, str) else ""
)
def test_parameters_are_documented(qualname: str, obj) -> None:
    assert inspect.getdoc(obj), f"{qualname} has no docstring"
    assert _undocumented(obj) == [], f"{qualname} does not document {_undocumented(obj)}"
