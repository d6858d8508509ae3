"""The sweep folder: what ``--resume`` and ``obsgym report`` read back.

::

    <runs_dir>/sweeps/<name>/
        sweep.json     the validated spec (train.sweep.grid.SweepSpec), the creation time
        trials.json    per trial: state, attempts, every failure with its reason,
                       the run folder, the final validation dB, the train command
        optuna.db      the Optuna study (``--search optuna`` only)
        workers/       per running trial, its worker's pid and host (written by the worker)
        tune/          Ray Tune's own experiment folder

The trials' run folders are the usual ``<runs_dir>/<env>/<algo>_<seed>_<timestamp>/`` of ``obsgym
train``. The driver writes both JSON files (atomically: a write goes to a temporary file that
replaces the old one), so a killed driver leaves the last complete state behind.

Paths in the records (the spec's ``runs_dir``, each trial's ``run_dir``) are relative to the sweep
folder, so a copied or moved runs folder resumes into itself. :meth:`SweepRecords.load` checks the
records' shape before anything is read from them.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

from train.errors import ConfigError
from train.io import write_json

__all__ = ["DONE", "ERROR", "PENDING", "RUNNING", "SweepRecords"]

PENDING, RUNNING, DONE, ERROR = "pending", "running", "done", "error"
STATES = (PENDING, RUNNING, DONE, ERROR)

SWEEP_FILE = "sweep.json"
TRIALS_FILE = "trials.json"


class SweepRecords:
    """``sweep.json`` and ``trials.json`` of one sweep folder.

    ``spec`` and ``trials`` hold the records as written: paths relative to ``sweep_dir``
    (:meth:`spec_dict` and :meth:`run_dir` give them absolute).
    """

    def __init__(self, sweep_dir: Path, spec: dict[str, Any], trials: dict[str, Any]) -> None:
        self.sweep_dir = Path(sweep_dir).resolve()
        self.spec = spec
        self.trials = trials

    @classmethod
    def create(cls, sweep_dir: Path, spec: dict[str, Any]) -> SweepRecords:
        """A new sweep folder (a ``-<i>`` suffix keeps the name unique).

        ``spec`` is :meth:`train.sweep.grid.SweepSpec.to_dict` (absolute ``runs_dir``).
        """
        base, path, i = Path(sweep_dir), Path(sweep_dir), 1
        while path.exists():
            path = base.with_name(f"{base.name}-{i}")
            i += 1
        path.mkdir(parents=True)
        rec = cls(path, {}, {})
        recorded = {**spec, "runs_dir": rec.relative(spec["runs_dir"])}
        rec.spec = {"spec": recorded, "created": time.time()}
        write_json(rec.sweep_dir / SWEEP_FILE, rec.spec)
        rec.save()
        return rec

    @classmethod
    def load(cls, sweep_dir: Path) -> SweepRecords:
        """The records of an existing sweep folder; one-line :class:`ConfigError` if not one."""
        path = Path(sweep_dir)
        if not (path / SWEEP_FILE).is_file():
            raise ConfigError(
                f"--resume must name a sweep folder (one holding {SWEEP_FILE}, written by "
                f"`obsgym sweep`); got {str(path)!r}"
            )
        spec = _read_record(path / SWEEP_FILE)
        trials_path = path / TRIALS_FILE
        trials = _read_record(trials_path) if trials_path.is_file() else {}
        _check_spec_record(path / SWEEP_FILE, spec)
        _check_trials_record(path / TRIALS_FILE, trials)
        return cls(path, spec, trials)

    def save(self) -> None:
        write_json(self.sweep_dir / TRIALS_FILE, self.trials)

    def relative(self, path: str | Path) -> str:
        """``path`` relative to the sweep folder (how the records hold paths)."""
        return os.path.relpath(Path(path).resolve(), self.sweep_dir)

    def absolute(self, recorded: str) -> Path:
        """A path of the records (relative to the sweep folder) as an absolute path."""
        return (self.sweep_dir / recorded).resolve()

    def spec_dict(self) -> dict[str, Any]:
        """The recorded spec with ``runs_dir`` absolute (for ``SweepSpec.from_dict``)."""
        spec = dict(self.spec["spec"])
        spec["runs_dir"] = str(self.absolute(spec["runs_dir"]))
        return spec

    def run_dir(self, trial_id: str) -> Path | None:
        """The run folder of a trial (absolute), None before it has one."""
        recorded = self.trials.get(trial_id, {}).get("run_dir")
        return self.absolute(recorded) if recorded else None

    def _portable(self, fields: dict[str, Any]) -> dict[str, Any]:
        out = dict(fields)
        if out.get("run_dir"):
            out["run_dir"] = self.relative(out["run_dir"])
        if isinstance(out.get("config"), dict) and out["config"].get("runs_dir"):
            out["config"] = {**out["config"], "runs_dir": self.relative(out["config"]["runs_dir"])}
        return out

    def trial(self, trial_id: str) -> dict[str, Any]:
        return self.trials.setdefault(trial_id, {"state": PENDING, "attempts": 0, "failures": []})

    def done_ids(self) -> set[str]:
        """Trials that finished (their run folder holds ``result.json``)."""
        return {
            tid for tid, t in self.trials.items()
            if t["state"] == DONE and (run := self.run_dir(tid)) is not None
            and (run / "result.json").is_file()
        }  # fmt: skip

    def update(self, trial_id: str, **fields: Any) -> None:
        self.trial(trial_id).update(self._portable(fields))
        self.save()

    def started(self, trial_id: str, **fields: Any) -> None:
        t = self.trial(trial_id)
        t["attempts"] = int(t["attempts"]) + 1
        t.update(state=RUNNING, started=time.time(), **self._portable(fields))
        self.save()

    def failed(self, trial_id: str, reason: str, final: bool) -> None:
        """Record a failed attempt; ``final``: no retries left (state ``error``)."""
        t = self.trial(trial_id)
        t["failures"].append({"attempt": int(t["attempts"]), "time": time.time(), "reason": reason})
        t["state"] = ERROR if final else PENDING
        if final:
            t["reason"] = reason
        self.save()


def _read_record(path: Path) -> Any:
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (ValueError, RecursionError) as err:  # not UTF-8, not JSON, too many digits or levels
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(
            f"--resume: {path} must hold a sweep record (JSON); got {reason}"
        ) from None
    except OSError as err:
        raise ConfigError(f"--resume: {path} must be readable; got {err.strerror or err}") from None


def _check_spec_record(path: Path, record: Any) -> None:
    """``sweep.json``: ``{"spec": {...}, "created": <time>}`` with a relative ``runs_dir``."""
    if not isinstance(record, dict) or not isinstance(record.get("spec"), dict):
        got = list(record) if isinstance(record, dict) else type(record).__name__
        raise ConfigError(f"--resume: {path} must map 'spec' to the sweep's spec; got {got}")
    created: Any = record.get("created")
    number = isinstance(created, (int, float)) and not isinstance(created, bool)
    if not number or not math.isfinite(created):
        raise ConfigError(
            f"--resume: {path} must hold its creation time as a number; got {created!r}"
        )
    runs_dir = record["spec"].get("runs_dir")
    if not isinstance(runs_dir, str) or not runs_dir or os.path.isabs(runs_dir):
        raise ConfigError(
            f"--resume: {path}: runs_dir must be a path relative to the sweep folder; "
            f"got {runs_dir!r}"
        )


def _check_trials_record(path: Path, record: Any) -> None:
    """``trials.json``: trial id -> {state, attempts, failures, [run_dir]}."""
    if not isinstance(record, dict):
        raise ConfigError(
            f"--resume: {path} must map trial ids to their records; got {type(record).__name__}"
        )
    for tid, t in record.items():
        ok = (
            isinstance(t, dict)
            and t.get("state") in STATES
            and isinstance(t.get("attempts"), int)
            and not isinstance(t.get("attempts"), bool)
            and isinstance(t.get("failures"), list)
            and (
                t.get("run_dir") is None
                or (isinstance(t["run_dir"], str) and not os.path.isabs(t["run_dir"]))
            )
        )
        if not ok:
            raise ConfigError(
                f"--resume: {path}: trial {tid!r} must hold state ({', '.join(STATES)}), "
                f"attempts, failures and a run_dir relative to the sweep folder; got {t!r}"[:400]
            )
