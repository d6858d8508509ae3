"""Batched cores of the estimate and gain environments.

A core holds ``N`` episodes side by side and implements observations, action
decoding, rewards and ``info`` in batched numpy. The single envs
(:mod:`obsgym.envs.estimate`, :mod:`obsgym.envs.gain`) run a core with
``N = 1``; the native vector envs (:mod:`obsgym.envs.vector`) run one with
``N = num_envs``. One implementation, so the single and vector envs produce
the same trajectories for the same seeds.

Episode ``i`` only ever draws from generator ``rngs[i]`` (see
:meth:`obsgym.scenarios.Scenario.generate_each`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines._validation import as_positive_int
from baselines.errors import DimensionError
from obsgym.envs._problem import EstimationProblem, References
from obsgym.scenarios import Episode, Scenario

__all__ = [
    "OBS_BOUND",
    "EstimateCore",
    "GainCore",
    "check_action",
    "check_positive",
    "make_problem",
]

FloatArray = NDArray[np.float64]

#: Observations are clipped to [-OBS_BOUND, OBS_BOUND] (normalised units): far
#: beyond anything but a diverged observer or a gross outlier.
OBS_BOUND = 1000.0


def check_action(action: Any, shape: tuple[int, ...]) -> FloatArray:
    """Validate a (batch of) action(s): exactly ``shape`` and finite.

    Raises
    ------
    DimensionError
        If the action does not have shape ``shape``.
    ValueError
        If the action contains NaN or infinity.
    """
    a = np.asarray(action, dtype=np.float64)
    if a.shape != shape:
        raise DimensionError(f"action must have shape {shape}; got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite; got {np.array2string(a, threshold=20)}")
    return a


def check_positive(name: str, value: Any) -> float:
    """A positive finite number, or ``ValueError`` naming the argument."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    return float(value)


def _check_flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool; got {value!r}")
    return bool(value)


_PROBLEMS: dict[int, tuple[Scenario, EstimationProblem]] = {}


def make_problem(scenario: Scenario) -> EstimationProblem:
    """The (cached) :class:`EstimationProblem` of a scenario object.

    Scenarios are immutable, so envs built from the same scenario object (the
    sub-envs of a sync vector env, repeated ``gym.make`` calls of one preset)
    share one problem and its caches.
    """
    hit = _PROBLEMS.get(id(scenario))
    if hit is not None and hit[0] is scenario:
        return hit[1]
    problem = EstimationProblem(scenario)
    if len(_PROBLEMS) > 64:
        _PROBLEMS.clear()
    _PROBLEMS[id(scenario)] = (scenario, problem)
    return problem


class _CoreBase:
    """What both cores share: the problem, scales, episode storage and info."""

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int,
        *,
        history: int = 1,
        reference_in_obs: bool = False,
        residual: bool = False,
    ) -> None:
        self.scenario = scenario
        self.problem = make_problem(scenario)
        self.num_envs = as_positive_int("num_envs", num_envs)
        self.history = as_positive_int("history", history)
        self.reference_in_obs = _check_flag("reference_in_obs", reference_in_obs)
        self.residual = _check_flag("residual", residual)
        plant = scenario.plant
        self.n, self.m, self.p = plant.n, plant.m, plant.p
        self.A, self.B, self.C = plant.A, plant.B, plant.C
        self.horizon = scenario.horizon
        self.period = self.problem.period
        scales = self.problem.scales
        self.x_scale, self.y_scale, self.u_scale = scales.x, scales.y, scales.u
        self.rows = np.arange(self.num_envs)
        self.k = np.zeros(self.num_envs, dtype=np.int64)
        self.ep: Episode | None = None
        self.refs: References | None = None

    @property
    def extra_size(self) -> int:
        """Length of the phase one-hot plus the optional reference estimate."""
        return (self.period if self.period > 1 else 0) + (self.n if self.reference_in_obs else 0)

    def phase_onehot(self, phase: NDArray[np.int64]) -> NDArray[np.float32]:
        """One-hot of ``phase mod M``, shape ``phase.shape + (M,)``; empty when ``M = 1``."""
        if self.period == 1:
            return np.zeros((*phase.shape, 0), dtype=np.float32)
        return np.eye(self.period, dtype=np.float32)[phase % self.period]

    def _load(
        self, rows: NDArray[np.int64], rngs: list[np.random.Generator]
    ) -> tuple[Episode, References]:
        """Draw new episodes for ``rows`` (one generator each) and store them."""
        if len(rngs) != len(rows):
            raise ValueError(f"rngs must have one generator per row ({len(rows)}); got {len(rngs)}")
        new = self.scenario.generate_each(rngs)
        refs = self.problem.references(new)
        if self.ep is None or self.refs is None or len(rows) == self.num_envs:
            if len(rows) != self.num_envs:
                raise RuntimeError("the first load must reset every row")
            self.ep, self.refs = new, refs
        else:
            for name in ("x", "u", "y", "y_clean", "mask", "outliers", "w", "v", "start"):
                getattr(self.ep, name)[rows] = getattr(new, name)
            for name in ("x_hat", "mse", "K"):
                getattr(self.refs, name)[rows] = getattr(refs, name)
        self.k[rows] = 0
        return new, refs

    def info(self, x_hat: FloatArray | None = None) -> dict[str, Any]:
        """Batched info of the current step of every row (physical units)."""
        ep, refs, k, r = self.ep, self.refs, self.k, self.rows
        assert ep is not None and refs is not None
        info: dict[str, Any] = {
            "k": k.copy(),
            "state": ep.x[r, k],
            "x_hat_ref": refs.x_hat[r, k],
            "mse_ref": refs.mse[r, k],
            "mask": ep.mask[r, k],
            "outlier": ep.outliers[r, k],
            "disturbance": np.concatenate([ep.w[r, k], ep.v[r, k]], axis=-1),
            "K_ref": refs.K[r, k],
        }
        if x_hat is not None:
            err = info["state"] - x_hat
            info["x_hat"] = x_hat
            info["error_sq"] = np.einsum("ij,ij->i", err, err)
        return info


class EstimateCore(_CoreBase):
    """Batched estimate env: actions are normalised state estimates."""

    def __init__(
        self, scenario: Scenario, num_envs: int, *, action_scale: float = 6.0, **kwargs: Any
    ) -> None:
        super().__init__(scenario, num_envs, **kwargs)
        self.action_scale = check_positive("action_scale", action_scale)
        self.action_unit = self.action_scale * self.x_scale
        self.frame_size = 2 * self.p + self.m
        self.obs_dim = self.history * self.frame_size + self.extra_size
        self.act_dim = self.n
        self.obs_all: NDArray[np.float32] | None = None

    def _observations(self, ep: Episode, refs: References) -> NDArray[np.float32]:
        """Every observation of a batch of episodes, shape (N, T, obs_dim)."""
        frames = np.concatenate(
            [ep.y / self.y_scale, ep.mask.astype(np.float64), ep.u / self.u_scale], axis=-1
        ).astype(np.float32)
        N, T, f = frames.shape
        H = self.history
        padded = np.concatenate([np.zeros((N, H - 1, f), np.float32), frames], axis=1)
        windows = np.lib.stride_tricks.sliding_window_view(padded, H, axis=1)  # (N, T, f, H)
        parts = [windows[..., ::-1].transpose(0, 1, 3, 2).reshape(N, T, H * f)]
        parts.append(self.phase_onehot(ep.start[:, None] + np.arange(T)))
        if self.reference_in_obs:
            parts.append((refs.x_hat / self.x_scale).astype(np.float32))
        obs = np.concatenate(parts, axis=-1)
        return np.ascontiguousarray(np.clip(obs, -OBS_BOUND, OBS_BOUND), dtype=np.float32)

    def reset_rows(self, rows: NDArray[np.int64], rngs: list[np.random.Generator]) -> None:
        new, refs = self._load(rows, rngs)
        obs = self._observations(new, refs)
        if self.obs_all is None or len(rows) == self.num_envs:
            self.obs_all = obs
        else:
            self.obs_all[rows] = obs

    def observe(self) -> NDArray[np.float32]:
        """Current observations, shape (N, obs_dim) (a copy)."""
        assert self.obs_all is not None
        return self.obs_all[self.rows, np.minimum(self.k, self.horizon - 1)]

    def decode(self, actions: FloatArray) -> FloatArray:
        """Physical estimates from (N, n) actions in [-1, 1]."""
        x_hat = np.clip(actions, -1.0, 1.0) * self.action_unit
        if self.residual:
            assert self.refs is not None
            x_hat = x_hat + self.refs.x_hat[self.rows, self.k]
        return x_hat

    def encode(self, x_hat: Any) -> NDArray[np.float32]:
        """Actions (N, n) that make the env score ``x_hat`` (N, n), clipped to the box."""
        x = np.asarray(x_hat, dtype=np.float64)
        if self.residual:
            assert self.refs is not None
            x = x - self.refs.x_hat[self.rows, self.k]
        return np.clip(x / self.action_unit, -1.0, 1.0).astype(np.float32)

    def step(
        self, actions: FloatArray
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Score (N, n) actions; returns rewards, terminated, truncated, info; advances k."""
        x_hat = self.decode(actions)
        info = self.info(x_hat)
        rewards = -info["error_sq"] / info["mse_ref"]
        self.k += 1
        truncated = self.k >= self.horizon
        return rewards, np.zeros(self.num_envs, dtype=bool), truncated, info


class GainCore(_CoreBase):
    """Batched gain env: actions are normalised filter-form observer gains."""

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int,
        *,
        gain_scale: float = 2.0,
        divergence_threshold: float = 1e6,
        divergence_penalty: float = 100.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(scenario, num_envs, **kwargs)
        self.gain_scale = check_positive("gain_scale", gain_scale)
        self.divergence_threshold = check_positive("divergence_threshold", divergence_threshold)
        self.divergence_penalty = check_positive("divergence_penalty", divergence_penalty)
        #: K = gain_unit * action (elementwise), shape (n, p).
        self.gain_unit = self.gain_scale * np.outer(self.x_scale, 1.0 / self.y_scale)
        self.frame_size = 2 * self.p + self.n + self.m
        self.obs_dim = self.history * self.frame_size + self.extra_size
        self.act_dim = self.n * self.p
        self.x_prior = np.zeros((self.num_envs, self.n))
        self.frames = np.zeros((self.num_envs, self.history, self.frame_size), dtype=np.float32)
        self._obs = np.zeros((self.num_envs, self.obs_dim), dtype=np.float32)

    def reset_rows(self, rows: NDArray[np.int64], rngs: list[np.random.Generator]) -> None:
        self._load(rows, rngs)
        self.x_prior[rows] = self.scenario.plant.x0_mean
        self.frames[rows] = 0.0
        self._push_frames(rows)

    def _push_frames(self, rows: NDArray[np.int64]) -> None:
        """Append the frame of the current step of ``rows`` and refresh their observations."""
        ep, refs = self.ep, self.refs
        assert ep is not None and refs is not None
        k = self.k[rows]
        mask = ep.mask[rows, k]
        x_prior = self.x_prior[rows]
        innov = np.where(mask, ep.y[rows, k] - x_prior @ self.C.T, 0.0)
        frame = np.concatenate(
            [innov / self.y_scale, mask, x_prior / self.x_scale, ep.u[rows, k] / self.u_scale],
            axis=-1,
        )
        if self.history > 1:
            self.frames[rows, 1:] = self.frames[rows, :-1]
        self.frames[rows, 0] = frame
        parts = [self.frames[rows].reshape(len(rows), -1), self.phase_onehot(ep.start[rows] + k)]
        if self.reference_in_obs:
            parts.append((refs.x_hat[rows, k] / self.x_scale).astype(np.float32))
        self._obs[rows] = np.clip(np.concatenate(parts, axis=-1), -OBS_BOUND, OBS_BOUND)

    def observe(self) -> NDArray[np.float32]:
        """Current observations, shape (N, obs_dim) (a copy)."""
        return self._obs.copy()

    def decode(self, actions: FloatArray) -> FloatArray:
        """Physical gains (N, n, p) from (N, n * p) actions in [-1, 1]."""
        K = self.gain_unit * np.clip(actions, -1.0, 1.0).reshape(-1, self.n, self.p)
        if self.residual:
            assert self.refs is not None
            K = K + self.refs.K[self.rows, self.k]
        return K

    def encode(self, K: Any) -> NDArray[np.float32]:
        """Actions (N, n * p) that apply the gains ``K`` (N, n, p), clipped to the box."""
        K = np.asarray(K, dtype=np.float64).reshape(self.num_envs, self.n, self.p)
        if self.residual:
            assert self.refs is not None
            K = K - self.refs.K[self.rows, self.k]
        return np.clip(K / self.gain_unit, -1.0, 1.0).astype(np.float32).reshape(self.num_envs, -1)

    def step(
        self, actions: FloatArray
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Apply (N, n * p) gains; returns rewards, terminated, truncated, info; advances k."""
        ep = self.ep
        assert ep is not None
        r, k = self.rows, self.k
        K = self.decode(actions)
        mask = ep.mask[r, k]
        innov = np.where(mask, ep.y[r, k] - self.x_prior @ self.C.T, 0.0)
        with np.errstate(over="ignore", invalid="ignore"):
            x_post = self.x_prior + np.einsum("ijk,ik->ij", K, innov)
            err_n = (ep.x[r, k] - x_post) / self.x_scale
            size = np.einsum("ij,ij->i", err_n, err_n)
        diverged = ~(np.isfinite(size) & (size <= self.divergence_threshold))
        if diverged.any():
            x_post = np.where(np.isfinite(x_post), x_post, 0.0)
        info = self.info(x_post)
        info["K"] = K
        info["diverged"] = diverged
        rewards = -info["error_sq"] / info["mse_ref"]
        rewards = np.where(diverged, -self.divergence_penalty * (self.horizon - k), rewards)
        self.k = k + 1
        truncated = (self.k >= self.horizon) & ~diverged
        self.x_prior = x_post @ self.A.T + ep.u[r, k] @ self.B.T
        live = np.flatnonzero(~(diverged | truncated))
        if len(live):
            self._push_frames(live)
        return rewards, diverged, truncated, info
