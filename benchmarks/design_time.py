"""Design-time benchmark of the LMI baselines (run by hand, not a test).

Prints the median wall time of a few repeats of

- the H-infinity filter on the ZOH mass-spring-damper (n = 2),
- the multirate observer on the IEEE Access 2023 plant (n = 3, M = 6, cyclic n = 18),
- the periodic Kalman LMI on the same plant,
- the MCV design on the SICE JCMSI 2021 plant (F1 = 3), with the number of LMI
  solves its alpha search used,

and, as a reference in the same run, the cost of the authors' approach (one LMI solve
per point of a 30 x 30 x 30 alpha grid = 27,000 solves): the time of one solve of the
compiled, parametrised MCV LMI is measured on a coarse grid (``--grid`` points per
axis, all solved), and extrapolated to 27,000; the best gamma of that coarse grid is
shown next to the searched one.

Usage, from the repository root (with the package installed, ``pip install -e .``,
or with ``PYTHONPATH=.``)::

    python benchmarks/design_time.py [--repeats 5] [--grid 6]
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg import expm

from baselines.hinf import hinf_filter
from baselines.lmi import DEFAULT_SOLVER, attempt, congruence_scaling
from baselines.mcv import _MCVProblem, mcv_candidate_matrices, mcv_design
from baselines.multirate import multirate_observer, periodic_kalman_lmi, sensor_masks
from obsgym.threads import blas_threads, limit_blas_threads

AUTHORS_GRID_POINTS = 27_000


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Median wall time (s) over ``repeats`` calls, and the last result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def msd() -> tuple[np.ndarray, ...]:
    Ac = np.array([[0.0, 1.0], [-2.0, -0.5]])
    Bc = np.array([[0.0], [1.0]])
    E = expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * 0.1)
    return E[:2, :2], np.array([[1.0, 0.0]]), np.diag([0.1, 0.1]), np.array([[0.0, 0.3]])


def ieee_access() -> tuple[np.ndarray, ...]:
    T = np.array([[1.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    A0 = np.array([[0.92, 0.1, 0.2], [0.0, 0.90, -0.25], [0.0, 0.0, 0.95]])
    A = np.linalg.solve(T, A0 @ T)
    B = np.array([[2.0], [1.0], [1.0]])
    C = np.array([[1.0, -0.5, 0.0], [0.0, 1.0, 1.0]])
    return A, B, C, sensor_masks([2, 6])


def mcv_plant() -> tuple[np.ndarray, ...]:
    A = np.array([[0.7, 0.5, -0.1], [0.0, 0.7, 0.1], [-0.3, 0.0, 0.9]])
    Bd = np.array([[0.1], [0.1], [0.2]])
    C = np.array([[1.0, 2.0, -1.0], [0.0, -5.0, -0.2]])
    D = np.array([[0.01], [0.02]])
    E = np.array([[1.0, 1.0, 1.0]])
    return A, C, Bd, D, E


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="repeats per design (median)")
    parser.add_argument("--grid", type=int, default=6, help="coarse alpha grid points per axis")
    args = parser.parse_args()
    rows: list[tuple[str, float, str]] = []

    A, C, Bd, D = msd()
    t, d = timed(lambda: hinf_filter(A, C, Bd, D), args.repeats)
    rows.append(
        ("H-infinity filter, MSD (n=2)", t, f"gamma={d.gamma:.6f} achieved={d.achieved:.6f}")
    )

    A, B, C, masks = ieee_access()
    t, d = timed(lambda: multirate_observer(A, 0.2 * B, C, 0.05 * np.eye(2), masks), args.repeats)
    rows.append(
        (
            "multirate observer, IEEE Access (n=3, M=6)",
            t,
            f"gamma={d.gamma:.6f} rho={d.spectral_radius:.4f}",
        )
    )
    t, k = timed(
        lambda: periodic_kalman_lmi(A, C, 0.04, 0.0025 * np.eye(2), masks, G=B), args.repeats
    )
    rows.append(("periodic Kalman LMI, IEEE Access (n=3, M=6)", t, f"trace P={k.trace:.6f}"))

    A, C, Bd, D, E = mcv_plant()
    t, m = timed(lambda: mcv_design(A, C, Bd, D, E, n_candidates=3), args.repeats)
    rows.append(
        (
            "MCV design, SICE JCMSI plant (F1=3)",
            t,
            f"gamma_min={m.gamma_min:.6f} alphas={np.round(m.alphas, 3).tolist()} "
            f"LMI solves={m.n_solves}",
        )
    )
    mcv_time, mcv_solves = t, m.n_solves

    # Authors' approach: one solve per alpha grid point. Coarse grid, all solved, with the
    # same compiled parametric problem (the cheapest possible per-point cost).
    powers, Bw, Dw, _ = mcv_candidate_matrices(A, Bd, D, 3)
    base = _MCVProblem(powers, Bw, Dw, C, E, np.eye(3))
    base.set_alpha((0.5, 0.5, 0.5))
    attempt(base.problem, DEFAULT_SOLVER)  # scaling pass, as in mcv_design
    lmi = _MCVProblem(powers, Bw, Dw, C, E, congruence_scaling(base.lyapunov()))
    axis = np.linspace(0.05, 0.95, args.grid)
    best = math.inf
    start = time.perf_counter()
    for alpha in itertools.product(axis, axis, axis):
        best = min(best, lmi.evaluate(alpha, DEFAULT_SOLVER))
    grid_time = time.perf_counter() - start
    per_solve = grid_time / lmi.solves
    rows.append(
        (
            f"authors' grid, coarse {args.grid}^3 = {lmi.solves} solves (measured)",
            grid_time,
            f"best gamma={best:.6f} ({per_solve * 1e3:.2f} ms per solve)",
        )
    )
    rows.append(
        (
            f"authors' grid, {AUTHORS_GRID_POINTS} solves (extrapolated)",
            per_solve * AUTHORS_GRID_POINTS,
            f"= {AUTHORS_GRID_POINTS} x {per_solve * 1e3:.2f} ms",
        )
    )

    width = max(len(r[0]) for r in rows)
    print(f"design times (median of {args.repeats} repeats; 1 process)")
    for name, seconds, info in rows:
        print(f"  {name:<{width}}  {seconds:9.3f} s   {info}")
    print(
        f"  MCV search: {mcv_solves} LMI solves in {mcv_time:.2f} s vs "
        f"{AUTHORS_GRID_POINTS} solves in ~{per_solve * AUTHORS_GRID_POINTS:.0f} s "
        f"({per_solve * AUTHORS_GRID_POINTS / mcv_time:.0f}x)"
    )


if __name__ == "__main__":
    with limit_blas_threads(blas_threads()):
        main()
