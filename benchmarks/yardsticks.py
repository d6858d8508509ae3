"""Every row of the uncertain ids' reports on the report episodes, with the Bayes bound.

Usage::

    python benchmarks/yardsticks.py --episodes 1000 [--out reports/yardsticks]

Prints the Markdown table of :func:`train.evaluation.render.score_table`
(MSE dB against the clairvoyant filter, gap to Bayes, absolute MSE dB) for
``obsgym/MismatchEstimate-v0``, ``obsgym/NoiseShiftEstimate-v0``, the
``gps_wheel_mismatch`` scenario, ``obsgym/RandomPlantEstimate-v1`` over every
step and over the second half, ``obsgym/CanonicalEstimate-v0`` and
``obsgym/CanonicalRotatedEstimate-v0``; then the wall time of the baselines of the
in-context setting ``n=10, p=5, spectral_radius=0.95, horizon=50`` on the same
number of episodes. BLAS threads are limited (``OBSGYM_BLAS_THREADS``, default 1).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from obsgym.threads import blas_threads, limit_blas_threads
from train.config import REPORT_SEED
from train.evaluation.engine import score_id
from train.evaluation.render import score_table, theta_plot

CASES = (
    ("obsgym/MismatchEstimate-v0", None, None),
    ("obsgym/NoiseShiftEstimate-v0", None, None),
    ("obsgym/MismatchEstimate-v0", {"scenario": "gps_wheel_mismatch"}, None),
    ("obsgym/RandomPlantEstimate-v1", None, None),
    ("obsgym/RandomPlantEstimate-v1", None, (100, 200)),
    ("obsgym/CanonicalEstimate-v0", None, None),
    ("obsgym/CanonicalRotatedEstimate-v0", None, None),
)
IN_CONTEXT = {"n": 10, "p": 5, "spectral_radius": 0.95, "horizon": 50}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=REPORT_SEED)
    parser.add_argument("--out", default="reports/yardsticks")
    parser.add_argument(
        "--only", nargs="*", default=None, help="only these env ids (and/or 'in-context')"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with limit_blas_threads(blas_threads() or 1):
        for env_id, kwargs, steps in CASES:
            if args.only is not None and env_id not in args.only:
                continue
            t0 = time.perf_counter()
            table = score_id(env_id, args.episodes, args.seed, env_kwargs=kwargs, steps=steps)
            print(score_table(table))
            theta_plot(table, out)
            print(f"({env_id} {kwargs or ''} {steps or ''}: {time.perf_counter() - t0:.1f} s)\n")
        if args.only is not None and "in-context" not in args.only:
            return
        t0 = time.perf_counter()
        table = score_id(
            "obsgym/RandomPlantEstimate-v1", args.episodes, args.seed, env_kwargs=IN_CONTEXT
        )
        total = time.perf_counter() - t0
        print(score_table(table))
        theta_plot(table, out)
        print(
            f"in-context setting {IN_CONTEXT}: {args.episodes} episodes, every row, "
            f"{total:.1f} s in all"
        )


if __name__ == "__main__":
    main()
