"""Dataset generation with and without obsgym's BLAS thread limit (run by hand, not a test).

Usage, from the repository root (``PYTHONPATH=.`` or the package installed)::

    python benchmarks/dataset_threads.py [--episodes 16384] [--env obsgym/MismatchEstimate-v0]

Times ``obsgym.datasets.episodes(env, seed=0, n_episodes=N)`` in two fresh
processes that both start with BLAS at its own default (``OPENBLAS_NUM_THREADS``,
``OMP_NUM_THREADS`` and ``MKL_NUM_THREADS`` unset): one as a user runs it
(obsgym limits BLAS to ``obsgym.threads.blas_threads()`` threads, one by
default), one with the limit lifted (``OBSGYM_BLAS_THREADS=0``). Prints both
times and their ratio.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

CHILD = """
import sys, time
from obsgym import datasets
from threadpoolctl import threadpool_info
env, n = sys.argv[1], int(sys.argv[2])
datasets.episodes(env, seed=0, n_episodes=64)  # caches: scales, references, layouts
t0 = time.perf_counter()
datasets.episodes(env, seed=0, n_episodes=n)
elapsed = time.perf_counter() - t0
threads = max((p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"), default=0)
# (the pools' own size: obsgym's limit holds only during the call)
print(f"{elapsed:.3f} {threads}")
"""

UNLIMITED = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _run(env_id: str, n: int, limited: bool) -> tuple[float, int]:
    # Both processes start with BLAS at its own default; only obsgym's limit differs.
    environ = {k: v for k, v in os.environ.items() if k not in UNLIMITED}
    if limited:
        environ.pop("OBSGYM_BLAS_THREADS", None)
    else:
        environ["OBSGYM_BLAS_THREADS"] = "0"
    out = subprocess.run(
        [sys.executable, "-c", CHILD, env_id, str(n)],
        env=environ,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    return float(out[0]), int(out[1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=16_384)
    parser.add_argument("--env", default="obsgym/MismatchEstimate-v0")
    args = parser.parse_args(argv)
    limited, threads_limited = _run(args.env, args.episodes, limited=True)
    free, threads_free = _run(args.env, args.episodes, limited=False)
    print(f"{args.env}: {args.episodes} episodes (cpu count {os.cpu_count()})")
    print(f"  BLAS pool size outside the call: {threads_limited} and {threads_free} threads")
    print(f"  with obsgym's limit (OBSGYM_BLAS_THREADS unset: 1 thread) {limited:8.2f} s")
    print(f"  without it (OBSGYM_BLAS_THREADS=0: BLAS default)          {free:8.2f} s")
    print(f"  ratio without / with: {free / limited:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
