"""Reward transforms (training only) and observation transforms (training and evaluation).

Evaluation always scores the env's own MSE from ``info``, never these rewards.

Under outliers (``obsgym/Outlier*``) the per-step reward
``-||e||^2 / mse_ref`` of an estimator that follows an outlier is of order
``-1e6`` while a good step earns about ``-1``: value targets span six decades
and PPO's value loss is dominated by a handful of samples. A hyperparameter
entry can ask for

``reward_transform: {type: log}``         ``r -> -log(1 - r)`` (-1 -> -0.69, -1e6 -> -13.8)
``reward_transform: {type: clip, value: c}``  ``r -> max(r, -c)``
``reward_transform: {type: scale, value: c}`` ``r -> c r``

or ``normalize: {norm_obs: false, norm_reward: true}`` (SB3's ``VecNormalize``:
rewards divided by the running standard deviation of the discounted return,
which keeps the objective, the MSE, unchanged up to scale).

A Gain env ends a diverged episode with the lump reward
``-divergence_penalty * (horizon - k)``; the transforms treat it as
``horizon - k`` steps of ``-divergence_penalty`` each, so compressing the
rewards never makes diverging cheaper than it was.
The reports and the evaluation callback read ``info`` (physical units), never
these rewards.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from baselines.kalman import masked_update
from train.config import CLIError

__all__ = [
    "BaselineGain",
    "Chi2Gate",
    "InnovationLogTransform",
    "RewardTransform",
    "SensorGate",
    "make_policy_io",
    "make_reward_transform",
]

KINDS = ("log", "clip", "scale")


class RewardTransform(VecEnvWrapper):
    """Apply a monotone transform to the rewards of a VecEnv.

    Parameters
    ----------
    venv : VecEnv
    kind : {"log", "clip", "scale"}
    value : float
        The clip level ``c`` (``r -> max(r, -c)``) or the factor (``r -> c r``).
    """

    def __init__(self, venv: VecEnv, kind: str, value: float = 1.0) -> None:
        super().__init__(venv)
        if kind not in KINDS:
            raise CLIError(f"reward_transform type must be one of {', '.join(KINDS)}; got {kind!r}")
        value = float(value)
        if not (np.isfinite(value) and value > 0):
            raise CLIError(f"reward_transform value must be a positive number; got {value!r}")
        self.kind, self.value = kind, value
        core = getattr(getattr(venv.unwrapped, "venv", None), "unwrapped", None)
        penalty = getattr(getattr(core, "core", None), "divergence_penalty", None)
        self._penalty: float | None = None if penalty is None else float(penalty)

    def transform(self, rewards: np.ndarray) -> np.ndarray:
        r = np.asarray(rewards, dtype=np.float64)
        if self.kind == "log":
            out = -np.log1p(np.maximum(-r, 0.0))
        elif self.kind == "clip":
            out = np.maximum(r, -self.value)
        else:
            out = self.value * r
        return out.astype(np.float32)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        out = self.transform(rewards)
        if self._penalty is not None and np.any(dones):
            # A Gain env ends a diverged episode with one lump penalty
            # -divergence_penalty * (remaining steps): transform it per remaining step, or a
            # compressing transform (log, clip) would make diverging cheap.
            for i in np.flatnonzero(dones):
                if not infos[i].get("TimeLimit.truncated", False) and rewards[i] < 0:
                    remaining = -float(rewards[i]) / self._penalty
                    out[i] = remaining * self.transform(np.array([-self._penalty]))[0]
        return obs, out, dones, infos


def make_reward_transform(venv: VecEnv, spec: Any) -> VecEnv:
    """Wrap ``venv`` as a hyperparameter entry's ``reward_transform`` asks (None: unchanged)."""
    if spec is None or spec is False:
        return venv
    if isinstance(spec, str):
        spec = {"type": spec}
    if not isinstance(spec, dict) or "type" not in spec:
        raise CLIError(f"reward_transform must be a mapping with a 'type'; got {spec!r}")
    unknown = set(spec) - {"type", "value"}
    if unknown:
        raise CLIError(f"reward_transform takes the keys type and value; got {sorted(unknown)}")
    return RewardTransform(venv, spec["type"], spec.get("value", 1.0))


class InnovationLogTransform(VecEnvWrapper):
    """Gain envs: innovations in units of their Kalman standard deviation, log-compressed.

    A Gain env's observation holds the innovation ``nu = y - C x_hat[k|k-1]``
    divided by the output scale ``y_scale`` (the spread of ``y`` itself). On a
    precise sensor a normal innovation is then ~1e-3 and an outlier ~10: a
    policy network sees zeros on normal steps and needs enormous weights to
    gate outliers. This wrapper replaces each innovation entry (every history
    frame) by ``sign(z) log(1 + |z|)`` with ``z = nu / sqrt(S_ii)``, ``S = C P C^T + R``
    the steady-state Kalman innovation covariance (all channels sampled), so a
    normal innovation is O(1) and an outlier of 1e3 standard deviations ~7.
    The transform is part of the policy's input: training and evaluation both
    apply it (the run's config records it).
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        from baselines.kalman import kalman_steady_state
        from obsgym.envs._core import GainCore

        native = getattr(venv.unwrapped, "venv", None)
        core = getattr(getattr(native, "unwrapped", None), "core", None)
        if not isinstance(core, GainCore):
            raise CLIError(
                "obs_transform innovation_log needs a Gain env (its observation holds innovations)"
            )
        plant = core.scenario.plant
        design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
        S = plant.C @ design.P_prior @ plant.C.T + plant.measurement_cov
        self.sigma = np.sqrt(np.diag(S)) / core.y_scale  # innovation std in observation units
        p, f = core.p, core.frame_size
        self.index = (np.arange(core.history)[:, None] * f + np.arange(p)[None, :]).ravel()
        self.scale = np.tile(self.sigma, core.history)

    def transform(self, obs: np.ndarray) -> np.ndarray:
        out = np.array(obs, dtype=np.float32, copy=True)
        z = out[..., self.index] / self.scale
        out[..., self.index] = np.sign(z) * np.log1p(np.abs(z))
        return out

    def reset(self) -> Any:
        return self.transform(self.venv.reset())

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):
            if "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = self.transform(infos[i]["terminal_observation"])
        return self.transform(obs), rewards, dones, infos


class SensorGate(VecEnvWrapper):
    """Gain envs with ``residual=True``: the policy gates the Kalman gain's columns, per sensor.

    The policy's action is ``a`` in ``[-1, 1]^p``; the applied gain is
    ``K = K_ref[k] diag(w)`` with ``w = 1 + a`` in ``[0, 2]``: ``a = 0`` is the
    time-varying Kalman filter, ``a = -1`` (the edge of the box, reached
    exactly by clipping) ignores the sensor's sample (to the float32 rounding
    of the env's action: 1e-7 of the gain), ``a > 0`` trusts it more
    (after a rejected sample the prior is less precise). With
    ``{type: sensor_gate, residual: true}`` the action has ``n p`` more entries
    ``A_r`` and ``K = (K_ref[k] + gain_unit * A_r) diag(w)`` (the gate still
    zeroes a column), so gains can also change across channels. It is residual
    learning around the Kalman baseline in a ``p``-dimensional action space:
    a full ``n x p`` residual needs its entries to cancel ``K_ref`` to 1e-3 to
    reject a 1e3-sigma outlier, which PPO's exploration noise never resolves.
    Part of the policy's output: training and evaluation both apply it.
    """

    def __init__(self, venv: VecEnv, residual: bool = False) -> None:
        from gymnasium import spaces

        from obsgym.envs._core import GainCore

        native = getattr(venv.unwrapped, "venv", None)
        core = getattr(getattr(native, "unwrapped", None), "core", None)
        if not isinstance(core, GainCore) or not core.residual:
            raise CLIError("action_transform sensor_gate needs a Gain env with residual=True")
        self.core = core
        self.residual = bool(residual)
        size = core.p + (core.n * core.p if self.residual else 0)
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, (size,), dtype=np.float32))

    def gains(self, actions: np.ndarray) -> np.ndarray:
        """The gains (N, n, p) that gate actions (N, p [+ n p]) apply at the current step."""
        core = self.core
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(core.num_envs, -1), -1.0, 1.0)
        assert core.refs is not None
        K = core.refs.K[core.rows, np.minimum(core.k, core.horizon - 1)]  # K_ref, (N, n, p)
        if self.residual:
            K = K + core.gain_unit * a[:, core.p :].reshape(-1, core.n, core.p)
        return K * (1.0 + a[:, None, : core.p])

    def env_actions(self, actions: np.ndarray) -> np.ndarray:
        """The Gain env's actions (N, n p): ``(K - K_ref) / gain_unit`` (the env adds ``K_ref``)."""
        core = self.core
        assert core.refs is not None
        K_ref = core.refs.K[core.rows, np.minimum(core.k, core.horizon - 1)]
        delta = (self.gains(actions) - K_ref) / core.gain_unit
        return np.clip(delta, -1.0, 1.0).reshape(core.num_envs, -1).astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self.env_actions(actions))

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()


def runner_gain(runner: Any, k: int, mask: np.ndarray) -> np.ndarray:
    """The filter-form gain (n, p) a baseline runner applied at its last ``step`` (step ``k``).

    Kalman-family runners (``KalmanFilter``, ``RobustKalmanFilter``) store it in
    ``K`` (zero columns for missing or rejected samples); constant or periodic
    gain observers (``GainObserver`` and subclasses) give ``gain(k)``, masked.
    Both update ``x_hat[k|k] = x_hat[k|k-1] + K (y[k] - C x_hat[k|k-1])`` and
    predict ``A x_hat[k|k] + B u[k]``: the Gain env's observer.
    """
    if hasattr(runner, "gains") and hasattr(runner, "gain"):
        return np.asarray(runner.gain(k)) * np.asarray(mask, dtype=np.float64)[None, :]
    if hasattr(runner, "K") and hasattr(runner, "P"):
        return np.asarray(runner.K, dtype=np.float64)
    raise CLIError(f"{type(runner).__name__} does not expose its gain; it cannot act in a Gain env")


class BaselineGain(VecEnvWrapper):
    """Gain envs: the policy corrects an analytic baseline's gain (residual learning around it).

    The wrapper runs the baseline's runner (``obsgym.reference.available_estimators``,
    e.g. ``robust_chi2``) on the episode's measurements ``y[k]``, inputs ``u[k]``
    and masks (what the observation encodes; read from the env in physical
    units) and applies ``K = K_base[k] + scale * gain_unit * A``, ``A`` in
    ``[-1, 1]^{n p}`` the policy's action, on the channels the baseline used
    (a sample it rejected stays rejected). With ``gate: true`` the action has
    ``p`` more entries ``g`` (first) and the columns are then scaled by
    ``1 + g`` in ``[0, 2]`` (``g = -1``: reject the sample, exactly, as in
    :class:`SensorGate`); ``scale: 0`` leaves the gates only (``p`` actions).
    With a zero action the Gain env runs
    exactly the baseline (same prior, same gains; checked in the tests), so a
    learned correction starts from the baseline, not from the Kalman filter.
    The baseline is a time-varying filter with its own covariance, so it keeps
    its own state (its prior equals the env's while ``a = 0``). Part of the
    policy's output: training and evaluation both apply it.
    """

    def __init__(
        self, venv: VecEnv, baseline: str = "robust_chi2", scale: float = 0.1, gate: bool = False
    ) -> None:
        from obsgym.envs._core import GainCore
        from obsgym.reference import available_estimators

        native = getattr(venv.unwrapped, "venv", None)
        core = getattr(getattr(native, "unwrapped", None), "core", None)
        if not isinstance(core, GainCore):
            raise CLIError("action_transform baseline_gain needs a Gain env")
        specs = available_estimators(core.scenario)
        if baseline not in specs:
            raise CLIError(
                "action_transform baseline_gain: baseline must be one of "
                f"{', '.join(specs)}; got {baseline!r}"
            )
        self.scale = float(scale)
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise CLIError(f"action_transform baseline_gain: scale must be >= 0; got {scale!r}")
        from gymnasium import spaces

        self.gate = bool(gate)
        size = (core.n * core.p if self.scale > 0 else 0) + (core.p if self.gate else 0)
        if size == 0:
            raise CLIError("action_transform baseline_gain: scale = 0 needs gate: true")
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, (size,), dtype=np.float32))
        self.core = core
        self.baseline = baseline
        self._templates: dict[int, Any] = {}
        self._spec = specs[baseline]
        self._runners: list[Any] = []

    def _runner(self, row: int) -> Any:
        import copy

        core = self.core
        assert core.ep is not None
        phase = int(core.ep.start[row] % core.period)
        if phase not in self._templates:
            self._templates[phase] = self._spec.build(phase=phase)
        runner = copy.deepcopy(self._templates[phase])
        runner.reset()
        return runner

    def reset(self) -> Any:
        obs = self.venv.reset()
        self._runners = [self._runner(i) for i in range(self.num_envs)]
        return obs

    def base_gains(self) -> np.ndarray:
        """Step every row's baseline on the current sample; its gains (N, n, p)."""
        core = self.core
        ep = core.ep
        assert ep is not None
        K = np.empty((core.num_envs, core.n, core.p))
        for i, runner in enumerate(self._runners):
            k = int(core.k[i])
            runner.step(ep.y[i, k], ep.u[i, k], ep.mask[i, k])
            K[i] = runner_gain(runner, k, ep.mask[i, k])
        return K

    def gains(self, actions: np.ndarray) -> np.ndarray:
        """Step the baselines; the gains (N, n, p) the actions apply at the current step."""
        core = self.core
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(core.num_envs, -1), -1.0, 1.0)
        K_base = self.base_gains()
        # Corrections act on the channels the baseline used: a sample it rejected (an outlier
        # 1e3 standard deviations away) stays rejected exactly, whatever the correction.
        K = K_base
        if self.scale > 0:
            used = np.any(K_base != 0.0, axis=1, keepdims=True)  # (N, 1, p)
            A_r = a[:, -core.n * core.p :].reshape(-1, core.n, core.p)
            K = K_base + self.scale * core.gain_unit * A_r * used
        if self.gate:
            K = K * (1.0 + a[:, None, : core.p])
        return K

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self.core.encode(self.gains(actions)))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):
            self._runners[i] = self._runner(int(i))
        return obs, rewards, dones, infos


class Chi2Gate(VecEnvWrapper):
    """Gain envs: the policy may only down-weight samples the chi-square gated filter accepts.

    Residual learning around ``robust_chi2`` (:class:`baselines.robust.RobustKalmanFilter`
    with ``method="chi2"``, channel gating) in which a zero action is that filter
    and the policy can only remove information, never add a sample the gate rejected.
    The wrapper runs the gated filter's covariance recursion on the env's own
    estimate (so it never keeps a state of its own that an action could corrupt):
    at step ``k``, with the env's prior ``x_hat[k|k-1]``, the innovation
    ``nu = y[k] - C x_hat[k|k-1]`` and ``S = C P C^T + R``, channel ``i`` passes the
    gate when ``nu_i^2 / S_ii <= threshold`` (the filter's own test). The policy's action
    ``a`` in ``[-1, 1]^p`` sets per-sensor weights ``w_i = gate_i h(a_i)``,
    ``h(a) = clip((1 + a) / (1 - dead_zone), 0, 1)`` (``h = 1`` for ``a >= -dead_zone``,
    ``h(-1) = 0``: the sample is rejected exactly), and the env applies the Kalman
    gain of the update with ``R_w = R^1/2 diag(1 / w) R^T/2`` (a weight-0 channel is
    missing); ``P`` is updated with the same ``R_w``, so after a rejection the filter's
    covariance grows exactly as ``robust_chi2``'s does after its own rejections.
    With ``h = 1`` everywhere the env runs ``robust_chi2`` (checked in the tests).

    The observation gets ``2 p`` more entries, the filter's per-channel test
    statistics at the current step, each as ``log(1 + |z|)``: the whitened
    innovation ``z_i = nu_i / sqrt(S_ii)`` (the gate's statistic) and the
    leave-one-out one, ``nu_i`` after an update on the other gated channels,
    whitened by its own variance (the normalised residual of bad-data detection):
    with precise sensors and a prior uncertain mostly along the direction of the
    process noise, a replaced sample that falls inside the gate is still
    inconsistent with the other channels. Magnitudes only, as the gate's own test:
    noise and outliers are symmetric, so the decision does not depend on the sign
    (the signed innovations are in the env's observation), and a policy given the
    signs has to learn each decision twice from rare events. Part of the policy's
    input and output: training and evaluation both apply it.

    Parameters
    ----------
    venv : VecEnv
        A native Gain vector env (scenario with outliers).
    baseline : str
        The gated filter whose design (model, prior, gate threshold) is used; must be a
        chi-square channel-gated :class:`~baselines.robust.RobustKalmanFilter`.
    dead_zone : float
        In ``[0, 1)``: actions in ``[-dead_zone, 1]`` leave the sample's weight at 1.
    reward : {"env", "residual"}
        ``"residual"`` (training only; evaluations score ``info``): the reward of a step
        becomes ``(||e_chi2||^2 - ||e||^2) / mse_ref``, the env's reward plus that of
        ``robust_chi2`` itself run on the same episode (a shadow filter the actions do
        not reach). The added term does not depend on the actions (it is a function of
        the episode's data only), so the optimal policy is the same for every ``gamma``;
        it removes the huge reward noise of the outliers every estimator suffers
        (about -1e4 per step) and leaves the effect of the actions: 0 while the policy
        agrees with the gate.
    """

    def __init__(
        self,
        venv: VecEnv,
        baseline: str = "robust_chi2",
        dead_zone: float = 0.0,
        reward: str = "env",
    ) -> None:
        import scipy.stats
        from gymnasium import spaces

        from baselines.robust import GATE_PROBABILITY, RobustKalmanFilter
        from obsgym.envs._core import GainCore
        from obsgym.reference import available_estimators

        native = getattr(venv.unwrapped, "venv", None)
        core = getattr(getattr(native, "unwrapped", None), "core", None)
        if not isinstance(core, GainCore):
            raise CLIError("action_transform chi2_gate needs a Gain env")
        specs = available_estimators(core.scenario)
        if baseline not in specs:
            raise CLIError(
                f"action_transform chi2_gate: baseline must be one of {', '.join(specs)}; "
                f"got {baseline!r}"
            )
        f = specs[baseline].build()
        if not (isinstance(f, RobustKalmanFilter) and f.method == "chi2" and f.gating == "channel"):
            raise CLIError(
                f"action_transform chi2_gate: {baseline} is not a chi-square channel-gated "
                "RobustKalmanFilter"
            )
        self.dead_zone = float(dead_zone)
        if not (0.0 <= self.dead_zone < 1.0):
            raise CLIError(
                f"action_transform chi2_gate: dead_zone must be in [0, 1); got {dead_zone!r}"
            )
        if reward not in ("env", "residual"):
            raise CLIError(
                f"action_transform chi2_gate: reward must be 'env' or 'residual'; got {reward!r}"
            )
        self.residual_reward = reward == "residual"
        self.core, self.filter, self.baseline = core, f, baseline
        self.threshold = float(
            f.threshold if f.threshold is not None else scipy.stats.chi2.ppf(GATE_PROBABILITY, 1)
        )
        self._R_half = np.linalg.cholesky(f.R)
        base = venv.observation_space
        assert isinstance(base, spaces.Box)
        low = np.concatenate([base.low, np.full(2 * core.p, -np.inf, dtype=np.float32)])
        high = np.concatenate([base.high, np.full(2 * core.p, np.inf, dtype=np.float32)])
        super().__init__(
            venv,
            observation_space=spaces.Box(low, high, dtype=np.float32),
            action_space=spaces.Box(-1.0, 1.0, (core.p,), dtype=np.float32),
        )
        self.P = np.broadcast_to(f.P0, (core.num_envs, core.n, core.n)).copy()
        self.gate = np.ones((core.num_envs, core.p), dtype=bool)
        # The shadow robust_chi2 of the residual reward: its prior, covariance and the
        # reward term of the current step.
        self._xs = np.zeros((core.num_envs, core.n))
        self._Ps = self.P.copy()
        self._shadow_r = np.zeros(core.num_envs)

    def _gated_update(
        self, x: np.ndarray, P: np.ndarray, y: np.ndarray, mask: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The gate of ``robust_chi2`` for a batch: gate (N, p), innovations, ``z``, ``S``."""
        C, R = self.filter.C, self.filter.R
        nu = (y - x @ C.T) * mask
        S = np.einsum("ij,njk,lk->nil", C, P, C) + R
        z = nu / np.sqrt(np.diagonal(S, axis1=1, axis2=2))
        return mask & (z**2 <= self.threshold), nu, z, S

    def _reset_rows(self, rows: np.ndarray) -> None:
        self.P[rows] = self.filter.P0
        self._Ps[rows] = self.filter.P0
        self._xs[rows] = self.core.x_prior[rows]

    def _shadow_step(self) -> None:
        """Step the shadow ``robust_chi2`` on the current samples; store its reward term."""
        core, f = self.core, self.filter
        ep, refs = core.ep, core.refs
        assert ep is not None and refs is not None
        k = np.minimum(core.k, core.horizon - 1)
        gate, nu, _, _ = self._gated_update(
            self._xs, self._Ps, ep.y[core.rows, k], ep.mask[core.rows, k]
        )
        K, P_post = masked_update(self._Ps, f.C, f.R, gate)
        x_post = self._xs + np.einsum("nij,nj->ni", K, nu * gate)
        err = ep.x[core.rows, k] - x_post
        self._shadow_r = np.einsum("ij,ij->i", err, err) / refs.mse[core.rows, k]
        self._xs = x_post @ f.A.T + ep.u[core.rows, k] @ f.B.T
        P = f.A @ P_post @ f.A.T + f.W
        self._Ps = 0.5 * (P + np.swapaxes(P, 1, 2))

    # -- the filter
    def statistics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The current step's gate (N, p), whitened innovations ``z`` and leave-one-out ones."""
        core, C, R = self.core, self.filter.C, self.filter.R
        ep = core.ep
        assert ep is not None
        k = np.minimum(core.k, core.horizon - 1)
        mask = ep.mask[core.rows, k]
        gate, nu, z, _ = self._gated_update(core.x_prior, self.P, ep.y[core.rows, k], mask)
        loo = np.zeros_like(z)
        for i in range(core.p):
            others = gate.copy()
            others[:, i] = False
            K, P_i = masked_update(self.P, C, R, others)
            resid = nu[:, i] - np.einsum("nj,nj->n", (K.transpose(0, 2, 1) @ C[i]), nu * others)
            var = np.einsum("j,njk,k->n", C[i], P_i, C[i]) + R[i, i]
            loo[:, i] = resid / np.sqrt(var) * mask[:, i]
        self.gate = gate
        return gate, z, loo

    def weights(self, actions: np.ndarray) -> np.ndarray:
        """Per-sensor weights (N, p) in [0, 1] of actions (N, p) at the current step."""
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1), -1.0, 1.0)
        h = np.clip((1.0 + a) / (1.0 - self.dead_zone), 0.0, 1.0)
        return self.gate * h

    def gains(self, actions: np.ndarray) -> np.ndarray:
        """Apply the weights: the gains (N, n, p) of the weighted update; advances ``P``."""
        f = self.filter
        w = self.weights(actions)
        used = w > 0.0
        inv = np.where(used, 1.0 / np.where(used, w, 1.0), 1.0)
        R_w = (self._R_half[None] * inv[:, None, :]) @ self._R_half.T[None]
        K, P_post = masked_update(self.P, f.C, R_w, used)
        P = f.A @ P_post @ f.A.T + f.W
        self.P = 0.5 * (P + np.swapaxes(P, 1, 2))
        return K

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        _, z, loo = self.statistics()
        extra = np.concatenate([z, loo], axis=1)
        extra = np.log1p(np.abs(extra))
        return np.concatenate([np.asarray(obs, dtype=np.float32), extra.astype(np.float32)], axis=1)

    def reset(self) -> Any:
        obs = self.venv.reset()
        self._reset_rows(np.arange(self.num_envs))
        return self._observe(obs)

    def step_async(self, actions: np.ndarray) -> None:
        if self.residual_reward:
            self._shadow_step()
        self.venv.step_async(self.core.encode(self.gains(actions)))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self.residual_reward:
            rewards = (np.asarray(rewards, dtype=np.float64) + self._shadow_r).astype(np.float32)
        self._reset_rows(np.flatnonzero(dones))
        for i in np.flatnonzero(dones):
            if "terminal_observation" in infos[i]:
                # No sample follows the last step: its statistics are zero.
                term = np.asarray(infos[i]["terminal_observation"], dtype=np.float32)
                infos[i]["terminal_observation"] = np.concatenate(
                    [term, np.zeros(2 * self.core.p, dtype=np.float32)]
                )
        return self._observe(obs), rewards, dones, infos


OBS_TRANSFORMS = {"innovation_log": InnovationLogTransform}
ACTION_TRANSFORMS = {
    "sensor_gate": SensorGate,
    "baseline_gain": BaselineGain,
    "chi2_gate": Chi2Gate,
}


def _make(venv: VecEnv, spec: Any, table: dict[str, Any], what: str) -> VecEnv:
    if spec is None or spec is False:
        return venv
    kind = spec.get("type") if isinstance(spec, dict) else spec
    if kind not in table:
        raise CLIError(f"{what} must be one of {', '.join(table)}; got {spec!r}")
    options = {k: v for k, v in spec.items() if k != "type"} if isinstance(spec, dict) else {}
    try:
        return table[kind](venv, **options)
    except TypeError as err:
        raise CLIError(f"{what} {kind}: {err}") from err


def make_obs_transform(venv: VecEnv, spec: Any) -> VecEnv:
    """Wrap ``venv`` as a hyperparameter entry's ``obs_transform`` asks (None: unchanged)."""
    return _make(venv, spec, OBS_TRANSFORMS, "obs_transform")


def make_policy_io(venv: VecEnv, hyperparams: dict[str, Any] | None) -> VecEnv:
    """The wrappers that belong to the policy (``obs_transform``, ``action_transform``) of an entry.

    Training and every evaluation of the model apply the same ones.
    """
    hp = hyperparams or {}
    venv = _make(venv, hp.get("action_transform"), ACTION_TRANSFORMS, "action_transform")
    return make_obs_transform(venv, hp.get("obs_transform"))
