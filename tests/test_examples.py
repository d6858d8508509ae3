"""The scripts of ``examples/`` run as documented, each with a tiny budget.

Each example's ``main(argv)`` is run in-process with small budget arguments, except the
sweep, which starts its own Ray and runs in a subprocess. The checks are on what each
script computes, against values computed here independently where one exists.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_tested_and_documented() -> None:
    scripts = sorted(p.stem for p in EXAMPLES.glob("*.py"))
    tested = sorted(
        {"gym_loop", "sb3_ppo", "own_plant", "score_estimator", "supervised_gru", "sweep_two_seeds"}
    )
    assert scripts == tested
    page = (ROOT / "docs" / "examples.md").read_text(encoding="utf-8")
    for name in scripts:
        assert f"examples/{name}.py" in page, name


def test_gym_loop_earns_about_minus_one(capsys: pytest.CaptureFixture[str]) -> None:
    mean = _load("gym_loop").main(["--episodes", "3"])
    assert -1.5 < mean < -0.6  # the Kalman filter's -1 on average, 3 episodes of 200 steps
    assert "mean reward per step" in capsys.readouterr().out


def test_sb3_ppo_trains_and_is_scored() -> None:
    table = _load("sb3_ppo").main(["--timesteps", "1024", "--episodes", "3"])
    assert table.rows[0].name == "ppo" and table.rows[0].kind == "yours"
    assert {"kalman", "kalman_ss", "luenberger", "hinf"} <= {r.name for r in table.rows}


def test_own_plant_reference_matches_the_time_varying_kalman_row() -> None:
    scores = _load("own_plant").main(["--episodes", "4"])
    # The env's reference on this plant is the time-varying Kalman filter: its own row is
    # scored against its own mse_ref, so its dB is the sampling error around 0.
    assert set(scores) == {"kalman", "kalman_periodic", "multirate_lmi"}
    assert abs(scores["kalman"]) < 1.5
    assert scores["kalman_periodic"] >= scores["kalman"] - 0.2


def test_score_estimator_api_and_cli(tmp_path: Path) -> None:
    module = _load("score_estimator")
    table = module.main(["--episodes", "4", "--out", str(tmp_path)])
    assert (tmp_path / "score.csv").is_file() and (tmp_path / "score.json").is_file()
    # Cross-check the batched filter against the same gain run by baselines.GainObserver.
    from baselines import GainObserver
    from obsgym import datasets

    est = module.AlphaBeta
    data = datasets.episodes("obsgym/LTIEstimate-v0", seed=10_000, n_episodes=4)
    ref = GainObserver(est.A, est.B, est.C, K=est.K, x0=est.x0).filter(data.y, data.u, data.mask)
    np.testing.assert_allclose(est.filter(data.y, data.u, data.mask), ref, atol=1e-10)
    ratios = ((data.x - ref) ** 2).sum(axis=(1, 2)) / data.mse_ref.sum(axis=1)
    np.testing.assert_allclose(table.row("alpha_beta").ratios, ratios, rtol=1e-9)


def test_supervised_gru_learns(capsys: pytest.CaptureFixture[str]) -> None:
    table = _load("supervised_gru").main(["--epochs", "40", "--episodes", "4"])
    out = capsys.readouterr().out
    losses = [
        float(line.split("loss ")[1].split()[0]) for line in out.splitlines() if "loss" in line
    ]
    assert losses[-1] < losses[0]
    assert table.row("gru").kind == "yours"


@pytest.mark.slow
def test_two_seed_sweep(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "sweep_two_seeds.py"),
            "--timesteps",
            "256",
            "--runs-dir",
            str(tmp_path / "runs"),
            "--episodes",
            "4",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = (tmp_path / "runs" / "report" / "report.md").read_text(encoding="utf-8")
    runs = sorted((tmp_path / "runs").glob("*/ppo_*"))
    assert len(runs) == 2, runs
    for run in runs:
        assert run.name in report
