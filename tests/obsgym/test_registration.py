"""Registration stores constants, and importing the packages loads no heavy module.

- Each id's stored horizon and unknowns flag equal what its scenario gives, so the
  table cannot drift from the catalogue.
- A fresh interpreter's ``import obsgym`` loads neither cvxpy nor ``scipy.signal`` (nor
  the envs or the scenario catalogue); ``import baselines`` loads no scipy at all, and
  ``from baselines import KalmanFilter`` no ``scipy.signal``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import baselines
from obsgym import presets
from obsgym.registration import ENV_SPECS
from obsgym.uncertain import UncertainScenario

ROOT = Path(__file__).parents[2]
SPECS = {spec.id: spec for spec in ENV_SPECS}


@pytest.mark.parametrize("env_id", sorted(SPECS))
def test_stored_constants_equal_the_scenario(env_id: str) -> None:
    spec = SPECS[env_id]
    scenario = presets.scenario(spec.scenario)
    assert spec.horizon == scenario.horizon
    assert spec.unknowns == isinstance(scenario, UncertainScenario)
    registered = gym.spec(env_id)
    assert registered.max_episode_steps == scenario.horizon
    assert registered.kwargs.get("require_unknowns", False) == spec.unknowns


def _loaded_after(statement: str, modules: tuple[str, ...]) -> list[str]:
    """Which of ``modules`` a fresh interpreter holds after running ``statement``."""
    report = f"print(json.dumps([m for m in {modules!r} if m in sys.modules]))"
    code = f"import json, sys\n{statement}\n{report}"
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr[-3000:]
    loaded: list[str] = json.loads(done.stdout.splitlines()[-1])
    return loaded


def test_import_obsgym_registers_every_id_and_loads_no_design_and_no_env() -> None:
    heavy = ("cvxpy", "scipy.signal", "scipy.stats", "obsgym.presets", "obsgym.envs")
    statement = (
        "import gymnasium as gym, obsgym\n"
        f"assert sorted(i for i in gym.registry if i.startswith('obsgym/')) == {sorted(SPECS)!r}"
    )
    assert _loaded_after(statement, heavy) == []


def test_import_baselines_loads_no_scipy() -> None:
    assert _loaded_after("import baselines", ("scipy", "cvxpy")) == []
    loaded = _loaded_after("from baselines import KalmanFilter", ("scipy.signal", "cvxpy"))
    assert loaded == []


def test_the_check_sees_what_is_loaded() -> None:
    """The same check reports the heavy module a design does need (it can fail)."""
    assert _loaded_after("import baselines.hinf", ("cvxpy",)) == ["cvxpy"]
    statement = (
        "from baselines import luenberger_gain\n"
        "luenberger_gain([[0.5, 1.0], [0.0, 0.4]], [[1.0, 0.0], [0.0, 1.0]], [0.1, 0.2])"
    )
    assert _loaded_after(statement, ("scipy.signal",)) == ["scipy.signal"]


def test_lazy_exports_resolve_to_their_modules() -> None:
    """Every public name of ``baselines`` is its module's object; ``__all__`` lists them all."""
    from baselines import errors

    lazy = set(baselines._MODULE_OF)
    eager = {name for name in baselines.__all__ if hasattr(errors, name)}
    assert set(baselines.__all__) == lazy | eager and not lazy & eager
    for name, module in baselines._MODULE_OF.items():
        assert getattr(baselines, name) is getattr(sys.modules[module], name), name
    with pytest.raises(AttributeError, match="has no attribute 'Kalman'"):
        _ = baselines.Kalman  # type: ignore[attr-defined]
