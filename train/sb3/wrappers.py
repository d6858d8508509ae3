"""obsgym's transforms on a vector env: :class:`TransformVecEnv` and what an entry asks for.

The transform objects of :mod:`train.sb3.transforms` (the ones the Gymnasium wrappers
of :mod:`train.sb3.gym_wrappers` run on one env) run here on all rows of obsgym's native
vector env at once. Reward transforms are training only (evaluations score the env's
MSE from ``info``, never rewards); observation and action transforms belong to the policy.

Under outliers (``obsgym/Outlier*``) the reward ``-||e||^2 / mse_ref`` of an estimator
that follows an outlier is of order ``-1e6`` while a good step earns about ``-1``: value
targets span six decades and a handful of samples dominate PPO's value loss. An entry can
compress them (:class:`train.sb3.gym_wrappers.RewardTransformWrapper`, run here as
:class:`RewardTransform`)

``{kind: log}``              ``r -> -log(1 - r)`` (-1 -> -0.69, -1e6 -> -13.8)
``{kind: clip, value: c}``   ``r -> max(r, -c)``
``{kind: scale, value: c}``  ``r -> c r``

or normalise them (``normalize: {norm_obs: false, norm_reward: true}``: SB3's
``VecNormalize`` divides by the running standard deviation of the discounted return,
which keeps the MSE objective up to scale). A Gain env's divergence lump
``-divergence_penalty * (horizon - k)`` is transformed as ``horizon - k`` steps of
``-divergence_penalty``, so compressing the rewards never makes diverging cheaper.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from obsgym.envs.vector import GainVectorEnv
from train.errors import ConfigError
from train.names import import_class, zoo_entries
from train.sb3.gym_wrappers import GYM_WRAPPERS
from train.sb3.transforms import (
    BaselineGainT,
    Chi2GateT,
    GainRows,
    InnovationLogT,
    RewardTransformT,
    SensorGateT,
    Transform,
)

__all__ = [
    "BaselineGain",
    "Chi2Gate",
    "InnovationLogTransform",
    "RewardTransform",
    "SensorGate",
    "TransformVecEnv",
    "make_obs_transform",
    "make_policy_io",
    "make_reward_transform",
    "make_training_wrappers",
    "wrapper_chain",
]


class TransformVecEnv(VecEnvWrapper):
    """A :class:`~train.sb3.transforms.Transform` on every sub-env of obsgym's native vector env.

    Subclasses name the transform (:attr:`transform_class`); keyword arguments go to
    it. ``transform`` is the transform object (its state: gate filters, baseline runners).
    """

    transform_class: type[Transform] = Transform

    def __init__(self, venv: VecEnv, **kwargs: Any) -> None:
        # The native GainVectorEnv under an SB3 NativeVecEnv, if that is what venv wraps.
        self.native: Any = venv.unwrapped
        env = getattr(getattr(self.native, "venv", None), "unwrapped", None)
        rows = GainRows(env, single=False) if isinstance(env, GainVectorEnv) else None
        self.transform = self.transform_class(rows, venv.num_envs, **kwargs)
        super().__init__(
            venv,
            observation_space=self.transform.observation_space(venv.observation_space),
            action_space=self.transform.action_space(venv.action_space),
        )

    def reset(self) -> Any:
        obs = self.venv.reset()
        self.transform.reset_rows(np.arange(self.num_envs))
        return self.transform.observe(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(self.transform.act(actions))

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        # A diverged episode: done, not a time-limit truncation (its reward is the lump).
        diverged = [
            bool(d) and not info.get("TimeLimit.truncated", False) for d, info in zip(dones, infos)
        ]
        info = self.native.batch_info if self.transform.needs_info else None
        rewards = self.transform.reward(rewards, diverged, info)
        done_rows = np.flatnonzero(dones)
        if len(done_rows):  # the rows that ended start a new episode (same-step autoreset)
            self.transform.reset_rows(done_rows)
        for i in done_rows:
            if "terminal_observation" in infos[i]:
                infos[i]["terminal_observation"] = self.transform.terminal(
                    infos[i]["terminal_observation"]
                )
        return self.transform.observe(obs), rewards, dones, infos


class RewardTransform(TransformVecEnv):
    """A monotone transform of the rewards (:class:`~train.sb3.transforms.RewardTransformT`).

    Parameters
    ----------
    venv : VecEnv
    kind : {"log", "clip", "scale"}
    value : float
        The clip level ``c`` (``r -> max(r, -c)``) or the factor (``r -> c r``).
    """

    transform_class = RewardTransformT

    def __init__(self, venv: VecEnv, kind: str, value: float = 1.0) -> None:
        super().__init__(venv, kind=kind, value=value)


class InnovationLogTransform(TransformVecEnv):
    """Gain envs: whitened, log-compressed innovations (:class:`.transforms.InnovationLogT`).

    Policy input: training and evaluation both apply it (the run's config records it).
    """

    transform_class = InnovationLogT


class SensorGate(TransformVecEnv):
    """Gain envs with ``residual=True``: per-sensor gates (:class:`.transforms.SensorGateT`).

    Policy output: training and evaluation both apply it.
    """

    transform_class = SensorGateT


class BaselineGain(TransformVecEnv):
    """Gain envs: corrections of a baseline's gain (:class:`~train.sb3.transforms.BaselineGainT`).

    Policy output: training and evaluation both apply it.
    """

    transform_class = BaselineGainT


class Chi2Gate(TransformVecEnv):
    """Gain envs: down-weights of the chi-square gate's samples (:class:`.transforms.Chi2GateT`).

    Policy input and output: training and evaluation both apply it. ``filter``,
    ``threshold`` and ``P`` are the gated filter's design and covariances (N, n, n).
    """

    transform_class = Chi2GateT

    @property
    def filter(self) -> Any:
        return self.transform.gate_filter.filter  # type: ignore[attr-defined]

    @property
    def threshold(self) -> float:
        return self.transform.gate_filter.threshold  # type: ignore[attr-defined, no-any-return]

    @property
    def P(self) -> np.ndarray:
        return self.transform.gate_filter.P  # type: ignore[attr-defined, no-any-return]


_TRANSFORMS: dict[str, dict[str, type[TransformVecEnv]]] = {
    "obs_transform": {"innovation_log": InnovationLogTransform},
    "action_transform": {
        "sensor_gate": SensorGate,
        "baseline_gain": BaselineGain,
        "chi2_gate": Chi2Gate,
    },
}


def _make(venv: VecEnv, spec: Any, what: str) -> VecEnv:
    """Wrap ``venv`` in the ``what`` (``obs_transform``, ``action_transform``) ``spec`` names."""
    table = _TRANSFORMS[what]
    if spec is None or spec is False:
        return venv
    kind = spec.get("type") if isinstance(spec, dict) else spec
    if kind not in table:
        raise ConfigError(f"{what} must be one of {', '.join(table)}; got {spec!r}")
    options = {k: v for k, v in spec.items() if k != "type"} if isinstance(spec, dict) else {}
    try:
        return table[kind](venv, **options)
    except TypeError as err:
        raise ConfigError(f"{what} {kind}: {err}") from err


def make_reward_transform(venv: VecEnv, spec: Any) -> VecEnv:
    """Wrap ``venv`` as a hyperparameter entry's ``reward_transform`` asks (None: unchanged)."""
    if spec is None or spec is False:
        return venv
    if isinstance(spec, str):
        spec = {"type": spec}
    if not isinstance(spec, dict) or "type" not in spec:
        raise ConfigError(f"reward_transform must be a mapping with a 'type'; got {spec!r}")
    unknown = set(spec) - {"type", "value"}
    if unknown:
        raise ConfigError(f"reward_transform takes the keys type and value; got {sorted(unknown)}")
    return RewardTransform(venv, spec["type"], spec.get("value", 1.0))


def make_obs_transform(venv: VecEnv, spec: Any) -> VecEnv:
    """Wrap ``venv`` as a hyperparameter entry's ``obs_transform`` asks (None: unchanged)."""
    return _make(venv, spec, "obs_transform")


def wrapper_chain(hyperparams: dict[str, Any] | None) -> list[tuple[str, Any]]:
    """The wrappers of an entry as ``(slot, spec)`` pairs, innermost first.

    ``env_wrapper`` entries (obsgym's Gymnasium wrappers, :data:`GYM_WRAPPERS`) become
    their native counterparts: slot ``action_transform``, ``obs_transform`` or
    ``reward_transform`` with the spec of those keys of an entry; then those keys, in
    that order; then ``vec_env_wrapper`` classes (slot ``vec_env_wrapper``, spec
    ``(class, kwargs)``).
    """
    hp = hyperparams or {}
    chain: list[tuple[str, Any]] = []
    for name, kwargs in zoo_entries(hp.get("env_wrapper"), "env_wrapper"):
        if name not in GYM_WRAPPERS:
            raise ConfigError(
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


def _wrap(venv: VecEnv, hyperparams: dict[str, Any] | None, training: bool) -> VecEnv:
    for slot, spec in wrapper_chain(hyperparams):
        if slot == "vec_env_wrapper":
            cls, kwargs = spec
            venv = cls(venv, **kwargs)
        elif slot == "reward_transform":
            venv = make_reward_transform(venv, spec) if training else venv
        else:
            venv = _make(venv, spec, slot)
    return venv


def make_policy_io(venv: VecEnv, hyperparams: dict[str, Any] | None) -> VecEnv:
    """The wrappers that belong to the policy (all but the reward transforms) of an entry.

    Training and every evaluation of the model apply the same ones (:func:`wrapper_chain`).
    """
    return _wrap(venv, hyperparams, training=False)


def make_training_wrappers(venv: VecEnv, hyperparams: dict[str, Any] | None) -> VecEnv:
    """Every wrapper of an entry, the training-only reward transforms included, in order."""
    return _wrap(venv, hyperparams, training=True)
