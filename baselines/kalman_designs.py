"""Kalman filter designs: the steady-state gain of the DARE and the periodic gains.

Plant and noise model::

    x[k+1] = A x[k] + B u[k] + G w[k],   w ~ N(0, Q)
    y[k]   = C x[k] + v[k],              v ~ N(0, R),   R > 0

Update on the sampled channels (``S_k = diag(mask[k])``: only the active rows of
``C`` and the active block of ``R`` enter; only the active block of the
innovation covariance is inverted; gain columns of inactive channels are
exactly zero; no active channel means no update)::

    S = C P[k|k-1] C^T + R,   K = P[k|k-1] C^T S^-1
    P[k|k]   = (I - K C) P[k|k-1] (I - K C)^T + K R K^T       (Joseph form)
    P[k+1|k] = A P[k|k] A^T + G Q G^T

Gains. ``K`` is the **filter-form** gain (it forms ``x_hat[k|k]``) and ``L = A K``
the **predictor-form** gain of ``x_hat[k+1|k] = A x_hat[k|k-1] + B u[k] + L (y[k] -
C x_hat[k|k-1])`` (the one python-control's ``dlqe`` returns). Designs hold both.
The runners that apply them are in :mod:`baselines.kalman_filters`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from baselines.arrays import freeze
from baselines.errors import InfeasibleDesignError, NotDetectableError
from baselines.observability import (
    UNIT_CIRCLE_TOL,
    require_detectable,
    uncontrollable_eigenvalues,
    unobservable_eigenvalues,
)
from baselines.validation import (
    as_covariance,
    as_mask,
    as_matrix,
    as_positive_float,
    as_positive_int,
    as_square,
)

__all__ = [
    "KalmanDesign",
    "PeriodicKalmanDesign",
    "kalman_steady_state",
    "periodic_kalman",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _format_eigs(lam: NDArray[np.complex128]) -> str:
    parts = []
    for z in lam:
        parts.append(f"{z.real:.6g}" if abs(z.imag) <= 1e-12 else f"{z.real:.6g}{z.imag:+.6g}j")
    return "[" + ", ".join(parts) + "]"


# ----------------------------------------------------------------------------- model


@dataclass(frozen=True, eq=False)
class _NoiseModel:
    A: FloatArray
    C: FloatArray
    G: FloatArray
    Q: FloatArray
    R: FloatArray
    W: FloatArray  # G Q G^T


def _noise_model(
    A: ArrayLike, C: ArrayLike, Q: ArrayLike, R: ArrayLike, G: ArrayLike | None
) -> _NoiseModel:
    A_arr = as_square("A", A)
    n = A_arr.shape[0]
    C_arr = as_matrix("C", C, (None, n))
    p = C_arr.shape[0]
    G_arr = np.eye(n) if G is None else as_matrix("G", G, (n, None))
    Q_arr = as_covariance("Q", Q, G_arr.shape[1])
    R_arr = as_covariance("R", R, p, definite=True)
    W = G_arr @ Q_arr @ G_arr.T
    W = 0.5 * (W + W.T)
    model = _NoiseModel(A_arr, C_arr, G_arr, Q_arr, R_arr, W)
    freeze(A_arr, C_arr, G_arr, Q_arr, R_arr, W)
    return model


def _psd_sqrt(Q: FloatArray) -> FloatArray:
    eig, vec = np.linalg.eigh(Q)
    return (vec * np.sqrt(np.clip(eig, 0.0, None))) @ vec.T


def _require_stabilizable(model: _NoiseModel, what: str) -> None:
    lam = uncontrollable_eigenvalues(model.A, model.G @ _psd_sqrt(model.Q))
    lam = lam[np.abs(lam) >= 1.0 - UNIT_CIRCLE_TOL]
    if lam.size:
        raise ValueError(
            f"(A, G Q^1/2) must be stabilisable {what}; got uncontrollable eigenvalue(s) "
            f"with |lambda| >= 1 {_format_eigs(lam)} (no process noise excites them)"
        )


def _active_update(
    P: FloatArray, C: FloatArray, R: FloatArray, mask: BoolArray
) -> tuple[FloatArray, FloatArray]:
    """Measurement update of the covariance on the active channels only.

    Returns the filter gain ``K`` (n, p), zero columns on inactive channels,
    and the Joseph-form ``P[k|k]`` (n, n). A fully sampled step takes the same
    arithmetic without the index gathers (bitwise the same result).
    """
    n, p = P.shape[0], C.shape[0]
    K: FloatArray
    if mask.all():
        PCt = P @ C.T
        S = C @ PCt + R
        K = np.asarray(np.linalg.solve(S, PCt.T).T, dtype=np.float64)
    else:
        K = np.zeros((n, p))
        active = np.flatnonzero(mask)
        if active.size == 0:
            return K, P.copy()
        C_a = C[active]
        PCt = P @ C_a.T
        S = C_a @ PCt + R[np.ix_(active, active)]
        K[:, active] = np.linalg.solve(S, PCt.T).T
    IKC = np.eye(n) - K @ C
    P_post = IKC @ P @ IKC.T + K @ R @ K.T
    return K, 0.5 * (P_post + P_post.T)


# ----------------------------------------------------------------------------- steady state


@dataclass(frozen=True, eq=False)
class KalmanDesign:
    """Steady-state Kalman filter design.

    Attributes
    ----------
    K : ndarray, shape (n, p)
        Filter-form gain: ``x_hat[k|k] = x_hat[k|k-1] + K (y[k] - C x_hat[k|k-1])``.
    L : ndarray, shape (n, p)
        Predictor-form gain ``A K`` (python-control ``dlqe``'s ``L``).
    P_prior : ndarray, shape (n, n)
        Stabilising DARE solution, the steady ``P[k|k-1]`` (``dlqe``'s ``P``).
    P_post : ndarray, shape (n, n)
        Steady ``P[k|k] = (I - K C) P_prior``.
    mse : float
        ``trace(P_post)``, the steady MMSE of ``x_hat[k|k]``.
    poles : ndarray of complex, shape (n,)
        Eigenvalues of ``A - L C`` (error dynamics of the prediction).
    form : str
        ``"filter"``: the runner applies ``K``.
    """

    K: FloatArray
    L: FloatArray
    P_prior: FloatArray
    P_post: FloatArray
    mse: float
    poles: NDArray[np.complex128]
    form: str = "filter"


def kalman_steady_state(
    A: ArrayLike, C: ArrayLike, Q: ArrayLike, R: ArrayLike, G: ArrayLike | None = None
) -> KalmanDesign:
    """Steady-state (stationary) Kalman filter from the discrete algebraic Riccati equation.

    ``P_prior = solve_discrete_are(A^T, C^T, G Q G^T, R)``, ``K = P_prior C^T
    (C P_prior C^T + R)^-1``, ``L = A K``, ``P_post`` by the Joseph form.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    Q : array_like, shape (q, q)
        Process-noise covariance (positive semidefinite); ``q = n`` without ``G``.
    R : array_like, shape (p, p)
        Measurement-noise covariance (positive definite).
    G : array_like, shape (n, q), optional
        Process-noise input matrix (identity by default).

    Returns
    -------
    KalmanDesign

    Raises
    ------
    NotDetectableError
        ``(A, C)`` not detectable.
    ValueError
        ``(A, G Q^1/2)`` not stabilisable (the message names the modes), ``R``
        not positive definite, ``Q`` not positive semidefinite.
    DimensionError
        Wrong shapes.

    Examples
    --------
    >>> d = kalman_steady_state([[0.9]], [[1.0]], [[0.1]], [[1.0]])
    >>> round(float(d.P_prior[0, 0]), 10), round(float(d.L[0, 0]), 10)
    (0.2744135251, 0.1937928056)
    """
    model = _noise_model(A, C, Q, R, G)
    n, p = model.C.shape[1], model.C.shape[0]
    P = _fast_stabilising_dare(model)
    if P is None:
        # The full checks name what fails; then scipy's Schur-method solver.
        what = "for the steady-state Kalman filter"
        require_detectable(model.A, model.C, what)
        _require_stabilizable(model, what)
        try:
            P = scipy.linalg.solve_discrete_are(model.A.T, model.C.T, model.W, model.R)
        except (np.linalg.LinAlgError, ValueError) as exc:  # pragma: no cover - excluded
            raise InfeasibleDesignError(
                "the discrete algebraic Riccati equation must have a stabilising solution; "
                f"got {exc}",
                status="dare_failed",
            ) from exc
        P = 0.5 * (P + P.T)
    K, P_post = _active_update(P, model.C, model.R, np.ones(p, dtype=bool))
    L = model.A @ K
    poles = np.linalg.eigvals(model.A - L @ model.C).astype(np.complex128)
    radius = float(np.max(np.abs(poles))) if n else 0.0
    if radius >= 1.0:  # pragma: no cover - guaranteed by detectability + stabilisability
        raise InfeasibleDesignError(
            "A - L C must be Schur for the steady-state Kalman filter; "
            f"got spectral radius {radius:.6g}",
            status="not_stabilising",
        )
    freeze(K, L, P, P_post, poles)
    return KalmanDesign(
        K=K, L=L, P_prior=P, P_post=P_post, mse=float(np.trace(P_post)), poles=poles
    )


#: Doubling steps of :func:`_sda_dare` before it gives up (each squares the error).
SDA_MAX_ITER = 64


def _sda_dare(model: _NoiseModel) -> FloatArray | None:
    """``P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + G Q G^T`` by structured doubling.

    The structure-preserving doubling algorithm (Chu, Fan and Lin, 2005) on
    ``P = A P (I + C^T R^-1 C P)^-1 A^T + W``: with ``F_0 = A^T``, ``G_0 = C^T
    R^-1 C``, ``H_0 = W``,

        F+ = F (I + G H)^-1 F,  G+ = G + F (I + G H)^-1 G F^T,
        H+ = H + F^T H (I + G H)^-1 F,

    ``H`` converges quadratically to the stabilising solution when the
    closed loop is Schur (``F`` to its ``2^k``-th power). Returns ``None``
    when it does not converge to a finite matrix within :data:`SDA_MAX_ITER`
    steps; the caller checks the closed loop.
    """
    n = model.A.shape[0]
    eye = np.eye(n)
    F = model.A.T.copy()
    Gm = model.C.T @ np.linalg.solve(model.R, model.C)
    H = model.W.copy()
    with np.errstate(all="ignore"):  # a diverging doubling is detected, not warned about
        for _ in range(SDA_MAX_ITER):
            try:
                Z = np.linalg.solve(eye + Gm @ H, np.hstack([F, Gm]))
            except np.linalg.LinAlgError:
                return None
            ZF, ZG = Z[:, :n], Z[:, n:]
            H_next = H + F.T @ H @ ZF
            Gm = Gm + F @ ZG @ F.T
            F = F @ ZF
            if not (np.isfinite(H_next).all() and np.isfinite(F).all()):
                return None
            change = float(np.max(np.abs(H_next - H)))
            H = H_next
            if change <= 1e-15 * max(float(np.max(np.abs(H))), 1e-300):
                return 0.5 * (H + H.T)
    return None


def _fast_stabilising_dare(model: _NoiseModel) -> FloatArray | None:
    """The stabilising DARE solution when the cheap checks prove it; else ``None``.

    Detectability of ``(A, C)`` follows from the result itself: a solution whose
    gain makes ``A - L C`` Schur exists only for a detectable pair.
    Stabilisability of ``(A, G Q^1/2)`` needs a test only on the eigenvalues of
    ``A`` with ``|lambda| >= 1``: none for a stable ``A`` (then nothing more is
    computed), the PBH test of :func:`_require_stabilizable` otherwise. ``None``
    sends the caller to the full checks (which raise the errors that name the
    failing modes) and scipy's solver.
    """
    lam = np.linalg.eigvals(model.A)
    if np.any(np.abs(lam) >= 1.0 - UNIT_CIRCLE_TOL):
        lam_u = uncontrollable_eigenvalues(model.A, model.G @ _psd_sqrt(model.Q))
        if np.any(np.abs(lam_u) >= 1.0 - UNIT_CIRCLE_TOL):
            return None
    P = _sda_dare(model)
    if P is None:
        return None
    PCt = P @ model.C.T
    L = model.A @ np.linalg.solve(model.C @ PCt + model.R, PCt.T).T
    if np.max(np.abs(np.linalg.eigvals(model.A - L @ model.C))) >= 1.0 - UNIT_CIRCLE_TOL:
        return None
    return P


# ----------------------------------------------------------------------------- periodic


@dataclass(frozen=True, eq=False)
class PeriodicKalmanDesign:
    """Periodic (multirate) Kalman filter design for an ``M``-periodic sampling schedule.

    Phase ``j`` uses the active channels ``masks[j]``; every array's first axis
    is the phase.

    Attributes
    ----------
    K : ndarray, shape (M, n, p)
        Filter-form gains, exactly zero columns on inactive channels.
    L : ndarray, shape (M, n, p)
        Predictor-form gains ``L_j = A K_j``.
    P_prior, P_post : ndarray, shape (M, n, n)
        Periodic ``P[k|k-1]`` and ``P[k|k]`` at phase ``j``.
    mse : float
        Mean over the period of ``trace(P_post[j])``.
    mse_per_phase : ndarray, shape (M,)
        ``trace(P_post[j])``.
    masks : ndarray of bool, shape (M, p)
    iterations : int
        Periods of the Riccati recursion run until convergence.
    form : str
        ``"filter"``.
    """

    K: FloatArray
    L: FloatArray
    P_prior: FloatArray
    P_post: FloatArray
    mse: float
    mse_per_phase: FloatArray
    masks: BoolArray
    iterations: int
    form: str = "filter"


def _require_periodic_detectable(model: _NoiseModel, masks: BoolArray) -> None:
    """Detectability of ``(A, S_k C)`` via the lifted pair ``(A^M, [S_0 C; S_1 C A; ...])``."""
    M = masks.shape[0]
    blocks, Ak = [], np.eye(model.A.shape[0])
    for j in range(M):
        blocks.append(model.C * masks[j][:, None] @ Ak)
        Ak = model.A @ Ak
    mu = unobservable_eigenvalues(Ak, np.vstack(blocks))
    mu = mu[np.abs(mu) >= 1.0 - UNIT_CIRCLE_TOL]
    if mu.size:
        lam = np.linalg.eigvals(model.A).astype(np.complex128)
        named_list: list[complex] = []
        for z in lam:  # the eigenvalues of A behind the failing multipliers, each listed once
            hit = np.min(np.abs(z**M - mu)) <= 1e-6 * max(1.0, abs(z) ** M)
            if hit and all(abs(z - w) > 1e-6 * max(1.0, abs(z)) for w in named_list):
                named_list.append(complex(z))
        named = np.array(named_list, dtype=np.complex128)
        raise NotDetectableError(
            "(A, S_k C) must be detectable over the sampling period for the periodic Kalman "
            f"filter; got unobservable eigenvalue(s) with |lambda| >= 1 {_format_eigs(named)}",
            tuple(complex(z) for z in named),
        )


def periodic_kalman(
    A: ArrayLike,
    C: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    masks: ArrayLike,
    G: ArrayLike | None = None,
    tol: float = 1e-12,
    max_iter: int = 10_000,
) -> PeriodicKalmanDesign:
    """Periodic Kalman filter of a multirate schedule by iterating the Riccati recursion.

    Starting from ``P[0|-1] = 0`` the recursion with the phase-``j`` updates on
    the active channels only is run period by period until ``P[0|-1]`` changes
    by at most ``tol`` (relative, max-norm) over one period; the converged
    ``M``-periodic sequence gives the gains. It converges when the periodic
    system is detectable and ``(A, G Q^1/2)`` is stabilisable, which are checked
    first.

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    Q : array_like, shape (q, q)
    R : array_like, shape (p, p)
        Positive definite; only the active blocks are used.
    masks : array_like of bool, shape (M, p)
        ``masks[j]`` are the channels sampled at phase ``j`` (steps ``k`` with
        ``k mod M == j``).
    G : array_like, shape (n, q), optional
    tol : float
        Relative convergence tolerance.
    max_iter : int
        Maximum number of periods.

    Returns
    -------
    PeriodicKalmanDesign

    Raises
    ------
    NotDetectableError
        The periodic pair is not detectable (the message names the modes).
    ValueError
        ``(A, G Q^1/2)`` not stabilisable, bad covariances.
    InfeasibleDesignError
        No convergence within ``max_iter`` periods (status ``"max_iter"``).

    Examples
    --------
    >>> d = periodic_kalman([[0.9]], [[1.0]], [[0.1]], [[1.0]], [[True], [False]])
    >>> d.K[1]  # no sample at phase 1
    array([[0.]])
    >>> bool(d.mse_per_phase[1] > d.mse_per_phase[0])
    True
    """
    model = _noise_model(A, C, Q, R, G)
    n, p = model.C.shape[1], model.C.shape[0]
    mask_arr = as_mask("masks", masks, (None, p))
    M = mask_arr.shape[0]
    if M == 0:
        raise ValueError(f"masks must hold at least one phase; got shape {mask_arr.shape}")
    tol = as_positive_float("tol", tol)
    max_iter = as_positive_int("max_iter", max_iter)
    _require_periodic_detectable(model, mask_arr)
    _require_stabilizable(model, "for the periodic Kalman filter")

    def one_period(P0: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        Ks, Pri, Pos = np.empty((M, n, p)), np.empty((M, n, n)), np.empty((M, n, n))
        P = P0
        for j in range(M):
            Pri[j] = P
            Ks[j], Pos[j] = _active_update(P, model.C, model.R, mask_arr[j])
            P = model.A @ Pos[j] @ model.A.T + model.W
            P = 0.5 * (P + P.T)
        return Ks, Pri, Pos, P

    P = np.zeros((n, n))
    iterations, converged = 0, False
    while iterations < max_iter and not converged:
        *_, P_next = one_period(P)
        iterations += 1
        delta = float(np.max(np.abs(P_next - P)))
        scale = float(np.max(np.abs(P_next)))
        converged = delta <= tol * scale
        P = P_next
    if not converged:
        raise InfeasibleDesignError(
            "the periodic Riccati recursion must converge; got a relative change "
            f"{delta / max(scale, np.finfo(np.float64).tiny):.3g} > tol = {tol:.3g} after "
            f"max_iter = {max_iter} periods (the periodic system is likely not detectable "
            "or not stabilisable, or converges slowly: raise max_iter or tol)",
            status="max_iter",
        )
    K, P_prior, P_post, _ = one_period(P)
    L = np.einsum("ij,mjk->mik", model.A, K)
    mse_phase = np.trace(P_post, axis1=1, axis2=2).copy()
    mask_copy = mask_arr.copy()
    freeze(K, L, P_prior, P_post, mse_phase)
    mask_copy.setflags(write=False)
    return PeriodicKalmanDesign(
        K=K,
        L=L,
        P_prior=P_prior,
        P_post=P_post,
        mse=float(np.mean(mse_phase)),
        mse_per_phase=mse_phase,
        masks=mask_copy,
        iterations=iterations,
    )
