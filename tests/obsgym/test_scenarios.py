"""Scenarios: episode generation against a plain recursion, presets, determinism."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from obsgym import UnknownNameError, presets
from obsgym.excitation import GaussianInput
from obsgym.noise import (
    GaussianNoise,
    MixedNoise,
    SinusoidNoise,
    StepNoise,
    UniformNoise,
    noise_covariance_sqrt,
)
from obsgym.plants import Plant
from obsgym.scenarios import Scenario, simulate


def test_every_preset_generates_consistent_episodes() -> None:
    for name in presets.scenario_names():
        sc = presets.scenario(name)
        ep = sc.generate(np.random.default_rng(0), n_episodes=3)
        T, (n, m, p) = sc.horizon, (sc.plant.n, sc.plant.m, sc.plant.p)
        assert ep.x.shape == (3, T, n) and ep.u.shape == (3, T, m) and ep.y.shape == (3, T, p)
        assert ep.mask.dtype == bool and ep.outliers.dtype == bool
        assert np.all(ep.y[~ep.mask] == 0.0) and not np.any(ep.outliers & ~ep.mask)
        assert np.isfinite(ep.x).all() and np.isfinite(ep.y).all()


def test_generation_matches_the_plain_recursion() -> None:
    sc = presets.scenario("gps_wheel")
    plant = sc.plant
    ep = sc.generate(np.random.default_rng(4), n_episodes=2)
    for i in range(2):
        for k in range(sc.horizon - 1):
            x_next = plant.A @ ep.x[i, k] + plant.B @ ep.u[i, k] + plant.G @ ep.w[i, k]
            np.testing.assert_allclose(ep.x[i, k + 1], x_next, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(
            ep.y_clean[i], np.where(ep.mask[i], ep.x[i] @ plant.C.T + ep.v[i] @ plant.D.T, 0.0)
        )


def test_a_feedback_plant_enters_as_its_closed_loop_driven_by_r() -> None:
    open_loop = presets.plant("cartpole")  # unstable A, LQR feedback F: u = r - F x
    sc = presets.scenario("cartpole")
    plant = sc.plant
    assert open_loop.F is not None and plant.F is None
    assert plant.name == "cartpole_closed_loop"
    np.testing.assert_allclose(plant.A, open_loop.A - open_loop.B @ open_loop.F, atol=1e-15)
    np.testing.assert_array_equal(plant.B, open_loop.B)
    assert plant.spectral_radius(closed_loop=False) < 1.0 < open_loop.spectral_radius(False)
    # Any scenario built with the feedback plant (e.g. gym.make(..., plant="cartpole")).
    assert Scenario(plant=open_loop).plant.F is None
    import gymnasium as gym

    import obsgym  # noqa: F401

    env = gym.make("obsgym/LTIGain-v0", plant="cartpole")
    assert env.unwrapped.scenario.plant.name == "cartpole_closed_loop"  # type: ignore[attr-defined]
    env.close()
    ep = sc.generate(np.random.default_rng(4), n_episodes=2)
    # The same states as the physical loop u = r - F x, with ep.u = r the known input.
    x, u_applied = simulate(open_loop, ep.x[:, 0], ep.u, ep.w)
    np.testing.assert_allclose(ep.x, x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(u_applied, ep.u - ep.x @ open_loop.F.T, atol=1e-12)
    for i in range(2):
        for k in range(sc.horizon - 1):
            x_next = plant.A @ ep.x[i, k] + plant.B @ ep.u[i, k] + plant.G @ ep.w[i, k]
            np.testing.assert_allclose(ep.x[i, k + 1], x_next, rtol=1e-9, atol=1e-12)


def test_the_known_input_does_not_leak_the_state() -> None:
    # What the estimator is given must carry no information about the reference
    # Kalman filter's error beyond y. The feedback applies F x[k] = F x_hat[k|k] +
    # F e[k]; with u[k] given, z[k] = u[k] + F x_hat[k|k] is computable by the
    # estimator. Given the applied u = r - F x, z = r - F e exposes the error
    # (strongly, with the small reference of std 0.01 used here); given r (the closed
    # loop), z = r + F x_hat is uncorrelated with e (e is orthogonal to x_hat and r).
    # One sample (k = 60) per episode, 3000 independent episodes: the sample
    # correlation has standard error 1 / sqrt(3000) = 0.018 under independence; the
    # tolerance is 4 of them.
    from baselines.kalman_filters import KalmanFilter

    sc = presets.scenario("cartpole", horizon=61, excitation=GaussianInput(std=0.01))
    ep = sc.generate(np.random.default_rng(7), n_episodes=3000)
    open_loop = presets.plant("cartpole")
    F = open_loop.F[0]
    k, tol = 60, 4.0 / np.sqrt(3000)

    def error_correlation(plant: Plant, u: np.ndarray) -> float:
        kf = KalmanFilter(
            plant.A,
            plant.B,
            plant.C,
            plant.Q,
            plant.measurement_cov,
            G=plant.G,
            x0=plant.x0_mean,
            P0=plant.P0,
        )
        x_hat = kf.filter(ep.y, u, ep.mask)
        z = u[:, k, 0] + x_hat[:, k] @ F
        return float(np.corrcoef((ep.x[:, k] - x_hat[:, k]) @ F, z)[0, 1])

    assert abs(error_correlation(sc.plant, ep.u)) < tol
    # The leak this rules out: the applied u = r - F x with the open-loop model.
    u_applied = ep.u - ep.x @ open_loop.F.T
    assert error_correlation(open_loop, u_applied) < -0.5


def test_noise_is_scaled_by_the_covariance_square_roots() -> None:
    sc = presets.scenario("gps_wheel")
    ep = sc.generate(np.random.default_rng(0), n_episodes=200)
    # Gaussian, 40,000 samples per channel: sample variance within 3% (about 4 sigma).
    np.testing.assert_allclose(np.var(ep.w, axis=(0, 1)), np.diag(sc.plant.Q), rtol=0.03)
    np.testing.assert_allclose(np.var(ep.v, axis=(0, 1)), np.diag(sc.plant.R), rtol=0.03)
    np.testing.assert_allclose(noise_covariance_sqrt(sc.plant.Q) ** 2, sc.plant.Q, atol=1e-15)


def test_generate_each_equals_generate_per_generator() -> None:
    sc = presets.scenario("outlier")  # random start, outliers: every random part
    batch = sc.generate_each([np.random.default_rng(s) for s in (1, 2, 3)])
    for i, s in enumerate((1, 2, 3)):
        one = sc.generate(np.random.default_rng(s), n_episodes=1)
        for field in ("x", "u", "y", "mask", "outliers", "w", "v", "start"):
            np.testing.assert_allclose(
                getattr(batch, field)[i], getattr(one, field)[0], rtol=1e-12, err_msg=field
            )


def test_same_generator_state_same_episodes() -> None:
    sc = presets.scenario("multirate")
    a = sc.generate(np.random.default_rng(9), 2)
    b = sc.generate(np.random.default_rng(9), 2)
    assert a.x.tobytes() == b.x.tobytes() and a.y.tobytes() == b.y.tobytes()


def test_outlier_scenario_has_its_scheduled_outliers() -> None:
    sc = presets.scenario("outlier")
    ep = sc.generate(np.random.default_rng(0), n_episodes=20)
    t = ep.start[:, None] + np.arange(sc.horizon)
    # Sensor 2: +-80 every 30 steps (absolute time), replacing the sample; a
    # random (1%, magnitude <= 50) replacement may land on the same sample.
    sched2 = t % 30 == 0
    assert np.all(ep.outliers[..., 1][sched2])
    values = np.abs(ep.y[..., 1][sched2])
    assert np.mean(values == 80.0) > 0.95 and np.all((values == 80.0) | (values <= 50.0))
    assert 0 < ep.outliers.mean() < 0.1


def test_mixed_noise_has_unit_power_and_mixes() -> None:
    noise = MixedNoise(models=(UniformNoise(), SinusoidNoise(frequency=0.5), StepNoise()))
    x = noise.sample(np.random.default_rng(0), (300, 200, 2))
    assert np.mean(x**2) == pytest.approx(1.0, abs=0.05)
    assert np.max(np.abs(x)) <= np.sqrt(3.0) + 1e-12
    with pytest.raises(ValueError, match="models must be"):
        MixedNoise(models=())
    assert "uniform" in noise.describe()


def _scaled_error_peak(plant) -> float:
    """Peak frequency of the Kalman error system driven by unit-power w and v, by brute force.

    ``e+ = (A - L C) e + G sqrt(Q) w - L D sqrt(R) v``: the largest singular value of
    its frequency response on a grid of 20,001 points of ``[0, pi]``, refined by a
    bounded scalar search on the bracket around the grid maximum (no obsgym or
    baselines code apart from the Kalman gain, which other tests check).
    """
    from scipy.linalg import sqrtm
    from scipy.optimize import minimize_scalar

    from baselines.kalman_designs import kalman_steady_state

    L = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G).L
    A_e = plant.A - L @ plant.C
    B_e = np.hstack([plant.G @ np.real(sqrtm(plant.Q)), -L @ plant.D @ np.real(sqrtm(plant.R))])
    eye = np.eye(plant.n)

    def gain(omega: float) -> float:
        return float(np.linalg.norm(np.linalg.solve(np.exp(1j * omega) * eye - A_e, B_e), 2))

    grid = np.linspace(0.0, np.pi, 20001)
    k = int(np.argmax([gain(w) for w in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    best = minimize_scalar(lambda w: -gain(w), bounds=(lo, hi), method="bounded")
    omega = float(best.x) if -best.fun >= gain(grid[k]) else float(grid[k])
    return float(np.clip(omega, 1e-3, np.pi))


def test_robust_sinusoid_sits_at_the_scaled_kalman_error_peak() -> None:
    sc = presets.scenario("robust")
    expected = _scaled_error_peak(sc.plant)
    for model in (sc.process_noise, sc.measurement_noise):
        sin = next(m for m in model.models if isinstance(m, SinusoidNoise))
        # On mass_spring_damper the peak is at DC: the clip (1e-3 rad/sample) is the answer.
        assert sin.frequency == pytest.approx(expected, abs=1e-6)
        assert sin.frequency == pytest.approx(1e-3)


def test_peak_frequency_uses_the_scaled_disturbance_model() -> None:
    # Two modes: a slow real one (0.9) carrying a large G but a tiny Q, and a lightly
    # damped one at 1 rad/sample carrying a tiny G but a large Q. The unscaled model
    # [G, 0], [0, D] peaks at DC; the noise that is actually drawn,
    # G sqrt(Q) w, peaks at the resonance.
    rot = 0.97 * np.array([[np.cos(1.0), -np.sin(1.0)], [np.sin(1.0), np.cos(1.0)]])
    A = np.zeros((3, 3))
    A[0, 0], A[1:, 1:] = 0.9, rot
    G, Q = np.diag([1.0, 0.01, 0.01]), np.diag([1e-4, 1e2, 1e2])
    plant = Plant.from_arrays(A, None, [[1.0, 1.0, 0.0]], Q=Q, R=[[1.0]], G=G)
    omega = presets._kalman_peak_frequency(plant)
    assert omega == pytest.approx(_scaled_error_peak(plant), abs=1e-4)
    assert omega == pytest.approx(1.0, abs=0.02)


def test_legacy_robust_ids_are_gone() -> None:
    """Robust*-v0 drew the same episodes as v1: removed before the first release."""
    import gymnasium as gym

    for kind in ("Estimate", "Gain"):
        assert f"obsgym/Robust{kind}-v1" in gym.registry
        assert f"obsgym/Robust{kind}-v0" not in gym.registry


def test_simulate_is_linear() -> None:
    plant = presets.scenario("lti").plant
    rng = np.random.default_rng(0)
    x0, r, w = (
        rng.standard_normal((2, 2)),
        rng.standard_normal((2, 10, 1)),
        rng.standard_normal((2, 10, 2)),
    )
    x1, _ = simulate(plant, x0, r, w)
    x2, _ = simulate(plant, 2 * x0, 2 * r, 2 * w)
    np.testing.assert_allclose(x2, 2 * x1)


def test_unknown_preset_and_bad_fields() -> None:
    with pytest.raises(UnknownNameError, match="closest: outlier"):
        presets.scenario("outlir")
    plant = presets.scenario("lti").plant
    with pytest.raises(TypeError, match="plant must be"):
        Scenario(plant="second_order")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="process_noise must be"):
        Scenario(plant=plant, process_noise="gaussian")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="horizon"):
        Scenario(plant=plant, horizon=0)
    with pytest.raises(ValueError, match="reference must be"):
        Scenario(plant=plant, reference="particle")


def test_scenarios_pickle_and_replace() -> None:
    sc = presets.scenario("multirate")
    clone = pickle.loads(pickle.dumps(sc))
    assert clone.sensing.periods == (2, 6) and clone.horizon == sc.horizon
    longer = sc.replace(horizon=480)
    assert longer.horizon == 480 and sc.horizon == 240
    assert presets.scenario("lti").gaussian and not presets.scenario("outlier").gaussian
    assert isinstance(presets.scenario("lti").process_noise, GaussianNoise)
