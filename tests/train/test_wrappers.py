"""Training-only reward transforms."""

from __future__ import annotations

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecEnvWrapper

from train.errors import ConfigError
from train.sb3.vec_env import NativeVecEnv
from train.sb3.wrappers import RewardTransform, make_reward_transform


class _Tap(VecEnvWrapper):
    """Keeps the rewards that pass through it."""

    def reset(self):
        self.rewards = []
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self.rewards.append(rewards.copy())
        return obs, rewards, dones, infos


@pytest.mark.parametrize(("kind", "value"), [("log", 1.0), ("clip", 50.0), ("scale", 0.1)])
def test_transforms_and_divergence_lump(kind, value):
    native = NativeVecEnv("obsgym/LTIGain-v0", 3, seed=0)
    tap = _Tap(native)
    env = make_reward_transform(tap, {"type": kind, "value": value})
    assert isinstance(env, RewardTransform)
    env.reset()
    f = {
        "log": lambda r: -np.log1p(-r),
        "clip": lambda r: np.maximum(r, -value),
        "scale": lambda r: value * r,
    }[kind]
    penalty = native.venv.unwrapped.core.divergence_penalty
    seen_divergence = False
    for _ in range(200):  # a gain at the edge of the box makes the observer diverge
        _, rewards, dones, infos = env.step(np.ones((3, 2), dtype=np.float32))
        raw = tap.rewards[-1].astype(np.float64)
        for i in range(3):
            if dones[i] and not infos[i]["TimeLimit.truncated"]:
                seen_divergence = True
                remaining = -raw[i] / penalty
                assert rewards[i] == pytest.approx(remaining * f(-penalty), rel=1e-5)
            else:
                assert rewards[i] == pytest.approx(f(raw[i]), rel=1e-5)
    assert seen_divergence


def test_bad_transform_is_a_clear_error():
    native = NativeVecEnv("obsgym/LTIGain-v0", 1, seed=0)
    with pytest.raises(ConfigError, match="type must be one of"):
        make_reward_transform(native, {"type": "sqrt"})
    with pytest.raises(ConfigError, match="positive number"):
        make_reward_transform(native, {"type": "clip", "value": -1})
    with pytest.raises(ConfigError, match="keys type and value"):
        make_reward_transform(native, {"type": "clip", "level": 1})
    assert make_reward_transform(native, None) is native


def test_innovation_log_transform_whitens_and_compresses_innovations():
    from baselines.kalman_designs import kalman_steady_state
    from train.sb3.wrappers import InnovationLogTransform, make_obs_transform

    native = NativeVecEnv("obsgym/OutlierGain-v0", 4, seed=1, env_kwargs={"history": 2})
    env = make_obs_transform(native, "innovation_log")
    assert isinstance(env, InnovationLogTransform)
    core = native.venv.unwrapped.core
    plant = core.scenario.plant
    design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
    sigma = np.sqrt(np.diag(plant.C @ design.P_prior @ plant.C.T + plant.measurement_cov))
    obs = env.reset()
    previous = None
    for _ in range(5):
        innov = np.where(
            core.ep.mask[core.rows, core.k],
            core.ep.y[core.rows, core.k] - core.x_prior @ core.C.T,
            0,
        )
        z = innov / sigma
        np.testing.assert_allclose(
            obs[:, :2], np.sign(z) * np.log1p(np.abs(z)), rtol=1e-4, atol=1e-5
        )
        if previous is not None:  # the older frame holds the previous step's innovation
            np.testing.assert_allclose(
                obs[:, core.frame_size : core.frame_size + 2], previous, rtol=1e-6
            )
        # the rest of the frame is untouched
        np.testing.assert_array_equal(
            obs[:, 2 : core.frame_size], core.observe()[:, 2 : core.frame_size]
        )
        previous = obs[:, :2].copy()
        obs, *_ = env.step(np.zeros((4, 6), dtype=np.float32))
    with pytest.raises(ConfigError, match="needs a Gain env"):
        make_obs_transform(NativeVecEnv("obsgym/LTIEstimate-v0", 1), "innovation_log")
    with pytest.raises(ConfigError, match="obs_transform must be one of"):
        make_obs_transform(native, "whiten")


@pytest.mark.parametrize("residual", [False, True])
def test_sensor_gate_scales_the_kalman_gain_columns(residual):
    from train.sb3.wrappers import SensorGate, make_policy_io

    native = NativeVecEnv("obsgym/OutlierGain-v0", 3, seed=2, env_kwargs={"residual": True})
    spec = {"type": "sensor_gate", "residual": residual}
    env = make_policy_io(native, {"action_transform": spec})
    assert isinstance(env, SensorGate)
    core = native.venv.unwrapped.core
    n, p = core.n, core.p
    assert env.action_space.shape == (p + (n * p if residual else 0),)
    env.reset()
    # Zero action: exactly the time-varying Kalman filter. info["K_ref"] is the
    # reference gain of the next step (the one the returned observation belongs to).
    K_ref = native.batch_info["K_ref"]
    for _ in range(3):
        env.step(np.zeros((3, env.action_space.shape[0]), dtype=np.float32))
        info = native.batch_info
        np.testing.assert_allclose(info["K"], K_ref, rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(info["x_hat"], info["x_hat_ref"], rtol=1e-9, atol=1e-12)
        K_ref = info["K_ref"]
    # Gate -1 on sensor 0 ignores it (to the float32 rounding of the env's action, whatever the
    # residual part), +1 doubles sensor 1.
    a = np.zeros((3, env.action_space.shape[0]), dtype=np.float32)
    a[:, 0], a[:, 1] = -1.0, 1.0
    if residual:
        a[:, p:] = 0.01
    env.step(a)
    info = native.batch_info
    assert np.all(np.abs(info["K"][:, :, 0]) <= 1e-6 * np.abs(K_ref[:, :, 0]).max())
    expected = K_ref[:, :, 1] + (core.gain_unit[:, 1] * 0.01 if residual else 0.0)
    np.testing.assert_allclose(info["K"][:, :, 1], 2.0 * expected, rtol=1e-5)
    with pytest.raises(ConfigError, match="residual=True"):
        make_policy_io(
            NativeVecEnv("obsgym/OutlierGain-v0", 1), {"action_transform": "sensor_gate"}
        )
    with pytest.raises(ConfigError, match="sensor_gate"):
        make_policy_io(native, {"action_transform": {"type": "sensor_gate", "width": 2}})


@pytest.mark.parametrize(
    ("env_id", "baseline", "env_kwargs", "options"),
    [
        # chi2's gains exceed the registered box after rejections: gain_scale 10.
        (
            "obsgym/OutlierGain-v0",
            "robust_chi2",
            {"gain_scale": 10.0},
            {"scale": 0.0, "gate": True},
        ),
        ("obsgym/LTIGain-v0", "kalman_ss", {}, {}),
        ("obsgym/MultirateGain-v0", "kalman_periodic", {"residual": True}, {"gate": True}),
    ],
)
def test_baseline_gain_with_zero_correction_is_the_baseline(env_id, baseline, env_kwargs, options):
    from obsgym.reference import available_estimators
    from train.sb3.wrappers import BaselineGain, make_policy_io

    native = NativeVecEnv(env_id, 4, seed=11, env_kwargs=env_kwargs)
    spec = {"type": "baseline_gain", "baseline": baseline, **options}
    env = make_policy_io(native, {"action_transform": spec})
    assert isinstance(env, BaselineGain)
    core = native.venv.unwrapped.core
    size = (0 if options.get("scale") == 0 else core.n * core.p) + (
        core.p if options.get("gate") else 0
    )
    assert env.action_space.shape == (size,)
    env.reset()
    ep = core.ep
    x, y, u, mask = ep.x.copy(), ep.y.copy(), ep.u.copy(), ep.mask.copy()
    expected = available_estimators(core.scenario)[baseline].build().filter(y, u, mask)
    got = []
    for _ in range(core.horizon):
        env.step(np.zeros((4, size), dtype=np.float32))
        got.append(native.batch_info["x_hat"])
    got = np.stack(got, axis=1)
    err_got = np.sum((got - x) ** 2, axis=(1, 2))
    err_exp = np.sum((expected - x) ** 2, axis=(1, 2))
    np.testing.assert_allclose(err_got, err_exp, rtol=1e-5)


def test_baseline_gain_errors():
    from train.sb3.wrappers import make_policy_io

    native = NativeVecEnv("obsgym/LTIGain-v0", 1)
    with pytest.raises(ConfigError, match="baseline must be one of"):
        make_policy_io(native, {"action_transform": {"type": "baseline_gain", "baseline": "mcv"}})
    with pytest.raises(ConfigError, match="needs a Gain env"):
        make_policy_io(
            NativeVecEnv("obsgym/LTIEstimate-v0", 1), {"action_transform": "baseline_gain"}
        )
    with pytest.raises(ConfigError, match="needs gate: true"):
        spec = {"type": "baseline_gain", "baseline": "kalman", "scale": 0}
        make_policy_io(native, {"action_transform": spec})


def _chi2_gate_env(n_envs, seed, **options):
    from train.sb3.wrappers import Chi2Gate, make_policy_io

    native = NativeVecEnv(
        "obsgym/OutlierGain-v0", n_envs, seed=seed, env_kwargs={"gain_scale": 10.0, "history": 2}
    )
    env = make_policy_io(native, {"action_transform": {"type": "chi2_gate", **options}})
    assert isinstance(env, Chi2Gate)
    return native, env


@pytest.mark.parametrize("action", [0.0, -0.2, 1.0])
def test_chi2_gate_without_down_weighting_is_robust_chi2(action):
    from obsgym.reference import available_estimators

    native, env = _chi2_gate_env(4, 11, dead_zone=0.2)
    core = native.venv.unwrapped.core
    assert env.action_space.shape == (core.p,)
    assert env.observation_space.shape == (core.obs_dim + 2 * core.p,)
    env.reset()
    ep = core.ep
    y, u, mask = ep.y.copy(), ep.u.copy(), ep.mask.copy()
    expected = available_estimators(core.scenario)["robust_chi2"].build().filter(y, u, mask)
    got = []
    for _ in range(core.horizon):  # actions in [-dead_zone, 1] keep every weight at 1
        obs, _, dones, infos = env.step(np.full((4, core.p), action, dtype=np.float32))
        got.append(native.batch_info["x_hat"])
    assert dones.all()
    assert obs.shape == (4, core.obs_dim + 2 * core.p)
    assert infos[0]["terminal_observation"].shape == (core.obs_dim + 2 * core.p,)
    np.testing.assert_allclose(np.stack(got, axis=1), expected, rtol=1e-5, atol=1e-8)


def test_chi2_gate_rejecting_a_sensor_is_the_filter_without_it():
    from obsgym.reference import available_estimators

    native, env = _chi2_gate_env(3, 5)
    core = native.venv.unwrapped.core
    env.reset()
    ep = core.ep
    y, u, mask = ep.y.copy(), ep.u.copy(), ep.mask.copy()
    mask[:, :, 1] = False
    expected = available_estimators(core.scenario)["robust_chi2"].build().filter(y, u, mask)
    got = []
    for _ in range(core.horizon):
        env.step(np.tile(np.array([0.0, -1.0], dtype=np.float32), (3, 1)))
        assert np.all(native.batch_info["K"][:, :, 1] == 0.0)
        got.append(native.batch_info["x_hat"])
    np.testing.assert_allclose(np.stack(got, axis=1), expected, rtol=1e-5, atol=1e-8)


def test_chi2_gate_statistics_and_weighted_update_in_closed_form():
    native, env = _chi2_gate_env(6, 3, dead_zone=0.5)
    core = native.venv.unwrapped.core
    f = env.filter
    obs = env.reset()
    for _ in range(4):
        P = env.P.copy()
        k = core.k[0]
        nu = core.ep.y[:, k] - core.x_prior @ f.C.T  # every channel sampled on this id
        S = f.C @ P @ f.C.T + f.R  # (N, 2, 2)
        z = nu / np.sqrt(np.diagonal(S, axis1=1, axis2=2))
        gate = z**2 <= env.threshold
        # Leave-one-out with two channels: the Gaussian conditional of nu_i given nu_j.
        loo = np.empty_like(z)
        for i, j in ((0, 1), (1, 0)):
            gj = gate[:, j]
            mean = np.where(gj, S[:, i, j] / S[:, j, j] * nu[:, j], 0.0)
            var = S[:, i, i] - np.where(gj, S[:, i, j] ** 2 / S[:, j, j], 0.0)
            loo[:, i] = (nu[:, i] - mean) / np.sqrt(var)
        compress = np.log1p(np.abs(np.hstack([z, loo])))
        np.testing.assert_allclose(obs[:, -4:], compress, rtol=1e-5, atol=1e-6)
        # a = -0.75 with dead zone 0.5: weight 0.5 on sensor 0, i.e. its R_00 doubled.
        w = gate * np.array([0.5, 1.0])
        K = np.zeros((6, core.n, core.p))
        P_next = np.empty_like(P)
        for row in range(6):
            used = w[row] > 0
            R_w = np.diag(np.diag(f.R)[used] / w[row, used])
            Ca = f.C[used]
            if used.any():
                K[row][:, used] = P[row] @ Ca.T @ np.linalg.inv(Ca @ P[row] @ Ca.T + R_w)
            P_post = (np.eye(core.n) - K[row] @ f.C) @ P[row]
            P_next[row] = f.A @ P_post @ f.A.T + f.W
        obs, *_ = env.step(np.tile(np.array([-0.75, 0.3], dtype=np.float32), (6, 1)))
        np.testing.assert_allclose(native.batch_info["K"], K, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(env.P, P_next, rtol=1e-7, atol=1e-12)


def test_chi2_gate_residual_reward_is_the_error_saved_over_robust_chi2():
    from obsgym.reference import available_estimators

    native, env = _chi2_gate_env(3, 7, reward="residual")
    core = native.venv.unwrapped.core
    env.reset()
    ep = core.ep
    x, y, u, mask = ep.x.copy(), ep.y.copy(), ep.u.copy(), ep.mask.copy()
    mse = core.refs.mse.copy()
    f = available_estimators(core.scenario)["robust_chi2"].build()
    e2_chi2 = np.sum((f.filter(y, u, mask) - x) ** 2, axis=2)
    # Sensor 1 rejected from step 10 on: the reward is the error saved over robust_chi2.
    rewards, e2 = [], []
    for k in range(core.horizon):
        a = np.zeros((3, core.p), dtype=np.float32)
        a[:, 1] = -1.0 if k >= 10 else 0.0
        _, r, _, _ = env.step(a)
        rewards.append(r)
        e2.append(native.batch_info["error_sq"])
    rewards, e2 = np.stack(rewards, axis=1), np.stack(e2, axis=1)
    np.testing.assert_allclose(rewards, (e2_chi2 - e2) / mse, rtol=1e-4, atol=1e-3)
    assert np.all(np.abs(rewards[:, :10]) <= 1e-3)  # no deviation, no reward
    assert np.all(rewards[:, 10:].sum(axis=1) < 0)  # a sensor lost costs accuracy


def test_chi2_gate_errors():
    from train.sb3.wrappers import make_policy_io

    with pytest.raises(ConfigError, match="needs a Gain env"):
        make_policy_io(
            NativeVecEnv("obsgym/OutlierEstimate-v0", 1), {"action_transform": "chi2_gate"}
        )
    native = NativeVecEnv("obsgym/OutlierGain-v0", 1)
    with pytest.raises(ConfigError, match="not a chi-square channel-gated"):
        make_policy_io(
            native, {"action_transform": {"type": "chi2_gate", "baseline": "robust_huber"}}
        )
    with pytest.raises(ConfigError, match="baseline must be one of"):
        make_policy_io(native, {"action_transform": {"type": "chi2_gate", "baseline": "hinf2"}})
    with pytest.raises(ConfigError, match="dead_zone"):
        make_policy_io(native, {"action_transform": {"type": "chi2_gate", "dead_zone": 1.0}})
    with pytest.raises(ConfigError, match="reward must be"):
        make_policy_io(native, {"action_transform": {"type": "chi2_gate", "reward": "log"}})
