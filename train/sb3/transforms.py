"""obsgym's transforms of observations, actions and rewards: one implementation, single or vector.

Each transform works on ``N`` rows at once (the sub-envs of a vector env, or the one
row of a single env) and reads a Gain env through its public observer view
(:meth:`~obsgym.envs.gain.GainEnv.observer_step`, ``gain_layout``, with a batch axis)
as :class:`GainRows`. Two thin adapters run the same objects:
:class:`train.sb3.wrappers.TransformVecEnv` (SB3 ``VecEnvWrapper`` of the native vector
env) and :class:`train.sb3.gym_wrappers.TransformWrapper` (``gym.Wrapper`` of one env,
rl-zoo3's ``env_wrapper``). The arithmetic is in :mod:`train.sb3.gating`.

A transform's hooks, in the order an adapter calls them:

``reset_rows(rows)``            the rows that (re)started an episode (after the reset)
``observe(obs)``                observations (N, d) -> (N, d')
``terminal(obs)``               the last observation (d,) of an episode that ended
``act(actions)``                the policy's actions (N, k) -> the env's (N, k'), before the step
``reward(r, diverged, info)``   rewards (N,) after the step; ``info`` has the rows' ``state``
                                (N, n) and ``mse_ref`` (N,) when :attr:`needs_info` is set

:class:`RewardTransformT` is training only (evaluations score ``info``, never rewards);
the others belong to the policy (training and every evaluation).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from obsgym.envs.observer import GainLayout, ObserverStep
from obsgym.reference import available_estimators
from train.errors import ConfigError
from train.sb3.gating import (
    Chi2GateFilter,
    check_reward_transform,
    innovation_log,
    innovation_scale,
    transform_rewards,
)

__all__ = [
    "BaselineGainT",
    "Chi2GateT",
    "GainRows",
    "InnovationLogT",
    "RewardTransformT",
    "SensorGateT",
    "Transform",
    "runner_gain",
]

FloatArray = NDArray[np.float64]


class GainRows:
    """A Gain env's observer as the transforms read it: ``N`` rows, single env or vector env.

    Parameters
    ----------
    env : GainEnv or GainVectorEnv
        The unwrapped env.
    single : bool
        ``env`` is one env (its actions have no batch axis).
    """

    def __init__(self, env: Any, single: bool) -> None:
        self.env, self.single = env, single
        self.layout: GainLayout = env.gain_layout
        self.scenario = env.scenario

    def observer_step(self) -> ObserverStep:
        """The observer of every row at its current step, before the action."""
        return self.env.observer_step()  # type: ignore[no-any-return]

    def gain_to_action(self, K: FloatArray) -> NDArray[np.float32]:
        """The env actions (N, n p) that apply the gains ``K`` (N, n, p)."""
        if self.single:
            return np.asarray(self.env.gain_to_action(K[0]))[None]
        return np.asarray(self.env.gain_to_action(K))


def _require(rows: GainRows | None, what: str) -> GainRows:
    if rows is None:
        raise ConfigError(f"{what} needs a Gain env")
    return rows


class Transform:
    """The identity on ``n_rows`` rows; each transform overrides the hooks it changes.

    Parameters
    ----------
    rows : GainRows or None
        The Gain env's observer (None for an env that is not a Gain env).
    n_rows : int
    """

    #: :meth:`reward` reads the rows' ``state`` and ``mse_ref`` after the step.
    needs_info = False

    def __init__(self, rows: GainRows | None, n_rows: int) -> None:
        self.rows, self.n_rows = rows, int(n_rows)

    def observation_space(self, space: Any) -> Any:
        return space

    def action_space(self, space: Any) -> Any:
        return space

    def reset_rows(self, rows: NDArray[np.int64]) -> None:
        """The rows ``rows`` started a new episode (the env is at its step 0)."""

    def observe(self, obs: Any) -> Any:
        return obs

    def terminal(self, obs: Any) -> Any:
        """The last observation of an episode (no sample follows it)."""
        return obs

    def act(self, actions: Any) -> Any:
        return actions

    def reward(self, rewards: Any, diverged: Any, info: dict[str, Any] | None) -> Any:
        return rewards


class RewardTransformT(Transform):
    """A monotone transform of the rewards: ``log``, ``clip`` or ``scale`` (training only).

    A Gain env's divergence lump ``-divergence_penalty * (horizon - k)`` is
    transformed as that many steps of ``-divergence_penalty`` (compressing the
    rewards never makes diverging cheaper).
    """

    def __init__(
        self, rows: GainRows | None, n_rows: int, kind: str = "log", value: float = 1.0
    ) -> None:
        super().__init__(rows, n_rows)
        self.kind, self.value = check_reward_transform(kind, value)
        self.penalty = None if rows is None else rows.layout.divergence_penalty

    def reward(self, rewards: Any, diverged: Any, info: dict[str, Any] | None) -> Any:
        return transform_rewards(self.kind, self.value, rewards, diverged, self.penalty)


class InnovationLogT(Transform):
    """Gain envs: innovations in units of their Kalman standard deviation, log-compressed.

    The observation holds the innovation ``nu = y - C x_hat[k|k-1]`` over the output
    scale ``y_scale`` (the spread of ``y``): on a precise sensor a normal innovation is
    ~1e-3 and an outlier ~10, so a policy sees zeros on normal steps and needs enormous
    weights to gate outliers. Each innovation entry (every history frame) becomes
    ``sign(z) log(1 + |z|)``, ``z = nu / sqrt(S_ii)``, ``S = C P C^T + R`` the
    steady-state Kalman innovation covariance (all channels sampled): a normal
    innovation is O(1), an outlier of 1e3 standard deviations ~7.
    """

    def __init__(self, rows: GainRows | None, n_rows: int) -> None:
        super().__init__(rows, n_rows)
        layout = _require(rows, "obs_transform innovation_log").layout
        self.index = layout.innovation_index
        self.scale = innovation_scale(layout)

    def observe(self, obs: Any) -> Any:
        return innovation_log(obs, self.index, self.scale)

    terminal = observe


class SensorGateT(Transform):
    """Gain envs with ``residual=True``: the policy gates the Kalman gain's columns, per sensor.

    The action ``a`` in ``[-1, 1]^p`` applies ``K = K_ref[k] diag(w)``, ``w = 1 + a`` in
    ``[0, 2]``: ``a = 0`` is the time-varying Kalman filter, ``a = -1`` (the box's edge,
    reached exactly by clipping) ignores the sensor's sample (to the float32 rounding of
    the env's action: 1e-7 of the gain), ``a > 0`` trusts it more. With ``residual: true``
    the action has ``n p`` more entries ``A_r`` and ``K = (K_ref[k] + gain_unit * A_r)
    diag(w)`` (the gate still zeroes a column): residual learning around the Kalman
    baseline.
    """

    def __init__(self, rows: GainRows | None, n_rows: int, residual: bool = False) -> None:
        super().__init__(rows, n_rows)
        if rows is None or not rows.layout.residual:
            raise ConfigError("action_transform sensor_gate needs a Gain env with residual=True")
        self.layout = rows.layout
        self.residual = bool(residual)

    def action_space(self, space: Any) -> Any:
        lay = self.layout
        size = lay.p + (lay.n * lay.p if self.residual else 0)
        return spaces.Box(-1.0, 1.0, (size,), dtype=np.float32)

    def gains(self, actions: Any) -> FloatArray:
        """The gains (N, n, p) that gate actions (N, p [+ n p]) apply at the current step."""
        assert self.rows is not None
        lay = self.layout
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.n_rows, -1), -1.0, 1.0)
        K = self.rows.observer_step().K_ref  # (N, n, p)
        if self.residual:
            K = K + lay.gain_unit * a[:, lay.p :].reshape(-1, lay.n, lay.p)
        return K * (1.0 + a[:, None, : lay.p])

    def act(self, actions: Any) -> Any:
        """The Gain env's actions (N, n p): ``(K - K_ref) / gain_unit`` (the env adds ``K_ref``)."""
        assert self.rows is not None
        lay = self.layout
        K_ref = self.rows.observer_step().K_ref
        delta = (self.gains(actions) - K_ref) / lay.gain_unit
        return np.clip(delta, -1.0, 1.0).reshape(self.n_rows, -1).astype(np.float32)


def runner_gain(runner: Any, k: int, mask: np.ndarray) -> np.ndarray:
    """The filter-form gain (n, p) a baseline runner applied at its last ``step`` (step ``k``).

    Kalman-family runners (``KalmanFilter``, ``RobustKalmanFilter``) store it in ``K``
    (zero columns for missing or rejected samples); gain observers (``GainObserver`` and
    subclasses) give ``gain(k)``, masked. Both update ``x_hat[k|k] = x_hat[k|k-1] +
    K (y[k] - C x_hat[k|k-1])`` and predict ``A x_hat[k|k] + B u[k]``, as the Gain env.
    """
    if hasattr(runner, "gains") and hasattr(runner, "gain"):
        return np.asarray(runner.gain(k)) * np.asarray(mask, dtype=np.float64)[None, :]
    if hasattr(runner, "K") and hasattr(runner, "P"):
        return np.asarray(runner.K, dtype=np.float64)
    raise ConfigError(
        f"{type(runner).__name__} does not expose its gain; it cannot act in a Gain env"
    )


class BaselineGainT(Transform):
    """Gain envs: the policy corrects an analytic baseline's gain (residual learning around it).

    The baseline's runner (``obsgym.reference.available_estimators``, e.g.
    ``robust_chi2``) steps on each row's ``y[k]``, ``u[k]`` and mask (physical units,
    from the observer); the env applies ``K = K_base[k] + scale * gain_unit * A``, ``A``
    in ``[-1, 1]^{n p}`` the action, on the channels the baseline used (a sample it
    rejected stays rejected). With ``gate: true`` the action has ``p`` more entries ``g``
    (first) scaling the columns by ``1 + g`` in ``[0, 2]`` (``g = -1`` rejects the sample
    exactly); ``scale: 0`` leaves the gates only. A zero action runs exactly the baseline
    (same prior, same gains; the runner keeps its own state, equal to the env's while
    ``a = 0``), so a learned correction starts from it.
    """

    def __init__(
        self,
        rows: GainRows | None,
        n_rows: int,
        baseline: str = "robust_chi2",
        scale: float = 0.1,
        gate: bool = False,
    ) -> None:
        super().__init__(rows, n_rows)
        rows = _require(rows, "action_transform baseline_gain")
        specs = available_estimators(rows.scenario)
        if baseline not in specs:
            raise ConfigError(
                "action_transform baseline_gain: baseline must be one of "
                f"{', '.join(specs)}; got {baseline!r}"
            )
        self.scale = float(scale)
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise ConfigError(f"action_transform baseline_gain: scale must be >= 0; got {scale!r}")
        self.layout = lay = rows.layout
        self.gate = bool(gate)
        self.size = (lay.n * lay.p if self.scale > 0 else 0) + (lay.p if self.gate else 0)
        if self.size == 0:
            raise ConfigError("action_transform baseline_gain: scale = 0 needs gate: true")
        self.baseline = baseline
        self._templates: dict[int, Any] = {}
        self._spec = specs[baseline]
        self._runners: list[Any] = [None] * self.n_rows

    def action_space(self, space: Any) -> Any:
        return spaces.Box(-1.0, 1.0, (self.size,), dtype=np.float32)

    def _runner(self, phase: int) -> Any:
        """A fresh runner of the baseline for an episode starting at sampling ``phase``."""
        if phase not in self._templates:
            self._templates[phase] = self._spec.build(phase=phase)
        runner = copy.deepcopy(self._templates[phase])
        runner.reset()
        return runner

    def reset_rows(self, rows: NDArray[np.int64]) -> None:
        assert self.rows is not None
        phases = self.rows.observer_step().phase
        for i in rows:
            self._runners[int(i)] = self._runner(int(phases[i]))

    def base_gains(self) -> FloatArray:
        """Step every row's baseline on the current sample; its gains (N, n, p)."""
        assert self.rows is not None
        lay, step = self.layout, self.rows.observer_step()
        K = np.empty((self.n_rows, lay.n, lay.p))
        for i, runner in enumerate(self._runners):
            runner.step(step.y[i], step.u[i], step.mask[i])
            K[i] = runner_gain(runner, int(step.k[i]), step.mask[i])
        return K

    def gains(self, actions: Any) -> FloatArray:
        """Step the baselines; the gains (N, n, p) the actions apply at the current step."""
        lay = self.layout
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.n_rows, -1), -1.0, 1.0)
        K = K_base = self.base_gains()
        if self.scale > 0:
            used = np.any(K_base != 0.0, axis=1, keepdims=True)  # (N, 1, p): rejected stay so
            A_r = a[:, -lay.n * lay.p :].reshape(-1, lay.n, lay.p)
            K = K_base + self.scale * lay.gain_unit * A_r * used
        if self.gate:
            K = K * (1.0 + a[:, None, : lay.p])
        return K

    def act(self, actions: Any) -> Any:
        assert self.rows is not None
        return self.rows.gain_to_action(self.gains(actions))


class Chi2GateT(Transform):
    """Gain envs: the policy may only down-weight samples the chi-square gated filter accepts.

    Residual learning around ``robust_chi2`` (:class:`baselines.robust.RobustKalmanFilter`,
    ``method="chi2"``, channel gating): a zero action is that filter, and the policy can
    only remove information, never add a sample the gate rejected. The gated filter's
    covariance recursion (:class:`~train.sb3.gating.Chi2GateFilter`) runs on the env's
    own estimate, so no state of its own can be corrupted by an action: at step ``k``,
    with the env's prior ``x_hat[k|k-1]``, ``nu = y[k] - C x_hat[k|k-1]`` and
    ``S = C P C^T + R``, channel ``i`` passes the gate when ``nu_i^2 / S_ii <= threshold``.
    The action ``a`` in ``[-1, 1]^p`` sets weights ``w_i = gate_i h(a_i)``,
    ``h(a) = clip((1 + a) / (1 - dead_zone), 0, 1)`` (``h(-1) = 0`` rejects exactly); the
    env applies the gain of the update with ``R_w = R^1/2 diag(1 / w) R^T/2``, which also
    updates ``P``. With ``h = 1`` everywhere the env runs ``robust_chi2``.

    The observation gets ``2 p`` entries, the per-channel test statistics as
    ``log(1 + |z|)``: the whitened innovation ``z_i = nu_i / sqrt(S_ii)`` (the gate's) and
    the leave-one-out one (``nu_i`` after an update on the other gated channels, whitened
    by its own variance); zero after an episode's last step.

    Parameters
    ----------
    rows : GainRows
        A Gain env (scenario with outliers).
    n_rows : int
    baseline : str
        The gated filter whose design (model, prior, gate threshold) is used; must be a
        chi-square channel-gated :class:`~baselines.robust.RobustKalmanFilter`.
    dead_zone : float
        In ``[0, 1)``: actions in ``[-dead_zone, 1]`` leave the sample's weight at 1.
    reward : {"env", "residual"}
        ``"residual"`` (training only): a step's reward becomes ``(||e_chi2||^2 - ||e||^2)
        / mse_ref``, the env's plus that of ``robust_chi2`` run on the same episode (a
        shadow filter the actions do not reach): an action-independent shift.
    """

    def __init__(
        self,
        rows: GainRows | None,
        n_rows: int,
        baseline: str = "robust_chi2",
        dead_zone: float = 0.0,
        reward: str = "env",
    ) -> None:
        super().__init__(rows, n_rows)
        rows = _require(rows, "action_transform chi2_gate")
        self.gate_filter = Chi2GateFilter(rows.scenario, self.n_rows, baseline, dead_zone, reward)
        self.p = rows.layout.p
        self.needs_info = self.gate_filter.residual_reward

    def observation_space(self, space: Any) -> Any:
        assert isinstance(space, spaces.Box)
        return spaces.Box(
            np.concatenate([space.low, np.full(2 * self.p, -np.inf, dtype=np.float32)]),
            np.concatenate([space.high, np.full(2 * self.p, np.inf, dtype=np.float32)]),
            dtype=np.float32,
        )

    def action_space(self, space: Any) -> Any:
        return spaces.Box(-1.0, 1.0, (self.p,), dtype=np.float32)

    def reset_rows(self, rows: NDArray[np.int64]) -> None:
        assert self.rows is not None
        self.gate_filter.reset_rows(rows, self.rows.observer_step().x_prior[rows])

    def observe(self, obs: Any) -> Any:
        assert self.rows is not None
        extra = self.gate_filter.statistics(self.rows.observer_step())
        return np.concatenate([np.asarray(obs, dtype=np.float32), extra.astype(np.float32)], axis=1)

    def terminal(self, obs: Any) -> Any:
        # No sample follows the last step: its statistics are zero.
        return np.concatenate(
            [np.asarray(obs, dtype=np.float32), np.zeros(2 * self.p, dtype=np.float32)]
        )

    def act(self, actions: Any) -> Any:
        assert self.rows is not None
        if self.gate_filter.residual_reward:
            self.gate_filter.shadow_update(self.rows.observer_step())
        K = self.gate_filter.gains(np.asarray(actions, dtype=np.float64))
        return self.rows.gain_to_action(K)

    def reward(self, rewards: Any, diverged: Any, info: dict[str, Any] | None) -> Any:
        if not self.gate_filter.residual_reward:
            return rewards
        assert info is not None
        shadow = self.gate_filter.shadow_reward(info["state"], info["mse_ref"])
        # The env reward in float32 (as SB3's VecEnvs hold it), then the sum, in float32.
        env_reward = np.asarray(rewards, dtype=np.float32).astype(np.float64)
        return (env_reward + shadow).astype(np.float32)
