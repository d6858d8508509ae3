"""Which ``pip`` extra a command needs, checked before the command imports it.

The light core of obsgym (envs and baselines) needs no torch; ``obsgym train``, ``evaluate`` and
``report`` need the ``train`` extra (``obsgym sweep`` checks its ``sweep`` extra itself, after its
grid). :func:`require_extra` turns the missing import into one line that names the extra to install.
"""

from __future__ import annotations

import importlib

from train.commands.options import CLIError
from train.errors import MissingExtraError

__all__ = ["EXTRA_MODULES", "CommandInterrupted", "require_extra"]

#: The modules each extra provides that the commands import.
EXTRA_MODULES: dict[str, tuple[str, ...]] = {
    "train": ("torch", "stable_baselines3", "sb3_contrib", "matplotlib", "tqdm"),
    # The sweep extra holds the train extra: every trial is an ``obsgym train`` run.
    "sweep": ("ray", "torch", "stable_baselines3", "sb3_contrib", "matplotlib", "tqdm"),
}


class CommandInterrupted(CLIError):
    """A command stopped by SIGINT or SIGTERM after saving its state (exit status 130)."""

    exit_status = 130


def require_extra(command: str, extra: str) -> None:
    """Import the modules of ``extra``; raise :class:`MissingExtraError` naming it if one fails.

    Parameters
    ----------
    command : str
        The command's name, for the message (``"train"``).
    extra : str
        A key of :data:`EXTRA_MODULES`.

    Raises
    ------
    MissingExtraError
        ``obsgym train needs the train extra: pip install 'obsgym[train]' (no module named
        'torch')``.
    """
    for module in EXTRA_MODULES[extra]:
        try:
            importlib.import_module(module)
        except ImportError:
            raise MissingExtraError(
                f"obsgym {command} needs the {extra} extra: pip install 'obsgym[{extra}]' "
                f"(no module named {module!r})"
            ) from None
