"""Prefix episodes: a single env builds only the steps its episodes are likely to play.

A gain env's episodes end at the first divergence, often within a few steps
under an untrained policy, so a single env builds each episode's whole draws
but only a prefix of its steps, and the rest from the same draws when the
episode lasts longer (``obsgym.envs._core.OneRowPath.reset_single``). These tests
check that this is invisible:

- ``Scenario.episodes_from_draws(z, u, steps=S)`` equals the first ``S`` steps
  of ``generate_each`` on every preset and on the noise, input, sensing and
  outlier models that read their draws step by step (the models' prefix
  methods), to 1e-12;
- a single env whose prefixes have become short (after episodes that diverge
  within a few steps) serves long episodes whose every ``info`` entry equals
  the whole episode's (states, ``mse_ref``, the reference estimate and the
  next step's reference gain across the prefix boundary), and whose observer
  carries on exactly: under the reference gain its estimate is the reference
  Kalman filter's, up to the float32 rounding of the action;
- ``core.ep`` asked for mid-episode is the whole episode;
- batches grow from ``RESET_BATCH`` to ``RESET_BATCH_MAX`` episodes while they are
  used up, and restart at ``RESET_BATCH`` after ``reset(seed=...)``.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from obsgym import DimensionError, presets, scenarios
from obsgym.envs._core import PREFIX_MIN, RESET_BATCH, RESET_BATCH_MAX
from obsgym.excitation import GaussianInput, PRBSInput, SinusoidInput
from obsgym.noise import StepNoise, UniformNoise
from obsgym.outliers import BernoulliOutliers, CompositeOutliers, ScheduledOutliers
from obsgym.sensing import SensingSchedule

SEED = 11


def _variants() -> list[tuple[str, scenarios.Scenario]]:
    base = presets.scenario("multirate")
    return [(name, presets.scenario(name)) for name in presets.scenario_names()] + [
        (
            "gaussian outliers, PRBS",
            base.replace(
                outliers=BernoulliOutliers(0.2, 5.0, distribution="gaussian"),
                excitation=PRBSInput(1.0, 3),
            ),
        ),
        (
            "fixed outliers, Gaussian input, uniform noise",
            base.replace(
                outliers=BernoulliOutliers(0.2, 5.0, distribution="fixed", mode="additive"),
                excitation=GaussianInput(0.5),
                process_noise=UniformNoise(),
            ),
        ),
        (
            "dropout, scheduled + random outliers, random-phase input, steps",
            base.replace(
                schedule=SensingSchedule(periods=(1, 2), dropout=(0.3, 0.1)),
                outliers=CompositeOutliers(
                    ScheduledOutliers(periods=(7, None), magnitudes=(9.0, 0.0)),
                    BernoulliOutliers(0.1, 3.0),
                ),
                excitation=SinusoidInput(1.0, 0.2, random_phase=True),
                measurement_noise=StepNoise(0.1),
                random_start=50,
            ),
        ),
    ]


@pytest.mark.parametrize("name, scenario", _variants(), ids=[v[0] for v in _variants()])
def test_a_prefix_is_the_whole_episodes_first_steps(name: str, scenario: scenarios.Scenario):
    rngs = [np.random.default_rng(SEED)] * 5
    whole = scenario.generate_each(rngs)
    z, u = scenario.draw_each([np.random.default_rng(SEED)] * 5)
    T = scenario.horizon
    for steps in (1, 7, T - 1, T):
        part = scenario.episodes_from_draws(z, u, steps=steps)
        for field in ("x", "u", "y", "y_clean", "mask", "outliers", "w", "v"):
            got, want = getattr(part, field), getattr(whole, field)[:, :steps]
            assert got.shape == want.shape, f"{name} {steps} {field}"
            if want.dtype == bool:
                np.testing.assert_array_equal(got, want, err_msg=f"{name} {steps} {field}")
            else:
                scale = max(1.0, float(np.abs(want).max()))
                np.testing.assert_allclose(
                    got, want, rtol=0, atol=1e-12 * scale, err_msg=f"{name} {steps} {field}"
                )
        np.testing.assert_array_equal(part.start, whole.start)
    if name == "outlier":
        assert whole.outliers[:, :T].any()


def test_episodes_from_draws_rejects_wrong_draws_and_steps() -> None:
    sc = presets.scenario("lti")
    z, u = sc.draw_each([np.random.default_rng(0)] * 2)
    with pytest.raises(DimensionError, match=r"z and u must have shapes \(N, \d+\)"):
        sc.episodes_from_draws(z[:, :-1], u)
    with pytest.raises(DimensionError, match="z and u must have shapes"):
        sc.episodes_from_draws(np.float64(1.0), u)
    with pytest.raises(ValueError, match=f"steps must be at most the horizon {sc.horizon}; got"):
        sc.episodes_from_draws(z, u, steps=sc.horizon + 1)
    with pytest.raises(ValueError, match="steps"):
        sc.episodes_from_draws(z, u, steps=0)


def test_uncertain_scenarios_slice_their_whole_episodes() -> None:
    env = gym.make("obsgym/MismatchGain-v0")
    sc = env.unwrapped.core.scenario
    assert not sc.cheap_prefix
    whole = sc.generate_each([np.random.default_rng(SEED)] * 3)
    part = sc.episodes_from_draws(*sc.draw_each([np.random.default_rng(SEED)] * 3), steps=9)
    np.testing.assert_array_equal(part.x, whole.x[:, :9])
    np.testing.assert_array_equal(part.theta, whole.theta)


def _reference_action(core, K_ref: np.ndarray) -> np.ndarray:
    """The action that applies ``K_ref`` (without touching ``core.refs``)."""
    return np.clip(K_ref / core.gain_unit, -1.0, 1.0).astype(np.float32).ravel()


def test_long_episodes_after_short_prefixes_are_the_whole_episodes() -> None:
    env = gym.make("obsgym/OutlierGain-v0")
    core = env.unwrapped.core
    T = core.horizon
    n_short, n_long = 2 * RESET_BATCH, 3
    rng = np.random.default_rng(SEED)  # what reset(seed=SEED) seeds
    expected = core.scenario.generate_each([rng] * (n_short + n_long))
    refs = core.problem.references(expected)
    env.action_space.seed(0)
    built = []
    for i in range(n_short + n_long):
        _, info = env.reset(seed=SEED if i == 0 else None)
        built.append(core._built)
        long = i >= n_short
        for k in range(T):
            action = _reference_action(core, info["K_ref"]) if long else env.action_space.sample()
            _, _, terminated, truncated, info = env.step(action)
            what = f"episode {i}, step {k}"
            np.testing.assert_allclose(info["state"], expected.x[i, k], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(info["mse_ref"], refs.mse[i, k], rtol=1e-12, err_msg=what)
            np.testing.assert_allclose(
                info["x_hat_ref"], refs.x_hat[i, k], rtol=1e-9, atol=1e-9, err_msg=what
            )
            np.testing.assert_allclose(
                info["K_ref"], refs.K[i, min(k + 1, T - 1)], rtol=1e-12, atol=1e-15, err_msg=what
            )
            if long:
                # Float32 actions: the same filter up to the rounding of the gain.
                np.testing.assert_allclose(
                    info["x_hat"], refs.x_hat[i, k], rtol=0, atol=1e-4 * core.x_scale.max()
                )
            if terminated or truncated:
                break
        assert truncated if long else terminated, f"episode {i}"
    # The first batch builds whole episodes; later ones a prefix of their short episodes,
    # which the long episodes outlive.
    assert built[0] == T
    assert PREFIX_MIN <= built[RESET_BATCH] < T
    assert min(built[n_short:]) < T


def test_ep_asked_for_mid_episode_is_the_whole_episode() -> None:
    env = gym.make("obsgym/MultirateGain-v0")
    core = env.unwrapped.core
    rng = np.random.default_rng(SEED)
    n = RESET_BATCH + 2
    expected = core.scenario.generate_each([rng] * n)
    env.action_space.seed(1)
    for i in range(n):
        env.reset(seed=SEED if i == 0 else None)
        for _ in range(3):
            env.step(env.action_space.sample())
    assert core._built < core.horizon  # a prefix episode, before ep is asked for
    ep = core.ep
    assert ep.x.shape == (1, core.horizon, core.n)
    np.testing.assert_allclose(ep.x[0], expected.x[n - 1], rtol=1e-12, atol=1e-12)
    assert core._built == core.horizon
    # The episode carries on: the next step's info is that of step 3.
    _, _, _, _, info = env.step(env.action_space.sample())
    np.testing.assert_allclose(info["state"], expected.x[n - 1, 3], rtol=1e-12, atol=1e-12)


def test_batches_grow_while_used_up_and_restart_after_seeding() -> None:
    env = gym.make("obsgym/OutlierGain-v0")
    core = env.unwrapped.core
    sizes = []
    env.reset(seed=SEED)
    for _ in range(RESET_BATCH + 2 * RESET_BATCH + 4 * RESET_BATCH + 1):
        sizes.append(core._batch.num_envs)
        env.reset()
    assert sizes[0] == RESET_BATCH
    assert sizes[RESET_BATCH] == 2 * RESET_BATCH
    assert sizes[3 * RESET_BATCH] == RESET_BATCH_MAX == 4 * RESET_BATCH
    env.reset(seed=SEED)
    assert core._batch.num_envs == RESET_BATCH


@pytest.mark.parametrize("magnitude", [5.0, 5e4])
def test_gain_observations_are_clipped_exactly_where_they_exceed_the_bound(magnitude: float):
    """The one-row step skips the clip only where it cannot matter (a bound on ||x_post||).

    Outliers of 5e4 output units put innovations far beyond ``OBS_BOUND`` (the
    clip acts); of 5 they never do. Either way the single env's observations
    equal the native vector env's, which always clips.
    """
    from obsgym.envs._core import OBS_BOUND

    sc = presets.scenario("multirate").replace(
        outliers=BernoulliOutliers(0.05, magnitude, mode="replace"), horizon=60
    )
    single = gym.make("obsgym/MultirateGain-v0", scenario=sc, max_episode_steps=60)
    venv = gym.make_vec(
        "obsgym/MultirateGain-v0",
        num_envs=1,
        vectorization_mode="vector_entry_point",
        scenario=sc,
        max_episode_steps=60,
    )
    core = single.unwrapped.core
    clipped = 0
    for i in range(3):
        obs, info = single.reset(seed=SEED + i)
        vobs, _ = venv.reset(seed=SEED + i)
        np.testing.assert_array_equal(obs, vobs[0])
        for _ in range(60):
            action = _reference_action(core, info["K_ref"])
            obs, _, terminated, truncated, info = single.step(action)
            vobs, *_ = venv.step(action[None])
            np.testing.assert_allclose(obs, vobs[0], rtol=1e-6, atol=1e-6)
            clipped += int((np.abs(obs) >= OBS_BOUND).any())
            if terminated or truncated:
                break
    assert (clipped > 0) == (magnitude > 1e3)


@pytest.mark.parametrize("env_id", ["obsgym/OutlierEstimate-v0", "obsgym/GPSWheelGain-v0"])
def test_episodes_cut_short_then_played_whole_match_whole_episodes(env_id: str) -> None:
    """Episodes ended early by ``reset()`` make prefixes; a long one after them is unchanged.

    The oracle is the same env driven the same way but asked for ``core.ep`` at
    every reset (which builds every episode whole, as before prefixes existed):
    observations, rewards and info must agree step by step.
    """
    a, b = gym.make(env_id), gym.make(env_id)
    core_a, core_b = a.unwrapped.core, b.unwrapped.core
    T = core_a.horizon
    a.action_space.seed(3)
    lengths = [4] * (2 * RESET_BATCH) + [T, T]
    prefixes = []
    for i, length in enumerate(lengths):
        seed = SEED if i == 0 else None
        obs_a, info_a = a.reset(seed=seed)
        obs_b, info_b = b.reset(seed=seed)
        assert core_b.ep.x.shape[1] == T  # the oracle builds the whole episode
        prefixes.append(core_a._built)
        np.testing.assert_array_equal(obs_a, obs_b)
        for k in range(length):
            if "Gain" in env_id:
                action = _reference_action(core_a, info_a["K_ref"])
            else:
                action = a.action_space.sample()
            obs_a, r_a, term_a, trunc_a, info_a = a.step(action)
            obs_b, r_b, term_b, trunc_b, info_b = b.step(action)
            what = f"episode {i}, step {k}"
            np.testing.assert_allclose(obs_a, obs_b, rtol=1e-6, atol=1e-6, err_msg=what)
            assert r_a == pytest.approx(r_b, rel=1e-9, abs=1e-12), what
            assert (term_a, trunc_a) == (term_b, trunc_b), what
            for key in ("state", "x_hat_ref", "K_ref", "x_hat_ref_next", "mask", "disturbance"):
                np.testing.assert_allclose(info_a[key], info_b[key], rtol=1e-9, atol=1e-12)
            if term_a or trunc_a:
                break
        assert k == length - 1, f"episode {i} ended early"
    assert min(prefixes) < T  # the short episodes made the single env build prefixes


def test_an_observer_at_the_largest_threshold_diverges_as_in_the_vector_env() -> None:
    """At the largest accepted threshold the observer under the largest gains still diverges.

    ``divergence_threshold`` is capped so that every reward stays finite over the
    horizon (1e306 and 1e308 are refused on this id); at 0.9 times that cap the
    one-row step must end the episode with the penalty, with a finite estimate and
    squared error, exactly as the batched step does.
    """
    core = gym.make("obsgym/OutlierGain-v0").unwrapped.core
    cap = (
        0.25
        * float(np.finfo(np.float64).max)
        / core.horizon
        * core.problem.mse_floor
        / float(np.max(core.x_scale)) ** 2
    )
    for refused in (1e306, 1e308):
        with pytest.raises(ValueError, match=r"^divergence_threshold must be at most"):
            gym.make("obsgym/OutlierGain-v0", divergence_threshold=refused)
    kwargs = {"divergence_threshold": 0.9 * cap, "divergence_penalty": 1e12}
    single = gym.make("obsgym/OutlierGain-v0", **kwargs)
    venv = gym.make_vec(
        "obsgym/OutlierGain-v0", num_envs=1, vectorization_mode="vector_entry_point", **kwargs
    )
    single.reset(seed=SEED)
    venv.reset(seed=SEED)
    action = -np.ones(single.action_space.shape, dtype=np.float32)
    # Observation frames beyond float32's range overflow in the cast, then are clipped.
    with np.errstate(over="ignore"):
        for k in range(single.unwrapped.core.horizon):
            _, reward, terminated, _, info = single.step(action)
            _, vreward, vterminated, _, vinfo = venv.step(action[None])
            assert terminated == bool(vterminated[0]), k
            if terminated:
                break
    assert terminated and info["diverged"], "the observer never diverged"
    assert np.isfinite(info["x_hat"]).all() and math.isfinite(info["error_sq"])
    assert math.isfinite(reward)
    np.testing.assert_allclose(info["x_hat"], vinfo["x_hat"][0], rtol=1e-9)
    assert info["error_sq"] == pytest.approx(float(vinfo["error_sq"][0]), rel=1e-9)
    assert reward == pytest.approx(float(vreward[0]), rel=1e-12)


@pytest.mark.parametrize("env_id", ["obsgym/LTIEstimate-v0", "obsgym/LTIGain-v0"])
def test_the_step_counter_of_a_single_env(env_id: str) -> None:
    """``core.k`` (written only when read on the one-row path) is the step about to be played."""
    env = gym.make(env_id)
    core = env.unwrapped.core
    env.reset(seed=SEED)
    assert core.k.tolist() == [0]
    for k in range(5):
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert info["k"] == k and core.k.tolist() == [k + 1]
    env.reset()
    assert core.k.tolist() == [0]
