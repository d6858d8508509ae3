"""``obsgym sweep``: a grid of ``obsgym train`` runs (or an Optuna search) on Ray.

Everything the user can get wrong is checked before Ray starts, in this order: the grid (ids,
algorithms, seeds, overrides, or the sweep YAML's keys), every trial's resolved configuration (the
trainer's own checks, and every class it names), the ``--resume`` folder, the ``sweep`` extra (Ray)
being installed, ``--num-cpus`` and the ``--address``; once Ray runs, that a node can hold one
trial's CPUs and GPUs. Each gets one line naming it.

Names of classes (callbacks, wrappers) resolve from the project's allowlist
(:func:`train.names.import_class`) unless ``--trust-code`` is given: the records of ``--resume`` are
files, and a file never runs code by itself.

The driver starts a watchdog (:mod:`train.sweep.reaper`) so that the processes it starts, Ray's
included, end with it even when it is killed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from train.assignments import parse_assignments
from train.commands.extras import require_extra
from train.config import ALGOS
from train.errors import ConfigError, RunFolderError
from train.runs.hyperparams import SUPERVISED_ALGOS
from train.sweep.grid import (
    SEARCHERS,
    SweepSpec,
    expand,
    grid_overrides,
    parse_seeds,
    spec_from_flags,
    spec_from_yaml,
)
from train.sweep.reaper import start_watchdog
from train.sweep.records import SweepRecords

__all__ = ["NAME", "add_parser", "build_spec", "resumed_spec", "run"]

NAME = "sweep"

_GRID_FLAGS = ("env", "algo", "seeds", "hyperparams", "timesteps", "env_kwargs", "search", "trials")
#: The flags that go into the spec as they are (None: the YAML's value or the default).
_SPEC_FLAGS = (
    "timesteps", "runs_dir", "threads", "cpus_per_trial", "gpus_per_trial", "max_failures",
    "search", "trials", "name",
)  # fmt: skip


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="a grid of `obsgym train` runs (or an Optuna search) on Ray",
        description="Run env ids x algorithms x hyperparameter overrides x seeds, each trial "
        "exactly an `obsgym train` run, on an embedded local Ray (default) or a Ray cluster "
        "(--address). Failed trials are retried; --resume continues an interrupted sweep.",
    )
    p.add_argument(
        "sweep_yaml", nargs="?", default=None,
        help="a sweep YAML (keys: env, algo, seeds, hyperparams, timesteps, env_kwargs, "
        "runs_dir, threads, cpus_per_trial, gpus_per_trial, max_failures, search, trials, "
        "name); flags given as well override its keys",
    )  # fmt: skip
    g = p.add_argument_group("grid")
    g.add_argument("--env", nargs="+", help="env ids")
    g.add_argument("--algo", nargs="+", help=f"algorithms ({', '.join(ALGOS + SUPERVISED_ALGOS)})")
    g.add_argument("--seeds", nargs="+", help="seeds and ranges, e.g. 0-3 7 (default: 0)")
    g.add_argument(
        "--hyperparams", nargs="+", metavar="KEY=V1|V2",
        help="overrides as for `obsgym train`; `|` separates alternatives, and the "
        "configurations are the product (gamma=0.5|0.9 n_epochs=5|10: four)",
    )  # fmt: skip
    g.add_argument("--timesteps", type=int, help="every trial's budget")
    g.add_argument("--env-kwargs", nargs="+", metavar="KEY=VALUE", help="env keyword arguments")
    g.add_argument("--runs-dir", help="where the runs go (default: runs)")
    g.add_argument("--name", help="sweep folder name under <runs-dir>/sweeps/ (default: dated)")
    g.add_argument("--search", choices=SEARCHERS, help="hyperparameter search instead of a grid")
    g.add_argument("--trials", type=int, help="number of search trials")
    r = p.add_argument_group("resources and failures")
    r.add_argument("--threads", type=int, help="torch threads per trial (default 1)")
    r.add_argument("--cpus-per-trial", type=float, help="Ray CPUs per trial (default 1)")
    r.add_argument("--gpus-per-trial", type=float, help="Ray GPUs per trial, may be a fraction")
    r.add_argument("--max-failures", type=int, help="retries of a failed trial (default 2)")
    c = p.add_argument_group("Ray")
    c.add_argument(
        "--address",
        help="an existing Ray cluster: HOST:PORT (as `ray start --head` prints) or auto "
        "(default: an embedded local Ray started by this command)",
    )
    c.add_argument("--num-cpus", type=int, help="CPUs of the embedded Ray (default: all)")
    c.add_argument(
        "--resume", metavar="SWEEP_DIR",
        help="continue the sweep in this folder (<runs-dir>/sweeps/<name>); finished trials "
        "are not run again",
    )  # fmt: skip
    c.add_argument(
        "--trust-code", action="store_true",
        help="let the names of callbacks and wrappers (in the grid, or in the records of "
        "--resume) resolve outside the project's allowlist; only for sweeps you wrote",
    )  # fmt: skip
    c.add_argument(
        "--no-progress", "--no-live", dest="no_live", action="store_true",
        help="print one line per event instead of a live table (--no-live: the same)",
    )  # fmt: skip
    return p


def build_spec(args: argparse.Namespace) -> SweepSpec:
    """The validated spec of the command line (a fresh sweep)."""
    opts: dict[str, Any] = {key: getattr(args, key) for key in _SPEC_FLAGS}
    if args.env_kwargs:
        opts["env_kwargs"] = parse_assignments(args.env_kwargs, "--env-kwargs")
    dated = time.strftime("sweep_%Y%m%d-%H%M%S")
    if args.sweep_yaml is None:
        opts["name"] = dated if args.name is None else args.name
        opts["runs_dir"] = "runs" if args.runs_dir is None else args.runs_dir
        return spec_from_flags(
            args.env, args.algo, args.seeds, args.hyperparams, trust=args.trust_code, **opts
        )
    if args.env is not None:
        opts["env_ids"] = tuple(args.env)
    if args.algo is not None:
        opts["algos"] = tuple(args.algo)
    if args.seeds is not None:
        opts["seeds"] = parse_seeds(args.seeds)
    if args.hyperparams is not None:
        opts["hyperparams"] = grid_overrides(args.hyperparams)
    spec = spec_from_yaml(Path(args.sweep_yaml), trust=args.trust_code, **opts)
    if args.name is None and spec.name == "sweep":
        spec = SweepSpec.from_dict({**spec.to_dict(), "name": dated}, trust=args.trust_code)
    return spec


def resumed_spec(records: SweepRecords, trust: bool, max_failures: int | None) -> SweepSpec:
    """The spec recorded in a sweep folder, validated (one line naming the folder if bad)."""
    d = records.spec_dict()
    if max_failures is not None:
        d["max_failures"] = max_failures
    try:
        return SweepSpec.from_dict(d, trust=trust)
    except (ConfigError, RunFolderError) as err:
        raise ConfigError(f"--resume: {records.sweep_dir}: {err}") from None


def run(args: argparse.Namespace) -> int:
    """``obsgym sweep``; returns the exit status (1 if a trial failed after its retries)."""
    if args.resume is not None:
        given = [f"--{f.replace('_', '-')}" for f in _GRID_FLAGS if getattr(args, f) is not None]
        if args.sweep_yaml is not None:
            given.insert(0, args.sweep_yaml)
        if given:
            raise ConfigError(
                "--resume continues a sweep as recorded, so it takes no grid; "
                f"got {' '.join(given)}"
            )
        loaded = SweepRecords.load(Path(args.resume))
        spec, records = resumed_spec(loaded, args.trust_code, args.max_failures), loaded
    else:
        spec, records = build_spec(args), None
    require_extra(NAME, "sweep")
    from train.sweep import engine  # Ray and the trainer: the sweep extra

    address = engine.check_connect(args.address, args.num_cpus)
    start_watchdog()
    started = engine.connect(address, args.num_cpus)
    try:
        engine.check_resources(spec)
        if records is None:
            records = SweepRecords.create(
                Path(spec.runs_dir) / "sweeps" / spec.name, spec.to_dict()
            )
        n = spec.trials if spec.search else len(expand(spec))
        print(
            f"obsgym sweep: {n} trial(s) ({'optuna search' if spec.search else 'grid'}) on "
            f"{'the embedded local Ray' if args.address is None else 'Ray at ' + args.address}; "
            f"{spec.cpus_per_trial:g} CPU, {spec.gpus_per_trial:g} GPU and {spec.threads} torch "
            f"thread(s) per trial; sweep folder {records.sweep_dir}",
            flush=True,
        )
        t0 = time.perf_counter()
        outcome = engine.run_sweep(
            spec, records, live=False if args.no_live else None, trust=args.trust_code
        )
        wall = time.perf_counter() - t0
    finally:
        if started:
            import ray

            ray.shutdown()
    print(
        f"sweep done in {wall:.1f} s: {len(outcome.done)} finished"
        + (f" ({len(outcome.skipped)} before this run, not rerun)" if outcome.skipped else "")
        + f", {len(outcome.failed)} failed; records in {outcome.sweep_dir}"
    )
    if spec.search and outcome.done:
        best = min(outcome.done, key=lambda tid: records.trials[tid]["mse_db"])
        t = records.trials[best]
        print(
            f"best: {best} at {t['mse_db']:+.3f} dB with {t['config']['hyperparams']} "
            f"({records.run_dir(best)})"
        )
    for tid, reason in outcome.failed.items():
        print(f"  failed: {tid}: {reason}", file=sys.stderr)
    if outcome.done:
        print(
            f"compare them: obsgym report --runs-dir {spec.runs_dir}, or across seeds: "
            f"obsgym leaderboard --sweep {outcome.sweep_dir}"
        )
    return 1 if outcome.failed else 0
