"""The errors of :mod:`train`, each an :class:`~baselines.errors.ObsGymError`.

Every error a user can fix carries a one-line message naming the argument, the file
or the setting, what was expected and what was given; the ``obsgym`` command prints
that line and exits with its ``exit_status`` (2 for a setting, 1 for a failed
command), never a traceback. Catch :class:`~baselines.errors.ObsGymError` to catch them
all.

- :class:`ConfigError`: a setting outside what is accepted (an argument, a
  hyperparameter, a sweep search space, an env id, a path, a name that would import
  code without ``trust``);
- :class:`RunFolderError`: a run folder (or a model, normaliser, buffer or training
  state in it) that cannot be read, trusted, resumed or scored (exit status 2; 1 for a
  model that fails while it is scored);
- :class:`UntrustedRunError`: a run folder that only unpickling could read, without
  ``--trust-pickle``;
- :class:`RunFolderBusyError`: a run folder another process is training;
- :class:`RunWriteError`: a file that could not be written (the run keeps its last good
  checkpoint);
- :class:`MissingExtraError`: a command that needs an optional extra that is not installed.
"""

from __future__ import annotations

from baselines.errors import ObsGymError

__all__ = [
    "ConfigError",
    "MissingExtraError",
    "ObsGymError",
    "RunFolderBusyError",
    "RunFolderError",
    "RunWriteError",
    "UnknownEnvError",
    "UntrustedRunError",
]


class ConfigError(ObsGymError, ValueError):
    """A setting outside what is accepted: the message names it, the expectation and the value."""

    exit_status = 2


class UnknownEnvError(ConfigError):
    """An env id that is not registered; the message lists the closest matches."""


class RunFolderError(ObsGymError, ValueError):
    """A run folder outside the schema, or whose files cannot be read, trusted or resumed.

    Parameters
    ----------
    message : str
    failed : bool
        The folder was read, but its model failed while it was checked or scored (exit
        status 1, a failed command, instead of 2, an unusable folder).
    """

    exit_status = 2

    def __init__(self, message: str, *, failed: bool = False) -> None:
        super().__init__(message)
        if failed:
            self.exit_status = 1


class UntrustedRunError(RunFolderError):
    """A run folder that can only be read by unpickling: pass ``--trust-pickle`` to read it."""


class RunFolderBusyError(RunFolderError):
    """A run folder whose lock another live process holds."""


class RunWriteError(ObsGymError, OSError):
    """A file (of a run folder, a report) could not be written: one line, the file and the cause."""

    exit_status = 1


class MissingExtraError(ObsGymError, ImportError):
    """A command needs an extra that is not installed (one line, exit status 1)."""

    exit_status = 1
