"""Actions, gain scales and schedules the envs refuse."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from obsgym.sensing import MAX_FRAME_PERIOD, SensingSchedule
from tests.conftest import GAIN_IDS


@pytest.mark.parametrize("env_id", ["obsgym/LTIEstimate-v0", "obsgym/MultirateGain-v0"])
@pytest.mark.parametrize("kind", ["complex128", "complex64", "list", "str", "object"])
def test_non_real_actions_are_refused(env_id: str, kind: str, make_env) -> None:
    env = make_env(env_id)
    env.reset(seed=0)
    d = env.action_space.shape[0]
    action = {
        "complex128": np.full(d, 0.1 + 0.2j),
        "complex64": np.full(d, 0.1 + 0.2j, dtype=np.complex64),
        "list": [0.1 + 0.2j] * d,
        "str": np.array(["0.1"] * d),
        "object": np.array([0.1] * d, dtype=object),
    }[kind]
    with pytest.raises(ValueError, match=r"action must hold real numbers; got dtype"):
        env.step(action)
    env.step(np.zeros(d, dtype=np.float32))  # nothing was consumed by the refused action


def test_vector_env_refuses_complex_actions() -> None:
    venv = gym.make_vec("obsgym/LTIGain-v0", 2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must hold real numbers; got dtype complex128"):
        venv.step(np.full((2, 2), 0.1 + 0.0j))
    venv.close()


@pytest.mark.parametrize("env_id", GAIN_IDS)
def test_gain_scale_upper_bound(env_id: str, make_env) -> None:
    limit = make_env(env_id).unwrapped.problem.gain_scale_max
    assert 1e30 < limit < 1e300
    with pytest.raises(ValueError, match=r"gain_scale must be at most .*; got 1e\+300"):
        make_env(env_id, gain_scale=1e300)
    with pytest.raises(ValueError, match=r"gain_scale must be at most"):
        make_env(env_id, gain_scale=limit * 1.01)
    # Just inside the bound the reference gains of a whole episode survive the float32 action.
    env = make_env(env_id, gain_scale=limit * 0.99)
    _, info = env.reset(seed=0)
    core = env.unwrapped.core
    for _ in range(core.horizon):
        K_ref = info["K_ref"]
        action = env.unwrapped.gain_to_action(K_ref)
        decoded = core.gain_unit * action.astype(np.float64).reshape(core.n, core.p)
        np.testing.assert_allclose(decoded, K_ref, rtol=1e-6, atol=1e-12 * np.abs(K_ref).max())
        _, _, terminated, truncated, info = env.step(action)
        assert not terminated
        np.testing.assert_allclose(info["K"], decoded, rtol=1e-12)
    assert truncated


def test_frame_period_is_capped() -> None:
    with pytest.raises(ValueError, match=r"lcm\(997, 991\) <= 1024; got lcm = 988027"):
        SensingSchedule((997, 991))
    with pytest.raises(ValueError, match=r"periods must have a frame period"):
        SensingSchedule((31, 32, 33))
    assert SensingSchedule((32, 32 * 32)).period == MAX_FRAME_PERIOD
