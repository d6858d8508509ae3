"""H-infinity norm and bounded-real-lemma filter."""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest
from scipy.linalg import expm

from baselines.errors import DimensionError, InfeasibleDesignError, NotDetectableError
from baselines.hinf import (
    HinfDesign,
    HinfFilter,
    hinf_filter,
    hinf_norm,
    peak_frequency,
)
from baselines.kalman_designs import kalman_steady_state
from baselines.luenberger import luenberger_gain
from baselines.metrics import l2_gain
from baselines.protocol import Estimator

# Mass-spring-damper (m = 1, c = 0.5, k = 2), ZOH Ts = 0.1.
TS = 0.1
_AC = np.array([[0.0, 1.0], [-2.0, -0.5]])
_BC = np.array([[0.0], [1.0]])
_EXP = expm(np.block([[_AC, _BC], [np.zeros((1, 3))]]) * TS)
MSD_A, MSD_B = _EXP[:2, :2], _EXP[:2, 2:]
MSD_C = np.array([[1.0, 0.0]])
MSD_BD = np.diag([0.1, 0.1])
MSD_D = np.array([[0.0, 0.3]])


def dense_sweep_norm(A, B, C, D=None, points: int = 20001, omega=None) -> float:
    """Max singular value on a dense unit-circle grid, evaluated by python-control."""
    q, m = np.shape(C)[0], np.shape(B)[1]
    sys = control.ss(A, B, C, np.zeros((q, m)) if D is None else D, dt=True)
    omega = np.linspace(0.0, np.pi, points) if omega is None else omega
    G = np.asarray(sys(np.exp(1j * omega))).reshape(q, m, points)
    return float(np.linalg.svd(np.moveaxis(G, -1, 0), compute_uv=False)[:, 0].max())


def random_plant(rng: np.random.Generator, n: int, p: int, q: int, radius: float):
    A = rng.standard_normal((n, n))
    A *= radius / np.max(np.abs(np.linalg.eigvals(A)))
    return (
        A,
        rng.standard_normal((p, n)),
        0.3 * rng.standard_normal((n, q)),
        0.3 * rng.standard_normal((p, q)),
    )


# ----------------------------------------------------------------------------- hinf_norm


@pytest.mark.parametrize("a", [0.5, -0.5, 0.9])
def test_norm_of_first_order_system(a: float) -> None:
    # G(z) = 1 / (z - a): peak 1 / (1 - |a|) at omega = 0 (a > 0) or pi (a < 0).
    assert hinf_norm([[a]], [[1.0]], [[1.0]]) == pytest.approx(1.0 / (1.0 - abs(a)), rel=1e-12)
    assert peak_frequency([[a]], [[1.0]], [[1.0]]) == pytest.approx(
        0.0 if a > 0 else np.pi, abs=1e-6
    )


def test_norm_of_fir_and_static_systems() -> None:
    # G(z) = z^-1 + 0.5 z^-2: |G| peaks at omega = 0 with 1.5.
    A = [[0.0, 1.0], [0.0, 0.0]]
    assert hinf_norm(A, [[0.0], [1.0]], [[0.5, 1.0]]) == pytest.approx(1.5, rel=1e-12)
    # No input path: the norm is that of the feedthrough.
    assert hinf_norm(A, np.zeros((2, 2)), [[1.0, 0.0]], [[3.0, 4.0]]) == pytest.approx(5.0)
    assert hinf_norm(A, np.zeros((2, 1)), [[1.0, 0.0]]) == 0.0


def test_lightly_damped_peak_is_found() -> None:
    # Poles 0.999 e^{+-j 0.7}: a sharp resonance a coarse sweep would miss.
    r, theta = 0.999, 0.7
    A = r * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    B, C = np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]])
    value = hinf_norm(A, B, C)
    # Dense sweep around the resonance: spacing 2e-6 rad against a peak width of 1e-3.
    sweep = max(
        dense_sweep_norm(A, B, C, omega=np.linspace(theta - 0.02, theta + 0.02, 20001)),
        dense_sweep_norm(A, B, C),
    )
    assert sweep <= value * (1 + 1e-12)
    assert sweep >= value * (1 - 1e-6)
    assert peak_frequency(A, B, C) == pytest.approx(theta, abs=2e-3)
    assert peak_frequency(A, B, C, dt=0.01) == pytest.approx(peak_frequency(A, B, C) / 0.01)


def random_system(seed: int):
    rng = np.random.default_rng(seed)
    n, m, q = int(rng.integers(1, 6)), int(rng.integers(1, 4)), int(rng.integers(1, 4))
    A = rng.standard_normal((n, n))
    A *= rng.uniform(0.3, 0.95) / np.max(np.abs(np.linalg.eigvals(A)))
    return A, rng.standard_normal((n, m)), rng.standard_normal((q, n)), rng.standard_normal((q, m))


# python-control's scipy method (Hamiltonian bisection) raises for these seeds' square
# D only; the non-square seeds below are checked against the dense sweep alone.
@pytest.mark.parametrize("seed", [0, 2, 3, 4, 6, 9])
def test_norm_matches_python_control(seed: int) -> None:
    A, B, C, D = random_system(seed)
    value = hinf_norm(A, B, C, D)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # python-control's pole-location notice
        reference = control.system_norm(
            control.ss(A, B, C, D, dt=True), p="inf", tol=1e-10, method="scipy"
        )
    # python-control bisects to a relative gap of 1e-10 and returns the midpoint.
    assert value == pytest.approx(reference, rel=1e-8)


@pytest.mark.parametrize("seed", [0, 1, 2, 5, 7, 12])
def test_norm_matches_dense_sweep(seed: int) -> None:
    A, B, C, D = random_system(seed)
    value = hinf_norm(A, B, C, D)
    sweep = dense_sweep_norm(A, B, C, D)
    assert sweep <= value * (1 + 1e-12)  # hinf_norm returns an attained value: the sup
    assert sweep >= value * (1 - 1e-4)


def test_norm_is_infinite_for_non_schur() -> None:
    assert hinf_norm([[1.0]], [[1.0]], [[1.0]]) == np.inf
    assert hinf_norm([[1.2, 0.0], [0.0, 0.5]], np.eye(2), np.eye(2)) == np.inf
    with pytest.raises(
        ValueError, match=r"A must be Schur stable for a peak frequency; got spectral radius 1.2"
    ):
        peak_frequency([[1.2]], [[1.0]], [[1.0]])


def test_norm_validates_shapes() -> None:
    with pytest.raises(DimensionError, match=r"B must have shape \(2, 'any'\)"):
        hinf_norm(np.eye(2) * 0.5, [[1.0]], [[1.0, 0.0]])
    with pytest.raises(DimensionError, match=r"D must have shape \(1, 1\)"):
        hinf_norm([[0.5]], [[1.0]], [[1.0]], [[1.0, 2.0]])


# ----------------------------------------------------------------------------- hinf_filter


def kalman_norm(A, C, Bd, D) -> float:
    """H-infinity norm of the error system with the steady-state Kalman predictor gain."""
    L_kf = kalman_steady_state(A, C, Bd @ Bd.T, D @ D.T + 1e-9 * np.eye(C.shape[0])).L
    return hinf_norm(A - L_kf @ C, Bd - L_kf @ D, np.eye(A.shape[0]))


def check_design(design: HinfDesign, A, C, Bd, D, Cz=None) -> float:
    Cz = np.eye(A.shape[0]) if Cz is None else Cz
    assert design.status == "optimal"
    assert design.form == "predictor"
    F = A - design.L @ C
    assert np.max(np.abs(np.linalg.eigvals(F))) < 1.0
    achieved = hinf_norm(F, Bd - design.L @ D, Cz)
    assert achieved == pytest.approx(design.achieved, rel=1e-9)
    assert achieved <= design.gamma * (1 + 1e-3)
    assert np.all(np.linalg.eigvalsh(design.P) > 0)
    if design.K is not None:
        np.testing.assert_allclose(A @ design.K, design.L, atol=1e-10)
    return achieved


def test_mass_spring_damper_design() -> None:
    design = hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D)
    achieved = check_design(design, MSD_A, MSD_C, MSD_BD, MSD_D)
    # The bounded-real LMI is exact for a given L, so the optimum is attained: tight.
    assert achieved >= design.gamma * (1 - 1e-3)
    # Measured: gamma = 1.001306; the Kalman gain (Q = Bd Bd^T, R = D D^T) gives more.
    assert design.gamma == pytest.approx(1.001306, rel=1e-5)
    assert design.gamma <= kalman_norm(MSD_A, MSD_C, MSD_BD, MSD_D)
    # Any other stabilising gain does no better, e.g. pole placement.
    L_pp = luenberger_gain(MSD_A, MSD_C, [0.5, 0.4])
    assert design.gamma <= hinf_norm(MSD_A - L_pp @ MSD_C, MSD_BD - L_pp @ MSD_D, np.eye(2))
    assert design.L.flags.writeable is False


@pytest.mark.parametrize(
    ("seed", "radius"),
    [(1, 0.8), (2, 0.95), (3, 0.6), (4, 1.3), (5, 1.8), (6, 1.1)],
    ids=["stable-0.8", "stable-0.95", "stable-0.6", "unstable-1.3", "unstable-1.8", "unstable-1.1"],
)
def test_random_plants(seed: int, radius: float) -> None:
    rng = np.random.default_rng(seed)
    n, p, q = int(rng.integers(2, 5)), int(rng.integers(1, 3)), int(rng.integers(2, 4))
    A, C, Bd, D = random_plant(rng, n, p, q, radius)
    design = hinf_filter(A, C, Bd, D)
    achieved = check_design(design, A, C, Bd, D)
    assert achieved >= design.gamma * (1 - 1e-3)
    assert design.gamma <= kalman_norm(A, C, Bd, D) * (1 + 1e-6)


def test_weighted_output_cz() -> None:
    Cz = np.array([[1.0, 0.0]])  # position error only
    design = hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D, Cz=Cz)
    check_design(design, MSD_A, MSD_C, MSD_BD, MSD_D, Cz=Cz)
    assert design.gamma < hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D).gamma


def test_fixed_gamma_above_and_below_the_optimum() -> None:
    optimum = hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D).gamma
    design = hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D, gamma=1.05 * optimum)
    assert design.gamma == 1.05 * optimum
    check_design(design, MSD_A, MSD_C, MSD_BD, MSD_D)
    below = 0.99 * optimum
    with pytest.raises(
        InfeasibleDesignError, match=r"hinf_filter: the LMI must be feasible at gamma = 0\.99"
    ) as info:
        hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D, gamma=below)
    assert info.value.status == "infeasible"
    assert info.value.gamma == below


def test_undetectable_plant_raises() -> None:
    A = np.diag([1.5, 0.5])
    with pytest.raises(
        NotDetectableError,
        match=r"\(A, C\) must be detectable for the H-infinity filter; got .* \[1\.5\]",
    ):
        hinf_filter(A, [[0.0, 1.0]], np.eye(2), [[0.0, 1.0]])


def test_stable_unobservable_mode_is_fine() -> None:
    A = np.diag([0.5, 0.9])
    C = np.array([[0.0, 1.0]])
    Bd, D = 0.1 * np.eye(2), np.array([[0.0, 0.2]])
    check_design(hinf_filter(A, C, Bd, D), A, C, Bd, D)


def test_bad_arguments() -> None:
    with pytest.raises(DimensionError, match=r"D must have shape \(1, 2\)"):
        hinf_filter(MSD_A, MSD_C, MSD_BD, [[0.3]])
    with pytest.raises(ValueError, match=r"gamma must be a finite real number > 0; got -1"):
        hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D, gamma=-1)


# ----------------------------------------------------------------------------- HinfFilter


def test_runner_realises_the_predictor() -> None:
    design = hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D)
    rng = np.random.default_rng(7)
    T = 60
    ys, us = rng.standard_normal((T, 1)), rng.standard_normal((T, 1))
    obs = HinfFilter(MSD_A, MSD_B, MSD_C, design)
    assert isinstance(obs, Estimator)
    assert obs.form == "predictor"
    x_post = obs.filter(ys, us)
    # Reference: x_pred+ = A x_pred + B u + L (y - C x_pred); x_post = x_pred + K (y - C x_pred).
    x_pred = np.zeros(2)
    for k in range(T):
        innovation = ys[k] - MSD_C @ x_pred
        np.testing.assert_allclose(x_post[k], x_pred + design.K @ innovation, atol=1e-12)
        x_pred = MSD_A @ x_pred + MSD_B @ us[k] + design.L @ innovation
    stepped = HinfFilter(MSD_A, MSD_B, MSD_C, design.L)
    np.testing.assert_allclose([stepped.step(ys[k], us[k]) for k in range(T)], x_post, atol=1e-12)


def test_runner_error_energy_below_gamma() -> None:
    # Empirical l2 gain of the estimation error (predictions) for a finite-energy w.
    design = hinf_filter(MSD_A, MSD_C, MSD_BD, MSD_D)
    rng = np.random.default_rng(3)
    T = 400
    w = rng.standard_normal((T, 2)) * np.exp(-np.arange(T) / 80.0)[:, None]
    x = np.zeros(2)
    ys, xs = np.empty((T, 1)), np.empty((T, 2))
    for k in range(T):
        xs[k], ys[k] = x, MSD_C @ x + MSD_D @ w[k]
        x = MSD_A @ x + MSD_BD @ w[k]
    obs = HinfFilter(MSD_A, MSD_B, MSD_C, design)
    x_post = obs.filter(ys)
    x_pred = np.vstack([np.zeros((1, 2)), x_post[:-1] @ MSD_A.T])  # x_hat[k|k-1]
    assert l2_gain(xs - x_pred, w) <= design.gamma


def test_runner_rejects_predictor_without_filter_form() -> None:
    A = np.array([[1.0, 0.0], [0.0, 0.0]])  # singular; L outside range(A)
    with pytest.raises(ValueError, match=r"L must lie in range\(A\)"):
        HinfFilter(A, [[0.0], [1.0]], [[1.0, 1.0]], [[0.5], [0.5]])
