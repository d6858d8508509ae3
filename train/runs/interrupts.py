"""SIGINT and SIGTERM during a training: both stop it at a point where its state can be saved.

Inside :class:`Interrupts` both signals raise ``KeyboardInterrupt`` (SIGTERM does not kill the
process as its default action would), so a trainer has one ``except KeyboardInterrupt`` that
saves the run and raises :class:`TrainingInterrupted`. :meth:`Interrupts.held` marks a section a
signal must not cut in two (a save, one optimiser step): a signal that arrives there is raised
when the section ends, or dropped with ``raise_after=False`` (the save that follows an
interrupt). Outside the main thread, where Python delivers no signal, the class changes nothing.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

__all__ = ["Interrupts", "TrainingInterrupted"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class TrainingInterrupted(Exception):
    """Training stopped by SIGINT or SIGTERM; the run folder holds its state at that step.

    Attributes
    ----------
    run_dir : Path
    timesteps : int
        Steps done (saved in the weights and ``result.json``).
    n_timesteps : int
        The run's budget.
    """

    def __init__(self, run_dir: Path, timesteps: int, n_timesteps: int, where: str = "") -> None:
        at = f"interrupted {where or f'at {timesteps} of {n_timesteps} steps'}"
        super().__init__(
            f"{at}; model, training state and result.json saved in {run_dir}; "
            f"continue with `obsgym train --resume {run_dir}`"
        )
        self.run_dir, self.timesteps, self.n_timesteps = run_dir, timesteps, n_timesteps


class Interrupts:
    """Within ``with Interrupts() as guard:``, SIGINT and SIGTERM raise ``KeyboardInterrupt``.

    The previous handlers are restored on exit. ``guard.held()`` holds a signal until the end of
    a section; ``guard.signal`` is the last signal received (its name, or None).
    """

    def __init__(self) -> None:
        self._depth = 0
        self._pending: str | None = None
        self._previous: dict[int, Any] = {}
        self.signal: str | None = None

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.signal = signal.Signals(signum).name
        if self._depth:
            self._pending = self.signal
            return
        raise KeyboardInterrupt(self.signal)

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handler) for sig in _SIGNALS}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def take(self) -> str | None:
        """The signal held back so far (its name), now cleared; None if none came."""
        name, self._pending = self._pending, None
        return name

    @contextlib.contextmanager
    def held(self, *, raise_after: bool = True) -> Iterator[None]:
        """A section no signal interrupts; one that came is raised after it (or dropped)."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if self._depth == 0 and self._pending is not None:
            name = self.take()
            if raise_after:
                raise KeyboardInterrupt(name)
