"""Scenarios: episode generation against a plain recursion, presets, determinism."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from obsgym import UnknownNameError, scenarios
from obsgym.noise import (
    GaussianNoise,
    SinusoidNoise,
    StepNoise,
    UniformNoise,
    noise_covariance_sqrt,
)
from obsgym.scenarios import MixedNoise, Scenario, simulate


def test_every_preset_generates_consistent_episodes() -> None:
    for name in scenarios.names():
        sc = scenarios.get(name)
        ep = sc.generate(np.random.default_rng(0), n_episodes=3)
        T, (n, m, p) = sc.horizon, (sc.plant.n, sc.plant.m, sc.plant.p)
        assert ep.x.shape == (3, T, n) and ep.u.shape == (3, T, m) and ep.y.shape == (3, T, p)
        assert ep.mask.dtype == bool and ep.outliers.dtype == bool
        assert np.all(ep.y[~ep.mask] == 0.0) and not np.any(ep.outliers & ~ep.mask)
        assert np.isfinite(ep.x).all() and np.isfinite(ep.y).all()


def test_generation_matches_the_plain_recursion() -> None:
    sc = scenarios.get("cartpole")  # has a feedback F: u = r - F x
    plant = sc.plant
    rng = np.random.default_rng(4)
    ep = sc.generate(rng, n_episodes=2)
    for i in range(2):
        for k in range(sc.horizon - 1):
            x_next = plant.A @ ep.x[i, k] + plant.B @ ep.u[i, k] + plant.G @ ep.w[i, k]
            np.testing.assert_allclose(ep.x[i, k + 1], x_next, rtol=1e-9, atol=1e-12)
        r = ep.u[i] + ep.x[i] @ plant.F.T
        np.testing.assert_allclose(ep.u[i], r - ep.x[i] @ plant.F.T)
        np.testing.assert_allclose(
            ep.y_clean[i], np.where(ep.mask[i], ep.x[i] @ plant.C.T + ep.v[i] @ plant.D.T, 0.0)
        )


def test_noise_is_scaled_by_the_covariance_square_roots() -> None:
    sc = scenarios.get("gps_wheel")
    ep = sc.generate(np.random.default_rng(0), n_episodes=200)
    # Gaussian, 40,000 samples per channel: sample variance within 3% (about 4 sigma).
    np.testing.assert_allclose(np.var(ep.w, axis=(0, 1)), np.diag(sc.plant.Q), rtol=0.03)
    np.testing.assert_allclose(np.var(ep.v, axis=(0, 1)), np.diag(sc.plant.R), rtol=0.03)
    np.testing.assert_allclose(noise_covariance_sqrt(sc.plant.Q) ** 2, sc.plant.Q, atol=1e-15)


def test_generate_each_equals_generate_per_generator() -> None:
    sc = scenarios.get("outlier")  # random start, outliers: every random part
    batch = sc.generate_each([np.random.default_rng(s) for s in (1, 2, 3)])
    for i, s in enumerate((1, 2, 3)):
        one = sc.generate(np.random.default_rng(s), n_episodes=1)
        for field in ("x", "u", "y", "mask", "outliers", "w", "v", "start"):
            np.testing.assert_allclose(
                getattr(batch, field)[i], getattr(one, field)[0], rtol=1e-12, err_msg=field
            )


def test_same_generator_state_same_episodes() -> None:
    sc = scenarios.get("multirate")
    a = sc.generate(np.random.default_rng(9), 2)
    b = sc.generate(np.random.default_rng(9), 2)
    assert a.x.tobytes() == b.x.tobytes() and a.y.tobytes() == b.y.tobytes()


def test_outlier_scenario_has_its_scheduled_outliers() -> None:
    sc = scenarios.get("outlier")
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


def test_robust_sinusoid_sits_at_the_kalman_error_peak() -> None:
    from baselines.hinf import hinf_norm
    from baselines.kalman import kalman_steady_state

    sc = scenarios.get("robust")
    plant = sc.plant
    sin = next(m for m in sc.process_noise.models if isinstance(m, SinusoidNoise))
    L = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G).L
    A_e = plant.A - L @ plant.C
    B_e = np.hstack([plant.G, -L @ plant.D])
    z = np.exp(1j * sin.frequency)
    gain_at = np.linalg.norm(np.linalg.solve(z * np.eye(plant.n) - A_e, B_e), 2)
    assert gain_at == pytest.approx(hinf_norm(A_e, B_e, np.eye(plant.n)), rel=1e-3)


def test_simulate_is_linear() -> None:
    plant = scenarios.get("lti").plant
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
        scenarios.get("outlir")
    plant = scenarios.get("lti").plant
    with pytest.raises(TypeError, match="plant must be"):
        Scenario(plant="second_order")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="process_noise must be"):
        Scenario(plant=plant, process_noise="gaussian")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="horizon"):
        Scenario(plant=plant, horizon=0)
    with pytest.raises(ValueError, match="reference must be"):
        Scenario(plant=plant, reference="particle")


def test_scenarios_pickle_and_replace() -> None:
    sc = scenarios.get("multirate")
    clone = pickle.loads(pickle.dumps(sc))
    assert clone.sensing.periods == (2, 6) and clone.horizon == sc.horizon
    longer = sc.replace(horizon=480)
    assert longer.horizon == 480 and sc.horizon == 240
    assert scenarios.get("lti").gaussian and not scenarios.get("outlier").gaussian
    assert isinstance(scenarios.get("lti").process_noise, GaussianNoise)
