"""A trained supervised model behind SB3's ``predict``, batched over the env's rows.

:func:`learned_policy` picks the adapter the env needs. Every adapter steps the model once per
call on all rows, with a batched recurrent state; rows where ``episode_start`` is True (and all
rows on the first call and after ``reset``) restart from the model's initial state.

**Estimate envs.** :class:`LearnedPolicy` is :class:`train.sb3.policies.BaselinePolicy` (same
decoding of observations and encoding of estimates as actions, so the env scores exactly what
the model outputs, up to float32 rounding and action clipping) with the model stepped on all
rows at once. The result equals :meth:`LearnedEstimator.step` per row.

**Gain envs, KalmanNet.** :class:`LearnedGainPolicy`: the env's own observer (its nominal model:
on an uncertain id, a known but wrong one) predicts and updates, KalmanNet only supplies
``K[k]``, exactly KalmanNet's split (model-based predict and update, learned gain). From the
newest frame of the observation, ``[innov / y_scale, mask, x_prior / x_scale, u / u_scale]``, it
reads the observer's prior and innovation, rebuilds the measurement ``y = innov + C x_prior`` of
the sampled channels, runs :meth:`KalmanNet.update <train.supervised.models.KalmanNet.update>`
and returns ``encode(K)``. Its memory (the previous posteriors and priors of its features) is
updated with the gain the env will apply, ``decode(encode(K))`` (float32 action, clipped to the
box), so it follows the env's observer step for step. KalmanNet's model must be the env
observer's model (checked).

**Gain envs, model-free (gru).** :class:`EstimateGainPolicy` steps the estimator on ``y`` and
``u`` of the newest frame to ``x_hat[k|k]`` and returns the gain that moves the env observer's
prior onto it: the minimum-norm ``K`` with ``K e = x_hat[k|k] - x_prior`` for the sampled
innovation ``e``, ``K = (x_hat - x_prior) e^T / (e^T e)`` (0 where ``e = 0``). The action box
clips that gain where ``|e|`` is small, and there the env's posterior falls short of the
estimate; elsewhere the env scores exactly the estimator's output (to float32 rounding). The
estimator sees only ``y``, ``u`` and the masks, so its estimates do not depend on the env's
observer: the data-dependent gain the clairvoyant linear gains cannot be
(``research/gain_ceiling.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from obsgym.envs import GainCore
from obsgym.reference import EstimatorSpec
from train.sb3.policies import BaselinePolicy, as_rows, encode_rows, env_cores
from train.supervised.models import KalmanNet
from train.supervised.runner import LearnedEstimator

__all__ = [
    "EstimateGainPolicy", "LearnedGainPolicy", "LearnedPolicy", "estimator_spec",
    "learned_policy",
]  # fmt: skip

State = tuple[torch.Tensor, ...]
Array = NDArray[np.float64]


def estimator_spec(estimator: LearnedEstimator, description: str = "") -> EstimatorSpec:
    """An :class:`~obsgym.reference.EstimatorSpec` whose ``build`` returns ``estimator``."""

    def build(phase: int = 0) -> LearnedEstimator:
        return estimator

    return EstimatorSpec(estimator.name, estimator.form, description or estimator.name, build)


def _restart(state: State | None, fresh: State, episode_start: Any, n_rows: int) -> State:
    """``state`` with the rows where ``episode_start`` is True back at ``fresh``.

    A state of another number of rows (or none) is ``fresh``; a state tensor is (N, d), or
    (layers, N, d) for a GRU's ``h``.
    """
    if state is None or state[0].shape[-2 if state[0].dim() == 3 else 0] != n_rows:
        return fresh
    if episode_start is None:
        return state
    starts = torch.tensor(np.broadcast_to(np.asarray(episode_start, dtype=bool), (n_rows,)))
    if not bool(starts.any()):
        return state
    return tuple(
        torch.where(starts[None, :, None] if s.dim() == 3 else starts[:, None], f, s)
        for s, f in zip(state, fresh)
    )


def _step(
    est: LearnedEstimator, y: Array, u: Array, mask: NDArray[np.bool_], state: State
) -> tuple[Array, State]:
    """One step of ``est``'s module on every row: ``x_hat[k|k]`` (N, n) and the new state."""
    with torch.no_grad():
        x_hat, state = est.module(
            est._tensor(y[:, None]),
            est._tensor(u[:, None]),
            est._tensor(mask[:, None], torch.bool),
            state,
        )
    return np.asarray(x_hat[:, 0].double().cpu().numpy(), dtype=np.float64), state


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
        self._state: State | None = None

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
        obs, single = as_rows(observation)
        N = len(obs)
        fresh = self.estimator.module.initial_state(N)
        self._state = _restart(self._state, fresh, episode_start, N)
        y, u, mask = self.decode(obs)
        x_hat, self._state = _step(self.estimator, y, u, mask, self._state)
        actions = self.encode(x_hat)
        return (actions[0] if single else actions), state


def learned_policy(
    estimator: LearnedEstimator, env: Any
) -> LearnedPolicy | LearnedGainPolicy | EstimateGainPolicy:
    """The adapter ``env`` needs.

    On a Gain env :class:`LearnedGainPolicy` for a KalmanNet (its gain) and
    :class:`EstimateGainPolicy` for a model-free estimator; on an Estimate env
    :class:`LearnedPolicy`.
    """
    if isinstance(env_cores(env)[0], GainCore):
        if isinstance(estimator.module, KalmanNet):
            return LearnedGainPolicy(estimator, env)
        return EstimateGainPolicy(estimator, env)
    return LearnedPolicy(estimator, env)


class _GainEnvAdapter:
    """What the Gain-env adapters share: the env's rows, dimensions, scales, frame, actions."""

    _kalmannet: bool
    _wrong_estimator: str  # the TypeError of an estimator the adapter does not drive

    def __init__(self, estimator: LearnedEstimator, env: Any) -> None:
        self.cores = env_cores(env)
        core = self.cores[0]
        if not isinstance(core, GainCore):
            raise TypeError(
                f"env must be a Gain env for {type(self).__name__}; got a "
                f"{type(core).__name__} (use LearnedPolicy on an Estimate env)"
            )
        if isinstance(estimator.module, KalmanNet) != self._kalmannet:
            raise TypeError(self._wrong_estimator.format(name=estimator.name))
        estimator.check_dims(core.n, core.m, core.p, "the env")
        self.estimator = estimator
        self.name, self.form = estimator.name, "gain"
        self.n, self.m, self.p = core.n, core.m, core.p
        self.x_scale = np.asarray(core.x_scale, dtype=np.float64)
        self.y_scale = np.asarray(core.y_scale, dtype=np.float64)
        self.u_scale = np.asarray(core.u_scale, dtype=np.float64)
        self._C = np.asarray(core.C, dtype=np.float64)
        self._state: State | None = None

    def reset(self) -> None:
        """Forget every row's memory: the next ``predict`` starts new episodes."""
        self._state = None

    def decode_frame(self, obs: Array) -> tuple[Array, Array, Array, Array, NDArray[np.bool_]]:
        """``(x_prior, e, y, u, mask)`` of every row, from the newest frame of ``obs``.

        The frame is ``[innov / y_scale, mask, x_prior / x_scale, u / u_scale]``: the env
        observer's prior ``x_prior`` (N, n), the sampled innovation ``e`` (N, p), the
        measurement ``y = e + C x_prior`` (N, p), the input ``u`` (N, m) and the sampling
        ``mask`` (N, p); ``e`` and ``y`` are 0 on unsampled channels (never used).
        """
        n, m, p = self.n, self.m, self.p
        mask = obs[:, p : 2 * p] > 0.5
        x_prior = obs[:, 2 * p : 2 * p + n] * self.x_scale
        e = np.where(mask, obs[:, :p] * self.y_scale, 0.0)
        y = np.where(mask, e + x_prior @ self._C.T, 0.0)
        u = obs[:, 2 * p + n : 2 * p + n + m] * self.u_scale
        return x_prior, e, y, u, mask

    def encode(self, K: Array) -> NDArray[np.float32]:
        """Actions (N, n * p) that make the env apply the gains ``K`` (N, n, p) (clipped)."""
        return encode_rows(self.cores, K)

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """The gain of every row's current step; returns ``(actions, state)``.

        ``deterministic`` is accepted for SB3 compatibility.
        """
        obs, single = as_rows(observation)
        actions = self._actions(obs, episode_start)
        return (actions[0] if single else actions), state

    def _actions(self, obs: Array, episode_start: Any) -> NDArray[np.float32]:
        raise NotImplementedError


class LearnedGainPolicy(_GainEnvAdapter):
    """SB3-style ``predict`` that drives an obsgym Gain env with KalmanNet's gain.

    The env's observer predicts and updates with its nominal model; the action is KalmanNet's
    gain ``K[k]`` (see the module docstring).

    Parameters
    ----------
    estimator : LearnedEstimator
        Around a :class:`~train.supervised.models.KalmanNet`.
    env : gym.Env or VectorEnv or VecEnv
        The Gain env (dimensions and observer model must be the model's).

    Raises
    ------
    TypeError
        If ``env`` is not a Gain env, or the estimator is not a KalmanNet.
    DimensionError
        If the env's dimensions are not the model's.
    ValueError
        If the env's observer runs another model than the one KalmanNet was trained with.
    """

    _kalmannet = True
    _wrong_estimator = (
        "estimator must output a gain (kalmannet) to drive a Gain env; got {name}: a "
        "model-free estimator drives it through EstimateGainPolicy (learned_policy picks it)"
    )

    def __init__(self, estimator: LearnedEstimator, env: Any) -> None:
        super().__init__(estimator, env)
        for name in ("A", "B", "C"):
            mine = getattr(estimator.module, name).double().cpu().numpy()
            theirs = np.asarray(getattr(self.cores[0], name), dtype=np.float64)
            if not np.allclose(mine, theirs, rtol=1e-6, atol=1e-12 * np.abs(theirs).max()):
                raise ValueError(
                    f"the env's observer model must be the model KalmanNet was trained with; "
                    f"got {name} = {theirs.tolist()} in the env, {mine.tolist()} in the model"
                )

    def decode(self, actions: NDArray[np.float32]) -> Array:
        """The gains (N, n, p) the env applies for ``actions`` (N, n * p)."""
        a = np.asarray(actions, dtype=np.float64)
        if len(self.cores) == 1:
            return self.cores[0].decode(a)
        return np.concatenate([c.decode(a[i : i + 1]) for i, c in enumerate(self.cores)])

    def _actions(self, obs: Array, episode_start: Any) -> NDArray[np.float32]:
        """KalmanNet's gain for every row (N, n * p), its memory kept for the next step."""
        N = len(obs)
        est = self.estimator
        module = est.module
        self._state = _restart(self._state, module.initial_state(N)[1:], episode_start, N)
        x_prior, _, y, _, mask = self.decode_frame(obs)
        actions: list[NDArray[np.float32]] = []

        def applied(K: torch.Tensor) -> torch.Tensor:
            actions.append(self.encode(K.double().cpu().numpy()))
            return est._tensor(self.decode(actions[-1]))

        with torch.no_grad():
            _, _, self._state = module.update(
                est._tensor(x_prior),
                est._tensor(y),
                est._tensor(mask, torch.bool),
                self._state,
                applied=applied,
            )
        return actions[0]


class EstimateGainPolicy(_GainEnvAdapter):
    """SB3-style ``predict`` that drives an obsgym Gain env with a model-free estimator.

    The action is the minimum-norm gain that moves the env observer's prior onto the estimator's
    ``x_hat[k|k]``, clipped by the action box (see the module docstring).

    Parameters
    ----------
    estimator : LearnedEstimator
        Around a model-free module (:class:`~train.supervised.models.GRUFilter`).
    env : gym.Env or VectorEnv or VecEnv
        The Gain env (its dimensions must be the model's).

    Raises
    ------
    TypeError
        If ``env`` is not a Gain env, or the estimator is a KalmanNet (it has a gain of its own:
        :class:`LearnedGainPolicy`).
    DimensionError
        If the env's dimensions are not the model's.
    """

    _kalmannet = False
    _wrong_estimator = (
        "estimator must be model-free for EstimateGainPolicy; got a kalmannet, which "
        "outputs its own gain (use LearnedGainPolicy)"
    )

    @staticmethod
    def gain(x_hat: Array, x_prior: Array, e: Array) -> Array:
        """Minimum-norm gains (N, n, p) with ``K e = x_hat - x_prior`` (0 where ``e = 0``).

        Parameters
        ----------
        x_hat, x_prior : ndarray, shape (N, n)
        e : ndarray, shape (N, p)
            Sampled innovations (0 on unsampled channels).
        """
        ee = np.einsum("ip,ip->i", e, e)
        safe = np.where(ee > 0, ee, 1.0)
        K = (x_hat - x_prior)[:, :, None] * e[:, None, :] / safe[:, None, None]
        return np.where((ee > 0)[:, None, None], K, 0.0)

    def _actions(self, obs: Array, episode_start: Any) -> NDArray[np.float32]:
        """The gain onto the estimator's ``x_hat[k|k]`` for every row (N, n * p)."""
        N = len(obs)
        fresh = self.estimator.module.initial_state(N)
        self._state = _restart(self._state, fresh, episode_start, N)
        x_prior, e, y, u, mask = self.decode_frame(obs)
        x_hat, self._state = _step(self.estimator, y, u, mask, self._state)
        return self.encode(self.gain(x_hat, x_prior, e))
