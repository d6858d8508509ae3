"""Observability, detectability and (by duality) stabilisability tests.

Two numerical tests are provided, as in ``docs/baselines.md`` ("Observability and detectability"):

- the **rank test** on the observability matrix ``O = [C; C A; ...; C A^(n-1)]``
  (an SVD rank with a stated tolerance), used by :func:`is_observable`;
- the **PBH test** ``rank [lambda I - A; C] = n`` for every eigenvalue ``lambda``
  of ``A``, used to *name* the unobservable modes
  (:func:`unobservable_eigenvalues`) and for detectability, which only asks
  the PBH test of the modes with ``|lambda| >= 1`` (discrete time).

PBH tolerance. A mode fails the PBH test when the smallest singular value of
``[lambda I - A; C]`` is ``<= tol``, with the default
``tol = sqrt(eps) * max(1, ||A||_2, ||C||_2)``. The test is done at computed
eigenvalues, which are exact eigenvalues of a matrix within ``O(eps ||A||)`` of
``A`` (backward stability); so even at the computed copies of a defective
eigenvalue, which scatter by ``eps^(1/k)``, the pencil singular value of an
unobservable mode stays of order ``eps ||A||`` times the conditioning of the
eigenbasis, far below ``tol``.
Computed eigenvalues closer than ``sqrt(eps) * max(1, ||A||_2)`` (transitively)
are merged and tested once at their centroid, which is accurate to ``O(eps)``
(the trace of a cluster is well conditioned); each such cluster is reported
once. The rank test's default tolerance (numpy's) is much tighter, so a
*near*-unobservable mode, whose PBH margin lies between the two, passes
:func:`is_observable` and is still listed by :func:`unobservable_eigenvalues`
(and counts against :func:`is_detectable` when ``|lambda| >= 1``): such modes
make any observer design ill-conditioned.

Examples
--------
>>> import numpy as np
>>> A = np.array([[0.5, 0.0], [0.0, 2.0]])
>>> is_observable(A, [[0.0, 1.0]]), is_detectable(A, [[0.0, 1.0]])
(False, True)
>>> unobservable_eigenvalues(A, [[0.0, 1.0]])
array([0.5+0.j])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines._validation import as_matrix, as_square
from baselines.errors import NotDetectableError, NotObservableError

__all__ = [
    "is_detectable",
    "is_observable",
    "is_stabilizable",
    "observability_matrix",
    "require_detectable",
    "require_observable",
    "uncontrollable_eigenvalues",
    "unobservable_eigenvalues",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: Modes with ``|lambda| >= 1 - UNIT_CIRCLE_TOL`` count as not asymptotically stable
#: (so that a computed eigenvalue 0.9999999999999998 of an integrator is caught).
UNIT_CIRCLE_TOL = 1e-10

_SQRT_EPS = float(np.sqrt(np.finfo(np.float64).eps))


def _pair(A: ArrayLike, C: ArrayLike, c_name: str = "C") -> tuple[FloatArray, FloatArray]:
    """Validate a pair ``(A, C)`` with ``A`` of shape (n, n) and ``C`` of shape (p, n)."""
    A_arr = as_square("A", A)
    C_arr = as_matrix(c_name, C, (None, A_arr.shape[0]))
    return A_arr, C_arr


def observability_matrix(A: ArrayLike, C: ArrayLike) -> FloatArray:
    """Observability matrix ``O = [C; C A; ...; C A^(n-1)]``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    C : array_like, shape (p, n)
        Output matrix.

    Returns
    -------
    ndarray, shape (n * p, n)
        Block row ``k`` (rows ``k p`` to ``(k + 1) p - 1``) is ``C A^k``.

    Examples
    --------
    >>> observability_matrix([[0.0, 1.0], [-0.5, 1.2]], [[1.0, 0.0]])
    array([[1., 0.],
           [0., 1.]])
    """
    A_arr, C_arr = _pair(A, C)
    n = A_arr.shape[0]
    blocks = [C_arr]
    for _ in range(n - 1):
        blocks.append(blocks[-1] @ A_arr)
    return np.vstack(blocks)


def _rank_tol(sigma: FloatArray, shape: tuple[int, int], tol: float | None) -> float:
    if tol is not None:
        return float(tol)
    top = float(sigma[0]) if sigma.size else 0.0
    return max(shape) * float(np.finfo(np.float64).eps) * top


def is_observable(A: ArrayLike, C: ArrayLike, tol: float | None = None) -> bool:
    """Whether ``(A, C)`` is observable: ``rank O = n``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    tol : float, optional
        Singular values of ``O`` above ``tol`` count towards the rank. Default
        (numpy's ``matrix_rank`` rule): ``max(n p, n) * eps * sigma_max(O)``.

    Returns
    -------
    bool
    """
    O = observability_matrix(A, C)
    n = O.shape[1]
    sigma = np.linalg.svd(O, compute_uv=False).astype(np.float64)
    return int(np.sum(sigma > _rank_tol(sigma, O.shape, tol))) == n


def _eigen_clusters(A: FloatArray) -> tuple[list[complex], float]:
    """Centroids of the clusters of eigenvalues of ``A`` and the cluster radius."""
    lam = np.linalg.eigvals(A).astype(np.complex128)
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    radius = _SQRT_EPS * scale
    unassigned = list(range(lam.size))
    centroids: list[complex] = []
    while unassigned:
        members = [unassigned.pop(0)]
        grew = True
        while grew:
            grew = False
            for idx in list(unassigned):
                if np.min(np.abs(lam[members] - lam[idx])) <= radius:
                    members.append(idx)
                    unassigned.remove(idx)
                    grew = True
        centroids.append(complex(np.mean(lam[members])))
    return centroids, radius


def unobservable_eigenvalues(A: ArrayLike, C: ArrayLike, tol: float | None = None) -> ComplexArray:
    """Eigenvalues of ``A`` that fail the PBH test ``rank [lambda I - A; C] = n``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    tol : float, optional
        A mode is unobservable when ``sigma_min([lambda I - A; C]) <= tol``.
        Default ``sqrt(eps) * max(1, ||A||_2, ||C||_2)``.

    Returns
    -------
    ndarray of complex, shape (r,)
        The failing eigenvalues (a cluster of merged copies of a repeated
        eigenvalue is listed once), sorted by decreasing modulus; empty if
        ``(A, C)`` passes.

    Examples
    --------
    >>> unobservable_eigenvalues([[1.0, 1.0], [0.0, 1.0]], [[1.0, 0.0]])
    array([], dtype=complex128)
    >>> unobservable_eigenvalues([[1.0, 1.0], [0.0, 1.0]], [[0.0, 1.0]])
    array([1.+0.j])
    """
    A_arr, C_arr = _pair(A, C)
    n = A_arr.shape[0]
    if tol is None:
        c_norm = float(np.linalg.norm(C_arr, 2)) if C_arr.size else 0.0
        scale = max(1.0, float(np.linalg.norm(A_arr, 2)), c_norm)
        tol = _SQRT_EPS * scale
    eye = np.eye(n)
    bad: list[complex] = []
    centroids, radius = _eigen_clusters(A_arr)
    for lam in centroids:
        if abs(lam.imag) <= radius:
            lam = complex(lam.real, 0.0)
        elif lam.imag < 0:
            continue  # tested with its conjugate partner (A is real)
        pencil = np.vstack([lam * eye - A_arr, C_arr.astype(np.complex128)])
        sigma = np.linalg.svd(pencil, compute_uv=False)
        if sigma[-1] <= tol:
            if lam.imag == 0.0:
                bad.append(complex(lam.real, 0.0))
            else:
                bad.extend([lam, lam.conjugate()])
    out = np.array(bad, dtype=np.complex128)
    order = np.lexsort((out.imag, out.real, -np.abs(out)))
    return out[order]


def _unstable(lam: ComplexArray) -> ComplexArray:
    return lam[np.abs(lam) >= 1.0 - UNIT_CIRCLE_TOL]


def is_detectable(A: ArrayLike, C: ArrayLike, tol: float | None = None) -> bool:
    """Whether ``(A, C)`` is detectable (discrete time).

    Every eigenvalue with ``|lambda| >= 1`` must pass the PBH test; ``tol`` is
    that of :func:`unobservable_eigenvalues`.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    tol : float, optional

    Returns
    -------
    bool
    """
    return _unstable(unobservable_eigenvalues(A, C, tol)).size == 0


def uncontrollable_eigenvalues(
    A: ArrayLike, B: ArrayLike, tol: float | None = None
) -> ComplexArray:
    """Eigenvalues of ``A`` that fail the PBH test ``rank [lambda I - A, B] = n``.

    By duality, the unobservable eigenvalues of ``(A^T, B^T)``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    tol : float, optional
        As in :func:`unobservable_eigenvalues`.

    Returns
    -------
    ndarray of complex, shape (r,)
    """
    A_arr = as_square("A", A)
    B_arr = as_matrix("B", B, (A_arr.shape[0], None))
    return unobservable_eigenvalues(A_arr.T, B_arr.T, tol)


def is_stabilizable(A: ArrayLike, B: ArrayLike, tol: float | None = None) -> bool:
    """Whether ``(A, B)`` is stabilisable (discrete time): no uncontrollable ``|lambda| >= 1``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    tol : float, optional
        As in :func:`unobservable_eigenvalues`.

    Returns
    -------
    bool
    """
    return _unstable(uncontrollable_eigenvalues(A, B, tol)).size == 0


def _format_eigs(lam: ComplexArray) -> str:
    parts = []
    for z in lam:
        if abs(z.imag) <= 1e-12 * max(1.0, abs(z)):
            parts.append(f"{z.real:.6g}")
        else:
            parts.append(f"{z.real:.6g}{z.imag:+.6g}j")
    return "[" + ", ".join(parts) + "]"


def require_observable(
    A: ArrayLike, C: ArrayLike, what: str = "", tol: float | None = None
) -> None:
    """Raise :class:`~baselines.errors.NotObservableError` unless ``(A, C)`` is observable.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    what : str
        Purpose appended to the message, e.g. ``"for pole placement"``.
    tol : float, optional
        Rank tolerance of :func:`is_observable`.

    Raises
    ------
    NotObservableError
        Message ``"(A, C) must be observable <what>; got unobservable
        eigenvalue(s) [...]"``; the ``eigenvalues`` attribute holds them.

    Examples
    --------
    >>> try:
    ...     require_observable([[0.5, 0.0], [0.0, 2.0]], [[0.0, 1.0]], "for pole placement")
    ... except NotObservableError as exc:
    ...     print(exc, exc.eigenvalues)
    (A, C) must be observable for pole placement; got unobservable eigenvalue(s) [0.5] ((0.5+0j),)
    """
    A_arr, C_arr = _pair(A, C)
    if is_observable(A_arr, C_arr, tol):
        return
    purpose = f" {what}" if what else ""
    lam = unobservable_eigenvalues(A_arr, C_arr)
    if lam.size:
        actual = f"unobservable eigenvalue(s) {_format_eigs(lam)}"
    else:
        sigma = np.linalg.svd(observability_matrix(A_arr, C_arr), compute_uv=False)
        actual = (
            f"a numerically rank-deficient observability matrix (singular values "
            f"{np.array2string(sigma, precision=3)}) although every eigenvalue passes the PBH test"
        )
    raise NotObservableError(
        f"(A, C) must be observable{purpose}; got {actual}", tuple(complex(z) for z in lam)
    )


def require_detectable(
    A: ArrayLike, C: ArrayLike, what: str = "", tol: float | None = None
) -> None:
    """Raise :class:`~baselines.errors.NotDetectableError` unless ``(A, C)`` is detectable.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    what : str
        Purpose appended to the message, e.g. ``"for the Kalman filter"``.
    tol : float, optional
        PBH tolerance of :func:`unobservable_eigenvalues`.

    Raises
    ------
    NotDetectableError
        Message ``"(A, C) must be detectable <what>; got unobservable
        eigenvalue(s) with |lambda| >= 1 [...]"``.

    Examples
    --------
    >>> try:
    ...     require_detectable([[0.5, 0.0], [0.0, 2.0]], [[1.0, 0.0]])
    ... except NotDetectableError as exc:
    ...     print(exc)
    (A, C) must be detectable; got unobservable eigenvalue(s) with |lambda| >= 1 [2]
    """
    lam = _unstable(unobservable_eigenvalues(A, C, tol))
    if lam.size:
        purpose = f" {what}" if what else ""
        raise NotDetectableError(
            f"(A, C) must be detectable{purpose}; got unobservable eigenvalue(s) "
            f"with |lambda| >= 1 {_format_eigs(lam)}",
            tuple(complex(z) for z in lam),
        )
