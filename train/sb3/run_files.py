"""Writing the files of a run folder: a failed write is one error that names the file and why.

A training writes its weights, statistics and records through
:func:`train.io.atomic_write`, so a write that fails (a full disk, a file-size
limit, a folder made read-only) leaves the previous file as it was. What
:func:`writing` adds is the report: any ``OSError`` of the block, and the
``RuntimeError`` that ``torch.save`` makes of one (``inline_container.cc ...
unexpected pos``, which hides the cause), becomes a :class:`RunWriteError`
whose message is ``cannot write <path>: <cause> (<errno name>)``.
:func:`save_torch` writes through a Python file object, so that the cause of a
failed ``torch.save`` is kept.
"""

from __future__ import annotations

import contextlib
import errno
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch

from baselines.errors import ObsGymError
from train.io import atomic_write

__all__ = ["RunWriteError", "describe", "probe_write", "save_torch", "writing"]


class RunWriteError(ObsGymError, OSError):
    """A file of a run folder could not be written (the message names it and the cause)."""


def _os_cause(err: BaseException) -> OSError | None:
    """The ``OSError`` behind ``err`` (itself, or in its cause / context chain)."""
    seen: set[int] = set()
    current: BaseException | None = err
    while current is not None and id(current) not in seen:
        if isinstance(current, OSError):
            return current
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return None


def describe(err: BaseException) -> str:
    """``"No space left on device (ENOSPC)"``: the cause of a failed write, in words."""
    os_err = _os_cause(err)
    if os_err is not None and os_err.errno is not None:
        name = errno.errorcode.get(os_err.errno, str(os_err.errno))
        return f"{os_err.strerror or err} ({name})"
    first = str(err).strip().splitlines()
    return first[0] if first else type(err).__name__


@contextlib.contextmanager
def writing(path: str | Path) -> Iterator[None]:
    """Turn a failed write of ``path`` inside the block into a :class:`RunWriteError`."""
    try:
        yield
    except RunWriteError:
        raise
    except (OSError, RuntimeError) as err:
        if isinstance(err, RuntimeError) and _os_cause(err) is None:
            if "inline_container" not in str(err):
                raise  # not a write failure
        raise RunWriteError(f"cannot write {path}: {describe(err)}") from None


def save_torch(obj: Any, path: str | Path) -> None:
    """``torch.save(obj)`` to ``path``, atomically; a failure is a :class:`RunWriteError`."""
    with writing(path), atomic_write(path) as tmp, open(tmp, "wb") as fh:
        torch.save(obj, fh)


def probe_write(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as ``path`` would be written, then remove it: the folder takes such a file.

    Run before a training starts with the model it will save, so that a
    read-only folder, a full disk or a file-size limit smaller than the
    weights stops it at once, not after hours of training.
    """
    path = Path(path)
    try:
        with writing(path), open(path, "wb") as fh:
            torch.save(obj, fh)
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
