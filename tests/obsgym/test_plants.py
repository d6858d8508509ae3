"""Tests of obsgym.plants: the Plant dataclass, its constructors and the preset catalogue."""

from __future__ import annotations

import copy
import inspect
import pickle
import sys

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from baselines.errors import DimensionError, UnknownNameError
from obsgym import plants, presets
from obsgym.plants import Plant

PRESETS = (
    "second_order",
    "mass_spring_damper",
    "okajima_multirate",
    "gps_wheel",
    "mcv_outlier",
    "constant_velocity",
    "cartpole",
    "random_observable",
)


def _simple(**kw):
    """A valid 2-state, 1-input, 1-output plant; keywords replace arguments of Plant()."""
    args = dict(
        A=np.array([[0.5, 0.1], [0.0, 0.8]]),
        B=np.array([[0.0], [1.0]]),
        C=np.array([[1.0, 0.0]]),
        G=np.eye(2),
        Q=0.1 * np.eye(2),
        D=np.eye(1),
        R=np.array([[0.5]]),
        x0_mean=np.zeros(2),
        P0=np.eye(2),
    )
    args.update(kw)
    return Plant(**args)


def _obsv_rank(A, C):
    return np.linalg.matrix_rank(control.obsv(A, C))


# ---------------------------------------------------------------------------
# Catalogue
# ---------------------------------------------------------------------------


def test_names_lists_exactly_the_presets():
    assert presets.plant_names() == PRESETS


@pytest.mark.parametrize("name", PRESETS)
def test_preset_constructs_valid_and_observable(name):
    plant = presets.plant(name)
    assert isinstance(plant, Plant)
    assert plant.name == name
    n, m, p, q, r = plant.n, plant.m, plant.p, plant.q, plant.r
    assert plant.A.shape == (n, n) and plant.B.shape == (n, m) and plant.C.shape == (p, n)
    assert plant.G.shape == (n, q) and plant.Q.shape == (q, q)
    assert plant.D.shape == (p, r) and plant.R.shape == (r, r)
    assert plant.x0_mean.shape == (n,) and plant.P0.shape == (n, n)
    for arr in (plant.A, plant.B, plant.C, plant.G, plant.Q, plant.D, plant.R, plant.P0):
        assert arr.dtype == np.float64 and not arr.flags.writeable
    assert np.linalg.eigvalsh(plant.measurement_cov)[0] > 0
    assert np.linalg.eigvalsh(plant.P0)[0] >= -1e-12
    assert np.linalg.eigvalsh(plant.Q)[0] >= -1e-12
    # Observable, by python-control's observability matrix and by the plant's own test.
    assert _obsv_rank(plant.A, plant.C) == n
    assert plant.is_observable()
    assert plant.source and plant.description
    assert len(plant.state_names) == n and len(plant.output_names) == p


@pytest.mark.parametrize("name", PRESETS)
def test_preset_factory_has_docstring_citing_source(name):
    factory = getattr(presets, name)
    doc = inspect.getdoc(factory)
    assert doc and len(doc) > 100
    # Every parameter of a factory is documented.
    for param in inspect.signature(factory).parameters:
        assert param in doc, f"{name}: parameter {param} undocumented"


def test_second_order_data():
    plant = presets.plant("second_order")
    np.testing.assert_array_equal(plant.A, [[0.0, 1.0], [-0.5, 1.2]])
    np.testing.assert_array_equal(plant.B, [[0.0], [1.0]])
    np.testing.assert_array_equal(plant.C, [[1.0, 0.0]])
    np.testing.assert_array_equal(plant.process_cov, 0.1 * np.eye(2))
    np.testing.assert_array_equal(plant.measurement_cov, [[0.5]])
    assert plant.F is None and plant.dt is None
    # Seed 000's Luenberger example: L = [0.9; 0.6] places A - L C at {0.1, 0.2}.
    L = np.array([[0.9], [0.6]])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(plant.A - L @ plant.C)), [0.1, 0.2])
    # P0 is the stationary covariance: X = A X A^T + G Q G^T.
    X = plant.P0
    np.testing.assert_allclose(X, plant.A @ X @ plant.A.T + plant.process_cov, atol=1e-12)


def test_mass_spring_damper_matches_cont2discrete():
    plant = presets.plant("mass_spring_damper")
    Ac = np.array([[0.0, 1.0], [-2.0, -0.5]])
    Bc = np.array([[0.0], [1.0]])
    Ad, Bd, *_ = scipy.signal.cont2discrete((Ac, Bc, np.eye(2), np.zeros((2, 1))), 0.1, "zoh")
    np.testing.assert_allclose(plant.A, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(plant.B, Bd, rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(plant.C, [[1.0, 0.0]])
    np.testing.assert_allclose(plant.process_cov, np.diag([0.01, 0.01]))
    np.testing.assert_allclose(plant.measurement_cov, [[0.09]])
    assert plant.dt == 0.1
    # Physical parameters go through: m = 2 halves B_c and the stiffness term.
    heavy = presets.plant("mass_spring_damper", mass=2.0)
    Ad2, Bd2, *_ = scipy.signal.cont2discrete(
        (np.array([[0.0, 1.0], [-1.0, -0.25]]), Bc / 2.0, np.eye(2), np.zeros((2, 1))),
        0.1,
        "zoh",
    )
    np.testing.assert_allclose(heavy.A, Ad2, rtol=1e-12)
    np.testing.assert_allclose(heavy.B, Bd2, rtol=1e-12)


def test_okajima_multirate_data():
    plant = presets.plant("okajima_multirate")
    T = np.array([[1.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    A0 = np.array([[0.92, 0.1, 0.2], [0.0, 0.90, -0.25], [0.0, 0.0, 0.95]])
    np.testing.assert_allclose(T @ plant.A, A0 @ T, atol=1e-14)  # A = T^-1 A0 T
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(plant.A).real), [0.90, 0.92, 0.95])
    np.testing.assert_array_equal(plant.B, [[2.0], [1.0], [1.0]])
    np.testing.assert_array_equal(plant.G, plant.B)
    np.testing.assert_allclose(plant.Q, [[0.04]])
    np.testing.assert_allclose(plant.process_cov, 0.04 * plant.B @ plant.B.T)
    np.testing.assert_array_equal(plant.C, [[1.0, -0.5, 0.0], [0.0, 1.0, 1.0]])
    np.testing.assert_allclose(plant.measurement_cov, 0.0025 * np.eye(2))
    # Documented: each output alone is not enough, both together are.
    assert _obsv_rank(plant.A, plant.C[:1]) < 3
    assert _obsv_rank(plant.A, plant.C[1:]) < 3
    assert not plant.replace(C=plant.C[:1], D=np.eye(1), R=[[0.0025]]).is_observable()


def test_gps_wheel_data():
    plant = presets.plant("gps_wheel")
    dt = 0.1
    np.testing.assert_allclose(plant.A, [[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 0.8]])
    np.testing.assert_array_equal(plant.B, [[0.0], [0.0], [1.0]])
    np.testing.assert_array_equal(plant.C, [[1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(plant.process_cov, np.diag([0.01, 0.1, 0.5]))
    np.testing.assert_allclose(plant.measurement_cov, np.diag([1.0, 0.1]))
    assert plant.dt == dt
    assert plant.stationary_cov() is None  # double integrator
    np.testing.assert_array_equal(plant.P0, np.eye(3))
    assert presets.plant("gps_wheel", dt=0.2).A[0, 1] == 0.2


def test_mcv_outlier_data():
    plant = presets.plant("mcv_outlier")
    np.testing.assert_array_equal(plant.A, [[0.7, 0.5, -0.1], [0, 0.7, 0.1], [-0.3, 0, 0.9]])
    np.testing.assert_array_equal(plant.B, [[-1.2], [-0.8], [1.4]])
    np.testing.assert_array_equal(plant.G, [[0.1], [0.1], [0.2]])
    np.testing.assert_allclose(plant.Q, [[1.0 / 3.0]])  # variance of uniform[-1, 1]
    np.testing.assert_array_equal(plant.C, [[1, 2, -1], [0, -5, -0.2]])
    # Documented deviation: two independent channels with the paper's levels.
    np.testing.assert_array_equal(plant.D, np.diag([0.01, 0.02]))
    np.testing.assert_allclose(plant.measurement_cov, np.diag([0.01**2, 0.02**2]) / 3.0)
    # The paper's single-noise D would make D R D^T singular: rejected.
    with pytest.raises(ValueError, match=r"D R D\^T must be positive definite"):
        plant.replace(D=[[0.01], [0.02]], R=[[1.0 / 3.0]])


def test_constant_velocity_data():
    plant = presets.plant("constant_velocity")
    np.testing.assert_array_equal(plant.A, [[1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_array_equal(plant.C, np.eye(2))
    np.testing.assert_array_equal(plant.B, np.zeros((2, 1)))
    np.testing.assert_allclose(plant.Q, 0.01 * np.array([[1 / 3, 1 / 2], [1 / 2, 1]]))
    np.testing.assert_allclose(plant.R, 0.1 * np.eye(2))
    np.testing.assert_array_equal(plant.P0, np.eye(2))
    custom = presets.plant("constant_velocity", q2=1.0, r2=2.0)
    np.testing.assert_allclose(custom.Q, [[1 / 3, 1 / 2], [1 / 2, 1]])
    np.testing.assert_allclose(custom.R, 2.0 * np.eye(2))


def _gym_cartpole_derivative(env, state):
    """d(state)/dt of Gymnasium's nonlinear cart-pole at zero force, from env.step.

    Gymnasium integrates with one Euler step of length tau; its force is +-force_mag
    and the dynamics are affine in the force, so the mean of both actions is the
    zero-force derivative and their difference the force derivative.
    """
    out = []
    for action in (0, 1):
        env.state = np.array(state, dtype=np.float64)
        next_state, *_ = env.step(action)
        out.append((np.asarray(next_state, dtype=np.float64) - state) / env.tau)
    return 0.5 * (out[0] + out[1]), (out[1] - out[0]) / (2.0 * env.force_mag)


def test_cartpole_linearisation_matches_gymnasium():
    from gymnasium.envs.classic_control.cartpole import CartPoleEnv

    env = CartPoleEnv()
    # Finite differences on float64 states around the upright (Gymnasium's
    # observation is float32, so use a step large enough for its rounding).
    eps = 1e-3
    Ac = np.zeros((4, 4))
    for i in range(4):
        e = np.zeros(4)
        e[i] = eps
        f_plus, _ = _gym_cartpole_derivative(env, e)
        f_minus, _ = _gym_cartpole_derivative(env, -e)
        Ac[:, i] = (f_plus - f_minus) / (2 * eps)
    _, Bc = _gym_cartpole_derivative(env, np.zeros(4))
    Ad, Bd, *_ = scipy.signal.cont2discrete(
        (Ac, Bc.reshape(4, 1), np.eye(4), np.zeros((4, 1))), 0.02, "zoh"
    )
    plant = presets.plant("cartpole")
    np.testing.assert_allclose(plant.A, Ad, atol=2e-5)
    np.testing.assert_allclose(plant.B, Bd, atol=2e-5)


def test_cartpole_feedback_is_lqr_and_stabilising():
    plant = presets.plant("cartpole")
    assert plant.spectral_radius(closed_loop=False) > 1.0  # open loop unstable
    assert plant.spectral_radius() < 1.0  # A - B F Schur
    np.testing.assert_allclose(plant.A_cl, plant.A - plant.B @ plant.F)
    K, _, _ = control.dlqr(plant.A, plant.B, np.eye(4), np.eye(1))
    np.testing.assert_allclose(plant.F, K, rtol=1e-8)
    np.testing.assert_array_equal(plant.C, [[1, 0, 0, 0], [0, 0, 1, 0]])
    np.testing.assert_allclose(plant.measurement_cov, np.diag([1e-4, 1e-4]))
    np.testing.assert_array_equal(plant.G, plant.B)
    # (A, G Q^1/2) stabilisable (here controllable), so the stationary covariance is PD.
    assert np.linalg.matrix_rank(control.ctrb(plant.A, plant.G)) == 4
    X = plant.stationary_cov()
    assert X is not None and np.linalg.eigvalsh(X)[0] > 0
    np.testing.assert_allclose(
        X, control.dlyap(plant.A_cl, plant.process_cov), rtol=1e-8, atol=1e-15
    )
    np.testing.assert_allclose(plant.P0, (0.05**2 / 3) * np.eye(4))
    assert "closed loop (F) stable" in plant.describe()


def test_random_observable_deterministic_and_parametrised():
    a = presets.plant("random_observable", n=4, seed=3)
    b = presets.random_observable(n=4, seed=3)
    c = presets.random_observable(n=4, seed=4)
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.C, b.C)
    assert not np.allclose(a.A, c.A)
    assert a.n == 4 and a.p == 1 and a.m == 1
    assert a.spectral_radius() == pytest.approx(0.95, abs=1e-12)
    np.testing.assert_allclose(a.process_cov, 0.1 * np.eye(4))
    np.testing.assert_allclose(a.measurement_cov, 0.1 * np.eye(1))
    big = presets.random_observable(n=6, p=2, m=3, seed=11, spectral_radius=0.5)
    assert (big.n, big.p, big.m) == (6, 2, 3)
    assert big.spectral_radius() == pytest.approx(0.5, abs=1e-12)
    assert _obsv_rank(big.A, big.C) == 6
    for seed in range(10):
        assert presets.random_observable(n=5, seed=seed).is_observable()


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"n": 0}, ValueError, "n must be an integer >= 1"),
        ({"spectral_radius": 1.0}, ValueError, r"spectral_radius must be in \(0, 1\)"),
        ({"spectral_radius": 0.0}, ValueError, "spectral_radius must be a finite real number > 0"),
        ({"seed": -1}, ValueError, "seed must be an integer >= 0"),
        ({"seed": 1.5}, TypeError, "seed must be an integer"),
    ],
)
def test_random_observable_rejects_bad_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        presets.random_observable(**kwargs)


def test_get_unknown_name_lists_closest():
    with pytest.raises(UnknownNameError, match="closest: second_order") as info:
        presets.plant("secnd_order")
    assert isinstance(info.value, ValueError)
    assert "plant must be one of the presets" in str(info.value)
    with pytest.raises(UnknownNameError, match="got 'zzz'"):
        presets.plant("zzz")
    with pytest.raises(TypeError, match="name must be a str"):
        presets.plant(3)


def test_get_unknown_keyword_raises_type_error():
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\): bogus"):
        presets.plant("second_order", bogus=1)
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\): mass"):
        presets.plant("gps_wheel", mass=1.0)


def test_get_applies_field_overrides_and_factory_parameters():
    plant = presets.plant("second_order", R=[[2.0]], name="mine")
    np.testing.assert_array_equal(plant.R, [[2.0]])
    assert plant.name == "mine"
    fast = presets.plant("mass_spring_damper", dt=0.05)
    assert fast.dt == 0.05
    np.testing.assert_allclose(fast.A, scipy.linalg.expm(np.array([[0, 1], [-2, -0.5]]) * 0.05))


def test_register_adds_a_preset_and_refuses_duplicates():
    def tiny() -> Plant:
        return Plant.from_arrays([[0.5]], None, [[1.0]], Q=1.0, R=1.0, name="tiny_test")

    presets.register_plant("tiny_test", tiny)
    try:
        assert "tiny_test" in presets.plant_names()
        assert presets.plant("tiny_test").n == 1
        with pytest.raises(ValueError, match="name must not be an existing preset"):
            presets.register_plant("tiny_test", tiny)
        with pytest.raises(TypeError, match="factory must be callable"):
            presets.register_plant("other_test", 3)  # type: ignore[arg-type]
    finally:
        presets._PLANTS.pop("tiny_test", None)
    assert "tiny_test" not in presets.plant_names()


# ---------------------------------------------------------------------------
# Plant: validation, immutability, derived quantities
# ---------------------------------------------------------------------------


def test_plant_defaults_names_and_derived_properties():
    plant = _simple()
    assert plant.state_names == ("x1", "x2")
    assert plant.input_names == ("u1",) and plant.output_names == ("y1",)
    np.testing.assert_array_equal(plant.A_cl, plant.A)
    fb = _simple(F=[[0.1, 0.2]])
    np.testing.assert_allclose(fb.A_cl, fb.A - fb.B @ np.array([[0.1, 0.2]]))
    G = np.array([[1.0], [2.0]])
    pl = _simple(G=G, Q=[[0.5]], D=[[2.0]], R=[[0.25]])
    np.testing.assert_allclose(pl.process_cov, 0.5 * G @ G.T)
    np.testing.assert_allclose(pl.measurement_cov, [[1.0]])
    assert repr(plant) == ("Plant(name='plant', n=2, m=1, p=1, q=2, r=1, dt=None, feedback=None)")


def test_plant_arrays_are_read_only_copies():
    A = np.array([[0.5, 0.1], [0.0, 0.8]])
    plant = _simple(A=A)
    A[0, 0] = 99.0
    assert plant.A[0, 0] == 0.5
    with pytest.raises(ValueError, match="read-only"):
        plant.A[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        plant.P0[0, 0] = 1.0
    with pytest.raises(AttributeError):
        plant.A = np.eye(2)  # type: ignore[misc]


def test_stationary_cov_solves_lyapunov_or_is_none():
    plant = _simple()
    X = plant.stationary_cov()
    assert X is not None
    np.testing.assert_allclose(X, plant.A @ X @ plant.A.T + plant.process_cov, atol=1e-12)
    np.testing.assert_allclose(X, control.dlyap(plant.A, plant.process_cov), rtol=1e-10)
    assert _simple(A=[[1.0, 0.1], [0.0, 0.8]]).stationary_cov() is None
    # Closed-loop Schur although A is not.
    unstable = _simple(A=[[1.2, 0.0], [0.0, 0.5]], B=[[1.0], [0.0]], F=[[0.7, 0.0]])
    assert unstable.stationary_cov() is not None


def test_plant_pickles_and_copies():
    plant = presets.plant("cartpole")
    for clone in (pickle.loads(pickle.dumps(plant)), copy.deepcopy(plant), copy.copy(plant)):
        assert isinstance(clone, Plant)
        for name in ("A", "B", "C", "G", "Q", "D", "R", "x0_mean", "P0", "F"):
            np.testing.assert_array_equal(getattr(clone, name), getattr(plant, name))
            assert not getattr(clone, name).flags.writeable
        assert clone.dt == plant.dt and clone.state_names == plant.state_names
        assert repr(clone) == repr(plant)


def test_replace_revalidates_and_rejects_unknown_fields():
    plant = _simple()
    changed = plant.replace(R=[[2.0]])
    np.testing.assert_array_equal(changed.R, [[2.0]])
    np.testing.assert_array_equal(plant.R, [[0.5]])
    with pytest.raises(ValueError, match="R must be positive semidefinite"):
        plant.replace(R=[[-1.0]])
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\): Z"):
        plant.replace(Z=1)
    with pytest.raises(DimensionError, match="B must have shape"):
        plant.replace(A=np.eye(3))


def test_is_observable_detects_unobservable_pair():
    plant = _simple(A=[[0.5, 0.0], [0.0, 0.8]], C=[[1.0, 0.0]])
    assert not plant.is_observable()
    assert _obsv_rank(plant.A, plant.C) == 1


def test_is_observable_pbh_fallback_without_baselines_observability(monkeypatch):
    # With baselines.observability unavailable the plant uses its own PBH test.
    monkeypatch.setitem(sys.modules, "baselines.observability", None)
    assert not _simple(A=[[0.5, 0.0], [0.0, 0.8]], C=[[1.0, 0.0]]).is_observable()
    assert _simple().is_observable()
    # Nearly unobservable: the tolerance decides.
    weak = _simple(A=[[0.5, 0.0], [0.0, 0.8]], C=[[1.0, 1e-6]])
    assert weak.is_observable() and not weak.is_observable(tol=1e-4)
    for name in PRESETS:
        assert presets.plant(name).is_observable()


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"A": np.ones((2, 3))}, DimensionError, "A must be square"),
        ({"A": np.ones((2, 2, 2))}, DimensionError, "A must be a 2-D matrix"),
        ({"A": [[np.nan, 0.0], [0.0, 1.0]]}, ValueError, "A must contain only finite values"),
        ({"B": np.ones((3, 1))}, DimensionError, r"B must have shape \(2, 'any'\)"),
        ({"B": np.ones((2, 0))}, DimensionError, "B must not be empty"),
        ({"C": np.ones((1, 3))}, DimensionError, r"C must have shape \('any', 2\)"),
        ({"G": np.ones((3, 2))}, DimensionError, r"G must have shape \(2, 'any'\)"),
        ({"Q": np.eye(3)}, DimensionError, r"Q must have shape \(2, 2\)"),
        ({"Q": [[1.0, 0.5], [0.0, 1.0]]}, ValueError, "Q must be symmetric"),
        ({"Q": [[1.0, 2.0], [2.0, 1.0]]}, ValueError, "Q must be positive semidefinite"),
        ({"D": np.ones((2, 1))}, DimensionError, r"D must have shape \(1, 'any'\)"),
        ({"R": [[-0.1]]}, ValueError, "R must be positive semidefinite"),
        ({"R": [[0.0]]}, ValueError, r"D R D\^T must be positive definite.*R and D"),
        ({"x0_mean": np.zeros(3)}, DimensionError, "x0_mean must have length 2"),
        ({"P0": [[1.0, 0.0], [0.0, -1.0]]}, ValueError, "P0 must be positive semidefinite"),
        ({"P0": np.eye(3)}, DimensionError, r"P0 must have shape \(2, 2\)"),
        ({"F": np.ones((1, 3))}, DimensionError, r"F must have shape \(1, 2\)"),
        ({"dt": -0.1}, ValueError, "dt must be a finite real number > 0"),
        ({"name": ""}, ValueError, "name must be a non-empty str"),
        ({"source": 3}, TypeError, "source must be a str"),
        ({"state_names": ("a",)}, ValueError, "state_names must be a tuple of 2 str"),
        ({"output_names": "y"}, TypeError, "output_names must be a tuple of 1 str"),
    ],
)
def test_plant_rejects_bad_input(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        _simple(**kwargs)


def test_singular_measurement_covariance_from_rank_deficient_d():
    # Two outputs driven by one noise: D R D^T has rank 1.
    with pytest.raises(ValueError, match=r"measurement covariance D R D\^T must be positive"):
        Plant.from_arrays(np.eye(2) * 0.5, None, np.eye(2), Q=0.1, R=[[1.0]], D=[[1.0], [1.0]])


# ---------------------------------------------------------------------------
# Constructors
# ---------------------------------------------------------------------------


def test_from_arrays_defaults():
    plant = Plant.from_arrays([[0.9, 0.0], [0.1, 0.5]], None, [1.0, 0.0], Q=0.2, R=0.3)
    np.testing.assert_array_equal(plant.B, np.zeros((2, 1)))
    np.testing.assert_array_equal(plant.C, [[1.0, 0.0]])  # 1-D C is one row
    np.testing.assert_array_equal(plant.G, np.eye(2))
    np.testing.assert_array_equal(plant.D, np.eye(1))
    np.testing.assert_array_equal(plant.Q, 0.2 * np.eye(2))  # scalar -> Q I
    np.testing.assert_array_equal(plant.R, [[0.3]])
    np.testing.assert_array_equal(plant.x0_mean, np.zeros(2))
    np.testing.assert_allclose(plant.P0, plant.stationary_cov())
    col = Plant.from_arrays(np.eye(2) * 0.5, [1.0, 2.0], np.eye(2), Q=[0.1, 0.2], R=1.0)
    np.testing.assert_array_equal(col.B, [[1.0], [2.0]])  # 1-D B is one column
    np.testing.assert_array_equal(col.Q, np.diag([0.1, 0.2]))  # 1-D Q is a diagonal
    not_schur = Plant.from_arrays([[1.0]], None, [[1.0]], Q=1.0, R=1.0)
    np.testing.assert_array_equal(not_schur.P0, [[1.0]])


def test_from_arrays_requires_c_q_r_and_known_keywords():
    with pytest.raises(TypeError, match="missing required argument"):
        Plant.from_arrays([[0.5]], None, [[1.0]], Q=1.0)
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\): colour"):
        Plant.from_arrays([[0.5]], None, [[1.0]], Q=1.0, R=1.0, colour="red")
    with pytest.raises(ValueError, match="Q must be positive semidefinite"):
        Plant.from_arrays(np.eye(2) * 0.5, None, np.eye(2), Q=-1.0, R=1.0)


def test_zoh_against_cont2discrete_and_closed_form():
    rng = np.random.default_rng(5)
    Ac = rng.standard_normal((4, 4))
    Bc = rng.standard_normal((4, 2))
    Ad, Bd = plants.zoh(Ac, Bc, 0.3)
    Ad_ref, Bd_ref, *_ = scipy.signal.cont2discrete((Ac, Bc, np.eye(4), np.zeros((4, 2))), 0.3)
    np.testing.assert_allclose(Ad, Ad_ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(Bd, Bd_ref, rtol=1e-12, atol=1e-13)
    # Double integrator in closed form.
    Ad, Bd = plants.zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 0.2)
    np.testing.assert_allclose(Ad, [[1.0, 0.2], [0.0, 1.0]])
    np.testing.assert_allclose(Bd, [[0.02], [0.2]])
    with pytest.raises(ValueError, match="dt must be a finite real number > 0"):
        plants.zoh(Ac, Bc, 0.0)


def test_from_continuous_discretises_dynamics_not_noise():
    Ac = [[0.0, 1.0], [-2.0, -0.5]]
    plant = Plant.from_continuous(Ac, [0.0, 1.0], [1.0, 0.0], dt=0.1, Q=0.01, R=0.09)
    Ad, Bd, *_ = scipy.signal.cont2discrete(
        (np.array(Ac), np.array([[0.0], [1.0]]), np.eye(2), np.zeros((2, 1))), 0.1
    )
    np.testing.assert_allclose(plant.A, Ad, rtol=1e-12)
    np.testing.assert_allclose(plant.B, Bd, rtol=1e-12)
    np.testing.assert_array_equal(plant.Q, 0.01 * np.eye(2))  # discrete Q, as given
    assert plant.dt == 0.1
    with pytest.raises(TypeError, match="missing required argument 'dt'"):
        Plant.from_continuous(Ac, None, [1.0, 0.0], Q=0.01, R=0.09)
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\): dtt"):
        Plant.from_continuous(Ac, None, [1.0, 0.0], dt=0.1, Q=0.01, R=0.09, dtt=1)


def _assert_same_dynamics(a: Plant, b: Plant) -> None:
    for name in ("A", "B", "C", "G", "Q", "D", "R"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-14)


def test_from_scipy_round_trip_discrete_and_continuous():
    plant = presets.plant("okajima_multirate")
    sys = scipy.signal.StateSpace(plant.A, plant.B, plant.C, np.zeros((2, 1)), dt=0.5)
    back = Plant.from_scipy(sys, plant.Q, plant.R, G=plant.G, D=plant.D)
    _assert_same_dynamics(plant, back)
    assert back.dt == 0.5
    # Continuous system: ZOH with the given dt.
    Ac = np.array([[0.0, 1.0], [-2.0, -0.5]])
    lti = scipy.signal.StateSpace(Ac, [[0.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    disc = Plant.from_scipy(lti, Q=np.diag([0.01, 0.01]), R=[[0.09]], dt=0.1)
    _assert_same_dynamics(disc, presets.plant("mass_spring_damper"))
    # A discrete transfer function is converted to state space.
    tf = scipy.signal.dlti([1.0], [1.0, -0.5], dt=0.2)
    tf_plant = Plant.from_scipy(tf, Q=0.1, R=1.0)
    np.testing.assert_allclose(np.linalg.eigvals(tf_plant.A), [0.5])
    assert tf_plant.dt == 0.2


def test_from_scipy_errors():
    lti = scipy.signal.StateSpace([[-1.0]], [[1.0]], [[1.0]], [[0.0]])
    with pytest.raises(ValueError, match="dt must be given to discretise a continuous system"):
        Plant.from_scipy(lti, Q=1.0, R=1.0)
    feed = scipy.signal.StateSpace([[0.5]], [[1.0]], [[1.0]], [[2.0]], dt=0.1)
    with pytest.raises(ValueError, match=r"sys.D \(direct feedthrough u -> y\) must be zero"):
        Plant.from_scipy(feed, Q=1.0, R=1.0)
    disc = scipy.signal.StateSpace([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.1)
    with pytest.raises(ValueError, match=r"dt must agree with sys.dt = 0.1; got 0.2"):
        Plant.from_scipy(disc, Q=1.0, R=1.0, dt=0.2)
    with pytest.raises(TypeError, match=r"sys must be a scipy\.signal\.lti"):
        Plant.from_scipy("not a system", Q=1.0, R=1.0)


def test_from_control_round_trip():
    plant = presets.plant("mcv_outlier")
    sys = control.ss(plant.A, plant.B, plant.C, np.zeros((2, 1)), True)
    back = Plant.from_control(sys, plant.Q, plant.R, G=plant.G, D=plant.D, name="mcv_copy")
    _assert_same_dynamics(plant, back)
    assert back.dt is None and back.name == "mcv_copy"
    timed = control.ss(plant.A, plant.B, plant.C, 0, 0.01)
    assert Plant.from_control(timed, plant.Q, plant.R, G=plant.G, D=plant.D).dt == 0.01
    # Continuous control system + dt equals the ZOH preset.
    Ac = np.array([[0.0, 1.0], [-2.0, -0.5]])
    cont = control.ss(Ac, [[0.0], [1.0]], [[1.0, 0.0]], 0)
    disc = Plant.from_control(cont, Q=np.diag([0.01, 0.01]), R=[[0.09]], dt=0.1)
    _assert_same_dynamics(disc, presets.plant("mass_spring_damper"))
    ref = control.c2d(cont, 0.1, "zoh")
    np.testing.assert_allclose(disc.A, ref.A, rtol=1e-10)
    np.testing.assert_allclose(disc.B, ref.B, rtol=1e-10)
    # Transfer functions are converted.
    tf_plant = Plant.from_control(control.tf([1.0], [1.0, -0.5], 0.1), Q=0.1, R=1.0)
    np.testing.assert_allclose(np.linalg.eigvals(tf_plant.A), [0.5])


def test_from_control_errors():
    with pytest.raises(ValueError, match="dt must be given to discretise a continuous system"):
        Plant.from_control(control.ss([[-1.0]], [[1.0]], [[1.0]], 0), Q=1.0, R=1.0)
    with pytest.raises(ValueError, match=r"sys.dt must be 0 \(continuous\)"):
        Plant.from_control(control.ss([[0.5]], [[1.0]], [[1.0]], 0, None), Q=1.0, R=1.0)
    with pytest.raises(ValueError, match="must be zero"):
        Plant.from_control(control.ss([[0.5]], [[1.0]], [[1.0]], 1.0, 0.1), Q=1.0, R=1.0)
    with pytest.raises(TypeError, match=r"sys must be a control\.StateSpace"):
        Plant.from_control(np.eye(2), Q=1.0, R=1.0)
