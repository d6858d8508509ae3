"""Kalman filters: oracles, python-control and filterpy cross-checks, Monte Carlo (section 3)."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter as FilterpyKF
from hypothesis import given, settings
from hypothesis import strategies as st

from baselines.errors import DimensionError, InfeasibleDesignError, NotDetectableError
from baselines.kalman_designs import (
    KalmanDesign,
    _active_update,
    kalman_steady_state,
    periodic_kalman,
)
from baselines.kalman_filters import (
    KalmanFilter,
    KalmanFilterResult,
    PeriodicKalmanFilter,
    SteadyStateKalmanFilter,
    masked_update,
)
from baselines.protocol import Estimator

# ----------------------------------------------------------------------------- plant data

DT = 0.1
GPS_A = np.array([[1.0, DT, DT**2 / 2], [0.0, 1.0, DT], [0.0, 0.0, 0.8]])
GPS_B = np.array([[0.0], [0.0], [1.0]])
GPS_C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
GPS_Q = np.diag([0.01, 0.1, 0.5])
GPS_R = np.diag([1.0, 0.1])
GPS_MASKS = np.array([[j % 10 == 0, True] for j in range(10)])  # GPS every 10, wheel every step

_T = np.array([[1.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
_A0 = np.array([[0.92, 0.1, 0.2], [0.0, 0.90, -0.25], [0.0, 0.0, 0.95]])
ACC_A = np.linalg.solve(_T, _A0 @ _T)
ACC_B = np.array([[2.0], [1.0], [1.0]])  # input and process noise (std 0.2)
ACC_C = np.array([[1.0, -0.5, 0.0], [0.0, 1.0, 1.0]])
ACC_Q = np.array([[0.2**2]])
ACC_R = 0.05**2 * np.eye(2)
ACC_MASKS = np.array([[j % 2 == 0, j % 6 == 0] for j in range(6)])


def simulate(A, B, C, G, Q, R, x0_cov, us, rng, N):
    """Gaussian data: x[0] ~ N(0, x0_cov), returns xs, ys of shapes (N, T, n), (N, T, p)."""
    T, n, p = us.shape[-2], A.shape[0], C.shape[0]
    us = np.broadcast_to(us, (N, T, B.shape[1]))
    x = rng.multivariate_normal(np.zeros(n), x0_cov, size=N)
    xs, ys = np.empty((N, T, n)), np.empty((N, T, p))
    Lq = np.linalg.cholesky(Q) if np.any(Q) else np.zeros_like(Q)
    Lr = np.linalg.cholesky(R)
    for k in range(T):
        xs[:, k] = x
        ys[:, k] = x @ C.T + rng.normal(size=(N, p)) @ Lr.T
        x = x @ A.T + us[:, k] @ B.T + rng.normal(size=(N, Q.shape[0])) @ Lq.T @ G.T
    return xs, ys


# ----------------------------------------------------------------------------- oracles


def test_scalar_steady_state_oracle():
    d = kalman_steady_state(0.9, 1.0, 0.1, 1.0)
    assert isinstance(d, KalmanDesign) and d.form == "filter"
    np.testing.assert_allclose(d.P_prior, [[0.2744135251]], atol=1e-10)
    np.testing.assert_allclose(d.L, [[0.1937928056]], atol=1e-10)
    np.testing.assert_allclose(d.K, d.P_prior / (d.P_prior + 1.0), atol=1e-14)
    np.testing.assert_allclose(d.P_post, (1 - d.K) * d.P_prior, atol=1e-14)
    assert d.mse == pytest.approx(float(d.P_post[0, 0]), abs=0)
    np.testing.assert_allclose(d.poles, 0.9 - d.L[0, 0], atol=1e-14)


def test_scalar_first_steps_from_P10():
    kf = KalmanFilter(0.9, 0.0, 1.0, 0.1, 1.0, P0=10.0)
    kf.update([0.0])
    assert 0.9 * kf.K[0, 0] == pytest.approx(0.8181818182, abs=1e-10)
    kf.predict()
    assert kf.P[0, 0] == pytest.approx(0.8363636364, abs=1e-10)
    assert kf.P_prior[0, 0] == kf.P[0, 0]


def test_design_is_frozen():
    d = kalman_steady_state(0.9, 1.0, 0.1, 1.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.K = np.zeros((1, 1))  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        d.P_prior[0, 0] = 1.0


def _random_plant(rng, n, p, q, radius):
    A = rng.normal(size=(n, n))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    C, G = rng.normal(size=(p, n)), rng.normal(size=(n, q))
    Mq, Mr = rng.normal(size=(q, q)), rng.normal(size=(p, p))
    Q, R = Mq @ Mq.T + 0.1 * np.eye(q), Mr @ Mr.T + 0.1 * np.eye(p)
    return A, C, G, 0.5 * (Q + Q.T), 0.5 * (R + R.T)


@pytest.mark.parametrize(("seed", "radius"), [(0, 0.8), (1, 0.95), (2, 1.3), (3, 2.0)])
def test_steady_state_matches_control_dlqe(seed, radius):
    rng = np.random.default_rng(seed)
    A, C, G, Q, R = _random_plant(rng, 4, 2, 3, radius)
    d = kalman_steady_state(A, C, Q, R, G)
    W = G @ Q @ G.T
    W = 0.5 * (W + W.T)  # dlqe checks the exact symmetry of G QN G^T, so pass G = I
    L, P, E = control.dlqe(A, np.eye(4), C, W, R)  # predictor-form L; P is the prior
    np.testing.assert_allclose(d.L, L, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(d.P_prior, P, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.sort_complex(d.poles), np.sort_complex(E), atol=1e-8)
    np.testing.assert_allclose(A @ d.K, d.L, atol=1e-12)
    np.testing.assert_allclose(d.P_post, (np.eye(4) - d.K @ C) @ d.P_prior, atol=1e-9)
    assert np.max(np.abs(d.poles)) < 1


# ----------------------------------------------------------------------------- errors


def test_not_detectable_raises():
    with pytest.raises(
        NotDetectableError, match=r"must be detectable for the steady-state Kalman filter.*\[2\]"
    ):
        kalman_steady_state(np.diag([0.5, 2.0]), [[1.0, 0.0]], np.eye(2), [[1.0]])


def test_not_stabilisable_raises():
    with pytest.raises(
        ValueError, match=r"\(A, G Q\^1/2\) must be stabilisable .*\|lambda\| >= 1 \[1\]"
    ):
        kalman_steady_state(np.diag([0.5, 1.0]), np.eye(2), np.diag([1.0, 0.0]), np.eye(2))
    with pytest.raises(ValueError, match=r"must be stabilisable for the periodic Kalman filter"):
        periodic_kalman(np.diag([0.5, 1.0]), np.eye(2), np.diag([1.0, 0.0]), np.eye(2), [[1, 1]])


def test_covariance_validation():
    with pytest.raises(ValueError, match=r"R must be positive definite; got smallest eigenvalue 0"):
        kalman_steady_state(0.9, 1.0, 0.1, 0.0)
    with pytest.raises(ValueError, match=r"Q must be positive semidefinite"):
        kalman_steady_state(0.9, 1.0, -0.1, 1.0)
    with pytest.raises(ValueError, match=r"R must be positive definite"):
        KalmanFilter(0.9, 0.0, 1.0, 0.1, [[0.0]])
    with pytest.raises(ValueError, match=r"P0 must be symmetric"):
        KalmanFilter(
            np.eye(2), np.zeros((2, 1)), np.eye(2), np.eye(2), np.eye(2), P0=[[1, 1], [0, 1]]
        )


def test_shape_validation():
    with pytest.raises(DimensionError, match=r"C must have shape"):
        kalman_steady_state(np.eye(2), [[1.0, 0.0, 0.0]], np.eye(2), [[1.0]])
    with pytest.raises(DimensionError, match=r"Q must have shape \(1, 1\)"):
        kalman_steady_state(np.eye(2) * 0.5, [[1.0, 0.0]], np.eye(2), [[1.0]], G=[[1.0], [0.0]])
    with pytest.raises(DimensionError, match=r"R must have shape \(2, 2\)"):
        kalman_steady_state(np.eye(2) * 0.5, np.eye(2), np.eye(2), [[1.0]])
    with pytest.raises(DimensionError, match=r"masks must have shape \('any', 2\)"):
        periodic_kalman(GPS_A, GPS_C, GPS_Q, GPS_R, np.ones((3, 3), dtype=bool))
    with pytest.raises(ValueError, match=r"masks must hold booleans"):
        periodic_kalman(GPS_A, GPS_C, GPS_Q, GPS_R, np.full((3, 2), 0.5))
    kf = KalmanFilter(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R)
    with pytest.raises(DimensionError, match=r"masks must have shape"):
        kf.filter(np.zeros((2, 5, 2)), masks=np.ones((5, 3), dtype=bool))


def test_periodic_not_converging_raises():
    with pytest.raises(
        InfeasibleDesignError,
        match=r"periodic Riccati recursion must converge.*max_iter = 2.*likely not detectable",
    ) as info:
        periodic_kalman(GPS_A, GPS_C, GPS_Q, GPS_R, GPS_MASKS, max_iter=2)
    assert info.value.status == "max_iter"
    assert isinstance(info.value, RuntimeError)


def test_periodic_not_detectable_raises():
    masks = np.array([[False, True]])  # wheel speed only: the position is never seen
    with pytest.raises(
        NotDetectableError, match=r"must be detectable over the sampling period.*\[1\]"
    ):
        periodic_kalman(GPS_A, GPS_C, GPS_Q, GPS_R, masks)


# ----------------------------------------------------------------------------- time-varying filter


def test_time_varying_filter_converges_to_steady_state():
    rng = np.random.default_rng(4)
    A, C, G, Q, R = _random_plant(rng, 3, 2, 2, 1.1)
    d = kalman_steady_state(A, C, Q, R, G)
    kf = KalmanFilter(A, np.zeros((3, 1)), C, Q, R, G, P0=10 * np.eye(3))
    res = kf.filter(np.zeros((200, 2)), return_covariances=True)
    assert isinstance(res, KalmanFilterResult)
    np.testing.assert_allclose(res.P_prior[-1], d.P_prior, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.P_post[-1], d.P_post, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(res.mse[-1], d.mse, rtol=1e-9)
    kf.reset()
    for _ in range(200):
        kf.step(np.zeros(2))
    np.testing.assert_allclose(kf.K, d.K, rtol=1e-8, atol=1e-12)


def test_masked_solve_equals_active_block_formula():
    rng = np.random.default_rng(8)
    n, p, N = 4, 3, 64
    C = rng.normal(size=(p, n))
    Mr = rng.normal(size=(p, p))
    R = Mr @ Mr.T + 0.2 * np.eye(p)  # correlated channels
    Ms = rng.normal(size=(N, n, n))
    P = Ms @ np.swapaxes(Ms, 1, 2) + 0.1 * np.eye(n)
    masks = rng.random(size=(N, p)) < 0.5
    K_b, P_b = masked_update(P, C, R, masks)
    for i in range(N):
        K_a, P_a = _active_update(P[i], C, R, masks[i])
        np.testing.assert_allclose(K_b[i], K_a, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(P_b[i], P_a, rtol=1e-10, atol=1e-12)
        assert np.all(K_b[i][:, ~masks[i]] == 0.0) and np.all(K_a[:, ~masks[i]] == 0.0)
        if not masks[i].any():
            np.testing.assert_array_equal(P_a, P[i])


def _filterpy_run(A, B, C, Q_proc, R, x0, P0, ys, us, masks):
    fp = FilterpyKF(dim_x=A.shape[0], dim_z=C.shape[0], dim_u=B.shape[1])
    fp.F, fp.B, fp.H, fp.Q, fp.R = A, B, C, Q_proc, R
    fp.x, fp.P = x0.reshape(-1, 1).copy(), P0.copy()
    out = np.empty((ys.shape[0], A.shape[0]))
    for k in range(ys.shape[0]):
        active = np.flatnonzero(masks[k])
        if active.size == 0:
            fp.update(None)
        elif active.size == C.shape[0]:
            fp.update(ys[k])
        else:
            fp.update(ys[k, active].reshape(-1, 1), R=R[np.ix_(active, active)], H=C[active])
        out[k] = fp.x.ravel()
        fp.predict(u=us[k].reshape(-1, 1))
    return out


@pytest.mark.parametrize("shared_masks", [True, False])
def test_batch_filter_equals_loop_and_filterpy(shared_masks):
    rng = np.random.default_rng(9)
    N, T = 5, 60
    x0, P0 = np.array([0.5, -0.2, 0.1]), 2.0 * np.eye(3)
    us = rng.normal(size=(N, T, 1))
    _, ys = simulate(GPS_A, GPS_B, GPS_C, np.eye(3), GPS_Q, GPS_R, np.eye(3), us, rng, N)
    if shared_masks:
        masks = np.broadcast_to(np.tile(GPS_MASKS, (T // 10, 1)), (N, T, 2))
    else:
        masks = rng.random(size=(N, T, 2)) < 0.6
    kf = KalmanFilter(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R, x0=x0, P0=P0)
    res = kf.filter(ys, us, masks, return_covariances=True)
    assert res.x_post.shape == (N, T, 3) and res.P_post.shape == (N, T, 3, 3)
    assert res.mse.shape == (N, T)
    np.testing.assert_allclose(res.mse, np.trace(res.P_post, axis1=2, axis2=3), rtol=1e-14)
    assert (res.P_post.strides[0] == 0) is shared_masks  # computed once, broadcast
    for i in range(N):
        kf.reset()
        loop = np.empty((T, 3))
        for k in range(T):
            np.testing.assert_allclose(kf.x, res.x_prior[i, k], rtol=1e-9, atol=1e-11)
            np.testing.assert_allclose(kf.P, res.P_prior[i, k], rtol=1e-9, atol=1e-11)
            loop[k] = kf.step(ys[i, k], us[i, k], masks[i, k])
            np.testing.assert_allclose(kf.P_post, res.P_post[i, k], rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(res.x_post[i], loop, rtol=1e-9, atol=1e-11)
        fp = _filterpy_run(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R, x0, P0, ys[i], us[i], masks[i])
        np.testing.assert_allclose(res.x_post[i], fp, rtol=1e-9, atol=1e-10)
    single = kf.filter(ys[0], us[0], masks[0])
    np.testing.assert_allclose(single, res.x_post[0], rtol=1e-12, atol=1e-13)


def test_covariances_are_cached_across_calls():
    kf = KalmanFilter(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R)
    masks = np.tile(GPS_MASKS, (3, 1))
    r1 = kf.filter(np.zeros((2, 30, 2)), masks=masks, return_covariances=True)
    r2 = kf.filter(np.ones((4, 30, 2)), masks=masks, return_covariances=True)
    assert np.shares_memory(r1.P_post, r2.P_post)
    assert not r2.P_post.flags.writeable


def test_missing_sample_conventions():
    kf = KalmanFilter(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R, x0=[1.0, 2.0, 3.0])
    assert kf.form == "filter" and isinstance(kf, Estimator)
    x = kf.step(None, [0.0])  # filterpy's update(None)
    np.testing.assert_array_equal(x, [1.0, 2.0, 3.0])
    kf.reset()
    x2 = kf.step([np.nan, np.nan], [0.0], mask=[False, False])
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_array_equal(kf.P_post, np.eye(3))  # no update: P[0|0] = P0
    kf.reset()
    kf.update([5.0, np.nan], mask=[True, False])
    assert np.all(kf.K[:, 1] == 0.0)


# ----------------------------------------------------------------------------- periodic


@pytest.mark.parametrize(
    ("A", "C", "G", "Q", "R", "masks"),
    [
        (GPS_A, GPS_C, None, GPS_Q, GPS_R, GPS_MASKS),
        (ACC_A, ACC_C, ACC_B, ACC_Q, ACC_R, ACC_MASKS),
    ],
    ids=["gps-10-1", "ieee-access-2-6"],
)
def test_periodic_matches_time_varying_at_convergence(A, C, G, Q, R, masks):
    d = periodic_kalman(A, C, Q, R, masks, G)
    M = masks.shape[0]
    assert d.K.shape == (M, 3, 2) and d.L.shape == (M, 3, 2) and d.P_prior.shape == (M, 3, 3)
    for j in range(M):
        assert np.all(d.K[j][:, ~masks[j]] == 0.0)  # exactly zero on inactive channels
        np.testing.assert_allclose(d.L[j], A @ d.K[j], atol=1e-14)
    assert d.mse == pytest.approx(np.mean(np.trace(d.P_post, axis1=1, axis2=2)))
    periods = 400
    kf = KalmanFilter(A, np.zeros((3, 1)), C, Q, R, G, P0=np.eye(3))
    res = kf.filter(
        np.zeros((M * periods, 2)), masks=np.tile(masks, (periods, 1)), return_covariances=True
    )
    np.testing.assert_allclose(res.P_prior[-M:], d.P_prior, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(res.P_post[-M:], d.P_post, rtol=1e-8, atol=1e-12)
    # the periodic error dynamics are stable: monodromy of (I - K_j C) then A
    mono = np.eye(3)
    for j in range(M):
        mono = A @ (np.eye(3) - d.K[j] @ C) @ mono
    assert np.max(np.abs(np.linalg.eigvals(mono))) < 1


def test_periodic_filter_phase_and_agreement_with_time_varying():
    rng = np.random.default_rng(12)
    T, phase = 400, 3
    masks = np.roll(np.tile(GPS_MASKS, (T // 10, 1)), -phase, axis=0)  # step 0 is phase 3
    us = 0.1 * rng.normal(size=(T, 1))
    _, ys = simulate(GPS_A, GPS_B, GPS_C, np.eye(3), GPS_Q, GPS_R, np.eye(3), us, rng, 1)
    pkf = PeriodicKalmanFilter(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R, GPS_MASKS, phase=phase)
    np.testing.assert_array_equal(pkf.gain(0), pkf.design.K[phase])
    kf = KalmanFilter(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R)
    x_p = pkf.filter(ys[0], us, masks)
    x_t = kf.filter(ys[0], us, masks)
    np.testing.assert_allclose(x_p[-50:], x_t[-50:], rtol=1e-6, atol=1e-6)  # gains converged
    assert np.max(np.abs(x_p[:5] - x_t[:5])) > 1e-3  # but not at the start


def test_steady_state_filter_runner():
    kf = SteadyStateKalmanFilter(0.9, 0.0, 1.0, 0.1, 1.0)
    assert kf.form == "filter" and isinstance(kf, Estimator)
    x = kf.step([2.0])
    np.testing.assert_allclose(x, kf.K[:, 0] * 2.0)
    np.testing.assert_allclose(kf.L, kf.design.L)


# ----------------------------------------------------------------------------- Monte Carlo


def test_monte_carlo_mse_matches_trace_P_post():
    """Stationary start x[0] ~ N(0, P_prior), x_hat[0|-1] = 0: e[k|k] ~ N(0, P_post) at every k."""
    rng = np.random.default_rng(2024)
    A, C, G, Q, R = ACC_A, ACC_C, ACC_B, ACC_Q, ACC_R
    d = kalman_steady_state(A, C, Q, R, G)
    N, T = 2000, 20
    us = rng.normal(size=(N, T, 1))
    xs, ys = simulate(A, ACC_B, C, G, Q, R, d.P_prior, us, rng, N)
    x_hat = SteadyStateKalmanFilter(A, ACC_B, C, Q, R, G).filter(ys, us)
    per_episode = np.mean(np.sum((xs - x_hat) ** 2, axis=2), axis=1)
    mean, se = per_episode.mean(), per_episode.std(ddof=1) / np.sqrt(N)
    assert se < 0.03 * d.mse  # the check is sharp enough to mean something
    assert abs(mean - d.mse) < 4 * se, (mean, d.mse, se)


def test_monte_carlo_periodic_mse():
    rng = np.random.default_rng(7)
    d = periodic_kalman(GPS_A, GPS_C, GPS_Q, GPS_R, GPS_MASKS)
    N, T = 1000, 30
    xs, ys = simulate(
        GPS_A, GPS_B, GPS_C, np.eye(3), GPS_Q, GPS_R, d.P_prior[0], np.zeros((T, 1)), rng, N
    )
    pkf = PeriodicKalmanFilter(GPS_A, GPS_B, GPS_C, GPS_Q, GPS_R, GPS_MASKS)
    x_hat = pkf.filter(ys, masks=np.tile(GPS_MASKS, (T // 10, 1)))
    per_episode = np.mean(np.sum((xs - x_hat) ** 2, axis=2), axis=1)
    mean, se = per_episode.mean(), per_episode.std(ddof=1) / np.sqrt(N)
    assert se < 0.05 * d.mse
    assert abs(mean - d.mse) < 4 * se, (mean, d.mse, se)


# ----------------------------------------------------------------------------- property


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 4),
    p=st.integers(1, 2),
    radius=st.floats(0.1, 1.8),
    low_rank_q=st.booleans(),
)
def test_property_random_observable_plants(seed, n, p, radius, low_rank_q):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    A *= radius / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-12)
    C = rng.normal(size=(p, n))
    q = 1 if low_rank_q else n
    G = rng.normal(size=(n, q))
    Mq = rng.normal(size=(q, q))
    Q = Mq @ Mq.T
    R = np.eye(p) * rng.uniform(0.1, 2.0)
    try:
        d = kalman_steady_state(A, C, Q, R, G)
    except NotDetectableError:
        return  # documented; random plants are observable almost surely
    except ValueError as exc:
        assert "must be stabilisable" in str(exc)
        return
    scale = max(1.0, float(np.max(np.abs(d.P_prior))))
    assert np.min(np.linalg.eigvalsh(d.P_post)) >= -1e-9 * scale
    assert np.min(np.linalg.eigvalsh(d.P_prior)) >= -1e-9 * scale
    assert np.max(np.abs(np.linalg.eigvals(A - d.L @ C))) < 1.0
    assert np.trace(d.P_post) <= np.trace(d.P_prior) + 1e-9 * scale
