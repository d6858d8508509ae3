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


def _same_info_dicts(actual: dict, expected: dict, where: str) -> None:
    assert set(actual) == set(expected), f"{where}: keys differ: {set(actual) ^ set(expected)}"
    for key, exp in expected.items():
        act = actual[key]
        assert type(act) is type(exp), f"{where}[{key!r}]: {type(act)} != {type(exp)}"
        if isinstance(exp, np.ndarray):
            assert act.dtype == exp.dtype, f"{where}[{key!r}]"
        np.testing.assert_allclose(act, exp, rtol=1e-7, atol=1e-9, err_msg=f"{where}[{key!r}]")


@pytest.mark.parametrize("env_id", ["obsgym/MultirateGain-v0", "obsgym/OutlierEstimate-v0"])
def test_native_vec_env_answers_as_dummy_vec_env(env_id: str) -> None:
    """reset_infos, get_attr, env_method, set_attr, seed and env_is_wrapped as DummyVecEnv's.

    ``residual=True`` makes each sub-env's action encoder depend on its own
    current step (``K_ref[k]`` / ``x_hat_ref[k]``), so the rows must be told apart.
    """
    from stable_baselines3.common.monitor import Monitor

    kwargs = {"horizon": HORIZON, "residual": True}
    native = NativeVecEnv(env_id, N, seed=SEED, env_kwargs=kwargs)
    dummy = DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(N)])
    dummy.seed(SEED)
    native.reset()
    dummy.reset()
    for i in range(N):
        _same_info_dicts(native.reset_infos[i], dummy.reset_infos[i], f"reset_infos[{i}]")
    for name in ("horizon", "n", "m", "p", "render_mode", "np_random_seed"):
        assert native.get_attr(name) == dummy.get_attr(name), name
    assert native.get_attr("n", indices=[0, 2]) == dummy.get_attr("n", indices=[0, 2])
    assert native.get_attr("observation_space") == dummy.get_attr("observation_space")
    assert [s.horizon for s in native.get_attr("scenario")] == [HORIZON] * N
    assert native.env_method("render") == dummy.env_method("render") == [None] * N
    both = zip(native.env_method("baselines"), dummy.env_method("baselines"), strict=True)
    for i, (got, want) in enumerate(both):
        assert {k: (s.name, s.form, s.description) for k, s in got.items()} == {
            k: (s.name, s.form, s.description) for k, s in want.items()
        }, i
    gain = env_id.endswith("Gain-v0")
    encoder = "gain_to_action" if gain else "estimate_to_action"
    core = native.venv.unwrapped.core
    value = np.random.default_rng(0).normal(size=(core.n, core.p) if gain else (core.n,))
    value *= core.gain_unit if gain else core.x_scale

    def same_encoder(where: str) -> None:
        got, want = native.env_method(encoder, value), dummy.env_method(encoder, value)
        assert len(got) == len(want) == N
        for i in range(N):
            np.testing.assert_allclose(got[i], want[i], rtol=1e-6, atol=1e-7, err_msg=where)
        differed.append(not np.allclose(got[0], got[1]))
        one = native.env_method(encoder, value, indices=1)
        np.testing.assert_array_equal(one[0], got[1], err_msg=where)
        method = native.get_attr(encoder, indices=[2])[0]
        np.testing.assert_array_equal(method(value), got[2], err_msg=where)

    actions = _actions(env_id, native.action_space.shape[0])
    differed: list[bool] = []
    same_encoder("after reset")
    resets = 0
    for t in range(STEPS):
        _, _, dones, _ = native.step(actions[t])
        _, _, dones_d, _ = dummy.step(actions[t])
        np.testing.assert_array_equal(dones, dones_d)
        for i in np.flatnonzero(dones):
            _same_info_dicts(native.reset_infos[i], dummy.reset_infos[i], f"step {t}: {i}")
            resets += 1
        if t % 7 == 0 or dones.any():
            same_encoder(f"step {t}")
    assert resets >= N
    assert any(differed), "residual: the rows' encoders must differ at some step"
    # set_attr: new attributes per sub-env, read back as DummyVecEnv reads them.
    for venv in (native, dummy):
        venv.set_attr("tag", "only one", indices=[1])
        assert venv.get_attr("tag", indices=1) == ["only one"]
        with pytest.raises(AttributeError, match="tag"):
            venv.get_attr("tag", indices=[0])
    with pytest.raises(AttributeError, match="cannot set 'horizon' per sub-env"):
        native.set_attr("horizon", 5)
    assert native.get_attr("horizon") == [HORIZON] * N
    # seed: SB3's rule (None draws a random base seed), applied at the next reset.
    assert native.seed(5) == dummy.seed(5) == [5, 6, 7]
    np.testing.assert_allclose(native.reset(), dummy.reset(), rtol=1e-6, atol=1e-6)
    assert native.get_attr("np_random_seed") == dummy.get_attr("np_random_seed") == [5, 6, 7]
    for venv in (native, dummy):
        seeds = venv.seed()
        assert all(isinstance(s, int) for s in seeds) and np.all(np.diff(seeds) == 1)
    assert native.env_is_wrapped(Monitor) == dummy.env_is_wrapped(Monitor) == [False] * N
    assert native.env_is_wrapped(Monitor, indices=[0]) == [False]
    native.close()
    dummy.close()


def test_reset_infos_read_late_are_each_sub_envs_latest() -> None:
    """``reset_infos`` read once after many autoresets: each row's latest, as DummyVecEnv's."""
    env_id = "obsgym/GPSWheelGain-v0"
    native = NativeVecEnv(env_id, N, seed=SEED, env_kwargs={"horizon": HORIZON})
    dummy = _dummy(env_id)
    native.reset()
    dummy.reset()
    ends = np.zeros(N, dtype=int)
    for action in _actions(env_id, native.action_space.shape[0]):
        ends += native.step(action)[2]
        dummy.step(action)
    assert ends[0] > 2 and ends.min() >= 1  # row 0 ended several times, every row once
    held = native.reset_infos
    for i in range(N):
        _same_info_dicts(held[i], dummy.reset_infos[i], f"reset_infos[{i}]")
    native.close()
    dummy.close()
