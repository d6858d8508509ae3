"""``obsgym report``: every applicable baseline and every trained run, on the same episodes.

``--quick`` is the main job: it trains a PPO agent on ``obsgym/LTIGain-v0`` first. The report itself
is :func:`train.evaluation.report.run_report`.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from train.commands.extras import require_extra
from train.commands.options import (
    add_episode_options,
    add_progress_option,
    add_run_options,
    integer_arg,
)
from train.io import check_writable_dir

__all__ = ["NAME", "add_parser", "run"]

NAME = "report"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="compare baselines and trained agents, write report.md",
        description="Evaluate every applicable baseline and every trained model on the same ids "
        "and seeds through the same rollout code; write report.md, PNG plots, CSV and JSON. "
        "--quick trains a PPO agent on obsgym/LTIGain-v0 on the spot and reports on "
        "obsgym/LTIGain-v0 and obsgym/LTIEstimate-v0 (into reports/quick/).",
    )
    p.add_argument(
        "--quick", action="store_true", help="the main job: train PPO on LTIGain-v0, then report"
    )
    p.add_argument(
        "--env", nargs="+",
        help="ids to report on (default: the ids of the models found, "
        "else LTIGain-v0 and LTIEstimate-v0)",
    )  # fmt: skip
    p.add_argument(
        "--runs-dir", default="runs", help="where to look for trained models (default: runs)"
    )
    p.add_argument(
        "--model", nargs="+",
        help="run folders to include (instead of scanning --runs-dir; rl-zoo3 run folders too)",
    )  # fmt: skip
    add_episode_options(p, default=1000, minimum=2, help_default="1000")
    p.add_argument(
        "--timesteps", type=integer_arg(1), help="--quick: training budget (default: the YAML's)"
    )
    add_run_options(p)
    p.add_argument("--out", help="output folder (default: reports/latest, --quick: reports/quick)")
    add_progress_option(p)
    return p


def run(args: argparse.Namespace) -> int:
    require_extra(NAME, "train")
    from train.evaluation.report import quick_headline, quick_report, run_report  # train extra

    out = Path(args.out or ("reports/quick" if args.quick else "reports/latest"))
    check_writable_dir(out, "--out")
    if args.quick:
        path = quick_report(
            out_dir=out, n_episodes=args.episodes, seed=args.seed, timesteps=args.timesteps,
            progress=not args.no_progress,
        )  # fmt: skip
        print(quick_headline(path))  # the last line: the result and where the report is
        return 0
    path = run_report(
        env_ids=args.env, runs_dir=Path(args.runs_dir), models=args.model, out_dir=out,
        n_episodes=args.episodes, seed=args.seed, checkpoint=args.checkpoint,
        progress=not args.no_progress, trust_pickle=args.trust_pickle, trust=args.trust_code,
    )  # fmt: skip
    print(
        f"report written to {path} (MSE dB vs mse_ref: lower is better; "
        "0 dB = the Kalman reference)"
    )
    return 0
