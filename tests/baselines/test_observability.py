"""Observability, detectability and stabilisability tests (docs/baselines.md, observability)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.errors import DimensionError, NotDetectableError, NotObservableError
from baselines.observability import (
    is_detectable,
    is_observable,
    is_stabilizable,
    observability_matrix,
    require_detectable,
    require_observable,
    uncontrollable_eigenvalues,
    unobservable_eigenvalues,
)

SEED_A = np.array([[0.0, 1.0], [-0.5, 1.2]])
SEED_C = np.array([[1.0, 0.0]])


def _hidden_modes(rng: np.random.Generator, A_u: np.ndarray, n_o: int = 2, p: int = 1):
    """Random (A, C) whose unobservable part is A_u (Kalman decomposition, random basis)."""
    n_u = A_u.shape[0]
    n = n_o + n_u
    A_o = 0.5 * rng.normal(size=(n_o, n_o))
    A_t = np.block([[A_o, np.zeros((n_o, n_u))], [rng.normal(size=(n_u, n_o)), A_u]])
    C_t = np.hstack([rng.normal(size=(p, n_o)), np.zeros((p, n_u))])
    T = rng.normal(size=(n, n)) + 2 * np.eye(n)
    T_inv = np.linalg.inv(T)
    return T @ A_t @ T_inv, C_t @ T_inv


def test_observability_matrix_blocks():
    rng = np.random.default_rng(0)
    A, C = rng.normal(size=(3, 3)), rng.normal(size=(2, 3))
    O = observability_matrix(A, C)
    assert O.shape == (6, 3)
    for k in range(3):
        np.testing.assert_allclose(O[2 * k : 2 * k + 2], C @ np.linalg.matrix_power(A, k))


def test_seed_example_observable():
    assert is_observable(SEED_A, SEED_C)
    assert is_detectable(SEED_A, SEED_C)
    assert unobservable_eigenvalues(SEED_A, SEED_C).size == 0
    require_observable(SEED_A, SEED_C)
    require_detectable(SEED_A, SEED_C)


def test_diagonal_unobservable_mode_named():
    A = np.diag([0.5, 2.0])
    assert not is_observable(A, [[0.0, 1.0]])
    np.testing.assert_allclose(unobservable_eigenvalues(A, [[0.0, 1.0]]), [0.5])
    assert is_detectable(A, [[0.0, 1.0]])
    assert not is_detectable(A, [[1.0, 0.0]])
    np.testing.assert_allclose(unobservable_eigenvalues(A, [[1.0, 0.0]]), [2.0])


def test_unit_circle_mode_is_not_detectable():
    A = np.diag([1.0, 0.3])
    assert not is_detectable(A, [[0.0, 1.0]])
    with pytest.raises(NotDetectableError, match=r"\|lambda\| >= 1 \[1\]"):
        require_detectable(A, [[0.0, 1.0]])


def test_complex_pair_reported_with_conjugate():
    th = 0.4
    rot = 1.1 * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    A = np.block([[rot, np.zeros((2, 1))], [np.zeros((1, 2)), np.array([[0.5]])]])
    lam = unobservable_eigenvalues(A, [[0.0, 0.0, 1.0]])
    want = 1.1 * np.exp(1j * th)
    np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex([want, np.conj(want)]))
    with pytest.raises(NotDetectableError) as info:
        require_detectable(A, [[0.0, 0.0, 1.0]], "for the test")
    assert len(info.value.eigenvalues) == 2
    assert "for the test" in str(info.value)


@pytest.mark.parametrize("seed", range(5))
def test_defective_hidden_mode_in_random_basis(seed):
    """A Jordan block at 1 hidden behind a random similarity: found, not detectable."""
    rng = np.random.default_rng(seed)
    A, C = _hidden_modes(rng, np.array([[1.0, 1.0], [0.0, 1.0]]))
    assert not is_observable(A, C)
    lam = unobservable_eigenvalues(A, C)
    assert lam.size >= 1
    np.testing.assert_allclose(lam, 1.0, atol=1e-6)
    assert not is_detectable(A, C)


@pytest.mark.parametrize("seed", range(5))
def test_hidden_stable_modes_recovered(seed):
    rng = np.random.default_rng(100 + seed)
    A, C = _hidden_modes(rng, np.diag([0.3, -0.6]), n_o=3, p=2)
    assert not is_observable(A, C)
    np.testing.assert_allclose(np.sort(unobservable_eigenvalues(A, C).real), [-0.6, 0.3], atol=1e-8)
    assert is_detectable(A, C)


@pytest.mark.parametrize("seed", range(10))
def test_random_plants_are_observable_and_tests_agree(seed):
    rng = np.random.default_rng(200 + seed)
    n, p = rng.integers(1, 6), rng.integers(1, 3)
    A, C = rng.normal(size=(n, n)), rng.normal(size=(p, n))
    assert is_observable(A, C)
    assert unobservable_eigenvalues(A, C).size == 0
    assert is_detectable(A, C)


def test_rank_tolerance_is_used():
    A = np.diag([0.5, 2.0])
    C = np.array([[1e-9, 1.0]])
    assert is_observable(A, C)  # numpy's rank tolerance
    assert not is_observable(A, C, tol=1e-6)
    # the near-unobservable stable mode is named by the (looser) PBH test
    np.testing.assert_allclose(unobservable_eigenvalues(A, C), [0.5])
    assert unobservable_eigenvalues(A, C, tol=1e-12).size == 0


def test_require_observable_message_and_attribute():
    msg = (
        r"^\(A, C\) must be observable for pole placement; "
        r"got unobservable eigenvalue\(s\) \[0\.5\]$"
    )
    with pytest.raises(NotObservableError, match=msg) as info:
        require_observable(np.diag([0.5, 2.0]), [[0.0, 1.0]], what="for pole placement")
    assert info.value.eigenvalues == (0.5 + 0j,)
    assert isinstance(info.value, ValueError)


def test_require_detectable_message():
    msg = (
        r"^\(A, C\) must be detectable; "
        r"got unobservable eigenvalue\(s\) with \|lambda\| >= 1 \[2\]$"
    )
    with pytest.raises(NotDetectableError, match=msg):
        require_detectable(np.diag([0.5, 2.0]), [[1.0, 0.0]])
    assert issubclass(NotDetectableError, NotObservableError)


def test_stabilizability_by_duality():
    A = np.diag([0.5, 2.0])
    np.testing.assert_allclose(uncontrollable_eigenvalues(A, [[0.0], [1.0]]), [0.5])
    assert is_stabilizable(A, [[0.0], [1.0]])
    assert not is_stabilizable(A, [[1.0], [0.0]])
    np.testing.assert_allclose(uncontrollable_eigenvalues(A, [[1.0], [0.0]]), [2.0])


@pytest.mark.parametrize(
    ("func", "args", "match"),
    [
        (observability_matrix, (np.eye(2), np.ones((1, 3))), r"C must have shape \('any', 2\)"),
        (is_observable, (np.ones((2, 3)), np.ones((1, 3))), r"A must be square"),
        (
            uncontrollable_eigenvalues,
            (np.eye(2), np.ones((3, 1))),
            r"B must have shape \(2, 'any'\)",
        ),
        (is_detectable, (np.eye(2), [[np.nan, 0.0]]), r"C must contain only finite values"),
    ],
)
def test_bad_shapes(func, args, match):
    with pytest.raises(ValueError, match=match):
        func(*args)
    if "finite" not in match:
        with pytest.raises(DimensionError):
            func(*args)
