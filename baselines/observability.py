"""Observability, detectability and (by duality) stabilisability tests.

Every test rests on one computation, the orthogonal **observability staircase**
(the Kalman observability decomposition by orthogonal transformations, as in
SLICOT's ``TB01UD`` on the dual pair): an orthogonal change of coordinates that
brings ``(A, C)`` to

    A ~ [[A_o, *], [0, A_uo]],   C ~ [C_o, 0],   (A_o, C_o) observable,

one SVD rank decision per step. ``(A, C)`` is observable when the unobservable
part ``A_uo`` is empty (:func:`is_observable`); the unobservable modes are the
eigenvalues of ``A_uo``, the ``lambda`` with ``rank [lambda I - A; C] < n`` (the
PBH test; :func:`unobservable_eigenvalues`); ``(A, C)`` is detectable (discrete
time) when every one of them has ``|lambda| < 1`` (:func:`is_detectable`).
Stabilisability is the dual: the unobservable modes of ``(A^T, B^T)``.

Tolerance. A staircase singular value counts towards the rank when it exceeds
``tol``, by default ``sqrt(eps) * max(1, ||A||_2, ||C||_2)``, the same for every
test (so ``is_observable(A, C)`` holds exactly when
``unobservable_eigenvalues(A, C)`` is empty). The staircase forms no powers of
``A`` and no eigenvalues, so an exactly hidden mode leaves singular values of
order ``eps ||A||`` times the conditioning of the data, far below ``tol``, even
when it is defective: a Jordan block of size ``k`` splits its computed
eigenvalues by ``eps^(1/k)``, which defeats a rank test with a tolerance near
``eps`` (on the observability matrix, whose powers of ``A`` amplify the rounding)
but not the staircase. A *near*-unobservable mode, with a margin below ``tol``,
counts as unobservable: any observer of it needs a gain of order
``1 / margin``.

Eigenvalues of ``A_uo`` closer than ``sqrt(eps) * max(1, ||A_uo||_2)``
(transitively) are merged into their centroid, which is accurate to ``O(eps)``
(the trace of a cluster is well conditioned), and reported once. The copies of
a defective eigenvalue that stay apart sum to ``k lambda + O(eps)``, so at least
one of them has ``|lambda_i| >= |lambda| - O(eps)``: a hidden defective mode on
or outside the unit circle always fails :func:`is_detectable`.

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

from baselines.errors import NotDetectableError, NotObservableError
from baselines.validation import as_matrix, as_square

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


def _default_tol(A: FloatArray, C: FloatArray) -> float:
    """``sqrt(eps) * max(1, ||A||_2, ||C||_2)``, the default rank tolerance of every test."""
    c_norm = float(np.linalg.norm(C, 2)) if C.size else 0.0
    return _SQRT_EPS * max(1.0, float(np.linalg.norm(A, 2)) if A.size else 0.0, c_norm)


def _unobservable_block(A: FloatArray, C: FloatArray, tol: float) -> FloatArray:
    """The unobservable part of ``(A, C)`` by the orthogonal observability staircase.

    Orthogonal transformations only (no powers of ``A``, no eigenvalues), as in
    the staircase of SLICOT's ``TB01UD`` applied to the dual pair. Start with
    ``X = C`` and the whole state space. At each step the SVD ``X^T = U diag(s)
    V^T`` splits the remaining coordinates into the ``r`` directions with ``s >
    tol``, which ``X`` observes, and the rest; in the rotated coordinates::

        U^T A_rest U = [[A_11, A_12],
                        [A_21, A_22]]     (A_11 of shape (r, r))

    the rest is seen only through ``A_12`` (its coupling into the observed
    directions), so the next step takes ``X = A_12`` and ``A_rest = A_22``. It
    stops when ``r = 0`` (``A_rest`` is the unobservable part) or when nothing
    remains (observable). Every quantity is a product of orthogonal matrices
    with the data, so an exactly hidden block stays hidden to ``O(eps ||A||)``
    however defective it is; only the eigenvalues of the returned block see the
    ``eps^(1/k)`` split of a Jordan block of size ``k``.

    Returns
    -------
    ndarray, shape (n_u, n_u)
        ``A`` on the unobservable subspace, in an orthonormal basis of it
        (``n_u = 0``: ``(A, C)`` is observable at ``tol``).
    """
    A_rest, X = A, C
    while A_rest.shape[0]:
        if X.size == 0:
            return A_rest
        U, s, _ = np.linalg.svd(X.T, full_matrices=True)
        r = int(np.sum(s > tol))
        if r == 0:
            return A_rest
        A_rot = U.T @ A_rest @ U
        A_rest, X = A_rot[r:, r:], A_rot[:r, r:]
    return A_rest


def is_observable(A: ArrayLike, C: ArrayLike, tol: float | None = None) -> bool:
    """Whether ``(A, C)`` is observable, by the orthogonal observability staircase.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    tol : float, optional
        Rank tolerance of the staircase steps: a singular value above ``tol``
        adds an observed direction. Default ``sqrt(eps) * max(1, ||A||_2,
        ||C||_2)``, the same as :func:`unobservable_eigenvalues`, so that
        ``is_observable(A, C)`` holds exactly when no eigenvalue is listed there.

    Returns
    -------
    bool
    """
    A_arr, C_arr = _pair(A, C)
    tol = _default_tol(A_arr, C_arr) if tol is None else float(tol)
    return _unobservable_block(A_arr, C_arr, tol).shape[0] == 0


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
    """Eigenvalues of the unobservable part of ``(A, C)`` (they fail the PBH test).

    The unobservable part ``A_uo`` comes from the orthogonal observability
    staircase (see :func:`is_observable`); its eigenvalues are those ``lambda``
    with ``rank [lambda I - A; C] < n``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    tol : float, optional
        Rank tolerance of the staircase steps. Default ``sqrt(eps) * max(1,
        ||A||_2, ||C||_2)``.

    Returns
    -------
    ndarray of complex, shape (r,)
        The eigenvalues of ``A_uo`` (copies closer than ``sqrt(eps) * max(1,
        ||A_uo||_2)`` merged into their centroid and listed once), sorted by
        decreasing modulus; empty if ``(A, C)`` is observable at ``tol``.

    Examples
    --------
    >>> unobservable_eigenvalues([[1.0, 1.0], [0.0, 1.0]], [[1.0, 0.0]])
    array([], dtype=complex128)
    >>> unobservable_eigenvalues([[1.0, 1.0], [0.0, 1.0]], [[0.0, 1.0]])
    array([1.+0.j])
    """
    A_arr, C_arr = _pair(A, C)
    tol = _default_tol(A_arr, C_arr) if tol is None else float(tol)
    A_uo = _unobservable_block(A_arr, C_arr, tol)
    bad: list[complex] = []
    if A_uo.shape[0]:
        centroids, radius = _eigen_clusters(A_uo)
        for lam in centroids:
            if abs(lam.imag) <= radius:
                bad.append(complex(lam.real, 0.0))
            elif lam.imag > 0:  # listed with its conjugate partner (A is real)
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
    lam = unobservable_eigenvalues(A, C, tol)
    if lam.size:
        purpose = f" {what}" if what else ""
        raise NotObservableError(
            f"(A, C) must be observable{purpose}; got unobservable eigenvalue(s) "
            f"{_format_eigs(lam)}",
            tuple(complex(z) for z in lam),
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
