"""Training smoke tests through the command line (tiny budgets), reload, report, the main job."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from train.config import VALIDATION_SEED
from train.evaluation.evaluate import find_runs, load_run
from train.names import MSE_CALLBACK
from train.sb3.rollout import rollout, summarize

ROOT = Path(__file__).resolve().parents[2]


def _mse(eval_freq: int) -> str:
    """The ``--hyperparams`` item of the MSE callback: every ``eval_freq`` steps, 3 episodes."""
    return f"callback={{{MSE_CALLBACK}: {{eval_freq: {eval_freq}, n_eval_episodes: 3}}}}"


#: algo -> (env id, command-line overrides) with budgets of a few hundred steps.
SMOKE = {
    "ppo": (
        "obsgym/LTIGain-v0",
        [
            "--timesteps",
            "256",
            "--hyperparams",
            "n_envs=2",
            "n_steps=64",
            "batch_size=64",
            "n_epochs=2",
            _mse(128),
            "env_wrapper=[train.sb3.gym_wrappers.InnovationLogWrapper]",
            "--env-kwargs",
            "history=2",
        ],
    ),
    "sac": (
        "obsgym/LTIEstimate-v0",
        [
            "--timesteps",
            "200",
            "--hyperparams",
            "learning_starts=100",
            "batch_size=32",
            _mse(100),
            "normalize={norm_obs: true, norm_reward: true}",
            "--env-kwargs",
            "history=2",
        ],
    ),
    "td3": (
        "obsgym/LTIEstimate-v0",
        [
            "--timesteps",
            "200",
            "--hyperparams",
            "learning_starts=100",
            "batch_size=32",
            _mse(100),
            "action_noise={type: normal, std: 0.1}",
        ],
    ),
    "recurrent-ppo": (
        "obsgym/MultirateGain-v0",
        [
            "--timesteps",
            "128",
            "--hyperparams",
            "n_envs=2",
            "n_steps=32",
            "batch_size=32",
            "n_epochs=1",
            _mse(64),
            "normalize={norm_obs: false, norm_reward: true}",
            "env_wrapper=[{train.sb3.gym_wrappers.RewardTransformWrapper: "
            "{kind: clip, value: 100}}]",
        ],
    ),
}


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    return proc


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    for algo, (env_id, extra) in SMOKE.items():
        _cli(
            "train",
            "--algo",
            algo,
            "--env",
            env_id,
            "--seed",
            "3",
            "--runs-dir",
            str(root),
            "--no-progress",
            *extra,
        )
    return root


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(SMOKE))
def test_train_writes_a_complete_run_folder(runs_dir, algo):
    env_id, _ = SMOKE[algo]
    (run_dir,) = sorted((runs_dir / env_id.replace("/", "_")).glob(f"{algo}_3_*"))
    for name in (
        "model.pt",
        "best_model.pt",
        "config.yml",
        "eval_history.csv",
        "eval_history.json",
        "result.json",
    ):
        assert (run_dir / name).is_file(), name
    assert list((run_dir / "tb").rglob("events.out.tfevents.*")), "no TensorBoard log"
    assert (run_dir / "vecnormalize.npz").is_file() == (algo in ("sac", "recurrent-ppo"))
    assert not list(run_dir.glob("*.zip")) and not list(run_dir.glob("*.pkl")), "a pickle file"
    assert not list(run_dir.glob("*.tmp")), "a temporary file left behind"
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    assert config["algo"] == algo and config["env_id"] == env_id and config["seed"] == 3
    assert config["torch_threads"] == 1 and config["validate_distributions"] is False
    assert config["hyperparams"]["n_timesteps"] == config["n_timesteps"]
    history = json.loads((run_dir / "eval_history.json").read_text())
    with open(run_dir / "eval_history.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(history) >= 2
    assert {"timesteps", "mse_db", "ci_low_db", "ci_high_db"} <= set(rows[0])
    assert [h["timesteps"] for h in history] == sorted(h["timesteps"] for h in history)


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(SMOKE))
def test_saved_model_reloads_and_evaluates_identically(runs_dir, algo):
    env_id, _ = SMOKE[algo]
    (run_dir,) = sorted((runs_dir / env_id.replace("/", "_")).glob(f"{algo}_3_*"))
    run = load_run(run_dir)
    final = run.result["final_validation"]  # evaluated by the trainer with the in-memory model
    r = rollout(
        run.load_model(),
        run.env_id,
        final["n_episodes"],
        VALIDATION_SEED,
        run.env_kwargs,
        normalizer=run.normalizer(),
        policy_io=run.config.hyperparams,
    )
    s = summarize(r)
    assert (
        s["mse_db"] == pytest.approx(final["mse_db"], abs=1e-9)
        if s["diverged"] == 0
        else final["mse_db"] == "inf"
    )
    assert s["mean_return"] == pytest.approx(final["mean_return"], rel=1e-9)


@pytest.mark.slow
def test_evaluate_and_report_over_the_trained_models(runs_dir, tmp_path):
    (ppo_dir,) = sorted((runs_dir / "obsgym_LTIGain-v0").glob("ppo_3_*"))
    out = _cli(
        "evaluate", "--model", str(ppo_dir), "--episodes", "3", "--json", str(tmp_path / "e.json")
    ).stdout
    assert "obsgym/LTIGain-v0: MSE" in out and "95% CI" in out
    assert json.loads((tmp_path / "e.json").read_text())[0]["n_episodes"] == 3

    report_dir = tmp_path / "report"
    _cli(
        "report",
        "--runs-dir",
        str(runs_dir),
        "--episodes",
        "3",
        "--out",
        str(report_dir),
        "--no-progress",
    )
    text = (report_dir / "report.md").read_text()
    runs = find_runs(runs_dir)
    assert len(runs) == len(SMOKE)
    for run in runs:
        assert run.label in text
    for env_id in {e for e, _ in SMOKE.values()}:
        assert f"## {env_id}" in text
        for kind in ("episode", "error", "mse_db"):
            assert (report_dir / f"{env_id.replace('/', '_')}_{kind}.png").stat().st_size > 1000
    with open(report_dir / "results.csv") as fh:
        results = list(csv.DictReader(fh))
    estimators = {(r["env_id"], r["estimator"]) for r in results}
    assert ("obsgym/MultirateGain-v0", "kalman_periodic") in estimators
    assert ("obsgym/LTIEstimate-v0", "hinf") in estimators
    assert sum(r["kind"] == "agent" for r in results) == len(SMOKE)
    estimator_rows = [r for r in results if r["kind"] != "group"]  # groups: across seeds
    assert sum(r["kind"] == "group" for r in results) == len(SMOKE)  # one seed each
    with open(report_dir / "episodes.csv") as fh:
        assert sum(1 for _ in fh) == 1 + 3 * len(estimator_rows)
    assert json.loads((report_dir / "results.json").read_text())["meta"]["seeds"] == [10000, 10002]


@pytest.mark.slow
def test_main_job_quick_report_with_a_tiny_budget(tmp_path):
    out = tmp_path / "quick"
    _cli(
        "report",
        "--quick",
        "--timesteps",
        "256",
        "--episodes",
        "3",
        "--out",
        str(out),
        "--no-progress",
    )
    text = (out / "report.md").read_text()
    assert "## obsgym/LTIGain-v0" in text and "## obsgym/LTIEstimate-v0" in text
    (run,) = find_runs(out / "runs")
    assert run.algo == "ppo" and run.env_id == "obsgym/LTIGain-v0" and run.label in text
