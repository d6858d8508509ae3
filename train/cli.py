"""The ``obsgym`` command: ``list``, ``train``, ``evaluate``, ``report``, ``score``, ``sweep``,
``leaderboard``, ``bench``.

Each command is a module of :mod:`train.commands` with its own builder; this module only dispatches.
Run ``obsgym <command> --help`` for the options of each. Errors the user can fix print one line,
never a traceback: a bad argument exits with status 2 (argparse's), a failed command with 1, an
interrupt with 130. BLAS threads are limited to :func:`obsgym.threads.blas_threads`
(``OBSGYM_BLAS_THREADS``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from baselines.errors import ObsGymError
from obsgym.threads import blas_threads, limit_blas_threads
from train.commands import (
    benching,
    evaluating,
    leaderboard,
    list_ids,
    reporting,
    scoring,
    sweeping,
    training,
)
from train.commands.options import Parser
from train.errors import MissingExtraError

__all__ = ["COMMANDS", "build_parser", "main"]

#: The commands, in the order of ``obsgym --help``.
COMMANDS = (
    list_ids, training, evaluating, reporting, scoring, sweeping, leaderboard, benching,
)


def build_parser() -> Parser:
    parser = Parser(
        prog="obsgym",
        description="Learned state estimators vs analytic baselines on obsgym environments.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.add_parser(sub).set_defaults(func=command.run)
    return parser


def _error(command: str, message: str) -> None:
    print(f"obsgym {command}: error: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``obsgym`` console script; returns the exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(args_list)
    except SystemExit as exc:  # --help exits 0 as usual; a parse error (one line printed) is 2
        if not exc.code:
            raise
        return 2
    args.argv = args_list
    try:
        threads = blas_threads()
    except ValueError as err:
        _error(args.command, str(err))
        return 2
    try:
        with limit_blas_threads(threads):
            return int(args.func(args))
    except MissingExtraError as err:
        print(err, file=sys.stderr)
        return 1
    except ObsGymError as err:  # exit_status: 2 for a setting, 1 for a failed command, 130
        _error(args.command, str(err))
        return int(getattr(err, "exit_status", 1))
    except FileNotFoundError as err:
        _error(args.command, str(err))
        return 1
    except KeyboardInterrupt:
        _error(args.command, "interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
