"""The canonical linear task reproduces the analytic Kalman filter's absolute MSE dB."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import obsgym  # noqa: F401  (registers the ids)
from obsgym import presets
from obsgym.presets import canonical_plant
from obsgym.uncertain import RotationPrior
from train.evaluation.engine import score_id


def riccati_abs_db(q2: float, r2: float, T: int) -> float:
    """``10 log10(mean_k trace P[k|k] / 2)`` of F = [[1, 1], [0, 1]], H = I, P[0|-1] = Q."""
    F, Q, R = np.array([[1.0, 1.0], [0.0, 1.0]]), q2 * np.eye(2), r2 * np.eye(2)
    P, traces = Q.copy(), []
    for _ in range(T):
        K = P @ np.linalg.inv(P + R)
        P_post = (np.eye(2) - K) @ P
        traces.append(np.trace(P_post))
        P = F @ P_post @ F.T + Q
    return float(10 * np.log10(np.mean(traces) / 2))


def test_the_reference_is_the_riccati_recursion() -> None:
    """mse_ref of the env's problem is trace P[k|k] of the recursion above (closed form)."""
    env = gym.make("obsgym/CanonicalEstimate-v0")
    sc = env.unwrapped.scenario
    ep = sc.generate(np.random.default_rng(0), n_episodes=2)
    mse = env.unwrapped.problem.references(ep).mse
    assert 10 * np.log10(mse[0].mean() / 2) == pytest.approx(
        riccati_abs_db(0.01, 1.0, 100), abs=1e-9
    )


@pytest.mark.parametrize(
    "env_id", ["obsgym/CanonicalEstimate-v0", "obsgym/CanonicalRotatedEstimate-v0"]
)
def test_the_monte_carlo_absolute_mse_db_matches_the_riccati_recursion(env_id: str) -> None:
    """2000 report episodes: the clairvoyant row's abs MSE dB within 0.08 dB of the analytic.

    The per-episode MSE over 100 steps has a relative standard deviation of 0.26
    (measured), so the standard error of the mean over 2000 episodes is 0.025 dB:
    0.08 dB is about 3 of them (measured difference 0.016 dB; the test is seeded).
    """
    table = score_id(env_id, 2000, 10_000, names=["kalman", "kalman_oracle"])
    analytic = riccati_abs_db(0.01, 1.0, 100)
    oracle, kalman = (table.stats(n) for n in ("kalman_oracle", "kalman"))
    assert oracle.abs_db == pytest.approx(analytic, abs=0.08)
    if env_id == "obsgym/CanonicalEstimate-v0":  # the nominal model is the true one
        np.testing.assert_allclose(
            table.row("kalman").ratios, table.row("kalman_oracle").ratios, rtol=1e-9
        )
    else:  # the nominal filter ignores the rotation of H
        assert kalman.abs_db > oracle.abs_db + 1.0


def test_other_points_of_the_papers_grid_and_horizons() -> None:
    """``plant=canonical_plant(q2, r2)`` and ``horizon=`` move the reference as the recursion."""
    plant = canonical_plant(q2=1e-3, r2=0.1)  # 1/r^2 = 10 dB, nu = -20 dB
    env = gym.make("obsgym/CanonicalEstimate-v0", plant=plant, horizon=50)
    sc = env.unwrapped.scenario
    ep = sc.generate(np.random.default_rng(0), n_episodes=1)
    mse = env.unwrapped.problem.references(ep).mse[0]
    assert mse.shape == (50,)
    assert 10 * np.log10(mse.mean() / 2) == pytest.approx(riccati_abs_db(1e-3, 0.1, 50), abs=1e-9)


def test_the_rotation_prior() -> None:
    sc = presets.scenario("canonical_rotated")
    mod = sc.models(np.array([[10.0]]))
    a = np.deg2rad(10.0)
    np.testing.assert_allclose(mod.C[0], [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    np.testing.assert_allclose(mod.A[0], sc.plant.A)
    f_prior = RotationPrior(angle_deg=(10.0, 10.0), matrix="A")
    f = dataclasses.replace(sc, prior=f_prior, horizon=20).models(np.array([[10.0]]))
    np.testing.assert_allclose(
        np.sort(np.abs(np.linalg.eigvals(f.A[0]))), [0.686, 1.457], atol=1e-3
    )
    with pytest.raises(ValueError, match="matrix must be 'A' or 'C'"):
        RotationPrior(matrix="B")
    with pytest.raises(ValueError, match="q2 must be"):
        canonical_plant(q2=0.0)
