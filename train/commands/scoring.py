"""``obsgym score``: your estimator on an id's report episodes, next to every baseline.

``--estimator module:attr`` (or ``path/to/file.py:attr``) names the estimator in one of
the four forms of :func:`train.evaluation.score.score`; without it only the baselines
and bounds are scored. The work is :mod:`train.evaluation.score_command` (the ``train``
extra, checked first).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from train.commands.extras import require_extra
from train.commands.options import integer_arg
from train.config import REPORT_SEED

__all__ = ["NAME", "add_parser", "run"]

NAME = "score"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="score your own estimator next to every applicable baseline",
        description="Score an estimator (module:attr: an object with filter(ys, us, masks), a "
        "callable on one episode's arrays, a torch module or an SB3 policy) and every "
        "applicable baseline and bound on the same seeded episodes of an id.",
    )
    p.add_argument(
        "--estimator",
        metavar="MODULE:ATTR",
        help="your estimator: an object with filter(ys, us, masks), a callable on one "
        "episode's (y, u, mask), a torch.nn.Module or an SB3 model or policy "
        "(module:attr or file.py:attr); default: the baselines only",
    )
    p.add_argument("--env", default="obsgym/LTIEstimate-v0", help="the id to score on")
    p.add_argument(
        "--episodes", type=integer_arg(2), default=300, help="number of episodes (default 300)"
    )
    p.add_argument(
        "--seed",
        type=integer_arg(0),
        default=REPORT_SEED,
        help=f"episode i is reset(seed=SEED + i) (default {REPORT_SEED}, the report's)",
    )
    p.add_argument("--name", default="yours", help="the estimator's row name")
    p.add_argument("--out", type=Path, help="also write score.md, score.csv, score.json here")
    return p


def run(args: argparse.Namespace) -> int:
    require_extra(NAME, "train")
    from train.evaluation import score_command  # the train extra (torch, SB3)

    return int(score_command.run(args))
