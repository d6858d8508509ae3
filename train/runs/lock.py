"""One training at a time per run folder: an exclusive ``flock`` on ``<run>/.lock``.

``obsgym train`` holds the lock from the moment its run folder exists (a new run) or before it
reads the folder (``--resume``) until it has written its last file. A second training of the
same folder, a ``--resume`` started twice for instance, finds the lock taken and stops before it
reads or writes anything, with one line that names the folder and the process holding it. The
kernel releases the lock when the process ends, however it ends (``kill -9`` included), so a
stale lock never blocks a later resume. The file itself stays (removing it would let a third
process lock a new file while a second still holds the old one). The file is opened without
following a link (``O_NOFOLLOW``), and one with more than one name (a hard link) is refused. The
process id is written for the message of a second training; on a full disk it is left out (the
lock is the ``flock``, not the text).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from train.errors import RunFolderBusyError, RunFolderError
from train.runs.files import writing

__all__ = ["LOCK_FILE", "run_folder_lock"]

LOCK_FILE = ".lock"


@contextlib.contextmanager
def run_folder_lock(run_dir: str | Path) -> Iterator[None]:
    """Hold the exclusive lock of ``run_dir`` inside the block.

    Raises
    ------
    RunFolderBusyError
        At once (no waiting) if another process holds it.
    RunWriteError
        If the lock file cannot be made (a read-only folder).
    RunFolderError
        If ``<run>/.lock`` is a symbolic or hard link.
    """
    path = Path(run_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise RunFolderError(
                f"run folder {run_dir} must hold no links; got a symbolic link {path}"
            ) from None
        with writing(path):
            raise
    try:
        if os.fstat(fd).st_nlink > 1:
            raise RunFolderError(f"run folder {run_dir} must hold no links; got a hard link {path}")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            raise RunFolderBusyError(
                f"run folder {run_dir} is in use by another training (pid {holder}); "
                "wait for it to end"
            ) from None
        with contextlib.suppress(OSError):  # a full disk: the lock holds without the text
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
