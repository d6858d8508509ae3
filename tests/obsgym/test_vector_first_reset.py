"""The native vector env's first reset with ``reset_mask`` matches ``SyncVectorEnv``'s."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import obsgym  # noqa: F401  (registers the ids)

IDS = ("obsgym/LTIEstimate-v0", "obsgym/MultirateGain-v0", "obsgym/MismatchEstimate-v0")


def _pair(env_id: str) -> tuple[gym.vector.VectorEnv, gym.vector.VectorEnv]:
    mode = AutoresetMode.DISABLED
    native = gym.make_vec(
        env_id, num_envs=3, vectorization_mode="vector_entry_point", autoreset_mode=mode
    )
    sync = gym.make_vec(
        env_id, num_envs=3, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}
    )
    return native, sync


def _same(a: object, b: object, what: str) -> None:
    """Equal up to the order of floating-point sums (batched core vs one-row envs)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, (what, a.shape, b.shape, a.dtype, b.dtype)
    if a.dtype.kind == "f":
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=what)
    else:
        np.testing.assert_array_equal(a, b, err_msg=what)


def _assert_same_info(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for key in a:
        _same(a[key], b[key], key)


@pytest.mark.parametrize("env_id", IDS)
def test_full_reset_mask_on_the_first_reset(env_id: str) -> None:
    native, sync = _pair(env_id)
    options = {"reset_mask": np.array([True, True, True])}
    obs_n, info_n = native.reset(seed=[0, 1, 2], options=dict(options))
    obs_s, info_s = sync.reset(seed=[0, 1, 2], options=dict(options))
    _same(obs_n, obs_s, "obs")
    _assert_same_info(info_n, info_s)
    # And the episodes go on alike.
    actions = np.zeros(native.action_space.shape, dtype=np.float32)
    for _ in range(3):
        step_n, step_s = native.step(actions), sync.step(actions)
        for what, a, b in zip(("obs", "reward", "terminated", "truncated"), step_n, step_s):
            _same(a, b, what)
        _assert_same_info(step_n[4], step_s[4])


def test_partial_reset_mask_on_the_first_reset_is_refused_in_one_line() -> None:
    native, sync = _pair("obsgym/LTIGain-v0")
    options = {"reset_mask": np.array([True, False, True])}
    with pytest.raises(ValueError, match=r"reset_mask'\] must be all True on the first reset"):
        native.reset(seed=[0, 1, 2], options=dict(options))
    with pytest.raises(ValueError):  # SyncVectorEnv cannot stack the missing observation
        sync.reset(seed=[0, 1, 2], options=dict(options))
