"""MCV observer: median of candidate vectors (Okajima et al., SICE JCMSI 2021).

Plant, with bounded disturbances ``|w|, |v| <= 1``
entry-wise and occasional outliers that *replace* samples::

    x[k+1] = A x[k] + B u[k] + Bd w[k]
    y[k]   = C x[k] + D v[k]            (or an outlier)

Candidates
----------
From the estimates ``x_hat[k-i]`` (the MCV estimate of ``x[k-i]`` from data up to
``k-i-1``, a one-step prediction) and the single sample ``y[k-i]``, candidate
``i = 0 .. F1-1`` predicts ``x[k+1]``::

    x_i[k+1] = (A^(i+1) - L_i C) x_hat[k-i] + L_i y[k-i] + sum_{j=0..i} A^j B u[k-j]

with error ``e_i[k+1] = G_i e[k-i] + H_i omega_i``, ``G_i = A^(i+1) - L_i C`` and
``omega_i = [v[k-i]; w[k]; w[k-1]; ...; w[k-i]] / s_i``. Every candidate uses a
different sample, so an outlier corrupts only the candidates that use it and
a median over the candidates rejects it while fewer than ``F1 / 2`` of any ``F1``
consecutive samples are outliers.

Design
------
:func:`mcv_design` finds one common ``P`` and ``Y_i`` (``L_i = P^-1 Y_i``) with, for
each ``i`` and a fixed ``alpha_i`` in ``(0, 1)``::

    [ (1 - alpha_i) P   0            (P A^(i+1) - Y_i C)^T ]
    [ 0                 alpha_i I    (P Bw_i - Y_i Dw_i)^T ] > 0,   [ P  E^T   ]
    [ P A^(i+1) - Y_i C  P Bw_i - Y_i Dw_i   P            ]         [ E  mu I  ] > 0,

``Bw_i = s_i [0, Bd, A Bd, ..., A^i Bd]``, ``Dw_i = s_i [D, 0, ..., 0]``. By the
Schur complement, ``e^T P e <= 1`` and ``|omega_i| <= 1`` give
``e_i^T P e_i <= (1 - alpha_i) + alpha_i = 1``: the ellipsoid ``{e^T P e <= 1}`` is
invariant whichever outlier-free candidate is selected, and on it
``|E e|_2 <= sqrt(mu)``. (The score selection always picks a candidate; the
element-wise median lies in the candidates' bounding box, not necessarily in the
ellipsoid, so the bound is not guaranteed for it, although it held in every test.) The
design reports ``gamma = sqrt(mu)``, a bound on the peak of ``|E e|_2``, and
minimises it. ``s_i`` turns the entry-wise bound into ``|omega_i|_2 <= 1``: by
default ``s_i = sqrt(dim omega_i) = sqrt(n_v + (i + 1) n_w)`` (exact for entries in
``[-1, 1]``); the authors' script uses ``sqrt(p + i + 1)``, one more than needed on
the paper's plant (``n_v = n_w = 1``, ``p = 2``): pass
``scales=np.sqrt(p + np.arange(F1) + 1)`` to reproduce it.

Filter form
-----------
The scored estimate is ``x_hat[k|k]`` (see :mod:`baselines.protocol`), and the
predictor's ``A^-1 (x_hat[k+1|k] - B u[k])`` is a poor one: its error
``A^-1 (e[k+1|k] - Bd w[k])`` is bounded by nothing (on the paper's plant it costs
43 times the MSE of the predictor's own one-step filter on clean data).
``form="filter"`` designs candidates of ``x[k]`` instead. With the predictions
``x_p[k] = x_hat[k|k-1] = A x_hat[k-1|k-1] + B u[k-1]``, candidate ``i`` updates
``x_p[k-i]`` with the single sample ``y[k-i]`` and propagates it ``i`` steps::

    x_i[k] = A^i x_p[k-i] + K_i (y[k-i] - C x_p[k-i]) + sum_{j=1..i} A^(j-1) B u[k-j]

and ``x_hat[k|k]`` is selected from them; candidate 0 is the ordinary measurement
update of the one-step prediction, which makes the pair consistent: ``x_hat[k+1|k]
= A x_hat[k|k] + B u[k]``. Since ``y[k-i] = C A x[k-i-1] + C B u[k-i-1] + C Bd
w[k-i-1] + D v[k-i]``, the error is::

    e_i[k] = (A^(i+1) - K_i C A) e[k-i-1|k-i-1] + (Bw_i - K_i Dw_i) omega_i

with the same ``omega_i`` and ``Bw_i`` as above and ``Dw_i = s_i [D, 0, ..., 0,
C Bd]``: the predictor LMIs with ``C`` replaced by ``C A`` and ``Dw_i`` extended,
whose solution ``K_i = P^-1 Y_i`` keeps ``e[k|k]`` in ``{e^T P e <= 1}``, the
scored error itself. ``L = A K`` holds the same observer's predictor-form gains.

Selections (:class:`MCVObserver`): the seed's element-wise median, the authors'
score, and ``"gated"``: the newest candidate that is not provably corrupted, else
the median. Two candidates whose errors are in the ellipsoid differ by at most 2 in
the ``P`` norm, so a candidate farther than 2 from the median is corrupted (while
the median is in the ellipsoid); the newest one within 2 is kept. On clean data no
candidate 0 is ever rejected, so the gated observer is then exactly the one-step
filter with ``K_0``, and an outlier costs only the samples it replaces.

Search over alpha
-----------------
The problem is bilinear in ``(alpha, P)``; the authors grid 27,000 alpha triples
with one LMI solve each. Here the LMI is compiled once with cvxpy Parameters for
``alpha`` (DPP: ``(1 - alpha_i) P`` is parameter-affine times a variable) in the
coordinates that make ``P`` well conditioned (see :mod:`baselines.lmi`,
"Scaling"), and the search is coordinate descent: a diagonal scan
``alpha_i = a`` over :data:`DIAGONAL_GRID` (9 solves), then for each coordinate in
turn a 1-D scan over :data:`COORD_GRID` (first sweep only) followed by a
golden-section refinement on the bracket around the best point to a width of
:data:`ALPHA_XTOL`; sweeps repeat until the relative improvement is below
:data:`SWEEP_RTOL` (at most :data:`MAX_SWEEPS`). Every evaluation is cached.
On the paper's plant (F1 = 3) this costs about 100 LMI solves (``n_solves``
of the design) instead of 27,000, and finds a lower ``gamma`` (1.2040) than the best
point of a 10 x 10 x 10 grid over ``[0.05, 0.95]^3`` (1.2243 at (0.65, 0.75, 0.95),
1000 solves; ``benchmarks/design_time.py`` times the search against a coarse grid).
During the search a solve that ends ``optimal`` or ``optimal_inaccurate`` gives a
value (only a ranking is needed), any other status counts as infeasible.

Final solve. At the chosen alpha the min-``mu`` problem is degenerate (several
``P`` reach the optimum, and CLARABEL often ends ``optimal_inaccurate`` there), so
the gains come from a *centred* solve instead: at the level
``gamma = (1 + GAMMA_SLACK) gamma_min`` maximise the common margin ``t`` of every
LMI (all ``>= t I``). This solve goes through the full solver policy of
:mod:`baselines.lmi`, the design records its status, and the LMIs are re-checked
with numpy at the returned ``(P, L_i)``. ``gamma_min`` is the searched optimum;
``gamma`` (0.1 % above it) is what the returned gains certify.

Covariance
----------
None: ``filter(..., return_cov=True)`` raises
:class:`~baselines.errors.CovarianceUnavailableError`. The theory gives a set,
not a covariance: under bounded noise the error stays in ``{e^T P e <= 1}``, so
``e e^T <= P^-1`` bounds the second moment, but only for ``|w|, |v| <= 1`` (not
under Gaussian noise), and the median selection is nonlinear in the data, so no
recursion gives the covariance of the selected candidate.

Examples
--------
>>> import numpy as np
>>> design = mcv_design([[0.5]], [[1.0]], [[0.1]], [[0.1]], [[1.0]], n_candidates=2)
>>> design.L.shape, design.form
((2, 1, 1), 'predictor')
>>> bool(design.gamma > 0 and design.status == "optimal")
True
>>> fdesign = mcv_design([[0.5]], [[1.0]], [[0.1]], [[0.1]], [[1.0]], 2, form="filter")
>>> fdesign.form, fdesign.K.shape
('filter', (2, 1, 1))
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.arrays import readonly
from baselines.errors import DimensionError, InfeasibleDesignError
from baselines.lmi import (
    DEFAULT_SOLVER,
    PD_MARGIN,
    attempt,
    congruence_scaling,
    positive_definite,
    solve,
    sym,
    value_of,
)
from baselines.observability import require_detectable
from baselines.protocol import Runner
from baselines.validation import (
    as_choice,
    as_matrix,
    as_positive_float,
    as_positive_int,
    as_sample,
    as_square,
    as_vector,
)

__all__ = [
    "ALPHA_BOUNDS",
    "ALPHA_XTOL",
    "COORD_GRID",
    "DIAGONAL_GRID",
    "FORMS",
    "GAMMA_SLACK",
    "GATE_RADIUS",
    "MAX_SWEEPS",
    "SELECTIONS",
    "SWEEP_RTOL",
    "MCVDesign",
    "MCVObserver",
    "mcv_candidate_matrices",
    "mcv_design",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: The two candidate forms (module docstring).
FORMS = ("predictor", "filter")
#: Candidate selections of :class:`MCVObserver`.
SELECTIONS = ("median", "score", "gated")
#: Default ``gate`` of ``selection="gated"``: two clean candidates in the invariant
#: ellipsoid ``e^T P e <= 1`` differ by at most 2 in the ``P`` norm.
GATE_RADIUS = 2.0
#: Search interval of every ``alpha_i``.
ALPHA_BOUNDS = (0.01, 0.99)
#: Values of the initial diagonal scan ``alpha_0 = ... = alpha_(F1-1) = a``.
DIAGONAL_GRID = tuple(float(a) for a in np.linspace(0.1, 0.9, 9))
#: 1-D scan of each coordinate in the first sweep.
COORD_GRID = tuple(float(a) for a in np.linspace(0.05, 0.95, 7))
#: Final bracket width of the golden-section refinement.
ALPHA_XTOL = 2e-3
#: Stop the sweeps when gamma improves by less than this (relative).
SWEEP_RTOL = 1e-4
#: Maximum number of coordinate-descent sweeps.
MAX_SWEEPS = 4
#: The returned level is ``(1 + GAMMA_SLACK)`` times the smallest gamma found (room for
#: the centred final solve).
GAMMA_SLACK = 1e-3
#: Relative tolerance of the numpy re-check of the invariance LMIs at the result.
CHECK_RTOL = 1e-6

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def mcv_candidate_matrices(
    A: ArrayLike,
    Bd: ArrayLike,
    D: ArrayLike,
    n_candidates: int,
    scales: ArrayLike | None = None,
    *,
    form: str = "predictor",
    C: ArrayLike | None = None,
) -> tuple[list[FloatArray], list[FloatArray], list[FloatArray], FloatArray]:
    """``A^(i+1)``, ``Bw_i`` and ``Dw_i`` of the candidate error systems, and the scales.

    Parameters
    ----------
    A : array_like, shape (n, n)
    Bd : array_like, shape (n, n_w)
    D : array_like, shape (p, n_v)
    n_candidates : int
        ``F1``.
    scales : array_like, shape (F1,), optional
        ``s_i``; default ``sqrt(n_v + (i + 1) n_w)``.
    form : {"predictor", "filter"}
        The candidate error system (module docstring, "Filter form").
    C : array_like, shape (p, n)
        Output matrix; required for ``form="filter"`` (``Dw_i`` holds ``C Bd``).

    Returns
    -------
    powers : list of ndarray, shape (n, n)
        ``A^(i+1)``.
    Bw : list of ndarray, shape (n, n_v + (i + 1) n_w)
        ``s_i [0, Bd, A Bd, ..., A^i Bd]`` (both forms).
    Dw : list of ndarray, shape (p, n_v + (i + 1) n_w)
        ``s_i [D, 0, ..., 0]`` (predictor) or ``s_i [D, 0, ..., 0, C Bd]`` (filter).
    scales : ndarray, shape (F1,)
    """
    A_arr = as_square("A", A)
    n = A_arr.shape[0]
    Bd_arr = as_matrix("Bd", Bd, (n, None))
    D_arr = as_matrix("D", D)
    F1 = as_positive_int("n_candidates", n_candidates)
    kind = as_choice("form", form, FORMS)
    if kind == "filter":
        if C is None:
            raise ValueError("C must be given for form='filter' (Dw_i holds C Bd); got None")
        CBd = as_matrix("C", C, (D_arr.shape[0], n)) @ Bd_arr
    nw, nv = Bd_arr.shape[1], D_arr.shape[1]
    if scales is None:
        s = np.sqrt(nv + (np.arange(F1) + 1.0) * nw)
    else:
        s = as_vector("scales", scales, F1)
        if np.any(s <= 0):
            raise ValueError(f"scales must be positive; got {s.tolist()!r}")
    powers, Bw, Dw = [], [], []
    Aj = np.eye(n)
    blocks: list[FloatArray] = []
    p = D_arr.shape[0]
    for i in range(F1):
        blocks.append(Aj @ Bd_arr)  # A^i Bd
        Aj = Aj @ A_arr  # A^(i+1)
        powers.append(Aj.copy())
        Bw.append(s[i] * np.hstack([np.zeros((n, nv)), *blocks]))
        last = CBd if kind == "filter" else np.zeros((p, nw))
        Dw.append(s[i] * np.hstack([D_arr, np.zeros((p, i * nw)), last]))
    return powers, Bw, Dw, np.asarray(s, dtype=np.float64)


@dataclass(frozen=True)
class MCVDesign:
    """Result of :func:`mcv_design` (arrays are read-only).

    Attributes
    ----------
    L : ndarray, shape (F1, n, p)
        Predictor-form candidate gains: candidate ``i`` forms an estimate of
        ``x[k+1]`` from ``y[k-i]``. For ``form="predictor"`` these are the designed
        ``L_i = P^-1 Y_i``; for ``form="filter"`` they are ``A K_i``, the predictions
        ``A x_i[k] + B u[k]`` of the filter candidates.
    gamma : float
        Peak bound certified for the returned gains: ``|E e[k]|_2 <= gamma`` on the
        invariant ellipsoid ``e^T P e <= 1`` (``(1 + GAMMA_SLACK) gamma_min``).
    gamma_min : float
        The smallest level found by the search (min-``mu`` LMI at ``alphas``).
    alphas : ndarray, shape (F1,)
        The ``alpha_i`` used.
    P : ndarray, shape (n, n)
        The common Lyapunov (ellipsoid) matrix.
    status : str
        Status of the final solve (``"optimal"``, or ``"optimal_inaccurate"`` after a
        warning).
    solver : str
        Solver of the final solve.
    n_solves : int
        LMI solves used (scaling pass, alpha search and final solve).
    scales : ndarray, shape (F1,)
        The disturbance scalings ``s_i``.
    E : ndarray, shape (r, n)
        The peak-output matrix.
    form : str
        ``"predictor"`` (the paper's candidates of ``x[k+1]``, error ``e[k+1|k]``
        bounded) or ``"filter"`` (candidates of ``x[k]``, error ``e[k|k]`` bounded).
    K : ndarray, shape (F1, n, p), or None
        Filter-form candidate gains ``K_i = P^-1 Y_i`` of ``form="filter"``
        (candidate ``i`` of ``x[k]`` is ``A^i x_hat[k-i|k-i-1] + K_i (y[k-i] - C
        x_hat[k-i|k-i-1]) + ...``); None for ``form="predictor"``.
    """

    L: FloatArray
    gamma: float
    gamma_min: float
    alphas: FloatArray
    P: FloatArray
    status: str
    solver: str
    n_solves: int
    scales: FloatArray
    E: FloatArray
    form: str = field(default="predictor")
    K: FloatArray | None = None


class _MCVProblem:
    """The MCV LMI compiled once, with cvxpy Parameters for ``alpha``."""

    def __init__(
        self,
        powers: list[FloatArray],
        Bw: list[FloatArray],
        Dw: list[FloatArray],
        C: FloatArray,
        E: FloatArray,
        T: FloatArray,
    ) -> None:
        n = T.shape[0]
        p = C.shape[0]
        r = E.shape[0]
        T_inv = np.linalg.inv(T)
        self.T = T
        self.P = cp.Variable((n, n), symmetric=True)
        self.mu = cp.Variable(nonneg=True)
        self.alpha = [cp.Parameter(nonneg=True, value=0.5) for _ in powers]
        self.Y = [cp.Variable((n, p)) for _ in powers]
        E_t = E @ T
        C_t = C @ T
        constraints = [
            positive_definite(cp.bmat([[self.P, E_t.T], [E_t, self.mu * np.eye(r)]])),
            positive_definite(self.P, PD_MARGIN),
        ]
        blocks: list[cp.Expression] = []
        for i, (Ai, Bwi, Dwi) in enumerate(zip(powers, Bw, Dw)):
            q = Bwi.shape[1]
            G = self.P @ (T_inv @ Ai @ T) - self.Y[i] @ C_t
            H = self.P @ (T_inv @ Bwi) - self.Y[i] @ Dwi
            block = cp.bmat(
                [
                    [(1 - self.alpha[i]) * self.P, np.zeros((n, q)), G.T],
                    [np.zeros((q, n)), self.alpha[i] * np.eye(q), H.T],
                    [G, H, self.P],
                ]
            )
            blocks.append(block)
            constraints.append(positive_definite(block))
        self.problem = cp.Problem(cp.Minimize(self.mu), constraints)
        # Centred problem: at a fixed level mu_cap, maximise the common margin t of
        # every LMI (a well-conditioned interior point instead of the degenerate
        # optimal face of the min-mu problem).
        self.mu_cap = cp.Parameter(nonneg=True, value=1.0)
        self.t = cp.Variable()
        centred = [
            positive_definite(
                cp.bmat([[self.P, E_t.T], [E_t, self.mu_cap * np.eye(r)]]) - self.t * np.eye(n + r),
                0.0,
            ),
            positive_definite(self.P, PD_MARGIN),
            self.t <= 1.0,
        ]
        for block in blocks:
            centred.append(positive_definite(block - self.t * np.eye(block.shape[0]), 0.0))
        self.centred = cp.Problem(cp.Maximize(self.t), centred)
        self.solves = 0
        self.last_status = "unsolved"
        self.statuses: dict[str, int] = {}

    def set_alpha(self, alphas: Sequence[float]) -> None:
        for par, a in zip(self.alpha, alphas):
            par.value = float(a)

    def evaluate(self, alphas: Sequence[float], solver: str) -> float:
        """Minimal ``gamma`` at ``alphas`` (``inf`` unless the solve ends (near) optimal)."""
        self.set_alpha(alphas)
        self.solves += 1
        status = attempt(self.problem, solver)
        self.last_status = status
        self.statuses[status] = self.statuses.get(status, 0) + 1
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.mu.value is None:
            return math.inf
        return math.sqrt(max(float(value_of(self.mu)), 0.0))

    def lyapunov(self) -> FloatArray:
        """``P`` in the original coordinates (``P = T^-T P~ T^-1``)."""
        T_inv = np.linalg.inv(self.T)
        P = T_inv.T @ value_of(sym(self.P)) @ T_inv
        return 0.5 * (P + P.T)

    def gains(self) -> FloatArray:
        """``L_i = T P~^-1 Y~_i`` in the original coordinates."""
        P_t = value_of(sym(self.P))
        return np.stack([self.T @ np.linalg.solve(P_t, value_of(Y)) for Y in self.Y])


def _golden(f: Callable[[float], float], lo: float, hi: float, xtol: float) -> tuple[float, float]:
    """Golden-section minimisation of ``f`` on ``[lo, hi]``; returns ``(x, f(x))``."""
    a, b = lo, hi
    c = b - _GOLDEN * (b - a)
    d = a + _GOLDEN * (b - a)
    fc, fd = f(c), f(d)
    while b - a > xtol:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - _GOLDEN * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _GOLDEN * (b - a)
            fd = f(d)
    return (c, fc) if fc <= fd else (d, fd)


def _search(
    evaluate: Callable[[tuple[float, ...]], float], F1: int, diagonal_only: bool = False
) -> tuple[tuple[float, ...], float]:
    """Coordinate descent over ``alpha`` (see the module docstring)."""
    lo_bound, hi_bound = ALPHA_BOUNDS
    best_alpha: tuple[float, ...] = (0.5,) * F1
    best = math.inf
    for a in DIAGONAL_GRID:
        value = evaluate((a,) * F1)
        if value < best:
            best, best_alpha = value, (a,) * F1
    if not math.isfinite(best) or diagonal_only:
        return best_alpha, best
    for sweep in range(MAX_SWEEPS):
        start = best
        for i in range(F1):

            def along(a: float, i: int = i, base: tuple[float, ...] = best_alpha) -> float:
                trial = list(base)
                trial[i] = a
                return evaluate(tuple(trial))

            centre = best_alpha[i]
            if sweep == 0:
                points = sorted({*COORD_GRID, centre})
                values = [along(a) for a in points]
                k = int(np.argmin(values))
                centre = points[k]
                lo = points[k - 1] if k > 0 else lo_bound
                hi = points[k + 1] if k + 1 < len(points) else hi_bound
            else:
                width = 0.05
                lo, hi = max(lo_bound, centre - width), min(hi_bound, centre + width)
            x, fx = _golden(along, lo, hi, ALPHA_XTOL)
            f_centre = along(centre)
            if f_centre <= fx:
                x, fx = centre, f_centre
            if fx < best:
                trial = list(best_alpha)
                trial[i] = x
                best, best_alpha = fx, tuple(trial)
        if start - best <= SWEEP_RTOL * best:
            break
    return best_alpha, best


def _check_invariance(
    powers: list[FloatArray],
    Bw: list[FloatArray],
    Dw: list[FloatArray],
    C: FloatArray,
    E: FloatArray,
    L: FloatArray,
    P: FloatArray,
    alphas: FloatArray,
    gamma: float,
    status: str,
) -> None:
    """Re-check the invariance and peak conditions with numpy at the final design."""
    worst = 0.0
    for i, (Ai, Bwi, Dwi) in enumerate(zip(powers, Bw, Dw)):
        GH = np.hstack([Ai - L[i] @ C, Bwi - L[i] @ Dwi])
        bound = np.zeros((GH.shape[1], GH.shape[1]))
        n = P.shape[0]
        bound[:n, :n] = (1 - alphas[i]) * P
        bound[n:, n:] = alphas[i] * np.eye(GH.shape[1] - n)
        gap = bound - GH.T @ P @ GH
        scale = max(1.0, float(np.linalg.norm(bound, 2)))
        worst = min(worst, float(np.linalg.eigvalsh(0.5 * (gap + gap.T))[0]) / scale)
    peak = float(np.sqrt(np.max(np.linalg.eigvalsh(E @ np.linalg.solve(P, E.T)))))
    if worst < -CHECK_RTOL or peak > gamma * (1.0 + 1e-6):
        raise InfeasibleDesignError(
            "mcv_design: the invariance LMIs must hold at the returned gains; got relative "
            f"violation {-worst:.3g} and peak bound sqrt(max eig E P^-1 E^T) = {peak:.6g} "
            f"vs gamma = {gamma:.6g} (solver status {status!r})",
            status=f"verification_failed: {status}",
            gamma=gamma,
        )


def mcv_design(
    A: ArrayLike,
    C: ArrayLike,
    Bd: ArrayLike,
    D: ArrayLike,
    E: ArrayLike,
    n_candidates: int = 3,
    alphas: ArrayLike | None = None,
    *,
    scales: ArrayLike | None = None,
    solver: str | None = None,
    form: str = "predictor",
    search: str = "coordinate",
) -> MCVDesign:
    """Candidate gains of the MCV observer from one common ``P`` (module docstring).

    Parameters
    ----------
    A : array_like, shape (n, n)
    C : array_like, shape (p, n)
    Bd : array_like, shape (n, n_w)
        Process disturbance input (``|w| <= 1`` entry-wise).
    D : array_like, shape (p, n_v)
        Measurement noise matrix (``|v| <= 1`` entry-wise).
    E : array_like, shape (r, n)
        Output whose peak ``|E e|_2`` is bounded by ``gamma``.
    n_candidates : int
        ``F1``, the number of candidates (window length).
    alphas : array_like, shape (F1,), optional
        Fixed ``alpha_i`` in ``(0, 1)``; skips the search.
    scales : array_like, shape (F1,), optional
        Disturbance scalings ``s_i`` (default ``sqrt(n_v + (i + 1) n_w)``).
    solver : str, optional
        First solver (see :mod:`baselines.lmi`).
    form : {"predictor", "filter"}
        ``"predictor"``: the paper's candidates of ``x[k+1]``; ``"filter"``:
        candidates of ``x[k]`` from ``y[k-i]`` (module docstring, "Filter form"),
        with ``e[k|k]`` in the invariant ellipsoid.
    search : {"coordinate", "diagonal"}
        Alpha search without ``alphas``: the full coordinate descent, or only its
        first stage, the diagonal scan ``alpha_i = a`` over :data:`DIAGONAL_GRID`
        (9 solves; many fewer than the descent for large ``F1``).

    Returns
    -------
    MCVDesign

    Raises
    ------
    NotDetectableError
        If some ``(A^(i+1), C)`` (``(A^(i+1), C A)`` for ``form="filter"``) is not
        detectable (candidate ``i`` cannot be stable; for ``i = 0`` and the predictor
        form this is the detectability of ``(A, C)``).
    InfeasibleDesignError
        If the LMIs are infeasible for every alpha tried (status ``"infeasible"``),
        the final solve fails, or the numpy re-check of the LMIs fails.
    """
    A_arr = as_square("A", A)
    n = A_arr.shape[0]
    C_arr = as_matrix("C", C, (None, n))
    p = C_arr.shape[0]
    Bd_arr = as_matrix("Bd", Bd, (n, None))
    D_arr = as_matrix("D", D, (p, None))
    E_arr = as_matrix("E", E, (None, n))
    F1 = as_positive_int("n_candidates", n_candidates)
    kind = as_choice("form", form, FORMS)
    strategy = as_choice("search", search, ("coordinate", "diagonal"))
    fixed: tuple[float, ...] | None = None
    if alphas is not None:
        arr = as_vector("alphas", alphas, F1)
        if np.any(arr <= 0) or np.any(arr >= 1):
            raise ValueError(f"alphas must lie in the open interval (0, 1); got {arr.tolist()!r}")
        fixed = tuple(float(a) for a in arr)
    powers, Bw, Dw, s = mcv_candidate_matrices(A_arr, Bd_arr, D_arr, F1, scales, form=kind, C=C_arr)
    # The filter candidates use y[k-i] = C A x[k-i-1] + ...: the measurement map is C A.
    C_eff = C_arr if kind == "predictor" else C_arr @ A_arr
    label = "C" if kind == "predictor" else "C A"
    for i, Ai in enumerate(powers):
        require_detectable(Ai, C_eff, what=f"for MCV candidate {i} (pair (A^{i + 1}, {label}))")
    first = (solver or DEFAULT_SOLVER).upper()

    # Scaling pass at the starting alphas (identity coordinates), then compile the
    # problem once in the coordinates where P is close to I.
    start = fixed if fixed is not None else (0.5,) * F1
    base = _MCVProblem(powers, Bw, Dw, C_eff, E_arr, np.eye(n))
    base.set_alpha(start)
    attempt(base.problem, first)
    solves = 1
    T = np.eye(n) if base.P.value is None else congruence_scaling(base.lyapunov())
    lmi = _MCVProblem(powers, Bw, Dw, C_eff, E_arr, T)

    cache: dict[tuple[float, ...], float] = {}

    def evaluate(alpha: tuple[float, ...]) -> float:
        key = tuple(round(a, 12) for a in alpha)
        if key not in cache:
            cache[key] = lmi.evaluate(key, first)
        return cache[key]

    if fixed is not None:
        chosen = fixed
        lmi.set_alpha(fixed)
        fixed_result = solve(lmi.problem, what="mcv_design at the given alphas", solver=solver)
        solves += len(fixed_result.attempts)
        gamma_min = math.sqrt(max(float(value_of(lmi.mu)), 0.0))
    else:
        chosen, value = _search(evaluate, F1, diagonal_only=strategy == "diagonal")
        if not math.isfinite(value):
            raise InfeasibleDesignError(
                f"mcv_design: the invariance LMIs must be feasible for some alpha; got no "
                f"(near-)optimal solve among {lmi.solves} alpha vectors (statuses "
                f"{lmi.statuses}; diagonal scan {DIAGONAL_GRID})",
                status=lmi.last_status,
            )
        gamma_min = value
    # Final, centred solve at the certified level gamma = (1 + GAMMA_SLACK) gamma_min.
    gamma = (1.0 + GAMMA_SLACK) * gamma_min
    lmi.set_alpha(chosen)
    lmi.mu_cap.value = gamma**2
    result = solve(lmi.centred, what="mcv_design", gamma=gamma, solver=solver)
    solves += lmi.solves + 1
    if float(value_of(lmi.t)) <= 0.0:
        raise InfeasibleDesignError(
            f"mcv_design: the invariance LMIs must hold with a positive margin at gamma = "
            f"{gamma:.6g}; got margin {float(value_of(lmi.t)):.3g}",
            status=result.status,
            gamma=gamma,
        )
    P = lmi.lyapunov()
    gains = lmi.gains()
    alpha_arr = np.asarray(chosen, dtype=np.float64)
    _check_invariance(powers, Bw, Dw, C_eff, E_arr, gains, P, alpha_arr, gamma, result.status)
    L = gains if kind == "predictor" else np.einsum("ij,fjp->fip", A_arr, gains)
    return MCVDesign(
        L=readonly(L),
        gamma=gamma,
        gamma_min=gamma_min,
        alphas=readonly(alpha_arr),
        P=readonly(P),
        status=result.status,
        solver=result.solver,
        n_solves=solves,
        scales=readonly(s),
        E=readonly(E_arr),
        form=kind,
        K=None if kind == "predictor" else readonly(gains),
    )


def _as_weights(weights: ArrayLike | None, F1: int) -> NDArray[np.int64]:
    if weights is None:
        return np.ones(F1, dtype=np.int64)
    arr = np.asarray(weights)
    if arr.shape != (F1,) or not np.issubdtype(arr.dtype, np.integer) or np.any(arr < 1):
        raise ValueError(f"weights must be {F1} integers >= 1 (one per candidate); got {weights!r}")
    return arr.astype(np.int64)


@dataclass
class _History:
    """Sample history of a batch of MCV runs (index ``i`` = ``i`` steps back)."""

    x: FloatArray  # (N, F1 + 1, n): x_hat[k-i|k-i-1], i = 0..F1 (both forms)
    y: FloatArray  # (N, F1, p): y[k-i], i = 0..F1-1
    ok: BoolArray  # (N, F1): sample y[k-i] complete
    u: FloatArray  # (N, F1, m): u[k-1-i], i = 0..F1-1
    k: int = 0


class MCVObserver(Runner):
    """MCV observer runner: median of candidate vectors; returns ``x_hat[k|k]``.

    The runner follows the design's ``form``.

    Filter form (``design.form == "filter"``). The observer keeps the predictions
    ``x_p[k] = x_hat[k|k-1] = A x_hat[k-1|k-1] + B u[k-1]`` (``x_p[0] = x0``) and
    the last ``F1`` samples. At step ``k`` candidate ``i`` of ``x[k]`` uses the
    single sample ``y[k-i]``::

        x_i[k] = A^i x_p[k-i] + K_i (y[k-i] - C x_p[k-i]) + sum_{j=1..i} A^(j-1) B u[k-j]

    (the measurement update of ``x_p[k-i]`` propagated ``i`` steps with the known
    inputs); ``x_hat[k|k]`` is selected from them and ``x_p[k+1] = A x_hat[k|k] +
    B u[k]``. Candidate 0 is the ordinary filter-form update ``x_p[k] + K_0 (y[k] -
    C x_p[k])``. The score of candidate ``i`` is the sum of its innovation,
    ``r_i = 1^T (y[k-i] - C x_p[k-i])``.

    Predictor form (``design.form == "predictor"``, the paper's). The observer keeps
    the MCV estimates ``x_hat[k]`` (a one-step prediction of ``x[k]`` from data up to
    ``k-1``, as in the paper) and the last ``F1`` samples. At step ``k`` it forms
    the candidates of ``x[k+1]`` without the common term ``B u[k]``::

        c_i = (A^(i+1) - L_i C) x_hat[k-i] + L_i y[k-i] + sum_{j=1..i} A^j B u[k-j]

    selects ``m`` from them, and sets ``x_hat[k+1] = m + B u[k]``. The score is the
    authors' ``r_i = 1^T y[k-i] - 1^T C x_hat[k-i-1] + 1^T C B u[k-i-1]``, exactly as
    they coded it.

    Selection:

    - ``"median"`` (the seed's method): element-wise (lower) median of the candidate
      vectors;
    - ``"score"`` (the authors' code): the candidate whose scalar score is the lower
      median.
    - ``"gated"``: the newest candidate within ``gate`` of the median in the ``P``
      norm (``sqrt(d^T P d)``, ``P`` of the design), else the median (module
      docstring, "Filter form").

    ``weights`` (integers, one per candidate, e.g. ``(4, 2, 2, 1)``) repeat a
    candidate (its vector or its score) before the median is taken. The lower median
    of ``N`` values is the ``(N - 1) // 2``-th smallest; ties are broken by candidate
    index. A candidate whose sample ``y[k-i]`` has any channel missing (mask False)
    drops out; with no candidate left the estimate is propagated open loop. During
    start-up, for ``k < F1`` (until every candidate and, for the score, the estimate
    before its sample exist), the plain one-step observer with ``K_0`` (``L_0``) is
    used.

    Output. With ``output="filtered"`` (default) :meth:`step` returns
    ``x_hat[k|k]``; with ``output="predicted"`` it returns ``x_hat[k|k-1]``. The
    filter form gives both natively: its ``x_hat[k|k]`` is the selected candidate,
    whose error ``e[k|k]`` the design keeps in the invariant ellipsoid. The
    predictor form's ``x_hat[k|k]`` is ``A^-1 m = A^-1 (x_hat[k+1] - B u[k])``, the
    measurement update consistent with the paper's predictor (``x_hat[k] + A^-1 L_0
    (y[k] - C x_hat[k])`` whenever candidate 0 is selected), which keeps its outlier
    rejection but nothing bounds its error: it is ``A^-1 (e[k+1|k] - Bd w[k])``, and
    on the paper's plant costs about 40 times the one-step filter's MSE on clean
    data. It needs an invertible ``A``. Score ``x_hat[k|k]`` with a filter-form
    design; use the predictor form for the paper's ``x_hat[k|k-1]``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    design : MCVDesign
        From :func:`mcv_design` (``design.L`` has shape (F1, n, p)).
    selection : {"median", "score"}
    weights : sequence of int, length F1, optional
        Integer weights (all 1 by default).
    x0 : array_like, shape (n,), optional
        Initial estimate ``x_hat[0|-1]`` (zeros by default).
    output : {"filtered", "predicted"}
    startup : {"one_step", "prior"}
        For ``k < F1``: ``"one_step"`` (the paper's) runs the one-step observer
        with candidate 0 only; ``"prior"`` lets the prediction ``x_hat[k|k-1]``
        (propagated from the prior ``x0``) stand in for each candidate whose sample
        would precede step 0, so the median (or the gate) protects the first steps
        too. ``"prior"`` needs ``selection="median"`` or ``"gated"``.
    gate : float
        ``P``-norm radius of ``selection="gated"``, > 0; default
        :data:`GATE_RADIUS` (2, the largest distance between two candidates in the
        invariant ellipsoid).

    Attributes
    ----------
    form : str
        ``design.form``: ``"filter"`` (gains ``K_i``) or ``"predictor"`` (gains ``L_i``).
    output : str
        What :meth:`step` returns (see above).
    n, m, p, F1 : int

    Raises
    ------
    ValueError
        ``output="filtered"`` with a predictor-form design and a singular ``A``; bad
        ``selection`` or ``weights``.

    Examples
    --------
    >>> import numpy as np
    >>> design = mcv_design([[0.5]], [[1.0]], [[0.1]], [[0.1]], [[1.0]], n_candidates=3)
    >>> obs = MCVObserver([[0.5]], [[1.0]], [[1.0]], design, selection="score")
    >>> xs = obs.filter(np.ones((6, 1)), masks=np.ones((6, 1), dtype=bool))
    >>> xs.shape, obs.form, obs.output
    ((6, 1), 'predictor', 'filtered')
    >>> fdesign = mcv_design([[0.5]], [[1.0]], [[0.1]], [[0.1]], [[1.0]], 3, form="filter")
    >>> MCVObserver([[0.5]], [[1.0]], [[1.0]], fdesign).form
    'filter'
    """

    no_covariance_reason = (
        "the median selection has none; its invariant ellipsoid is a bound under bounded noise"
    )

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        design: MCVDesign,
        selection: str = "median",
        weights: ArrayLike | None = None,
        x0: ArrayLike | None = None,
        *,
        output: str = "filtered",
        startup: str = "one_step",
        gate: float = GATE_RADIUS,
    ) -> None:
        self.A = as_square("A", A)
        self.n = self.A.shape[0]
        self.B = as_matrix("B", B, (self.n, None))
        self.m = self.B.shape[1]
        self.C = as_matrix("C", C, (None, self.n))
        self.p = self.C.shape[0]
        if not isinstance(design, MCVDesign):
            raise TypeError(f"design must be an MCVDesign (from mcv_design); got {design!r}")
        self.form = as_choice("design.form", design.form, FORMS)
        gains = design.L if self.form == "predictor" else design.K
        name = "design.L" if self.form == "predictor" else "design.K"
        G_arr = np.asarray(gains, dtype=np.float64)
        if G_arr.ndim != 3 or G_arr.shape[1:] != (self.n, self.p):
            raise DimensionError(
                f"{name} must have shape (F1, {self.n}, {self.p}); got shape {G_arr.shape}"
            )
        self.L = np.asarray(design.L, dtype=np.float64)
        self.K = None if self.form == "predictor" else G_arr
        self.F1 = G_arr.shape[0]
        self.selection = as_choice("selection", selection, SELECTIONS)
        self.weights = _as_weights(weights, self.F1)
        self.output = as_choice("output", output, ("filtered", "predicted"))
        self.startup = as_choice("startup", startup, ("one_step", "prior"))
        if self.startup == "prior" and self.selection == "score":
            raise ValueError(
                "startup='prior' needs selection='median' or 'gated' (a prediction has no "
                "score); got selection='score'"
            )
        self.gate = as_positive_float("gate", gate)
        self._P = np.asarray(design.P, dtype=np.float64)
        self.x0 = np.zeros(self.n) if x0 is None else as_vector("x0", x0, self.n)
        self._A_inv: FloatArray | None = None
        if self.output == "filtered" and self.form == "predictor":
            rank = int(np.linalg.matrix_rank(self.A))
            if rank < self.n:
                raise ValueError(
                    f"A must be invertible for output='filtered' with a predictor-form design "
                    f"(x_hat[k|k] = A^-1 m); got rank {rank} < {self.n}; use "
                    f"output='predicted' or a form='filter' design"
                )
            self._A_inv = np.asarray(np.linalg.inv(self.A), dtype=np.float64)
        powers = [np.linalg.matrix_power(self.A, i) for i in range(self.F1 + 1)]
        if self.form == "predictor":
            # G_i = A^(i+1) - L_i C; input maps A^j B (j = 1 .. F1-1) for u[k-j].
            self._G = np.stack([powers[i + 1] - G_arr[i] @ self.C for i in range(self.F1)])
            self._AjB = np.stack([powers[j] @ self.B for j in range(self.F1)])
        else:
            # A^i - K_i C; input maps A^(j-1) B (j = 1 .. F1-1) for u[k-j].
            self._G = np.stack([powers[i] - G_arr[i] @ self.C for i in range(self.F1)])
            self._AjB = np.stack(
                [np.zeros((self.n, self.m))] + [powers[j - 1] @ self.B for j in range(1, self.F1)]
            )
        self._gains = G_arr
        self._score_u = np.ones(self.p) @ self.C @ self.B  # 1^T C B, shape (m,)
        self._score_x = np.ones(self.p) @ self.C  # 1^T C, shape (n,)
        self._expand = np.repeat(np.arange(self.F1), self.weights)
        self.reset()

    # -- batch core -----------------------------------------------------------------
    def _init_state(self, N: int) -> _History:
        F1 = self.F1
        return _History(
            x=np.broadcast_to(self.x0, (N, F1 + 1, self.n)).copy(),
            y=np.zeros((N, F1, self.p)),
            ok=np.zeros((N, F1), dtype=bool),
            u=np.zeros((N, F1, self.m)),
        )

    def _advance(self, st: _History, y: FloatArray, u: FloatArray, mask: BoolArray) -> FloatArray:
        """One step for a batch: ``y (N, p)``, ``u (N, m)``, ``mask (N, p)``.

        Returns the selection: ``x_hat[k|k]`` (filter form) or ``m`` (predictor form).
        """
        x, ys, ok, us = st.x, st.y, st.ok, st.u
        k = st.k
        ys[:, 1:] = ys[:, :-1].copy()
        ok[:, 1:] = ok[:, :-1].copy()
        ys[:, 0] = y
        ok[:, 0] = np.all(mask, axis=1)
        F1 = self.F1
        # Candidates (N, F1, n): the filter form's x_i[k], the predictor's c_i.
        cand = np.einsum("inj,bij->bin", self._G, x[:, :F1]) + np.einsum(
            "inp,bip->bin", self._gains, ys
        )
        if F1 > 1:
            # sum over j = 1..i of (A^(j-1) or A^j) B u[k-j]; us[:, j-1] = u[k-j]
            terms = np.einsum("jnm,bjm->bjn", self._AjB[1:], us[:, : F1 - 1])
            cand[:, 1:] += np.cumsum(terms, axis=1)
        if self.form == "filter":
            fallback = x[:, 0]  # x_hat[k|k-1]
            # innovation sums 1^T (y[k-i] - C x_p[k-i])
            scores = ys.sum(axis=2) - x[:, :F1] @ self._score_x
        else:
            fallback = x[:, 0] @ self.A.T
            # r_i = 1^T y[k-i] - 1^T C x_hat[k-i-1] + 1^T C B u[k-i-1]
            scores = ys.sum(axis=2) - x[:, 1:] @ self._score_x + us @ self._score_u
        if k < F1 and self.startup == "one_step":
            chosen = np.where(ok[:, :1], cand[:, 0], fallback)
        elif k < F1:
            # Candidates whose sample would precede step 0 are the prediction itself.
            cand[:, k + 1 :] = fallback[:, None]
            avail = ok.copy()
            avail[:, k + 1 :] = True
            chosen = self._select(cand, scores, avail, fallback)
        else:
            chosen = self._select(cand, scores, ok, fallback)
        # shift the estimate and input histories
        x[:, 1:] = x[:, :-1].copy()
        if self.form == "filter":
            x[:, 0] = chosen @ self.A.T + u @ self.B.T
        else:
            x[:, 0] = chosen + u @ self.B.T
        us[:, 1:] = us[:, :-1].copy()
        us[:, 0] = u
        st.k = k + 1
        return chosen

    def _select(
        self, cand: FloatArray, scores: FloatArray, ok: BoolArray, fallback: FloatArray
    ) -> FloatArray:
        expand = self._expand  # candidate index of each weighted copy
        avail_c = ok
        avail = ok[:, expand]  # (N, W)
        count = avail.sum(axis=1)  # (N,)
        pos = np.maximum(count - 1, 0) // 2  # lower median position
        if self.selection in ("median", "gated"):
            vals = np.where(avail[:, :, None], cand[:, expand], np.nan)  # (N, W, n)
            vals = np.sort(vals, axis=1)  # NaN last
            picked = np.take_along_axis(vals, pos[:, None, None], axis=1)[:, 0]
            if self.selection == "gated":
                # The newest candidate that is not provably corrupted, else the median.
                d = cand - picked[:, None]
                radius2 = np.einsum("bfi,ij,bfj->bf", d, self._P, d)
                consistent = avail_c & (radius2 <= self.gate**2)
                newest = np.argmax(consistent, axis=1)
                any_ok = consistent.any(axis=1)
                best = cand[np.arange(cand.shape[0]), newest]
                picked = np.where(any_ok[:, None], best, picked)
        else:
            s = np.where(avail, scores[:, expand], np.nan)
            order = np.argsort(s, axis=1, kind="stable")  # NaN last; ties by index
            which = expand[np.take_along_axis(order, pos[:, None], axis=1)[:, 0]]
            picked = cand[np.arange(cand.shape[0]), which]
        return np.where((count > 0)[:, None], picked, fallback)

    def _out(self, chosen: FloatArray, x_prev: FloatArray) -> FloatArray:
        if self.output == "predicted":
            return x_prev
        if self.form == "filter":
            return chosen
        assert self._A_inv is not None
        return chosen @ self._A_inv.T

    # -- protocol ---------------------------------------------------------------------
    def reset(self) -> None:
        """Return to ``x_hat[0|-1] = x0`` and an empty sample history."""
        self._state = self._init_state(1)

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Process ``y[k]`` (and store ``u[k]``); return ``x_hat[k|k]`` (see ``output``)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, self.p, self.m)
        x_prev = self._state.x[0, 0].copy()
        chosen = self._advance(self._state, y_arr[None], u_arr[None], mask_arr[None])
        return self._out(chosen, x_prev[None])[0]

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """The MCV recursion from ``x0``, vectorised over the batch (``output`` as in ``step``)."""
        N, T, _ = ys.shape
        st = self._init_state(N)
        out = np.empty((N, T, self.n))
        for t in range(T):
            x_prev = st.x[:, 0].copy()
            chosen = self._advance(st, ys[:, t], us[:, t], masks[:, t])
            out[:, t] = self._out(chosen, x_prev)
        return out
