"""``obsgym leaderboard``: the results page from run folders and sweep records.

The page, its data and its charts are :mod:`train.evaluation.leaderboard`'s.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

from train.commands.extras import require_extra
from train.commands.options import add_episode_options, add_progress_option, add_run_options
from train.sweep.grid import check_name

__all__ = ["NAME", "add_parser", "run"]

NAME = "leaderboard"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="the results page: every id, baseline, bound and learned entry found",
        description="Score every applicable baseline and bound of every registered id, and "
        "every learned entry (the runs of one algorithm and configuration, one per seed: IQM "
        "over seeds with a stratified-bootstrap interval) found under --runs-dir and in "
        "--sweep folders, on the ids' seeded report episodes; write <out>/<name>.md with its "
        "data (CSV, JSON) and a bar chart per id under <out>/<name>/.",
    )
    p.add_argument(
        "--runs-dir",
        nargs="+",
        default=[],
        help="folders to search for run folders (default: none)",
    )
    p.add_argument(
        "--sweep", nargs="+", default=[], help="sweep folders (<runs-dir>/sweeps/<name>)"
    )
    p.add_argument("--env", nargs="+", default=None, help="ids (default: every registered id)")
    add_episode_options(p, default=200, minimum=2, help_default="200 per id")
    add_run_options(p)
    p.add_argument("--out", default="docs", help="output folder (default: docs)")
    p.add_argument("--name", default="leaderboard", help="page name (default: leaderboard)")
    add_progress_option(p)
    return p


def run(args: argparse.Namespace) -> int:
    require_extra(NAME, "train")
    from train.evaluation.leaderboard import build_leaderboard, write_leaderboard  # train extra

    check_name(args.name)

    def progress(line: str) -> None:
        print(f"obsgym {NAME}: {line}", file=sys.stderr, flush=True)

    board = build_leaderboard(
        args.env,
        args.runs_dir,
        args.sweep,
        n_episodes=args.episodes,
        seed=args.seed,
        checkpoint=args.checkpoint,
        trust_pickle=args.trust_pickle,
        trust=args.trust_code,
        command="obsgym " + shlex.join(getattr(args, "argv", [NAME])),
        progress=None if args.no_progress else progress,
    )
    for path, reason in board.skipped:
        print(f"obsgym {NAME}: warning: left out {path}: {reason}", file=sys.stderr)
    page = write_leaderboard(board, args.out, args.name)
    print(f"leaderboard written to {page} ({len(board.rows)} rows, {len(board.ids)} ids)")
    return 0
