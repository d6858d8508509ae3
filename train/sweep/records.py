"""The sweep folder: what ``--resume`` and ``obsgym report`` read back.

::

    <runs_dir>/sweeps/<name>/
        sweep.json     the validated spec (train.sweep.grid.SweepSpec), the creation time
        trials.json    per trial: state, attempts, every failure with its reason,
                       the run folder, the final validation dB, the train command
        optuna.db      the Optuna study (``--search optuna`` only)
        workers/       per running trial, its worker's pid and host (written by the worker)
        tune/          Ray Tune's own experiment folder

The trials' run folders are the usual ``<runs_dir>/<env>/<algo>_<seed>_<timestamp>/``
of ``obsgym train``. The driver writes both JSON files (atomically: a write
goes to a temporary file that replaces the old one), so a killed driver
leaves the last complete state behind.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from train.config import CLIError
from train.io import jsonable

__all__ = [
    "DONE",
    "ERROR",
    "PENDING",
    "RUNNING",
    "SweepRecords",
    "is_sweep_dir",
]

PENDING, RUNNING, DONE, ERROR = "pending", "running", "done", "error"

SWEEP_FILE = "sweep.json"
TRIALS_FILE = "trials.json"


def _write_atomic(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(jsonable(obj), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def is_sweep_dir(path: Path) -> bool:
    """Whether ``path`` is a sweep folder (holds ``sweep.json``)."""
    return (Path(path) / SWEEP_FILE).is_file()


class SweepRecords:
    """``sweep.json`` and ``trials.json`` of one sweep folder."""

    def __init__(self, sweep_dir: Path, spec: dict[str, Any], trials: dict[str, Any]) -> None:
        self.sweep_dir = Path(sweep_dir)
        self.spec = spec
        self.trials = trials

    # ----------------------------------------------------------------- creation
    @classmethod
    def create(cls, sweep_dir: Path, spec: dict[str, Any]) -> SweepRecords:
        """A new sweep folder (a ``-<i>`` suffix keeps the name unique)."""
        base, path, i = Path(sweep_dir), Path(sweep_dir), 1
        while path.exists():
            path = base.with_name(f"{base.name}-{i}")
            i += 1
        path.mkdir(parents=True)
        rec = cls(path, {"spec": spec, "created": time.time()}, {})
        _write_atomic(path / SWEEP_FILE, rec.spec)
        rec.save()
        return rec

    @classmethod
    def load(cls, sweep_dir: Path) -> SweepRecords:
        """The records of an existing sweep folder; :class:`CLIError` if it is not one."""
        path = Path(sweep_dir)
        if not is_sweep_dir(path):
            raise CLIError(
                f"--resume must name a sweep folder (one holding {SWEEP_FILE}, written by "
                f"`obsgym sweep`); got {str(path)!r}"
            )
        try:
            spec = json.loads((path / SWEEP_FILE).read_text(encoding="utf-8"))
            trials_path = path / TRIALS_FILE
            trials = (
                json.loads(trials_path.read_text(encoding="utf-8")) if trials_path.is_file() else {}
            )
        except json.JSONDecodeError as err:
            raise CLIError(f"--resume: {path} holds a corrupt sweep record: {err}") from err
        if "spec" not in spec:
            raise CLIError(f"--resume: {path / SWEEP_FILE} has no 'spec'; got keys {list(spec)}")
        return cls(path, spec, trials)

    def save(self) -> None:
        _write_atomic(self.sweep_dir / TRIALS_FILE, self.trials)

    # ------------------------------------------------------------------- trials
    @property
    def created(self) -> float:
        return float(self.spec["created"])

    def trial(self, trial_id: str) -> dict[str, Any]:
        return self.trials.setdefault(trial_id, {"state": PENDING, "attempts": 0, "failures": []})

    def done_ids(self) -> set[str]:
        """Trials that finished (their run folder holds ``result.json``)."""
        return {
            tid
            for tid, t in self.trials.items()
            if t["state"] == DONE and Path(t.get("run_dir", "")).joinpath("result.json").is_file()
        }

    def update(self, trial_id: str, **fields: Any) -> None:
        self.trial(trial_id).update(fields)
        self.save()

    def started(self, trial_id: str, **fields: Any) -> None:
        t = self.trial(trial_id)
        t["attempts"] = int(t["attempts"]) + 1
        t.update(state=RUNNING, started=time.time(), **fields)
        self.save()

    def failed(self, trial_id: str, reason: str, final: bool) -> None:
        """Record a failed attempt; ``final``: no retries left (state ``error``)."""
        t = self.trial(trial_id)
        t["failures"].append({"attempt": int(t["attempts"]), "time": time.time(), "reason": reason})
        t["state"] = ERROR if final else PENDING
        if final:
            t["reason"] = reason
        self.save()
