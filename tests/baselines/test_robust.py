"""Outlier-robust Kalman filter: chi-square gating and Huber IRLS."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.kalman_designs import kalman_steady_state
from baselines.kalman_filters import KalmanFilter
from baselines.metrics import episode_mse
from baselines.protocol import Estimator
from baselines.robust import RobustKalmanFilter

_T = np.array([[1.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
_A0 = np.array([[0.92, 0.1, 0.2], [0.0, 0.90, -0.25], [0.0, 0.0, 0.95]])
A = np.linalg.solve(_T, _A0 @ _T)
B = np.array([[2.0], [1.0], [1.0]])
C = np.array([[1.0, -0.5, 0.0], [0.0, 1.0, 1.0]])
Q = np.array([[0.2**2]])
R = 0.05**2 * np.eye(2)
N, T = 200, 80
#: Stationary prior: x[0] ~ N(0, P_SS) and the filters start from (0, P_SS). Robust
#: updates need a consistent prior (see baselines.robust): with P0 = I an early outlier
#: is indistinguishable from the initial uncertainty.
P_SS = kalman_steady_state(A, C, Q, R, B).P_prior


def _data(seed: int, outlier_rate: float, outlier_size: float = 5.0):
    """Gaussian episodes of the IEEE Access plant; outliers of +-outlier_size (100 sigma)."""
    rng = np.random.default_rng(seed)
    x = rng.multivariate_normal(np.zeros(3), P_SS, size=N)
    us = rng.normal(size=(N, T, 1))
    xs, ys = np.empty((N, T, 3)), np.empty((N, T, 2))
    for k in range(T):
        xs[:, k] = x
        ys[:, k] = x @ C.T + 0.05 * rng.normal(size=(N, 2))
        x = x @ A.T + us[:, k] @ B.T + 0.2 * rng.normal(size=(N, 1)) @ B.T
    hits = rng.random(size=(N, T, 2)) < outlier_rate
    signs = rng.choice([-1.0, 1.0], size=(N, T, 2))
    return xs, ys + hits * signs * outlier_size, us


def _mse(estimator, xs, ys, us) -> float:
    return float(np.mean(episode_mse(xs, estimator.filter(ys, us), burn_in=5)))


def _filters(**kwargs):
    args = (A, B, C, Q, R, B)
    return KalmanFilter(*args, P0=P_SS), RobustKalmanFilter(*args, P0=P_SS, **kwargs)


METHODS = [{"method": "huber"}, {"method": "chi2"}, {"method": "chi2", "gating": "vector"}]
IDS = ["huber", "chi2-channel", "chi2-vector"]


@pytest.mark.parametrize(
    ("kwargs", "max_vs_clean", "min_gain"),
    # Stated tolerances (5 % of the samples of each channel hit by +-100 sigma outliers;
    # the plain Kalman filter is then about 500 times worse than without outliers):
    # - Huber bounds each outlier's pull (by about c P C^T R^-1/2, large on this plant
    #   where the sensors are far more precise than the prediction): at least 3x better
    #   than the Kalman filter;
    # - channel gating removes them: within 2.5x the outlier-free Kalman MSE;
    # - vector gating also drops the good channel of a hit step: within 20x.
    [(METHODS[0], 200.0, 3.0), (METHODS[1], 2.5, 100.0), (METHODS[2], 20.0, 20.0)],
    ids=IDS,
)
def test_outliers_hurt_kalman_far_more_than_robust(kwargs, max_vs_clean, min_gain):
    xs, ys, us = _data(0, outlier_rate=0.05)
    _, ys_clean, _ = _data(0, outlier_rate=0.0)
    kf, rkf = _filters(**kwargs)
    mse_kf, mse_rob = _mse(kf, xs, ys, us), _mse(rkf, xs, ys, us)
    mse_clean = _mse(kf, xs, ys_clean, us)
    assert mse_kf > 300 * mse_clean  # the outliers do hurt the Kalman filter
    assert mse_rob < max_vs_clean * mse_clean, (mse_rob, mse_clean)
    assert mse_kf > min_gain * mse_rob, (mse_kf, mse_rob)


@pytest.mark.parametrize(
    ("kwargs", "tolerance"),
    # Stated tolerances without outliers: Huber (c = 1.345) at most 5 % worse than the
    # Kalman filter; gating at probability 0.9999 at most 50 % (channel) and 30 % (vector)
    # worse: each false rejection of a large, genuine innovation is costly on this plant.
    [(METHODS[0], 0.05), (METHODS[1], 0.5), (METHODS[2], 0.3)],
    ids=IDS,
)
def test_without_outliers_close_to_kalman(kwargs, tolerance):
    xs, ys, us = _data(1, outlier_rate=0.0)
    kf, rkf = _filters(**kwargs)
    mse_kf, mse_rob = _mse(kf, xs, ys, us), _mse(rkf, xs, ys, us)
    assert mse_rob <= (1 + tolerance) * mse_kf, (mse_rob, mse_kf)


@pytest.mark.parametrize("method", ["huber", "chi2"])
def test_huge_threshold_is_the_kalman_filter(method):
    _, ys, us = _data(2, outlier_rate=0.02)
    masks = np.random.default_rng(3).random(size=(N, T, 2)) < 0.7
    kf, rkf = _filters(method=method, threshold=1e12)
    np.testing.assert_allclose(
        rkf.filter(ys, us, masks), kf.filter(ys, us, masks), rtol=1e-9, atol=1e-9
    )


@pytest.mark.parametrize("kwargs", METHODS, ids=IDS)
def test_batch_filter_equals_step_loop(kwargs):
    _, ys, us = _data(4, outlier_rate=0.1)
    masks = np.random.default_rng(5).random(size=(N, T, 2)) < 0.7
    _, rkf = _filters(**kwargs)
    res = rkf.filter(ys[:3], us[:3], masks[:3], return_covariances=True)
    for i in range(3):
        rkf.reset()
        for k in range(T):
            np.testing.assert_allclose(rkf.P, res.P_prior[i, k], rtol=1e-10, atol=1e-14)
            x_post = rkf.step(ys[i, k], us[i, k], masks[i, k])
            np.testing.assert_allclose(x_post, res.x_post[i, k], rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(rkf.P_post, res.P_post[i, k], rtol=1e-10, atol=1e-14)
    single = rkf.filter(ys[0], us[0], masks[0])
    np.testing.assert_allclose(single, res.x_post[0], rtol=1e-12, atol=1e-14)


def test_gated_channel_is_treated_as_missing():
    rkf = RobustKalmanFilter(A, B, C, Q, R, B, method="chi2")
    ref = KalmanFilter(A, B, C, Q, R, B)
    x = rkf.step([100.0, 0.0], [0.0])
    x_ref = ref.step([0.0, 0.0], [0.0], mask=[False, True])
    np.testing.assert_allclose(x, x_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(rkf.P_post, ref.P_post, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(rkf.weights, [0.0, 1.0])
    assert np.all(rkf.K[:, 0] == 0.0)


def test_huber_downweights_only_the_outlier():
    rkf = RobustKalmanFilter(A, B, C, Q, R, B, method="huber", P0=0.01 * np.eye(3))
    rkf.step([10.0, 0.0], [0.0])
    assert rkf.weights[0] < 0.05 and rkf.weights[1] > 0.99
    # covariance uses the reweighted R: the outlying channel barely shrinks P
    ref = KalmanFilter(A, B, C, Q, R, B, P0=0.01 * np.eye(3))
    ref.step([0.0, 0.0], [0.0])
    assert np.trace(rkf.P_post) > np.trace(ref.P_post)


def test_protocol_and_missing_sample():
    rkf = RobustKalmanFilter(A, B, C, Q, R, B)
    assert isinstance(rkf, Estimator) and rkf.form == "filter"
    x = rkf.step(None, [0.0])
    np.testing.assert_array_equal(x, np.zeros(3))
    np.testing.assert_array_equal(rkf.weights, [0.0, 0.0])


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"method": "median"}, ValueError, r"method must be one of 'huber', 'chi2'; got 'median'"),
        ({"gating": "both"}, ValueError, r"gating must be one of 'channel', 'vector'"),
        ({"threshold": -1.0}, ValueError, r"threshold must be a finite real number > 0"),
        ({"max_iter": 0}, ValueError, r"max_iter must be an integer >= 1"),
    ],
)
def test_argument_validation(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        RobustKalmanFilter(A, B, C, Q, R, B, **kwargs)
