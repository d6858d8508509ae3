"""Shared cvxpy machinery for the LMI designs (H-infinity, multirate, MCV).

Every LMI design in :mod:`baselines` builds its problem with the helpers of this
module and solves it through :func:`solve`, so that the solver policy, the
strictness margins and the treatment of non-optimal statuses are the same
everywhere.

Solver policy
-------------
1. The problem is solved with CLARABEL (interior point; ``tol_gap_abs``,
   ``tol_gap_rel`` and ``tol_feas`` at ``1e-8``, see :data:`SOLVER_OPTIONS`).
2. A status of ``optimal`` is accepted. ``infeasible`` or ``unbounded`` raises
   :class:`~baselines.errors.InfeasibleDesignError` at once (an interior-point
   certificate; a second solver would not change it).
3. Any other outcome (``optimal_inaccurate``, ``infeasible_inaccurate``,
   ``unbounded_inaccurate``, ``user_limit``, or a :class:`cvxpy.error.SolverError`)
   triggers a retry with CLARABEL at tolerances ``1e-7`` (``CLARABEL_RELAXED``:
   CLARABEL often stalls a hair above ``1e-8`` on the dual residual of these
   LMIs), then with SCS (``eps_abs = eps_rel = 1e-7``, at most 20,000
   iterations). The first ``optimal`` is accepted and the design records which
   label gave it (``solver="CLARABEL_RELAXED"`` means: optimal at ``1e-7``).
4. If no attempt is ``optimal`` but one ended ``optimal_inaccurate``, the last
   such solution is returned with an :class:`InaccurateSolutionWarning` that
   states the attempts, the objective value and the worst violation of the strict
   constraints, and the design's ``status`` field says ``"optimal_inaccurate"``.
   Every other outcome raises :class:`~baselines.errors.InfeasibleDesignError`
   with the last status and the ``gamma`` that was asked for.

A gain is therefore never returned after a non-optimal status without a warning
and a ``status`` field that says so. The design functions additionally verify
their result independently (e.g. the H-infinity norm of the error system).

Scaling (two passes)
--------------------
Interior-point accuracy is lost when the Lyapunov matrix is ill conditioned
(the periodic Kalman ``X = P^-1`` of the IEEE Access plant has condition number
``1e5``; the multirate H-infinity ``P`` ``1e3``, where CLARABEL stalls at
``optimal_inaccurate``). The designs therefore solve once with :func:`attempt`
(any status with a solution is good enough: it only chooses coordinates), and,
when that status is not ``optimal`` or the Lyapunov matrix has a condition number
above :data:`RESCALE_COND`, solve the same LMI again in the coordinates
``x~ = T^-1 x`` with ``T`` from :func:`congruence_scaling`, in which the
Lyapunov matrix is close to ``I``. Only the final pass goes through the policy
above; the result is transformed back exactly.

Strictness margins
------------------
LMIs are strict (``M > 0``) in the theory; a solver only handles ``M >= 0``.
:func:`positive_definite` imposes ``M >= LMI_MARGIN * I`` and Lyapunov
matrices are imposed as ``P >= PD_MARGIN * I``. Both margins are absolute;
every design in :mod:`baselines` normalises its LMI so that the identity-like
blocks are of order one (``P - Cz^T Cz``, ``gamma^2 I``, ``alpha I``), so the
margins cost a relative loss of order ``1e-7`` in ``gamma``.

Symmetry
--------
cvxpy cannot prove that a block matrix written with products like ``P @ A``
and their transposes is symmetric. :func:`sym` returns ``(M + M.T) / 2``,
which is exactly the same matrix when the blocks were written consistently,
and every PSD constraint of this package goes through it.

Example
-------
>>> import cvxpy as cp
>>> import numpy as np
>>> P = cp.Variable((2, 2), symmetric=True)
>>> A = np.array([[0.5, 1.0], [0.0, 0.5]])
>>> lyap = positive_definite(cp.bmat([[P, P @ A], [A.T @ P, P]]))
>>> prob = cp.Problem(cp.Minimize(cp.trace(P)), [lyap, positive_definite(P - np.eye(2))])
>>> result = solve(prob, what="Lyapunov example")
>>> result.status, result.solver
('optimal', 'CLARABEL')
>>> bool(np.max(np.abs(np.linalg.eigvals(A))) < 1)
True
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from baselines.errors import InfeasibleDesignError

__all__ = [
    "DEFAULT_SOLVER",
    "FALLBACK_SOLVER",
    "LMI_MARGIN",
    "PD_MARGIN",
    "RESCALE_COND",
    "SOLVER_BACKEND",
    "SOLVER_CHAIN",
    "SOLVER_OPTIONS",
    "InaccurateSolutionWarning",
    "SolveResult",
    "attempt",
    "congruence_scaling",
    "constraint_margin",
    "positive_definite",
    "solve",
    "sym",
    "value_of",
]

FloatArray = NDArray[np.float64]

#: Margin of a strict LMI: ``M > 0`` is imposed as ``M >= LMI_MARGIN * I``.
LMI_MARGIN = 1e-7
#: Margin of a Lyapunov matrix: ``P > 0`` is imposed as ``P >= PD_MARGIN * I``.
PD_MARGIN = 1e-7
#: The first solver tried.
DEFAULT_SOLVER = "CLARABEL"
#: The solver tried last when the others do not report ``optimal``.
FALLBACK_SOLVER = "SCS"
#: Options of each solver label (cvxpy keyword arguments). ``CLARABEL_RELAXED`` is
#: CLARABEL at tolerances ``1e-7``, tried before SCS.
SOLVER_OPTIONS: dict[str, dict[str, float | int | bool]] = {
    "CLARABEL": {"tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8, "tol_feas": 1e-8, "max_iter": 200},
    "CLARABEL_RELAXED": {
        "tol_gap_abs": 1e-7,
        "tol_gap_rel": 1e-7,
        "tol_feas": 1e-7,
        "max_iter": 200,
    },
    "SCS": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 20_000},
}
#: The cvxpy solver behind each label.
SOLVER_BACKEND = {"CLARABEL": "CLARABEL", "CLARABEL_RELAXED": "CLARABEL", "SCS": "SCS"}
#: Order of the attempts for each first solver a caller may choose.
SOLVER_CHAIN = {
    "CLARABEL": ("CLARABEL", "CLARABEL_RELAXED", "SCS"),
    "SCS": ("SCS", "CLARABEL", "CLARABEL_RELAXED"),
}
#: A first-pass Lyapunov matrix with a larger condition number triggers a rescaled pass.
RESCALE_COND = 1e2

_ACCEPT = {cp.OPTIMAL}
_CERTIFIED_FAIL = {cp.INFEASIBLE, cp.UNBOUNDED}
_CVXPY_INACCURATE_MSG = r"Solution may be inaccurate.*"


class InaccurateSolutionWarning(UserWarning):
    """Both solvers ended ``optimal_inaccurate``; the design is returned anyway."""


@dataclass(frozen=True)
class SolveResult:
    """Outcome of :func:`solve`.

    Attributes
    ----------
    status : str
        Final cvxpy status (``"optimal"`` or ``"optimal_inaccurate"``).
    solver : str
        The solver whose solution is held by the problem's variables.
    value : float
        The optimal objective value (0.0 for a feasibility problem).
    attempts : tuple of (str, str)
        ``(solver, status)`` of every attempt, in order.
    margin : float
        Smallest eigenvalue of the strict (PSD) constraints at the solution minus
        the margin they were imposed with; ``>= -1e-7`` or so for a clean solve.
    """

    status: str
    solver: str
    value: float
    attempts: tuple[tuple[str, str], ...]
    margin: float

    @classmethod
    def from_problem(cls, problem: cp.Problem, status: str, solver: str) -> SolveResult:
        """Summarise a problem solved once by :func:`attempt`."""
        return _result(problem, status, solver, [(solver, status)])


def sym(expr: cp.Expression) -> cp.Expression:
    """Symmetric part ``(M + M.T) / 2`` of a square cvxpy expression.

    Parameters
    ----------
    expr : cvxpy Expression, shape (N, N)

    Returns
    -------
    cvxpy Expression, shape (N, N)
    """
    return (expr + expr.T) / 2


def value_of(expr: cp.Expression) -> FloatArray:
    """Numerical value of a cvxpy expression after a solve, as a float64 array.

    Raises
    ------
    RuntimeError
        If the expression has no value (the problem was not solved).
    """
    value = expr.value
    if value is None:
        raise RuntimeError(f"expression {expr} must have a value after a solve; got None")
    return np.asarray(value, dtype=np.float64)


def positive_definite(expr: cp.Expression, margin: float = LMI_MARGIN) -> cp.Constraint:
    """The strict LMI ``expr > 0``, imposed as ``sym(expr) >= margin * I``.

    Parameters
    ----------
    expr : cvxpy Expression, shape (N, N)
        A block matrix that is symmetric by construction.
    margin : float
        The strictness margin (:data:`LMI_MARGIN` by default, :data:`PD_MARGIN`
        for Lyapunov matrices).

    Returns
    -------
    cvxpy Constraint
        The PSD constraint ``sym(expr) - margin * I >= 0``.
    """
    size = expr.shape[0]
    if len(expr.shape) != 2 or expr.shape[1] != size:
        raise ValueError(f"expr must be a square expression; got shape {expr.shape}")
    return sym(expr) - margin * np.eye(size) >> 0


def congruence_scaling(P: FloatArray) -> FloatArray:
    """``T = P^-1/2`` (symmetric), so that ``T^T P T = I``; eigenvalues floored at ``1e-12``.

    Parameters
    ----------
    P : ndarray, shape (n, n) or (M, n, n)
        Symmetric positive definite matrix (or a stack of them).

    Returns
    -------
    ndarray, same shape

    Examples
    --------
    >>> congruence_scaling(np.diag([4.0, 0.25])).round(12).tolist()
    [[0.5, 0.0], [0.0, 2.0]]
    """
    arr = np.asarray(P, dtype=np.float64)
    sym_arr = 0.5 * (arr + np.swapaxes(arr, -1, -2))
    w, V = np.linalg.eigh(sym_arr)
    floor = 1e-12 * np.maximum(1.0, w[..., -1:])
    scale = 1.0 / np.sqrt(np.maximum(w, floor))
    return np.asarray((V * scale[..., None, :]) @ np.swapaxes(V, -1, -2), dtype=np.float64)


def constraint_margin(constraints: Sequence[cp.Constraint]) -> float:
    """Smallest eigenvalue of the PSD constraints' matrices at the current values.

    For a constraint built with :func:`positive_definite`, the value is that of
    ``sym(expr) - margin * I``, so a non-negative result means every strict LMI
    holds with at least its stated margin. Non-PSD constraints are skipped.

    Returns
    -------
    float
        ``inf`` when there is no PSD constraint, ``nan`` before a solve.
    """
    worst = np.inf
    for constraint in constraints:
        if not isinstance(constraint, cp.constraints.PSD):
            continue
        value = constraint.args[0].value
        if value is None:
            return float("nan")
        mat = np.asarray(value, dtype=np.float64)
        worst = min(worst, float(np.linalg.eigvalsh(0.5 * (mat + mat.T))[0]))
    return float(worst)


def attempt(problem: cp.Problem, solver: str = DEFAULT_SOLVER) -> str:
    """Solve once, without the policy of :func:`solve`; return the cvxpy status.

    ``solver`` is a label of :data:`SOLVER_OPTIONS` (or any cvxpy solver name).

    For a first (scaling) pass: cvxpy's "may be inaccurate" warning is
    suppressed and a :class:`cvxpy.error.SolverError` becomes the status
    ``"solver_error"``. The caller decides what the status allows.
    """
    with warnings.catch_warnings():
        # cvxpy's generic "Solution may be inaccurate" warning is replaced by the
        # policy of solve() (retry, then a warning that carries the numbers).
        warnings.filterwarnings("ignore", message=_CVXPY_INACCURATE_MSG, category=UserWarning)
        try:
            problem.solve(
                solver=SOLVER_BACKEND.get(solver, solver), **SOLVER_OPTIONS.get(solver, {})
            )
        except cp.error.SolverError:
            return "solver_error"
    return str(problem.status)


def solve(
    problem: cp.Problem,
    *,
    what: str,
    gamma: float | None = None,
    solver: str | None = None,
) -> SolveResult:
    """Solve an LMI problem with the package's solver policy (see module docstring).

    Parameters
    ----------
    problem : cvxpy.Problem
        The LMI problem (with any cvxpy Parameters already set).
    what : str
        Name of the design, used in messages (e.g. ``"hinf_filter"``).
    gamma : float, optional
        The performance level asked for, carried by the error.
    solver : str, optional
        The first solver, ``"CLARABEL"`` (default; then ``CLARABEL_RELAXED``, ``SCS``)
        or ``"SCS"`` (then ``CLARABEL``, ``CLARABEL_RELAXED``).

    Returns
    -------
    SolveResult

    Raises
    ------
    InfeasibleDesignError
        The problem is infeasible, unbounded, or no solver returned a solution.
    """
    first = (solver or DEFAULT_SOLVER).upper()
    if first not in SOLVER_CHAIN:
        raise ValueError(f"solver must be one of {sorted(SOLVER_CHAIN)}; got {solver!r}")
    level = "" if gamma is None else f" at gamma = {gamma:.6g}"
    attempts: list[tuple[str, str]] = []
    for name in SOLVER_CHAIN[first]:
        status = attempt(problem, name)
        attempts.append((name, status))
        if status in _ACCEPT:
            return _result(problem, status, name, attempts)
        if status in _CERTIFIED_FAIL:
            raise InfeasibleDesignError(
                f"{what}: the LMI must be feasible{level}; got status {status!r} from {name}",
                status=status,
                gamma=gamma,
            )
    inaccurate = [name for name, status in attempts if status == cp.OPTIMAL_INACCURATE]
    if inaccurate:
        name = inaccurate[-1]
        if attempts[-1][0] != name:  # restore that solution in the variables
            attempt(problem, name)
        result = _result(problem, cp.OPTIMAL_INACCURATE, name, attempts)
        warnings.warn(
            f"{what}: solvers returned {attempts}; using the {name} solution with objective "
            f"{result.value:.6g} and worst strict-constraint margin {result.margin:.3g}"
            f"{level}",
            InaccurateSolutionWarning,
            stacklevel=2,
        )
        return result
    raise InfeasibleDesignError(
        f"{what}: the LMI must be solved to optimality{level}; got statuses {attempts}",
        status=attempts[-1][1],
        gamma=gamma,
    )


def _result(
    problem: cp.Problem, status: str, solver: str, attempts: list[tuple[str, str]]
) -> SolveResult:
    value = problem.value
    numeric = 0.0 if value is None else float(value)
    return SolveResult(
        status=status,
        solver=solver,
        value=numeric,
        attempts=tuple(attempts),
        margin=constraint_margin(problem.constraints),
    )
