"""``obsgym train``: one SB3 agent on one obsgym id, saved with its exact config.

Read top to bottom (CleanRL-plain):

1. :func:`train.run_config.resolve_run_config`: the :class:`~train.run_config.RunConfig`,
   the hyperparameter entry of the id (``train/hyperparams/<algo>.yml``, ``default`` if
   the id has none) with the command line's overrides merged in;
2. :func:`make_training_env`: the native vector env (:func:`train.sb3.vec_env.make_vec_env`),
   ``VecMonitor``, then the optional reward transform and ``VecNormalize``;
3. :func:`train_run`: the algorithm, the MSE evaluation callback, ``learn`` with a
   progress bar and TensorBoard logs, and the run folder::

       runs/<env>/<algo>_<seed>_<timestamp>/
           config.yml          the exact config (reload it with train.evaluation.evaluate.load_run)
           model.pt            the final model: tensors only (train.sb3.checkpoint)
           best_model.pt       the model of lowest validation MSE (best_vecnormalize.npz with it)
           vecnormalize.npz    only if the entry normalises: statistics as arrays
           replay_buffer.npz   only while an interrupted off-policy run waits for --resume
           eval_history.csv    the evaluation history (also .json)
           result.json         status (complete / interrupted / failed), steps, wall time,
                               final MSE
           tb/                 TensorBoard logs
           .lock               held by the training that writes the folder (train.sb3.run_lock)

   No file of a run folder is a pickle, and every one is written atomically
   (:func:`train.io.atomic_write`). SIGINT or SIGTERM saves the state at the
   current step (:class:`TrainingInterrupted`); :func:`resume_run` continues it,
   also when the signal came during the final evaluation (the resumed run then
   only evaluates). Before training, a file as large as the weights is written
   and removed, so a read-only folder, a full disk or a file-size limit stops
   the run at once; a write that fails later stops it with one line naming the
   file and the cause (:class:`~train.sb3.run_files.RunWriteError`), leaving
   every file saved before intact.

   ``<env>`` is the id with ``/`` replaced by ``_`` (``obsgym_LTIGain-v0``).

The budget is counted as SB3 counts it: training stops at the first update at or
after ``n_timesteps`` steps, so PPO trains whole rollouts of ``n_steps * n_envs``
steps and may end a little past the budget; the progress bar's total, the last
evaluation and ``result.json`` all give that step.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.metadata
import math
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import ProgressBarCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit
from stable_baselines3.common.utils import configure_logger, set_random_seed
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
from torch.distributions import Distribution
from tqdm.rich import tqdm

from obsgym.threads import blas_threads, limit_blas_threads
from train.config import (
    ALGOS,
    DEFAULT_POLICY,
    MSE_CALLBACK,
    VALIDATION_SEED,
    CLIError,
    eval_settings,
    import_class,
    zoo_entries,
)
from train.io import slug, write_json, write_yaml
from train.run_config import RunConfig, read_result, read_run_config
from train.sb3.algorithms import LinearSchedule, algo_class, build_algo_kwargs
from train.sb3.callbacks import MSEEvalCallback
from train.sb3.checkpoint import (
    MODEL_FILE,
    NORMALIZER_FILE,
    REPLAY_FILE,
    load_model,
    load_normalizer_stats,
    load_replay_buffer,
    model_state,
    save_model,
    save_normalizer,
    save_replay_buffer,
)
from train.sb3.interrupts import Interrupts, TrainingInterrupted
from train.sb3.run_files import RunWriteError, describe, probe_write, writing
from train.sb3.run_lock import run_folder_lock
from train.sb3.vec_env import make_vec_env
from train.sb3.wrappers import make_training_wrappers

__all__ = [
    "DEFAULT_POLICY",
    "VALIDATION_SEED",
    "LinearSchedule",
    "RunResult",
    "TrainingInterrupted",
    "algo_class",
    "blas_limit",
    "build_algo_kwargs",
    "make_training_env",
    "new_run_dir",
    "planned_timesteps",
    "resume_run",
    "train_run",
]


def make_training_env(config: RunConfig) -> tuple[Any, Any]:
    """The training VecEnv of a config and its ``VecNormalize`` (or None)."""
    hp = config["hyperparams"]
    try:
        venv = make_vec_env(
            config["env_id"],
            n_envs=int(hp["n_envs"]),
            seed=config["seed"],
            env_kwargs=config["env_kwargs"],
        )
    except (TypeError, ValueError) as err:
        raise CLIError(f"env_kwargs of {config['env_id']}: {err}") from err
    venv = VecMonitor(venv)
    venv = make_training_wrappers(venv, hp)  # the policy's wrappers, then reward transforms
    normalizer = None
    norm = hp.get("normalize")
    if norm:
        norm_kwargs = dict(norm) if isinstance(norm, dict) else {}
        norm_kwargs.setdefault("gamma", float(hp.get("gamma", 0.99)))
        normalizer = VecNormalize(venv, **norm_kwargs)
        venv = normalizer
    return venv, normalizer


@dataclass
class RunResult:
    """What :func:`train_run` returns."""

    run_dir: Path
    model: Any
    config: RunConfig
    result: dict[str, Any]


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in ("numpy", "torch", "stable-baselines3", "sb3-contrib", "gymnasium", "obsgym"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def new_run_dir(runs_root: Path, env_id: str, algo: str, seed: int) -> Path:
    """Create ``runs_root/<env>/<algo>_<seed>_<timestamp>`` atomically and return it.

    ``os.mkdir`` either creates the folder or fails because it exists; on
    ``FileExistsError`` the next suffix (``-1``, ``-2``, ...) is tried, so
    simultaneous starts with the same name each get their own folder.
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
    raise CLIError(f"runs-dir {base} holds 100000 runs named {name}*; choose another --runs-dir")


def blas_limit() -> contextlib.AbstractContextManager[None]:
    """BLAS limited to :func:`obsgym.threads.blas_threads` threads (``OBSGYM_BLAS_THREADS``).

    A training runs many small linear-algebra problems (the episodes' ``expm``,
    the references' Riccati steps), for which one BLAS thread is the fast setting.
    """
    try:
        limit = blas_threads()
    except ValueError as err:
        raise CLIError(str(err)) from None
    return limit_blas_threads(limit)


@contextlib.contextmanager
def distribution_validation(enabled: bool) -> Iterator[None]:
    """Turn torch's argument validation of distributions on or off, restored on exit.

    torch checks the parameters and samples of every distribution it builds
    (``Distribution.set_default_validate_args``). For SB3's Gaussian policies
    that is a few constraint checks per rollout step and minibatch; without
    them PPO's ``learn`` on LTIGain ran 14 % faster on the native path. The
    checks catch NaN policy outputs; obsgym's envs reject a NaN action with a
    ``ValueError`` of their own, so training turns them off unless asked.
    """
    previous = Distribution._validate_args
    Distribution.set_default_validate_args(enabled)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(previous)


def planned_timesteps(model: Any, budget: int) -> int:
    """The step at which ``model.learn`` stops for ``budget``, counted from its current step.

    SB3 checks the budget between updates: an on-policy algorithm collects whole
    rollouts of ``n_steps * n_envs`` steps, an off-policy one ``train_freq`` steps
    of every env (one env step per ``n_envs`` steps if its frequency is in episodes).
    """
    start = int(model.num_timesteps)
    if start >= budget:
        return start
    if isinstance(model, OnPolicyAlgorithm):
        chunk = int(model.n_steps) * int(model.n_envs)
    else:
        freq = model.train_freq  # TrainFreq(frequency, unit)
        steps = int(freq.frequency) if freq.unit == TrainFrequencyUnit.STEP else 1
        chunk = steps * int(model.n_envs)
    return start + math.ceil((budget - start) / chunk) * chunk


class _ProgressBar(ProgressBarCallback):
    """SB3's progress bar with the total the training will reach (:func:`planned_timesteps`)."""

    def __init__(self, budget: int) -> None:
        super().__init__()
        self.budget = budget

    def _on_training_start(self) -> None:
        start = int(self.model.num_timesteps)
        self.pbar = tqdm(total=planned_timesteps(self.model, self.budget) - start)


def _save_state(model: Any, normalizer: Any, run_dir: Path, *, replay: bool) -> None:
    """The model, normaliser statistics and (``replay``) replay buffer, each saved atomically."""
    save_model(model, run_dir / MODEL_FILE)
    if normalizer is not None:
        save_normalizer(normalizer, run_dir / NORMALIZER_FILE)
    if replay and isinstance(model, OffPolicyAlgorithm):
        save_replay_buffer(model, run_dir / REPLAY_FILE)


def _eval_callback(
    config: RunConfig,
    run_dir: Path | None,
    normalizer: Any,
    verbose: int,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
) -> MSEEvalCallback:
    hp = config["hyperparams"]
    n_envs = int(hp["n_envs"])
    # Default: ten evaluations per run, but none more often than every 10k steps;
    # eval_freq <= 0: no periodic evaluation (the final one only).
    eval_freq, n_eval_episodes = eval_settings(hp)  # the entry's MSE callback (or old keys)
    eval_every = eval_freq if eval_freq is not None else max(config["n_timesteps"] // 10, 10_000)
    return MSEEvalCallback(
        config["env_id"],
        config["env_kwargs"],
        eval_freq=max(eval_every // n_envs, 1) if eval_every > 0 else 0,
        n_episodes=n_eval_episodes,
        seed=VALIDATION_SEED,
        run_dir=run_dir,
        normalizer=normalizer,
        policy_io=hp,
        verbose=verbose,
        on_evaluation=on_evaluation,
        budget=int(config["n_timesteps"]),
    )


def _other_callbacks(config: RunConfig) -> list[Any]:
    """The entry's other callbacks (rl-zoo3's ``callback`` key), run after the MSE one."""
    return [
        import_class(name, "callback")(**kwargs)
        for name, kwargs in zoo_entries(config["hyperparams"].get("callback"), "callback")
        if name != MSE_CALLBACK
    ]


def _build_model(config: RunConfig, venv: Any, verbose: int) -> Any:
    """The algorithm of ``config`` on ``venv``; a ``CLIError`` if SB3 refuses its arguments."""
    hp = config["hyperparams"]
    algo = config["algo"]
    kwargs = build_algo_kwargs(algo, hp, int(np.prod(venv.action_space.shape)))
    try:
        return algo_class(algo)(
            hp["policy"], venv, seed=config["seed"], device="cpu", verbose=verbose, **kwargs
        )
    except (TypeError, ValueError, AssertionError, KeyError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CLIError(f"hyperparameters of {algo}: {reason}") from None


def _discard_unlearned(model: Any, callback: MSEEvalCallback) -> int:
    """Set ``model.num_timesteps`` to the steps its weights have learned from; the rest."""
    if not isinstance(model, OffPolicyAlgorithm) and callback.rollout_start_timesteps is not None:
        # The weights are those of the last update: the steps of the partial
        # rollout were not learned from, so they are not counted as done.
        discarded = int(model.num_timesteps) - callback.rollout_start_timesteps
        model.num_timesteps = callback.rollout_start_timesteps
        return discarded
    if isinstance(model, OffPolicyAlgorithm) and not model.replay_buffer.full:
        # A signal between env.step and storing its transition: count what is stored.
        stored = int(model.replay_buffer.pos) * int(model.n_envs)
        discarded = int(model.num_timesteps) - stored
        model.num_timesteps = stored
        return discarded
    return 0


def _learn(
    model: Any,
    venv: Any,
    normalizer: Any,
    callback: MSEEvalCallback,
    config: RunConfig,
    run_dir: Path,
    *,
    progress: bool,
    previous: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train to the budget, save, evaluate, write ``result.json``; save and raise on a signal."""
    others = _other_callbacks(config)
    algo, n_timesteps = config["algo"], config["n_timesteps"]
    previous = previous or {}
    time_before = float(previous.get("train_time_s", 0.0))
    resumes = int(previous.get("resumes", -1)) + 1
    start_steps = int(model.num_timesteps)
    t0 = time.perf_counter()

    def result(status: str, final: dict[str, Any] | None) -> dict[str, Any]:
        wall = time_before + time.perf_counter() - t0
        return {
            "status": status,
            "timesteps": int(model.num_timesteps),
            "n_timesteps": n_timesteps,
            "train_time_s": round(wall, 2),
            "steps_per_s": round(
                (model.num_timesteps - start_steps) / max(time.perf_counter() - t0, 1e-9), 1
            ),
            "resumes": resumes,
            "final_validation": final,
            "best_validation_db": callback.best_db,
            "validation_seeds": [VALIDATION_SEED, VALIDATION_SEED + callback.n_episodes - 1],
        }

    trained = False  # every step of the budget learned from: only the final evaluation is left
    with Interrupts() as guard:
        try:
            with distribution_validation(bool(config.get("validate_distributions", False))):
                if n_timesteps - int(model.num_timesteps) > 0:
                    bar = [_ProgressBar(n_timesteps)] if progress else []
                    model.learn(
                        total_timesteps=n_timesteps - int(model.num_timesteps),
                        callback=[callback, *others, *bar],
                        tb_log_name=algo,
                        reset_num_timesteps=start_steps == 0,
                    )
                else:  # resumed after the last update: the logger and callback learn never set
                    model.set_logger(
                        configure_logger(
                            model.verbose, model.tensorboard_log, algo, reset_num_timesteps=False
                        )
                    )
                    callback.init_callback(model)
                callback.rollout_start_timesteps = int(model.num_timesteps)  # all learned from
                trained = True
                with guard.held():
                    _save_state(model, normalizer, run_dir, replay=False)
                final = callback.evaluate()
        except KeyboardInterrupt:
            with guard.held(raise_after=False):
                discarded = _discard_unlearned(model, callback)
                _save_state(model, normalizer, run_dir, replay=True)
                with writing(run_dir / "result.json"):
                    write_json(
                        run_dir / "result.json",
                        {**result("interrupted", None), "timesteps_discarded": discarded},
                    )
            where = (
                f"in the final evaluation, after all {int(model.num_timesteps)} steps"
                if trained
                else ""
            )
            raise TrainingInterrupted(
                run_dir, int(model.num_timesteps), n_timesteps, where
            ) from None
        except RunWriteError as err:
            with guard.held(raise_after=False), contextlib.suppress(OSError):
                write_json(run_dir / "result.json", {**result("failed", None), "error": str(err)})
            raise RunWriteError(
                f"{err}; training stopped at {int(model.num_timesteps)} of {n_timesteps} steps "
                f"(the files saved before in {run_dir} are intact)"
            ) from None
        out = result("complete", final)
        with guard.held(raise_after=False):  # complete: a signal now changes nothing
            with writing(run_dir / "result.json"):
                write_json(run_dir / "result.json", out)
            (run_dir / REPLAY_FILE).unlink(missing_ok=True)
    return out


def _probe(model: Any, normalizer: Any, run_dir: Path) -> None:
    """Write and remove a file of the model's size in ``run_dir`` (before any training)."""
    probe_write(run_dir / f".{MODEL_FILE}.probe", model_state(model))


def train_run(
    config: RunConfig,
    runs_root: Path | str = "runs",
    *,
    progress: bool = True,
    verbose: int = 0,
    command: str | None = None,
    on_start: Callable[[Path], None] | None = None,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
) -> RunResult:
    """Train the agent of ``config`` (from :func:`resolve_config`) and save the run folder.

    The env and the algorithm are built first, so a bad setting raises
    ``CLIError`` before any folder exists. ``on_start(run_dir)`` is called
    once the folder and ``config.yml`` are written, just before training;
    ``on_evaluation`` with each evaluation's history row (``obsgym sweep``
    reports them to Ray Tune). BLAS runs on :func:`obsgym.threads.blas_threads`
    threads (one unless ``OBSGYM_BLAS_THREADS`` says otherwise).

    Raises
    ------
    TrainingInterrupted
        On SIGINT or SIGTERM, after the model at the current step, the
        normaliser statistics, the replay buffer (off-policy) and a
        ``result.json`` with ``status: interrupted`` are saved;
        :func:`resume_run` continues the run.
    RunWriteError
        If a file of the run folder cannot be written (before training if the
        folder cannot take the weights at all; the new folder is then removed).
    """
    with blas_limit():
        torch.set_num_threads(config["torch_threads"])
        set_random_seed(config["seed"])
        venv, normalizer = make_training_env(config)
        try:
            model = _build_model(config, venv, verbose)
            callback = _eval_callback(config, None, normalizer, verbose, on_evaluation)
            _other_callbacks(config)  # a bad callback entry fails here, before any run folder
            run_dir = new_run_dir(Path(runs_root), config["env_id"], config["algo"], config["seed"])
            with run_folder_lock(run_dir):
                model.tensorboard_log = str(run_dir / "tb")
                callback.run_dir = run_dir
                config = dataclasses.replace(
                    config,
                    command=command or " ".join(sys.argv),
                    versions=_versions(),
                    run_dir=str(run_dir),
                )
                try:
                    with writing(run_dir / "config.yml"):
                        write_yaml(run_dir / "config.yml", config.as_dict())
                    _probe(model, normalizer, run_dir)
                except RunWriteError as err:
                    shutil.rmtree(run_dir, ignore_errors=True)  # nothing in it yet
                    raise RunWriteError(f"{err}; nothing was trained") from None
                if on_start is not None:
                    on_start(run_dir)
                result = _learn(
                    model, venv, normalizer, callback, config, run_dir, progress=progress
                )
        finally:
            venv.close()
    return RunResult(run_dir=run_dir, model=model, config=config, result=result)


def _read_interrupted(run_dir: Path, trust: bool) -> tuple[RunConfig, dict[str, Any]]:
    """The config and the ``result.json`` of an interrupted SB3 run (``CLIError`` otherwise)."""
    cfg_path, res_path = run_dir / "config.yml", run_dir / "result.json"
    if not cfg_path.is_file():
        raise CLIError(f"--resume must name a run folder; {run_dir} has no config.yml")
    config = read_run_config(run_dir, trust=trust)
    previous = read_result(run_dir)
    if config.algo not in ALGOS:
        raise CLIError(
            f"--resume continues SB3 runs ({', '.join(ALGOS)}); {run_dir} holds {config.algo!r}"
        )
    status = previous.get("status", "complete")
    if status != "interrupted":
        raise CLIError(
            f"--resume must name an interrupted run; {run_dir} is {status} "
            f"({previous.get('timesteps')} of {config.n_timesteps} steps)"
            if res_path.is_file()
            else f"--resume must name an interrupted run; {run_dir} has no result.json"
        )
    if not (run_dir / MODEL_FILE).is_file():
        raise CLIError(f"--resume: {run_dir / MODEL_FILE} does not exist")
    return config, previous


def resume_run(
    run_dir: Path | str,
    *,
    progress: bool = True,
    verbose: int = 0,
    threads: int | None = None,
    on_start: Callable[[Path], None] | None = None,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
    trust: bool = False,
) -> RunResult:
    """Continue an interrupted run in its folder, from the step it saved, to its budget.

    The model (weights and optimiser states), the normaliser statistics and,
    for off-policy algorithms, the replay buffer are restored; timesteps,
    updates, schedules, the evaluation history and the best model carry on,
    and TensorBoard appends to the same log. The random streams restart from
    the config's seed, so a resumed run is not bitwise the uninterrupted one.
    A run interrupted during its final evaluation is only evaluated.

    ``config.yml`` is read back through the run-folder schema
    (:func:`train.run_config.read_run_config`): a wrapper or callback it names
    outside :data:`train.config.ALLOWED_NAMES` is refused unless ``trust``
    (``--trust-code``).

    Raises
    ------
    CLIError
        If ``run_dir`` is not an interrupted obsgym run, or its files are outside the schema.
    RunFolderBusyError
        If another process trains in ``run_dir`` (its lock is held).
    """
    run_dir = Path(run_dir)
    with blas_limit(), run_folder_lock(run_dir):
        config, previous = _read_interrupted(run_dir, trust)
        if threads is not None:
            config = dataclasses.replace(config, torch_threads=int(threads))
        torch.set_num_threads(config.torch_threads)
        set_random_seed(config.seed)
        venv, normalizer = make_training_env(config)
        try:
            model = load_model(run_dir / MODEL_FILE, config, env=venv)
            model.verbose = verbose
            if normalizer is not None:
                load_normalizer_stats(normalizer, run_dir / NORMALIZER_FILE)
            if isinstance(model, OffPolicyAlgorithm) and (run_dir / REPLAY_FILE).is_file():
                load_replay_buffer(model, run_dir / REPLAY_FILE)
            model.tensorboard_log = str(run_dir / "tb")
            callback = _eval_callback(config, run_dir, normalizer, verbose, on_evaluation)
            callback.restore(run_dir, previous.get("best_validation_db"))
            callback.n_calls = int(model.num_timesteps) // int(config["hyperparams"]["n_envs"])
            _probe(model, normalizer, run_dir)
            if on_start is not None:
                on_start(run_dir)
            result = _learn(
                model,
                venv,
                normalizer,
                callback,
                config,
                run_dir,
                progress=progress,
                previous=previous,
            )
        finally:
            venv.close()
    return RunResult(run_dir=run_dir, model=model, config=config, result=result)
