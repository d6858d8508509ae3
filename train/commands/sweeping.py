"""``obsgym sweep``: a grid of ``obsgym train`` runs (or an Optuna search) on Ray.

Its options and its work are :mod:`train.sweep.command`, which checks the grid and
then that the ``sweep`` extra (Ray) is installed, naming the extra in one line.
"""

from __future__ import annotations

import argparse
from typing import Any

from train.commands.extras import require_extra
from train.sweep import command

__all__ = ["NAME", "add_parser", "run"]

NAME = "sweep"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="a grid of `obsgym train` runs (or an Optuna search) on Ray",
        description="Run env ids x algorithms x hyperparameter overrides x seeds, each trial "
        "exactly an `obsgym train` run, on an embedded local Ray (default) or a Ray cluster "
        "(--address). Failed trials are retried; --resume continues an interrupted sweep.",
    )
    command.add_arguments(p)
    return p


def run(args: argparse.Namespace) -> int:
    return int(command.run(args, lambda: require_extra(NAME, "sweep")))
