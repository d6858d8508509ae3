"""The envs against independent oracles.

- Unsampled channels: random gains with large columns on the channels a step
  does not sample change nothing; the env's estimates equal a plain numpy
  observer run on the episode's ``y``, ``u`` and ``mask`` (single and vector env).
- ``mse_ref`` and ``K_ref`` on every id equal those of a Kalman filter built
  from the plant's matrices (``KalmanFilter.filter(return_covariances=True)``,
  the gain recomputed from ``P[k|k-1]``); under Gaussian noise its empirical
  error matches ``mse_ref`` within 4 per-episode standard errors.
- Observation content, ``history > 1``: every frame recomputed from the
  episode, newest first (estimate and gain envs).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import obsgym
import obsgym.presets
import obsgym.uncertain
from baselines.kalman_filters import KalmanFilter
from tests.conftest import ENV_IDS, ESTIMATE_IDS
from tests.obsgym.oracles import PlainObserver, kalman_gain, phase_onehot, stack_newest_first

#: Scenario names with per-episode unknowns (``obsgym.uncertain``): no reference in the obs.
_UNCERTAIN = tuple(
    name
    for name in obsgym.presets.scenario_names()
    if isinstance(obsgym.presets.scenario(name), obsgym.uncertain.UncertainScenario)
)

MULTIRATE_GAIN_IDS = ("obsgym/MultirateGain-v0", "obsgym/GPSWheelGain-v0")
GAUSSIAN_SCENARIOS = ("lti", "multirate", "gps_wheel")


def _gain_unit(core) -> np.ndarray:
    """``K = diag(x_scale) (gain_scale * action) diag(1 / y_scale)`` (GainEnv docstring)."""
    return core.gain_scale * np.outer(core.x_scale, 1.0 / core.y_scale)


def _random_action(rng, core, K_ref, mask) -> np.ndarray:
    """``K_ref`` plus 5 % noise on sampled columns, full-box random entries on unsampled ones."""
    a = K_ref / _gain_unit(core) * (1 + 0.05 * rng.standard_normal(K_ref.shape))
    wild = rng.choice([-1.0, 1.0], size=K_ref.shape) * rng.uniform(0.5, 1.0, size=K_ref.shape)
    a[:, ~mask] = wild[:, ~mask]
    return np.clip(a, -1, 1).astype(np.float32).reshape(-1)


# --------------------------------------------------------------- unsampled channels
@pytest.mark.parametrize("env_id", MULTIRATE_GAIN_IDS)
def test_unsampled_channels_single_env(env_id: str) -> None:
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    _, info = env.reset(seed=10)
    core = env.unwrapped.core
    ep = core.ep
    model = PlainObserver(env.unwrapped.scenario.plant, ep.y[0], ep.u[0], ep.mask[0])
    assert (~ep.mask[0]).any(), "the schedule must leave channels unsampled"
    for k in range(core.horizon):
        action = _random_action(rng, core, info["K_ref"], ep.mask[0, k])
        K = _gain_unit(core) * action.astype(np.float64).reshape(core.n, core.p)
        x_hat = model.update(K)
        _, reward, terminated, truncated, info = env.step(action)
        assert not terminated
        scale = np.abs(x_hat).max() + core.x_scale.max()
        np.testing.assert_allclose(info["x_hat"], x_hat, rtol=0, atol=1e-9 * scale)
        err = ep.x[0, k] - x_hat
        assert reward == pytest.approx(-(err @ err) / info["mse_ref"], rel=1e-6, abs=1e-9)
    assert truncated


@pytest.mark.parametrize("env_id", MULTIRATE_GAIN_IDS)
def test_unsampled_channels_vector_env(env_id: str) -> None:
    N = 4
    venv = gym.make_vec(env_id, N, vectorization_mode="vector_entry_point")
    rng = np.random.default_rng(1)
    _, info = venv.reset(seed=20)
    core = venv.unwrapped.core
    plant = venv.unwrapped.scenario.plant
    ep = core.ep
    data = [(ep.y[i].copy(), ep.u[i].copy(), ep.mask[i].copy(), ep.x[i].copy()) for i in range(N)]
    models = [PlainObserver(plant, y, u, m) for y, u, m, _ in data]
    for k in range(core.horizon):
        actions = np.stack(
            [_random_action(rng, core, info["K_ref"][i], data[i][2][k]) for i in range(N)]
        )
        expected = [
            models[i].update(
                _gain_unit(core) * actions[i].astype(np.float64).reshape(core.n, core.p)
            )
            for i in range(N)
        ]
        _, reward, terminated, truncated, info = venv.step(actions)
        assert not terminated.any()
        for i in range(N):
            scale = np.abs(expected[i]).max() + core.x_scale.max()
            np.testing.assert_allclose(info["x_hat"][i], expected[i], rtol=0, atol=1e-9 * scale)
            err = data[i][3][k] - expected[i]
            assert reward[i] == pytest.approx(-(err @ err) / info["mse_ref"][i], rel=1e-6)
    assert truncated.all()
    venv.close()


# -------------------------------------------------------------- mse_ref and K_ref
def _independent_kalman(plant) -> KalmanFilter:
    return KalmanFilter(
        np.array(plant.A),
        np.array(plant.B),
        np.array(plant.C),
        np.array(plant.Q),
        np.array(plant.D @ plant.R @ plant.D.T),
        G=np.array(plant.G),
        x0=np.array(plant.x0_mean),
        P0=np.array(plant.P0),
    )


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_mse_ref_and_k_ref_are_the_plants_kalman_filter(env_id: str) -> None:
    N = 3
    venv = gym.make_vec(env_id, N, vectorization_mode="vector_entry_point")
    _, info = venv.reset(seed=30)
    core = venv.unwrapped.core
    plant = venv.unwrapped.scenario.plant
    ep = core.ep
    y, u, mask = ep.y.copy(), ep.u.copy(), ep.mask.copy()
    res = _independent_kalman(plant).filter(y, u, mask, return_covariances=True)
    R = plant.D @ plant.R @ plant.D.T
    # K_ref is the nominal filter's gain everywhere; mse_ref and x_hat_ref are the
    # nominal filter's, or on ids with unknowns the clairvoyant one's (each episode's plant).
    mse, x_ref = res.mse, res.x_post
    if getattr(venv.unwrapped.scenario, "theta_names", ()):
        models = venv.unwrapped.scenario.models(ep.theta.copy())
        true = [
            KalmanFilter(
                models.A[i],
                models.B[i],
                models.C[i],
                models.Q[i],
                models.R[i],
                x0=np.array(plant.x0_mean),
                P0=np.array(plant.P0),
            ).filter(y[i], u[i], mask[i], return_covariances=True)
            for i in range(N)
        ]
        mse = np.stack([t.mse for t in true])
        x_ref = np.stack([t.x_post for t in true])
    K = np.array(
        [
            [kalman_gain(res.P_prior[i, k], plant.C, R, mask[i, k]) for k in range(core.horizon)]
            for i in range(N)
        ]
    )
    k_scale = np.abs(K).max()
    np.testing.assert_allclose(info["mse_ref"], mse[:, 0], rtol=1e-9)
    np.testing.assert_allclose(info["K_ref"], K[:, 0], rtol=0, atol=1e-9 * k_scale)
    if venv.unwrapped.scenario.reference == "kalman":
        np.testing.assert_allclose(core.refs.x_hat, x_ref, rtol=0, atol=1e-9 * core.x_scale.max())
    gain = env_id not in ESTIMATE_IDS
    T = core.horizon
    for k in range(T - 1):  # the last step resets the rows (NEXT_STEP): stop before
        if gain:
            action = core.encode(info["K_ref"])
        else:
            action = core.encode(info["x_hat_ref_next"])
        _, _, terminated, _, info = venv.step(action)
        assert not terminated.any()
        np.testing.assert_allclose(info["mse_ref"], mse[:, k], rtol=1e-9)
        np.testing.assert_allclose(info["K_ref"], K[:, k + 1], rtol=0, atol=1e-9 * k_scale)
    venv.close()


@pytest.mark.parametrize("scenario", GAUSSIAN_SCENARIOS)
def test_kalman_error_matches_mse_ref_within_four_standard_errors(scenario: str) -> None:
    """E||x - x_kf||^2 = trace P[k|k] = mse_ref[k] under Gaussian noise.

    The statistic is the per-episode ratio ``sum_k ||e_k||^2 / sum_k mse_ref[k]``
    over ``N`` independent episodes; its mean must be within 4 standard errors of
    1. With N = 512 the standard error is 0.5 to 0.8 % (seed 40), so a scale
    error of the Kalman covariances (or of the noise the scenario draws) above
    about 3 % fails here even without the exact comparison of ``mse_ref``.
    """
    env_id = next(s.id for s in obsgym.ENV_SPECS if s.scenario == scenario)
    N = 512
    venv = gym.make_vec(env_id, N, vectorization_mode="vector_entry_point")
    venv.reset(seed=40)
    core = venv.unwrapped.core
    ep = core.ep
    res = _independent_kalman(venv.unwrapped.scenario.plant).filter(
        ep.y, ep.u, ep.mask, return_covariances=True
    )
    np.testing.assert_allclose(core.refs.mse, res.mse, rtol=1e-9)
    ratio = np.sum((ep.x - res.x_post) ** 2, axis=(1, 2)) / res.mse.sum(axis=1)
    se = ratio.std(ddof=1) / np.sqrt(N)
    assert se < 0.01, se
    assert abs(ratio.mean() - 1.0) <= 4 * se, (ratio.mean(), se)
    venv.close()


# --------------------------------------------------------------- observation content
@pytest.mark.parametrize("env_id", ESTIMATE_IDS)
def test_estimate_observations_recomputed_from_the_episode(env_id: str) -> None:
    H = 3
    unknowns = bool(getattr(gym.spec(env_id), "kwargs", {}).get("scenario", "") in _UNCERTAIN)
    env = gym.make(env_id, history=H, reference_in_obs=not unknowns)
    obs, info = env.reset(seed=50)
    core = env.unwrapped.core
    ep, M = core.ep, core.period
    frames = []
    for k in range(core.horizon):
        frames.append(
            np.concatenate(
                [ep.y[0, k] / core.y_scale, ep.mask[0, k].astype(float), ep.u[0, k] / core.u_scale]
            )
        )
        expected = np.concatenate(
            [
                stack_newest_first(frames, H),
                phase_onehot(int(ep.start[0]), k, M),
                np.zeros(0) if unknowns else core.refs.x_hat[0, k] / core.x_scale,
            ]
        )
        np.testing.assert_allclose(obs, np.clip(expected, -1000, 1000), rtol=1e-6, atol=1e-6)
        obs, _, _, truncated, info = env.step(
            env.unwrapped.estimate_to_action(info["x_hat_ref_next"])
        )
    assert truncated


@pytest.mark.parametrize("env_id", [*MULTIRATE_GAIN_IDS, "obsgym/OutlierGain-v0"])
def test_gain_observations_recomputed_from_the_episode(env_id: str) -> None:
    H = 3
    env = gym.make(env_id, history=H)
    rng = np.random.default_rng(2)
    obs, info = env.reset(seed=60)
    core = env.unwrapped.core
    ep, M = core.ep, core.period
    model = PlainObserver(env.unwrapped.scenario.plant, ep.y[0], ep.u[0], ep.mask[0])
    frames = []
    for k in range(core.horizon):
        frames.append(
            np.concatenate(
                [
                    model.innovation() / core.y_scale,
                    ep.mask[0, k].astype(float),
                    model.x_prior / core.x_scale,
                    ep.u[0, k] / core.u_scale,
                ]
            )
        )
        expected = np.concatenate(
            [stack_newest_first(frames, H), phase_onehot(int(ep.start[0]), k, M)]
        )
        np.testing.assert_allclose(obs, np.clip(expected, -1000, 1000), rtol=1e-5, atol=1e-5)
        action = _random_action(rng, core, info["K_ref"], ep.mask[0, k])
        model.update(_gain_unit(core) * action.astype(np.float64).reshape(core.n, core.p))
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated
    assert truncated
