"""Reading and writing the files of a run folder: one error that names the file and why.

A training writes its weights, statistics and records through :func:`train.io.atomic_write`, so
a write that fails (a full disk, a file-size limit, a folder made read-only) leaves the previous
file as it was. What :func:`writing` adds is the report: any ``OSError`` of the block, and the
``RuntimeError`` that ``torch.save`` makes of one (``inline_container.cc ... unexpected pos``,
which hides the cause), becomes a :class:`RunWriteError` whose message is ``cannot write <path>:
<cause> (<errno name>)``. :func:`save_torch` writes through a Python file object, so that the
cause of a failed ``torch.save`` is kept.

A run folder may come from elsewhere (a download), so nothing here writes through a link:
:func:`refuse_links` stops a training in a folder that holds a symbolic or hard link,
:func:`probe_write` creates its file exclusively, and :func:`load_state` reads tensors and plain
values only (``torch.load(weights_only=True)``).
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from train.errors import RunFolderError, RunWriteError
from train.io import atomic_write

__all__ = ["describe", "load_state", "probe_write", "refuse_links", "save_torch", "writing"]

#: Most entries of a run folder :func:`refuse_links` looks at (a run writes a few dozen).
MAX_ENTRIES = 100_000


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
    import torch  # the train extra; the rest of this module needs none

    with writing(path), atomic_write(path) as tmp, open(tmp, "wb") as fh:
        torch.save(obj, fh)


def probe_write(path: str | Path, n_bytes: int) -> None:
    """Write ``n_bytes`` next to ``path`` in a new file, then remove it: the folder takes that.

    Run before a training starts with the size of the largest file it will write, so that a
    read-only folder, a full disk or a file-size limit smaller than that stops it at once, not
    after hours of training. The file is created exclusively under a fresh name: a link named
    ``path`` is never written through.
    """
    path = Path(path)
    chunk = bytes(1 << 20)
    with writing(path):
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".probe")
        try:
            with os.fdopen(fd, "wb") as fh:
                left = int(n_bytes)
                while left > 0:
                    left -= fh.write(chunk[: min(left, len(chunk))])
                fh.flush()
                os.fsync(fh.fileno())
        finally:
            with contextlib.suppress(OSError):
                os.unlink(name)


def refuse_links(run_dir: str | Path) -> None:
    """Raise :class:`RunFolderError` if ``run_dir`` is, or holds, a symbolic or hard link.

    A training rewrites files of its folder in place (the lock) and creates others in it
    (TensorBoard's logs): a link among them would send the write to any file the user can write.
    obsgym's trainers make neither kind of link.
    """
    run_dir = Path(run_dir)
    if run_dir.is_symlink():
        raise RunFolderError(f"run folder {run_dir} must not be a symbolic link; it is one")
    seen = 0
    stack = [run_dir]  # iterative: a folder nested thousands deep is walked, not a recursion
    while stack:
        with os.scandir(stack.pop()) as entries:
            for entry in entries:
                seen += 1
                if seen > MAX_ENTRIES:
                    raise RunFolderError(
                        f"run folder {run_dir} must hold at most {MAX_ENTRIES} files; got more"
                    )
                info = entry.stat(follow_symlinks=False)
                if stat.S_ISLNK(info.st_mode) or (
                    stat.S_ISREG(info.st_mode) and info.st_nlink > 1
                ):
                    kind = "symbolic" if stat.S_ISLNK(info.st_mode) else "hard"
                    raise RunFolderError(
                        f"run folder {run_dir} must hold no links (a training would write "
                        f"through them); got a {kind} link {entry.path}"
                    )
                if stat.S_ISDIR(info.st_mode):
                    stack.append(Path(entry.path))


def load_state(path: str | Path) -> dict[str, Any]:
    """A dict of tensors and plain values saved by ``torch.save``, read with ``weights_only=True``.

    Raises
    ------
    RunFolderError
        Naming the file, if it is missing, truncated, not a torch file, or holds anything but
        tensors and primitive containers (a pickled object is refused, never executed).
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"{path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises UnpicklingError, RuntimeError, EOFError, ...
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RunFolderError(
            f"{path} is not a readable weights-only checkpoint ({type(err).__name__}: {reason})"
        ) from None
    if not isinstance(state, dict):
        raise RunFolderError(f"{path} must hold a dict; got {type(state).__name__}")
    return state
