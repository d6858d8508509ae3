"""Ray and Ray Tune: where the trials of a sweep run, with what resources, how they retry.

:func:`connect` starts an embedded local Ray (``ray.init()``: no server to set up, the command's own
processes, gone when it exits) or joins an existing cluster (``--address HOST:PORT`` or ``auto``;
the address is looked up and checked to answer before anything starts); the job's workers start with
the BLAS thread limit of :mod:`obsgym.threads` in their environment. :func:`check_resources` refuses
trial resources that no node holds (Tune would wait for them for ever). :func:`run_sweep` hands the
pending trials of a sweep to a ``tune.Tuner``: a grid search over the trials (or ``OptunaSearch``
with the final validation dB as objective), each trial reserving ``cpus_per_trial`` CPUs and
``gpus_per_trial`` GPUs, retried up to ``max_failures`` times when it raises or its worker process
dies. :class:`SweepMonitor`, a Tune callback on the driver, records every start, evaluation, failure
and end in the sweep folder and draws the progress table.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

from obsgym.threads import blas_thread_env, blas_threads
from train.errors import ConfigError
from train.sweep.grid import SweepSpec, expand
from train.sweep.records import DONE, ERROR, PENDING, RUNNING, SweepRecords
from train.sweep.search import SearchSpace
from train.sweep.trial import run_trial, trial_of

__all__ = [
    "SweepMonitor", "SweepOutcome", "check_connect", "check_resources", "connect", "require_ray",
    "resolve_address", "run_sweep", "worker_env",
]  # fmt: skip

#: The Tune callback hooks :class:`SweepMonitor` answers.
_HOOKS = ("on_trial_start", "on_trial_result", "on_trial_recover", "on_trial_error",
          "on_trial_complete")  # fmt: skip


def require_ray() -> Any:
    """``ray.tune``, or a one-line :class:`ConfigError` naming the extra to install."""
    try:
        from ray import tune
    except ImportError as err:
        raise ConfigError(
            "obsgym sweep needs Ray Tune, which is not installed; install the extra: "
            "pip install 'obsgym[sweep]'"
        ) from err
    return tune


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(f"--address must be HOST:PORT or auto; got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as err:
        raise ConfigError(
            f"--address must be a reachable Ray cluster (`ray start --head` prints it); "
            f"got {address!r}: {err.strerror or err}"
        ) from err


def resolve_address(address: str) -> str:
    """``HOST:PORT`` of ``address``; ``auto`` is looked up as Ray does, and checked reachable.

    ``auto`` reads ``RAY_ADDRESS``, then the address the last ``ray start`` on this machine
    recorded, then a running GCS process. Ray's own ``ray.init`` waits minutes for a recorded
    cluster that is gone; this looks the address up, then checks it answers within seconds.
    """
    if address == "auto":
        from ray._private.services import canonicalize_bootstrap_address

        try:
            found = canonicalize_bootstrap_address("auto")
        except (ConnectionError, ValueError) as err:
            raise ConfigError(
                f"--address auto must find a running Ray cluster; got none: {_first_line(err)}"
            ) from None
        if found is None:
            raise ConfigError("--address auto must find a running Ray cluster; got none")
        try:
            _check_reachable(found)
        except ConfigError as err:
            raise ConfigError(
                f"--address auto must find a running Ray cluster; the recorded one, {found}, "
                f"does not answer ({str(err).rsplit(': ', 1)[-1]})"
            ) from None
        return found
    _check_reachable(address)
    return address


def worker_env() -> dict[str, str]:
    """Environment of the trial workers: the BLAS thread limit of :mod:`obsgym.threads`.

    ``OBSGYM_BLAS_THREADS`` chooses it (unset: one thread; ``0``: no limit, no variable set).
    """
    try:
        limit = blas_threads()
    except ValueError as err:
        raise ConfigError(str(err)) from None
    return blas_thread_env(limit)


def check_connect(address: str | None = None, num_cpus: int | None = None) -> str | None:
    """The checks of :func:`connect` (nothing starts); returns the address as ``HOST:PORT``."""
    require_ray()
    if num_cpus is not None and (
        isinstance(num_cpus, bool) or not isinstance(num_cpus, int) or num_cpus < 1
    ):
        raise ConfigError(f"--num-cpus must be a positive integer; got {num_cpus!r}")
    if address is not None:
        if num_cpus is not None:
            raise ConfigError(
                f"--num-cpus applies to the embedded Ray only; got it with --address {address}"
            )
        address = resolve_address(address)
    worker_env()
    return address


def connect(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Start (``address`` None) or join a Ray cluster; returns whether this call started Ray.

    Nothing happens if Ray is already initialised in this process. The job's workers get
    :func:`worker_env` (Ray's ``runtime_env``), set before they import numpy.
    """
    import ray

    address = check_connect(address, num_cpus)
    env = worker_env()
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {
        "include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING,
        **({"runtime_env": {"env_vars": env}} if env else {}),
    }  # fmt: skip
    if address is None:
        # "local": a new instance even if `ray start` left a cluster on this machine
        # (plain ray.init() would join the latest one).
        ray.init(address="local", num_cpus=num_cpus, **kwargs)
        return True
    try:
        ray.init(address=address, **kwargs)
    except (ConnectionError, RuntimeError) as err:
        raise ConfigError(
            f"--address must name a running Ray cluster (`ray start --head`); got {address!r}: "
            f"{_first_line(err)}"
        ) from err
    return True


def check_resources(spec: SweepSpec) -> None:
    """One :class:`ConfigError` if no node of the connected cluster can hold one trial.

    Tune would otherwise wait for ever for a trial's CPUs or GPUs.
    """
    import ray

    need = {"CPU": spec.cpus_per_trial, "GPU": spec.gpus_per_trial}
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    if any(all(res.get(k, 0.0) >= v for k, v in need.items() if v > 0) for res in nodes):
        return
    total = ray.cluster_resources()
    for key, flag in (("CPU", "cpus_per_trial"), ("GPU", "gpus_per_trial")):
        have = max((res.get(key, 0.0) for res in nodes), default=0.0)
        if need[key] > have:
            raise ConfigError(
                f"{flag} must be at most the {key}s of one Ray node ({have:g}; the cluster has "
                f"{total.get(key, 0.0):g}); got {need[key]:g}"
            )
    raise ConfigError(
        f"cpus_per_trial {need['CPU']:g} and gpus_per_trial {need['GPU']:g} must fit on one Ray "
        f"node together; no node has both"
    )


def _failure_reason(trial: Any) -> str:
    """The last failure of a Tune trial in one line (from its error file)."""
    path = Path(trial.error_file) if getattr(trial, "error_file", None) else None
    if path is None or not path.is_file():
        return "unknown error (Tune recorded no error file)"
    text = path.read_text(encoding="utf-8", errors="replace")
    block = text.rsplit("Failure # ", 1)[-1].splitlines()[1:]
    lines = [ln.strip() for ln in block if ln.strip()]
    if not lines:
        return "unknown error (empty error file)"
    if "ActorDiedError" in lines[0] or "died" in lines[0]:
        died = next(
            (ln for ln in lines if "died" in ln.lower() or "killed" in ln.lower()), lines[0]
        )
        return f"worker process died: {died}"[:400]
    return lines[-1][:400]


class SweepMonitor:
    """Tune callback (driver side): records trial events and shows the progress table.

    The table (trial, state, attempts, steps, current dB) is a live ``rich`` table on a terminal;
    elsewhere each event is one printed line.
    """

    def __init__(self, records: SweepRecords, out: TextIO | None = None, live: bool | None = None):
        self.records = records
        self.out = out or sys.stdout
        self.live_mode = self.out.isatty() if live is None else live
        self.t0 = time.perf_counter()
        self._live: Any = None

    def table(self) -> Any:
        from rich.table import Table

        table = Table(title=f"obsgym sweep {self.records.sweep_dir.name}", title_justify="left")
        for col in ("trial", "state", "attempts", "steps", "dB vs mse_ref"):
            table.add_column(col, justify="right" if col in ("attempts", "steps") else "left")
        for tid, t in self.records.trials.items():
            db = t.get("mse_db")
            table.add_row(tid, t["state"], str(t.get("attempts", 0)), str(t.get("timesteps", "")),
                          f"{db:+.3f}" if isinstance(db, (int, float)) else "")  # fmt: skip
        return table

    def start(self) -> None:
        if self.live_mode:
            from rich.console import Console
            from rich.live import Live

            self._live = Live(self.table(), console=Console(file=self.out), auto_refresh=False)
            self._live.start()
        else:
            self._line(f"{len(self.records.trials)} trial(s) in {self.records.sweep_dir}")

    def stop(self) -> None:
        if self._live is not None:
            self._live.update(self.table(), refresh=True)
            self._live.stop()
            self._live = None
        else:
            from rich.console import Console

            Console(file=self.out, width=120).print(self.table())

    def _line(self, text: str) -> None:
        if self._live is not None:
            self._live.update(self.table(), refresh=True)
        else:
            print(f"[{time.perf_counter() - self.t0:7.1f} s] {text}", file=self.out, flush=True)

    # Tune's hooks: (iteration, trials, trial, [result,] **info)
    def on_trial_start(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        tid = trial_of(trial.config).trial_id
        self.records.started(tid, tune_id=trial.trial_id, config=asdict(trial_of(trial.config)))
        self._line(f"{tid}: running (attempt {self.records.trial(tid)['attempts']})")

    def on_trial_result(
        self, iteration: int, trials: list, trial: Any, result: dict, **info: Any
    ) -> None:
        tid = trial_of(trial.config).trial_id
        fields: dict[str, Any] = {"mse_db": result["mse_db"], "timesteps": result["timesteps"]}
        if result.get("final"):
            fields.update(
                state=DONE, run_dir=result["run_dir"], adopted=bool(result.get("adopted")),
                ci_low_db=result["ci_low_db"], ci_high_db=result["ci_high_db"],
                train_time_s=result["train_time_s"], finished=time.time(),
            )  # fmt: skip
        self.records.update(tid, **fields)
        what = "done" if result.get("final") else "eval"
        self._line(f"{tid}: {what} at {result['timesteps']} steps, {result['mse_db']:+.3f} dB")

    def on_trial_recover(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._failed(trial, final=False)

    def on_trial_error(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._failed(trial, final=True)

    def _failed(self, trial: Any, final: bool) -> None:
        tid, reason = trial_of(trial.config).trial_id, _failure_reason(trial)
        self.records.failed(tid, reason, final=final)
        what = f"for good ({reason})" if final else f"({reason}); retrying"
        self._line(f"{tid}: failed {what}")

    def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        tid = trial_of(trial.config).trial_id
        if self.records.trial(tid)["state"] != DONE:
            self.records.failed(tid, "the trial ended without a final result", final=True)


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` returns.

    Attributes
    ----------
    sweep_dir : Path
    done : tuple of str
        Trials finished (in this call or before it).
    failed : dict
        Trial id -> reason, for trials that failed after their last retry.
    skipped : tuple of str
        Trials finished before this call (``--resume``), not run again.
    """

    sweep_dir: Path
    done: tuple[str, ...]
    failed: dict[str, str]
    skipped: tuple[str, ...]


def _tune_callback(monitor: SweepMonitor) -> Any:
    """A ``tune.Callback`` forwarding the trial events to ``monitor``.

    Tune pickles its callbacks with the experiment state (for ``Tuner.restore``, which sweeps do not
    use: ``--resume`` rebuilds from the records); the monitor holds open streams, so it is left out
    of the pickle.
    """
    from ray import tune

    def forward(hook: str) -> Any:
        def method(self: Any, *args: Any, **info: Any) -> None:
            if self.monitor is not None:
                getattr(self.monitor, hook)(*args, **info)

        return method

    def init(self: Any, monitor: SweepMonitor) -> None:
        self.monitor = monitor

    namespace = {hook: forward(hook) for hook in _HOOKS}
    namespace.update(__init__=init, __getstate__=lambda self: {"monitor": None})
    return type("_Callback", (tune.Callback,), namespace)(monitor)


@contextlib.contextmanager
def _quiet_tune() -> Any:
    """Tune logs each failure with its traceback and prints banners; the monitor says it all.

    Tune's own stdout goes to a sink (the monitor holds the real stream).
    """
    loggers = [logging.getLogger(n) for n in ("ray.tune", "ray.train", "ray.air")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        with open(os.devnull, "w", encoding="utf-8") as sink, contextlib.redirect_stdout(sink):
            yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def run_sweep(
    spec: SweepSpec, records: SweepRecords, *, out: TextIO | None = None,
    live: bool | None = None, trust: bool = False,
) -> SweepOutcome:  # fmt: skip
    """Run the trials of ``spec`` not yet finished in ``records`` on the connected Ray.

    Call :func:`connect` first. Finished trials (``--resume``) are not scheduled; every other trial
    is, and retried up to ``spec.max_failures`` times. ``trust`` (``--trust-code``) reaches the
    workers through the Tune config, never through the records.
    """
    tune = require_ray()
    done_before = records.done_ids()
    sweep_dir = str(records.sweep_dir)
    resources = {"cpu": spec.cpus_per_trial, "gpu": spec.gpus_per_trial}
    trainable = tune.with_resources(run_trial, resources)
    tune_dir = records.sweep_dir / "tune"
    tune_dir.mkdir(exist_ok=True)
    name = f"run-{len(list(tune_dir.iterdir()))}"
    grid = expand(spec)

    def trial_name(tune_trial: Any) -> str:
        return trial_of(tune_trial.config).trial_id

    if spec.search:
        import optuna
        from ray.tune.search.optuna import OptunaSearch

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        base = grid[0]
        remaining = spec.trials - sum(1 for tid in done_before if tid in records.trials)
        searcher = OptunaSearch(
            space=SearchSpace(
                base.algo, {"trial": asdict(base), "sweep_dir": sweep_dir, "trust": trust}
            ),
            metric="mse_db", mode="min", sampler=optuna.samplers.TPESampler(seed=base.seed),
            study_name=spec.name,
            storage=optuna.storages.RDBStorage(f"sqlite:///{records.sweep_dir / 'optuna.db'}"),
        )
        tune_config = tune.TuneConfig(
            search_alg=searcher, num_samples=max(remaining, 0), trial_dirname_creator=trial_name
        )
        param_space: dict[str, Any] = {}
    else:
        todo = [t for t in grid if t.trial_id not in done_before]
        for t in todo:
            records.update(t.trial_id, state=PENDING, config=asdict(t))
        remaining = len(todo)
        tune_config = tune.TuneConfig(
            trial_dirname_creator=trial_name, trial_name_creator=trial_name
        )
        param_space = {
            "trial": tune.grid_search([asdict(t) for t in todo]), "sweep_dir": sweep_dir,
            "trust": trust,
        }  # fmt: skip
    monitor = SweepMonitor(records, out=out, live=live)
    if remaining > 0:
        run_config = tune.RunConfig(
            name=name, storage_path=str(tune_dir.resolve()), verbose=0,
            failure_config=tune.FailureConfig(max_failures=spec.max_failures),
            callbacks=[_tune_callback(monitor)],
        )  # fmt: skip
        tuner = tune.Tuner(
            trainable, param_space=param_space, tune_config=tune_config, run_config=run_config
        )
        monitor.start()
        try:
            with _quiet_tune():
                tuner.fit()
        finally:
            monitor.stop()
    for tid, t in records.trials.items():
        if t["state"] == RUNNING:
            records.update(tid, state=ERROR, reason="the sweep ended while it ran")
    done = tuple(tid for tid, t in records.trials.items() if t["state"] == DONE)
    failed = {tid: t.get("reason", "") for tid, t in records.trials.items() if t["state"] == ERROR}
    return SweepOutcome(records.sweep_dir, done, failed, tuple(sorted(done_before)))
