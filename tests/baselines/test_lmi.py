"""Shared LMI machinery: symmetrisation, margins, solver policy and fallback, scaling."""

from __future__ import annotations

from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest

import baselines.lmi as lmi
from baselines.errors import InfeasibleDesignError
from baselines.lmi import (
    LMI_MARGIN,
    InaccurateSolutionWarning,
    SolveResult,
    attempt,
    congruence_scaling,
    constraint_margin,
    positive_definite,
    solve,
    sym,
    value_of,
)

A_JORDAN = np.array([[0.5, 1.0, 0.0], [0.0, 0.5, 1.0], [0.0, 0.0, 0.5]])


def lyapunov_problem() -> tuple[cp.Problem, cp.Variable]:
    """min trace P s.t. P - A^T P A >= I: solution = the Lyapunov solution (closed form check)."""
    P = cp.Variable((3, 3), symmetric=True)
    problem = cp.Problem(
        cp.Minimize(cp.trace(P)), [positive_definite(P - A_JORDAN.T @ P @ A_JORDAN - np.eye(3))]
    )
    return problem, P


def lyapunov_solution() -> np.ndarray:
    from scipy.linalg import solve_discrete_lyapunov

    return solve_discrete_lyapunov(A_JORDAN.T, np.eye(3))


def test_sym_is_exact_symmetric_part() -> None:
    X = cp.Variable((2, 2))
    X.value = np.array([[1.0, 2.0], [4.0, 3.0]])
    np.testing.assert_array_equal(sym(X).value, [[1.0, 3.0], [3.0, 3.0]])
    # A block matrix written consistently is unchanged by sym().
    P = cp.Variable((2, 2), symmetric=True)
    P.value = np.array([[2.0, 0.5], [0.5, 1.0]])
    A = np.array([[0.3, 1.0], [0.0, 0.2]])
    block = cp.bmat([[P, P @ A], [A.T @ P, P]])
    np.testing.assert_array_equal(sym(block).value, block.value)


def test_positive_definite_imposes_the_margin() -> None:
    P = cp.Variable((2, 2), symmetric=True)
    problem = cp.Problem(cp.Minimize(cp.trace(P)), [positive_definite(P, margin=0.25)])
    result = solve(problem, what="margin test")
    assert result.status == "optimal" and result.solver == "CLARABEL"
    np.testing.assert_allclose(np.linalg.eigvalsh(P.value), [0.25, 0.25], atol=1e-7)
    assert result.margin >= -1e-8


def test_positive_definite_rejects_non_square() -> None:
    with pytest.raises(ValueError, match=r"expr must be a square expression; got shape \(2, 3\)"):
        positive_definite(cp.Variable((2, 3)))


def test_solve_matches_the_lyapunov_equation() -> None:
    problem, P = lyapunov_problem()
    result = solve(problem, what="lyapunov")
    assert isinstance(result, SolveResult)
    assert result.attempts == (("CLARABEL", "optimal"),)
    # The margin LMI_MARGIN * I on the constraint shifts the solution by O(1e-7).
    np.testing.assert_allclose(P.value, lyapunov_solution() * (1 + LMI_MARGIN), rtol=1e-6)
    assert result.value == pytest.approx(np.trace(lyapunov_solution()), rel=1e-6)


def test_infeasible_raises_with_status_and_gamma() -> None:
    P = cp.Variable((2, 2), symmetric=True)
    problem = cp.Problem(cp.Minimize(0), [positive_definite(P), positive_definite(-P - np.eye(2))])
    with pytest.raises(
        InfeasibleDesignError, match=r"toy: the LMI must be feasible at gamma = 0.5"
    ) as info:
        solve(problem, what="toy", gamma=0.5)
    assert info.value.status == "infeasible"
    assert info.value.gamma == 0.5
    assert isinstance(info.value, RuntimeError)


def test_unbounded_raises() -> None:
    x = cp.Variable()
    problem = cp.Problem(cp.Minimize(x), [positive_definite(cp.reshape(-x, (1, 1), order="F"))])
    with pytest.raises(InfeasibleDesignError, match="got status 'unbounded'") as info:
        solve(problem, what="toy")
    assert info.value.status == "unbounded"
    assert info.value.gamma is None


def test_relaxed_clarabel_retry(monkeypatch: pytest.MonkeyPatch) -> None:
    # Two interior-point iterations end "optimal_inaccurate": CLARABEL at 1e-7 is next.
    monkeypatch.setitem(lmi.SOLVER_OPTIONS, "CLARABEL", {"max_iter": 2})
    problem, P = lyapunov_problem()
    result = solve(problem, what="lyapunov")
    assert result.attempts == (("CLARABEL", "optimal_inaccurate"), ("CLARABEL_RELAXED", "optimal"))
    assert result.solver == "CLARABEL_RELAXED" and result.status == "optimal"
    np.testing.assert_allclose(P.value, lyapunov_solution(), rtol=1e-6)


def test_fallback_to_scs_when_clarabel_is_not_optimal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(lmi.SOLVER_OPTIONS, "CLARABEL", {"max_iter": 2})
    monkeypatch.setitem(lmi.SOLVER_OPTIONS, "CLARABEL_RELAXED", {"max_iter": 1})
    problem, P = lyapunov_problem()
    result = solve(problem, what="lyapunov")
    assert [name for name, _ in result.attempts] == ["CLARABEL", "CLARABEL_RELAXED", "SCS"]
    assert result.attempts[-1] == ("SCS", "optimal")
    assert result.solver == "SCS" and result.status == "optimal"
    np.testing.assert_allclose(P.value, lyapunov_solution(), rtol=1e-4)


def test_all_inaccurate_warns_with_the_numbers(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(lmi.SOLVER_OPTIONS, "CLARABEL", {"max_iter": 2})
    monkeypatch.setitem(lmi.SOLVER_OPTIONS, "CLARABEL_RELAXED", {"max_iter": 1})  # user_limit
    monkeypatch.setitem(lmi.SOLVER_OPTIONS, "SCS", {"max_iters": 5})
    problem, P = lyapunov_problem()
    match = r"lyapunov: solvers returned .*objective .* margin"
    with pytest.warns(InaccurateSolutionWarning, match=match):
        result = solve(problem, what="lyapunov")
    assert result.status == "optimal_inaccurate"
    assert result.solver == "SCS"
    assert P.value is not None


def test_no_solution_at_all_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []

    def failing(problem: cp.Problem, solver: str = "CLARABEL") -> str:
        calls.append(solver)
        return "solver_error"

    monkeypatch.setattr(lmi, "attempt", failing)
    problem, _ = lyapunov_problem()
    with pytest.raises(
        InfeasibleDesignError, match=r"lyapunov: the LMI must be solved to optimality at gamma = 2"
    ) as info:
        solve(problem, what="lyapunov", gamma=2.0)
    assert info.value.status == "solver_error" and info.value.gamma == 2.0
    assert calls == ["CLARABEL", "CLARABEL_RELAXED", "SCS"]


def test_unknown_solver_is_rejected() -> None:
    problem, _ = lyapunov_problem()
    with pytest.raises(
        ValueError, match=r"solver must be one of \['CLARABEL', 'SCS'\]; got 'MOSEK'"
    ):
        solve(problem, what="x", solver="MOSEK")


def test_scs_first_then_clarabel() -> None:
    problem, P = lyapunov_problem()
    result = solve(problem, what="lyapunov", solver="scs")
    assert result.attempts[0][0] == "SCS"
    np.testing.assert_allclose(P.value, lyapunov_solution(), rtol=1e-4)


def test_attempt_reports_status_without_raising() -> None:
    P = cp.Variable((2, 2), symmetric=True)
    problem = cp.Problem(cp.Minimize(0), [positive_definite(P), positive_definite(-P - np.eye(2))])
    assert attempt(problem) == "infeasible"


def test_congruence_scaling_whitens() -> None:
    rng = np.random.default_rng(0)
    X = rng.standard_normal((3, 4, 4))
    P = X @ np.swapaxes(X, 1, 2) + 1e-3 * np.eye(4)
    T = congruence_scaling(P)
    np.testing.assert_allclose(
        np.swapaxes(T, 1, 2) @ P @ T, np.broadcast_to(np.eye(4), (3, 4, 4)), atol=1e-8
    )
    np.testing.assert_allclose(T, np.swapaxes(T, 1, 2))


def test_constraint_margin_and_value_of() -> None:
    P = cp.Variable((2, 2), symmetric=True)
    constraint = positive_definite(P, margin=0.1)
    assert np.isnan(constraint_margin([constraint]))
    with pytest.raises(RuntimeError, match="must have a value after a solve; got None"):
        value_of(P)
    P.value = np.diag([0.3, 2.0])
    assert constraint_margin([constraint, P[0, 0] >= 0]) == pytest.approx(0.2)
    assert constraint_margin([]) == np.inf


def test_package_exports_are_lazy() -> None:
    import subprocess
    import sys

    import baselines

    for name, module in baselines._MODULE_OF.items():
        assert name in baselines.__all__
        assert getattr(baselines, name) is getattr(__import__(module, fromlist=[name]), name)
    code = "import sys, baselines; assert 'cvxpy' not in sys.modules; baselines.hinf_norm"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=str(Path(__file__).parents[2]))
