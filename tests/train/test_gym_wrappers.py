"""obsgym's transforms as Gymnasium wrappers, through the Gain env's public observer view (16.3)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

from train.errors import ConfigError
from train.sb3.gym_wrappers import Chi2GateWrapper, InnovationLogWrapper, RewardTransformWrapper
from train.sb3.vec_env import NativeVecEnv
from train.sb3.wrappers import make_training_wrappers

OUTLIER_KWARGS = {"history": 2, "gain_scale": 10.0}
GATE = {"baseline": "robust_chi2", "dead_zone": 0.2, "reward": "residual"}


@pytest.mark.parametrize("vector", [False, True])
def test_observer_step_is_the_observer_prior_and_innovation(vector):
    """x_prior[k+1] = A x_hat[k|k] + B u[k]; innovation = mask * (y - C x_prior)."""
    if vector:
        env = gym.make_vec("obsgym/MultirateGain-v0", 3, vectorization_mode="vector_entry_point")
        base = env.unwrapped
    else:
        env = gym.make("obsgym/MultirateGain-v0")
        base = env.unwrapped
    _, info = env.reset(seed=2)
    layout = base.gain_layout
    step = base.observer_step()
    N = 3 if vector else 1
    np.testing.assert_allclose(step.x_prior, np.tile(base.scenario.plant.x0_mean, (N, 1)))
    rng = np.random.default_rng(0)
    for k in range(12):
        assert np.all(step.k == k)
        expected_nu = (step.y - step.x_prior @ layout.C.T) * step.mask
        np.testing.assert_allclose(step.innovation, expected_nu, rtol=1e-12, atol=1e-12)
        assert np.all(step.y[~step.mask] == 0.0)
        a = rng.uniform(-0.1, 0.1, (N, layout.n * layout.p)).astype(np.float32)
        _, _, _, _, info = env.step(a if vector else a[0])
        x_post = np.reshape(info["x_hat"], (N, layout.n))
        nxt = base.observer_step()
        np.testing.assert_allclose(
            nxt.x_prior, x_post @ layout.A.T + step.u @ layout.B.T, rtol=1e-12, atol=1e-12
        )
        # The applied gain: x_hat[k|k] = x_prior + K innovation.
        K = np.reshape(info["K"], (N, layout.n, layout.p))
        np.testing.assert_allclose(
            x_post, step.x_prior + np.einsum("nij,nj->ni", K, step.innovation), atol=1e-12
        )
        step = nxt
    obs_index = layout.innovation_index
    assert obs_index.shape == (layout.history * layout.p,)
    env.close()


def _native(env_id, n, seed, kwargs, hp):
    return make_training_wrappers(NativeVecEnv(env_id, n, seed=seed, env_kwargs=kwargs), hp)


def _dummy(env_id, n, seed, kwargs, wrap):
    venv = DummyVecEnv([lambda: wrap(gym.make(env_id, **kwargs)) for _ in range(n)])
    venv.seed(seed)
    return venv


def _same_trajectories(native, dummy, steps, low, high, seed=0):
    rng = np.random.default_rng(seed)
    np.testing.assert_array_equal(native.reset(), dummy.reset())
    assert native.observation_space == dummy.observation_space
    assert native.action_space == dummy.action_space
    n_done = 0
    for _ in range(steps):
        a = rng.uniform(low, high, (native.num_envs, *native.action_space.shape))
        o1, r1, d1, i1 = native.step(a.astype(np.float32))
        o2, r2, d2, i2 = dummy.step(a.astype(np.float32))
        np.testing.assert_array_equal(d1, d2)
        np.testing.assert_array_equal(o1, o2)
        # The single and the native env evaluate the reward's formula in different orders:
        # equal to float32 rounding (2 ulp).
        np.testing.assert_allclose(r1, r2, rtol=2.5e-7, atol=0)
        for i in np.flatnonzero(d1):
            n_done += 1
            np.testing.assert_array_equal(
                i1[i]["terminal_observation"], i2[i]["terminal_observation"]
            )
    return n_done


def test_chi2_gate_and_innovation_log_wrappers_match_the_native_path():
    """Under DummyVecEnv the Gymnasium wrappers give the native VecEnv wrappers' numbers."""
    hp = {
        "env_wrapper": [
            {"train.sb3.gym_wrappers.Chi2GateWrapper": GATE},
            "train.sb3.gym_wrappers.InnovationLogWrapper",
            {"train.sb3.gym_wrappers.RewardTransformWrapper": {"kind": "log"}},
        ]
    }

    def wrap(env):
        return RewardTransformWrapper(InnovationLogWrapper(Chi2GateWrapper(env, **GATE)), "log")

    native = _native("obsgym/OutlierGain-v0", 3, 4, OUTLIER_KWARGS, hp)
    dummy = _dummy("obsgym/OutlierGain-v0", 3, 4, OUTLIER_KWARGS, wrap)
    # Two episodes and a bit (horizon 300): resets inside the loop.
    assert _same_trajectories(native, dummy, 650, -1.0, 1.0) == 6


def test_reward_transform_wrapper_matches_the_native_lump_per_remaining_step():
    """Large random gains diverge: the lump penalty is transformed per remaining step."""
    kwargs = {"divergence_penalty": 1e10}
    hp = {"env_wrapper": [{"train.sb3.gym_wrappers.RewardTransformWrapper": {"kind": "log"}}]}
    native = _native("obsgym/MultirateGain-v0", 4, 1, kwargs, hp)
    dummy = _dummy("obsgym/MultirateGain-v0", 4, 1, kwargs, lambda e: RewardTransformWrapper(e))
    seen = 0
    rng = np.random.default_rng(5)
    native.reset(), dummy.reset()
    for _ in range(300):
        a = rng.uniform(-1, 1, (4, *native.action_space.shape)).astype(np.float32)
        _, r1, d1, i1 = native.step(a)
        _, r2, d2, _ = dummy.step(a)
        np.testing.assert_array_equal(d1, d2)
        # The native env hands its rewards to the wrapper in float32, the single env in
        # float64: the transformed rewards agree to float32 rounding (2 ulp).
        np.testing.assert_allclose(r1, r2, rtol=2.5e-7, atol=0)
        for i in np.flatnonzero(d1):
            if not i1[i]["TimeLimit.truncated"]:
                seen += 1
                # log(1 + 1e10) per remaining step: far below any per-step reward.
                assert r1[i] <= -np.log1p(1e10) * 0.999
    assert seen > 0, "no divergence: the lump was not exercised"


def test_chi2_gate_wrapper_without_down_weighting_is_robust_chi2():
    """On a plain gym.make env (no VecEnv): zero actions run robust_chi2 exactly."""
    from obsgym.reference import available_estimators

    env = Chi2GateWrapper(gym.make("obsgym/OutlierGain-v0", **OUTLIER_KWARGS))
    obs, _ = env.reset(seed=9)
    base = env.unwrapped
    ep = base.core.ep
    y, u, mask = ep.y.copy(), ep.u.copy(), ep.mask.copy()
    expected = available_estimators(base.scenario)["robust_chi2"].build().filter(y, u, mask)[0]
    got = []
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        got.append(info["x_hat"])
    assert truncated and obs.shape == env.observation_space.shape
    assert np.all(obs[-4:] == 0.0)  # no sample after the last step
    np.testing.assert_allclose(np.stack(got), expected, rtol=1e-5, atol=1e-8)


def test_wrapper_errors():
    message = "InnovationLogWrapper: obs_transform innovation_log needs a Gain env; got EstimateEnv"
    with pytest.raises(ConfigError, match=message):
        InnovationLogWrapper(gym.make("obsgym/LTIEstimate-v0"))
    with pytest.raises(ConfigError, match="chi2_gate needs a Gain env"):
        Chi2GateWrapper(gym.make("obsgym/OutlierEstimate-v0"))
    with pytest.raises(ConfigError, match="dead_zone must be in"):
        Chi2GateWrapper(gym.make("obsgym/OutlierGain-v0"), dead_zone=1.5)
    with pytest.raises(ConfigError, match="reward_transform type must be one of"):
        RewardTransformWrapper(gym.make("obsgym/LTIGain-v0"), kind="sqrt")
    with pytest.raises(ConfigError, match="value must be a positive number; got -1"):
        RewardTransformWrapper(gym.make("obsgym/LTIGain-v0"), kind="clip", value=-1)
    with pytest.raises(RuntimeError, match="reset"):
        gym.make("obsgym/LTIGain-v0").unwrapped.observer_step()


def test_wrappers_report_their_chain_for_evaluation():
    env = RewardTransformWrapper(
        InnovationLogWrapper(Chi2GateWrapper(gym.make("obsgym/OutlierGain-v0"), **GATE)),
        kind="clip",
        value=5.0,
    )
    assert env.get_wrapper_attr("obsgym_wrappers") == [
        {"train.sb3.gym_wrappers.Chi2GateWrapper": GATE},
        {"train.sb3.gym_wrappers.InnovationLogWrapper": {}},
        {"train.sb3.gym_wrappers.RewardTransformWrapper": {"kind": "clip", "value": 5.0}},
    ]
