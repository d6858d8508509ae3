"""Pole placement and the fixed-gain runners."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from baselines.errors import DimensionError, NotObservableError
from baselines.luenberger import (
    GainObserver,
    LuenbergerObserver,
    luenberger_gain,
    predictor_to_filter_gain,
)
from baselines.protocol import Estimator

SEED_A = np.array([[0.0, 1.0], [-0.5, 1.2]])
SEED_B = np.array([[0.0], [1.0]])
SEED_C = np.array([[1.0, 0.0]])
MSD_A = np.array([[0.0, 1.0], [-2.0, -0.5]])
MSD_C = np.array([[1.0, 0.0]])


def zoh(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * Ts)
    return E[:n, :n], E[:n, n:]


MSD_AD, MSD_BD = zoh(MSD_A, np.array([[0.0], [1.0]]), 0.1)


def char_poly(M: np.ndarray) -> np.ndarray:
    return np.real(np.poly(M))


def simulate(A, B, C, x0, us, rng=None, noise=0.0):
    T = us.shape[0]
    xs, ys = np.empty((T, A.shape[0])), np.empty((T, C.shape[0]))
    x = np.asarray(x0, dtype=float)
    for k in range(T):
        xs[k] = x
        ys[k] = C @ x + (noise * rng.normal(size=C.shape[0]) if noise else 0.0)
        x = A @ x + B @ us[k]
    return xs, ys


# ----------------------------------------------------------------------------- oracles


def test_seed_example():
    L = luenberger_gain(SEED_A, SEED_C, [0.1, 0.2])
    np.testing.assert_allclose(L, [[0.9], [0.6]], atol=1e-12)
    np.testing.assert_allclose(SEED_A - L @ SEED_C, [[-0.9, 1.0], [-1.1, 1.2]], atol=1e-12)


def test_continuous_mass_spring_damper():
    L = luenberger_gain(MSD_A, MSD_C, [-5.0, -6.0])
    np.testing.assert_allclose(L, [[10.5], [22.75]], atol=1e-10)


@pytest.mark.parametrize(
    ("poles", "expected"),
    [
        ([0.5, 0.4], [1.031753685, 2.265480336]),
        ([0.1, 0.05], [1.781753685, 7.523644765]),
    ],
)
def test_zoh_mass_spring_damper(poles, expected):
    L = luenberger_gain(MSD_AD, MSD_C, poles)
    np.testing.assert_allclose(L.ravel(), expected, atol=1e-8)


def test_separation_principle():
    K = luenberger_gain(MSD_AD.T, MSD_BD.T, [0.7, 0.65]).T  # state feedback by duality
    L = luenberger_gain(MSD_AD, MSD_C, [0.2, 0.15])
    top = np.hstack([MSD_AD - MSD_BD @ K, MSD_BD @ K])
    bottom = np.hstack([np.zeros((2, 2)), MSD_AD - L @ MSD_C])
    eig = np.sort(np.linalg.eigvals(np.vstack([top, bottom])).real)
    np.testing.assert_allclose(eig, [0.15, 0.2, 0.65, 0.7], atol=1e-10)


# ----------------------------------------------------------------------------- SISO specials


@pytest.mark.parametrize("n", [2, 3, 4])
def test_deadbeat_error_vanishes_after_n_steps(n):
    rng = np.random.default_rng(n)
    if n == 2:
        A, B, C = SEED_A, SEED_B, SEED_C
    else:
        A = 0.5 * rng.normal(size=(n, n))
        B, C = rng.normal(size=(n, 1)), rng.normal(size=(1, n))
    L = luenberger_gain(A, C, np.zeros(n))
    assert np.max(np.abs(np.linalg.matrix_power(A - L @ C, n))) < 1e-10
    T = 3 * n
    us = rng.normal(size=(T, 1))
    xs, ys = simulate(A, B, C, rng.normal(size=n), us)
    obs = LuenbergerObserver(A, B, C, L)
    x_hat = obs.filter(ys, us)
    err = np.abs(xs - x_hat).max(axis=1)
    assert err[0] > 1e-3  # the initial error is visible ...
    assert np.all(err[n:] < 1e-10)  # ... and exactly gone after n steps


def test_repeated_and_complex_poles_single_output():
    rng = np.random.default_rng(7)
    A, C = rng.normal(size=(3, 3)), rng.normal(size=(1, 3))
    L = luenberger_gain(A, C, [0.3, 0.3, 0.3])
    np.testing.assert_allclose(char_poly(A - L @ C), np.poly([0.3, 0.3, 0.3]), atol=1e-10)
    poles = [0.5 + 0.2j, 0.1, 0.5 - 0.2j]
    L = luenberger_gain(A, C, poles)
    np.testing.assert_allclose(char_poly(A - L @ C), np.real(np.poly(poles)), atol=1e-10)


# ----------------------------------------------------------------------------- MIMO


@pytest.mark.parametrize(
    "poles",
    [
        [0.1, 0.2, 0.3, 0.4],
        [0.2 + 0.3j, 0.2 - 0.3j, -0.1, 0.5],
        [0.25, 0.25, 0.6, -0.3],  # multiplicity 2 <= rank C = 2
    ],
)
def test_mimo_placement(poles):
    rng = np.random.default_rng(11)
    A, C = rng.normal(size=(4, 4)), rng.normal(size=(2, 4))
    L = luenberger_gain(A, C, poles)
    assert L.shape == (4, 2)
    np.testing.assert_allclose(char_poly(A - L @ C), np.real(np.poly(poles)), atol=1e-8)


def test_redundant_outputs_are_compressed():
    """rank C = 1 < p = 2: single-output placement, so repeated poles still work."""
    rng = np.random.default_rng(3)
    A, c = rng.normal(size=(3, 3)), rng.normal(size=(1, 3))
    C = np.vstack([c, -2.0 * c])
    L = luenberger_gain(A, C, [0.0, 0.0, 0.0])
    assert L.shape == (3, 2)
    assert np.max(np.abs(np.linalg.matrix_power(A - L @ C, 3))) < 1e-10


# ----------------------------------------------------------------------------- errors


def test_unobservable_plant_raises():
    with pytest.raises(
        NotObservableError, match=r"must be observable for pole placement.*\[0\.5\]"
    ):
        luenberger_gain(np.diag([0.5, 2.0]), [[0.0, 1.0]], [0.1, 0.2])


def test_non_conjugate_poles_raise():
    with pytest.raises(
        ValueError, match=r"poles must be closed under complex conjugation; got 0\.1\+0\.2j"
    ):
        luenberger_gain(SEED_A, SEED_C, [0.1 + 0.2j, 0.3])


def test_wrong_number_of_poles_raises():
    with pytest.raises(DimensionError, match=r"poles must have length n = 2 .*got 3 pole"):
        luenberger_gain(SEED_A, SEED_C, [0.1, 0.2, 0.3])


def test_mimo_multiplicity_above_rank_raises():
    rng = np.random.default_rng(11)
    A, C = rng.normal(size=(4, 4)), rng.normal(size=(2, 4))
    with pytest.raises(
        ValueError, match=r"poles must repeat at most rank\(C\) = 2 times.*got pole 0 repeated 4"
    ):
        luenberger_gain(A, C, np.zeros(4))


def test_wrong_shapes_raise():
    with pytest.raises(DimensionError, match=r"C must have shape"):
        luenberger_gain(SEED_A, [[1.0, 0.0, 0.0]], [0.1, 0.2])
    with pytest.raises(DimensionError, match=r"A must be square"):
        luenberger_gain(np.ones((2, 3)), SEED_C, [0.1, 0.2])


# ----------------------------------------------------------------------------- runners


def test_runner_realises_the_predictor():
    rng = np.random.default_rng(5)
    L = luenberger_gain(SEED_A, SEED_C, [0.1, 0.2])
    T = 40
    us = rng.normal(size=(T, 1))
    _, ys = simulate(SEED_A, SEED_B, SEED_C, [1.0, -1.0], us, rng, noise=0.1)
    obs = LuenbergerObserver(SEED_A, SEED_B, SEED_C, L, x0=[0.3, 0.0])
    assert obs.form == "predictor"
    assert isinstance(obs, Estimator)
    np.testing.assert_allclose(SEED_A @ obs.K, L, atol=1e-12)
    x_pred = np.array([0.3, 0.0])
    for k in range(T):
        x_post = obs.step(ys[k], us[k])
        innovation = ys[k] - SEED_C @ x_pred
        np.testing.assert_allclose(x_post, x_pred + obs.K @ innovation, atol=1e-12)
        x_pred = SEED_A @ x_pred + SEED_B @ us[k] + L @ innovation  # the predictor itself
        np.testing.assert_allclose(obs.x_prior, x_pred, atol=1e-10)


def test_filter_matches_step_and_batch_matches_loop():
    rng = np.random.default_rng(6)
    A, B, C = MSD_AD, MSD_BD, np.eye(2)
    L = luenberger_gain(A, C, [0.3, 0.4])
    N, T = 4, 25
    ys, us = rng.normal(size=(N, T, 2)), rng.normal(size=(N, T, 1))
    masks = rng.random(size=(N, T, 2)) < 0.6
    obs = LuenbergerObserver(A, B, C, L, x0=[1.0, 2.0])
    batch = obs.filter(ys, us, masks)
    assert batch.shape == (N, T, 2)
    for i in range(N):
        np.testing.assert_allclose(obs.filter(ys[i], us[i], masks[i]), batch[i], atol=1e-12)
        obs.reset()
        steps = np.array([obs.step(ys[i, k], us[i, k], masks[i, k]) for k in range(T)])
        np.testing.assert_allclose(steps, batch[i], atol=1e-12)


def test_unsampled_channel_contributes_no_correction():
    A, B, C = MSD_AD, MSD_BD, np.eye(2)
    obs = LuenbergerObserver(A, B, C, luenberger_gain(A, C, [0.3, 0.4]))
    x = obs.step([5.0, np.nan], [0.0], mask=[True, False])  # NaN ignored where unsampled
    np.testing.assert_allclose(x, obs.K[:, 0] * 5.0, atol=1e-12)
    obs2 = LuenbergerObserver(A, B, C, luenberger_gain(A, C, [0.3, 0.4]))
    x2 = obs2.step([5.0, 123.0], [0.0], mask=[True, False])
    np.testing.assert_allclose(x2, x, atol=0)


def test_filter_leaves_step_state_untouched():
    obs = LuenbergerObserver(SEED_A, SEED_B, SEED_C, luenberger_gain(SEED_A, SEED_C, [0.1, 0.2]))
    obs.step([1.0], [0.5])
    before = obs.x_prior.copy()
    obs.filter(np.ones((5, 1)))
    np.testing.assert_array_equal(obs.x_prior, before)
    assert obs.k == 1


def test_singular_A_needs_L_in_range():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B, C = np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]])
    L = luenberger_gain(A, C, [0.1, 0.2])  # L = [-0.3, 0.02]: not in range(A) = span(e1)
    with pytest.raises(
        ValueError, match=r"L must lie in range\(A\).*pass the filter gain K= instead"
    ):
        LuenbergerObserver(A, B, C, L)
    obs = LuenbergerObserver(A, B, C, K=[[0.5], [0.1]])
    np.testing.assert_allclose(obs.L, A @ np.array([[0.5], [0.1]]))
    L_in_range = luenberger_gain(A, C, [0.0, 0.4])  # [-0.4, 0] lies in range(A)
    obs = LuenbergerObserver(A, B, C, L_in_range)
    np.testing.assert_allclose(A @ obs.K, L_in_range, atol=1e-12)


def test_exactly_one_of_L_and_K():
    with pytest.raises(
        ValueError, match=r"exactly one of L .* and K .* must be given; got neither"
    ):
        LuenbergerObserver(SEED_A, SEED_B, SEED_C)
    with pytest.raises(ValueError, match=r"got both"):
        LuenbergerObserver(SEED_A, SEED_B, SEED_C, [[1.0], [0.0]], K=[[1.0], [0.0]])


def test_periodic_gain_observer_with_phase():
    A, B, C = np.array([[1.0]]), np.array([[0.0]]), np.array([[1.0]])
    gains = np.array([[[0.5]], [[0.0]]])
    obs = GainObserver(A, B, C, gains, phase=1)
    np.testing.assert_allclose(obs.step([4.0]), [0.0])  # phase 1: gain 0
    np.testing.assert_allclose(obs.step([4.0]), [2.0])  # phase 0: gain 0.5
    out = GainObserver(A, B, C, gains, phase=1).filter(np.full((4, 1), 4.0))
    np.testing.assert_allclose(out.ravel(), [0.0, 2.0, 2.0, 3.0])


def test_from_predictor_periodic_sequence():
    A = np.diag([2.0, 0.5])
    L = np.stack([np.array([[1.0], [0.5]]), np.array([[0.0], [0.25]])])
    obs = GainObserver.from_predictor(A, np.zeros((2, 1)), [[1.0, 1.0]], L)
    assert obs.form == "predictor" and obs.period == 2
    np.testing.assert_allclose(obs.predictor_gains, L, atol=1e-12)
    np.testing.assert_allclose(predictor_to_filter_gain(A, L)[0], [[0.5], [1.0]])


def test_runner_input_validation():
    obs = LuenbergerObserver(SEED_A, SEED_B, SEED_C, luenberger_gain(SEED_A, SEED_C, [0.1, 0.2]))
    with pytest.raises(DimensionError, match=r"y must have length 1"):
        obs.step([1.0, 2.0])
    with pytest.raises(ValueError, match=r"y must be finite on sampled channels"):
        obs.step([np.nan])
    with pytest.raises(DimensionError, match=r"u must have length 1"):
        obs.step([1.0], [1.0, 2.0])
    with pytest.raises(ValueError, match=r"mask must hold booleans"):
        obs.step([1.0], mask=[0.5])
    with pytest.raises(DimensionError, match=r"K must have shape \(2, 1\) or \(M, 2, 1\)"):
        GainObserver(SEED_A, SEED_B, SEED_C, np.ones((2, 2)))
    with pytest.raises(DimensionError, match=r"ys must have shape"):
        obs.filter(np.ones((3, 2)))


def test_ill_conditioned_placement_warns():
    """Ackermann on a 12-state diagonal plant: the achieved polynomial drifts, and says so."""
    n = 12
    A, C = np.diag(np.linspace(0.1, 0.9, n)), np.ones((1, n))
    with pytest.warns(RuntimeWarning, match=r"pole placement is ill-conditioned: .* misses"):
        luenberger_gain(A, C, np.linspace(-0.9, -0.1, n))
