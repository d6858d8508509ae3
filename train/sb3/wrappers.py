"""Reward transforms (training only) and observation transforms (training and evaluation).

Evaluation always scores the env's own MSE from ``info``, never these rewards.

Under outliers (``obsgym/Outlier*``) the per-step reward
``-||e||^2 / mse_ref`` of an estimator that follows an outlier is of order
``-1e6`` while a good step earns about ``-1``: value targets span six decades
and PPO's value loss is dominated by a handful of samples. A hyperparameter
entry can ask for (rl-zoo3's ``env_wrapper`` key naming
:class:`train.sb3.gym_wrappers.RewardTransformWrapper`, whose native
counterpart is :class:`RewardTransform`; the older ``reward_transform: {type: log}``
is still read)

``{kind: log}``              ``r -> -log(1 - r)`` (-1 -> -0.69, -1e6 -> -13.8)
``{kind: clip, value: c}``   ``r -> max(r, -c)``
``{kind: scale, value: c}``  ``r -> c r``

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

from obsgym.envs.vector import GainVectorEnv
from train.config import CLIError
from train.sb3.gating import (
    REWARD_KINDS,
    Chi2GateFilter,
    check_reward_transform,
    innovation_log,
    innovation_scale,
    transform_rewards,
)

__all__ = [
    "BaselineGain",
    "Chi2Gate",
    "InnovationLogTransform",
    "RewardTransform",
    "SensorGate",
    "make_obs_transform",
    "make_policy_io",
    "make_reward_transform",
    "make_training_wrappers",
    "wrapper_chain",
]

KINDS = REWARD_KINDS


def _native_gain_env(venv: VecEnv) -> GainVectorEnv | None:
    """The native :class:`~obsgym.envs.vector.GainVectorEnv` under an SB3 ``NativeVecEnv``."""
    native = getattr(venv.unwrapped, "venv", None)
    env = getattr(native, "unwrapped", None)
    return env if isinstance(env, GainVectorEnv) else None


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
        self.kind, self.value = check_reward_transform(kind, value)
        env = _native_gain_env(venv)
        self._penalty = None if env is None else env.gain_layout.divergence_penalty

    def transform(self, rewards: np.ndarray) -> np.ndarray:
        return transform_rewards(self.kind, self.value, rewards)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        # A diverged episode: done, not a time-limit truncation (its reward is the lump).
        diverged = [
            bool(d) and not info.get("TimeLimit.truncated", False) for d, info in zip(dones, infos)
        ]
        out = transform_rewards(self.kind, self.value, rewards, diverged, self._penalty)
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
        env = _native_gain_env(venv)
        if env is None:
            raise CLIError(
                "obs_transform innovation_log needs a Gain env (its observation holds innovations)"
            )
        layout = env.gain_layout
        self.index = layout.innovation_index
        self.scale = innovation_scale(layout)
        self.sigma = self.scale[: layout.p]  # innovation std in observation units

    def transform(self, obs: np.ndarray) -> np.ndarray:
        return innovation_log(obs, self.index, self.scale)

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

        env = _native_gain_env(venv)
        if env is None or not env.gain_layout.residual:
            raise CLIError("action_transform sensor_gate needs a Gain env with residual=True")
        self.env = env
        self.layout = layout = env.gain_layout
        self.residual = bool(residual)
        size = layout.p + (layout.n * layout.p if self.residual else 0)
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, (size,), dtype=np.float32))

    def gains(self, actions: np.ndarray) -> np.ndarray:
        """The gains (N, n, p) that gate actions (N, p [+ n p]) apply at the current step."""
        lay = self.layout
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1), -1.0, 1.0)
        K = self.env.observer_step().K_ref  # (N, n, p)
        if self.residual:
            K = K + lay.gain_unit * a[:, lay.p :].reshape(-1, lay.n, lay.p)
        return K * (1.0 + a[:, None, : lay.p])

    def env_actions(self, actions: np.ndarray) -> np.ndarray:
        """The Gain env's actions (N, n p): ``(K - K_ref) / gain_unit`` (the env adds ``K_ref``)."""
        lay = self.layout
        K_ref = self.env.observer_step().K_ref
        delta = (self.gains(actions) - K_ref) / lay.gain_unit
        return np.clip(delta, -1.0, 1.0).reshape(self.num_envs, -1).astype(np.float32)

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
        from obsgym.reference import available_estimators

        env = _native_gain_env(venv)
        if env is None:
            raise CLIError("action_transform baseline_gain needs a Gain env")
        specs = available_estimators(env.scenario)
        if baseline not in specs:
            raise CLIError(
                "action_transform baseline_gain: baseline must be one of "
                f"{', '.join(specs)}; got {baseline!r}"
            )
        self.scale = float(scale)
        if not (np.isfinite(self.scale) and self.scale >= 0):
            raise CLIError(f"action_transform baseline_gain: scale must be >= 0; got {scale!r}")
        from gymnasium import spaces

        self.env = env
        self.layout = lay = env.gain_layout
        self.gate = bool(gate)
        size = (lay.n * lay.p if self.scale > 0 else 0) + (lay.p if self.gate else 0)
        if size == 0:
            raise CLIError("action_transform baseline_gain: scale = 0 needs gate: true")
        super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, (size,), dtype=np.float32))
        self.baseline = baseline
        self._templates: dict[int, Any] = {}
        self._spec = specs[baseline]
        self._runners: list[Any] = []

    def _runner(self, phase: int) -> Any:
        """A fresh runner of the baseline for an episode starting at sampling ``phase``."""
        import copy

        if phase not in self._templates:
            self._templates[phase] = self._spec.build(phase=phase)
        runner = copy.deepcopy(self._templates[phase])
        runner.reset()
        return runner

    def reset(self) -> Any:
        obs = self.venv.reset()
        phases = self.env.observer_step().phase
        self._runners = [self._runner(int(phases[i])) for i in range(self.num_envs)]
        return obs

    def base_gains(self) -> np.ndarray:
        """Step every row's baseline on the current sample; its gains (N, n, p)."""
        lay, step = self.layout, self.env.observer_step()
        K = np.empty((self.num_envs, lay.n, lay.p))
        for i, runner in enumerate(self._runners):
            runner.step(step.y[i], step.u[i], step.mask[i])
            K[i] = runner_gain(runner, int(step.k[i]), step.mask[i])
        return K

    def gains(self, actions: np.ndarray) -> np.ndarray:
        """Step the baselines; the gains (N, n, p) the actions apply at the current step."""
        lay = self.layout
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1), -1.0, 1.0)
        K_base = self.base_gains()
        # Corrections act on the channels the baseline used: a sample it rejected (an outlier
        # 1e3 standard deviations away) stays rejected exactly, whatever the correction.
        K = K_base
        if self.scale > 0:
            used = np.any(K_base != 0.0, axis=1, keepdims=True)  # (N, 1, p)
            A_r = a[:, -lay.n * lay.p :].reshape(-1, lay.n, lay.p)
            K = K_base + self.scale * lay.gain_unit * A_r * used
        if self.gate:
            K = K * (1.0 + a[:, None, : lay.p])
        return K

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self.env.gain_to_action(self.gains(actions)))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        done_rows = np.flatnonzero(dones)
        if len(done_rows):  # the rows that ended start a new episode (same-step autoreset)
            phases = self.env.observer_step().phase
            for i in done_rows:
                self._runners[i] = self._runner(int(phases[i]))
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
        from gymnasium import spaces

        env = _native_gain_env(venv)
        if env is None:
            raise CLIError("action_transform chi2_gate needs a Gain env")
        self.native = venv.unwrapped
        self.env = env
        self.gate_filter = Chi2GateFilter(env.scenario, venv.num_envs, baseline, dead_zone, reward)
        p = env.gain_layout.p
        base = venv.observation_space
        assert isinstance(base, spaces.Box)
        low = np.concatenate([base.low, np.full(2 * p, -np.inf, dtype=np.float32)])
        high = np.concatenate([base.high, np.full(2 * p, np.inf, dtype=np.float32)])
        super().__init__(
            venv,
            observation_space=spaces.Box(low, high, dtype=np.float32),
            action_space=spaces.Box(-1.0, 1.0, (p,), dtype=np.float32),
        )

    # The gated filter's design and state (Chi2GateFilter), for the tests and the curious.
    @property
    def filter(self) -> Any:
        return self.gate_filter.filter

    @property
    def threshold(self) -> float:
        return self.gate_filter.threshold

    @property
    def P(self) -> np.ndarray:
        return self.gate_filter.P

    def _observe(self, obs: np.ndarray) -> np.ndarray:
        extra = self.gate_filter.statistics(self.env.observer_step())
        return np.concatenate([np.asarray(obs, dtype=np.float32), extra.astype(np.float32)], axis=1)

    def reset(self) -> Any:
        obs = self.venv.reset()
        rows = np.arange(self.num_envs)
        self.gate_filter.reset_rows(rows, self.env.observer_step().x_prior)
        return self._observe(obs)

    def step_async(self, actions: np.ndarray) -> None:
        if self.gate_filter.residual_reward:
            self.gate_filter.shadow_update(self.env.observer_step())
        self.venv.step_async(self.env.gain_to_action(self.gate_filter.gains(actions)))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self.gate_filter.residual_reward:
            info = self.native.batch_info  # the step just taken, for every sub-env
            shadow = self.gate_filter.shadow_reward(info["state"], info["mse_ref"])
            rewards = (np.asarray(rewards, dtype=np.float64) + shadow).astype(np.float32)
        done_rows = np.flatnonzero(dones)
        if len(done_rows):
            self.gate_filter.reset_rows(done_rows, self.env.observer_step().x_prior[done_rows])
        p = self.env.gain_layout.p
        for i in done_rows:
            if "terminal_observation" in infos[i]:
                # No sample follows the last step: its statistics are zero.
                term = np.asarray(infos[i]["terminal_observation"], dtype=np.float32)
                infos[i]["terminal_observation"] = np.concatenate(
                    [term, np.zeros(2 * p, dtype=np.float32)]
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


def wrapper_chain(hyperparams: dict[str, Any] | None) -> list[tuple[str, Any]]:
    """The wrappers of an entry as ``(slot, spec)`` pairs, innermost first.

    ``env_wrapper`` entries (obsgym's Gymnasium wrappers, :data:`GYM_WRAPPERS`)
    become their native counterparts: slot ``action_transform``,
    ``obs_transform`` or ``reward_transform`` with the spec of
    :func:`make_policy_io`'s old keys; then those old keys, in that order; then
    ``vec_env_wrapper`` classes (slot ``vec_env_wrapper``, spec ``(class, kwargs)``).
    """
    from train.config import import_class, zoo_entries
    from train.sb3.gym_wrappers import GYM_WRAPPERS

    hp = hyperparams or {}
    chain: list[tuple[str, Any]] = []
    for name, kwargs in zoo_entries(hp.get("env_wrapper"), "env_wrapper"):
        if name not in GYM_WRAPPERS:
            raise CLIError(
                f"env_wrapper must name obsgym's wrappers ({', '.join(GYM_WRAPPERS)}) for "
                f"obsgym's native vector env; got {name!r} (rl_zoo3.train runs any wrapper)"
            )
        chain.append(GYM_WRAPPERS[name].native_spec(kwargs))
    for slot in ("action_transform", "obs_transform", "reward_transform"):
        if hp.get(slot) not in (None, False):
            chain.append((slot, hp[slot]))
    for name, kwargs in zoo_entries(hp.get("vec_env_wrapper"), "vec_env_wrapper"):
        chain.append(("vec_env_wrapper", (import_class(name, "vec_env_wrapper"), kwargs)))
    return chain


def _apply(venv: VecEnv, slot: str, spec: Any) -> VecEnv:
    if slot == "action_transform":
        return _make(venv, spec, ACTION_TRANSFORMS, "action_transform")
    if slot == "obs_transform":
        return make_obs_transform(venv, spec)
    if slot == "reward_transform":
        return make_reward_transform(venv, spec)
    cls, kwargs = spec
    return cls(venv, **kwargs)  # type: ignore[no-any-return]


def make_policy_io(venv: VecEnv, hyperparams: dict[str, Any] | None) -> VecEnv:
    """The wrappers that belong to the policy (all but the reward transforms) of an entry.

    Training and every evaluation of the model apply the same ones
    (:func:`wrapper_chain`, in its order).
    """
    for slot, spec in wrapper_chain(hyperparams):
        if slot != "reward_transform":
            venv = _apply(venv, slot, spec)
    return venv


def make_training_wrappers(venv: VecEnv, hyperparams: dict[str, Any] | None) -> VecEnv:
    """Every wrapper of an entry, the training-only reward transforms included, in order."""
    for slot, spec in wrapper_chain(hyperparams):
        venv = _apply(venv, slot, spec)
    return venv
