"""Degenerate plants: refused at construction with a clear error, or supported (issue 13)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from obsgym import presets
from obsgym.plants import Plant

KINDS = ["obsgym/LTIEstimate-v0", "obsgym/LTIGain-v0"]


def _make(env_id: str, vector: bool, **kwargs):
    if vector:
        return gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", **kwargs)
    return gym.make(env_id, **kwargs)


@pytest.mark.parametrize("env_id", KINDS)
@pytest.mark.parametrize("vector", [False, True])
def test_deterministic_plant_over_a_long_horizon_is_refused(env_id: str, vector: bool) -> None:
    """Q = 0: the Kalman filter learns the state (mse_ref -> 1e-60); before, ZeroDivisionError."""
    plant = presets.plant("second_order")
    deterministic = plant.replace(Q=np.zeros_like(plant.Q))
    with pytest.raises(ValueError, match=r"mse_ref .* must stay above .*trace G Q G\^T = 0"):
        _make(env_id, vector, plant=deterministic)
    known_start = plant.replace(Q=np.zeros_like(plant.Q), P0=np.zeros_like(plant.P0))
    with pytest.raises(ValueError, match=r"got min mse_ref = 0 .*trace P0 = 0"):
        _make(env_id, vector, plant=known_start, horizon=5)


def test_known_initial_state_is_refused() -> None:
    """P0 = 0 makes mse_ref[0] = 0 (the first reward would divide by zero)."""
    plant = presets.plant("second_order")
    with pytest.raises(ValueError, match=r"trace P0 = 0"):
        gym.make("obsgym/LTIGain-v0", plant=plant.replace(P0=np.zeros_like(plant.P0)))


@pytest.mark.parametrize("env_id", KINDS)
def test_deterministic_plant_over_a_short_horizon_is_supported(env_id: str) -> None:
    """While mse_ref stays positive, Q = 0 is a valid plant and the Kalman reference earns -1."""
    plant = presets.plant("second_order")
    env = gym.make(env_id, plant=plant.replace(Q=np.zeros_like(plant.Q)), horizon=10)
    core = env.unwrapped.core
    rewards = []
    for seed in range(200):
        _, info = env.reset(seed=seed)
        for _ in range(10):
            if env_id.endswith("Gain-v0"):
                action = env.unwrapped.gain_to_action(info["K_ref"])
            else:
                action = env.unwrapped.estimate_to_action(info["x_hat_ref_next"])
            _, reward, terminated, truncated, info = env.step(action)
            assert np.isfinite(reward) and not terminated
            rewards.append(reward)
        assert truncated
        # With no process noise the state is A^k x[0] exactly.
        assert np.allclose(
            core.ep.x[0, 1:], core.ep.x[0, :-1] @ plant.A.T + core.ep.u[0, :-1] @ plant.B.T
        )
    per_episode = np.array(rewards).reshape(200, 10).mean(axis=1)
    se = per_episode.std(ddof=1) / np.sqrt(len(per_episode))
    assert abs(per_episode.mean() + 1.0) <= 4 * se


def _unstable(F=None) -> Plant:
    return Plant.from_arrays(
        [[1.2, 0.1], [0.0, 0.5]], [[1.0], [0.0]], [[1.0, 0.0]], Q=0.1, R=1.0, P0=np.eye(2), F=F
    )


@pytest.mark.parametrize("env_id", KINDS)
@pytest.mark.parametrize("vector", [False, True])
def test_unstable_plant_without_feedback_is_refused(env_id: str, vector: bool) -> None:
    with pytest.raises(ValueError, match=r"spectral radius 1\.2 of A, 1\.2\^200 = .*: pass a stab"):
        _make(env_id, vector, plant=_unstable())
    with pytest.raises(ValueError, match=r"radius 1\.1 of A - B F, .*F must stabilise A - B F"):
        _make(env_id, vector, plant=_unstable(F=[[0.1, 0.0]]))


def test_mildly_unstable_plant_over_a_short_horizon_is_supported() -> None:
    """1.2^20 = 38 <= MAX_GROWTH: the finite-horizon scales are meaningful."""
    env = gym.make("obsgym/LTIGain-v0", plant=_unstable(), horizon=20)
    _, info = env.reset(seed=0)
    assert np.all(np.isfinite(env.unwrapped.core.x_scale))
    for _ in range(20):
        action = env.unwrapped.gain_to_action(info["K_ref"])
        _, reward, terminated, _, info = env.step(action)
        assert np.isfinite(reward) and not terminated
    with pytest.raises(ValueError, match=r"1\.2\^26 = 114"):
        gym.make("obsgym/LTIGain-v0", plant=_unstable(), horizon=26)


def test_unstable_plant_with_stabilising_feedback_is_supported() -> None:
    env = gym.make("obsgym/LTIGain-v0", plant=_unstable(F=[[0.9, 0.1]]))
    _, info = env.reset(seed=0)
    core = env.unwrapped.core
    assert np.all(np.isfinite(core.x_scale)) and core.x_scale.max() < 10
    for _ in range(core.horizon):
        _, reward, terminated, truncated, info = env.step(
            env.unwrapped.gain_to_action(info["K_ref"])
        )
        assert np.isfinite(reward) and reward > -100 and not terminated
    assert truncated


def test_marginally_stable_plants_stay_supported() -> None:
    """Eigenvalues at 1 (a random walk, a constant-velocity Jordan block) are fine."""
    env = gym.make("obsgym/LTIGain-v0", plant="constant_velocity")
    env.reset(seed=0)
    assert np.all(np.isfinite(env.unwrapped.core.x_scale))
    gym.make("obsgym/GPSWheelGain-v0").reset(seed=0)
