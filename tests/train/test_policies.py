"""The baseline adapter scores exactly what the baseline computes; the rollout metrics."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import obsgym  # noqa: F401
from obsgym.reference import available_estimators
from train.config import paired_estimate_id
from train.sb3.policies import BaselinePolicy
from train.sb3.rollout import paired_db, rollout, summarize
from train.sb3.vec_env import NativeVecEnv

SEED = 321
N = 6


def _direct(env_id: str, spec, seeds):
    """Each seeded episode from a single env's reset, filtered by a fresh runner."""
    xs, x_hats, units = [], [], None
    for s in seeds:
        env = gym.make(env_id)
        env.reset(seed=int(s))
        core = env.unwrapped.core
        ep = core.ep
        runner = spec.build(phase=int(ep.start[0] % core.period))
        x_hats.append(runner.filter(ep.y[0], ep.u[0], ep.mask[0]))
        xs.append(ep.x[0])
        units = core.action_unit
        env.close()
    return np.array(xs), np.array(x_hats), units


# The adapter decodes y and u from the float32 observation (relative rounding 6e-8). Where the
# MSE is a tiny fraction of y^2 (the outlier plant: MSE ~ 1e-5, |y| ~ 10) that rounding shows at
# 1e-5 relative in the MSE (1e-4 dB); elsewhere below 1e-6.
@pytest.mark.parametrize(
    ("env_id", "names", "rtol"),
    [
        ("obsgym/LTIEstimate-v0", None, 1e-6),
        ("obsgym/MultirateEstimate-v0", ("kalman", "kalman_periodic", "multirate_lmi"), 1e-6),
        ("obsgym/OutlierEstimate-v0", ("kalman", "robust_chi2", "robust_huber"), 1e-4),
    ],
)
def test_adapter_gives_the_mse_of_the_baseline_run_directly(env_id, names, rtol):
    scenario = gym.make(env_id).unwrapped.scenario
    specs = available_estimators(scenario)
    for name in names or specs:
        spec = specs[name]
        r = rollout(lambda env, spec=spec: BaselinePolicy(spec, env), env_id, N, SEED)
        x, x_hat, unit = _direct(env_id, spec, r.seeds)
        np.testing.assert_allclose(r.x, x, rtol=0, atol=1e-12)
        # The env clips estimates at action_scale * x_scale: the adapter scores the clipped ones.
        clipped = np.clip(x_hat, -unit, unit)
        direct_mse = np.mean((x - clipped) ** 2, axis=(1, 2))
        np.testing.assert_allclose(r.episode_mse(), direct_mse, rtol=rtol, err_msg=name)
        np.testing.assert_allclose(
            r.x_hat, clipped, rtol=1e-5, atol=1e-6 * unit.max(), err_msg=name
        )
        if np.all(np.abs(x_hat) <= unit):
            np.testing.assert_allclose(
                r.episode_mse(), np.mean((x - x_hat) ** 2, axis=(1, 2)), rtol=rtol
            )


def test_outliers_make_the_env_clip_the_kalman_estimate():
    # So the clipping branch above is exercised: under outliers the raw Kalman estimate
    # leaves the box.
    spec = available_estimators(gym.make("obsgym/OutlierEstimate-v0").unwrapped.scenario)["kalman"]
    _, x_hat, unit = _direct("obsgym/OutlierEstimate-v0", spec, range(SEED, SEED + N))
    assert np.any(np.abs(x_hat) > unit)


def test_adapter_on_a_single_env_loop():
    env = gym.make("obsgym/MultirateEstimate-v0", history=3)
    spec = available_estimators(env.unwrapped.scenario)["kalman_periodic"]
    policy = BaselinePolicy(spec, env)
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        ep = env.unwrapped.core.ep
        expected = spec.build().filter(ep.y[0], ep.u[0], ep.mask[0])
        got, start, done = [], True, False
        while not done:
            action, _ = policy.predict(obs, episode_start=start)
            obs, _, terminated, truncated, info = env.step(action)
            got.append(info["x_hat"])
            start, done = False, terminated or truncated
        np.testing.assert_allclose(np.array(got), expected, rtol=1e-5, atol=1e-5)


def test_adapter_refuses_a_gain_env():
    env = gym.make("obsgym/LTIGain-v0")
    spec = available_estimators(env.unwrapped.scenario)["kalman"]
    with pytest.raises(TypeError, match="paired Estimate id"):
        BaselinePolicy(spec, env)


@pytest.mark.parametrize(
    "gain_id", ["obsgym/LTIGain-v0", "obsgym/MultirateGain-v0", "obsgym/OutlierGain-v0"]
)
def test_gain_id_and_its_paired_estimate_id_draw_the_same_episodes(gain_id):
    est_id = paired_estimate_id(gain_id)
    assert est_id == gain_id.replace("Gain", "Estimate")
    a, b = NativeVecEnv(gain_id, 3, seed=7), NativeVecEnv(est_id, 3, seed=7)
    a.reset()
    b.reset()
    ea, eb = a.venv.unwrapped.core.ep, b.venv.unwrapped.core.ep
    for name in ("x", "y", "u", "mask", "w", "v", "outliers"):
        np.testing.assert_array_equal(getattr(ea, name), getattr(eb, name), err_msg=name)


class _ConstantPolicy:
    def __init__(self, value: float) -> None:
        self.value = value

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        return np.full((len(obs), self.shape), self.value, dtype=np.float32), state


def test_rollout_seeds_reward_and_divergence():
    # Episode i of a rollout is reset(seed=seed + i); rewards are the env's.
    policy = _ConstantPolicy(0.0)
    policy.shape = 2
    r = rollout(policy, "obsgym/LTIEstimate-v0", 3, 40)
    env = gym.make("obsgym/LTIEstimate-v0")
    _, info = env.reset(seed=41)
    np.testing.assert_allclose(r.x[1, 0], info["state"], atol=1e-12)
    err2 = np.sum(r.x**2, axis=2)
    np.testing.assert_allclose(r.reward, -err2 / r.mse_ref, rtol=1e-5)
    assert r.complete and summarize(r)["diverged"] == 0
    # A gain far too large makes the observer diverge: the episode ends early and scores +inf.
    policy.shape = 2
    policy.value = 1.0
    d = rollout(policy, "obsgym/LTIGain-v0", 4, 0)
    s = summarize(d)
    assert d.diverged.any() and s["diverged"] == int(d.diverged.sum())
    assert s["mse_db"] == float("inf")
    assert np.all(d.length[d.diverged] < d.x.shape[1])
    assert np.all(np.isnan(d.x_hat[d.diverged, -1]))


def test_summary_follows_db_summary_convention():
    spec = available_estimators(gym.make("obsgym/LTIEstimate-v0").unwrapped.scenario)["kalman"]
    r = rollout(lambda env: BaselinePolicy(spec, env), "obsgym/LTIEstimate-v0", 40, 0)
    ratio = np.sum((r.x - r.x_hat) ** 2, axis=(1, 2)) / np.sum(r.mse_ref, axis=1)
    s = summarize(r)
    assert s["mse_db"] == pytest.approx(10 * np.log10(ratio.mean()), abs=1e-9)
    assert s["ci_low_db"] < s["mse_db"] < s["ci_high_db"]
    # The Kalman filter's empirical MSE is its analytic one within Monte-Carlo noise.
    assert s["ci_low_db"] < 0.0 < s["ci_high_db"]


def test_paired_db():
    rng = np.random.default_rng(0)
    b = 1.0 + 0.3 * rng.standard_normal(500) ** 2
    same = paired_db(b, b)
    assert same["delta_db"] == pytest.approx(0.0) and same["ci_low_db"] == pytest.approx(0.0)
    a = 1.1 * b + 0.01 * rng.standard_normal(500)
    p = paired_db(a, b)
    assert p["ci_low_db"] < 10 * np.log10(1.1) < p["ci_high_db"]
    assert p["ci_high_db"] - p["ci_low_db"] < 0.05
    with pytest.raises(ValueError, match="same episodes"):
        paired_db(a[:3], b)
