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
           result.json         status (complete / interrupted), steps, wall time, final MSE
           tb/                 TensorBoard logs

   No file of a run folder is a pickle, and every one is written atomically
   (:func:`train.io.atomic_write`). SIGINT or SIGTERM saves the state at the
   current step (:class:`TrainingInterrupted`); :func:`resume_run` continues it.

   ``<env>`` is the id with ``/`` replaced by ``_`` (``obsgym_LTIGain-v0``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.metadata
import os
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from train.config import (
    ALGOS,
    DEFAULT_POLICY,
    MSE_CALLBACK,
    TRAINER_KEYS,
    VALIDATION_SEED,
    CLIError,
    eval_settings,
    import_class,
    zoo_entries,
)
from train.io import slug, write_json, write_yaml
from train.run_config import RunConfig, read_result, read_run_config
from train.sb3.checkpoint import (
    MODEL_FILE,
    NORMALIZER_FILE,
    REPLAY_FILE,
    load_model,
    load_normalizer_stats,
    load_replay_buffer,
    save_model,
    save_normalizer,
    save_replay_buffer,
)

__all__ = [
    "DEFAULT_POLICY",
    "VALIDATION_SEED",
    "LinearSchedule",
    "RunResult",
    "TrainingInterrupted",
    "algo_class",
    "build_algo_kwargs",
    "make_training_env",
    "new_run_dir",
    "resume_run",
    "train_run",
]


def algo_class(algo: str) -> Any:
    """The SB3 / sb3-contrib class of an algorithm name."""
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    if algo == "sac":
        from stable_baselines3 import SAC

        return SAC
    if algo == "td3":
        from stable_baselines3 import TD3

        return TD3
    if algo == "recurrent-ppo":
        from sb3_contrib import RecurrentPPO

        return RecurrentPPO
    raise CLIError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")


class LinearSchedule:
    """``progress_remaining -> initial * progress_remaining`` (rl-zoo's ``lin_<x>``), picklable."""

    def __init__(self, initial: float) -> None:
        self.initial = float(initial)

    def __call__(self, progress_remaining: float) -> float:
        return self.initial * progress_remaining

    def __repr__(self) -> str:
        return f"lin_{self.initial:g}"


_ACTIVATIONS = {
    "tanh": "Tanh",
    "relu": "ReLU",
    "elu": "ELU",
    "leaky_relu": "LeakyReLU",
    "gelu": "GELU",
    "silu": "SiLU",
}


def _schedule(name: str, value: Any) -> Any:
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            return LinearSchedule(float(value[4:]))
        except ValueError as err:
            raise CLIError(f"{name} must be a number or lin_<number>; got {value!r}") from err
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError as err:
            raise CLIError(f"{name} must be a number or lin_<number>; got {value!r}") from err
    return value


def build_algo_kwargs(algo: str, hyperparams: dict[str, Any], action_dim: int) -> dict[str, Any]:
    """Constructor keyword arguments of the algorithm from a hyperparameter entry.

    Converts ``policy_kwargs.activation_fn`` names to torch classes,
    ``lin_<x>`` learning rates / clip ranges to schedules, ``action_noise``
    mappings to SB3 action noise and ``train_freq`` lists to tuples.
    """
    import torch

    kwargs = {k: v for k, v in hyperparams.items() if k not in TRAINER_KEYS}
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in kwargs:
            kwargs[key] = _schedule(key, kwargs[key])
    policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
    act = policy_kwargs.get("activation_fn")
    if isinstance(act, str):
        if act not in _ACTIVATIONS:
            raise CLIError(
                f"policy_kwargs.activation_fn must be one of {', '.join(_ACTIVATIONS)}; got {act!r}"
            )
        policy_kwargs["activation_fn"] = getattr(torch.nn, _ACTIVATIONS[act])
    if policy_kwargs:
        kwargs["policy_kwargs"] = policy_kwargs
    noise = kwargs.get("action_noise")
    if isinstance(noise, dict):
        from stable_baselines3.common.noise import NormalActionNoise

        if noise.get("type", "normal") != "normal":
            raise CLIError(f"action_noise type must be 'normal'; got {noise.get('type')!r}")
        std = float(noise.get("std", 0.1))
        kwargs["action_noise"] = NormalActionNoise(np.zeros(action_dim), std * np.ones(action_dim))
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs


def make_training_env(config: RunConfig) -> tuple[Any, Any]:
    """The training VecEnv of a config and its ``VecNormalize`` (or None)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from train.sb3.vec_env import make_vec_env
    from train.sb3.wrappers import make_training_wrappers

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
    base.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{algo}_{seed}_{stamp}"
    for i in range(100_000):
        path = base / (name if i == 0 else f"{name}-{i}")
        try:
            os.mkdir(path)
        except FileExistsError:
            continue
        return path
    raise CLIError(f"runs-dir {base} holds 100000 runs named {name}*; choose another --runs-dir")


@contextlib.contextmanager
def distribution_validation(enabled: bool) -> Iterator[None]:
    """Turn torch's argument validation of distributions on or off, restored on exit.

    torch checks the parameters and samples of every distribution it builds
    (``Distribution.set_default_validate_args``). For SB3's Gaussian policies
    that is a few constraint checks per rollout step and minibatch; without
    them PPO's ``learn`` on LTIGain ran 14 % faster on the native path here
    (docs/performance.md). The
    checks catch NaN policy outputs; obsgym's envs reject a NaN action with a
    ``ValueError`` of their own, so training turns them off unless asked.
    """
    from torch.distributions import Distribution

    previous = Distribution._validate_args
    Distribution.set_default_validate_args(enabled)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(previous)


class TrainingInterrupted(Exception):
    """Training stopped by SIGINT or SIGTERM; the run folder holds its state at that step.

    Attributes
    ----------
    run_dir : Path
    timesteps : int
        Steps done (saved in ``model.pt`` and ``result.json``).
    n_timesteps : int
        The run's budget.
    """

    def __init__(self, run_dir: Path, timesteps: int, n_timesteps: int) -> None:
        super().__init__(
            f"interrupted at {timesteps} of {n_timesteps} steps; model and result.json "
            f"saved in {run_dir}; continue with `obsgym train --resume {run_dir}`"
        )
        self.run_dir, self.timesteps, self.n_timesteps = run_dir, timesteps, n_timesteps


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` as SIGINT does (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Ignore SIGINT and SIGTERM within the block (a save is not cut short; main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _is_off_policy(model: Any) -> bool:
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    return isinstance(model, OffPolicyAlgorithm)


def _save_state(model: Any, normalizer: Any, run_dir: Path, *, replay: bool) -> None:
    """The model, normaliser statistics and (``replay``) replay buffer, each saved atomically."""
    save_model(model, run_dir / MODEL_FILE)
    if normalizer is not None:
        save_normalizer(normalizer, run_dir / NORMALIZER_FILE)
    if replay and _is_off_policy(model):
        save_replay_buffer(model, run_dir / REPLAY_FILE)


def _eval_callback(
    config: RunConfig,
    run_dir: Path | None,
    normalizer: Any,
    verbose: int,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
) -> Any:
    from train.sb3.callbacks import MSEEvalCallback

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


def _learn(
    model: Any,
    venv: Any,
    normalizer: Any,
    callback: Any,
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

    try:
        with (
            _sigterm_as_interrupt(),
            distribution_validation(bool(config.get("validate_distributions", False))),
        ):
            remaining = n_timesteps - int(model.num_timesteps)
            if remaining > 0:
                model.learn(
                    total_timesteps=remaining,
                    callback=[callback, *others],
                    progress_bar=progress,
                    tb_log_name=algo,
                    reset_num_timesteps=start_steps == 0,
                )
            callback.rollout_start_timesteps = int(model.num_timesteps)  # all learned from
            with _signals_deferred():
                _save_state(model, normalizer, run_dir, replay=False)
            final = callback.evaluate()
    except KeyboardInterrupt:
        with _signals_deferred():
            discarded = 0
            if not _is_off_policy(model) and callback.rollout_start_timesteps is not None:
                # The weights are those of the last update: the steps of the partial
                # rollout were not learned from, so they are not counted as done.
                discarded = int(model.num_timesteps) - callback.rollout_start_timesteps
                model.num_timesteps = callback.rollout_start_timesteps
            elif _is_off_policy(model) and not model.replay_buffer.full:
                # A signal between env.step and storing its transition: count what is stored.
                stored = int(model.replay_buffer.pos) * int(model.n_envs)
                discarded = int(model.num_timesteps) - stored
                model.num_timesteps = stored
            _save_state(model, normalizer, run_dir, replay=True)
            write_json(
                run_dir / "result.json",
                {**result("interrupted", None), "timesteps_discarded": discarded},
            )
        raise TrainingInterrupted(run_dir, int(model.num_timesteps), n_timesteps) from None
    out = result("complete", final)
    with _signals_deferred():
        write_json(run_dir / "result.json", out)
        (run_dir / REPLAY_FILE).unlink(missing_ok=True)
    return out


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
    """Train the agent of ``config`` (:func:`train.run_config.resolve_run_config`), save the run.

    ``on_evaluation`` is called with each evaluation's history row (``obsgym sweep``
    reports them to Ray Tune).

    The env and the algorithm are built first, so a bad setting raises
    ``CLIError`` before any folder exists. ``on_start(run_dir)`` is called
    once the folder and ``config.yml`` are written, just before training;
    ``on_evaluation`` with each evaluation's history row (``obsgym sweep``
    reports them to Ray Tune).

    Raises
    ------
    TrainingInterrupted
        On SIGINT or SIGTERM, after the model at the current step, the
        normaliser statistics, the replay buffer (off-policy) and a
        ``result.json`` with ``status: interrupted`` are saved;
        :func:`resume_run` continues the run.
    """
    import torch
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(config["torch_threads"])
    set_random_seed(config["seed"])
    venv, normalizer = make_training_env(config)
    try:
        model = _build_model(config, venv, verbose)
        callback = _eval_callback(config, None, normalizer, verbose, on_evaluation)
        _other_callbacks(config)  # a bad callback entry fails here, before any run folder
    except BaseException:
        venv.close()
        raise
    run_dir = new_run_dir(Path(runs_root), config["env_id"], config["algo"], config["seed"])
    model.tensorboard_log = str(run_dir / "tb")
    callback.run_dir = run_dir
    config = dataclasses.replace(
        config, command=command or " ".join(sys.argv), versions=_versions(), run_dir=str(run_dir)
    )
    write_yaml(run_dir / "config.yml", config.as_dict())
    if on_start is not None:
        on_start(run_dir)
    try:
        result = _learn(model, venv, normalizer, callback, config, run_dir, progress=progress)
    finally:
        venv.close()
    return RunResult(run_dir=run_dir, model=model, config=config, result=result)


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

    ``config.yml`` is read back through the run-folder schema
    (:func:`train.run_config.read_run_config`): a wrapper or callback it names
    outside :data:`train.config.ALLOWED_NAMES` is refused unless ``trust``
    (``--trust-code``).

    Raises
    ------
    CLIError
        If ``run_dir`` is not an interrupted obsgym run, or its files are outside the schema.
    """
    import torch
    from stable_baselines3.common.utils import set_random_seed

    run_dir = Path(run_dir)
    cfg_path, res_path, model_path = (
        run_dir / "config.yml",
        run_dir / "result.json",
        run_dir / MODEL_FILE,
    )
    if not cfg_path.is_file():
        raise CLIError(f"--resume must name a run folder; {run_dir} has no config.yml")
    config = read_run_config(run_dir, trust=trust)
    previous = read_result(run_dir)
    if config.algo not in ALGOS:
        raise CLIError(
            f"--resume continues SB3 runs ({', '.join(ALGOS)}); {run_dir} holds {config.algo!r}"
        )
    if previous.get("status", "complete") != "interrupted":
        raise CLIError(
            f"--resume must name an interrupted run; {run_dir} is complete "
            f"({previous.get('timesteps')} of {config.n_timesteps} steps)"
            if res_path.is_file()
            else f"--resume must name an interrupted run; {run_dir} has no result.json"
        )
    if not model_path.is_file():
        raise CLIError(f"--resume: {model_path} does not exist")
    if threads is not None:
        config = dataclasses.replace(config, torch_threads=int(threads))
    torch.set_num_threads(config.torch_threads)
    set_random_seed(config.seed)
    venv, normalizer = make_training_env(config)
    try:
        model = load_model(model_path, config, env=venv)
        model.verbose = verbose
        if normalizer is not None:
            load_normalizer_stats(normalizer, run_dir / NORMALIZER_FILE)
        if _is_off_policy(model) and (run_dir / REPLAY_FILE).is_file():
            load_replay_buffer(model, run_dir / REPLAY_FILE)
        model.tensorboard_log = str(run_dir / "tb")
        callback = _eval_callback(config, run_dir, normalizer, verbose, on_evaluation)
        callback.restore(run_dir, previous.get("best_validation_db"))
        callback.n_calls = int(model.num_timesteps) // int(config["hyperparams"]["n_envs"])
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
