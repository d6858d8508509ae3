"""Estimate envs made with ``covariance=True``: the covariance action and the NLL reward.

The decoded covariance is symmetric positive definite for every action of the box (its
corners included) and round-trips through ``encode``; the registered ids' reference
covariances are inside the box; NLL rewards are finite and within their documented bounds
for random, extreme and out-of-box actions; the reference Kalman filter reporting its own
``P[k|k]`` earns -1 per step in expectation (Monte Carlo, fixed seed); the MSE reward is
unchanged; the argument, shape and NaN errors.
"""

from __future__ import annotations

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest

from baselines.errors import DimensionError
from obsgym.envs.covariance import CORR_MAX, STD_MAX, STD_MIN, CovarianceAction
from tests.conftest import ESTIMATE_IDS

COV = {"covariance": True, "reward": "nll"}


def _corners(size: int, limit: int = 256) -> np.ndarray:
    """Every corner of ``[-1, 1]^size`` (the first ``limit`` for large sizes)."""
    return np.array(list(itertools.islice(itertools.product((-1.0, 1.0), repeat=size), limit)))


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_decoded_covariance_is_positive_definite_for_every_action(n: int) -> None:
    param = CovarianceAction(n, np.linspace(0.5, 2.0, n))
    rng = np.random.default_rng(n)
    a = np.concatenate([_corners(param.size, 1024), rng.uniform(-1, 1, (500, param.size))])
    a = np.concatenate([a, 5 * a[:50]])  # out of the box: clipped
    P = param.covariance(a)
    np.testing.assert_array_equal(P, np.swapaxes(P, -1, -2))
    np.linalg.cholesky(P)  # raises unless every P is (numerically) positive definite
    sigma, L = param.factor(a)
    assert (sigma >= STD_MIN * (1 - 1e-12)).all() and (sigma <= STD_MAX * (1 + 1e-12)).all()
    # The standard deviations are sigma; the correlations' smallest eigenvalue >= c_min.
    P_n = P / np.outer(param.x_scale, param.x_scale)
    sd = np.sqrt(np.diagonal(P_n, axis1=-2, axis2=-1))
    np.testing.assert_allclose(sd, sigma, rtol=1e-12)
    corr = P_n / sd[..., :, None] / sd[..., None, :]
    assert (np.linalg.eigvalsh(corr)[..., 0] >= param.min_correlation_eigenvalue * 0.99).all()
    # ln det P_n = 2 sum ln sigma + sum ln(1 - z^2).
    z = CORR_MAX * np.clip(a[..., n:], -1, 1)
    expect = 2 * np.log(sigma).sum(-1) + np.log1p(-(z**2)).sum(-1)
    np.testing.assert_allclose(2 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1), expect)
    well = np.abs(a[:, n:]).max(axis=-1, initial=0) < 1 if n > 1 else np.ones(len(a), bool)
    np.testing.assert_allclose(np.linalg.slogdet(P_n[well])[1], expect[well], rtol=1e-6)


def test_encode_round_trips_inside_the_box() -> None:
    n = 3
    param = CovarianceAction(n, np.array([0.5, 1.0, 3.0]))
    rng = np.random.default_rng(1)
    M = rng.standard_normal((20, n, n))
    P = (M @ np.swapaxes(M, -1, -2) + 0.1 * np.eye(n)) * np.outer(param.x_scale, param.x_scale)
    a = param.encode(P)
    assert (np.abs(a) < 1).all()
    np.testing.assert_allclose(param.covariance(a), P, rtol=1e-10, atol=1e-12)
    # The map of the module docstring: a_s = 0 is the geometric mean of the bounds.
    sigma, L = param.factor(np.zeros(param.size))
    np.testing.assert_allclose(sigma, math.sqrt(STD_MIN * STD_MAX))
    np.testing.assert_allclose(L, np.diag(sigma))
    # Partial correlations z = (0.5, -1, 1) r_max: W by hand.
    sigma, L = param.factor(np.array([1.0, -1.0, 0.0, 0.5, -1.0, 1.0]))
    np.testing.assert_allclose(sigma, [STD_MAX, STD_MIN, math.sqrt(STD_MIN * STD_MAX)])
    z10, z20, z21 = 0.5 * CORR_MAX, -CORR_MAX, CORR_MAX
    W = np.array(
        [
            [1.0, 0.0, 0.0],
            [z10, math.sqrt(1 - z10**2), 0.0],
            [z20, z21 * math.sqrt(1 - z20**2), math.sqrt((1 - z20**2) * (1 - z21**2))],
        ]
    )
    np.testing.assert_allclose(L, sigma[:, None] * W, rtol=1e-12)


@pytest.mark.parametrize("env_id", ESTIMATE_IDS)
def test_reference_covariances_of_every_id_are_inside_the_box(env_id: str) -> None:
    env = gym.make(env_id, **COV).unwrapped
    env.reset(seed=3)
    core = env.core
    a = core.cov_action.encode(core._P_ref[0])
    assert (np.abs(a) < 1).all(), np.abs(a).max()
    np.testing.assert_allclose(core.cov_action.covariance(a), core._P_ref[0], rtol=1e-9)


@pytest.mark.parametrize(
    "env_id", ["obsgym/LTIEstimate-v0", "obsgym/MultirateEstimate-v0", "obsgym/OutlierEstimate-v0"]
)
def test_nll_rewards_are_finite_and_bounded_for_every_action(env_id: str) -> None:
    env = gym.make(env_id, **COV)
    core = env.unwrapped.core
    d = env.action_space.shape[0]
    rng = np.random.default_rng(0)
    actions = np.concatenate(
        [_corners(d, 128), rng.uniform(-1, 1, (64, d)), rng.uniform(-1e3, 1e3, (8, d))]
    ).astype(np.float32)
    env.reset(seed=0)
    for t, a in enumerate(actions):
        _, reward, terminated, truncated, info = env.step(a)
        assert type(reward) is float and math.isfinite(reward), (t, a)
        e_n = (info["state"] - info["x_hat"]) / core.x_scale
        ld_ref = np.linalg.slogdet(info["P_ref"] / np.outer(core.x_scale, core.x_scale))[1]
        lower, upper = core.cov_action.reward_bounds(float(e_n @ e_n), ld_ref)
        assert lower - 1e-9 * abs(lower) <= reward <= upper + 1e-9, (t, reward, lower, upper)
        np.linalg.cholesky(info["P"])
        if terminated or truncated:
            _, info = env.reset()


def test_the_reference_filter_earns_minus_one_in_expectation() -> None:
    # 400 episodes of 200 steps (native vector env, seed 11), every step's action the
    # reference estimate and P_ref: the mean reward within 3 standard errors (of the
    # independent per-episode means, about 0.01) of -1.
    N = 400
    venv = gym.make_vec(
        "obsgym/LTIEstimate-v0", num_envs=N, vectorization_mode="vector_entry_point", **COV
    )
    _, info = venv.reset(seed=11)
    core = venv.unwrapped.core
    rewards = []
    for k in range(core.horizon):
        x_ref, P_ref = core.refs.x_hat[core.rows, k], core._P_ref[core.rows, k]
        np.testing.assert_array_equal(info["P_ref_next"], P_ref)
        np.testing.assert_array_equal(info["x_hat_ref_next"], x_ref)
        a = venv.unwrapped.estimate_to_action(info["x_hat_ref_next"], info["P_ref_next"])
        _, r, _, truncated, info = venv.step(a)
        np.testing.assert_array_equal(info["P_ref"], P_ref)  # the step's own
        rewards.append(r)
    assert truncated.all()
    per_episode = np.mean(rewards, axis=0)
    se = per_episode.std(ddof=1) / math.sqrt(N)
    assert se < 0.02
    assert abs(per_episode.mean() + 1.0) <= 3 * se, (per_episode.mean(), se)


def test_mse_reward_and_reset_are_unchanged_by_the_covariance() -> None:
    plain = gym.make("obsgym/MultirateEstimate-v0")
    cov = gym.make("obsgym/MultirateEstimate-v0", covariance=True)
    assert cov.action_space.shape == (3 + 6,)
    obs_p, info_p = plain.reset(seed=5)
    obs_c, info_c = cov.reset(seed=5)
    np.testing.assert_array_equal(obs_p, obs_c)
    assert set(info_c) - set(info_p) == {"P_ref", "P_ref_next"}
    np.testing.assert_array_equal(info_c["P_ref_next"], info_c["P_ref"])
    assert np.trace(info_c["P_ref"]) == pytest.approx(info_c["mse_ref"], rel=1e-12)
    rng = np.random.default_rng(2)
    for _ in range(30):
        a = rng.uniform(-1, 1, 9).astype(np.float32)
        obs_p, r_p, *_ = plain.step(a[:3])
        obs_c, r_c, _, _, info_c = cov.step(a)
        np.testing.assert_array_equal(obs_p, obs_c)
        assert r_p == r_c
        np.testing.assert_allclose(
            info_c["P"], cov.unwrapped.core.cov_action.covariance(a[3:].astype(np.float64))
        )
        assert np.trace(info_c["P_ref"]) == pytest.approx(info_c["mse_ref"], rel=1e-12)
        k = info_c["k"]
        np.testing.assert_array_equal(info_c["P_ref_next"], cov.unwrapped.core._P_ref[0, k + 1])


def test_residual_estimate_with_covariance() -> None:
    env = gym.make("obsgym/LTIEstimate-v0", covariance=True, reward="nll", residual=True)
    env.reset(seed=0)
    core = env.unwrapped.core
    a = np.zeros(env.action_space.shape, np.float32)
    a[2:] = core.cov_action.encode(core._row_P_ref[0])
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(info["x_hat"], info["x_hat_ref"])


def test_vector_env_scores_as_the_single_envs() -> None:
    N = 3
    venv = gym.make_vec(
        "obsgym/MultirateEstimate-v0", num_envs=N, vectorization_mode="vector_entry_point", **COV
    )
    singles = [gym.make("obsgym/MultirateEstimate-v0", **COV) for _ in range(N)]
    _, info = venv.reset(seed=40)
    for i, env in enumerate(singles):
        _, inf = env.reset(seed=40 + i)
        np.testing.assert_allclose(info["P_ref"][i], inf["P_ref"])
    # The reference's actions for every sub-env, then random and extreme ones.
    a = venv.unwrapped.estimate_to_action(info["x_hat_ref"], info["P_ref"])
    assert a.shape == (N, 9)
    rng = np.random.default_rng(0)
    for t in range(20):
        if t:
            a = rng.uniform(-1.5, 1.5, (N, 9)).astype(np.float32)
            a[0] = np.sign(a[0])
        _, rewards, _, _, info = venv.step(a)
        assert np.isfinite(rewards).all()
        for i, env in enumerate(singles):
            _, r, _, _, inf = env.step(a[i])
            assert rewards[i] == pytest.approx(r, rel=1e-9), (t, i)
            np.testing.assert_allclose(info["P"][i], inf["P"], rtol=1e-12)


def test_errors() -> None:
    with pytest.raises(ValueError, match="reward='nll' needs covariance=True"):
        gym.make("obsgym/LTIEstimate-v0", reward="nll")
    with pytest.raises(ValueError, match="reward must be one of 'mse', 'nll'; got 'nls'"):
        gym.make("obsgym/LTIEstimate-v0", covariance=True, reward="nls")
    with pytest.raises(ValueError, match="std_min need covariance=True"):
        gym.make("obsgym/LTIEstimate-v0", std_min=1e-3)
    with pytest.raises(TypeError, match="covariance must be a bool"):
        gym.make("obsgym/LTIEstimate-v0", covariance="yes")
    with pytest.raises(ValueError, match="std_min must be below std_max"):
        gym.make("obsgym/LTIEstimate-v0", covariance=True, std_min=1.0, std_max=0.5)
    with pytest.raises(ValueError, match=r"corr_max must be below 1; got 1\.0"):
        gym.make("obsgym/LTIEstimate-v0", covariance=True, corr_max=1.0)
    with pytest.raises(ValueError, match="std_max must be a positive finite number"):
        gym.make("obsgym/LTIEstimate-v0", covariance=True, std_max=math.inf)
    with pytest.raises(TypeError):
        gym.make("obsgym/LTIGain-v0", covariance=True)
    env = gym.make("obsgym/LTIEstimate-v0", **COV)
    env.reset(seed=0)
    with pytest.raises(DimensionError, match=r"action must have shape \(5,\); got shape \(2,\)"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([0, 0, np.nan, 0, 0], np.float32))
    with pytest.raises(TypeError, match="P is required"):
        env.unwrapped.estimate_to_action(np.zeros(2))
    with pytest.raises(ValueError, match="P must be positive definite"):
        env.unwrapped.estimate_to_action(np.zeros(2), np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match="P must be symmetric"):
        env.unwrapped.estimate_to_action(np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(DimensionError, match=r"P must have shape \(\.\.\., 2, 2\)"):
        env.unwrapped.estimate_to_action(np.zeros(2), np.eye(3))
    with pytest.raises(ValueError, match="P must contain only finite values"):
        env.unwrapped.estimate_to_action(np.zeros(2), np.full((2, 2), np.nan))
    with pytest.raises(TypeError, match="P is only taken by an env made with covariance=True"):
        gym.make("obsgym/LTIEstimate-v0").unwrapped.estimate_to_action(np.zeros(2), np.eye(2))
