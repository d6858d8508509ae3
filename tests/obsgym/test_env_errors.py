"""Bad input to the environments: each case has a defined, tested behaviour."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import obsgym
from obsgym import DimensionError, NotDetectableError, UnknownNameError, presets
from obsgym.envs import EstimateEnv, GainEnv
from obsgym.noise import UniformNoise
from obsgym.outliers import BernoulliOutliers
from obsgym.plants import Plant
from obsgym.sensing import SensingSchedule
from obsgym.uncertain import NoiseScalePrior, SpringDamperPrior, WheelScalePrior


@pytest.fixture(params=["obsgym/LTIEstimate-v0", "obsgym/LTIGain-v0"])
def env(request):
    env = gym.make(request.param)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_value_error(env, bad) -> None:
    action = env.action_space.sample()
    action[0] = bad
    with pytest.raises(ValueError, match="action must be finite"):
        env.unwrapped.step(action)
    # Nothing was consumed: the episode goes on at step 0.
    assert env.unwrapped.core.k[0] == 0


def test_wrong_action_shape_raises_dimension_error(env) -> None:
    size = env.action_space.shape[0]
    with pytest.raises(
        DimensionError, match=rf"action must have shape \({size},\); got shape \({size + 1},\)"
    ):
        env.unwrapped.step(np.zeros(size + 1, dtype=np.float32))
    with pytest.raises(ValueError, match="action must have shape"):
        env.unwrapped.step(np.zeros((1, size), dtype=np.float32))


def test_out_of_box_actions_are_clipped(env) -> None:
    core = env.unwrapped.core
    big = np.full(env.action_space.shape, 5.0, dtype=np.float32)
    _, _, _, _, info = env.unwrapped.step(big)
    unit = core.action_unit if isinstance(env.unwrapped, EstimateEnv) else None
    if unit is not None:
        np.testing.assert_allclose(info["x_hat"], unit)
    else:
        np.testing.assert_allclose(info["K"], core.gain_unit)


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError, match="reset"):
        EstimateEnv().step(np.zeros(2, dtype=np.float32))
    with pytest.raises(RuntimeError, match="reset"):
        GainEnv().step(np.zeros(2, dtype=np.float32))


def test_unknown_scenario_lists_closest() -> None:
    with pytest.raises(UnknownNameError, match="closest: multirate"):
        gym.make("obsgym/LTIEstimate-v0", scenario="multirat")


def test_unknown_plant_lists_closest() -> None:
    with pytest.raises(UnknownNameError, match="second_order"):
        gym.make("obsgym/LTIEstimate-v0", plant="second_ordr")


def test_unknown_keyword_raises_type_error() -> None:
    with pytest.raises(TypeError, match="histroy"):
        gym.make("obsgym/LTIEstimate-v0", histroy=3)


def test_undetectable_plant_is_rejected_naming_the_mode() -> None:
    # x2 is unstable (1.2) and never reaches y = x1.
    plant = Plant.from_arrays([[0.5, 0.0], [0.0, 1.2]], None, [[1.0, 0.0]], Q=0.1, R=0.1)
    with pytest.raises(NotDetectableError, match=r"1\.2"):
        gym.make("obsgym/LTIGain-v0", plant=plant)


def test_unobservable_but_detectable_plant_is_accepted() -> None:
    plant = Plant.from_arrays([[0.5, 0.0], [0.0, 0.3]], None, [[1.0, 0.0]], Q=0.1, R=0.1)
    env = gym.make("obsgym/LTIEstimate-v0", plant=plant)
    obs, _ = env.reset(seed=0)
    assert np.isfinite(obs).all()


def test_schedule_period_below_one() -> None:
    with pytest.raises(ValueError, match="periods"):
        gym.make("obsgym/MultirateEstimate-v0", schedule=SensingSchedule(periods=(0, 6)))


def test_schedule_with_wrong_number_of_sensors() -> None:
    with pytest.raises(ValueError, match="one period per output"):
        gym.make("obsgym/MultirateEstimate-v0", schedule=SensingSchedule(periods=(2,)))


def test_indefinite_covariance_in_a_user_plant() -> None:
    with pytest.raises(ValueError, match="positive semidefinite"):
        Plant.from_arrays([[0.9]], None, [[1.0]], Q=-0.1, R=1.0)
    with pytest.raises(ValueError, match="symmetric"):
        Plant.from_arrays(np.eye(2) * 0.5, None, [[1.0, 0.0]], Q=[[1.0, 0.5], [0.0, 1.0]], R=1.0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"history": 0}, "history"),
        ({"action_scale": -1.0}, "action_scale"),
        ({"reference_in_obs": "yes"}, "reference_in_obs"),
        ({"render_mode": "human"}, "render_mode"),
        ({"horizon": 0}, "horizon"),
    ],
)
def test_bad_estimate_env_arguments(kwargs, match) -> None:
    with pytest.raises((ValueError, TypeError), match=match):
        EstimateEnv(**kwargs)


@pytest.mark.parametrize("name", ["gain_scale", "divergence_threshold", "divergence_penalty"])
def test_bad_gain_env_arguments(name) -> None:
    with pytest.raises(ValueError, match=name):
        GainEnv(**{name: float("nan")})


def test_diverging_gain_terminates_with_bounded_penalty() -> None:
    env = gym.make("obsgym/LTIGain-v0", gain_scale=1e4, divergence_penalty=10.0)
    env.reset(seed=0)
    action = np.ones(env.action_space.shape, dtype=np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow or invalid-value warning either
        for step in range(env.unwrapped.horizon):
            k = step
            obs, reward, terminated, truncated, info = env.step(action)
            assert np.isfinite(obs).all() and np.isfinite(reward)
            if terminated:
                break
    assert terminated and not truncated and info["diverged"]
    assert reward == -10.0 * (env.unwrapped.horizon - k)


def test_user_plant_scenario_and_preset_names() -> None:
    env = gym.make("obsgym/LTIGain-v0", plant="mass_spring_damper")
    assert env.unwrapped.scenario.plant.name == "mass_spring_damper"
    sc = presets.scenario("lti", horizon=50, measurement_noise=UniformNoise())
    env = gym.make("obsgym/LTIEstimate-v0", scenario=sc, history=3)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (3 * 3,) and env.unwrapped.horizon == 50
    # A plant with more outputs than the scenario's schedule gets an every-step schedule.
    env = gym.make("obsgym/LTIEstimate-v0", plant="gps_wheel")
    assert env.unwrapped.scenario.sensing.periods == (1, 1)


_settings = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def _problems(draw):
    n = draw(st.integers(1, 3))
    p = draw(st.integers(1, 2))
    seed = draw(st.integers(0, 10_000))
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= draw(st.floats(0.1, 1.05)) / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-9)
    C = rng.standard_normal((p, n))
    plant = Plant.from_arrays(
        A,
        rng.standard_normal((n, 1)),
        C,
        Q=draw(st.floats(1e-3, 1.0)),
        R=draw(st.floats(1e-3, 1.0)),
        P0=np.eye(n),
    )
    periods = tuple(draw(st.lists(st.integers(1, 4), min_size=p, max_size=p)))
    dropout = draw(st.sampled_from([0.0, 0.2]))
    outliers = draw(st.sampled_from([None, BernoulliOutliers(probability=0.05, magnitude=20.0)]))
    kind = draw(st.sampled_from([EstimateEnv, GainEnv]))
    return plant, SensingSchedule(periods=periods, dropout=dropout), outliers, kind, seed


@_settings
@given(_problems(), st.integers(1, 3), st.floats(-2.0, 2.0))
def test_random_plants_schedules_and_actions(problem, history, level) -> None:
    plant, schedule, outliers, kind, seed = problem
    try:
        env = kind(plant=plant, schedule=schedule, outliers=outliers, horizon=30, history=history)
    except NotDetectableError:
        return  # the documented rejection of a plant no estimator can track
    rng = np.random.default_rng(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obs, info = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        for _ in range(30):
            action = np.clip(level * rng.standard_normal(env.action_space.shape), -3, 3).astype(
                np.float32
            )
            obs, reward, terminated, truncated, info = env.step(action)
            assert env.observation_space.contains(obs)
            assert np.isfinite(reward) and np.isfinite(info["mse_ref"]) and info["mse_ref"] > 0
            if terminated or truncated:
                break


@pytest.mark.parametrize("kind", ["Estimate", "Gain"])
def test_noise_shift_with_a_singular_process_noise_builds(kind: str) -> None:
    """cartpole's W = B q B^T is singular: the mse floor falls back on references, which
    needed the problem's caches before they were made (AttributeError '_cache')."""
    env = gym.make(f"obsgym/NoiseShift{kind}-v0", plant="cartpole")
    obs, info = env.reset(seed=0)
    assert np.isfinite(obs).all() and info["mse_ref"] > 0
    assert env.unwrapped.problem.mse_floor > 0


@pytest.mark.parametrize(
    ("name", "prior", "match"),
    [
        ("noise_shift", NoiseScalePrior(q_db=(4000.0, 4000.0)), r"prior must give finite models"),
        ("noise_shift", NoiseScalePrior(r_db=(-4000.0, -4000.0)), r"prior must give finite"),
        ("gps_wheel_mismatch", WheelScalePrior(scale=(1e300, 1e300)), r"prior must give finite"),
        ("mismatch", SpringDamperPrior(dt=0.05), r"dt must be the nominal plant's sampling"),
    ],
)
def test_extreme_priors_fail_in_one_line(name: str, prior: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(presets.scenario(name), prior=prior)


def test_a_tiny_sampling_period_fails_in_one_line() -> None:
    # (pi / 1e-300)^2 overflows: the stiffness bound is then infinite, not an OverflowError.
    prior = SpringDamperPrior(dt=1e-300)
    with pytest.raises(ValueError, match=r"dt must be the nominal plant's sampling period"):
        dataclasses.replace(presets.scenario("mismatch"), prior=prior)


def test_too_many_envs_fail_before_allocating_and_say_how_much_memory() -> None:
    with pytest.raises(MemoryError, match=r"num_envs must fit in memory: 1000000000 envs .* need"):
        gym.make_vec("obsgym/LTIGain-v0", num_envs=10**9, vectorization_mode="vector_entry_point")
    with pytest.raises(obsgym.InsufficientMemoryError, match=r"TB for their episode tables"):
        gym.make_vec("obsgym/MismatchEstimate-v0", 10**9, vectorization_mode="vector_entry_point")
    assert isinstance(obsgym.InsufficientMemoryError("x"), obsgym.ObsGymError)
