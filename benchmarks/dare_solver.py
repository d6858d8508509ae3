"""DARE solver benchmark: SciPy's ``solve_discrete_are`` against a structured doubling solver.

The steady-state Kalman design solves the filter DARE

    P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + G Q G^T

for its stabilising solution. This script times, in one run and with BLAS limited
to one thread, SciPy's Schur-method solver
(``scipy.linalg.solve_discrete_are(A^T, C^T, G Q G^T, R)``) against the structured
doubling algorithm (SDA, Chu, Fan and Lin 2005) of
:func:`baselines.kalman_designs.kalman_steady_state`, on random plants of two classes:

- ``stable``: ``A`` scaled to a spectral radius drawn from [0.5, 0.95];
- ``unstable``: ``A`` scaled to a spectral radius drawn from [1.05, 1.5];

with ``n = 2..6`` states, ``p = 1`` or ``2`` outputs, ``Q = I``, ``R = I`` (so every
plant is detectable and stabilisable almost surely). Each plant is solved by both
solvers; the per-solve median over ``--repeats`` rounds is summed per class and
printed with the ratio ``SDA time / SciPy time`` (above 1: SciPy is faster) and the
largest relative DARE residual of each solver. The whole design,
``kalman_steady_state`` (solver, checks and gains), is timed beside
python-control's ``dlqe`` on the same plants when python-control is installed.

Usage, from the repository root (with the package installed, ``pip install -e .``,
or with ``PYTHONPATH=.``)::

    python benchmarks/dare_solver.py [--plants 40] [--repeats 5] [--seed 0]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import scipy.linalg

from baselines.kalman_designs import _noise_model, _sda_dare, kalman_steady_state
from obsgym.threads import limit_blas_threads

FloatArray = np.ndarray
Plant = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


def sda_dare(A: FloatArray, C: FloatArray, W: FloatArray, R: FloatArray) -> FloatArray:
    """Filter DARE by the package's structured doubling solver."""
    P = _sda_dare(_noise_model(A, C, W, R, None))
    if P is None:
        raise RuntimeError("the doubling did not converge")
    return P


def scipy_dare(A: FloatArray, C: FloatArray, W: FloatArray, R: FloatArray) -> FloatArray:
    """Filter DARE by SciPy's Schur-method solver, symmetrised."""
    P = scipy.linalg.solve_discrete_are(A.T, C.T, W, R)
    return 0.5 * (P + P.T)


def residual(A: FloatArray, C: FloatArray, W: FloatArray, R: FloatArray, P: FloatArray) -> float:
    """Relative DARE residual ``||A P A^T - A P C^T S^-1 C P A^T + W - P|| / ||P||``."""
    PCt = P @ C.T
    rhs = A @ P @ A.T - A @ PCt @ np.linalg.solve(C @ PCt + R, PCt.T @ A.T) + W
    return float(np.linalg.norm(rhs - P) / max(np.linalg.norm(P), 1e-300))


def random_plants(rng: np.random.Generator, count: int, radii: tuple[float, float]) -> list[Plant]:
    """``count`` plants per ``n = 2..6`` with spectral radius uniform in ``radii``."""
    plants = []
    for n in range(2, 7):
        for _ in range(count):
            A = rng.normal(size=(n, n))
            A *= rng.uniform(*radii) / np.max(np.abs(np.linalg.eigvals(A)))
            p = int(rng.integers(1, 3))
            plants.append((A, rng.normal(size=(p, n)), np.eye(n), np.eye(p)))
    return plants


def time_solver(solver: Callable[..., FloatArray], plants: list[Plant], repeats: int) -> float:
    """Sum over the plants of the median solve time (seconds)."""
    total = 0.0
    for plant in plants:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            solver(*plant)
            times.append(time.perf_counter() - t0)
        total += statistics.median(times)
    return total


def kalman_design(A: FloatArray, C: FloatArray, W: FloatArray, R: FloatArray) -> object:
    """The package's steady-state Kalman design (``G = I``, ``Q = W``)."""
    return kalman_steady_state(A, C, W, R)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, default=40, help="plants per class and n")
    parser.add_argument("--repeats", type=int, default=5, help="timed solves per plant")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    classes = {
        "stable": random_plants(rng, args.plants, (0.5, 0.95)),
        "unstable": random_plants(rng, args.plants, (1.05, 1.5)),
    }
    try:
        import control
    except ImportError:
        control = None
    print(f"{args.plants} plants per class and n (n = 2..6), median of {args.repeats} solves")
    print("class     plants  scipy ms  sda ms  sda/scipy  max residual scipy, sda")
    with limit_blas_threads(1):
        for name, plants in classes.items():
            for solver in (scipy_dare, sda_dare):  # warm-up
                solver(*plants[0])
            t_scipy = time_solver(scipy_dare, plants, args.repeats)
            t_sda = time_solver(sda_dare, plants, args.repeats)
            res_scipy = max(residual(*pl, scipy_dare(*pl)) for pl in plants)
            res_sda = max(residual(*pl, sda_dare(*pl)) for pl in plants)
            print(
                f"{name:9s} {len(plants):6d} {1e3 * t_scipy:9.1f} {1e3 * t_sda:7.1f}"
                f" {t_sda / t_scipy:10.2f}  {res_scipy:.1e}, {res_sda:.1e}"
            )
        if control is None:
            print("design: python-control not installed, dlqe not timed")
            return
        print("class     design ms  dlqe ms  design/dlqe")
        for name, plants in classes.items():
            dlqe = lambda A, C, W, R: control.dlqe(A, np.eye(A.shape[0]), C, W, R)  # noqa: E731
            t_design = time_solver(kalman_design, plants, args.repeats)
            t_dlqe = time_solver(dlqe, plants, args.repeats)
            print(f"{name:9s} {1e3 * t_design:9.1f} {1e3 * t_dlqe:8.1f} {t_design / t_dlqe:12.2f}")


if __name__ == "__main__":
    main()
