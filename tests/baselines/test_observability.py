"""Observability, detectability and stabilisability tests, defective modes included."""

from __future__ import annotations

import control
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


def _jordan(lam: float, k: int) -> np.ndarray:
    """Jordan block of size k at lam."""
    return lam * np.eye(k) + np.eye(k, k=1)


def _similarity(rng: np.random.Generator, n: int, spread: float) -> np.ndarray:
    """Random similarity ``Q1 diag(s) Q2``, ``log s`` uniform in ``[-spread, spread]``.

    Its condition number is at most ``exp(2 spread)``.
    """
    Q1, _ = np.linalg.qr(rng.normal(size=(n, n)))
    Q2, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return Q1 @ np.diag(np.exp(rng.uniform(-spread, spread, n))) @ Q2


def _jordan_plant(
    rng: np.random.Generator, lam: float, k: int, hidden: bool, spread: float = 0.7, n_o: int = 2
):
    """(A, C, T, n_o) with a Jordan block of size k at lam, hidden from C or seen by it.

    In the coordinates z = T^-1 x the plant is A_t = [[A_o, 0], [R, J]] with C_t =
    [C_o, 0] (hidden: the unobservable subspace is exactly T [0; I]) or C_t = [C_o,
    e_1] on a second output (visible: the block's chain starts at the sampled state).
    """
    J = _jordan(lam, k)
    n = n_o + k
    A_o = 0.5 * rng.normal(size=(n_o, n_o))
    A_t = np.block([[A_o, np.zeros((n_o, k))], [rng.normal(size=(k, n_o)), J]])
    C_t = np.zeros((2, n))
    C_t[:, :n_o] = rng.normal(size=(2, n_o))
    if not hidden:
        C_t[1, n_o] = 1.0
    T = _similarity(rng, n, spread)
    T_inv = np.linalg.inv(T)
    return T @ A_t @ T_inv, C_t @ T_inv, T, n_o


def _unobservable_basis(A: np.ndarray, C: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis of the unobservable subspace by block Arnoldi (test-side staircase).

    The observable subspace is the Krylov space of (A^T, C^T): grow an orthonormal
    basis V from C^T by A^T, orthogonalising twice against V, keeping the directions
    whose residual singular value exceeds tol; the unobservable subspace is its
    orthogonal complement.
    """
    n = A.shape[0]
    V = np.zeros((n, 0))
    block = C.T
    while V.shape[1] < n and block.size:
        for _ in range(2):
            block = block - V @ (V.T @ block)
        U, s, _ = np.linalg.svd(block, full_matrices=False)
        new = U[:, s > tol]
        if new.shape[1] == 0:
            break
        V = np.hstack([V, new])
        block = A.T @ new
    full, _ = np.linalg.qr(np.hstack([V, np.eye(n)]))
    return full[:, V.shape[1] :] if V.shape[1] < n else np.zeros((n, 0))


@pytest.mark.parametrize("seed", range(25))
@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("lam", [1.0, 0.5, -1.2])
@pytest.mark.parametrize("spread", [0.7, 3.0])
def test_jordan_blocks_hidden_in_random_bases(seed, k, lam, spread):
    """Hidden defective modes: unobservable, named, detectable exactly when |lam| < 1.

    Similarities of condition number up to about 4 and about 400. Cross-checked
    against the construction (the unobservable subspace is T [0; I]) and a
    block-Arnoldi staircase computed here.
    """
    A, C, T, n_o = _jordan_plant(np.random.default_rng(seed), lam, k, True, spread)
    assert not is_observable(A, C)
    found = unobservable_eigenvalues(A, C)
    assert found.size >= 1
    np.testing.assert_allclose(found, lam, atol=1e-6 if k == 2 else 1e-4)
    assert is_detectable(A, C) == (abs(lam) < 1.0)
    with pytest.raises(NotObservableError):
        require_observable(A, C)
    # The test-side staircase finds a k-dimensional unobservable subspace, the one of
    # the construction (principal angles ~ 0), on which A has the eigenvalue lam.
    N = _unobservable_basis(A, C, 1e-8 * max(1.0, np.linalg.norm(A, 2)))
    assert N.shape[1] == k
    truth, _ = np.linalg.qr(T[:, n_o:])
    assert np.linalg.svd(N.T @ truth, compute_uv=False).min() > 1.0 - 1e-10
    lam_test = np.linalg.eigvals(N.T @ A @ N)
    np.testing.assert_allclose(np.mean(lam_test), lam, atol=1e-10)
    # Duality: the same block is uncontrollable for (A^T, C^T).
    assert is_stabilizable(A.T, C.T) == (abs(lam) < 1.0)
    np.testing.assert_allclose(uncontrollable_eigenvalues(A.T, C.T), found)


@pytest.mark.parametrize("seed", range(25))
@pytest.mark.parametrize("k", [2, 3])
@pytest.mark.parametrize("lam", [1.0, 0.5, -1.2])
def test_jordan_blocks_seen_in_random_bases(seed, k, lam):
    """Visible defective modes: observable, nothing named, detectable; as the test-side
    staircase and python-control's observability matrix (well conditioned here) say."""
    A, C, _, _ = _jordan_plant(np.random.default_rng(1000 + seed), lam, k, hidden=False)
    assert is_observable(A, C)
    assert unobservable_eigenvalues(A, C).size == 0
    assert is_detectable(A, C)
    require_observable(A, C)
    assert _unobservable_basis(A, C, 1e-8 * max(1.0, np.linalg.norm(A, 2))).shape[1] == 0
    assert np.linalg.matrix_rank(control.obsv(A, C)) == A.shape[0]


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


@pytest.mark.parametrize("seed", range(40))
@pytest.mark.parametrize("k", [2, 3])
def test_defective_hidden_mode_in_random_basis(seed, k):
    """A Jordan block at 1 hidden behind a random similarity: found, not detectable."""
    rng = np.random.default_rng(seed)
    A, C = _hidden_modes(rng, _jordan(1.0, k))
    assert not is_observable(A, C)
    lam = unobservable_eigenvalues(A, C)
    assert lam.size >= 1
    # The computed copies of a size-k block split by about eps^(1/k).
    np.testing.assert_allclose(lam, 1.0, atol=1e-6 if k == 2 else 1e-4)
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
    assert np.linalg.matrix_rank(control.obsv(A, C)) == n


def test_rank_tolerance_is_used():
    A = np.diag([0.5, 2.0])
    C = np.array([[1e-9, 1.0]])
    # The mode 0.5 is seen with a margin of about 1.5e-9: below the default tolerance
    # sqrt(eps) * ||A|| (unobservable, named), above tol=1e-12 (observable).
    assert not is_observable(A, C)
    np.testing.assert_allclose(unobservable_eigenvalues(A, C), [0.5])
    assert is_observable(A, C, tol=1e-12)
    assert unobservable_eigenvalues(A, C, tol=1e-12).size == 0
    assert not is_observable(A, C, tol=1e-6)
    with pytest.raises(NotObservableError, match=r"\[0\.5\]"):
        require_observable(A, C)
    require_observable(A, C, tol=1e-12)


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
