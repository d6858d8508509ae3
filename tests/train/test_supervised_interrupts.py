"""Supervised trainings (kalmannet, gru) keep the interrupt promise of the SB3 path.

SIGINT or SIGTERM, sent by the process to itself after a given batch (a real
signal, at a point the test fixes), stops the run after that batch: the state is
saved, ``result.json`` says interrupted, the command exits with status 130 and
one line that names the resume command. ``--resume`` then finishes the run with
exactly the weights of the run that was never interrupted. A second training of
the folder while the first runs is refused; a folder that cannot take the
training state stops the run before training.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from train.errors import RunWriteError
from train.runs.config import resolve_run_config
from train.supervised.runner import load_weights
from train.supervised.train import STATE_FILE, train_run

ROOT = Path(__file__).resolve().parents[2]

#: 16 episodes of 50 steps per epoch in batches of 8 (400 steps a batch), 3 epochs.
HP = {
    "gru": ["hidden_size=4"],
    "kalmannet": ["out_mult=2", "in_mult=2"],
}
COMMON = ["n_train_episodes=16", "batch_size=8", "eval_freq=800", "n_eval_episodes=4"]
BUDGET = 2400


def _argv(algo: str, runs: Path) -> list[str]:
    return [
        "train", "--algo", algo, "--env", "LTIEstimate-v0", "--timesteps", str(BUDGET),
        "--runs-dir", str(runs), "--no-progress", "--env-kwargs", "horizon=50",
        "--hyperparams", *COMMON, *HP[algo],
    ]  # fmt: skip


# Sends ``sig`` to this very process once ``at`` batches are done (inside the held section of
# the batch that follows: the handler runs there, as for a signal from outside).
_SELF_SIGNAL = """
import os, signal, sys
import train.supervised.train as tr
at, sig = int(sys.argv[1]), getattr(signal, sys.argv[2])
real, calls = tr._batch_step, []
def batch_step(*args, **kwargs):
    calls.append(1)
    if len(calls) == at + 1:
        os.kill(os.getpid(), sig)
    return real(*args, **kwargs)
tr._batch_step = batch_step
from train.cli import main
sys.exit(main(sys.argv[3:]))
"""


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600
    )


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "sig"), [("gru", "SIGTERM"), ("kalmannet", "SIGINT")])
def test_a_signal_saves_exits_130_and_resume_ends_with_the_uninterrupted_weights(
    tmp_path, algo, sig
):
    proc = _cli("-c", _SELF_SIGNAL, "2", sig, *_argv(algo, tmp_path / "cut"))
    assert proc.returncode == 130, proc.stderr[-2000:]
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "done" not in proc.stdout and "run saved" not in proc.stdout
    (run_dir,) = (p.parent for p in (tmp_path / "cut").rglob("config.yml"))
    assert f"interrupted at 1200 of {BUDGET} steps" in err  # the signal's batch is finished
    assert f"--resume {run_dir}" in err
    first = json.loads((run_dir / "result.json").read_text())
    assert first["status"] == "interrupted" and first["timesteps"] == 1200
    assert (run_dir / STATE_FILE).is_file() and (run_dir / "model.pt").is_file()

    resumed = _cli("-m", "train.cli", "train", "--resume", str(run_dir), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"resuming the run in {run_dir}" in resumed.stdout
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "complete" and result["resumes"] == 1
    assert result["timesteps"] == BUDGET and not (run_dir / STATE_FILE).exists()
    history = json.loads((run_dir / "eval_history.json").read_text())
    assert [h["timesteps"] for h in history] == [800, 1600, 2400]

    whole = _cli("-m", "train.cli", *_argv(algo, tmp_path / "whole"))
    assert whole.returncode == 0, whole.stderr[-2000:]
    (other,) = (p.parent for p in (tmp_path / "whole").rglob("config.yml"))
    for name in ("model.pt", "last_model.pt"):
        a, b = load_weights(run_dir / name), load_weights(other / name)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name
    assert history == json.loads((other / "eval_history.json").read_text())
    assert _cli("-m", "train.cli", "train", "--resume", str(run_dir)).returncode == 2


@pytest.mark.slow
def test_a_second_resume_of_a_supervised_run_refuses_while_the_first_trains(tmp_path):
    proc = _cli("-c", _SELF_SIGNAL, "1", "SIGINT", *_argv("gru", tmp_path))
    assert proc.returncode == 130, proc.stderr[-2000:]
    (run_dir,) = (p.parent for p in tmp_path.rglob("config.yml"))
    # the first resume stops itself after one more batch, once the second has been refused
    hold = """
import subprocess, sys
import train.supervised.train as tr
real, calls = tr._batch_step, []
def batch_step(*args, **kwargs):
    if not calls:
        calls.append(subprocess.run(
            [sys.executable, "-m", "train.cli", "train", "--resume", sys.argv[1]],
            capture_output=True, text=True, timeout=600))
        print("second:", calls[0].returncode, calls[0].stderr.strip(), flush=True)
    return real(*args, **kwargs)
tr._batch_step = batch_step
from train.cli import main
sys.exit(main(["train", "--resume", sys.argv[1], "--no-progress"]))
"""
    first = _cli("-c", hold, str(run_dir))
    assert first.returncode == 0, first.stderr[-2000:]
    line = next(x for x in first.stdout.splitlines() if x.startswith("second:"))
    assert line == (
        f"second: 2 obsgym train: error: run folder {run_dir} is in use by another training "
        f"(pid {line.split('(pid ')[1].split(')')[0]}); wait for it to end"
    )
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "complete" and result["resumes"] == 1


def test_a_folder_that_cannot_take_the_state_stops_before_training(tmp_path, monkeypatch):
    config = resolve_run_config(
        "gru",
        "LTIEstimate-v0",
        timesteps=BUDGET,
        hyperparams={"n_train_episodes": 16, "batch_size": 8, "n_eval_episodes": 4},
        env_kwargs={"horizon": 50},
        device="cpu",
    )
    real_fdopen = os.fdopen

    def efbig_fdopen(fd, mode="r", *args, **kwargs):  # the probe of the state: too large
        if "w" in mode:
            raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))
        return real_fdopen(fd, mode, *args, **kwargs)

    monkeypatch.setattr(os, "fdopen", efbig_fdopen)
    trained = []
    import train.runs.lifecycle as lifecycle

    monkeypatch.setattr(lifecycle, "_run", lambda *a, **k: trained.append(1))
    with pytest.raises(RunWriteError, match=r"File too large \(EFBIG\); nothing was trained"):
        train_run(config, tmp_path, progress=False)
    assert not trained and not list((tmp_path / "obsgym_LTIEstimate-v0").iterdir())


@pytest.mark.slow
def test_a_full_disk_during_training_is_one_line_and_keeps_the_best_weights(
    tmp_path, monkeypatch, capsys
):
    from train.cli import main

    real_replace, written = os.replace, []

    def full_after_the_first_validation(src, dst, *args, **kwargs):
        if Path(dst).name == "eval_history.json":
            written.append(dst)
            if len(written) == 2:  # the second validation's history: the disk is full
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", full_after_the_first_validation)
    assert main(_argv("gru", tmp_path)) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    (run_dir,) = (p.parent for p in tmp_path.rglob("config.yml"))
    assert f"cannot write {run_dir / 'eval_history.json'}: No space left on device (ENOSPC)" in err
    assert f"training stopped at 1600 of {BUDGET} steps" in err
    monkeypatch.undo()
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "failed" and "ENOSPC" in result["error"]
    load_weights(run_dir / "best_model.pt")  # the weights of the first validation, intact
    assert [h["timesteps"] for h in json.loads((run_dir / "eval_history.json").read_text())] == [
        800
    ]
    assert not [p for p in run_dir.iterdir() if p.name.endswith(".tmp")]
    # space freed: the run goes on from its last checkpoint to the uninterrupted weights
    assert main(["train", "--resume", str(run_dir), "--no-progress"]) == 0
    assert main(_argv("gru", tmp_path / "whole")) == 0
    (other,) = (p.parent for p in (tmp_path / "whole").rglob("config.yml"))
    for name in ("model.pt", "last_model.pt"):
        a, b = load_weights(run_dir / name), load_weights(other / name)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), name
