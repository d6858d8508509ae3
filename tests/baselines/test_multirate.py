"""Multirate periodic observer, cyclic reformulation, periodic Kalman LMI (section 5)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.errors import DimensionError, NotDetectableError
from baselines.hinf import hinf_norm
from baselines.kalman_designs import periodic_kalman
from baselines.multirate import (
    MultirateDesign,
    PeriodicObserver,
    cyclic_error_system,
    cyclic_reformulation,
    monodromy_matrix,
    multirate_observer,
    periodic_kalman_lmi,
    sensor_masks,
)
from baselines.protocol import Estimator

# IEEE Access 2023 plant (Okajima, Hosoe, Hagiwara), y1 every 2 steps, y2 every 6.
_T = np.array([[1.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
_A0 = np.array([[0.92, 0.1, 0.2], [0.0, 0.90, -0.25], [0.0, 0.0, 0.95]])
ACC_A = np.linalg.solve(_T, _A0 @ _T)
ACC_B = np.array([[2.0], [1.0], [1.0]])
ACC_C = np.array([[1.0, -0.5, 0.0], [0.0, 1.0, 1.0]])
ACC_MASKS = sensor_masks([2, 6])
W_STD, V_STD = 0.2, 0.05  # process (through B) and measurement noise levels

# GPS (every 10 steps) + wheel speed (every step).
DT = 0.1
GPS_A = np.array([[1.0, DT, DT**2 / 2], [0.0, 1.0, DT], [0.0, 0.0, 0.8]])
GPS_C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
GPS_Q = np.diag([0.01, 0.1, 0.5])
GPS_R = np.diag([1.0, 0.1])


@pytest.fixture(scope="module")
def acc_design() -> MultirateDesign:
    return multirate_observer(ACC_A, W_STD * ACC_B, ACC_C, V_STD * np.eye(2), ACC_MASKS)


# ----------------------------------------------------------------------------- schedule


def test_sensor_masks() -> None:
    masks = sensor_masks([2, 6])
    assert masks.shape == (6, 2) and masks.dtype == bool
    np.testing.assert_array_equal(masks[:, 0], [1, 0, 1, 0, 1, 0])
    np.testing.assert_array_equal(masks[:, 1], [1, 0, 0, 0, 0, 0])
    shifted = sensor_masks([2, 3], offsets=[1, 4])
    assert shifted.shape == (6, 2)
    np.testing.assert_array_equal(np.flatnonzero(shifted[:, 0]), [1, 3, 5])
    np.testing.assert_array_equal(np.flatnonzero(shifted[:, 1]), [1, 4])
    assert sensor_masks([1]).tolist() == [[True]]


def test_sensor_masks_errors() -> None:
    with pytest.raises(ValueError, match=r"periods\[1\] must be an integer >= 1; got 0"):
        sensor_masks([2, 0])
    with pytest.raises(TypeError, match=r"periods\[0\] must be an integer >= 1; got 2.5"):
        sensor_masks([2.5])
    with pytest.raises(
        DimensionError, match=r"offsets must have the length of periods \(2\); got length 1"
    ):
        sensor_masks([2, 3], offsets=[0])
    with pytest.raises(DimensionError, match="periods must hold at least one sensor period"):
        sensor_masks([])


# ----------------------------------------------------------------------------- cyclic reformulation


def test_cyclic_structure() -> None:
    cyc = cyclic_reformulation(ACC_A, ACC_B, ACC_C, np.eye(2), ACC_MASKS)
    M, n, p = 6, 3, 2
    assert cyc.M == M and cyc.A_cyc.shape == (M * n, M * n) and cyc.D_cyc.shape == (M * p, M * p)
    for i in range(M):
        for j in range(M):
            block = cyc.A_cyc[i * n : (i + 1) * n, j * n : (j + 1) * n]
            expected = ACC_A if i == (j + 1) % M else np.zeros((n, n))
            np.testing.assert_array_equal(block, expected)
        S = np.diag(ACC_MASKS[i].astype(float))
        np.testing.assert_array_equal(
            cyc.C_cyc[i * p : (i + 1) * p, i * n : (i + 1) * n], S @ ACC_C
        )
    # Eigenvalues: the M-th powers of eig(A_cyc) are those of A^M (each M times).
    lam_M = np.sort_complex(np.linalg.eigvals(cyc.A_cyc) ** M)
    expected = np.sort_complex(np.repeat(np.linalg.eigvals(np.linalg.matrix_power(ACC_A, M)), M))
    np.testing.assert_allclose(lam_M, expected, atol=1e-10)


def test_cyclic_system_reproduces_the_periodic_one() -> None:
    # Lifting: the cyclic state at time k carries x[k] in block k mod M.
    rng = np.random.default_rng(0)
    cyc = cyclic_reformulation(ACC_A, ACC_B, ACC_C, np.eye(2), ACC_MASKS)
    M, n, p = 6, 3, 2
    x = rng.standard_normal(3)
    xc = np.zeros(M * n)
    xc[:n] = x
    for k in range(20):
        j = k % M
        u, v = rng.standard_normal(1), rng.standard_normal(2)
        uc, vc = np.zeros(M), np.zeros(M * p)
        uc[j], vc[j * p : (j + 1) * p] = u[0], v
        y = ACC_MASKS[j] * (ACC_C @ x + v)
        yc = cyc.C_cyc @ xc + cyc.D_cyc @ vc
        np.testing.assert_allclose(yc[j * p : (j + 1) * p], y, atol=1e-12)
        x, xc = ACC_A @ x + ACC_B @ u, cyc.A_cyc @ xc + cyc.B_cyc @ uc
        jn = (k + 1) % M
        np.testing.assert_allclose(xc[jn * n : (jn + 1) * n], x, atol=1e-10)
        assert np.allclose(np.delete(xc, np.s_[jn * n : (jn + 1) * n]), 0.0)


# ----------------------------------------------------------------------------- l2 design


def test_multirate_design_on_the_ieee_access_plant(acc_design: MultirateDesign) -> None:
    d = acc_design
    assert d.status == "optimal" and d.form == "predictor"
    assert d.L.shape == (6, 3, 2) and d.P.shape == (6, 3, 3)
    # Exactly zero gain columns for sensors not sampled at a phase.
    for j in range(6):
        assert np.all(d.L[j][:, ~ACC_MASKS[j]] == 0.0)
        assert np.all(np.abs(d.L[j][:, ACC_MASKS[j]]) > 0.0)
    # Achieved l2-induced norm of the cyclic error system: <= gamma and tight.
    F, H = cyclic_error_system(ACC_A, W_STD * ACC_B, ACC_C, V_STD * np.eye(2), d.L, ACC_MASKS)
    achieved = hinf_norm(F, H, np.eye(18))
    assert achieved == pytest.approx(d.achieved, rel=1e-9)
    assert d.gamma * (1 - 1e-3) <= achieved <= d.gamma * (1 + 1e-3)
    # Measured gamma = 0.879595 (noise-weighted Bw = 0.2 B, D = 0.05 I).
    assert d.gamma == pytest.approx(0.879595, rel=1e-4)
    # Monodromy matrix Schur, and consistent with the cyclic error dynamics.
    Phi = monodromy_matrix(ACC_A, ACC_C, d.L, ACC_MASKS)
    rho = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    assert rho < 1 and rho == pytest.approx(d.spectral_radius)
    assert np.max(np.abs(np.linalg.eigvals(F))) == pytest.approx(rho ** (1 / 6), rel=1e-8)
    for j in range(6):
        assert np.all(np.linalg.eigvalsh(d.P[j]) > 0)
        np.testing.assert_allclose(ACC_A @ d.K[j], d.L[j], atol=1e-10)


def test_multirate_gamma_beats_the_periodic_kalman_gains(acc_design: MultirateDesign) -> None:
    kf = periodic_kalman(ACC_A, ACC_C, W_STD**2, V_STD**2 * np.eye(2), ACC_MASKS, G=ACC_B)
    F, H = cyclic_error_system(ACC_A, W_STD * ACC_B, ACC_C, V_STD * np.eye(2), kf.L, ACC_MASKS)
    assert acc_design.gamma <= hinf_norm(F, H, np.eye(18))


def test_unit_weights_and_gps_schedule() -> None:
    d = multirate_observer(ACC_A, ACC_B, ACC_C, np.eye(2), ACC_MASKS)
    assert d.achieved <= d.gamma * (1 + 1e-3) and d.spectral_radius < 1
    gps_masks = sensor_masks([10, 1])
    g = multirate_observer(
        GPS_A, np.diag(np.sqrt(np.diag(GPS_Q))), GPS_C, np.sqrt(GPS_R), gps_masks
    )
    assert g.L.shape == (10, 3, 2) and g.spectral_radius < 1
    assert np.all(g.L[1:, :, 0] == 0.0)  # GPS column only at phase 0


def test_undetectable_schedule_raises() -> None:
    # The unstable mode 1.2 is seen only by sensor 0, which is never sampled.
    A = np.diag([1.2, 0.5])
    masks = np.array([[False, True], [False, True]])
    with pytest.raises(NotDetectableError, match=r"must be detectable for the multirate observer"):
        multirate_observer(A, np.eye(2), np.eye(2), np.eye(2), masks)
    with pytest.raises(NotDetectableError, match=r"must be detectable for the periodic Kalman LMI"):
        periodic_kalman_lmi(A, np.eye(2), np.eye(2), np.eye(2), masks)


def test_bad_shapes() -> None:
    with pytest.raises(DimensionError, match=r"masks must have shape \('any', 2\)"):
        multirate_observer(ACC_A, ACC_B, ACC_C, np.eye(2), [[True], [False]])
    with pytest.raises(DimensionError, match=r"L must have shape \(6, 3, 2\)"):
        monodromy_matrix(ACC_A, ACC_C, np.zeros((5, 3, 2)), ACC_MASKS)


# ----------------------------------------------------------------------------- Kalman LMI


@pytest.mark.parametrize(
    ("A", "C", "Q", "R", "masks", "G"),
    [
        (ACC_A, ACC_C, W_STD**2, V_STD**2 * np.eye(2), ACC_MASKS, ACC_B),
        (GPS_A, GPS_C, GPS_Q, GPS_R, sensor_masks([10, 1]), None),
    ],
    ids=["ieee-access", "gps-wheel"],
)
def test_kalman_lmi_matches_periodic_riccati(A, C, Q, R, masks, G) -> None:
    lmi = periodic_kalman_lmi(A, C, Q, R, masks, G=G)
    ref = periodic_kalman(A, C, Q, R, masks, G=G)
    assert lmi.status == "optimal" and lmi.form == "predictor"
    # Solver tolerance 1e-8 (two-pass, rescaled). P is accurate to ~1e-9 relative; the trace is
    # stationary in L at the optimum, so the gains only to ~sqrt(1e-8): measured 1e-8
    # (ieee-access) and 2.4e-6 (gps-wheel) relative to max |L|.
    scale_L = np.max(np.abs(ref.L))
    np.testing.assert_allclose(lmi.L, ref.L, rtol=0, atol=1e-5 * scale_L)
    np.testing.assert_allclose(
        lmi.P_prior, ref.P_prior, rtol=0, atol=1e-7 * np.max(np.abs(ref.P_prior))
    )
    trace_ref = float(np.trace(ref.P_prior, axis1=1, axis2=2).sum())
    assert lmi.trace == pytest.approx(trace_ref, rel=1e-7)
    assert lmi.K is not None
    np.testing.assert_allclose(lmi.K, ref.K, rtol=0, atol=1e-5 * np.max(np.abs(ref.K)))
    for j in range(masks.shape[0]):
        assert np.all(lmi.L[j][:, ~masks[j]] == 0.0)


# ----------------------------------------------------------------------------- runner


def test_periodic_observer_realises_the_periodic_predictor(acc_design: MultirateDesign) -> None:
    rng = np.random.default_rng(5)
    T, phase = 40, 2
    ys, us = rng.standard_normal((T, 2)), rng.standard_normal((T, 1))
    obs = PeriodicObserver(ACC_A, ACC_B, ACC_C, acc_design, phase=phase)
    assert isinstance(obs, Estimator) and obs.form == "predictor"
    masks = np.array([ACC_MASKS[(phase + k) % 6] for k in range(T)])
    ys_nan = np.where(masks, ys, np.nan)  # unsampled channels may hold anything
    x_post = obs.filter(ys_nan, us)  # masks default to the design schedule, shifted by phase
    x_pred = np.zeros(3)
    for k in range(T):
        j = (phase + k) % 6
        innovation = masks[k] * (ys[k] - ACC_C @ x_pred)
        np.testing.assert_allclose(x_post[k], x_pred + acc_design.K[j] @ innovation, atol=1e-12)
        x_pred = ACC_A @ x_pred + ACC_B @ us[k] + acc_design.L[j] @ innovation
    stepped = [obs.step(ys_nan[k], us[k]) for k in range(T)]
    np.testing.assert_allclose(stepped, x_post, atol=1e-12)
    obs.reset()
    np.testing.assert_allclose(obs.step(ys_nan[0], us[0]), x_post[0])


def test_periodic_observer_missing_sample_and_batch(acc_design: MultirateDesign) -> None:
    rng = np.random.default_rng(6)
    N, T = 3, 24
    ys = rng.standard_normal((N, T, 2))
    masks = np.broadcast_to(np.tile(ACC_MASKS, (4, 1)), (N, T, 2)).copy()
    masks[1, 6, 1] = False  # a dropped y2 sample in episode 1
    obs = PeriodicObserver(ACC_A, ACC_B, ACC_C, acc_design.L, masks=ACC_MASKS)
    batch = obs.filter(ys, masks=masks)
    for e in range(N):
        np.testing.assert_allclose(batch[e], obs.filter(ys[e], masks=masks[e]), atol=1e-12)
    full = obs.filter(ys[1])  # default masks: the schedule, no dropout
    np.testing.assert_allclose(batch[1, :6], full[:6], atol=1e-12)
    assert not np.allclose(batch[1, 6:], full[6:])


def test_periodic_observer_errors() -> None:
    with pytest.raises(DimensionError, match=r"L must have shape \(M, n, p\)"):
        PeriodicObserver(ACC_A, ACC_B, ACC_C, np.zeros((3, 2)))
    with pytest.raises(DimensionError, match=r"masks must have shape \(6, 2\)"):
        PeriodicObserver(ACC_A, ACC_B, ACC_C, np.zeros((6, 3, 2)), masks=ACC_MASKS[:3])
