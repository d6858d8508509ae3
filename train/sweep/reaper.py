"""A watchdog that ends the processes a killed sweep driver leaves behind (Linux).

The embedded Ray that ``obsgym sweep`` starts shares the driver's fate only in part: ``ray.init``
starts its GCS server and raylet with ``prctl(PR_SET_PDEATHSIG)``, but what the raylet starts (the
dashboard and runtime-env agents, the trial workers) outlives a driver killed with SIGKILL, and
Ray's agents keep running for good. :func:`start_watchdog` starts one small process, detached from
the driver by setsid(), that

- holds the read end of a pipe whose write end only the driver holds: when the
  driver dies, whatever the signal, the kernel closes it and the read returns;
- meanwhile records the driver's descendants from ``/proc`` every
  ``interval`` seconds (pid and start time, so a reused pid is never hit);
- then kills (SIGKILL) every recorded process still alive, and their own
  children, until none is left, and exits.

A driver that exits normally has shut Ray down already; the watchdog then finds nothing to kill. Run
as ``python -m train.sweep.reaper DRIVER_PID FD``.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["descendants", "main", "process_table", "start_watchdog"]

#: Seconds between two looks at the driver's descendants.
INTERVAL = 0.5

_PROC = Path("/proc")
_started: list[tuple[subprocess.Popen[bytes], int]] = []  # the watchdog, the driver's write end


def process_table() -> dict[int, tuple[int, int]]:
    """pid -> (parent pid, start time in clock ticks) of every process in ``/proc``."""
    table: dict[int, tuple[int, int]] = {}
    for entry in os.listdir(_PROC):
        if not entry.isdigit():
            continue
        try:
            stat = (_PROC / entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state, ppid, ...
        table[int(entry)] = (int(fields[1]), int(fields[19]))
    return table


def descendants(root: int, table: dict[int, tuple[int, int]]) -> set[tuple[int, int]]:
    """(pid, start time) of every descendant of ``root`` in ``table`` (``root`` excluded)."""
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    out: set[tuple[int, int]] = set()
    todo = [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if (child, table[child][1]) not in out:
                out.add((child, table[child][1]))
                todo.append(child)
    return out


def _kill_all(recorded: set[tuple[int, int]], rounds: int = 20) -> None:
    """SIGKILL every recorded process still alive and its descendants, until none is left."""
    me = os.getpid()
    for _ in range(rounds):
        table = process_table()
        alive = {(pid, start) for pid, start in recorded if table.get(pid, (0, -1))[1] == start}
        for pid, _start in list(alive):
            alive |= descendants(pid, table)
        alive = {(pid, start) for pid, start in alive if pid != me}
        if not alive:
            return
        recorded |= alive
        for pid, _start in alive:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.1)


def main(argv: list[str] | None = None) -> int:
    """Watch the driver ``argv[0]`` through the pipe ``argv[1]``; kill its leftovers."""
    args = sys.argv[1:] if argv is None else argv
    driver, fd = int(args[0]), int(args[1])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C of the terminal is the driver's
    recorded: set[tuple[int, int]] = set()
    while True:
        recorded |= descendants(driver, process_table())
        ready, _, _ = select.select([fd], [], [], INTERVAL)
        if ready and not os.read(fd, 64):
            break  # end of file: the driver is gone
    _kill_all(recorded)
    return 0


def start_watchdog() -> subprocess.Popen[bytes] | None:
    """Start the watchdog of this process (see the module docstring); None without ``/proc``.

    One per process: a second call returns the running one.
    """
    if _started and _started[0][0].poll() is None:
        return _started[0][0]
    if not (_PROC / "self" / "stat").is_file():
        return None
    read_end, write_end = os.pipe()  # not inherited by the driver's other children
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "train.sweep.reaper", str(os.getpid()), str(read_end)],
            pass_fds=(read_end,),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    finally:
        os.close(read_end)
    _started[:] = [(proc, write_end)]  # the write end stays open while this process lives
    return proc


if __name__ == "__main__":
    sys.exit(main())
