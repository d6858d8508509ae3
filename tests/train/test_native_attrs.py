"""The native vector env's sub-env attributes answer as DummyVecEnv's sub-envs (gym.make)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from train.sb3.vec_env import NativeVecEnv

N, SEED, HORIZON = 3, 5, 30

#: What a ``gym.make`` env has and a row of a batched core cannot: the env object itself
#: (its one-row ``core``, ``unwrapped``), its wrappers (``env``, the checker's and
#: ``OrderEnforcing``'s flags, ``class_name``, ``wrapper_spec``, the wrapper-attribute
#: accessors) and its own lifecycle (``reset``, ``step``, ``close``: the vector env's).
NOT_PER_ROW = {
    "core",
    "unwrapped",
    "env",
    "class_name",
    "wrapper_spec",
    "checked_data_reuse",
    "checked_render",
    "checked_reset",
    "checked_step",
    "close_called",
    "has_reset",
    "get_wrapper_attr",
    "has_wrapper_attr",
    "set_wrapper_attr",
    "reset",
    "step",
    "close",
}


def _public_names(env: gym.Env) -> set[str]:
    """The public attributes of ``env`` and every wrapper under it (what get_wrapper_attr finds)."""
    names: set[str] = set()
    while True:
        names |= {name for name in dir(env) if not name.startswith("_")}
        if not hasattr(env, "env"):
            return names
        env = env.env


def _same(got, want, where: str) -> None:
    if dataclasses.is_dataclass(want) and not isinstance(want, type):
        for field in dataclasses.fields(want):
            _same(getattr(got, field.name), getattr(want, field.name), f"{where}.{field.name}")
    elif isinstance(want, np.ndarray):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=where)
    else:
        assert got == want, where


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("obsgym/LTIGain-v0", {"horizon": HORIZON}),
        ("obsgym/MultirateGain-v0", {"horizon": HORIZON, "render_mode": "rgb_array"}),
        ("obsgym/MismatchEstimate-v0", {"horizon": HORIZON, "history": 2}),
        ("obsgym/RandomPlantEstimate-v1", {"n": 2, "horizon": HORIZON}),
    ],
)
def test_every_sub_env_attribute_matches_dummy_vec_env(env_id: str, kwargs: dict) -> None:
    native = NativeVecEnv(env_id, N, seed=SEED, env_kwargs=kwargs)
    dummy = DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(N)])
    dummy.seed(SEED)
    native.reset()
    dummy.reset()
    names = _public_names(dummy.envs[0]) - NOT_PER_ROW
    for name in sorted(names):
        native.get_attr(name)  # every one answers
    spec = native.get_attr("spec")
    assert spec == dummy.get_attr("spec"), (spec[0], dummy.get_attr("spec")[0])
    assert spec[0].id == env_id and spec[0].kwargs["horizon"] == HORIZON
    for name in (
        "render_mode",
        "metadata",
        "observation_space",
        "action_space",
        "np_random_seed",
        "n",
        "m",
        "p",
        "horizon",
        "core_class",
    ):
        assert native.get_attr(name) == dummy.get_attr(name), name
    assert native.get_attr("spec", indices=[1]) == dummy.get_attr("spec", indices=[1])
    # np_random: each sub-env's own generator, seeded alike.
    rngs = native.get_attr("np_random")
    assert len({id(rng) for rng in rngs}) == N
    for rng, want in zip(rngs, dummy.get_attr("np_random"), strict=True):
        assert type(rng.bit_generator) is type(want.bit_generator)
    assert [s.horizon for s in native.get_attr("scenario")] == [HORIZON] * N
    assert [p.horizon for p in native.get_attr("problem")] == [HORIZON] * N
    if "gain_layout" in names:
        layouts = zip(native.get_attr("gain_layout"), dummy.get_attr("gain_layout"), strict=True)
        for got, want in layouts:
            _same(got, want, "gain_layout")
        both = zip(
            native.env_method("observer_step"), dummy.env_method("observer_step"), strict=True
        )
        for i, (got, want) in enumerate(both):
            _same(got, want, f"observer_step[{i}]")
    frames = native.get_images()
    if kwargs.get("render_mode") == "rgb_array":
        assert [f.shape for f in frames] == [f.shape for f in dummy.get_images()]
        assert native.render().shape == dummy.render().shape
    else:
        assert frames == [None] * N
    native.close()
    dummy.close()


@pytest.mark.parametrize("max_episode_steps", [None, 12, -1])
def test_spec_of_make_vec_is_that_of_make(max_episode_steps) -> None:
    """``get_attr("spec")`` of the native env is ``gym.make``'s (and SyncVectorEnv's) spec."""
    env_id = "obsgym/OutlierEstimate-v0"
    extra = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    native = gym.make_vec(
        env_id, num_envs=2, vectorization_mode="vector_entry_point", horizon=HORIZON, **extra
    )
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", horizon=HORIZON, **extra)
    want = gym.make(env_id, horizon=HORIZON, **extra).spec
    assert native.get_attr("spec") == sync.get_attr("spec") == (want, want)
    assert native.spec.kwargs["num_envs"] == 2  # the vector env's own spec is untouched
    direct = type(native.unwrapped)(2)
    assert direct.get_attr("spec") == (None, None)
