"""Scenarios with unknowns: priors, per-episode plants, the clairvoyant yardstick, the ids."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from baselines.kalman_filters import KalmanFilter
from obsgym import presets
from obsgym.envs._core import make_problem
from obsgym.reference import available_estimators, oracle_estimates, training_episodes
from obsgym.registration import ENV_SPECS
from obsgym.uncertain import (
    NoiseScalePrior,
    RandomPlantPrior,
    SpringDamperPrior,
    UncertainScenario,
    WheelScalePrior,
)

FAMILIES = tuple(
    name
    for name in presets.scenario_names()
    if isinstance(presets.scenario(name), UncertainScenario)
)
#: The random-plant family in random coordinates (the prior's default basis).
RANDOM_BASIS = dataclasses.replace(
    presets.scenario("random_plant_observable"), prior=RandomPlantPrior(), name="random_basis"
)
UNCERTAIN_IDS = (
    "obsgym/MismatchEstimate-v0",
    "obsgym/MismatchGain-v0",
    "obsgym/NoiseShiftEstimate-v0",
    "obsgym/NoiseShiftGain-v0",
    "obsgym/RandomPlantEstimate-v1",
)


def _kalman_of(sc: UncertainScenario, theta: np.ndarray) -> KalmanFilter:
    mod = sc.models(theta[None])
    pl = sc.plant
    return KalmanFilter(mod.A[0], mod.B[0], mod.C[0], mod.Q[0], mod.R[0], x0=pl.x0_mean, P0=pl.P0)


@pytest.mark.parametrize("name", FAMILIES)
def test_clairvoyant_reference_is_the_kalman_filter_of_each_episodes_true_plant(name) -> None:
    sc = presets.scenario(name, horizon=60)
    ep = sc.generate(np.random.default_rng(3), n_episodes=4)
    refs = make_problem(sc).references(ep)
    oracle = available_estimators(sc)["kalman_oracle"]
    assert not oracle.implementable
    for i in range(4):
        kf = _kalman_of(sc, ep.theta[i])
        res = kf.filter(ep.y[i], ep.u[i], ep.mask[i], return_covariances=True)
        np.testing.assert_allclose(refs.x_hat[i], res.x_post, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(refs.mse[i], res.mse, rtol=1e-10)
        built = oracle.build(theta=ep.theta[i])
        np.testing.assert_allclose(built.filter(ep.y[i], ep.u[i], ep.mask[i]), res.x_post)
    np.testing.assert_allclose(oracle_estimates(sc, ep), refs.x_hat, rtol=1e-12)


@pytest.mark.parametrize(
    "name",
    ["mismatch", "noise_shift", "random_plant_observable", "gps_wheel_mismatch"],
)
def test_monte_carlo_mse_of_the_clairvoyant_estimate_matches_mse_ref(name) -> None:
    """E[sum_k ||x - x_hat_ref||^2 / sum_k mse_ref] = 1 per episode; 4 standard errors."""
    sc = presets.scenario(name, horizon=80)
    ep = sc.generate(np.random.default_rng(12345), n_episodes=600)
    refs = make_problem(sc).references(ep)
    ratio = ((ep.x - refs.x_hat) ** 2).sum(axis=(1, 2)) / refs.mse.sum(axis=1)
    se = ratio.std(ddof=1) / np.sqrt(ratio.size)
    assert abs(ratio.mean() - 1.0) < 4 * se, (ratio.mean(), se)


def test_same_seed_same_unknowns_and_env_episodes_are_the_seeded_draws() -> None:
    sc = presets.scenario("mismatch")
    a = sc.generate_each([np.random.default_rng(5)])
    b = sc.generate_each([np.random.default_rng(5)])
    c = sc.generate_each([np.random.default_rng(6)])
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.array_equal(a.theta, c.theta)
    ep = training_episodes(sc, 3, seed=77)
    env = gym.make("obsgym/MismatchEstimate-v0")
    for i in range(3):
        _, info = env.reset(seed=77 + i)
        np.testing.assert_array_equal(info["theta"], ep.theta[i])
        np.testing.assert_array_equal(info["state"], ep.x[i, 0])


@pytest.mark.parametrize("env_id", UNCERTAIN_IDS)
def test_theta_is_in_info_but_not_in_the_observation(env_id) -> None:
    env = gym.make(env_id)
    obs, info = env.reset(seed=1)
    theta = info["theta"]
    assert theta.shape == (len(env.unwrapped.scenario.theta_names),)
    # The observability form's structural entries (C = e1, the companion's shift) are 0
    # or 1 in every episode: no secret, and the sampling mask is 1.
    secret = theta[~np.isin(theta, (0.0, 1.0))].astype(np.float32)
    assert secret.size >= 2
    for _ in range(3):
        obs, _, _, _, info = env.step(env.action_space.sample())
        np.testing.assert_array_equal(info["theta"], theta)
        assert not np.any(np.isclose(obs[:, None], secret[None], atol=1e-7))


def test_gain_env_observer_runs_the_nominal_model() -> None:
    env = gym.make("obsgym/MismatchGain-v0")
    core = env.unwrapped.core
    nominal = presets.scenario("mismatch").plant
    np.testing.assert_array_equal(core.A, nominal.A)
    _, info = env.reset(seed=0)
    assert not np.allclose(info["theta"], [2.0, 0.5])


def test_gps_wheel_mismatch_is_reachable_through_scenario() -> None:
    env = gym.make("obsgym/GPSWheelEstimate-v0", scenario="gps_wheel_mismatch")
    _, info = env.reset(seed=0)
    assert 0.9 <= info["theta"][0] <= 1.1
    assert isinstance(presets.scenario("gps_wheel_mismatch"), UncertainScenario)


def test_drawn_random_plants_are_stable_and_observable() -> None:
    prior = RandomPlantPrior()
    sc = RANDOM_BASIS
    ep = sc.generate(np.random.default_rng(0), n_episodes=200)
    A, _, C = prior.split(ep.theta)
    assert np.abs(np.linalg.eigvals(A)).max() <= 0.95 + 1e-12
    np.testing.assert_allclose(np.linalg.norm(C, axis=-1), 1.0)
    assert (prior._margins(A, C) >= prior.min_margin).mean() > 0.99


def test_observable_basis_is_the_observability_form_of_the_same_candidate() -> None:
    """Closed form: A_o = O A O^-1, B_o = O B, C_o = e1 for O = [C; C A; C A^2]."""
    from obsgym.draws import draw

    raw, obs = RandomPlantPrior(), RandomPlantPrior(basis="observable")
    assert presets.scenario("random_plant_observable").prior == obs
    z, u = draw(np.random.default_rng(5), 300, *raw.n_draws())
    A, B, C = raw.split(raw.from_draws(z, u))
    A_o, B_o, C_o = obs.split(obs.from_draws(z, u))
    O = np.concatenate([C, C @ A, C @ A @ A], axis=1)
    np.testing.assert_allclose(A_o, O @ A @ np.linalg.inv(O), atol=1e-9)
    np.testing.assert_allclose(B_o, O @ B, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(C_o, np.broadcast_to([[1.0, 0.0, 0.0]], C_o.shape))
    np.testing.assert_array_equal(A_o[:, :2], np.broadcast_to([[0, 1, 0], [0, 0, 1]], (300, 2, 3)))
    # The same eigenvalues, hence as stable; and the form's own observability matrix is I.
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(A_o)), np.sort_complex(np.linalg.eigvals(A)), atol=1e-8
    )
    O_o = np.concatenate([C_o, C_o @ A_o, C_o @ A_o @ A_o], axis=1)
    np.testing.assert_allclose(O_o, np.broadcast_to(np.eye(3), (300, 3, 3)), atol=1e-9)
    assert "observability canonical form" in obs.describe()


def test_legacy_random_plant_id_and_preset_are_gone() -> None:
    """RandomPlantEstimate-v0 (random coordinates: no estimator beats the prior mean) is removed."""
    assert "obsgym/RandomPlantEstimate-v0" not in gym.registry
    assert "random_plant" not in presets.scenario_names()


def test_observable_basis_breaks_the_sign_symmetry_of_random_coordinates() -> None:
    """Negating the B and C draws gives v0 the mirror plant ``(A, -B, -C)``, v1 the same plant.

    The mirrored candidate's observability matrix is ``-O``, so its form is
    ``(A_o, (-O)(-B), e1) = (A_o, B_o, e1)``: v1 has no mirror plant, and the state
    ``x_o = O x`` (the noise-free output and its predictions) has the sign of the data.
    """
    from obsgym.draws import draw

    prior = RandomPlantPrior(basis="observable")
    n, K = prior.n, prior.candidates
    z, u = draw(np.random.default_rng(7), 64, *prior.n_draws())
    flip = z.reshape(64, K, -1).copy()
    flip[:, :, n * n :] *= -1
    A, B, C = prior.split(prior.from_draws(z, u))
    A2, B2, C2 = prior.split(prior.from_draws(flip.reshape(64, -1), u))
    np.testing.assert_allclose(A2, A, atol=1e-12)
    np.testing.assert_allclose(B2, B, rtol=1e-12, atol=1e-14)  # (-O)(-B) = O B
    np.testing.assert_array_equal(C2, C)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: SpringDamperPrior(stiffness=(4.5, 0.5)), r"stiffness must satisfy low <= high"),
        (lambda: SpringDamperPrior(stiffness=(-1.0, 2.0)), r"stiffness must lie above 0"),
        (lambda: SpringDamperPrior(damping=(0.0, 0.9)), r"damping must lie above 0"),
        (lambda: SpringDamperPrior(stiffness=(1.0, 2000.0)), r"stiffness must stay below"),
        (lambda: SpringDamperPrior(stiffness=(1.0,)), r"stiffness must be a pair"),
        (lambda: WheelScalePrior(scale=(0.0, 1.1)), r"scale must lie above 0"),
        (lambda: NoiseScalePrior(r_db=(-np.inf, 10.0)), r"r_db must be a pair of finite"),
        (lambda: NoiseScalePrior(q_db=(10.0, -10.0)), r"q_db must satisfy low <= high"),
        (lambda: RandomPlantPrior(radius=(0.5, 1.2)), r"radius must lie in \(0, 1\)"),
        (lambda: RandomPlantPrior(min_margin=50.0), r"cannot produce an observable plant"),
        (lambda: RandomPlantPrior(n=0), r"n must be"),
        (lambda: RandomPlantPrior(basis="modal"), r"basis must be one of .*got 'modal'"),
        (lambda: RandomPlantPrior(n=2, p=3, basis="observable"), r"p must be at most n=2"),
        (lambda: SpringDamperPrior().grid(0), r"grid_size must be"),
        (lambda: SpringDamperPrior().grid((3, 3, 3)), r"grid_size must be an int or 2 ints"),
    ],
)
def test_bad_priors_fail_at_construction(make, match) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_prior_must_fit_the_plant_and_scenario_rules() -> None:
    sc = presets.scenario("mismatch")
    with pytest.raises(ValueError, match=r"plant must be a mass-spring-damper"):
        dataclasses.replace(sc, plant=RANDOM_BASIS.plant)
    with pytest.raises(TypeError, match=r"prior must be an obsgym.uncertain.Prior"):
        UncertainScenario(plant=sc.plant)
    with pytest.raises(ValueError, match=r"reference_in_obs must be False"):
        gym.make("obsgym/MismatchGain-v0", reference_in_obs=True)
    with pytest.raises(ValueError, match=r"residual must be False in an Estimate env"):
        gym.make("obsgym/NoiseShiftEstimate-v0", residual=True)
    with pytest.raises(ValueError, match=r"theta must be given to build kalman_oracle"):
        available_estimators(sc)["kalman_oracle"].build()


def test_which_estimators_apply() -> None:
    expected = {
        "mismatch": {
            "kalman",
            "kalman_oracle",
            "mmae",
            "bayes",
            "bayes_weighted",
            "kalman_tuned",
            "window_ls",
        },
        "gps_wheel_mismatch": {
            "kalman",
            "kalman_oracle",
            "mmae",
            "bayes",
            "bayes_weighted",
            "kalman_tuned",
            "window_ls",
        },
        "noise_shift": {
            "kalman",
            "kalman_oracle",
            "mmae",
            "bayes",
            "bayes_weighted",
            "kalman_adaptive",
            "kalman_tuned",
            "window_ls",
        },
        "random_plant_observable": {"kalman_oracle", "window_ls", "rls_kalman", "joint_ekf"},
        "canonical": {
            "kalman",
            "kalman_oracle",
            "mmae",
            "bayes",
            "bayes_weighted",
            "kalman_tuned",
            "window_ls",
        },
        "canonical_rotated": {
            "kalman",
            "kalman_oracle",
            "mmae",
            "bayes",
            "bayes_weighted",
            "kalman_tuned",
            "window_ls",
        },
    }
    for name, names in expected.items():
        assert set(available_estimators(presets.scenario(name))) == names, name


@pytest.mark.parametrize("name", FAMILIES)
def test_mse_floor_bounds_every_clairvoyant_mse_ref(name) -> None:
    """The analytic floor (information bound) is below every drawn episode's mse_ref."""
    sc = presets.scenario(name)
    problem = make_problem(sc)
    ep = sc.generate(np.random.default_rng(9), n_episodes=300)
    floor = problem.mse_floor
    assert 0 < floor <= problem.references(ep).mse.min()


UNCERTAIN_IDS = [
    spec.id for spec in ENV_SPECS if isinstance(presets.scenario(spec.scenario), UncertainScenario)
]


@pytest.mark.parametrize("env_id", UNCERTAIN_IDS)
def test_a_keyword_cannot_drop_an_ids_unknowns(env_id: str) -> None:
    """``scenario="lti"`` would make a Mismatch id the plain LTI problem: refused, in both envs."""
    match = r"scenario must have per-episode unknowns theta .* got 'lti'"
    with pytest.raises(ValueError, match=match):
        gym.make(env_id, scenario="lti")
    with pytest.raises(ValueError, match=match):
        gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", scenario="lti")
    # Other unknowns are still unknowns; an explicit opt-out is the user's choice.
    assert isinstance(
        gym.make(env_id, scenario="noise_shift").unwrapped.scenario, UncertainScenario
    )
    assert gym.make(env_id, scenario="lti", require_unknowns=False).unwrapped.scenario.name == "lti"
