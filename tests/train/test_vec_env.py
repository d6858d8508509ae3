"""The fast path into SB3: :class:`train.sb3.vec_env.NativeVecEnv` against SB3's ``DummyVecEnv``.

Both run the same env with the same seed (sub-env ``i`` seeded ``seed + i``) and
the same actions; observations, rewards, dones, ``terminal_observation`` and
``TimeLimit.truncated`` must agree, as must the physical ``mse_ref`` and
``error_sq`` of each step. Gain envs include a sub-env driven to divergence,
so episodes end at different times.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from tests.conftest import ENV_IDS, GAIN_IDS
from train.sb3.vec_env import SB3_INFO_KEYS, NativeVecEnv, make_vec_env

N = 3
HORIZON = 20
STEPS = 50
SEED = 11


def _actions(env_id: str, act_dim: int) -> np.ndarray:
    rng = np.random.default_rng(3)
    if env_id in GAIN_IDS:
        a = rng.uniform(-0.2, 0.2, (STEPS, N, act_dim))
        a[4:, 0] = -1.0  # unstable gains: sub-env 0 diverges and terminates early
    else:
        a = rng.uniform(-1.0, 1.0, (STEPS, N, act_dim))
    return a.astype(np.float32)


def _dummy(env_id: str) -> DummyVecEnv:
    venv = DummyVecEnv([lambda: gym.make(env_id, horizon=HORIZON) for _ in range(N)])
    venv.seed(SEED)
    return venv


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_native_vec_env_matches_dummy_vec_env(env_id: str) -> None:
    native = NativeVecEnv(env_id, N, seed=SEED, env_kwargs={"horizon": HORIZON})
    dummy = _dummy(env_id)
    assert native.observation_space == dummy.observation_space
    assert native.action_space == dummy.action_space
    np.testing.assert_allclose(native.reset(), dummy.reset(), rtol=1e-6, atol=1e-6)
    actions = _actions(env_id, native.action_space.shape[0])
    n_done = n_terminated = 0
    for t, action in enumerate(actions):
        obs, rewards, dones, infos = native.step(action)
        obs_d, rewards_d, dones_d, infos_d = dummy.step(action)
        where = f"step {t}"
        np.testing.assert_allclose(obs, obs_d, rtol=1e-6, atol=1e-6, err_msg=where)
        assert rewards.dtype == rewards_d.dtype == np.float32
        np.testing.assert_allclose(rewards, rewards_d, rtol=1e-6, atol=1e-7, err_msg=where)
        np.testing.assert_array_equal(dones, dones_d, err_msg=where)
        for i in range(N):
            for key in SB3_INFO_KEYS:
                assert infos[i][key] == pytest.approx(infos_d[i][key], rel=1e-7, abs=1e-9), key
            if dones[i]:
                n_done += 1
                np.testing.assert_allclose(
                    infos[i]["terminal_observation"],
                    infos_d[i]["terminal_observation"],
                    rtol=1e-6,
                    atol=1e-6,
                    err_msg=where,
                )
                assert infos[i]["TimeLimit.truncated"] == infos_d[i]["TimeLimit.truncated"]
                n_terminated += not infos[i]["TimeLimit.truncated"]
            else:
                assert "terminal_observation" not in infos[i]
    assert n_done >= N  # every sub-env finished at least one episode
    assert n_terminated >= (1 if env_id in GAIN_IDS else 0)  # the diverged sub-env
    native.close()
    dummy.close()


def test_make_vec_env_builds_both_paths() -> None:
    native = make_vec_env("obsgym/LTIGain-v0", n_envs=2, seed=0)
    dummy = make_vec_env("obsgym/LTIGain-v0", n_envs=2, seed=0, native=False)
    assert isinstance(native, NativeVecEnv) and isinstance(dummy, DummyVecEnv)
    np.testing.assert_allclose(native.reset(), dummy.reset(), rtol=1e-6, atol=1e-6)
    assert [sc.horizon for sc in native.get_attr("scenario")] == [200, 200]
    assert dummy.get_attr("horizon") == [200, 200]
    native.close()
    dummy.close()
