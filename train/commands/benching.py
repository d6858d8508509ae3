"""``obsgym bench``: how fast obsgym's envs step on this machine (:mod:`train.bench`)."""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from train import bench

__all__ = ["NAME", "add_parser", "run"]

NAME = "bench"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="env throughput on this machine against CartPole-v1",
        description=(bench.__doc__ or "").split("\n\n")[0],
    )
    p.add_argument(
        "--only",
        default=",".join(bench.BENCHMARKS),
        help=f"comma-separated benchmarks to run, from {', '.join(bench.BENCHMARKS)} "
        "(default: all)",
    )
    p.add_argument("--ids", nargs="+", help="obsgym ids to measure (default: every registered id)")
    p.add_argument("--quick", action="store_true", help="tiny budgets (seconds in total)")
    p.add_argument("--repeats", type=int, help="repetitions; the median is printed")
    p.add_argument("--steps", type=int, help="single-env steps per measurement")
    p.add_argument("--vector-steps", type=int, help="vector-env steps per measurement")
    p.add_argument("--seed", type=int, default=0, help="seed of envs and actions")
    return p


def run(args: argparse.Namespace) -> int:
    """Run the benchmarks selected by ``args``; returns 0."""
    changes = {
        "repeats": args.repeats, "single_steps": args.steps, "vector_steps": args.vector_steps
    }  # fmt: skip
    budget = dataclasses.replace(
        bench.QUICK if args.quick else bench.Budget(),
        **{key: val for key, val in changes.items() if val is not None},
    )
    chosen = [name.strip() for name in args.only.split(",") if name.strip()]
    bench.run_benchmarks(chosen, args.ids, budget, args.seed, args.quick)
    return 0
