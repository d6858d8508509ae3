"""Registry-wide checks of every obsgym id: Gymnasium and SB3 checkers, determinism, pickling."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import obsgym
from tests.conftest import ENV_IDS, ESTIMATE_IDS, GAIN_IDS

#: The covariance variant of every Estimate id (``gym.make(id, **COVARIANCE)``).
COVARIANCE = {"covariance": True, "reward": "nll"}


def _rollout(env: gym.Env, seed: int, n_steps: int, action_seed: int = 123):
    """Obs, rewards, flags and infos of ``n_steps`` random actions (resetting when done)."""
    env.action_space.seed(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    for _ in range(n_steps):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    return out


def _assert_same(a, b) -> None:
    assert len(a) == len(b)
    for (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) in zip(a, b):
        assert o1.tobytes() == o2.tobytes()
        assert r1 == r2 and te1 == te2 and tr1 == tr2
        assert i1.keys() == i2.keys()
        for key in i1:
            np.testing.assert_array_equal(i1[key], i2[key], err_msg=key)


def test_every_id_is_registered_and_documented() -> None:
    assert len(ENV_IDS) >= 8
    for required in (
        "obsgym/LTIEstimate-v0",
        "obsgym/LTIGain-v0",
        "obsgym/MultirateEstimate-v0",
        "obsgym/MultirateGain-v0",
        "obsgym/OutlierEstimate-v0",
        "obsgym/OutlierGain-v0",
        "obsgym/RobustEstimate-v1",
        "obsgym/RobustGain-v1",
    ):
        assert required in gym.registry
    pages = sorted((Path(__file__).parents[2] / "docs" / "envs").glob("*.md"))
    documented = "\n".join(page.read_text(encoding="utf-8") for page in pages)
    for env_id in ENV_IDS:
        assert env_id in documented, f"{env_id} has no env page under docs/envs/"


def test_registration_is_idempotent() -> None:
    before = dict(gym.registry)
    obsgym.register_envs()
    assert dict(gym.registry).keys() == before.keys()


def test_gymnasium_checker(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id)
        check_env(env.unwrapped, skip_render_check=False)


def test_sb3_checker(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(gym.make(env_id).unwrapped, warn=True)


@pytest.mark.parametrize("env_id", ESTIMATE_IDS)
def test_checkers_with_covariance(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make(env_id, **COVARIANCE).unwrapped, skip_render_check=False)
        sb3_check_env(gym.make(env_id, **COVARIANCE).unwrapped, warn=True)


@pytest.mark.parametrize("env_id", ESTIMATE_IDS)
def test_covariance_variant_is_deterministic_picklable_and_vectorises(
    env_id: str, make_env
) -> None:
    env = make_env(env_id, **COVARIANCE)
    n = env.unwrapped.n
    assert env.action_space.shape == (n + n * (n + 1) // 2,)
    horizon = env.unwrapped.horizon
    a = _rollout(make_env(env_id, **COVARIANCE), seed=7, n_steps=horizon + 5)
    _assert_same(a, _rollout(make_env(env_id, **COVARIANCE), seed=7, n_steps=horizon + 5))
    assert all(np.isfinite(r) for _, r, *_ in a)
    assert all("P_ref" in info for *_, info in a)
    env.reset(seed=5)
    for _ in range(3):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    action = env.action_space.sample()
    x, y = env.step(action), clone.step(action)
    assert x[0].tobytes() == y[0].tobytes() and x[1] == y[1]
    np.testing.assert_array_equal(x[4]["P"], y[4]["P"])
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", **COVARIANCE)
    obs, info = vec.reset(seed=11)
    for i in range(2):
        o, inf = make_env(env_id, **COVARIANCE).reset(seed=11 + i)
        np.testing.assert_array_equal(obs[i], o)
        np.testing.assert_array_equal(info["P_ref"][i], inf["P_ref"])
    vec.close()


def test_spaces_and_dtypes(env_id: str, make_env) -> None:
    env = make_env(env_id)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert env.action_space.low.min() == -1.0 and env.action_space.high.max() == 1.0
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert env.observation_space.contains(obs)
    for key in (
        "state",
        "x_hat",
        "x_hat_ref",
        "mse_ref",
        "mask",
        "disturbance",
        "K_ref",
        "error_sq",
    ):
        assert key in info, key
    assert not np.shares_memory(info["state"], env.unwrapped.core.ep.x)


def test_true_state_is_not_in_the_observation(env_id: str, make_env) -> None:
    env = make_env(env_id)
    obs, info = env.reset(seed=3)
    x_n = info["state"] / env.unwrapped.core.x_scale
    for xi in x_n:
        assert not np.any(np.isclose(obs, np.float32(xi), rtol=0, atol=1e-7) & (np.abs(obs) > 1e-3))


def test_same_seed_is_bit_identical(env_id: str, make_env) -> None:
    horizon = make_env(env_id).unwrapped.horizon
    a = _rollout(make_env(env_id), seed=7, n_steps=horizon + 5)
    b = _rollout(make_env(env_id), seed=7, n_steps=horizon + 5)
    _assert_same(a, b)
    c = _rollout(make_env(env_id), seed=8, n_steps=5)
    assert c[1][0].tobytes() != a[1][0].tobytes()


def test_truncation_at_horizon(env_id: str, make_env) -> None:
    env = make_env(env_id)
    env.reset(seed=0)
    K_or_x = "x_hat_ref" if env_id in ESTIMATE_IDS else "K_ref"
    steps = 0
    while True:
        core = env.unwrapped.core
        target = (
            core.refs.x_hat[0, core.k[0]] if K_or_x == "x_hat_ref" else core.refs.K[0, core.k[0]]
        )
        encode = (
            env.unwrapped.estimate_to_action
            if K_or_x == "x_hat_ref"
            else env.unwrapped.gain_to_action
        )
        _, _, terminated, truncated, _ = env.step(encode(target))
        steps += 1
        assert not terminated
        if truncated:
            break
    assert steps == env.unwrapped.horizon
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.action_space.sample())


def test_pickling_mid_episode(env_id: str, make_env) -> None:
    env = make_env(env_id)
    env.reset(seed=5)
    for _ in range(3):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env))
    action = env.action_space.sample()
    a = env.step(action)
    b = clone.step(action)
    assert a[0].tobytes() == b[0].tobytes() and a[1] == b[1]
    np.testing.assert_array_equal(a[4]["state"], b[4]["state"])


def test_make_vec_sync_matches_single(env_id: str) -> None:
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync")
    obs, _ = vec.reset(seed=11)
    single = gym.make(env_id)
    for i in range(2):
        o, _ = single.reset(seed=11 + i)
        np.testing.assert_array_equal(obs[i], o)
    vec.close()


def test_render_ansi(make_env) -> None:
    env = make_env("obsgym/LTIGain-v0", render_mode="ansi")
    assert "reset" in env.unwrapped.render()
    env.reset(seed=0)
    env.step(env.action_space.sample())
    text = env.render()
    assert text.startswith("k=   0") and "mse_ref" in text


@pytest.mark.parametrize("env_id", GAIN_IDS)
def test_gain_env_with_reference_gains_reproduces_reference_filter(env_id: str, make_env) -> None:
    """K_k = K_ref[k] gives exactly the time-varying Kalman filter's estimate.

    On ids with unknowns the observer and K_ref are the nominal model's, so the
    policy reproduces the nominal filter (x_hat_ref is the clairvoyant one).
    """
    env = make_env(env_id)
    env.reset(seed=2)
    core = env.unwrapped.core
    uncertain = hasattr(env.unwrapped.scenario, "prior")
    if env.unwrapped.scenario.reference != "kalman" or uncertain:
        kalman = core.problem.kalman.filter(core.ep.y[0], core.ep.u[0], core.ep.mask[0])
    else:
        kalman = core.refs.x_hat[0]
    for k in range(env.unwrapped.horizon):
        _, _, _, _, info = env.step(env.unwrapped.gain_to_action(core.refs.K[0, k]))
        np.testing.assert_allclose(
            info["x_hat"], kalman[k], rtol=1e-5, atol=1e-6 * core.x_scale.max()
        )


@pytest.mark.parametrize("env_id", ESTIMATE_IDS)
def test_estimate_env_scores_the_decoded_action(env_id: str, make_env) -> None:
    env = make_env(env_id)
    env.reset(seed=4)
    core = env.unwrapped.core
    x_hat = core.refs.x_hat[0, 0]
    _, reward, _, _, info = env.step(env.unwrapped.estimate_to_action(x_hat))
    clipped = np.clip(x_hat, -core.action_unit, core.action_unit)
    np.testing.assert_allclose(info["x_hat"], clipped, rtol=1e-6)
    err = info["state"] - info["x_hat"]
    assert reward == pytest.approx(-(err @ err) / info["mse_ref"], rel=1e-12)


@pytest.mark.parametrize("env_id", ["obsgym/LTIEstimate-v0", "obsgym/MultirateGain-v0"])
def test_reference_in_obs_and_residual_actions(env_id: str, make_env) -> None:
    """Residual learning: the reference estimate is observed, a zero action reproduces it."""
    env = make_env(env_id, reference_in_obs=True, residual=True)
    obs, info = env.reset(seed=1)
    core = env.unwrapped.core
    n = core.n
    np.testing.assert_allclose(obs[-n:], info["x_hat_ref"] / core.x_scale, rtol=1e-6)
    plain = make_env(env_id)
    assert env.observation_space.shape[0] == plain.observation_space.shape[0] + n
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for _ in range(20):
        _, _, _, _, info = env.step(zero)
        np.testing.assert_allclose(info["x_hat"], info["x_hat_ref"], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    ("env_id", "names"),
    [
        ("obsgym/OutlierGain-v0", {"mcv", "robust_chi2"}),
        ("obsgym/MultirateEstimate-v0", {"multirate_lmi"}),
    ],
)
def test_envs_expose_their_baselines(env_id: str, names: set[str], make_env) -> None:
    assert names <= set(make_env(env_id).unwrapped.baselines())


def test_history_window_holds_past_frames_newest_first(make_env) -> None:
    env = make_env("obsgym/LTIEstimate-v0", history=3)
    obs0, _ = env.reset(seed=0)
    obs1, *_ = env.step(env.action_space.sample())
    obs2, *_ = env.step(env.action_space.sample())
    f = env.unwrapped.core.frame_size
    np.testing.assert_array_equal(obs1[f : 2 * f], obs0[:f])
    np.testing.assert_array_equal(obs2[2 * f : 3 * f], obs0[:f])
    assert np.all(obs0[f:] == 0.0)  # steps before 0 are zeros
