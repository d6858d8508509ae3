"""The option groups that several ``obsgym`` commands share, each written once.

- :func:`add_episode_options`: ``--episodes`` and ``--seed`` (the seeded report
  episodes: episode ``i`` is ``reset(seed=SEED + i)``);
- :func:`add_run_options`: ``--checkpoint`` and ``--trust-pickle`` (how a run folder
  is read);
- :func:`add_progress_option`: ``--no-progress``;
- :func:`integer_arg`: counts such as ``2e4``;
- :class:`Parser`: argparse with one-line errors;
- :class:`CLIError`: a command-line usage error (exit status 2), raised by the commands
  only; the library raises the errors of :mod:`train.errors`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import NoReturn

from baselines.errors import ObsGymError
from train.config import REPORT_SEED

__all__ = [
    "DEFAULT_ENV", "TRUST_CODE_HELP", "TRUST_PICKLE_HELP", "CLIError", "Parser",
    "add_episode_options", "add_progress_option", "add_run_options", "integer_arg",
]  # fmt: skip


class CLIError(ObsGymError):
    """A command-line usage error: the one line ``obsgym`` prints (exit status 2)."""

    exit_status = 2


#: The id of ``obsgym train`` and ``obsgym evaluate`` when ``--env`` is not given.
DEFAULT_ENV = "obsgym/LTIGain-v0"

TRUST_PICKLE_HELP = (
    "also read pickle-based runs (model.zip, vecnormalize.pkl from older obsgym or plain SB3): "
    "unpickling runs any code the files name, so only for folders you trust (warns)"
)
TRUST_CODE_HELP = (
    "also import wrapper and callback classes that files name outside obsgym's, Gymnasium's "
    "and SB3's own (env_wrapper, vec_env_wrapper, callback): importing a module runs its code, "
    "so only for files you trust"
)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``obsgym train: error: ...``), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def integer_arg(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``; integral floats (``1e4``) are accepted."""

    def parse(text: str) -> int:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not value.is_integer() or value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}; got {text!r}")
        return int(value)

    return parse


def add_episode_options(
    p: argparse.ArgumentParser, *, default: int | None, minimum: int, help_default: str
) -> None:
    """``--episodes`` (at least ``minimum``) and ``--seed`` (the first episode's seed)."""
    p.add_argument(
        "--episodes", type=integer_arg(minimum), default=default,
        help=f"number of episodes (default: {help_default})",
    )  # fmt: skip
    p.add_argument(
        "--seed", type=integer_arg(0), default=REPORT_SEED,
        help=f"first episode seed (default: {REPORT_SEED})",
    )  # fmt: skip


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``--checkpoint``, ``--trust-pickle``, ``--trust-code``: which model, read how."""
    p.add_argument(
        "--checkpoint", choices=("final", "best"), default="final",
        help="model.pt or best_model.pt of each run folder (best also finds runs that were "
        "interrupted before their final model; default: final)",
    )  # fmt: skip
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)
    p.add_argument("--trust-code", action="store_true", help=TRUST_CODE_HELP)


def add_progress_option(p: argparse.ArgumentParser) -> None:
    """``--no-progress``: no progress bar."""
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
