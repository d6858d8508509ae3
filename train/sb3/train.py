"""``obsgym train``: one SB3 agent on one obsgym id, saved with its exact config.

Read top to bottom (CleanRL-plain):

1. :func:`resolve_config`: the hyperparameter entry of the id (``train/hyperparams/<algo>.yml``,
   ``default`` if the id has none) with the command line's overrides merged in;
2. :func:`make_training_env`: the native vector env (:func:`train.sb3.vec_env.make_vec_env`),
   ``VecMonitor``, then the optional reward transform and ``VecNormalize``;
3. :func:`train_run`: the algorithm, the MSE evaluation callback, ``learn`` with a
   progress bar and TensorBoard logs, and the run folder::

       runs/<env>/<algo>_<seed>_<timestamp>/
           config.yml          the exact config (reload it with train.evaluation.evaluate.load_run)
           model.zip           the final model (best_model.zip: lowest validation MSE)
           vecnormalize.pkl    only if the entry normalises
           eval_history.csv    the evaluation history (also .json)
           result.json         wall time, steps per second, final validation MSE
           tb/                 TensorBoard logs

   ``<env>`` is the id with ``/`` replaced by ``_`` (``obsgym_LTIGain-v0``).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import platform
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from train.config import (
    ALGOS,
    MSE_CALLBACK,
    TRAINER_KEYS,
    CLIError,
    eval_settings,
    hyperparams_path,
    import_class,
    load_hyperparams,
    merge,
    resolve_env_id,
    zoo_entries,
)
from train.io import slug, write_json

__all__ = [
    "DEFAULT_POLICY",
    "VALIDATION_SEED",
    "LinearSchedule",
    "RunResult",
    "algo_class",
    "build_algo_kwargs",
    "make_training_env",
    "resolve_config",
    "train_run",
]

#: First seed of the evaluation callback's episodes (training uses ``seed .. seed + n_envs - 1``,
#: reports start at :data:`train.evaluation.evaluate.REPORT_SEED`).
VALIDATION_SEED = 5_000

DEFAULT_POLICY = {
    "ppo": "MlpPolicy",
    "sac": "MlpPolicy",
    "td3": "MlpPolicy",
    "recurrent-ppo": "MlpLstmPolicy",
}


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


def resolve_config(
    algo: str,
    env_id: str,
    *,
    timesteps: int | None = None,
    seed: int = 0,
    hyperparams: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    hyperparams_file: Path | None = None,
    threads: int = 1,
    validate_distributions: bool = False,
) -> dict[str, Any]:
    """The exact config of a run: shipped hyperparameters plus overrides.

    Parameters
    ----------
    algo : {"ppo", "sac", "td3", "recurrent-ppo"}
    env_id : str
        A registered id (``obsgym/`` may be left out).
    timesteps : int, optional
        Replaces the entry's ``n_timesteps``.
    seed : int
    hyperparams : dict, optional
        Merged into the entry (nested mappings key by key).
    env_kwargs : dict, optional
        Merged into the entry's ``env_kwargs``.
    hyperparams_file : Path, optional
        Instead of ``train/hyperparams/<algo>.yml``.
    threads : int
        ``torch.set_num_threads``.
    validate_distributions : bool
        Keep torch's argument checks of the policy's action distributions
        (:func:`distribution_validation`); off by default, for speed.
    """
    env_id = resolve_env_id(env_id)
    entry, key = load_hyperparams(algo, env_id, hyperparams_file)
    hp = merge(entry, hyperparams or {})
    hp["env_kwargs"] = merge(hp.get("env_kwargs") or {}, env_kwargs or {})
    if timesteps is not None:
        hp["n_timesteps"] = int(timesteps)
    if "n_timesteps" not in hp:
        raise CLIError(
            f"the hyperparameters of {env_id} ({key}) set no n_timesteps; pass --timesteps"
        )
    n_timesteps = int(float(hp["n_timesteps"]))
    if n_timesteps <= 0:
        raise CLIError(f"timesteps must be positive; got {n_timesteps}")
    hp["n_timesteps"] = n_timesteps
    hp.setdefault("n_envs", 1)
    hp.setdefault("policy", DEFAULT_POLICY[algo])
    file = hyperparams_file or hyperparams_path(algo)
    return {
        "algo": algo,
        "env_id": env_id,
        "seed": int(seed),
        "n_timesteps": n_timesteps,
        "hyperparams_file": str(file),
        "hyperparams_key": key,
        "overrides": {"hyperparams": hyperparams or {}, "env_kwargs": env_kwargs or {}},
        "hyperparams": hp,
        "env_kwargs": hp["env_kwargs"],
        "torch_threads": int(threads),
        "validate_distributions": bool(validate_distributions),
        "validation_seed": VALIDATION_SEED,
    }


def make_training_env(config: dict[str, Any]) -> tuple[Any, Any]:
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
    config: dict[str, Any]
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
    """``runs_root/<env>/<algo>_<seed>_<timestamp>`` (a suffix keeps it unique), created."""
    base = Path(runs_root) / slug(env_id)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = base / f"{algo}_{seed}_{stamp}"
    i = 1
    while path.exists():
        path = base / f"{algo}_{seed}_{stamp}-{i}"
        i += 1
    path.mkdir(parents=True)
    return path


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


def train_run(
    config: dict[str, Any],
    runs_root: Path | str = "runs",
    *,
    progress: bool = True,
    verbose: int = 0,
    command: str | None = None,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
) -> RunResult:
    """Train the agent of ``config`` (from :func:`resolve_config`) and save the run folder.

    ``on_evaluation`` is called with each evaluation's history row (``obsgym sweep``
    reports them to Ray Tune).
    """
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from train.sb3.callbacks import MSEEvalCallback

    torch.set_num_threads(config["torch_threads"])
    set_random_seed(config["seed"])
    hp = config["hyperparams"]
    algo, env_id = config["algo"], config["env_id"]
    venv, normalizer = make_training_env(config)
    run_dir = new_run_dir(Path(runs_root), env_id, algo, config["seed"])
    kwargs = build_algo_kwargs(algo, hp, int(np.prod(venv.action_space.shape)))
    try:
        model = algo_class(algo)(
            hp["policy"],
            venv,
            seed=config["seed"],
            device="cpu",
            verbose=verbose,
            tensorboard_log=str(run_dir / "tb"),
            **kwargs,
        )
    except (TypeError, ValueError) as err:
        run_dir.rmdir()
        raise CLIError(f"hyperparameters of {algo}: {err}") from err
    config = dict(
        config, command=command or " ".join(sys.argv), versions=_versions(), run_dir=str(run_dir)
    )
    with open(run_dir / "config.yml", "w", encoding="utf-8") as fh:
        yaml.safe_dump(config, fh, sort_keys=False)
    n_envs = int(hp["n_envs"])
    n_timesteps = config["n_timesteps"]
    # Default: ten evaluations per run, but none more often than every 10k steps.
    eval_freq, n_eval_episodes = eval_settings(hp)  # the entry's MSE callback (or old keys)
    eval_every = eval_freq if eval_freq is not None else max(n_timesteps // 10, 10_000)
    callback = MSEEvalCallback(
        env_id,
        config["env_kwargs"],
        eval_freq=max(eval_every // n_envs, 1),
        n_episodes=n_eval_episodes,
        seed=VALIDATION_SEED,
        run_dir=run_dir,
        normalizer=normalizer,
        policy_io=hp,
        verbose=verbose,
        on_evaluation=on_evaluation,
    )
    # The entry's other callbacks (rl-zoo3's `callback` key), after the MSE one.
    others = [
        import_class(name, "callback")(**kwargs)
        for name, kwargs in zoo_entries(hp.get("callback"), "callback")
        if name != MSE_CALLBACK
    ]
    with distribution_validation(bool(config.get("validate_distributions", False))):
        t0 = time.perf_counter()
        model.learn(
            total_timesteps=n_timesteps,
            callback=[callback, *others],
            progress_bar=progress,
            tb_log_name=algo,
        )
        train_time = time.perf_counter() - t0
        model.save(run_dir / "model.zip")
        if normalizer is not None:
            normalizer.save(str(run_dir / "vecnormalize.pkl"))
        final = callback.evaluate()
    result = {
        "train_time_s": round(train_time, 2),
        "timesteps": int(model.num_timesteps),
        "steps_per_s": round(model.num_timesteps / max(train_time, 1e-9), 1),
        "final_validation": final,
        "best_validation_db": callback.best_db,
        "validation_seeds": [VALIDATION_SEED, VALIDATION_SEED + callback.n_episodes - 1],
    }
    write_json(run_dir / "result.json", result)
    venv.close()
    return RunResult(run_dir=run_dir, model=model, config=config, result=result)
