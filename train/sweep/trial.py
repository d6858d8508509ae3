"""What a Ray worker runs for one trial: ``obsgym train`` with the trial's flags.

:func:`run_trial` is the Tune function trainable. It resolves the config exactly as ``obsgym train``
does (:func:`train.runs.config.resolve_run_config`), adds ``sweep: {dir, trial}`` to it (recorded in
the run's ``config.yml``; it changes nothing in training) and calls
:func:`train.sb3.train.train_run`, reporting every evaluation of the run's ``MSEEvalCallback`` to
Tune (``mse_db``, ``timesteps``; the last report, ``final: True``, is the final validation and
carries the run folder).

Before training it looks at the runs folder for earlier attempts of the same trial (same sweep
folder, recorded relative to the runs folder, and trial id in ``config.yml``): a finished one
(``result.json`` present) is adopted instead of trained again, so a driver killed between a trial's
end and its record reruns nothing; unfinished ones (a killed worker's) are removed, so the report
never sees them.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import time
from pathlib import Path
from typing import Any

import yaml

from obsgym.threads import BLAS_ENV_VARS
from train.assignments import merge
from train.io import slug, write_json
from train.runs.hyperparams import SUPERVISED_ALGOS
from train.sb3.train import train_run
from train.supervised.train import train_run as train_supervised
from train.sweep.grid import Trial, trial_config, trial_id

__all__ = ["WORKERS_DIR", "find_attempts", "run_trial", "trial_of"]

#: Sub-folder of the sweep folder where each running trial writes its worker's pid and host.
WORKERS_DIR = "workers"


def trial_of(config: dict[str, Any]) -> Trial:
    """The :class:`Trial` of a Tune config (``{"trial": ..., "sampled": ...}``).

    A search's sampled hyperparameters (``sampled``) are merged into the trial's override set, and
    the trial id names the merged set.
    """
    t = dict(config["trial"])
    if config.get("sampled"):
        t["hyperparams"] = merge(t["hyperparams"], config["sampled"])
        t["trial_id"] = trial_id(t["env_id"], t["algo"], t["hyperparams"], t["seed"])
    return Trial(**t)


def sweep_mark(trial: Trial, sweep_dir: str) -> dict[str, str]:
    """``sweep: {dir, trial}`` of a trial's ``config.yml`` (``dir`` relative to the runs folder)."""
    where = os.path.relpath(Path(sweep_dir).resolve(), trial.runs_dir)
    return {"dir": where, "trial": trial.trial_id}


def find_attempts(trial: Trial, sweep_dir: str) -> tuple[list[Path], list[Path]]:
    """Run folders of earlier attempts of ``trial`` in this sweep: (finished, unfinished)."""
    mine = sweep_mark(trial, sweep_dir)
    base = Path(trial.runs_dir) / slug(trial.env_id)
    finished: list[Path] = []
    unfinished: list[Path] = []
    for run_dir in sorted(base.glob(f"{trial.algo}_{trial.seed}_*")) if base.is_dir() else []:
        try:
            cfg = yaml.safe_load((run_dir / "config.yml").read_text(encoding="utf-8")) or {}
        except (OSError, ValueError, yaml.YAMLError):  # no config.yml, or not one
            continue
        if isinstance(cfg, dict) and cfg.get("sweep") == mine:
            (finished if _complete(run_dir) else unfinished).append(run_dir)
    return finished, unfinished


def _complete(run_dir: Path) -> bool:
    """A final model and a ``result.json`` not marked ``interrupted`` (train.sb3.train)."""
    res = run_dir / "result.json"
    if not res.is_file() or not (run_dir / "model.pt").is_file():
        return False
    try:
        return json.loads(res.read_text(encoding="utf-8")).get("status") != "interrupted"
    except (OSError, ValueError):
        return False


def _metrics(row: dict[str, Any]) -> dict[str, Any]:
    return {
        "mse_db": float(row["mse_db"]), "ci_low_db": float(row["ci_low_db"]),
        "ci_high_db": float(row["ci_high_db"]), "timesteps": int(row["timesteps"]),
    }  # fmt: skip


def _final(result: dict[str, Any], run_dir: Path, adopted: bool) -> dict[str, Any]:
    """The last report of a trial: its final validation and where its run folder is."""
    return {
        **_metrics({**result["final_validation"], "timesteps": result["timesteps"]}),
        "final": True, "adopted": adopted, "run_dir": str(run_dir),
        "train_time_s": float(result["train_time_s"]),
    }  # fmt: skip


def run_trial(config: dict[str, Any]) -> None:
    """The Tune trainable: train one trial (see the module docstring)."""
    trial = trial_of(config)
    sweep_dir = str(config["sweep_dir"])
    workers = Path(sweep_dir) / WORKERS_DIR
    workers.mkdir(parents=True, exist_ok=True)
    write_json(workers / f"{trial.trial_id}.json", {
        "pid": os.getpid(), "host": socket.gethostname(), "started": time.time(),
        "blas_env": {name: os.environ.get(name) for name in BLAS_ENV_VARS},
    })  # fmt: skip
    from ray import tune

    finished, unfinished = find_attempts(trial, sweep_dir)
    for run_dir in unfinished:
        shutil.rmtree(run_dir, ignore_errors=True)
    if finished:
        result = json.loads((finished[-1] / "result.json").read_text(encoding="utf-8"))
        tune.report(_final(result, finished[-1], adopted=True))
        return
    run: Any  # train.sb3.train.RunResult or train.supervised.train.RunResult
    # the driver's --trust-code (never read from the records): admits the entry's names here too
    cfg = trial_config(trial, trust=bool(config.get("trust", False)))
    cfg = dataclasses.replace(cfg, sweep=sweep_mark(trial, sweep_dir))
    if trial.algo in SUPERVISED_ALGOS:
        # no per-evaluation hook on this path: the table shows the final dB
        run = train_supervised(cfg, trial.runs_dir, progress=False, command=trial.command())
    else:
        run = train_run(
            cfg, trial.runs_dir, progress=False, command=trial.command(),
            on_evaluation=lambda row: tune.report({**_metrics(row), "final": False}),
        )  # fmt: skip
    tune.report(_final(run.result, run.run_dir, adopted=False))
