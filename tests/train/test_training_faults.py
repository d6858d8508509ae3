"""SB3 training under faults: a signal in the final evaluation, failed writes, two trainings of
one run folder, and a learning curve that ends once, at the step training stopped."""

from __future__ import annotations

import errno
import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import train.io
from train import cli
from train.errors import RunFolderBusyError, RunWriteError
from train.evaluation.evaluate import load_run
from train.names import MSE_CALLBACK
from train.runs.config import resolve_run_config
from train.runs.interrupts import TrainingInterrupted
from train.runs.lock import run_folder_lock
from train.sb3 import train as trainer
from train.sb3.callbacks import MSEEvalCallback

ROOT = Path(__file__).resolve().parents[2]

#: PPO rollouts of n_steps * n_envs = 64 steps.
TINY = {
    "n_envs": 2,
    "n_steps": 32,
    "batch_size": 32,
    "n_epochs": 1,
    "normalize": {"norm_obs": True, "norm_reward": False},
}


def _mse(eval_freq: int | None) -> dict:
    """The entry's MSE evaluation callback: 2 episodes, every ``eval_freq`` steps."""
    settings = {"n_eval_episodes": 2} | ({} if eval_freq is None else {"eval_freq": eval_freq})
    return {MSE_CALLBACK: settings}


def _cli_callback(eval_freq: int | None = None) -> str:
    every = "" if eval_freq is None else f", eval_freq: {eval_freq}"
    return f"callback={{{MSE_CALLBACK}: {{n_eval_episodes: 2{every}}}}}"


def _config(timesteps: int = 128, **hp):
    return resolve_run_config(
        "ppo",
        "obsgym/LTIGain-v0",
        timesteps=timesteps,
        seed=1,
        hyperparams={**TINY, "callback": [_mse(hp.pop("eval_freq", None))], **hp},
        env_kwargs={"history": 2},
    )


def _policy_weights(model) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


# ------------------------------------------------------------- a signal in the final evaluation
def test_a_signal_in_the_final_evaluation_leaves_a_run_that_resume_finishes(tmp_path, monkeypatch):
    real = MSEEvalCallback.evaluate

    def interrupted_once(self):  # eval_freq=0: the first evaluation is the final one
        monkeypatch.setattr(MSEEvalCallback, "evaluate", real)
        raise KeyboardInterrupt("SIGINT")

    monkeypatch.setattr(MSEEvalCallback, "evaluate", interrupted_once)
    with pytest.raises(TrainingInterrupted, match="in the final evaluation, after all 128") as ex:
        trainer.train_run(_config(eval_freq=0), tmp_path, progress=False)
    run_dir = ex.value.run_dir
    first = json.loads((run_dir / "result.json").read_text())
    assert first["status"] == "interrupted" and first["timesteps"] == 128
    trained = _policy_weights(load_run(run_dir).load_model())

    run = trainer.resume_run(run_dir, progress=False)  # raised AttributeError 'model' before
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "complete" and result["resumes"] == 1
    assert result["timesteps"] == 128 and result["final_validation"]["n_episodes"] == 2
    history = json.loads((run_dir / "eval_history.json").read_text())
    assert [h["timesteps"] for h in history] == [128]
    after = _policy_weights(run.model)  # only evaluated: the weights are the trained ones
    assert all(torch.equal(trained[k], after[k]) for k in trained)


# ----------------------------------------------------------- the curve ends once, where it ends
def test_the_history_ends_once_at_the_last_step_and_the_bar_reaches_its_total(
    tmp_path, monkeypatch
):
    bars: list[dict[str, int]] = []

    class Bar:
        def __init__(self, total: int) -> None:
            self.state = {"total": total, "n": 0}
            bars.append(self.state)

        def update(self, n: int) -> None:
            self.state["n"] += n

        def refresh(self) -> None:
            pass

        def close(self) -> None:
            pass

    monkeypatch.setattr(trainer, "tqdm", Bar)
    # Budget 200, rollouts of 64: training stops at 256. Evaluations fall due every 100 steps.
    run = trainer.train_run(_config(200, eval_freq=100), tmp_path, progress=True)
    history = json.loads((run.run_dir / "eval_history.json").read_text())
    steps = [h["timesteps"] for h in history]
    assert run.result["timesteps"] == 256 == trainer.planned_timesteps(run.model, 200)
    # due at 100: run at the next rollout start (128, the model updated on 128 steps); due at
    # 200 >= the budget: left to the final evaluation, which is the last point, once.
    assert steps == [128, 256]
    assert all(s % 64 == 0 for s in steps)
    assert bars == [{"total": 256, "n": 256}]


def test_planned_timesteps_counts_whole_rollouts_and_off_policy_steps(tmp_path):
    cfg = _config(200)
    venv, _ = trainer.make_training_env(cfg)
    try:
        model = trainer._build_model(cfg, venv, 0)
        assert trainer.planned_timesteps(model, 200) == 256
        assert trainer.planned_timesteps(model, 128) == 128
        model.num_timesteps = 64
        assert trainer.planned_timesteps(model, 200) == 256
    finally:
        venv.close()
    sac = resolve_run_config(
        "sac", "obsgym/LTIEstimate-v0", timesteps=101, hyperparams={"n_envs": 2}
    )
    venv, _ = trainer.make_training_env(sac)
    try:
        model = trainer._build_model(sac, venv, 0)
        assert trainer.planned_timesteps(model, 101) == 102  # one step of both envs at a time
    finally:
        venv.close()


# ------------------------------------------------------------------------------ failed writes
def test_a_full_disk_at_the_final_save_is_one_line_and_keeps_what_was_saved(
    tmp_path, monkeypatch, capsys
):
    real_replace = os.replace

    def full_disk(src, dst, *args, **kwargs):
        if Path(dst).name == "model.pt":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_replace(src, dst, *args, **kwargs)

    monkeypatch.setattr(train.io.os, "replace", full_disk)
    argv = ["train", "--timesteps", "128", "--runs-dir", str(tmp_path), "--no-progress"]
    argv += ["--env-kwargs", "history=2", "--hyperparams", _cli_callback(64)]
    argv += [f"{k}={v}" for k, v in TINY.items() if k != "normalize"]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    (run_dir,) = (p.parent for p in tmp_path.rglob("config.yml"))
    assert f"cannot write {run_dir / 'model.pt'}: No space left on device (ENOSPC)" in err
    assert "training stopped at 128 of 128 steps" in err
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "failed" and "ENOSPC" in result["error"]
    monkeypatch.undo()
    # the best model of the periodic evaluations is intact and loads; no temporary file is left
    assert load_run(run_dir, "best").load_model().num_timesteps == 64
    assert not [p for p in run_dir.iterdir() if p.name.endswith(".tmp")]


def test_a_folder_that_cannot_be_written_stops_before_training(tmp_path, monkeypatch, capsys):
    real_mkstemp = train.io.tempfile.mkstemp

    def read_only(*args, dir=None, **kwargs):  # as a folder made read-only (even for root)
        if dir is not None and Path(dir).parent.name == "obsgym_LTIGain-v0":
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(dir))
        return real_mkstemp(*args, dir=dir, **kwargs)

    monkeypatch.setattr(train.io.tempfile, "mkstemp", read_only)
    learned = []
    monkeypatch.setattr(trainer.SB3Trainer, "learn", lambda *a, **k: learned.append(1))
    with pytest.raises(RunWriteError, match=r"config\.yml: Permission denied \(EACCES\)"):
        trainer.train_run(_config(), tmp_path, progress=False)
    assert not learned  # nothing was trained ...
    assert not list((tmp_path / "obsgym_LTIGain-v0").iterdir())  # ... and no folder is left


def _limited_file_size(limit: int):
    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit: EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


@pytest.mark.slow
def test_a_file_size_limit_smaller_than_the_weights_stops_before_training(tmp_path):
    argv = ["train", "--timesteps", "1e7", "--runs-dir", str(tmp_path), "--no-progress"]
    argv += ["--env-kwargs", "history=2"]
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=_limited_file_size(20_000),  # config.yml fits, the weights (~80 kB) do not
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "File too large (EFBIG); nothing was trained" in err
    assert "inline_container" not in err
    assert not any(tmp_path.rglob("config.yml"))


# ---------------------------------------------------------------- one training per run folder
_SELF_SIGNAL = """
import os, signal, sys
from train.sb3.callbacks import MSEEvalCallback
from train.cli import main
step = MSEEvalCallback._on_step
def on_step(self):
    if self.num_timesteps >= 64 and not getattr(self, "sent", False):
        self.sent = True
        os.kill(os.getpid(), signal.SIGINT)
    return step(self)
MSEEvalCallback._on_step = on_step
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_a_second_resume_of_a_run_folder_refuses_while_the_first_trains(tmp_path):
    argv = ["train", "--timesteps", "1e7", "--runs-dir", str(tmp_path), "--no-progress"]
    argv += ["--env-kwargs", "history=2", "--hyperparams"]
    argv += [f"{k}={v}" for k, v in TINY.items() if k != "normalize"] + [_cli_callback()]
    first = subprocess.run(
        [sys.executable, "-c", _SELF_SIGNAL, *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert first.returncode == 130, first.stderr[-2000:]
    (run_dir,) = (p.parent for p in tmp_path.rglob("config.yml"))

    def resume() -> subprocess.Popen[str]:
        return subprocess.Popen(
            [sys.executable, "-m", "train.cli", "train", "--resume", str(run_dir), "--no-progress"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    a = resume()
    try:
        assert a.stdout is not None
        line = a.stdout.readline()  # printed once the lock is held, just before training
        assert f"resuming the run in {run_dir}" in line, a.stderr.read() if a.poll() else line
        b = resume()
        out, err = b.communicate(timeout=300)
        assert b.returncode == 2, err
        assert err.strip() == (
            f"obsgym train: error: run folder {run_dir} is in use by another training "
            f"(pid {a.pid}); wait for it to end"
        )
        assert "resuming" not in out
    finally:
        a.send_signal(signal.SIGTERM)
        _, err_a = a.communicate(timeout=300)
    assert a.returncode == 130, err_a[-2000:]
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "interrupted" and result["resumes"] == 1


def test_the_lock_is_released_when_its_holder_ends(tmp_path):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from train.runs.lock import run_folder_lock\n"
            "with run_folder_lock(sys.argv[1]):\n"
            "    print('locked', flush=True); time.sleep(60)",
            str(tmp_path),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        with (
            pytest.raises(RunFolderBusyError, match=f"pid {holder.pid}"),
            run_folder_lock(tmp_path),
        ):
            pass
    finally:
        holder.kill()  # however it ends, the kernel releases its lock
        holder.communicate(timeout=60)
    with run_folder_lock(tmp_path):  # free again
        assert (tmp_path / ".lock").read_text().strip() == str(os.getpid())


# ------------------------------------------------------------------------------ BLAS threads
_BLAS_PROBE = """
import json, sys
from threadpoolctl import threadpool_info
import obsgym.datasets as datasets
import train.sb3.train as trainer

def blas() -> int:
    return max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")

seen = {"outside": blas()}
real_learn, real_episodes = trainer.SB3Trainer.learn, datasets.EpisodeSource.episodes
def learn(*args, **kwargs):
    seen["sb3"] = blas()
    return real_learn(*args, **kwargs)
def episodes(*args, **kwargs):  # the supervised run's episode generation
    seen["supervised"] = blas()
    return real_episodes(*args, **kwargs)
trainer.SB3Trainer.learn, datasets.EpisodeSource.episodes = learn, episodes
from train.cli import main
root = sys.argv[1]
assert main(["train", "--timesteps", "64", "--runs-dir", root, "--no-progress",
             "--hyperparams", "n_envs=2", "n_steps=32", "batch_size=32", "n_epochs=1",
             sys.argv[2]]) == 0
assert main(["train", "--algo", "gru", "--env", "LTIEstimate-v0", "--timesteps", "100",
             "--runs-dir", root, "--no-progress", "--env-kwargs", "horizon=50", "--hyperparams",
             "n_train_episodes=2", "batch_size=2", "n_eval_episodes=2", "hidden_size=2"]) == 0
print(json.dumps(seen))
"""


@pytest.mark.slow
@pytest.mark.parametrize(("asked", "expected"), [(None, 1), ("2", 2)])
def test_train_limits_blas_threads_unless_asked_otherwise(tmp_path, asked, expected):
    blas_vars = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    env = {k: v for k, v in os.environ.items() if k not in blas_vars}
    env.pop("OBSGYM_BLAS_THREADS", None)
    if asked is not None:
        env["OBSGYM_BLAS_THREADS"] = asked
    env["OPENBLAS_NUM_THREADS"] = "2"  # BLAS's own pool before obsgym limits it
    proc = subprocess.run(
        [sys.executable, "-c", _BLAS_PROBE, str(tmp_path), _cli_callback()],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    # OpenBLAS caps its pool at the cores this process may run on (its CPU affinity)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert seen["outside"] == min(2, cores or 1)
    # a limit obsgym sets applies up to the machine's cores (not only this process's affinity)
    expected = min(expected, os.cpu_count() or 1)
    assert seen == {"outside": seen["outside"], "sb3": expected, "supervised": expected}


def test_a_bad_blas_thread_setting_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("OBSGYM_BLAS_THREADS", "many")
    argv = ["train", "--timesteps", "64", "--runs-dir", str(tmp_path), "--no-progress"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "obsgym train: error: OBSGYM_BLAS_THREADS must be a non-negative integer; got 'many'"
    )
