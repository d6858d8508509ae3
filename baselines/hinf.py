"""H-infinity filter from the bounded-real lemma, and the H-infinity norm.

Plant, one disturbance ``w`` of bounded energy::

    x[k+1] = A x[k] + B u[k] + Bd w[k]
    y[k]   = C x[k] + D w[k]
    z[k]   = Cz x[k]                      (the signal to estimate, Cz = I by default)

The predictor observer ``x_hat[k+1|k] = A x_hat[k|k-1] + B u[k] + L (y[k] - C x_hat[k|k-1])``
has the error system ``e+ = (A - L C) e + (Bd - L D) w``, ``z_e = Cz e``, and
``||T_(w -> z_e)||_inf < gamma`` iff some ``P > 0`` and ``Y = P L`` satisfy::

    [ P              P A - Y C       P Bd - Y D ]
    [ (P A - Y C)^T  P - Cz^T Cz     0          ]  > 0.
    [ (P Bd - Y D)^T 0               gamma^2 I  ]

:func:`hinf_filter` minimises ``gamma^2`` over this LMI (or, with ``gamma`` given,
finds a feasible point at that level), then verifies the design independently
with :func:`hinf_norm` on the error system.

:func:`hinf_norm` is independent of the LMI: a frequency sweep gives a lower bound,
and the Hamiltonian test of Boyd-Balakrishnan / Bruinsma-Steinbuch, applied to the
bilinear (Cayley) transform of the discrete system, raises it until no frequency
exceeds it (see its docstring for the accuracy).

Examples
--------
>>> import numpy as np
>>> A, B, C = np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]])
>>> round(hinf_norm(A, B, C), 9)        # 1 / (1 - 0.5), attained at omega = 0
2.0
>>> round(peak_frequency([[-0.5]], [[1.0]], [[1.0]]), 9)   # attained at omega = pi
3.141592654
"""

from __future__ import annotations

import functools
import operator
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from baselines.arrays import readonly
from baselines.errors import InfeasibleDesignError
from baselines.lmi import (
    DEFAULT_SOLVER,
    PD_MARGIN,
    RESCALE_COND,
    SolveResult,
    attempt,
    congruence_scaling,
    positive_definite,
    solve,
    sym,
    value_of,
)
from baselines.luenberger import LuenbergerObserver, filter_gain_or_none
from baselines.observability import require_detectable
from baselines.validation import as_matrix, as_positive_float, as_square

__all__ = [
    "VERIFY_RTOL",
    "HinfDesign",
    "HinfFilter",
    "PeriodicHinfSolution",
    "bounded_real_lmi",
    "hinf_filter",
    "hinf_norm",
    "peak_frequency",
    "periodic_hinf_lmi",
    "verify_error_system",
]

FloatArray = NDArray[np.float64]

#: A design is rejected when the verified norm exceeds ``gamma * (1 + VERIFY_RTOL)``.
VERIFY_RTOL = 1e-3
#: Relative tolerance of :func:`hinf_norm` (``norm <= value * (1 + 2 * rtol)``).
NORM_RTOL = 1e-9
#: A is treated as not Schur (norm = inf) when its spectral radius is ``>= 1 - SCHUR_TOL``.
SCHUR_TOL = 1e-12
#: A Hamiltonian eigenvalue counts as imaginary when ``|Re| <= IMAG_TOL * max(1, |lambda|)``.
IMAG_TOL = 1e-8


# ---------------------------------------------------------------------------
# H-infinity norm
# ---------------------------------------------------------------------------


def _system(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike | None
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    A_arr = as_square("A", A)
    n = A_arr.shape[0]
    B_arr = as_matrix("B", B, (n, None))
    C_arr = as_matrix("C", C, (None, n))
    if D is None:
        D_arr = np.zeros((C_arr.shape[0], B_arr.shape[1]))
    else:
        D_arr = as_matrix("D", D, (C_arr.shape[0], B_arr.shape[1]))
    return A_arr, B_arr, C_arr, D_arr


def _sigma_max(
    A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, omega: FloatArray
) -> FloatArray:
    """Largest singular value of ``G(e^{j omega})`` for every entry of ``omega``."""
    n = A.shape[0]
    z = np.exp(1j * np.asarray(omega, dtype=np.float64))
    resolvent = z[:, None, None] * np.eye(n)[None] - A[None]
    G = C[None] @ np.linalg.solve(resolvent, np.broadcast_to(B, (z.size, *B.shape))) + D[None]
    return np.asarray(np.linalg.svd(G, compute_uv=False)[:, 0], dtype=np.float64)


def _imaginary_crossings(
    Ac: FloatArray, Bc: FloatArray, Cc: FloatArray, Dc: FloatArray, gamma: float
) -> FloatArray:
    """Frequencies ``Omega >= 0`` where ``gamma`` is a singular value of ``G_c(j Omega)``.

    The eigenvalues on the imaginary axis of the Hamiltonian of the continuous
    system ``(Ac, Bc, Cc, Dc)`` at level ``gamma > sigma_max(Dc)``.
    """
    p, m = Dc.shape
    R = gamma**2 * np.eye(m) - Dc.T @ Dc
    Rinv = np.linalg.inv(R)
    F = Ac + Bc @ Rinv @ Dc.T @ Cc
    H = np.block(
        [
            [F, Bc @ Rinv @ Bc.T],
            [-Cc.T @ (np.eye(p) + Dc @ Rinv @ Dc.T) @ Cc, -F.T],
        ]
    )
    lam = np.linalg.eigvals(H)
    imag = lam[np.abs(lam.real) <= IMAG_TOL * np.maximum(1.0, np.abs(lam))]
    return np.sort(np.unique(np.round(np.abs(imag.imag), 14)))


def _peak(
    A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray, rtol: float
) -> tuple[float, float]:
    """Return ``(norm, omega_peak)`` of a Schur-stable discrete system."""
    n = A.shape[0]
    if n == 0 or not np.any(B) or not np.any(C):
        return float(np.linalg.norm(D, 2)) if D.size else 0.0, 0.0
    # 1. Sweep: a uniform grid plus the angles of the poles (lightly damped peaks).
    poles = np.linalg.eigvals(A)
    angles = np.abs(np.angle(poles))
    width = np.maximum(1.0 - np.abs(poles), 1e-6)
    local = (angles[:, None] + width[:, None] * np.linspace(-2.0, 2.0, 9)[None]).ravel()
    grid = np.concatenate([np.linspace(0.0, np.pi, 257), angles, local])
    grid = np.unique(np.clip(grid, 0.0, np.pi))
    sig = _sigma_max(A, B, C, D, grid)
    best = int(np.argmax(sig))
    lower, omega = float(sig[best]), float(grid[best])
    if lower == 0.0:
        return 0.0, 0.0
    # 2. Hamiltonian test on the Cayley transform z = (1 + s) / (1 - s): the unit circle
    #    maps onto the imaginary axis with omega = 2 arctan(Omega); the norm is unchanged.
    W = np.linalg.inv(A + np.eye(n))
    Ac = (A - np.eye(n)) @ W
    Bc = np.sqrt(2.0) * W @ B
    Cc = np.sqrt(2.0) * C @ W
    Dc = D - C @ W @ B
    for _ in range(100):
        level = lower * (1.0 + 2.0 * rtol)
        crossings = _imaginary_crossings(Ac, Bc, Cc, Dc, level)
        if crossings.size == 0:
            break
        edges = np.concatenate([-crossings[::-1], crossings])
        mids = 0.5 * (edges[1:] + edges[:-1])
        mids = np.abs(mids)
        cand = 2.0 * np.arctan(mids)
        cand_sig = _sigma_max(A, B, C, D, cand)
        top = int(np.argmax(cand_sig))
        if cand_sig[top] <= lower * (1.0 + rtol):
            break  # the crossings are classification noise at this level
        lower, omega = float(cand_sig[top]), float(cand[top])
    # 3. Local refinement of the frequency (Brent on the bracket around the peak).
    step = np.pi / 256
    lo, hi = max(0.0, omega - step), min(np.pi, omega + step)
    res = minimize_scalar(
        lambda w: -float(_sigma_max(A, B, C, D, np.array([w]))[0]),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-12},
    )
    if -res.fun > lower:
        lower, omega = float(-res.fun), float(res.x)
    return lower, omega


def hinf_norm(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike | None = None, *, rtol: float = NORM_RTOL
) -> float:
    """H-infinity norm of the discrete system ``G(z) = C (z I - A)^-1 B + D``.

    The value returned is ``sigma_max(G(e^{j omega*}))`` at a frequency ``omega*``
    found as follows: a sweep of 257 uniform frequencies plus the pole angles
    (and a fan around each pole, width ``1 - |pole|``) gives a lower bound; the
    Hamiltonian of the Cayley-transformed system is then tested at
    ``lower * (1 + 2 rtol)``: any imaginary eigenvalue marks a frequency band
    where the gain exceeds that level, whose midpoints raise the lower bound
    (Bruinsma-Steinbuch iteration, quadratic convergence); a final bounded Brent
    search polishes ``omega*``.

    Accuracy: the value is attained (a true lower bound) and, when the loop ends
    with no imaginary Hamiltonian eigenvalue, no frequency has a gain above
    ``value * (1 + 2 rtol)``. Imaginary eigenvalues are recognised with the
    relative tolerance ``IMAG_TOL = 1e-8``, so very flat peaks are certified to
    about ``1e-8`` relative rather than ``2 rtol``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (q, n)
    D : array_like, shape (q, m), optional
        Zero when omitted.
    rtol : float
        Relative tolerance of the certificate (default ``1e-9``).

    Returns
    -------
    float
        The norm; ``inf`` when ``A`` is not Schur (spectral radius ``>= 1 - 1e-12``).

    Examples
    --------
    >>> hinf_norm([[1.5]], [[1.0]], [[1.0]])
    inf
    >>> round(hinf_norm([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0]]), 12)
    1.0
    """
    A_arr, B_arr, C_arr, D_arr = _system(A, B, C, D)
    rtol = as_positive_float("rtol", rtol)
    if A_arr.size and np.max(np.abs(np.linalg.eigvals(A_arr))) >= 1.0 - SCHUR_TOL:
        return float("inf")
    return _peak(A_arr, B_arr, C_arr, D_arr, rtol)[0]


def peak_frequency(
    A: ArrayLike,
    B: ArrayLike,
    C: ArrayLike,
    D: ArrayLike | None = None,
    *,
    dt: float | None = None,
    rtol: float = NORM_RTOL,
) -> float:
    """Frequency at which the H-infinity norm of a discrete system is attained.

    Use it for "the frequency where the Kalman error system has its peak gain":
    ``peak_frequency(A - L C, Bd - L D, np.eye(n))``.

    Parameters
    ----------
    A, B, C, D : array_like
        As in :func:`hinf_norm`.
    dt : float, optional
        Sampling period; when given the result is in rad/s (``omega / dt``).
    rtol : float
        As in :func:`hinf_norm`.

    Returns
    -------
    float
        ``omega*`` in rad/sample, in ``[0, pi]`` (rad/s when ``dt`` is given). When
        the gain is flat (e.g. a static system) the first maximiser found is returned.

    Raises
    ------
    ValueError
        If ``A`` is not Schur (the norm is infinite, no peak frequency exists).
    """
    A_arr, B_arr, C_arr, D_arr = _system(A, B, C, D)
    rtol = as_positive_float("rtol", rtol)
    rho = float(np.max(np.abs(np.linalg.eigvals(A_arr)))) if A_arr.size else 0.0
    if rho >= 1.0 - SCHUR_TOL:
        raise ValueError(
            f"A must be Schur stable for a peak frequency; got spectral radius {rho:.6g}"
        )
    omega = _peak(A_arr, B_arr, C_arr, D_arr, rtol)[1]
    if dt is not None:
        return omega / as_positive_float("dt", dt)
    return omega


# ---------------------------------------------------------------------------
# Bounded-real-lemma LMI and the H-infinity filter design
# ---------------------------------------------------------------------------


def bounded_real_lmi(
    P: cp.Expression,
    PF: cp.Expression,
    PH: cp.Expression,
    Cz: FloatArray,
    gamma_sq: cp.Expression | float,
) -> cp.Expression:
    """The Schur-form bounded-real block matrix of ``e+ = F e + H w``, ``z = Cz e``.

    ``[[P, PF, PH], [PF^T, P - Cz^T Cz, 0], [PH^T, 0, gamma_sq I]]``; it is ``> 0``
    (with ``P > 0``) iff ``F`` is Schur and ``||Cz (zI - F)^-1 H||_inf < sqrt(gamma_sq)``.

    Parameters
    ----------
    P : cvxpy Expression, shape (N, N)
        Lyapunov matrix (symmetric variable).
    PF : cvxpy Expression, shape (N, N)
        ``P F`` written affinely, e.g. ``P A - Y C``.
    PH : cvxpy Expression, shape (N, q)
        ``P H`` written affinely, e.g. ``P Bd - Y D``.
    Cz : ndarray, shape (r, N)
    gamma_sq : cvxpy scalar expression or float

    Returns
    -------
    cvxpy Expression, shape (2 N + q, 2 N + q)
    """
    N = P.shape[0]
    q = PH.shape[1]
    return cp.bmat(
        [
            [P, PF, PH],
            [PF.T, P - Cz.T @ Cz, np.zeros((N, q))],
            [PH.T, np.zeros((q, N)), gamma_sq * np.eye(q)],
        ]
    )


@dataclass(frozen=True)
class PeriodicHinfSolution:
    """Raw solution of :func:`periodic_hinf_lmi` (original coordinates).

    Attributes
    ----------
    L : ndarray, shape (M, n, p)
        Predictor gains ``L_j`` (block ``(j+1 mod M, j)`` of ``L_cyc``).
    P : ndarray, shape (M, n, n)
        Lyapunov blocks ``P_j``.
    gamma : float
        Certified level (optimal, or the requested one).
    result : SolveResult
        The final solve.
    passes : int
        1, or 2 when a rescaled pass was needed (see :mod:`baselines.lmi`).
    """

    L: FloatArray
    P: FloatArray
    gamma: float
    result: SolveResult
    passes: int


def _block_selectors(M: int, size: int) -> list[FloatArray]:
    eye = np.eye(M * size)
    return [eye[:, j * size : (j + 1) * size] for j in range(M)]


def _blockdiag(blocks: FloatArray) -> FloatArray:
    M, r, c = blocks.shape
    out = np.zeros((M * r, M * c))
    for j in range(M):
        out[j * r : (j + 1) * r, j * c : (j + 1) * c] = blocks[j]
    return out


def _hinf_pass(
    A_cyc: FloatArray,
    Bd_cyc: FloatArray,
    C_cyc: FloatArray,
    D_cyc: FloatArray,
    Cz_cyc: FloatArray,
    masks: NDArray[np.bool_],
    T: FloatArray,
    level: float | None,
) -> tuple[cp.Problem, list[cp.Variable], list[cp.Variable], cp.Variable | None]:
    """Bounded-real LMI in the coordinates ``x~ = blkdiag(T_j)^-1 x``."""
    M, p = masks.shape
    n = T.shape[1]
    T_cyc = _blockdiag(T)
    T_inv = np.linalg.inv(T_cyc)
    A_t, Bd_t, C_t, Cz_t = T_inv @ A_cyc @ T_cyc, T_inv @ Bd_cyc, C_cyc @ T_cyc, Cz_cyc @ T_cyc
    En, Ep = _block_selectors(M, n), _block_selectors(M, p)
    S = [np.diag(masks[j].astype(np.float64)) for j in range(M)]
    Ps = [cp.Variable((n, n), symmetric=True) for _ in range(M)]
    Ys = [cp.Variable((n, p)) for _ in range(M)]
    # reduce, not sum(): sum's start value 0 is not an Expression (mypy with cvxpy >= 1.9)
    blocks = [En[j] @ Ps[j] @ En[j].T for j in range(M)]
    P_cyc: cp.Expression = Ps[0] if M == 1 else functools.reduce(operator.add, blocks)
    if M == 1:
        Y_cyc = Ys[0] @ S[0]
    else:
        Y_cyc = sum(En[(j + 1) % M] @ Ys[j] @ S[j] @ Ep[j].T for j in range(M))
    gamma_sq: cp.Variable | float
    if level is None:
        gamma_sq = cp.Variable(nonneg=True)
        objective = cp.Minimize(gamma_sq)
    else:
        gamma_sq = level**2
        objective = cp.Minimize(0)
    lmi = bounded_real_lmi(
        P_cyc, P_cyc @ A_t - Y_cyc @ C_t, P_cyc @ Bd_t - Y_cyc @ D_cyc, Cz_t, gamma_sq
    )
    constraints = [positive_definite(lmi)] + [positive_definite(P, PD_MARGIN) for P in Ps]
    g_var = gamma_sq if isinstance(gamma_sq, cp.Variable) else None
    return cp.Problem(objective, constraints), Ps, Ys, g_var


def periodic_hinf_lmi(
    A_cyc: FloatArray,
    Bd_cyc: FloatArray,
    C_cyc: FloatArray,
    D_cyc: FloatArray,
    Cz_cyc: FloatArray,
    masks: NDArray[np.bool_],
    n: int,
    *,
    gamma: float | None = None,
    solver: str | None = None,
    what: str = "periodic_hinf_lmi",
) -> PeriodicHinfSolution:
    """Bounded-real LMI with block-diagonal ``P`` and a cyclic-pattern ``Y`` (shared solver).

    Solves the bounded-real LMI (as in :func:`hinf_filter`) for the error system
    ``e+ = (A_cyc - L_cyc C_cyc) e + (Bd_cyc - L_cyc D_cyc) w``, ``z = Cz_cyc e``
    with ``P_cyc = blkdiag(P_j)`` and block ``(j+1 mod M, j)`` of ``Y_cyc`` equal to
    ``Y_j S_j`` (``S_j = diag(masks[j])``), so ``L_j = P_(j+1)^-1 Y_j S_j``. With
    ``M = 1`` this is the LTI H-infinity filter. Two passes when needed (see
    :mod:`baselines.lmi`, "Scaling").

    Parameters
    ----------
    A_cyc : ndarray, shape (M n, M n)
    Bd_cyc : ndarray, shape (M n, q)
    C_cyc : ndarray, shape (M p, M n)
    D_cyc : ndarray, shape (M p, q)
    Cz_cyc : ndarray, shape (r, M n)
    masks : ndarray of bool, shape (M, p)
    n : int
        Plant order.
    gamma : float, optional
        Fixed level (feasibility problem) instead of minimising ``gamma^2``.
    solver : str, optional
    what : str
        Name used in messages.

    Returns
    -------
    PeriodicHinfSolution
    """
    M = masks.shape[0]
    T = np.broadcast_to(np.eye(n), (M, n, n)).copy()
    problem, Ps, Ys, g_var = _hinf_pass(A_cyc, Bd_cyc, C_cyc, D_cyc, Cz_cyc, masks, T, gamma)
    first = attempt(problem, (solver or DEFAULT_SOLVER).upper())
    passes = 1
    if first == cp.OPTIMAL and _max_cond(Ps) <= RESCALE_COND:
        result = SolveResult.from_problem(problem, first, (solver or DEFAULT_SOLVER).upper())
    else:
        if all(P.value is not None for P in Ps):
            T = congruence_scaling(np.stack([value_of(sym(P)) for P in Ps]))
        problem, Ps, Ys, g_var = _hinf_pass(A_cyc, Bd_cyc, C_cyc, D_cyc, Cz_cyc, masks, T, gamma)
        result = solve(problem, what=what, gamma=gamma, solver=solver)
        passes = 2
    P_t = np.stack([value_of(sym(P)) for P in Ps])
    S = [np.diag(masks[j].astype(np.float64)) for j in range(M)]
    L = np.stack(
        [
            T[(j + 1) % M] @ np.linalg.solve(P_t[(j + 1) % M], value_of(Ys[j]) @ S[j])
            for j in range(M)
        ]
    )
    L = L * masks[:, None, :]  # exact zeros on inactive columns (already zero: Y_j S_j)
    T_inv = np.linalg.inv(T)
    P = np.swapaxes(T_inv, 1, 2) @ P_t @ T_inv
    P = 0.5 * (P + np.swapaxes(P, 1, 2))
    if g_var is not None:
        gamma_out = float(np.sqrt(float(value_of(g_var))))
    else:
        assert gamma is not None
        gamma_out = gamma
    return PeriodicHinfSolution(L=L, P=P, gamma=gamma_out, result=result, passes=passes)


def _max_cond(Ps: list[cp.Variable]) -> float:
    worst = 0.0
    for P in Ps:
        if P.value is None:
            return float("inf")
        worst = max(worst, float(np.linalg.cond(value_of(sym(P)))))
    return worst


@dataclass(frozen=True)
class HinfDesign:
    """Result of :func:`hinf_filter` (arrays are read-only).

    Attributes
    ----------
    L : ndarray, shape (n, p)
        Predictor gain: ``x_hat[k+1|k] = A x_hat[k|k-1] + B u[k] + L (y[k] - C x_hat[k|k-1])``.
    K : ndarray, shape (n, p), or None
        Filter gain with ``A K = L`` (``None`` if ``A K = L`` has no solution).
    gamma : float
        The level certified by the LMI: ``||T_(w -> Cz e)||_inf < gamma``.
    P : ndarray, shape (n, n)
        The Lyapunov matrix of the LMI.
    status : str
        Solver status (``"optimal"``, or ``"optimal_inaccurate"`` after a warning).
    solver : str
        The solver whose solution was used.
    achieved : float
        The H-infinity norm of the error system with ``L``, computed by :func:`hinf_norm`.
    form : str
        ``"predictor"``: ``L`` is the primary gain.
    """

    L: FloatArray
    K: FloatArray | None
    gamma: float
    P: FloatArray
    status: str
    solver: str
    achieved: float
    form: str = field(default="predictor")


def hinf_filter(
    A: ArrayLike,
    C: ArrayLike,
    Bd: ArrayLike,
    D: ArrayLike,
    Cz: ArrayLike | None = None,
    gamma: float | None = None,
    *,
    solver: str | None = None,
) -> HinfDesign:
    """H-infinity predictor gain from the bounded-real-lemma LMI.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    Bd : array_like, shape (n, q)
        Disturbance input of the state equation.
    D : array_like, shape (p, q)
        Disturbance feedthrough to the measurement (the same ``w``).
    Cz : array_like, shape (r, n), optional
        Estimated signal ``z = Cz x``; the identity by default.
    gamma : float, optional
        When given, return a gain that achieves ``||T||_inf < gamma`` (feasibility
        problem) instead of minimising ``gamma^2``.
    solver : str, optional
        First solver, ``"CLARABEL"`` (default) or ``"SCS"``; see :mod:`baselines.lmi`.

    Returns
    -------
    HinfDesign

    Raises
    ------
    NotDetectableError
        If ``(A, C)`` is not detectable (no gain makes ``A - L C`` Schur).
    InfeasibleDesignError
        If the LMI is infeasible at the requested ``gamma``, no solver returns a
        solution, or the independent check fails (error system not Schur or its
        norm above ``gamma * (1 + 1e-3)``). ``status`` and ``gamma`` are attached.

    Notes
    -----
    The LMI is :func:`periodic_hinf_lmi` with one phase (the multirate observer
    uses the same code with ``M`` phases): strict LMIs with the margins of
    :mod:`baselines.lmi`, a second, rescaled pass when the first ``P`` is ill
    conditioned or the first solve is not ``optimal``. The bounded-real lemma is
    exact for a given ``L``, so the optimum is tight: ``achieved`` (the independent
    :func:`hinf_norm` of the error system) equals ``gamma`` up to the solver
    accuracy (``1.001306`` both, on the mass-spring-damper data).

    Examples
    --------
    >>> import numpy as np
    >>> design = hinf_filter([[0.5]], [[1.0]], [[1.0, 0.0]], [[0.0, 1.0]])
    >>> design.form, design.status
    ('predictor', 'optimal')
    >>> bool(design.achieved <= design.gamma * (1 + 1e-3))
    True
    """
    A_arr = as_square("A", A)
    n = A_arr.shape[0]
    C_arr = as_matrix("C", C, (None, n))
    p = C_arr.shape[0]
    Bd_arr = as_matrix("Bd", Bd, (n, None))
    q = Bd_arr.shape[1]
    D_arr = as_matrix("D", D, (p, q))
    Cz_arr = np.eye(n) if Cz is None else as_matrix("Cz", Cz, (None, n))
    level = None if gamma is None else as_positive_float("gamma", gamma)
    require_detectable(A_arr, C_arr, what="for the H-infinity filter")

    sol = periodic_hinf_lmi(
        A_arr,
        Bd_arr,
        C_arr,
        D_arr,
        Cz_arr,
        np.ones((1, p), dtype=bool),
        n,
        gamma=level,
        solver=solver,
        what="hinf_filter",
    )
    L, P_val, gamma_out, result = sol.L[0], sol.P[0], sol.gamma, sol.result
    achieved = verify_error_system(
        A_arr - L @ C_arr,
        Bd_arr - L @ D_arr,
        Cz_arr,
        gamma_out,
        what="hinf_filter",
        status=result.status,
    )
    K = filter_gain_or_none(A_arr, L)
    return HinfDesign(
        L=readonly(L),
        K=None if K is None else readonly(K),
        gamma=gamma_out,
        P=readonly(P_val),
        status=result.status,
        solver=result.solver,
        achieved=achieved,
    )


def verify_error_system(
    F: FloatArray, H: FloatArray, Cz: FloatArray, gamma: float, *, what: str, status: str
) -> float:
    """Check that ``F`` is Schur and ``||Cz (zI - F)^-1 H||_inf <= gamma (1 + VERIFY_RTOL)``.

    Parameters
    ----------
    F : ndarray, shape (N, N)
        Error-system state matrix (``A - L C``, or its cyclic version).
    H : ndarray, shape (N, w)
        Error-system disturbance input (``Bd - L D``).
    Cz : ndarray, shape (z, N)
        Estimated-signal output.
    gamma : float
        The bound the design claims.
    what : str
        Name of the design, used in the error message.
    status : str
        Solver status of the design, carried by the error.

    Returns
    -------
    float
        The computed norm.

    Raises
    ------
    InfeasibleDesignError
        With ``status = "verification_failed: <solver status>"``.
    """
    rho = float(np.max(np.abs(np.linalg.eigvals(F))))
    norm = hinf_norm(F, H, Cz)
    if rho >= 1.0 or norm > gamma * (1.0 + VERIFY_RTOL):
        raise InfeasibleDesignError(
            f"{what}: the designed error system must be Schur with norm <= gamma = {gamma:.6g}; "
            f"got spectral radius {rho:.6g} and norm {norm:.6g} (solver status {status!r})",
            status=f"verification_failed: {status}",
            gamma=gamma,
        )
    return norm


class HinfFilter(LuenbergerObserver):
    """Runner of an H-infinity predictor gain; returns ``x_hat[k|k]``.

    The predictor ``x_hat[k+1|k] = A x_hat[k|k-1] + B u[k] + L (y[k] - C x_hat[k|k-1])``
    is realised as the consistent measurement update
    ``x_hat[k|k] = x_hat[k|k-1] + K (y[k] - C x_hat[k|k-1])`` with ``A K = L``, followed
    by ``x_hat[k+1|k] = A x_hat[k|k] + B u[k]`` (this is
    :class:`~baselines.luenberger.LuenbergerObserver`); the predictions are exactly
    those of the H-infinity predictor, and the scored ``x_hat[k|k]`` is their
    measurement update. An unsampled channel (mask False) gives no correction.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    L : array_like, shape (n, p), or HinfDesign
        Predictor gain (e.g. ``hinf_filter(...).L``) or the design itself.
    x0 : array_like, shape (n,), optional
        Initial prediction ``x_hat[0|-1]`` (zeros by default).
    Q, R, G, P0 : array_like, optional
        The nominal Gaussian noise model: given ``Q`` and ``R``,
        ``filter(..., return_cov=True)`` reports the exact error covariance of
        the gain recursion (:class:`~baselines.luenberger.GainObserver`).

    Raises
    ------
    ValueError
        If ``A K = L`` has no exact solution (``A`` singular and ``L`` outside its
        range): the H-infinity predictor then has no filter form.

    Examples
    --------
    >>> import numpy as np
    >>> obs = HinfFilter([[0.5]], [[1.0]], [[1.0]], [[0.25]])
    >>> obs.K.tolist(), obs.form
    ([[0.5]], 'predictor')
    >>> obs.step([2.0], [0.0])        # 0 + 0.5 * (2 - 0)
    array([1.])
    """

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        L: ArrayLike | HinfDesign,
        x0: ArrayLike | None = None,
        *,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        G: ArrayLike | None = None,
        P0: ArrayLike | None = None,
    ) -> None:
        gain = L.L if isinstance(L, HinfDesign) else L
        super().__init__(A, B, C, gain, x0, Q=Q, R=R, G=G, P0=P0)
