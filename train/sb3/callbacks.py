"""The evaluation callback: MSE in dB against ``mse_ref`` on held-out seeded episodes.

Every ``eval_freq`` calls :func:`train.sb3.rollout.rollout` (the reports' code) runs on
``n_episodes`` episodes seeded ``seed, seed + 1, ...`` (validation seeds, disjoint from
the training and report seeds); the callback logs ``eval/mse_db``, its interval,
``eval/mean_reward`` and ``eval/diverged``, appends a row to ``eval_history.csv`` /
``.json`` and keeps the model of lowest MSE as ``best_model.pt``
(:func:`train.sb3.checkpoint.save_model`; normaliser statistics in
``best_vecnormalize.npz``), each file written atomically.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from train.io import atomic_write
from train.runs.files import writing
from train.runs.records import write_history
from train.sb3.checkpoint import BEST_FILE, BEST_NORMALIZER_FILE, save_model, save_normalizer
from train.sb3.rollout import rollout, summarize

__all__ = ["HISTORY_FIELDS", "MSEEvalCallback"]

HISTORY_FIELDS = (
    "timesteps",
    "wall_time_s",
    "mse_db",
    "ci_low_db",
    "ci_high_db",
    "mean_return",
    "diverged",
    "n_episodes",
)


#: TensorBoard tags of the summary's numbers, in the order they are recorded.
_LOGGED = (
    ("eval/mse_db", "mse_db"),
    ("eval/mse_db_ci_low", "ci_low_db"),
    ("eval/mse_db_ci_high", "ci_high_db"),
    ("eval/mean_reward", "mean_return"),
    ("eval/diverged", "diverged"),
)


class MSEEvalCallback(BaseCallback):
    """Evaluate the model's MSE in dB every ``eval_freq`` calls (one call = one step of every env).

    Parameters
    ----------
    env_id : str
    env_kwargs : dict
        As for training.
    eval_freq : int
        Calls between evaluations (``<= 0``: no periodic evaluation, only when
        :meth:`evaluate` is called).
    n_episodes : int
    seed : int
        First validation seed.
    run_dir : Path, optional
        Where the history and ``best_model.pt`` go (nothing is written if None).
    normalizer : VecNormalize, optional
        The training env's ``VecNormalize`` (its observation statistics are used, frozen).
    policy_io : dict, optional
        The hyperparameters naming the policy's wrappers
        (:func:`train.sb3.wrappers.make_policy_io`).
    on_evaluation : callable, optional
        Called with each history row after it is recorded (``obsgym sweep`` reports it to Tune).
    budget : int, optional
        The run's budget in steps: no periodic evaluation at or after it (the
        trainer's final evaluation is the last point of the history, once).

    Notes
    -----
    On-policy algorithms (PPO, RecurrentPPO) update once per rollout: an evaluation due
    inside a rollout runs when the next one starts, scoring the model updated on every
    step it is labelled with. Off-policy algorithms are evaluated at once.
    """

    #: The model of lowest MSE in ``run_dir``: ``.pt``, obsgym's weights-only format (with
    #: ``best_vecnormalize.npz``); ``.zip``, SB3's own ``model.save`` (rl-zoo3's layout).
    best_model_name = BEST_FILE

    def __init__(
        self,
        env_id: str,
        env_kwargs: dict[str, Any],
        eval_freq: int,
        n_episodes: int,
        seed: int,
        run_dir: Path | None = None,
        normalizer: VecNormalize | None = None,
        policy_io: dict[str, Any] | None = None,
        verbose: int = 0,
        on_evaluation: Callable[[dict[str, Any]], None] | None = None,
        budget: int | None = None,
    ) -> None:
        super().__init__(verbose)
        self.env_id, self.env_kwargs = env_id, dict(env_kwargs)
        self.eval_freq, self.n_episodes, self.seed = int(eval_freq), int(n_episodes), int(seed)
        self.run_dir = run_dir
        self.normalizer = normalizer
        self.policy_io = policy_io
        self.on_evaluation = on_evaluation
        self.history: list[dict[str, Any]] = []
        self.best_db = float("inf")
        self.budget = budget
        self._due = False
        self._t0 = time.perf_counter()

    #: Defer an evaluation due inside an on-policy rollout to the next rollout's start.
    defer_to_rollout_start = True

    def _on_rollout_start(self) -> None:
        if self._due:
            self._due = False
            self.evaluate()

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            if self.budget is not None and self.model.num_timesteps >= self.budget:
                return True  # the final evaluation scores this model
            if self.defer_to_rollout_start and isinstance(self.model, OnPolicyAlgorithm):
                self._due = True
            else:
                self.evaluate()
        return True

    def evaluate(self) -> dict[str, Any]:
        """Evaluate now; log, record, save the model if best so far; returns the history row."""
        r = rollout(
            self.model,
            self.env_id,
            self.n_episodes,
            self.seed,
            self.env_kwargs,
            normalizer=self.normalizer,
            policy_io=self.policy_io,
        )
        s = summarize(r)
        row = {
            "timesteps": int(self.model.num_timesteps),
            "wall_time_s": round(time.perf_counter() - self._t0, 3),
            **{key: s[key] for key in HISTORY_FIELDS[2:]},
        }
        self.history.append(row)
        for tag, key in _LOGGED:
            self.logger.record(tag, s[key])
        if self.verbose:
            print(
                f"eval at {row['timesteps']} steps: {s['mse_db']:+.3f} dB "
                f"[{s['ci_low_db']:+.3f}, {s['ci_high_db']:+.3f}] vs mse_ref"
            )
        if self.run_dir is not None:
            self.write_history(self.run_dir)
            if s["mse_db"] < self.best_db:
                self._save_best()
        self.best_db = min(self.best_db, s["mse_db"])
        if self.on_evaluation is not None:
            self.on_evaluation(row)
        return row

    def _save_best(self) -> None:
        assert self.run_dir is not None
        path = self.run_dir / self.best_model_name
        if path.suffix == ".pt":
            save_model(self.model, path)
            if self.normalizer is not None:
                save_normalizer(self.normalizer, self.run_dir / BEST_NORMALIZER_FILE)
        else:
            with writing(path), atomic_write(path) as tmp, open(tmp, "wb") as fh:
                self.model.save(fh)

    def write_history(self, run_dir: Path) -> None:
        """Write ``eval_history.csv`` and ``eval_history.json`` (atomically)."""
        write_history(run_dir, self.history, HISTORY_FIELDS)

    def state(self) -> dict[str, Any]:
        """The history, best MSE and counters: what a resumed training continues from."""
        return {
            "history": [dict(row) for row in self.history],
            "best_db": float(self.best_db),
            "n_calls": int(self.n_calls),
            "due": bool(self._due),
            "wall_time_s": time.perf_counter() - self._t0,
        }

    def load_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state` (``obsgym train --resume``)."""
        self.history = [dict(row) for row in state["history"]]
        self.best_db = float(state["best_db"])
        self.n_calls = int(state["n_calls"])
        self._due = bool(state["due"])
        self._t0 = time.perf_counter() - float(state["wall_time_s"])
