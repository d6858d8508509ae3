"""``obsgym bench``: how fast obsgym's envs step on this machine (:mod:`train.bench`)."""

from __future__ import annotations

import argparse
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
    bench.add_arguments(p)
    return p


def run(args: argparse.Namespace) -> int:
    return bench.run(args)
