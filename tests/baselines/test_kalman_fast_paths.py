"""The Kalman filter's fast paths against the plain Joseph-form recursion written out here.

The fast paths (the value-keyed covariance-step cache, the transition form of the
shared-mask state recursion, the closed-form masked inverse, the doubling DARE
solver) must give what the textbook recursion gives, to rounding.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from baselines.kalman_designs import _noise_model, _sda_dare, kalman_steady_state
from baselines.kalman_filters import STEP_CACHE_SIZE, KalmanFilter, masked_update
from obsgym import presets


def joseph_reference(A, B, C, W, R, x0, P0, ys, us, masks):
    """x_hat[k|k] and P[k|k] of one episode by the plain recursion (active blocks only)."""
    T, n = ys.shape[0], A.shape[0]
    x, P = x0.copy(), P0.copy()
    x_post, P_post = np.empty((T, n)), np.empty((T, n, n))
    for k in range(T):
        a = np.flatnonzero(masks[k])
        K = np.zeros((n, C.shape[0]))
        if a.size:
            S = C[a] @ P @ C[a].T + R[np.ix_(a, a)]
            K[:, a] = P @ C[a].T @ np.linalg.inv(S)
        IKC = np.eye(n) - K @ C
        x = x + K @ (np.where(masks[k], ys[k], 0.0) - C @ x)
        P = IKC @ P @ IKC.T + K @ R @ K.T
        x_post[k], P_post[k] = x, P
        x = A @ x + B @ us[k]
        P = A @ P @ A.T + W
    return x_post, P_post


def _case(seed: int, T: int):
    plant = presets.random_observable(n=4, p=2, m=1, seed=seed)
    rng = np.random.default_rng(seed)
    ys = rng.standard_normal((T, 2))
    us = rng.standard_normal((T, 1))
    W = plant.G @ plant.Q @ plant.G.T
    kf = KalmanFilter(
        plant.A, plant.B, plant.C, plant.Q, plant.measurement_cov, G=plant.G, P0=plant.P0
    )
    return plant, kf, ys, us, W


@pytest.mark.parametrize("schedule", ["all", "periodic", "random"])
def test_filter_and_step_equal_the_plain_recursion(schedule) -> None:
    T = 3000
    plant, kf, ys, us, W = _case(3, T)
    rng = np.random.default_rng(7)
    masks = {
        "all": np.ones((T, 2), dtype=bool),
        "periodic": np.array([[k % 3 == 0, k % 2 == 0] for k in range(T)]),
        "random": rng.random((T, 2)) < 0.6,
    }[schedule]
    ref_x, ref_P = joseph_reference(
        plant.A, plant.B, plant.C, W, plant.measurement_cov, kf.x0, kf.P0, ys, us, masks
    )
    res = kf.filter(ys, us, masks, return_covariances=True)
    np.testing.assert_allclose(res.x_post, ref_x, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(res.P_post, ref_P, rtol=1e-9, atol=1e-12)
    kf.reset()
    stepped = np.array([kf.step(ys[k], us[k], masks[k]) for k in range(T)])
    np.testing.assert_allclose(stepped, ref_x, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(kf.P_post, ref_P[-1], rtol=1e-9, atol=1e-12)


def test_the_covariance_recursion_becomes_lookups_and_stays_bounded() -> None:
    # A fully sampled recursion enters an exact floating-point cycle: far fewer
    # distinct steps than steps (the cache is what makes long episodes cheap).
    T = 5000
    _, kf, ys, us, _ = _case(4, T)
    kf.filter(ys, us)
    assert 0 < len(kf._steps) < 500
    # Random masks never repeat a covariance: the cache is capped, not grown.
    rng = np.random.default_rng(0)
    kf.reset()
    for k in range(3 * STEP_CACHE_SIZE):
        kf.step(ys[k], us[k], rng.random(2) < 0.5)
    assert len(kf._steps) <= STEP_CACHE_SIZE


def test_cached_steps_leave_the_filter_writable() -> None:
    # filterpy users scale kf.P in place; cached read-only arrays must not leak out.
    _, kf, ys, us, _ = _case(5, 400)
    for k in range(400):
        kf.step(ys[k], us[k])
    for name in ("P", "P_prior", "P_post", "K", "x", "x_post"):
        assert getattr(kf, name).flags.writeable, name
    kf.P *= 2.0  # and the next step starts from the scaled covariance
    P_before = kf.P.copy()
    kf.step(ys[0], us[0])
    PCt = P_before @ kf.C.T
    K = PCt @ np.linalg.inv(kf.C @ PCt + kf.R)
    np.testing.assert_allclose(kf.K, K, rtol=1e-10)


@pytest.mark.parametrize("p", [1, 2, 3])
def test_masked_update_equals_the_active_block_joseph_form(p) -> None:
    rng = np.random.default_rng(p)
    N, n = 64, 4
    M = rng.standard_normal((N, n, n))
    P = M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(n)
    C = rng.standard_normal((p, n))
    Mr = rng.standard_normal((p, p))
    R = Mr @ Mr.T + 0.5 * np.eye(p)
    mask = rng.random((N, p)) < 0.6
    K, P_post = masked_update(P, C, R, mask)
    for i in range(N):
        a = np.flatnonzero(mask[i])
        K_ref = np.zeros((n, p))
        if a.size:
            S = C[a] @ P[i] @ C[a].T + R[np.ix_(a, a)]
            K_ref[:, a] = P[i] @ C[a].T @ np.linalg.inv(S)
        IKC = np.eye(n) - K_ref @ C
        np.testing.assert_allclose(K[i], K_ref, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(
            P_post[i], IKC @ P[i] @ IKC.T + K_ref @ R @ K_ref.T, rtol=1e-9, atol=1e-12
        )
        assert np.all(K[i][:, ~mask[i]] == 0.0)


@pytest.mark.parametrize("seed", range(6))
def test_doubling_dare_equals_scipy(seed) -> None:
    plant = presets.random_observable(n=4, p=2, m=1, seed=seed)
    design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
    W = plant.G @ plant.Q @ plant.G.T
    P = scipy.linalg.solve_discrete_are(plant.A.T, plant.C.T, W, plant.measurement_cov)
    np.testing.assert_allclose(design.P_prior, P, rtol=1e-10, atol=1e-13)


def test_doubling_dare_handles_integrators_and_declines_the_undetectable() -> None:
    # The GPS/wheel plant has a double integrator (eigenvalues on the unit circle).
    dt = 0.1
    A = np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 0.8]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    Q, R = np.diag([0.01, 0.1, 0.5]), np.diag([1.0, 0.1])
    d = kalman_steady_state(A, C, Q, R)
    P = scipy.linalg.solve_discrete_are(A.T, C.T, Q, R)
    np.testing.assert_allclose(d.P_prior, P, rtol=1e-9)
    # An unstable mode that C cannot see: the doubling does not converge (None), and the
    # design falls back to the full checks, which name the mode.
    from baselines.errors import NotDetectableError

    A_bad, C_bad = np.diag([0.5, 2.0]), np.array([[1.0, 0.0]])
    assert _sda_dare(_noise_model(A_bad, C_bad, np.eye(2), [[1.0]], None)) is None
    with pytest.raises(NotDetectableError, match=r"\[2\]"):
        kalman_steady_state(A_bad, C_bad, np.eye(2), [[1.0]])
