"""Baselines for uncertain models: MMAE, the adaptive, tuned and window estimators."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.adaptive import AdaptiveKalmanFilter
from baselines.bank import LinearModels, bank_filter
from baselines.kalman_filters import KalmanFilter
from baselines.mmae import MultipleModelFilter
from baselines.tuned import fit_kalman
from baselines.window import fit_window_ls, window_features
from obsgym import presets, uncertain
from obsgym.envs._core import make_problem
from obsgym.reference import available_estimators
from obsgym.uncertain import SpringDamperPrior


def _episodes(name: str, n: int, horizon: int = 100, seed: int = 0, **changes):
    sc = presets.scenario(name, horizon=horizon, **changes)
    return sc, sc.generate(np.random.default_rng(seed), n_episodes=n)


def _db(ep, refs, x_hat) -> float:
    ratio = ((ep.x - x_hat) ** 2).sum(axis=(1, 2)) / refs.mse.sum(axis=1)
    return float(10 * np.log10(ratio.mean()))


def test_mmae_with_a_one_point_grid_is_the_kalman_filter_of_that_point() -> None:
    sc, ep = _episodes("mismatch", 3)
    theta = np.array([[3.0, 0.3]])
    models = sc.models(theta)
    pl = sc.plant
    kf = KalmanFilter(
        models.A[0], models.B[0], models.C[0], models.Q[0], models.R[0], x0=pl.x0_mean, P0=pl.P0
    )
    bank = MultipleModelFilter(models, pl.x0_mean, pl.P0, switch_probability=1e-3)
    expected = kf.filter(ep.y, ep.u, ep.mask)
    np.testing.assert_allclose(bank.filter(ep.y, ep.u, ep.mask), expected, rtol=1e-10, atol=1e-12)
    bank.reset()
    steps = np.array([bank.step(ep.y[0, k], ep.u[0, k], ep.mask[0, k]) for k in range(100)])
    np.testing.assert_allclose(steps, expected[0], rtol=1e-10, atol=1e-12)


def test_mmae_covariance_of_a_one_point_grid_is_the_kalman_filters_riccati_p() -> None:
    sc, ep = _episodes("mismatch", 3, horizon=60)
    models = sc.models(np.array([[3.0, 0.3]]))
    pl = sc.plant
    kf = KalmanFilter(
        models.A[0], models.B[0], models.C[0], models.Q[0], models.R[0], x0=pl.x0_mean, P0=pl.P0
    )
    bank = MultipleModelFilter(models, pl.x0_mean, pl.P0, switch_probability=1e-3)
    x_kf, P_kf = kf.filter(ep.y, ep.u, ep.mask, return_cov=True)
    x_hat, P = bank.filter(ep.y, ep.u, ep.mask, return_cov=True)
    np.testing.assert_allclose(x_hat, x_kf, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(P, P_kf, rtol=1e-10, atol=1e-12)


def test_mmae_covariance_is_the_mixture_of_its_floored_weights() -> None:
    """x_hat = sum_j w_j x_j, P = sum_j w_j (P_j + (x_j - x_hat)(x_j - x_hat)^T), w reported.

    The components are each model's own KalmanFilter; asked together or apart, the
    outputs are the same bit for bit.
    """
    sc, ep = _episodes("noise_shift", 4, horizon=30)
    pl = sc.plant
    models = sc.models(sc.prior.grid(2))
    bank = MultipleModelFilter(models, pl.x0_mean, pl.P0, switch_probability=0.05)
    x_hat, P, w = bank.filter(ep.y, ep.u, ep.mask, return_cov=True, return_weights=True)
    assert np.array_equal(x_hat, bank.filter(ep.y, ep.u, ep.mask))
    assert np.array_equal(w, bank.filter(ep.y, ep.u, ep.mask, return_weights=True)[1])
    assert np.array_equal(P, bank.filter(ep.y, ep.u, ep.mask, return_cov=True)[1])
    assert w.min() >= 0.05 / 4 - 1e-15
    mean, second = np.zeros_like(x_hat), np.zeros_like(P)
    for j in range(models.size):
        kf = KalmanFilter(
            models.A[j],
            models.B[j],
            models.C[j],
            models.Q[j],
            models.R[j],
            x0=pl.x0_mean,
            P0=pl.P0,
        )
        x_j, P_j = kf.filter(ep.y, ep.u, ep.mask, return_cov=True)
        d = x_j - x_hat
        mean += w[..., j, None] * x_j
        second += w[..., j, None, None] * (P_j + d[..., :, None] * d[..., None, :])
    np.testing.assert_allclose(x_hat, mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(P, second, rtol=1e-9, atol=1e-12)


def test_mmae_weights_concentrate_on_the_true_theta_over_long_episodes() -> None:
    grid = SpringDamperPrior().grid(3)  # 9 models
    true = grid[5]
    prior = SpringDamperPrior(stiffness=(true[0], true[0]), damping=(true[1], true[1]))
    sc, ep = _episodes("mismatch", 4, horizon=1500, prior=prior)
    pl = sc.plant
    bank = MultipleModelFilter(sc.models(grid), pl.x0_mean, pl.P0, switch_probability=1e-4)
    _, weights = bank.filter(ep.y, ep.u, ep.mask, return_weights=True)
    final = weights[:, -200:].mean(axis=1)  # (N, M)
    assert (np.argmax(final, axis=1) == 5).all()
    assert final[:, 5].mean() > 0.9 and final[:, 5].min() > 0.75, final[:, 5]


def test_mmae_step_equals_filter_and_respects_the_weight_floor() -> None:
    sc, ep = _episodes("noise_shift", 2, horizon=50)
    spec = available_estimators(sc)["mmae"]
    bank = spec.build(grid_size=3, switch_probability=0.01)
    batch, weights = bank.filter(ep.y, ep.u, ep.mask, return_weights=True)
    assert weights.min() >= 0.01 / 9 - 1e-15
    np.testing.assert_allclose(weights.sum(axis=-1), 1.0)
    bank.reset()
    steps = np.array([bank.step(ep.y[1, k], ep.u[1, k], ep.mask[1, k]) for k in range(50)])
    np.testing.assert_allclose(steps, batch[1], rtol=1e-9, atol=1e-12)


def test_mmae_and_adaptive_beat_the_nominal_kalman_filter_on_noise_shift() -> None:
    """Fixed seeds, 300 episodes: differences of several standard errors."""
    sc, ep = _episodes("noise_shift", 300, horizon=200, seed=1)
    refs = make_problem(sc).references(ep)
    specs = available_estimators(sc)
    db = {
        name: _db(ep, refs, specs[name].build().filter(ep.y, ep.u, ep.mask))
        for name in ("kalman", "mmae", "kalman_adaptive")
    }
    assert db["mmae"] < db["kalman"] - 1.0, db
    assert db["kalman_adaptive"] < db["kalman"] - 1.0, db


def test_adaptive_filter_step_equals_filter_and_learns_the_noise_ratio() -> None:
    sc, ep = _episodes("noise_shift", 1, horizon=80)
    pl = sc.plant
    f = AdaptiveKalmanFilter(pl.A, pl.B, pl.C, pl.Q, pl.measurement_cov, x0=pl.x0_mean, P0=pl.P0)
    batch = f.filter(ep.y, ep.u, ep.mask)
    steps = np.array([f.step(ep.y[0, k], ep.u[0, k], ep.mask[0, k]) for k in range(80)])
    np.testing.assert_allclose(steps, batch[0], rtol=1e-9, atol=1e-12)
    # Episodes with R 10 dB above and Q 10 dB below nominal: the ratio Q/R must fall.
    prior = uncertain.NoiseScalePrior(q_db=(-10.0, -10.0), r_db=(10.0, 10.0))
    _, ep2 = _episodes("noise_shift", 1, horizon=2000, prior=prior)
    f.reset()
    for k in range(2000):
        f.step(ep2.y[0, k], ep2.u[0, k], ep2.mask[0, k])
    alpha, beta = f.factors
    assert alpha / beta < 0.1, f.factors


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"forgetting": 0.0}, r"forgetting must be in \(0, 1\)"),
        ({"factor_min": 2.0}, r"factor_min <= 1 <= factor_max"),
        ({"ratio_rate": -1.0}, r"ratio_rate must be"),
    ],
)
def test_adaptive_filter_bad_input(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        AdaptiveKalmanFilter([[0.9]], [[1.0]], [[1.0]], [[0.1]], [[1.0]], **kwargs)


def test_mmae_bad_input() -> None:
    one = LinearModels(*(np.ones((1, 1, 1)) for _ in range(5)))
    with pytest.raises(ValueError, match=r"switch_probability must be"):
        MultipleModelFilter(one, switch_probability=1.5)
    with pytest.raises(TypeError, match=r"models must be a baselines.bank.LinearModels"):
        MultipleModelFilter("grid")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"prior_weights must be positive"):
        MultipleModelFilter(one, prior_weights=[0.0])


def test_window_ls_recovers_a_linear_estimator_and_step_equals_filter() -> None:
    _, ep = _episodes("random_plant_observable", 200, horizon=60)
    est = fit_window_ls(ep.x, ep.y, ep.u, ep.mask, window=8)
    batch = est.filter(ep.y, ep.u, ep.mask)
    steps = np.array([est.step(ep.y[0, k], ep.u[0, k], ep.mask[0, k]) for k in range(60)])
    np.testing.assert_allclose(steps, batch[0], rtol=1e-9, atol=1e-12)
    # Least squares: the in-sample error is below the zero estimate's and rises when any
    # coefficient is moved.
    mse = np.mean((ep.x - batch) ** 2)
    assert mse < np.mean(ep.x**2)
    for row in (0, 5, -1):
        moved = est.theta.copy()
        moved[row, 0] += 0.05
        x_moved = window_features(ep.y, ep.u, ep.mask, 8) @ moved
        assert np.mean((ep.x - x_moved) ** 2) > mse


def test_tuned_kalman_never_does_worse_than_its_start_on_training_data() -> None:
    sc, ep = _episodes("noise_shift", 60, horizon=100)
    pl = sc.plant

    def make(params):
        mod = sc.models(params[None])
        return mod.A[0], mod.B[0], mod.C[0], mod.Q[0], mod.R[0]

    fit = fit_kalman(
        make,
        np.zeros(2),
        ep.x,
        ep.y,
        ep.u,
        ep.mask,
        x0=pl.x0_mean,
        P0=pl.P0,
        max_evaluations=60,
        initial_step=3.0,
    )
    assert fit.train_mse <= fit.initial_mse
    assert fit.evaluations <= 61 + 2
    again = np.mean((ep.x - fit.filter.filter(ep.y, ep.u, ep.mask)) ** 2)
    assert again == pytest.approx(fit.train_mse, rel=1e-12)


def test_bank_filter_rejects_a_model_count_that_does_not_match_the_rows() -> None:
    one = LinearModels(*(np.ones((1, 1, 1)) for _ in range(5)))
    with pytest.raises(ValueError, match=r"models must hold one model per row \(2\); got 1"):
        bank_filter(
            one,
            np.zeros(1),
            np.eye(1),
            np.ones((2, 3, 1)),
            np.zeros((2, 3, 1)),
            np.ones((2, 3, 1), bool),
        )
