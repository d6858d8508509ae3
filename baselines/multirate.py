"""Multirate periodic observer by cyclic reformulation (Okajima, Hosoe, Hagiwara 2023).

Sensing model: sensor ``i`` is sampled when
``(k - offset_i) mod period_i == 0``; the schedule repeats with the frame period
``M = lcm(period_i)``; at phase ``j = k mod M`` the active sensors are
``masks[j]`` and ``S_j = diag(masks[j])``. The plant is::

    x[k+1] = A x[k] + B u[k] + Bw w[k]
    y[k]   = S_j (C x[k] + D v[k])

and the periodic predictor observer is
``x_hat[k+1] = A x_hat[k] + B u[k] + L_j (y[k] - S_j C x_hat[k])`` with ``L_j`` zero
on the columns of inactive sensors.

Cyclic reformulation
--------------------
The ``M``-periodic system becomes an LTI system of dimension ``M n``: block
``(j+1 mod M, j)`` of ``A_cyc`` is ``A`` (so ``A`` sits in block ``(0, M-1)`` and
in the sub-diagonal blocks), ``B_cyc`` has the same pattern with ``B``;
``C_cyc = blkdiag(S_0 C, ..., S_(M-1) C)`` and ``D_cyc = blkdiag(S_j D)``. A
cyclic signal carries the value at time ``k`` in block ``k mod M``. The observer
gain has the cyclic pattern: block ``(j+1, j)`` of ``L_cyc`` is ``L_j``.

Design
------
:func:`multirate_observer` solves the bounded-real LMI (as in
:func:`baselines.hinf.hinf_filter`) on the cyclic error system
``e+ = (A_cyc - L_cyc C_cyc) e + [B_cyc, -L_cyc D_cyc] [w; v]`` with the
block-diagonal (periodic) Lyapunov matrix ``P_cyc = blkdiag(P_j)`` and
``Y_cyc = P_cyc L_cyc`` in the cyclic pattern (block ``(j+1, j)`` is
``Y_j S_j``); then ``L_j = P_(j+1)^-1 Y_j S_j`` (``P_(j+1)`` because ``L_j`` forms
the state of phase ``j+1``), exactly zero on inactive columns. ``gamma`` is the
optimal l2-induced norm from ``(w, v)`` to the estimation error ``e``; the design
is verified with :func:`~baselines.hinf.hinf_norm` on the cyclic error system and
by the spectral radius of the monodromy matrix.

:func:`periodic_kalman_lmi` is the min-trace LMI of the Kalman filter on
the same cyclic reformulation, a convex cross-check of
:func:`baselines.kalman_designs.periodic_kalman`.

Examples
--------
>>> sensor_masks([2, 3]).astype(int)
array([[1, 1],
       [0, 0],
       [1, 0],
       [0, 1],
       [1, 0],
       [0, 0]])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, overload

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.arrays import readonly
from baselines.errors import DimensionError
from baselines.hinf import periodic_hinf_lmi, verify_error_system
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
from baselines.luenberger import GainObserver, filter_gain_or_none, predictor_to_filter_gain
from baselines.observability import require_detectable
from baselines.validation import as_covariance, as_mask, as_matrix, as_positive_int, as_square

__all__ = [
    "CyclicSystem",
    "MultirateDesign",
    "PeriodicKalmanLMIDesign",
    "PeriodicObserver",
    "cyclic_error_system",
    "cyclic_reformulation",
    "monodromy_matrix",
    "multirate_observer",
    "periodic_kalman_lmi",
    "sensor_masks",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def sensor_masks(periods: Sequence[int], offsets: Sequence[int] | None = None) -> BoolArray:
    """Periodic sampling schedule: sensor ``i`` sampled when ``(k - offsets[i]) % periods[i] == 0``.

    Parameters
    ----------
    periods : sequence of int, length p
        Sampling period of each sensor, in base steps (``>= 1``).
    offsets : sequence of int, length p, optional
        Step of the first sample of each sensor (zeros by default; taken modulo
        the period).

    Returns
    -------
    masks : ndarray of bool, shape (M, p)
        ``masks[j, i]`` says whether sensor ``i`` is sampled at phase ``j``, with
        ``M = lcm(periods)``.

    Examples
    --------
    >>> sensor_masks([1, 2], offsets=[0, 1]).astype(int)
    array([[1, 0],
           [1, 1]])
    """
    if isinstance(periods, (int, np.integer)):
        periods = [int(periods)]
    per = [as_positive_int(f"periods[{i}]", v) for i, v in enumerate(periods)]
    if not per:
        raise DimensionError("periods must hold at least one sensor period; got an empty sequence")
    if offsets is None:
        off = [0] * len(per)
    else:
        if len(offsets) != len(per):
            raise DimensionError(
                f"offsets must have the length of periods ({len(per)}); got length {len(offsets)}"
            )
        off = [as_positive_int(f"offsets[{i}]", v, minimum=0) for i, v in enumerate(offsets)]
    M = math.lcm(*per)
    k = np.arange(M)[:, None]
    return np.asarray((k - np.array(off)[None]) % np.array(per)[None] == 0)


def _as_masks(masks: ArrayLike, p: int) -> BoolArray:
    arr = as_mask("masks", masks, (None, p))
    if arr.shape[0] < 1:
        raise DimensionError(
            f"masks must have at least one phase, shape (M, {p}); got shape {arr.shape}"
        )
    return arr


def _as_sampled_pair(
    A: ArrayLike, C: ArrayLike, masks: ArrayLike
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Validated ``A`` (n, n), ``C`` (p, n) and sampling schedule ``masks`` (M, p)."""
    A_arr = as_square("A", A)
    C_arr = as_matrix("C", C, (None, A_arr.shape[0]))
    return A_arr, C_arr, _as_masks(masks, C_arr.shape[0])


@dataclass(frozen=True)
class CyclicSystem:
    """Cyclic reformulation of an ``M``-periodic sampled system (arrays read-only).

    Attributes
    ----------
    A_cyc : ndarray, shape (M n, M n)
    B_cyc : ndarray, shape (M n, M m)
    C_cyc : ndarray, shape (M p, M n)
    D_cyc : ndarray, shape (M p, M q)
    M : int
        Period (number of phases).
    """

    A_cyc: FloatArray
    B_cyc: FloatArray
    C_cyc: FloatArray
    D_cyc: FloatArray
    M: int


def _shift(M: int) -> FloatArray:
    """Cyclic shift ``Z`` with ``Z[(j+1) % M, j] = 1``."""
    Z = np.zeros((M, M))
    Z[(np.arange(M) + 1) % M, np.arange(M)] = 1.0
    return Z


def _blkdiag(blocks: Sequence[FloatArray]) -> FloatArray:
    rows = sum(b.shape[0] for b in blocks)
    cols = sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r : r + b.shape[0], c : c + b.shape[1]] = b
        r += b.shape[0]
        c += b.shape[1]
    return out


def cyclic_reformulation(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, masks: ArrayLike
) -> CyclicSystem:
    """Cyclic reformulation of ``x+ = A x + B u``, ``y = S_j (C x + D v)``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
        Input (or disturbance) matrix; block ``(j+1 mod M, j)`` of ``B_cyc``.
    C : array_like, shape (p, n)
    D : array_like, shape (p, q)
        Measurement-noise matrix; ``D_cyc = blkdiag(S_j D)``.
    masks : array_like of bool, shape (M, p)
        Sampling schedule, e.g. from :func:`sensor_masks`.

    Returns
    -------
    CyclicSystem

    Examples
    --------
    >>> cyc = cyclic_reformulation([[2.0]], [[1.0]], [[1.0]], [[1.0]], [[True], [False]])
    >>> cyc.A_cyc
    array([[0., 2.],
           [2., 0.]])
    >>> cyc.C_cyc
    array([[1., 0.],
           [0., 0.]])
    """
    A_arr, C_arr, mask_arr = _as_sampled_pair(A, C, masks)
    (p, n), M = C_arr.shape, mask_arr.shape[0]
    B_arr = as_matrix("B", B, (n, None))
    D_arr = as_matrix("D", D, (p, None))
    Z = _shift(M)
    S = [np.diag(mask_arr[j].astype(np.float64)) for j in range(M)]
    return CyclicSystem(
        A_cyc=readonly(np.kron(Z, A_arr)),
        B_cyc=readonly(np.kron(Z, B_arr)),
        C_cyc=readonly(_blkdiag([S[j] @ C_arr for j in range(M)])),
        D_cyc=readonly(_blkdiag([S[j] @ D_arr for j in range(M)])),
        M=M,
    )


def _cyclic_gain(L: FloatArray) -> FloatArray:
    """Cyclic-pattern matrix with block ``(j+1 mod M, j)`` equal to ``L[j]``."""
    M, n, p = L.shape
    out = np.zeros((M * n, M * p))
    for j in range(M):
        r = ((j + 1) % M) * n
        out[r : r + n, j * p : (j + 1) * p] = L[j]
    return out


def _as_periodic_gain(name: str, L: ArrayLike, M: int, n: int, p: int) -> FloatArray:
    arr = np.asarray(L, dtype=np.float64)
    if arr.shape != (M, n, p):
        raise DimensionError(f"{name} must have shape ({M}, {n}, {p}); got shape {arr.shape}")
    return arr


def cyclic_error_system(
    A: ArrayLike, Bw: ArrayLike, C: ArrayLike, D: ArrayLike, L: ArrayLike, masks: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Cyclic error system of the periodic observer with gains ``L``.

    ``e+ = F e + H [w; v]`` with ``F = A_cyc - L_cyc C_cyc`` and
    ``H = [B_cyc, -L_cyc D_cyc]`` (``B_cyc`` built from ``Bw``).

    Parameters
    ----------
    A, Bw, C, D, masks : array_like
        As in :func:`multirate_observer`.
    L : array_like, shape (M, n, p)
        Predictor gains per phase.

    Returns
    -------
    F : ndarray, shape (M n, M n)
    H : ndarray, shape (M n, M (q_w + q_v))
    """
    cyc = cyclic_reformulation(A, Bw, C, D, masks)
    n = as_square("A", A).shape[0]
    p = as_matrix("C", C, (None, n)).shape[0]
    L_cyc = _cyclic_gain(_as_periodic_gain("L", L, cyc.M, n, p))
    F = cyc.A_cyc - L_cyc @ cyc.C_cyc
    H = np.hstack([cyc.B_cyc, -L_cyc @ cyc.D_cyc])
    return F, H


def monodromy_matrix(A: ArrayLike, C: ArrayLike, L: ArrayLike, masks: ArrayLike) -> FloatArray:
    """Monodromy ``(A - L_(M-1) S_(M-1) C) ... (A - L_0 S_0 C)`` of the periodic error system.

    The periodic observer is stable iff this matrix is Schur.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    L : array_like, shape (M, n, p) or (n, p)
        Predictor-form gains per phase.
    masks : array_like of bool, shape (M, p)
        Active sensors per phase (``S_j = diag(masks[j])``).

    Returns
    -------
    ndarray, shape (n, n)
    """
    A_arr, C_arr, mask_arr = _as_sampled_pair(A, C, masks)
    (p, n), M = C_arr.shape, mask_arr.shape[0]
    L_arr = _as_periodic_gain("L", L, M, n, p)
    Phi = np.eye(n)
    for j in range(M):
        Phi = (A_arr - L_arr[j] @ np.diag(mask_arr[j].astype(np.float64)) @ C_arr) @ Phi
    return Phi


@dataclass(frozen=True)
class MultirateDesign:
    """Result of :func:`multirate_observer` (arrays are read-only).

    Attributes
    ----------
    L : ndarray, shape (M, n, p)
        Predictor gains per phase ``j = k mod M``; columns of sensors inactive at
        phase ``j`` are exactly zero.
    K : ndarray, shape (M, n, p), or None
        Filter gains with ``A K_j = L_j`` (``None`` if ``A`` is singular and some
        ``L_j`` lies outside its range).
    gamma : float
        Optimal l2-induced norm from ``(w, v)`` to the error ``e`` certified by the LMI.
    P : ndarray, shape (M, n, n)
        Periodic Lyapunov matrices ``P_j``.
    status : str
        Solver status.
    solver : str
        Solver used.
    achieved : float
        H-infinity norm of the cyclic error system, from :func:`~baselines.hinf.hinf_norm`.
    spectral_radius : float
        Spectral radius of the monodromy matrix (``< 1``).
    masks : ndarray of bool, shape (M, p)
        The schedule the gains were designed for.
    form : str
        ``"predictor"``.
    """

    L: FloatArray
    K: FloatArray | None
    gamma: float
    P: FloatArray
    status: str
    solver: str
    achieved: float
    spectral_radius: float
    masks: BoolArray
    form: str = field(default="predictor")


def _selectors(M: int, size: int) -> list[FloatArray]:
    """Block selectors ``E_j`` of shape ``(M size, size)``."""
    eye = np.eye(M * size)
    return [eye[:, j * size : (j + 1) * size] for j in range(M)]


def multirate_observer(
    A: ArrayLike,
    Bw: ArrayLike,
    C: ArrayLike,
    D: ArrayLike,
    masks: ArrayLike,
    *,
    solver: str | None = None,
) -> MultirateDesign:
    """Periodic observer minimising the l2-induced norm (noise -> error), by LMI.

    Parameters
    ----------
    A : array_like, shape (n, n)
    Bw : array_like, shape (n, q_w)
        Process-noise input (weight it by the noise level, e.g. ``0.2 * B``).
    C : array_like, shape (p, n)
    D : array_like, shape (p, q_v)
        Measurement-noise matrix (weighted likewise, e.g. ``0.05 * I``).
    masks : array_like of bool, shape (M, p)
        Sampling schedule (:func:`sensor_masks`).
    solver : str, optional
        First solver (see :mod:`baselines.lmi`).

    Returns
    -------
    MultirateDesign

    Raises
    ------
    NotDetectableError
        If the cyclic pair ``(A_cyc, C_cyc)`` is not detectable (no periodic gain
        stabilises the error).
    InfeasibleDesignError
        If the LMI has no solution, or the independent check fails (monodromy not
        Schur, or the cyclic norm above ``gamma (1 + 1e-3)``).

    Examples
    --------
    >>> design = multirate_observer([[0.9]], [[1.0]], [[1.0]], [[1.0]], [[True], [False]])
    >>> design.L[1].tolist()     # sensor inactive at phase 1
    [[0.0]]
    >>> bool(design.achieved <= design.gamma * (1 + 1e-3)), design.form
    (True, 'predictor')
    """
    A_arr, C_arr, mask_arr = _as_sampled_pair(A, C, masks)
    (p, n), M = C_arr.shape, mask_arr.shape[0]
    Bw_arr = as_matrix("Bw", Bw, (n, None))
    D_arr = as_matrix("D", D, (p, None))
    cyc = cyclic_reformulation(A_arr, Bw_arr, C_arr, D_arr, mask_arr)
    require_detectable(
        cyc.A_cyc, cyc.C_cyc, what="for the multirate observer (cyclic reformulation)"
    )

    Bd_cyc = np.hstack([cyc.B_cyc, np.zeros((M * n, cyc.D_cyc.shape[1]))])
    D_full = np.hstack([np.zeros((M * p, cyc.B_cyc.shape[1])), cyc.D_cyc])
    sol = periodic_hinf_lmi(
        cyc.A_cyc,
        Bd_cyc,
        cyc.C_cyc,
        D_full,
        np.eye(M * n),
        mask_arr,
        n,
        solver=solver,
        what="multirate_observer",
    )
    L, P_val, gamma, result = sol.L, sol.P, sol.gamma, sol.result
    F, H = cyclic_error_system(A_arr, Bw_arr, C_arr, D_arr, L, mask_arr)
    achieved = verify_error_system(
        F, H, np.eye(M * n), gamma, what="multirate_observer", status=result.status
    )
    rho = float(np.max(np.abs(np.linalg.eigvals(monodromy_matrix(A_arr, C_arr, L, mask_arr)))))
    K = filter_gain_or_none(A_arr, L)
    masks_out = mask_arr.copy()
    masks_out.setflags(write=False)
    return MultirateDesign(
        L=readonly(L),
        K=None if K is None else readonly(K),
        gamma=gamma,
        P=readonly(P_val),
        status=result.status,
        solver=result.solver,
        achieved=achieved,
        spectral_radius=rho,
        masks=masks_out,
    )


def _psd_factor(M: FloatArray) -> FloatArray:
    """A factor ``F`` with ``F F^T = M`` for a symmetric PSD ``M`` (eigendecomposition)."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    return np.asarray(V * np.sqrt(np.clip(w, 0.0, None))[None, :], dtype=np.float64)


@dataclass(frozen=True)
class PeriodicKalmanLMIDesign:
    """Result of :func:`periodic_kalman_lmi` (arrays are read-only).

    Attributes
    ----------
    L : ndarray, shape (M, n, p)
        Predictor gains ``L_j = X_(j+1)^-1 Y_j S_j`` (zero on inactive columns).
    K : ndarray, shape (M, n, p), or None
        Filter gains with ``A K_j = L_j``.
    P_prior : ndarray, shape (M, n, n)
        ``P_j = X_j^-1``, the prior covariance ``P[k|k-1]`` at phase ``j``.
    trace : float
        ``sum_j trace P_j`` (the optimal value, up to the solver's accuracy).
    status, solver : str
    form : str
        ``"predictor"``.
    """

    L: FloatArray
    K: FloatArray | None
    P_prior: FloatArray
    trace: float
    status: str
    solver: str
    form: str = field(default="predictor")


def periodic_kalman_lmi(
    A: ArrayLike,
    C: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    masks: ArrayLike,
    G: ArrayLike | None = None,
    *,
    solver: str | None = None,
) -> PeriodicKalmanLMIDesign:
    """Periodic Kalman gains from the min-trace LMI on the cyclic reformulation.

    With ``X = blkdiag(X_j)`` (``X_j = P_j^-1``) and ``Y`` in the cyclic pattern
    (block ``(j+1, j)`` equal to ``Y_j S_j``), minimise ``sum_j trace W_j`` subject to
    ``[[W_j, I], [I, X_j]] >= 0`` and::

        [ X                X A_cyc - Y C_cyc   X G_cyc Q^1/2   -Y R_cyc^1/2 ]
        [ *                X                   0               0            ]  >= 0
        [ *                *                   I               0            ]
        [ *                *                   *               I            ]

    whose Schur complement is ``P >= F P F^T + G Q G^T + L R L^T`` with
    ``F = A_cyc - L C_cyc``: the minimal such ``P`` is the periodic Riccati solution
    and ``L = X^-1 Y`` is the periodic Kalman predictor gain. ``W_j`` can be taken
    block-diagonal because ``X^-1`` is. These LMIs are non-strict (the optimum is on
    the boundary); only ``X_j >= PD_MARGIN I`` carries a margin.

    Numerics: ``P`` is often badly conditioned (``1e5`` on the IEEE Access plant),
    so the LMI is solved a second time in the periodic coordinates
    ``x~_j = X_j^1/2 x_j`` of the first solution when needed (see
    :mod:`baselines.lmi`). Accuracy: the objective is stationary in ``L`` at the
    optimum, so with a relative solver accuracy ``eps`` (``1e-8``) ``P`` is accurate
    to about ``eps`` and the gains only to about ``sqrt(eps)``, relative to the
    largest entry.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    Q : array_like, shape (g, g)
        Process-noise covariance.
    R : array_like, shape (p, p)
        Measurement-noise covariance (positive definite; only the active block
        ``S_j R S_j`` of each phase is used).
    masks : array_like of bool, shape (M, p)
    G : array_like, shape (n, g), optional
        Process-noise input (identity by default, then ``g = n``).
    solver : str, optional

    Returns
    -------
    PeriodicKalmanLMIDesign

    Raises
    ------
    NotDetectableError
        If the cyclic pair ``(A_cyc, C_cyc)`` is not detectable.
    InfeasibleDesignError
        If the LMI is not solved to optimality.
    """
    A_arr, C_arr, mask_arr = _as_sampled_pair(A, C, masks)
    (p, n), M = C_arr.shape, mask_arr.shape[0]
    G_arr = np.eye(n) if G is None else as_matrix("G", G, (n, None))
    Q_arr = as_covariance("Q", Q, G_arr.shape[1])
    R_arr = as_covariance("R", R, p, definite=True)
    noise_in = G_arr @ _psd_factor(Q_arr)
    cyc = cyclic_reformulation(A_arr, noise_in, C_arr, np.linalg.cholesky(R_arr), mask_arr)
    require_detectable(cyc.A_cyc, cyc.C_cyc, what="for the periodic Kalman LMI")

    first = (solver or DEFAULT_SOLVER).upper()
    T = np.broadcast_to(np.eye(n), (M, n, n)).copy()
    problem, Xs, Ys = _kalman_lmi_problem(cyc, mask_arr, T)
    status = attempt(problem, first)
    if status == cp.OPTIMAL and _max_cond(Xs) <= RESCALE_COND:
        result = SolveResult.from_problem(problem, status, first)
    else:
        # Second pass in the periodic coordinates x~_j = T_j^-1 x_j with T_j = X_j^-1/2
        # of the first pass: X~ is then close to I, so the condition number of P
        # (1e5 on the IEEE Access plant) no longer limits the accuracy of P and L.
        if all(X.value is not None for X in Xs):
            T = congruence_scaling(np.stack([value_of(sym(X)) for X in Xs]))
        problem, Xs, Ys = _kalman_lmi_problem(cyc, mask_arr, T)
        result = solve(problem, what="periodic_kalman_lmi", solver=solver)
    X_val = np.stack([value_of(sym(X)) for X in Xs])
    P_prior = T @ np.linalg.inv(X_val) @ np.swapaxes(T, 1, 2)
    P_prior = 0.5 * (P_prior + np.swapaxes(P_prior, 1, 2))
    S = [np.diag(mask_arr[j].astype(np.float64)) for j in range(M)]
    L = np.stack(
        [
            T[(j + 1) % M] @ np.linalg.solve(X_val[(j + 1) % M], value_of(Ys[j]) @ S[j])
            for j in range(M)
        ]
    )
    L = L * mask_arr[:, None, :]
    K = filter_gain_or_none(A_arr, L)
    return PeriodicKalmanLMIDesign(
        L=readonly(L),
        K=None if K is None else readonly(K),
        P_prior=readonly(P_prior),
        trace=float(np.trace(P_prior, axis1=1, axis2=2).sum()),
        status=result.status,
        solver=result.solver,
    )


def _max_cond(Xs: list[cp.Variable]) -> float:
    worst = 0.0
    for X in Xs:
        if X.value is None:
            return float("inf")
        worst = max(worst, float(np.linalg.cond(value_of(sym(X)))))
    return worst


def _kalman_lmi_problem(
    cyc: CyclicSystem, masks: BoolArray, T: FloatArray
) -> tuple[cp.Problem, list[cp.Variable], list[cp.Variable]]:
    """Min-trace LMI in the periodic coordinates ``x~_j = T_j^-1 x_j``.

    ``cyc`` holds ``(A_cyc, G_cyc Q^1/2, C_cyc, R_cyc^1/2)``. In the new coordinates
    ``X~_j = T_j^T X_j T_j``, ``Y~ = T^T Y`` and ``trace P_j = trace(T_j P~_j T_j^T)``.
    """
    M, p = masks.shape
    n = T.shape[1]
    T_cyc = _blkdiag(list(T))
    T_inv = np.linalg.inv(T_cyc)
    A_t = T_inv @ cyc.A_cyc @ T_cyc
    B_t = T_inv @ cyc.B_cyc
    C_t = cyc.C_cyc @ T_cyc
    D_t = np.asarray(cyc.D_cyc)
    En, Ep = _selectors(M, n), _selectors(M, p)
    S = [np.diag(masks[j].astype(np.float64)) for j in range(M)]
    Xs = [cp.Variable((n, n), symmetric=True) for _ in range(M)]
    Ws = [cp.Variable((n, n), symmetric=True) for _ in range(M)]
    Ys = [cp.Variable((n, p)) for _ in range(M)]
    X = sum(En[j] @ Xs[j] @ En[j].T for j in range(M))
    Y = sum(En[(j + 1) % M] @ Ys[j] @ S[j] @ Ep[j].T for j in range(M))
    Nn, Nq, Nr = M * n, B_t.shape[1], D_t.shape[1]
    XF = X @ A_t - Y @ C_t
    XG = X @ B_t
    YR = -Y @ D_t
    big = cp.bmat(
        [
            [X, XF, XG, YR],
            [XF.T, X, np.zeros((Nn, Nq)), np.zeros((Nn, Nr))],
            [XG.T, np.zeros((Nq, Nn)), np.eye(Nq), np.zeros((Nq, Nr))],
            [YR.T, np.zeros((Nr, Nn)), np.zeros((Nr, Nq)), np.eye(Nr)],
        ]
    )
    constraints = [positive_definite(big, 0.0)]
    for j in range(M):
        schur = cp.bmat([[Ws[j], np.eye(n)], [np.eye(n), Xs[j]]])
        constraints.append(positive_definite(schur, 0.0))
        constraints.append(positive_definite(Xs[j], PD_MARGIN))
    objective = cp.Minimize(sum(cp.trace(T[j] @ Ws[j] @ T[j].T) for j in range(M)))
    return cp.Problem(objective, constraints), Xs, Ys


class PeriodicObserver(GainObserver):
    """Runner of periodic predictor gains; returns ``x_hat[k|k]``.

    At step ``k`` the phase is ``j = (phase + k) mod M`` and::

        x_hat[k|k]   = x_hat[k|k-1] + K_j S_k (y[k] - C x_hat[k|k-1]),   A K_j = L_j
        x_hat[k+1|k] = A x_hat[k|k] + B u[k]

    so the predictions are exactly those of the periodic predictor
    ``x_hat[k+1] = A x_hat[k] + B u[k] + L_j S_k (y[k] - C x_hat[k])`` and the scored
    ``x_hat[k|k]`` is their consistent measurement update (the
    :class:`~baselines.luenberger.GainObserver` convention). ``S_k`` is the mask
    passed to :meth:`step` / :meth:`filter`; a missing sample gives no correction.
    When no mask is passed, the schedule the gains were designed for
    (``masks[j]``) is used, so unsampled channels may hold anything.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    L : array_like, shape (M, n, p), or MultirateDesign or PeriodicKalmanLMIDesign
        Predictor gains per phase.
    masks : array_like of bool, shape (M, p), optional
        Design schedule (taken from a design; all True otherwise).
    x0 : array_like, shape (n,), optional
        Initial prediction ``x_hat[0|-1]``.
    phase : int
        Phase of step 0 (the schedule position of the first sample).
    Q, R, G, P0 : array_like, optional
        The nominal Gaussian noise model: given ``Q`` and ``R``,
        ``filter(..., return_cov=True)`` reports the exact error covariance of
        the periodic gain recursion with the masks used
        (:class:`~baselines.luenberger.GainObserver`).

    Raises
    ------
    ValueError
        If some ``A K_j = L_j`` has no exact solution (singular ``A``).

    Examples
    --------
    >>> obs = PeriodicObserver([[1.0]], [[0.0]], [[1.0]], [[[0.5]], [[0.0]]],
    ...                        masks=[[True], [False]], x0=[0.0])
    >>> obs.step([2.0]), obs.step([float("nan")])   # phase 1: sensor not sampled
    (array([1.]), array([1.]))
    """

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        L: ArrayLike | MultirateDesign | PeriodicKalmanLMIDesign,
        masks: ArrayLike | None = None,
        x0: ArrayLike | None = None,
        *,
        phase: int = 0,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        G: ArrayLike | None = None,
        P0: ArrayLike | None = None,
    ) -> None:
        if isinstance(L, (MultirateDesign, PeriodicKalmanLMIDesign)):
            gains: ArrayLike = L.L
            if masks is None and isinstance(L, MultirateDesign):
                masks = L.masks
        else:
            gains = L
        A_arr = as_square("A", A)
        gain_arr = np.asarray(gains, dtype=np.float64)
        if gain_arr.ndim != 3:
            raise DimensionError(f"L must have shape (M, n, p); got shape {gain_arr.shape}")
        K = predictor_to_filter_gain(A_arr, gain_arr)
        super().__init__(A_arr, B, C, K, x0, phase=phase, form="predictor", Q=Q, R=R, G=G, P0=P0)
        if masks is None:
            sched = np.ones((self.period, self.p), dtype=bool)
        else:
            sched = _as_masks(masks, self.p)
            if sched.shape[0] != self.period:
                raise DimensionError(
                    f"masks must have shape ({self.period}, {self.p}) (one row per gain); "
                    f"got shape {sched.shape}"
                )
        sched.setflags(write=False)
        self.masks = sched

    def _schedule(self, T: int) -> BoolArray:
        idx = (self.phase + np.arange(T)) % self.period
        return np.asarray(self.masks[idx])

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Process ``y[k]`` (mask defaults to the schedule); return ``x_hat[k|k]``."""
        if mask is None:
            mask = self.masks[(self.phase + self.k) % self.period]
        return super().step(y, u, mask)

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[False] = False,
    ) -> FloatArray: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[True],
    ) -> tuple[FloatArray, FloatArray]: ...

    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: bool = False,
    ) -> FloatArray | tuple[FloatArray, FloatArray]:
        """As :meth:`Runner.filter`, with the masks of the schedule by default."""
        if masks is None:
            masks = self._schedule(np.shape(ys)[-2])
        if return_cov:
            return super().filter(ys, us, masks, return_cov=True)
        return super().filter(ys, us, masks)
