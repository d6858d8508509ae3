"""The rl-zoo3 commands of the SB3 and rl-zoo3 page run as written: tiny budgets, subprocesses."""

from __future__ import annotations

import csv
import math
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGE = (ROOT / "docs" / "sb3-zoo.md").read_text(encoding="utf-8")
COMMANDS = [
    shlex.split(line)
    for block in re.findall(r"```console\n(.*?)```", PAGE, flags=re.S)
    if "rl_zoo3.train" in block
    for line in block.splitlines()
    if line.strip()
]

pytestmark = pytest.mark.slow


def _command(prefix: list[str]) -> list[str]:
    matches = [c for c in COMMANDS if c[: len(prefix)] == prefix]
    assert len(matches) == 1, (prefix, COMMANDS)
    return list(matches[0])


def _set(cmd: list[str], flag: str, value: str) -> list[str]:
    i = cmd.index(flag)
    return [*cmd[: i + 1], value, *cmd[i + 2 :]]


def _run(cmd: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    full_env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg", **env)
    if cmd[0] == "obsgym":  # the console script of this checkout's train package
        cmd = ["python", "-m", "train", *cmd[1:]]
    cmd = [sys.executable if cmd[0] == "python" else cmd[0], *cmd[1:]]
    return subprocess.run(cmd, cwd=cwd, env=full_env, capture_output=True, text=True, timeout=900)


@pytest.fixture
def checkout(tmp_path: Path) -> Path:
    """A working directory where ``train/hyperparams/ppo.yml`` resolves as in this checkout."""
    (tmp_path / "train").symlink_to(ROOT / "train", target_is_directory=True)
    return tmp_path


def test_readme_zoo_training_mse_callback_and_plot(checkout: Path) -> None:
    cmd = _set(_command(["python", "-m", "rl_zoo3.train"]), "-n", "256")
    assert "--gym-packages" in cmd and cmd[cmd.index("--gym-packages") + 1] == "obsgym"
    history = checkout / "mse"
    callback = (
        "[{'train.sb3.zoo_callback.ZooMSEEvalCallback': "
        f"{{'eval_freq': 256, 'n_eval_episodes': 4, 'verbose': 1, 'log_path': '{history}'}}}}]"
    )
    extra = ["--seed", "0", "--device", "cpu", "--hyperparams", f"callback:{callback}"]
    out = _run([*cmd, *extra], checkout)
    assert out.returncode == 0, out.stderr[-3000:]
    run = checkout / "logs" / "ppo" / "obsgym-LTIGain-v0_1"
    assert (run / "obsgym-LTIGain-v0.zip").is_file()
    assert (run / "obsgym-LTIGain-v0" / "config.yml").is_file()
    # The MSE callback ran inside zoo's training: printed, and its history written.
    assert re.search(r"eval at \d+ steps: [+-]\d+\.\d+ dB", out.stdout), out.stdout[-2000:]
    with open(history / "eval_history.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert rows and all(math.isfinite(float(r["mse_db"])) for r in rows)
    assert rows[0]["n_episodes"] == "4"
    assert (history / "best_mse_model.pt").is_file()

    # obsgym evaluates zoo's run folder as it stands (weights only, no unpickling).
    evaluate = _command(["obsgym", "evaluate", "--model"])
    out = _run([*evaluate, "--episodes", "2"], checkout)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "ppo (zoo obsgym-LTIGain-v0_1) obsgym/LTIGain-v0: MSE" in out.stdout

    # zoo's plot script finds the run by its folder name, obsgym-<Id>.
    plot = _command(["python", "-m", "rl_zoo3.plots.plot_train"])
    assert plot[plot.index("--env") + 1] == "obsgym-LTIGain-v0"
    script = (
        "import runpy, sys\n"
        "import matplotlib.pyplot as plt\n"
        f"sys.argv = {['plot_train', *plot[3:], '-w', '1']!r}\n"
        "runpy.run_module('rl_zoo3.plots.plot_train', run_name='__main__')\n"
        "lines = plt.gca().get_lines()\n"
        "print('curves', len(lines), 'points', sum(len(l.get_xdata()) for l in lines))\n"
    )
    out = _run(["python", "-c", script], checkout)
    assert out.returncode == 0, out.stderr[-3000:]
    curves, points = map(int, re.search(r"curves (\d+) points (\d+)", out.stdout).groups())
    assert curves == 1 and points >= 4  # 4 envs x 2 episodes of 200 steps in 2048 steps


def test_readme_zoo_optimize_uses_obsgym_space(checkout: Path) -> None:
    cmd = _command(["python", "-m", "train.sb3.optuna_space"])
    cmd = _set(_set(cmd, "-n", "256"), "--n-trials", "1")
    extra = ["--n-evaluations", "1", "--eval-episodes", "1", "--sampler", "random"]
    extra += ["--pruner", "none", "--n-startup-trials", "0", "--seed", "0", "--device", "cpu"]
    out = _run([*cmd, *extra], checkout)
    assert out.returncode == 0, out.stderr[-3000:]
    text = out.stdout + out.stderr
    assert "Trial 0 finished" in text
    assert "log_std_init" in text and "one_minus_gamma" not in text


def test_zoo_checkout_clash_and_its_workaround(checkout: Path) -> None:
    """A root train.py (as in a zoo git checkout) shadows obsgym's train package; -P avoids it."""
    (checkout / "train").unlink()
    (checkout / "train.py").write_text("from rl_zoo3.train import train\ntrain()\n")
    conf = str(ROOT / "train" / "hyperparams" / "ppo.yml")
    cmd = _set(_command(["python", "-m", "rl_zoo3.train"]), "-n", "64")
    cmd = _set(_set(cmd, "--env", "obsgym/MultirateGain-v0"), "--conf-file", conf)
    shadowed = _run(cmd, checkout)
    assert shadowed.returncode != 0
    assert "'train' is not a package" in shadowed.stderr
    fixed = _run([cmd[0], "-P", *cmd[1:], "--device", "cpu"], checkout)
    assert fixed.returncode == 0, fixed.stderr[-3000:]
    assert (checkout / "logs" / "ppo" / "obsgym-MultirateGain-v0_1").is_dir()
