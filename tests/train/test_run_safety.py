"""Run folders under attack and full disks: no write through a link, one line, nothing lost.

- ``--resume`` on a crafted folder (a symbolic or hard link among its files) is refused
  in one line and the file the link points to is untouched;
- a full disk at any point (already full, TensorBoard's writer mid-training, the first
  save of a large network) is one line, and a run stopped by it resumes from its last
  checkpoint, once there is room, to the weights of the uninterrupted run.
"""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from stable_baselines3.common.logger import TensorBoardOutputFormat

import train.io
from train import cli
from train.errors import RunFolderError
from train.names import MSE_CALLBACK
from train.runs.lock import run_folder_lock

ROOT = Path(__file__).resolve().parents[2]

_TINY = [
    "train", "--timesteps", "256", "--no-progress", "--env-kwargs", "history=2",
    "--hyperparams", "n_envs=2", "n_steps=32", "batch_size=32", "n_epochs=1",
    f"callback={{{MSE_CALLBACK}: {{n_eval_episodes: 2, eval_freq: 64}}}}",
]  # fmt: skip
_SECRET = "the user's own file\n"


def _only_run(root: Path) -> Path:
    (run_dir,) = (p.parent for p in root.rglob("config.yml"))
    return run_dir


@pytest.fixture(scope="module")
def unfinished(tmp_path_factory) -> Path:
    """A tiny PPO run stopped by a signal in its final evaluation: ``--resume`` would go on."""
    root = tmp_path_factory.mktemp("runs")
    from train.sb3.callbacks import MSEEvalCallback

    real = MSEEvalCallback.evaluate

    def once(self):
        if self.model.num_timesteps >= 256:
            MSEEvalCallback.evaluate = real
            raise KeyboardInterrupt("SIGINT")
        return real(self)

    MSEEvalCallback.evaluate = once
    try:
        assert cli.main([*_TINY, "--runs-dir", str(root)]) == 130
    finally:
        MSEEvalCallback.evaluate = real
    return _only_run(root)


@pytest.fixture
def crafted(unfinished, tmp_path) -> tuple[Path, Path]:
    """A copy of the unfinished run and a file of the user's that a link may point to."""
    run_dir = tmp_path / "download" / unfinished.name
    shutil.copytree(unfinished, run_dir)
    (run_dir / ".lock").unlink()
    target = tmp_path / "target.txt"
    target.write_text(_SECRET)
    return run_dir, target


@pytest.mark.parametrize(
    "name", [".lock", ".model.pt.probe", ".train_state.pt.probe", "tb/ppo_1/events.out"]
)
def test_resume_never_writes_through_a_symbolic_link(crafted, capsys, name):
    run_dir, target = crafted
    link = run_dir / name
    link.unlink(missing_ok=True)
    link.symlink_to(target)
    assert cli.main(["train", "--resume", str(run_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"obsgym train: error: run folder {run_dir} must hold no links (a training would "
        f"write through them); got a symbolic link {link}"
    )
    assert target.read_text() == _SECRET


def test_resume_never_writes_through_a_hard_link(crafted, capsys):
    run_dir, target = crafted
    os.link(target, run_dir / ".lock")
    assert cli.main(["train", "--resume", str(run_dir), "--no-progress"]) == 2
    assert "got a hard link" in capsys.readouterr().err
    assert target.read_text() == _SECRET


def test_the_lock_refuses_links_by_itself(tmp_path):
    target = tmp_path / "target.txt"
    target.write_text(_SECRET)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / ".lock").symlink_to(target)
    with (
        pytest.raises(RunFolderError, match="symbolic link"),
        run_folder_lock(tmp_path / "run"),
    ):
        pass
    (tmp_path / "run" / ".lock").unlink()
    os.link(target, tmp_path / "run" / ".lock")
    with pytest.raises(RunFolderError, match="hard link"), run_folder_lock(tmp_path / "run"):
        pass
    assert target.read_text() == _SECRET


def test_a_run_folder_that_is_a_link_is_refused(unfinished, tmp_path, capsys):
    link = tmp_path / "run"
    link.symlink_to(unfinished, target_is_directory=True)
    assert cli.main(["train", "--resume", str(link)]) == 2
    assert "must not be a symbolic link" in capsys.readouterr().err


# ------------------------------------------------------------------------------ full disks
def test_an_already_full_disk_is_one_line_and_leaves_no_folder(tmp_path, monkeypatch, capsys):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "pwrite", full)  # the lock's process id
    monkeypatch.setattr(train.io.os, "replace", full)  # every file
    assert cli.main([*_TINY, "--runs-dir", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "No space left on device (ENOSPC); nothing was trained" in err
    assert not list((tmp_path / "obsgym_LTIGain-v0").iterdir())


def _policy(run_dir: Path) -> dict[str, torch.Tensor]:
    return torch.load(run_dir / "model.pt", weights_only=True)["params"]["policy"]


def test_a_full_disk_in_tensorboard_stops_in_one_line_and_the_run_resumes(
    tmp_path, monkeypatch, capsys
):
    real, calls = TensorBoardOutputFormat.write, []

    def full_disk(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(TensorBoardOutputFormat, "write", full_disk)
    argv = [*_TINY, "--checkpoint-every", "0"]
    assert cli.main([*argv, "--runs-dir", str(tmp_path / "full")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    run_dir = _only_run(tmp_path / "full")
    assert f"cannot write in {run_dir}: No space left on device (ENOSPC)" in err
    assert "continues from the last checkpoint" in err
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "failed" and result["timesteps"] < 256
    monkeypatch.undo()  # space freed

    assert cli.main(["train", "--resume", str(run_dir), "--no-progress"]) == 0
    assert cli.main([*argv, "--runs-dir", str(tmp_path / "whole")]) == 0
    whole = _only_run(tmp_path / "whole")
    a, b = _policy(run_dir), _policy(whole)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert json.loads((run_dir / "result.json").read_text())["status"] == "complete"


def _limited_file_size(limit: int):
    def preexec() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit: EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


@pytest.mark.slow
def test_the_write_check_sizes_the_optimiser_state_of_a_large_network(tmp_path):
    # [256, 256]: the weights (about 560 kB) fit under 1 MB, with Adam's moments they do not
    argv = [*_TINY, "policy_kwargs={net_arch: [256, 256]}", "--runs-dir", str(tmp_path)]
    proc = subprocess.run(
        [sys.executable, "-m", "train", *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        preexec_fn=_limited_file_size(1_000_000),
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "File too large (EFBIG); nothing was trained" in err
    assert not any(tmp_path.rglob("config.yml"))


def test_a_run_folder_nested_deeper_than_the_recursion_limit_is_walked_to_its_link(
    tmp_path: Path,
) -> None:
    """refuse_links walks with its own stack: no RecursionError 1200 folders down."""
    from train.errors import RunFolderError
    from train.runs.files import refuse_links

    run_dir = deep = tmp_path / "run"
    run_dir.mkdir()
    for _ in range(1200):  # deeper than the interpreter's recursion limit, within PATH_MAX
        deep = deep / "d"
        os.mkdir(deep)  # one level at a time (Path.mkdir(parents=True) itself recurses)
    (deep / "file").write_text("x")
    refuse_links(run_dir)  # no link: nothing raised
    (deep / "link").symlink_to(tmp_path / "elsewhere")
    try:
        with pytest.raises(RunFolderError, match=r"must hold no links .*symbolic link .*/d/link$"):
            refuse_links(run_dir)
    finally:  # bottom up: pytest's own clean-up of old temporary folders recurses
        (deep / "link").unlink()
        (deep / "file").unlink()
        while deep != tmp_path:
            os.rmdir(deep)
            deep = deep.parent
