"""A trained supervised model behind SB3's ``predict``, batched over the env's rows.

:class:`LearnedPolicy` is :class:`train.evaluation.policies.BaselinePolicy`
(same decoding of observations, same encoding of estimates as actions, so the
env scores exactly what the model outputs, up to the same float32 rounding and
action clipping) with one change: instead of one runner per row stepped in a
Python loop, it steps the model once per call on all rows, keeping a batched
recurrent state; rows where ``episode_start`` is True restart from the initial
state. The result equals :meth:`LearnedEstimator.step` per row.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from obsgym.reference import EstimatorSpec
from train.evaluation.policies import BaselinePolicy
from train.supervised.runner import LearnedEstimator

__all__ = ["LearnedPolicy", "estimator_spec"]


def estimator_spec(estimator: LearnedEstimator, description: str = "") -> EstimatorSpec:
    """An :class:`~obsgym.reference.EstimatorSpec` whose ``build`` returns ``estimator``."""

    def build(phase: int = 0) -> LearnedEstimator:
        return estimator

    return EstimatorSpec(estimator.name, estimator.form, description or estimator.name, build)


class LearnedPolicy(BaselinePolicy):
    """SB3-style ``predict`` around a :class:`LearnedEstimator` on an obsgym Estimate env.

    Parameters
    ----------
    estimator : LearnedEstimator
    env : gym.Env or VectorEnv or VecEnv
        The Estimate env (its dimensions must be the model's).
    """

    def __init__(self, estimator: LearnedEstimator, env: Any) -> None:
        super().__init__(estimator_spec(estimator), env)
        core = self.cores[0]
        estimator.check_dims(core.n, core.m, core.p, "the env")
        self.estimator = estimator
        self._state: tuple[torch.Tensor, ...] | None = None
        self._n_rows = 0

    def reset(self) -> None:
        super().reset()
        self._state = None

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """One step of the model on every row; returns ``(actions, state)``."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        if single:
            obs = obs[None]
        N = len(obs)
        est = self.estimator
        module = est.module
        fresh = module.initial_state(N)
        if self._state is None or self._n_rows != N:
            self._state, self._n_rows = fresh, N
        elif episode_start is not None:
            starts = torch.tensor(np.broadcast_to(np.asarray(episode_start, dtype=bool), (N,)))
            if bool(starts.any()):
                self._state = tuple(
                    torch.where(_rows(starts, s), f, s) for s, f in zip(self._state, fresh)
                )
        y, u, mask = self.decode(obs)
        with torch.no_grad():
            x_hat, self._state = module(
                est._tensor(y[:, None]),
                est._tensor(u[:, None]),
                est._tensor(mask[:, None], torch.bool),
                self._state,
            )
        actions = self.encode(np.asarray(x_hat[:, 0].cpu().numpy(), dtype=np.float64))
        return (actions[0] if single else actions), state


def _rows(starts: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """``starts`` (N,) broadcast to a state tensor: (N, d), or (layers, N, d) for a GRU's ``h``."""
    if like.dim() == 3:
        return starts[None, :, None]
    return starts[:, None]
