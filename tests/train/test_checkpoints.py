"""Checkpoints that survive ``kill -9``: a run killed at any moment and resumed (even a resume
killed in its turn) ends with the weights and the history of the uninterrupted run.

Each test trains a tiny run uninterrupted (in this process), then the same run in a
subprocess that writes its training state at every boundary (``--checkpoint-every 0``)
and is killed with SIGKILL once a state past step 0 is on disk; ``--resume`` then
finishes it. Writing the states is part of what is compared: the reference writes
none (its interval is the default five minutes).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from train import cli
from train.names import MSE_CALLBACK
from train.runs.checkpoint import STATE_FILE
from train.runs.files import load_state

ROOT = Path(__file__).resolve().parents[2]

_PPO = [
    "--algo", "ppo", "--env", "obsgym/LTIGain-v0", "--timesteps", "2048",
    "--env-kwargs", "history=2", "--hyperparams", "n_envs=2", "n_steps=32", "batch_size=32",
    "n_epochs=2", "learning_rate=lin_0.001", "normalize={norm_obs: true, norm_reward: true}",
    f"callback={{{MSE_CALLBACK}: {{n_eval_episodes: 2, eval_freq: 128}}}}",
]  # fmt: skip
_SUPERVISED = [
    "--env", "obsgym/LTIEstimate-v0", "--timesteps", "8000", "--env-kwargs", "horizon=50",
    "--hyperparams", "n_train_episodes=8", "batch_size=2", "n_eval_episodes=4",
    "eval_freq=1000", "patience=0", "lr_schedule=cosine",
]  # fmt: skip
_ARCH = {"gru": ["hidden_size=4"], "kalmannet": ["in_mult=1", "out_mult=1"]}


def _argv(args: list[str], runs_dir: Path, *extra: str) -> list[str]:
    return ["train", *args, "--runs-dir", str(runs_dir), "--no-progress", *extra]


def _weights(run_dir: Path) -> dict[str, dict]:
    """Every weights file of a run (the training state aside), as loaded tensors."""
    return {p.name: load_state(p) for p in sorted(run_dir.glob("*.pt")) if p.name != STATE_FILE}


def _same(a: object, b: object) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return a.dtype == b.dtype and torch.equal(a, b)
    return a == b


def _without(row: dict, keys: tuple[str, ...]) -> dict:
    return {k: v for k, v in row.items() if k not in keys}


def _history(run_dir: Path) -> list[tuple[int, float]]:
    rows = json.loads((run_dir / "eval_history.json").read_text())
    return [(row["timesteps"], row["mse_db"]) for row in rows]


def _steps_saved(run_dir: Path) -> int:
    """The steps of the training state on disk (0 if none is there yet)."""
    try:
        state = load_state(run_dir / STATE_FILE)
    except Exception:  # not written yet, or being replaced this instant
        return 0
    if "model" in state:  # SB3
        return int(state["model"]["num_timesteps"])
    return int(state["progress"]["steps"])


def _history_past_state(run_dir: Path) -> bool:
    """The history on disk holds rows past the training state: a kill now leaves them stale."""
    try:
        rows = json.loads((run_dir / "eval_history.json").read_text())
    except (OSError, ValueError):
        return False
    return bool(rows) and rows[-1]["timesteps"] > _steps_saved(run_dir) + 256


def _kill_when(argv: list[str], runs_root: Path, run_dir: Path | None, ready) -> Path:
    """Start ``obsgym <argv>``; SIGKILL it once ``ready(run_dir)`` holds."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "train", *argv],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if run_dir is None:
                found = [p.parent for p in runs_root.rglob("config.yml")]
                run_dir = found[0] if found else None
            if run_dir is not None and ready(run_dir):
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.02)
    finally:
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL, f"not killed in training: {err[-2000:]}"
    assert run_dir is not None
    result = run_dir / "result.json"
    assert not result.is_file() or json.loads(result.read_text())["status"] != "complete"
    return run_dir


def _check_kill_and_resume(args: list[str], tmp_path: Path, past: int, again: bool) -> None:
    """Kill a run once its state is past ``past`` steps; ``again``: kill its resume too."""
    assert cli.main(_argv(args, tmp_path / "reference")) == 0
    (reference,) = (p.parent for p in (tmp_path / "reference").rglob("config.yml"))

    runs = tmp_path / "killed"
    argv = _argv(args, runs, "--checkpoint-every", "0")
    run_dir = _kill_when(argv, runs, None, lambda run: _steps_saved(run) > past)
    if again:  # a resume that writes no state, killed once its history is past the state's
        resume = ["train", "--resume", str(run_dir), "--no-progress", "--checkpoint-every", "300"]
        _kill_when(resume, runs, run_dir, _history_past_state)
    assert cli.main(["train", "--resume", str(run_dir), "--no-progress"]) == 0

    result = json.loads((run_dir / "result.json").read_text())
    expected = json.loads((reference / "result.json").read_text())
    # the killed resume wrote no state: the count is that of the state resumed from, plus one
    assert result["status"] == "complete" and result["resumes"] == 1
    assert result["timesteps"] == expected["timesteps"]
    timing = ("wall_time_s",)
    assert _without(result["final_validation"], timing) == _without(
        expected["final_validation"], timing
    )
    assert _history(run_dir) == _history(reference)  # no row twice, none missing
    mine, theirs = _weights(run_dir), _weights(reference)
    assert mine.keys() == theirs.keys() and "model.pt" in mine
    assert all(_same(mine[name], theirs[name]) for name in mine)
    assert not (run_dir / STATE_FILE).exists()


@pytest.mark.slow
def test_ppo_killed_twice_resumes_to_the_weights_and_history_of_the_uninterrupted_run(tmp_path):
    _check_kill_and_resume(_PPO, tmp_path, past=200, again=True)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["gru", "kalmannet"])
def test_a_supervised_run_killed_resumes_to_the_weights_of_the_uninterrupted_run(tmp_path, algo):
    args = ["--algo", algo, *_SUPERVISED, *_ARCH[algo]]
    _check_kill_and_resume(args, tmp_path, past=2500, again=False)


def test_writing_the_state_does_not_change_the_weights(tmp_path):
    """A state at every boundary (in this process) against none: the same weights."""
    budget = ["--timesteps", "1000"]
    args = ["--algo", "gru", *_SUPERVISED, *_ARCH["gru"], *budget]
    assert cli.main(_argv(args, tmp_path / "a", "--checkpoint-every", "0")) == 0
    assert cli.main(_argv(args, tmp_path / "b")) == 0
    (a,) = (p.parent for p in (tmp_path / "a").rglob("config.yml"))
    (b,) = (p.parent for p in (tmp_path / "b").rglob("config.yml"))
    wa, wb = _weights(a), _weights(b)
    assert wa.keys() == wb.keys() == {"best_model.pt", "last_model.pt", "model.pt"}
    assert all(_same(wa[name], wb[name]) for name in wa)


#: What an agent ships with: no training state, no TensorBoard log.
_SHIPPED = ("config.yml", "result.json", "eval_history.csv", "eval_history.json")


@pytest.mark.parametrize(
    "args",
    [
        [*_PPO, "--timesteps", "128"],
        ["--algo", "gru", *_SUPERVISED, *_ARCH["gru"], "--timesteps", "1000"],
    ],
    ids=["ppo", "gru"],
)
def test_a_shipped_agent_loads_without_its_training_state(tmp_path, capsys, args):
    assert cli.main(_argv(args, tmp_path / "runs")) == 0
    (run_dir,) = (p.parent for p in (tmp_path / "runs").rglob("config.yml"))
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    for path in run_dir.iterdir():
        if path.name in _SHIPPED or path.suffix in (".pt", ".npz"):
            (shipped / path.name).write_bytes(path.read_bytes())
    if "ppo" in args:  # the agent's weights hold no optimiser state
        params = load_state(shipped / "model.pt")["params"]
        assert list(params) == ["policy"]
    capsys.readouterr()
    assert cli.main(["evaluate", "--model", str(shipped), "--episodes", "2", "--no-progress"]) == 0
    assert "MSE" in capsys.readouterr().out
