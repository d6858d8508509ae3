"""The training state of a run, ``train_state.pt``: written at boundaries, atomically, on a clock.

A trainer's state at a boundary (an SB3 rollout, a supervised batch) is everything its
continuation depends on: weights and optimiser states, counters, the random streams of torch,
numpy and Python, and the trainer's own (the SB3 env's actions, the batch order's generator).
:class:`Checkpoints` writes it to ``train_state.pt`` (``torch.save`` through
:func:`train.io.atomic_write`, read back with ``weights_only=True``) when ``every_s`` wall-clock
seconds have passed since the last write, and stops the training at a boundary when a signal
came (:class:`~train.runs.interrupts.Interrupts`). A process killed at any moment (``kill -9``
included) leaves the last complete state, from which ``obsgym train --resume`` continues:
writing it reads the state and changes nothing, so a resumed run ends with the weights of an
uninterrupted one.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from train.errors import RunFolderError
from train.runs.files import load_state, save_torch
from train.runs.interrupts import Interrupts

__all__ = ["STATE_FILE", "Checkpoints", "random_state", "read_state", "set_random_state"]

#: The training state of a run folder (removed once the run is complete).
STATE_FILE = "train_state.pt"


def random_state() -> dict[str, Any]:
    """The global random streams of torch, numpy and Python, as tensors and plain values."""
    # numpy's global stream (what SB3's rollout buffer draws from), not a Generator
    name, keys, pos, has_gauss, gauss = np.random.get_state()  # type: ignore[misc]  # noqa: NPY002
    version, py_keys, py_gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "name": str(name),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": {"version": version, "keys": list(py_keys), "gauss": py_gauss},
    }


def set_random_state(state: dict[str, Any], path: Path) -> None:
    """Restore the streams :func:`random_state` saved (read from ``path``)."""
    try:
        torch.set_rng_state(state["torch"])
        n = state["numpy"]
        keys = n["keys"].numpy().astype(np.uint32)
        saved = (n["name"], keys, int(n["pos"]), int(n["has_gauss"]), n["gauss"])
        np.random.set_state(saved)  # noqa: NPY002
        py = state["python"]
        random.setstate((py["version"], tuple(py["keys"]), py["gauss"]))
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as err:
        raise RunFolderError(f"{path}: the random streams do not fit ({err})") from None


def read_state(run_dir: Path, state_format: str) -> dict[str, Any]:
    """The training state of ``run_dir``, which must be a ``state_format`` state.

    Raises
    ------
    RunFolderError
        Naming the file: missing, unreadable, or of another format.
    """
    path = run_dir / STATE_FILE
    state = load_state(path)
    if state.get("format") != state_format:
        raise RunFolderError(
            f"{path} must be a {state_format!r} training state; got {state.get('format')!r:.80}"
        )
    return state


class Checkpoints:
    """When a training writes its state: at a boundary, every ``every_s`` seconds, and on a signal.

    Parameters
    ----------
    run_dir : Path
    every_s : float
        Wall-clock seconds between two writes (0: at every boundary).
    guard : Interrupts
        Holds the signals of the training; one that came is acted on at the next boundary.
    state : callable
        The trainer's state now (a dict of tensors and plain values).
    timesteps : callable
        The trainer's steps done: a boundary at the steps of the last write writes nothing.

    Attributes
    ----------
    saved_steps : int or None
        The steps of the last state written (None before the first).
    """

    def __init__(
        self, run_dir: Path, every_s: float, guard: Interrupts,
        state: Callable[[], dict[str, Any]], timesteps: Callable[[], int],
    ) -> None:  # fmt: skip
        self.run_dir, self.every_s, self.guard = run_dir, float(every_s), guard
        self._state, self._timesteps = state, timesteps
        self.saved_steps: int | None = None
        self._last = time.monotonic()

    def save(self) -> None:
        """Write the state now (atomically; a failure is a :class:`RunWriteError`)."""
        save_torch(self._state(), self.run_dir / STATE_FILE)
        self.saved_steps = self._timesteps()
        self._last = time.monotonic()

    def boundary(self) -> None:
        """Called by the trainer at each boundary: stop on a signal, write if one is due.

        Raises
        ------
        KeyboardInterrupt
            If a signal came since the last boundary (the trainer's state is that of this
            boundary, which the lifecycle then saves).
        """
        name = self.guard.take()
        if name is not None:
            raise KeyboardInterrupt(name)
        if self._timesteps() != self.saved_steps and time.monotonic() - self._last >= self.every_s:
            self.save()
