"""One run lifecycle for every trainer: the run folder, checkpoints, interrupts, the end, resume.

A :class:`Trainer` (SB3: :class:`train.sb3.train.SB3Trainer`; KalmanNet and the GRU:
:class:`train.supervised.train.SupervisedTrainer`) trains; this module owns its run folder::

    runs/<env>/<algo>_<seed>_<timestamp>/
        config.yml          the exact config (train.runs.config.RunConfig)
        model.pt            the agent: its weights, no optimiser state (SB3 also
                            best_model.pt and vecnormalize.npz; supervised also
                            best_model.pt and last_model.pt)
        eval_history.csv    the validation history (also .json)
        result.json         status (complete / interrupted / failed), steps, times,
                            final validation
        train_state.pt      the training state (train.runs.checkpoint): weights with
                            their optimiser states, random streams, counters; written
                            at start, every ``checkpoint_every_s`` seconds, on a
                            signal; removed once the run is complete
        tb/                 TensorBoard logs
        .lock               held by the training that writes the folder (train.runs.lock)

An agent ships as ``config.yml``, ``result.json``, the history and the weights;
``train_state.pt`` and ``tb/`` are the training's own and can be left out. No file is a pickle,
and every one is written atomically (:func:`train.io.atomic_write`).

:func:`train_run` checks everything before the folder exists, then writes ``config.yml``, checks
that the folder takes the training state (a file of its final size, written and removed) and
writes the state at step 0. Signals are held while the trainer learns and act at its next
boundary: SIGINT or SIGTERM saves the state and the agent there and raises
:class:`TrainingInterrupted`. A write that fails stops the run with one
:class:`~train.runs.files.RunWriteError` and ``result.json`` ``failed``; the last training state
written stays. :func:`resume_run` continues a run from its training state, whether it was
interrupted, failed or killed (``kill -9``), and ends with the weights of the uninterrupted run;
its history restarts from the one of that state.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.metadata
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import torch

from obsgym.threads import blas_threads, limit_blas_threads
from train.errors import ConfigError, RunFolderError, RunWriteError
from train.io import slug, write_json, write_yaml
from train.runs.checkpoint import STATE_FILE, Checkpoints, read_state
from train.runs.config import RunConfig, read_run_config
from train.runs.files import describe, probe_write, refuse_links, writing
from train.runs.interrupts import Interrupts, TrainingInterrupted
from train.runs.lock import run_folder_lock
from train.runs.records import read_result

__all__ = [
    "RunResult", "Trainer", "blas_limit", "new_run_dir", "resume_run", "train_run", "versions",
]  # fmt: skip


class Trainer(Protocol):
    """What the lifecycle asks of a training (built from a :class:`RunConfig`, nothing written).

    A *boundary* is a point between two steps of the trainer (an SB3 rollout, a supervised
    batch) where :meth:`state` is all its continuation depends on.
    """

    #: The format tag of the trainer's ``train_state.pt``.
    state_format: str
    config: RunConfig

    @property
    def model(self) -> Any:
        """The trained model (what :class:`RunResult` returns)."""

    @property
    def timesteps(self) -> int:
        """Steps trained so far (the unit of ``config.n_timesteps``)."""

    def facts(self) -> dict[str, Any]:
        """What ``config.yml`` records about the run besides its config."""

    def state_bytes(self) -> int:
        """Bytes the training state takes at most (the write check before training)."""

    def open(self, run_dir: Path) -> None:
        """Write into ``run_dir`` from now on (the history of a resumed run is rewritten)."""

    def state(self) -> dict[str, Any]:
        """The training state at this boundary: tensors and plain values only."""

    def restore(self, state: dict[str, Any], path: Path) -> None:
        """Continue from ``state`` (read from ``path``); ``RunFolderError`` if it does not fit."""

    def learn(self, boundary: Callable[[], None]) -> None:
        """Train to the budget, calling ``boundary()`` at each boundary."""

    def save_agent(self) -> None:
        """Write the agent's files (weights, statistics) as they are now."""

    def evaluate(self) -> dict[str, Any]:
        """The final validation of the agent."""

    def result(self, status: str, final: dict[str, Any] | None) -> dict[str, Any]:
        """``result.json``: ``status``, ``timesteps``, ``n_timesteps``, times, final validation."""

    def close(self) -> None:
        """Release what the trainer holds (envs)."""


@dataclass
class RunResult:
    """What :func:`train_run` and :func:`resume_run` return."""

    run_dir: Path
    model: Any
    config: RunConfig
    result: dict[str, Any]


def versions() -> dict[str, str]:
    """The versions of Python and of the packages a run depends on."""
    out = {"python": platform.python_version()}
    for dist in ("numpy", "torch", "stable-baselines3", "sb3-contrib", "gymnasium", "obsgym"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def blas_limit() -> contextlib.AbstractContextManager[None]:
    """BLAS limited to :func:`obsgym.threads.blas_threads` threads (``OBSGYM_BLAS_THREADS``).

    A training runs many small linear-algebra problems (the episodes' ``expm``, the references'
    Riccati steps), for which one BLAS thread is the fast setting.
    """
    try:
        limit = blas_threads()
    except ValueError as err:
        raise ConfigError(str(err)) from None
    return limit_blas_threads(limit)


def new_run_dir(runs_root: Path, env_id: str, algo: str, seed: int) -> Path:
    """Create ``runs_root/<env>/<algo>_<seed>_<timestamp>`` atomically and return it.

    ``os.mkdir`` either creates the folder or fails because it exists; on ``FileExistsError``
    the next suffix (``-1``, ``-2``, ...) is tried, so simultaneous starts with the same name
    each get their own folder.
    """
    base = Path(runs_root) / slug(env_id)
    with writing(base):
        base.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{algo}_{seed}_{stamp}"
    for i in range(100_000):
        path = base / (name if i == 0 else f"{name}-{i}")
        try:
            os.mkdir(path)
        except FileExistsError:
            continue
        except OSError as err:
            raise RunWriteError(f"cannot write {path}: {describe(err)}") from None
        return path
    raise ConfigError(
        f"runs-dir {base} holds 100000 runs named {name}*; choose another --runs-dir"
    )


def _write_result(run_dir: Path, result: dict[str, Any]) -> None:
    with writing(run_dir / "result.json"):
        write_json(run_dir / "result.json", result)


def _run(trainer: Trainer, run_dir: Path, guard: Interrupts, checkpoints: Checkpoints) -> dict:
    """Learn, save, evaluate, write ``result.json``; on a signal or a failed write, say so."""
    config = trainer.config
    budget = config.n_timesteps
    trained = False
    try:
        try:
            with guard.held():  # a signal acts at the trainer's next boundary
                trainer.learn(checkpoints.boundary)
            trained = True
            with guard.held():
                checkpoints.save()
                trainer.save_agent()
            final = trainer.evaluate()
        except KeyboardInterrupt:
            with guard.held(raise_after=False):
                checkpoints.save()
                trainer.save_agent()
                _write_result(run_dir, trainer.result("interrupted", None))
            where = (
                f"in the final evaluation, after all {trainer.timesteps} steps" if trained else ""
            )
            raise TrainingInterrupted(run_dir, trainer.timesteps, budget, where) from None
        except OSError as err:  # a writer of the trainer's own (TensorBoard) failed
            if isinstance(err, RunWriteError):
                raise
            raise RunWriteError(f"cannot write in {run_dir}: {describe(err)}") from None
        with guard.held(raise_after=False):  # complete: a signal now changes nothing
            out = trainer.result("complete", final)
            _write_result(run_dir, out)
            (run_dir / STATE_FILE).unlink(missing_ok=True)
        return out
    except RunWriteError as err:
        with guard.held(raise_after=False), contextlib.suppress(OSError):
            write_json(
                run_dir / "result.json", {**trainer.result("failed", None), "error": str(err)}
            )
        last = checkpoints.saved_steps
        again = (
            f"; `obsgym train --resume {run_dir}` continues from the last checkpoint ({last} steps)"
            if last is not None
            else ""
        )
        raise RunWriteError(
            f"{err}; training stopped at {trainer.timesteps} of {budget} steps "
            f"(the files saved before in {run_dir} are intact{again})"
        ) from None


def _start(trainer: Trainer, run_dir: Path, guard: Interrupts) -> Checkpoints:
    """The trainer's checkpoints; its folder checked to take the state (held from signals)."""
    checkpoints = Checkpoints(
        run_dir, trainer.config.checkpoint_every_s, guard, trainer.state, lambda: trainer.timesteps
    )
    with guard.held():
        probe_write(run_dir / STATE_FILE, trainer.state_bytes())
        trainer.open(run_dir)
    return checkpoints


def train_run(
    build: Callable[[RunConfig], Trainer],
    config: RunConfig,
    runs_root: Path | str = "runs",
    *,
    command: str | None = None,
    on_start: Callable[[Path], None] | None = None,
) -> RunResult:
    """Train ``build(config)`` in a new run folder under ``runs_root``.

    The trainer is built first, so a bad setting raises ``ConfigError`` before any folder
    exists. ``on_start(run_dir)`` is called once the folder, ``config.yml`` and the state at
    step 0 are written, just before training. BLAS runs on :func:`obsgym.threads.blas_threads`
    threads.

    Raises
    ------
    TrainingInterrupted
        On SIGINT or SIGTERM, at the trainer's next boundary, once its state, agent and
        ``result.json`` (``interrupted``) are saved.
    RunWriteError
        If a file of the run folder cannot be written (before training if the folder cannot take
        the training state; the new folder is then removed).
    """
    with blas_limit(), Interrupts() as guard:
        torch.set_num_threads(config.torch_threads)
        trainer = build(config)
        try:
            run_dir = new_run_dir(Path(runs_root), config.env_id, config.algo, config.seed)
            with run_folder_lock(run_dir):
                trainer.config = config = dataclasses.replace(
                    config,
                    command=command or " ".join(sys.argv),
                    versions=versions(),
                    run_dir=str(run_dir),
                    facts=trainer.facts() or None,
                )
                try:
                    with guard.held():
                        with writing(run_dir / "config.yml"):
                            write_yaml(run_dir / "config.yml", config.as_dict())
                        checkpoints = _start(trainer, run_dir, guard)
                        checkpoints.save()
                except RunWriteError as err:
                    shutil.rmtree(run_dir, ignore_errors=True)  # nothing trained in it
                    raise RunWriteError(f"{err}; nothing was trained") from None
                if on_start is not None:
                    on_start(run_dir)
                result = _run(trainer, run_dir, guard, checkpoints)
        finally:
            trainer.close()
    return RunResult(run_dir=run_dir, model=trainer.model, config=config, result=result)


def _resumable(run_dir: Path, trust: bool, algos: tuple[str, ...]) -> RunConfig:
    """The config of a run ``--resume`` can continue (``RunFolderError`` naming why not)."""
    if not (run_dir / "config.yml").is_file():
        raise ConfigError(f"--resume must name a run folder; {run_dir} has no config.yml")
    config = read_run_config(run_dir, trust=trust)
    if config.algo not in algos:
        raise ConfigError(
            f"--resume continues {', '.join(algos)} runs here; {run_dir} holds {config.algo!r}"
        )
    previous = read_result(run_dir)
    if previous.get("status", "interrupted") == "complete":
        raise ConfigError(
            f"--resume must name an interrupted run; {run_dir} is complete "
            f"({previous.get('timesteps')} of {config.n_timesteps} steps)"
        )
    if not (run_dir / STATE_FILE).is_file():
        raise ConfigError(
            f"--resume: {run_dir} has no training state ({STATE_FILE}): it stopped before "
            "its first checkpoint, or was written by an older obsgym"
        )
    return config


def resume_run(
    build: Callable[[RunConfig], Trainer],
    run_dir: Path | str,
    *,
    algos: tuple[str, ...],
    threads: int | None = None,
    checkpoint_every: float | None = None,
    on_start: Callable[[Path], None] | None = None,
    trust: bool = False,
) -> RunResult:
    """Continue the run of ``run_dir`` from its training state, to its budget.

    ``config.yml`` is read back through the run-folder schema
    (:func:`train.runs.config.read_run_config`; ``trust`` as there) and must name one of
    ``algos``; ``threads`` and ``checkpoint_every`` replace the config's. A run whose training
    had ended (interrupted in its final evaluation) is only saved and evaluated.

    Raises
    ------
    RunFolderError
        If ``run_dir`` is complete, holds no training state, a link, or files outside the
        schema.
    RunFolderBusyError
        If another process trains in ``run_dir`` (its lock is held).
    """
    run_dir = Path(run_dir)
    refuse_links(run_dir)
    with blas_limit(), Interrupts() as guard, run_folder_lock(run_dir):
        config = _resumable(run_dir, trust, algos)
        if threads is not None:
            config = dataclasses.replace(config, torch_threads=int(threads))
        if checkpoint_every is not None:
            config = dataclasses.replace(config, checkpoint_every_s=float(checkpoint_every))
        torch.set_num_threads(config.torch_threads)
        trainer = build(config)
        try:
            try:
                state = read_state(run_dir, trainer.state_format)
                trainer.restore(state, run_dir / STATE_FILE)
            except RunFolderError as err:
                raise ConfigError(f"--resume: {err}") from None
            checkpoints = _start(trainer, run_dir, guard)
            checkpoints.saved_steps = trainer.timesteps
            if on_start is not None:
                on_start(run_dir)
            result = _run(trainer, run_dir, guard, checkpoints)
        finally:
            trainer.close()
    return RunResult(run_dir=run_dir, model=trainer.model, config=config, result=result)
