"""RandomPlantEstimate-v1 takes the family's dimensions and spectral radius as arguments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import obsgym  # noqa: F401  (registers the ids)
from baselines.observability import observability_matrix
from obsgym import presets
from obsgym.presets import random_plant_scenario
from obsgym.uncertain import RandomPlantPrior, _popov_form

ID = "obsgym/RandomPlantEstimate-v1"


def test_the_defaults_are_the_registered_family() -> None:
    """No argument: the preset itself, so every episode is the one it always was."""
    assert random_plant_scenario() is presets.scenario("random_plant_observable")
    a, b = gym.make(ID), gym.make(ID, n=3, m=1, p=1, spectral_radius=(0.5, 0.95))
    assert a.unwrapped.scenario is b.unwrapped.scenario
    oa, ia = a.reset(seed=3)
    ob, ib = b.reset(seed=3)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ia["theta"], ib["theta"])


def test_the_in_context_setting_of_the_literature() -> None:
    env = gym.make(ID, n=10, p=5, spectral_radius=0.95, horizon=50)
    sc = env.unwrapped.scenario
    assert (sc.plant.n, sc.plant.p, sc.horizon) == (10, 5, 50)
    ep = sc.generate(np.random.default_rng(0), n_episodes=20)
    A, _, C = sc.prior.split(ep.theta)
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(A)).max(axis=1), 0.95, rtol=1e-9)
    # Popov-order form: each output reads one state (its column holds one 1) ...
    np.testing.assert_allclose(C[:, :, :5], np.broadcast_to(np.eye(5), (20, 5, 5)), atol=1e-9)
    np.testing.assert_allclose(C[:, :, 5:], 0.0, atol=1e-9)
    # ... and the state is outputs and their one-step predictions: x[5 + i] = c_i A x.
    np.testing.assert_allclose(A[:, :5, :], np.eye(10)[5:][None].repeat(20, 0)[:, :, :], atol=1e-8)
    for k in range(20):
        assert np.linalg.matrix_rank(observability_matrix(A[k], C[k])) == 10
    obs, _ = env.reset(seed=0)
    assert obs.shape == (11,)


def test_the_popov_form_keeps_the_outputs_and_the_transfer_function() -> None:
    prior = RandomPlantPrior(n=4, m=2, p=2, basis="random")
    z = np.random.default_rng(1).standard_normal((3, prior.n_draws()[0]))
    u = np.random.default_rng(2).random((3, prior.n_draws()[1]))
    A, B, C = prior.split(prior.from_draws(z, u))
    A_o, B_o, C_o = _popov_form(A, B, C)
    for k in range(3):
        for j in range(4):  # Markov parameters are invariant
            np.testing.assert_allclose(
                C_o[k] @ np.linalg.matrix_power(A_o[k], j) @ B_o[k],
                C[k] @ np.linalg.matrix_power(A[k], j) @ B[k],
                atol=1e-9,
            )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 3, "p": 4}, "p must be at most n=3"),
        ({"spectral_radius": 1.2}, "spectral_radius must lie in"),
        ({"spectral_radius": (0.9, 0.5)}, "spectral_radius must satisfy low <= high"),
        ({"n": 0}, "n must be"),
        ({"p": 2, "scenario": "random_plant"}, "scenario must be 'random_plant_observable'"),
    ],
)
def test_bad_arguments_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        gym.make(ID, **kwargs)


def test_the_vector_env_takes_them_too() -> None:
    env = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", n=4, p=2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 5)
    env.close()
