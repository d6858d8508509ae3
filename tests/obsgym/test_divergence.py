"""Divergence in the gain env: the default penalty, and the exact step it triggers.

The reference observer here is a plain numpy loop over the episode's ``y``,
``u`` and ``mask`` (the equations of the GainEnv docstring), so the target
estimates are placed independently of the env's tables.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from tests.conftest import GAIN_IDS
from tests.obsgym.oracles import PlainObserver

#: Relative distance from the divergence threshold of the placed errors.
MARGIN = 1e-3


def _gain_towards(x_prior, innov, target):
    """A rank-one gain ``K`` with ``x_prior + K innov = target`` (innov nonzero)."""
    return np.outer(target - x_prior, innov) / (innov @ innov)


@pytest.mark.parametrize("env_id", GAIN_IDS)
def test_default_penalty_exceeds_every_finite_continuation(env_id: str) -> None:
    venv = gym.make_vec(env_id, num_envs=16, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    core = venv.unwrapped.core
    T, thr = core.horizon, core.divergence_threshold
    mse = core.refs.mse
    # mse_floor bounds every episode's mse_ref from below (here: 16 drawn episodes).
    assert core.problem.mse_floor <= mse.min() * (1 + 1e-12)
    # The largest per-step cost that does not diverge: the whole normalised error budget on
    # the largest-scale state, at the smallest mse_ref.
    worst = thr * core.x_scale.max() ** 2 / mse.min()
    for k in range(T):
        assert worst * (T - k) < core.divergence_penalty * (T - k)
    venv.close()


def test_explicit_penalty_is_kept() -> None:
    env = gym.make("obsgym/LTIGain-v0", divergence_penalty=7.0)
    assert env.unwrapped.core.divergence_penalty == 7.0


def _placed_step(env, obs_model, k, axis, scale):
    """Step ``env`` with the gain that puts the error ``scale * sqrt(thr) * x_scale[axis]``."""
    core = env.unwrapped.core
    e = np.zeros(core.n)
    e[axis] = scale * np.sqrt(core.divergence_threshold) * core.x_scale[axis]
    target = core.ep.x[0, k] + e
    K = _gain_towards(obs_model.x_prior, obs_model.innovation(), target)
    action = env.unwrapped.gain_to_action(K)
    assert np.all(np.abs(K / core.gain_unit) < 1.0), "the placed gain must be inside the box"
    x_post = obs_model.update(K)
    return env.step(action), x_post


def test_exact_divergence_step_single_env() -> None:
    """GPSWheelGain: state scales differ ~42x; the error sits on the smallest-scale state."""
    env = gym.make("obsgym/GPSWheelGain-v0", gain_scale=1e8)
    _, info = env.reset(seed=1)
    core = env.unwrapped.core
    T, small, large = core.horizon, int(np.argmin(core.x_scale)), int(np.argmax(core.x_scale))
    assert core.x_scale[large] / core.x_scale[small] > 40
    plant = env.unwrapped.scenario.plant
    model = PlainObserver(plant, core.ep.y[0], core.ep.u[0], core.ep.mask[0])
    for _ in range(10):  # the Kalman filter first (its gain from info, as the README does)
        model.update(info["K_ref"])
        _, reward, terminated, _, info = env.step(env.unwrapped.gain_to_action(info["K_ref"]))
        assert not terminated
    # Just below the threshold on the large-scale state: the largest finite cost.
    (_, reward, terminated, _, info), _ = _placed_step(env, model, 10, large, 1 - MARGIN)
    assert not terminated and not info["diverged"]
    assert -reward < core.divergence_penalty
    assert -reward == pytest.approx(
        (1 - MARGIN) ** 2 * core.divergence_threshold * core.x_scale[large] ** 2 / info["mse_ref"],
        rel=1e-3,
    )
    # Just below on the small-scale state: no divergence (42x less error than above).
    (_, reward, terminated, _, info), _ = _placed_step(env, model, 11, small, 1 - MARGIN)
    assert not terminated and np.isfinite(reward)
    # Just above on the small-scale state: divergence at exactly this step.
    (_, reward, terminated, truncated, info), _ = _placed_step(env, model, 12, small, 1 + MARGIN)
    assert terminated and not truncated and info["diverged"] and info["k"] == 12
    assert reward == -core.divergence_penalty * (T - 12)


def test_exact_divergence_step_every_vector_row() -> None:
    """Row ``i`` diverges at step ``k_i = 4 + i`` (error on the small-scale state)."""
    N = 4
    venv = gym.make_vec(
        "obsgym/GPSWheelGain-v0", N, vectorization_mode="vector_entry_point", gain_scale=1e8
    )
    _, info = venv.reset(seed=3)
    core = venv.unwrapped.core
    T, small = core.horizon, int(np.argmin(core.x_scale))
    plant = venv.unwrapped.scenario.plant
    models = [PlainObserver(plant, core.ep.y[i], core.ep.u[i], core.ep.mask[i]) for i in range(N)]
    k_div = 4 + np.arange(N)
    thr_e = np.sqrt(core.divergence_threshold) * core.x_scale[small]
    for k in range(int(k_div.max()) + 1):
        K = np.array(info["K_ref"])
        for i in range(N):
            if k > k_div[i]:
                continue  # finished: this step resets the row
            if k >= k_div[i] - 1:  # just below, then just above the threshold
                e = np.zeros(core.n)
                e[small] = thr_e * (1 - MARGIN if k < k_div[i] else 1 + MARGIN)
                K[i] = _gain_towards(models[i].x_prior, models[i].innovation(), core.ep.x[i, k] + e)
                assert np.all(np.abs(K[i] / core.gain_unit) < 1.0)
            models[i].update(K[i])
        _, reward, terminated, truncated, info = venv.step(core.encode(K))
        for i in range(N):
            if k < k_div[i]:
                assert not terminated[i] and np.isfinite(reward[i]) and reward[i] > -1e12
            elif k == k_div[i]:
                assert terminated[i] and not truncated[i] and info["diverged"][i]
                assert reward[i] == -core.divergence_penalty * (T - k)
    venv.close()
