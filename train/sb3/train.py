"""``obsgym train``: one SB3 agent on one obsgym id, saved with its exact config.

1. :func:`train.runs.config.resolve_run_config`: the id's hyperparameter entry
   (``train/hyperparams/<algo>.yml``, else ``default``) with the command line's overrides;
2. :func:`make_training_env`: the native vector env, ``VecMonitor``, the entry's wrappers,
   ``VecNormalize`` if asked, and outermost :class:`ActionLog` (the actions stepped with);
3. :class:`SB3Trainer`: the algorithm, the MSE evaluation callback and ``learn`` (progress
   bar, TensorBoard), behind :mod:`train.runs.lifecycle` (run folder, checkpoints,
   interrupts, resume); it adds ``model.pt``, ``best_model.pt`` (:mod:`train.sb3.checkpoint`)
   and, if the entry normalises, ``vecnormalize.npz`` and ``best_vecnormalize.npz``.

A boundary is the start of a rollout, where the weights are those of the last update.
The training state there holds the model with its optimisers, the random streams (torch,
numpy, Python, the action space's), the callback's history, best MSE and counters, the
replay buffer (off-policy), the LSTM states (RecurrentPPO) and the actions since the env's
reset. A new env built from the config's seed is stepped through those actions, so its
episodes, wrappers, ``VecMonitor`` and ``VecNormalize`` statistics come out as they were
and a resumed run ends with the weights of the uninterrupted one.

The budget is counted as SB3 counts it: training stops at the first update at or after
``n_timesteps`` (PPO trains whole rollouts of ``n_steps * n_envs`` steps, so it may end a
little past it); the progress bar, the last evaluation and ``result.json`` give that step.
"""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit
from stable_baselines3.common.utils import configure_logger, set_random_seed
from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor, VecNormalize
from torch.distributions import Distribution
from tqdm.rich import tqdm

from train.config import ALGOS, VALIDATION_SEED
from train.entries import eval_settings
from train.errors import ConfigError, RunFolderError
from train.names import MSE_CALLBACK, import_class, zoo_entries
from train.runs import lifecycle
from train.runs.checkpoint import random_state, set_random_state
from train.runs.config import RunConfig
from train.runs.lifecycle import RunResult
from train.sb3.algorithms import algo_class, build_algo_kwargs
from train.sb3.callbacks import MSEEvalCallback
from train.sb3.checkpoint import (
    MODEL_FILE,
    NORMALIZER_FILE,
    load_model_state,
    load_replay_state,
    model_state,
    replay_bytes,
    replay_state,
    save_model,
    save_normalizer,
)
from train.sb3.vec_env import make_vec_env
from train.sb3.wrappers import make_training_wrappers

__all__ = [
    "ActionLog",
    "RunResult",
    "SB3Trainer",
    "algo_class",
    "build_algo_kwargs",
    "distribution_validation",
    "make_training_env",
    "planned_timesteps",
    "resume_run",
    "train_run",
]


class ActionLog(VecEnvWrapper):
    """A pass-through ``VecEnv`` wrapper that records every action batch it is stepped with.

    With the seed of its first reset, the actions are all an env's state depends
    on: :meth:`replay` steps a new env of the same config through them.

    Attributes
    ----------
    n_steps : int
        Batches recorded since the reset.
    """

    def __init__(self, venv: Any) -> None:
        super().__init__(venv)
        self._actions = np.zeros((0, 0), dtype=np.float32)
        self.n_steps = 0

    @property
    def actions(self) -> np.ndarray:
        """The recorded batches, shape (n_steps, n_envs, ...)."""
        return self._actions[: self.n_steps]

    def reset(self) -> Any:
        self.n_steps = 0
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if self.n_steps == 0 and self._actions.shape[1:] != actions.shape:
            self._actions = np.zeros((64, *actions.shape), actions.dtype)
        elif self.n_steps == len(self._actions):
            self._actions = np.concatenate([self._actions, np.zeros_like(self._actions)])
        self._actions[self.n_steps] = actions
        self.n_steps += 1
        self.venv.step_async(actions)

    def step_wait(self) -> Any:
        return self.venv.step_wait()

    def replay(self, actions: np.ndarray) -> tuple[Any, np.ndarray]:
        """Reset and step through ``actions``; the last observation and dones."""
        obs = self.reset()
        dones = np.ones(self.num_envs, dtype=bool)
        for batch in actions:
            self.step_async(batch)
            obs, _, dones, _ = self.step_wait()
        return obs, dones


def make_training_env(config: RunConfig) -> tuple[Any, Any]:
    """The training VecEnv of a config and its ``VecNormalize`` (or None)."""
    hp = config.hyperparams
    try:
        venv = make_vec_env(
            config.env_id, n_envs=int(hp["n_envs"]), seed=config.seed, env_kwargs=config.env_kwargs
        )
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env_kwargs of {config.env_id}: {err}") from err
    venv = VecMonitor(venv)
    venv = make_training_wrappers(venv, hp)  # the policy's wrappers, then reward transforms
    normalizer = None
    norm = hp.get("normalize")
    if norm:
        norm_kwargs = dict(norm) if isinstance(norm, dict) else {}
        norm_kwargs.setdefault("gamma", float(hp.get("gamma", 0.99)))
        normalizer = VecNormalize(venv, **norm_kwargs)
        venv = normalizer
    return ActionLog(venv), normalizer


@contextlib.contextmanager
def distribution_validation(enabled: bool) -> Iterator[None]:
    """Turn torch's argument validation of distributions on or off, restored on exit.

    torch checks every distribution's parameters and samples (a few constraint checks per
    rollout step and minibatch for SB3's Gaussian policies). They catch NaN policy
    outputs, which obsgym's envs reject with a ``ValueError`` of their own, so training
    turns them off unless asked.
    """
    previous = Distribution._validate_args
    Distribution.set_default_validate_args(enabled)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(previous)


def planned_timesteps(model: Any, budget: int) -> int:
    """The step at which ``model.learn`` stops for ``budget``, counted from its current step.

    SB3 checks the budget between updates: on-policy algorithms collect rollouts of
    ``n_steps * n_envs`` steps, off-policy ones ``train_freq`` steps of every env (one
    step of each if the frequency is in episodes).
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


class _Boundary(BaseCallback):
    """Calls ``boundary()`` at the start of every rollout (after the evaluation due there)."""

    def __init__(self, boundary: Callable[[], None]) -> None:
        super().__init__()
        self.boundary = boundary

    def _on_rollout_start(self) -> None:
        self.boundary()

    def _on_step(self) -> bool:
        return True


def _eval_callback(
    config: RunConfig,
    normalizer: Any,
    verbose: int,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
) -> MSEEvalCallback:
    hp = config.hyperparams
    n_envs = int(hp["n_envs"])
    # Default: ten evaluations per run, but none more often than every 10k steps;
    # eval_freq <= 0: no periodic evaluation (the final one only).
    eval_freq, n_eval_episodes = eval_settings(hp)  # the entry's MSE callback (or old keys)
    eval_every = eval_freq if eval_freq is not None else max(config.n_timesteps // 10, 10_000)
    return MSEEvalCallback(
        config.env_id,
        config.env_kwargs,
        eval_freq=max(eval_every // n_envs, 1) if eval_every > 0 else 0,
        n_episodes=n_eval_episodes,
        seed=VALIDATION_SEED,
        normalizer=normalizer,
        policy_io=hp,
        verbose=verbose,
        on_evaluation=on_evaluation,
        budget=int(config.n_timesteps),
    )


def _other_callbacks(config: RunConfig) -> list[Any]:
    """The entry's other callbacks (rl-zoo3's ``callback`` key), run after the MSE one."""
    return [
        import_class(name, "callback")(**kwargs)
        for name, kwargs in zoo_entries(config.hyperparams.get("callback"), "callback")
        if name != MSE_CALLBACK
    ]


def _build_model(config: RunConfig, venv: Any, verbose: int) -> Any:
    """The algorithm of ``config`` on ``venv``; a ``ConfigError`` if SB3 refuses its arguments."""
    hp = config.hyperparams
    kwargs = build_algo_kwargs(config.algo, hp, int(np.prod(venv.action_space.shape)))
    try:
        return algo_class(config.algo)(
            hp["policy"], venv, seed=config.seed, device="cpu", verbose=verbose, **kwargs
        )
    except (TypeError, ValueError, AssertionError, KeyError) as err:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ConfigError(f"hyperparameters of {config.algo}: {reason}") from None


class SB3Trainer:
    """PPO, SAC, TD3 or RecurrentPPO on an obsgym id (a :class:`train.runs.lifecycle.Trainer`).

    Parameters
    ----------
    config : RunConfig
    progress : bool
        Show a progress bar.
    verbose : int
        SB3's verbosity.
    on_evaluation : callable, optional
        Called with each evaluation's history row (``obsgym sweep`` reports them to Ray Tune).
    """

    state_format = "obsgym-sb3-state/1"

    def __init__(
        self,
        config: RunConfig,
        *,
        progress: bool = True,
        verbose: int = 0,
        on_evaluation: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.config, self.progress = config, progress
        set_random_seed(config.seed)
        self.venv, self.normalizer = make_training_env(config)
        try:
            self.model = _build_model(config, self.venv, verbose)
            self.callback = _eval_callback(config, self.normalizer, verbose, on_evaluation)
            self.others = _other_callbacks(config)  # a bad entry fails here, before any folder
        except BaseException:
            self.venv.close()
            raise
        self.run_dir: Path | None = None
        self.time_before, self.resumes = 0.0, 0
        self._t0 = time.perf_counter()
        self._start_steps = 0

    @property
    def timesteps(self) -> int:
        return int(self.model.num_timesteps)

    def facts(self) -> dict[str, Any]:
        return {}

    def state_bytes(self) -> int:
        """The model with its optimisers' moments, the actions of the budget, the replay buffer."""
        params = sum(p.numel() * p.element_size() for p in self.model.policy.parameters())
        budget_batches = (
            planned_timesteps(self.model, self.config.n_timesteps) // self.venv.num_envs
        )
        action = np.zeros(self.venv.action_space.shape, np.float32)
        actions = budget_batches * self.venv.num_envs * action.nbytes
        buffer = replay_bytes(self.model) if isinstance(self.model, OffPolicyAlgorithm) else 0
        return 3 * params + actions + buffer + (1 << 16)

    def open(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.model.tensorboard_log = str(run_dir / "tb")
        self.callback.run_dir = run_dir
        if self.callback.history:
            self.callback.write_history(run_dir)

    # ------------------------------------------------------------------ the training state
    def state(self) -> dict[str, Any]:
        model = self.model
        space_rng = model.action_space.np_random.bit_generator.state
        state: dict[str, Any] = {
            "format": self.state_format,
            "model": model_state(model, optimizers=True),
            "random": {**random_state(), "action_space": space_rng},
            "actions": torch.from_numpy(np.ascontiguousarray(self.venv.actions)),
            "callback": self.callback.state(),
            "progress_remaining": float(model._current_progress_remaining),
            "train_time_s": self.time_before + time.perf_counter() - self._t0,
            "resumes": self.resumes,
        }
        if isinstance(model, OffPolicyAlgorithm):
            state["replay"] = replay_state(model)
        lstm = getattr(model, "_last_lstm_states", None)
        if lstm is not None:
            state["lstm"] = {"pi": list(lstm.pi), "vf": list(lstm.vf)}
        return state

    def restore(self, state: dict[str, Any], path: Path) -> None:
        model = self.model
        load_model_state(model, state["model"], self.config, path)
        try:
            actions = state["actions"].numpy()
            if isinstance(model, OffPolicyAlgorithm):
                load_replay_state(model, state["replay"], path)
            if len(actions):
                model._last_obs, model._last_episode_starts = self.venv.replay(actions)
                if self.normalizer is not None and isinstance(model, OffPolicyAlgorithm):
                    model._last_original_obs = self.normalizer.get_original_obs()
            if "lstm" in state:
                lstm = model._last_lstm_states
                model._last_lstm_states = type(lstm)(
                    tuple(state["lstm"]["pi"]), tuple(state["lstm"]["vf"])
                )
            model._current_progress_remaining = float(state["progress_remaining"])
            self.callback.load_state(state["callback"])
            self.time_before = float(state["train_time_s"])
            self.resumes = int(state["resumes"]) + 1
            model.action_space.np_random.bit_generator.state = state["random"]["action_space"]
        except (KeyError, TypeError, ValueError, AttributeError, AssertionError) as err:
            raise RunFolderError(f"{path} does not fit the run ({err!r:.200})") from None
        set_random_state(state["random"], path)  # last: nothing draws from them after
        self._t0 = time.perf_counter()

    # -------------------------------------------------------------------------- training
    def learn(self, boundary: Callable[[], None]) -> None:
        model, budget = self.model, self.config.n_timesteps
        self._start_steps = self.timesteps
        with distribution_validation(self.config.validate_distributions):
            if budget - self.timesteps > 0:
                bar = [_ProgressBar(budget)] if self.progress else []
                model.learn(
                    total_timesteps=budget - self.timesteps,
                    callback=[self.callback, *self.others, *bar, _Boundary(boundary)],
                    tb_log_name=self.config.algo,
                    reset_num_timesteps=self.timesteps == 0,
                )
            else:  # resumed after the last update: the logger and callback learn never set
                model.set_logger(
                    configure_logger(model.verbose, model.tensorboard_log, self.config.algo, False)
                )
                self.callback.init_callback(model)

    def save_agent(self) -> None:
        assert self.run_dir is not None
        save_model(self.model, self.run_dir / MODEL_FILE)
        if self.normalizer is not None:
            save_normalizer(self.normalizer, self.run_dir / NORMALIZER_FILE)

    def evaluate(self) -> dict[str, Any]:
        with distribution_validation(self.config.validate_distributions):
            return self.callback.evaluate()

    def result(self, status: str, final: dict[str, Any] | None) -> dict[str, Any]:
        elapsed = time.perf_counter() - self._t0
        return {
            "status": status,
            "timesteps": self.timesteps,
            "n_timesteps": self.config.n_timesteps,
            "train_time_s": round(self.time_before + elapsed, 2),
            "steps_per_s": round((self.timesteps - self._start_steps) / max(elapsed, 1e-9), 1),
            "resumes": self.resumes,
            "final_validation": final,
            "best_validation_db": self.callback.best_db,
            "validation_seeds": [VALIDATION_SEED, VALIDATION_SEED + self.callback.n_episodes - 1],
        }

    def close(self) -> None:
        self.venv.close()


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
    """Train the agent of ``config`` and save its run folder (the lifecycle's ``train_run``).

    ``on_start(run_dir)`` is called once the folder and ``config.yml`` are
    written, just before training; ``on_evaluation`` with each evaluation's
    history row.

    Raises
    ------
    TrainingInterrupted
        On SIGINT or SIGTERM, at the next rollout's start (or at once in the
        final evaluation), once the training state, the model and a
        ``result.json`` with ``status: interrupted`` are saved.
    RunWriteError
        If a file of the run folder cannot be written.
    """
    build = functools.partial(
        SB3Trainer, progress=progress, verbose=verbose, on_evaluation=on_evaluation
    )
    return lifecycle.train_run(build, config, runs_root, command=command, on_start=on_start)


def resume_run(
    run_dir: Path | str,
    *,
    progress: bool = True,
    verbose: int = 0,
    threads: int | None = None,
    checkpoint_every: float | None = None,
    on_start: Callable[[Path], None] | None = None,
    on_evaluation: Callable[[dict[str, Any]], None] | None = None,
    trust: bool = False,
) -> RunResult:
    """Continue an SB3 run from its training state to its budget (the lifecycle's ``resume_run``).

    The resumed run ends with the weights of the uninterrupted one; TensorBoard
    appends to the same log. ``trust`` admits wrapper and callback names outside
    :data:`train.names.ALLOWED_NAMES` (``--trust-code``).

    Raises
    ------
    ConfigError
        If ``run_dir`` is not an unfinished SB3 run, or its files are outside the schema.
    RunFolderBusyError
        If another process trains in ``run_dir`` (its lock is held).
    """
    build = functools.partial(
        SB3Trainer, progress=progress, verbose=verbose, on_evaluation=on_evaluation
    )
    return lifecycle.resume_run(
        build,
        run_dir,
        algos=ALGOS,
        threads=threads,
        checkpoint_every=checkpoint_every,
        on_start=on_start,
        trust=trust,
    )
