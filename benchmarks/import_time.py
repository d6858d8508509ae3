"""Import-time benchmark: ``import obsgym`` and ``import baselines`` beside ``import gymnasium``.

Each round starts three fresh interpreters, one per module, in a rotating order, and
each times its one ``import`` statement (interpreter start-up excluded). The script
prints the median and the minimum over ``--rounds`` rounds and

- ``import obsgym`` minus ``import gymnasium`` (median of the per-round differences;
  ``import obsgym`` imports Gymnasium itself, so this is obsgym's own cost), against
  the target of at most 0.3 s;
- ``import baselines``, against the target of under 0.5 s, and its ratio to
  ``import gymnasium``;
- which heavy modules (cvxpy, ``scipy.signal``, ``scipy.stats``, ``scipy.linalg``,
  torch) each import loaded.

The interpreters import the package of this checkout (they run in the repository
root) with BLAS limited to one thread, or to ``OBSGYM_BLAS_THREADS``.

Usage, from the repository root::

    python benchmarks/import_time.py [--rounds 15]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from obsgym.threads import blas_thread_env, blas_threads

ROOT = Path(__file__).resolve().parents[1]
MODULES = ("gymnasium", "obsgym", "baselines")
HEAVY = ("cvxpy", "scipy.signal", "scipy.stats", "scipy.linalg", "torch")
#: Seconds ``import obsgym`` may take beyond ``import gymnasium``.
OBSGYM_MARGIN = 0.3
#: Seconds ``import baselines`` must stay under.
BASELINES_LIMIT = 0.5

_CHILD = """\
import importlib, json, sys, time
start = time.perf_counter()
importlib.import_module({module!r})
seconds = time.perf_counter() - start
print(json.dumps({{"seconds": seconds, "loaded": [m for m in {heavy!r} if m in sys.modules]}}))
"""


def time_import(module: str, env: dict[str, str]) -> tuple[float, list[str]]:
    """Seconds one fresh interpreter takes to import ``module``, and the heavy modules loaded."""
    code = _CHILD.format(module=module, heavy=HEAVY)
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True
    )
    result = json.loads(out.stdout.splitlines()[-1])
    return float(result["seconds"]), list(result["loaded"])


def measure(
    rounds: int, env: dict[str, str]
) -> tuple[dict[str, list[float]], dict[str, list[str]]]:
    """Per module, the import times of ``rounds`` rounds and the heavy modules it loaded."""
    times: dict[str, list[float]] = {module: [] for module in MODULES}
    loaded: dict[str, list[str]] = {}
    for i in range(rounds):
        order = MODULES[i % len(MODULES) :] + MODULES[: i % len(MODULES)]
        for module in order:
            seconds, heavy = time_import(module, env)
            times[module].append(seconds)
            loaded[module] = heavy
    return times, loaded


def verdict(met: bool) -> str:
    return "met" if met else "NOT met"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15, help="fresh interpreters per module")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1; got {args.rounds}")
    limit = blas_threads()
    env = {**os.environ, **blas_thread_env(limit)}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"import time: {args.rounds} fresh interpreters per module (BLAS threads "
        f"{limit if limit is not None else 'unlimited'}; Python {platform.python_version()}; "
        f"load average {load:.2f})"
    )
    times, loaded = measure(args.rounds, env)
    median = {module: statistics.median(values) for module, values in times.items()}
    for module in MODULES:
        print(
            f"import {module:<10} median {median[module]:.3f} s  (min {min(times[module]):.3f} s)"
        )
    extra = statistics.median(
        o - g for o, g in zip(times["obsgym"], times["gymnasium"], strict=True)
    )
    print(
        f"import obsgym - import gymnasium: {extra:+.3f} s "
        f"(target <= {OBSGYM_MARGIN} s: {verdict(extra <= OBSGYM_MARGIN)})"
    )
    ratio = median["baselines"] / median["gymnasium"]
    print(
        f"import baselines: {median['baselines']:.3f} s, ratio to import gymnasium {ratio:.2f} "
        f"(target < {BASELINES_LIMIT} s: {verdict(median['baselines'] < BASELINES_LIMIT)})"
    )
    for module in MODULES[1:]:
        heavy = ", ".join(loaded[module]) or "none"
        print(f"loaded by import {module}: {heavy} (of {', '.join(HEAVY)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
