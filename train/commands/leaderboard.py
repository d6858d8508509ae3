"""``obsgym leaderboard``: the results page from run folders and sweep records.

The page, its data and its charts are :mod:`train.evaluation.leaderboard`'s; this module reads the
sweeps' records (:func:`sweep_runs`) and writes into the folder ``--out`` (default ``leaderboard/``
in the working folder, so a checkout's ``docs/`` is only written when asked for).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from train.commands.extras import require_extra
from train.commands.options import (
    CLIError,
    add_episode_options,
    add_progress_option,
    add_run_options,
)
from train.errors import ConfigError
from train.sweep.grid import check_name
from train.sweep.records import DONE, SweepRecords

__all__ = ["NAME", "add_parser", "run", "sweep_runs"]

NAME = "leaderboard"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="the results page: every id, baseline, bound and learned entry found",
        description="Score every applicable baseline and bound of every registered id, and "
        "every learned entry (the runs of one algorithm and configuration, one per seed: IQM "
        "over seeds with a stratified-bootstrap interval) found under --runs-dir and in "
        "--sweep folders, on the ids' seeded report episodes (MSE dB: lower is better); "
        "write <out>/<name>.md with its data (CSV, JSON) and a bar chart per id under "
        "<out>/<name>/.",
    )
    p.add_argument("--runs-dir", nargs="+", default=[],
                   help="folders to search for run folders (default: none)")  # fmt: skip
    p.add_argument("--sweep", nargs="+", default=[],
                   help="sweep folders (<runs-dir>/sweeps/<name>)")  # fmt: skip
    p.add_argument("--env", nargs="+", default=None, help="ids (default: every registered id)")
    add_episode_options(p, default=1000, minimum=2, help_default="1000 per id")
    add_run_options(p)
    p.add_argument("--out", default="leaderboard",
                   help="output folder (default: leaderboard, in the working folder)")  # fmt: skip
    p.add_argument("--name", default="leaderboard", help="page name (default: leaderboard)")
    add_progress_option(p)
    return p


def sweep_runs(sweeps: list[str]) -> tuple[list[Path], list[tuple[str, str]]]:
    """The run folders of the finished trials of ``sweeps``, and the trials left out, why.

    A sweep folder is ``<runs-dir>/sweeps/<name>``; its trials' run folders lie under that
    ``<runs-dir>``. A trial whose recorded ``run_dir`` lies anywhere else (``../../..``) is left
    out, never read.
    """
    folders, left = [], []
    for sweep in sweeps:
        try:
            records = SweepRecords.load(Path(sweep))
        except ConfigError as err:  # the records' reader names --resume
            raise CLIError(str(err).replace("--resume", "--sweep", 1)) from None
        root = records.sweep_dir.resolve().parent.parent
        for tid, t in sorted(records.trials.items()):
            run_dir = records.run_dir(tid)
            if t.get("state") != DONE or run_dir is None:
                continue
            if not run_dir.resolve().is_relative_to(root):
                left.append((str(run_dir), f"trial {tid} of {sweep}: its run_dir must lie under "
                             f"{root}, the runs folder of the sweep"))  # fmt: skip
                continue
            folders.append(run_dir)
    return folders, left


def run(args: argparse.Namespace) -> int:
    require_extra(NAME, "train")
    from train.evaluation.leaderboard import build_leaderboard, write_leaderboard  # train extra

    check_name(args.name)
    folders, left = sweep_runs(args.sweep)

    def progress(line: str) -> None:
        print(f"obsgym {NAME}: {line}", file=sys.stderr, flush=True)

    board = build_leaderboard(
        args.env, args.runs_dir, folders, n_episodes=args.episodes, seed=args.seed,
        checkpoint=args.checkpoint, trust_pickle=args.trust_pickle, trust=args.trust_code,
        command="obsgym " + shlex.join(getattr(args, "argv", [NAME])),
        progress=None if args.no_progress else progress, skipped=left,
    )  # fmt: skip
    for path, reason in board.skipped:
        print(f"obsgym {NAME}: warning: left out {path}: {reason}", file=sys.stderr)
    for path, reason in board.notes:
        print(f"obsgym {NAME}: warning: {path}: {reason}", file=sys.stderr)
    page = write_leaderboard(board, args.out, args.name)
    print(f"leaderboard written to {page} ({len(board.rows)} rows, {len(board.ids)} ids; "
          "MSE dB vs mse_ref, lower is better)")  # fmt: skip
    return 0
