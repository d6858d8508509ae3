"""``obsgym train --algo kalmannet|gru``: supervised training on an id's episodes.

Read top to bottom:

1. :func:`train.run_config.resolve_run_config` validates everything (no folder yet);
2. :func:`train_run` builds the episode source (:mod:`obsgym.datasets`), the
   model (:mod:`train.supervised.models`) and the validation episodes, then
   the run folder, and trains with Adam on the env's reward: the loss of a
   batch is ``mean_{i, k} ||x[k] - x_hat[k|k]||^2 / mse_ref[k]`` (minus the
   env's mean reward), with full or truncated BPTT. Every ``eval_freq``
   sequence steps it scores the validation episodes in the report's metric
   (``10 log10`` of the mean per-episode ratio ``sum_k ||e||^2 / sum_k
   mse_ref``), keeps the best weights and stops after ``patience``
   validations without improvement. The run folder::

       runs/<env>/<algo>_<seed>_<timestamp>/
           config.yml          the exact config (architecture included)
           model.pt            state_dict of the best validation weights (restored at the end)
           best_model.pt       the same (``--checkpoint best``)
           last_model.pt       the weights of the last step
           eval_history.csv    the validation history (also .json)
           result.json         status (complete / interrupted / failed), wall and CPU time,
                               sequence steps per second, data time, validation
           train_state.pt      only while an interrupted run waits for --resume: weights,
                               optimiser, random streams and counters at the last batch
           tb/                 TensorBoard scalars
           .lock               held by the training that writes the folder

SIGINT and SIGTERM stop training between two batches (a batch in progress is
finished first): the weights, the optimiser's state, the batch order's random
stream and the counters are saved in ``train_state.pt``, ``result.json`` says
``interrupted`` and :class:`~train.sb3.interrupts.TrainingInterrupted` is
raised (``obsgym train`` exits with status 130). :func:`resume_run` continues
from that batch; the resumed run ends with the weights the uninterrupted one
has. A folder that cannot take the training state stops the run before
training, and a write that fails later names the file and the cause
(:class:`~train.sb3.run_files.RunWriteError`).

Seeds: training episodes of a run seeded ``s`` are ``reset(seed=TRAIN_SEED *
(s + 1) + j)``, ``j = 0, 1, ...`` (``j < TRAIN_SEED``); validation episodes
``VALIDATION_SEED + i`` (as the SB3 path); reports start at ``REPORT_SEED``
(10 000): the three never overlap. The seed also fixes the initial weights and
the order of the batches, and training runs on one torch thread by default, so
a run is deterministic on a given machine.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from baselines.metrics import db_summary
from obsgym.datasets import EpisodeData, EpisodeSource
from train.config import CLIError
from train.io import write_json, write_text, write_yaml
from train.run_config import RunConfig, read_result, read_run_config, safe_yaml
from train.sb3.checkpoint import CheckpointError, load_state
from train.sb3.interrupts import Interrupts, TrainingInterrupted
from train.sb3.run_files import RunWriteError, probe_write, save_torch, writing
from train.sb3.run_lock import run_folder_lock
from train.sb3.train import _versions, blas_limit, new_run_dir
from train.supervised.config import SUPERVISED_ALGOS, HyperparameterError
from train.supervised.data import EpisodeDataset
from train.supervised.models import PlantModel, build_model
from train.supervised.runner import WEIGHTS, save_weights

__all__ = [
    "STATE_FILE",
    "TRAIN_SEED",
    "RunResult",
    "normalised_loss",
    "resume_run",
    "train_run",
    "validation_summary",
]

#: The training state of an interrupted run (``--resume`` reads it; removed when complete).
STATE_FILE = "train_state.pt"
_STATE_FORMAT = "obsgym-supervised-state/1"

#: Training episode seeds of a run seeded ``s``: ``TRAIN_SEED * (s + 1) + j``, ``j < TRAIN_SEED``.
TRAIN_SEED = 1_000_000

HISTORY_FIELDS = ("timesteps", "epoch", "train_loss_db", "mse_db", "ci_low_db", "ci_high_db")


@dataclass
class RunResult:
    """What :func:`train_run` returns."""

    run_dir: Path
    model: Any
    config: dict[str, Any]
    result: dict[str, Any]


def normalised_loss(x_hat: torch.Tensor, x: torch.Tensor, mse_ref: torch.Tensor) -> torch.Tensor:
    """``mean_{i, k} ||x - x_hat||^2 / mse_ref``: minus the env's mean reward per step."""
    return (((x_hat - x) ** 2).sum(dim=-1) / mse_ref).mean()


def validation_summary(module: Any, data: EpisodeDataset, batch: int = 256) -> dict[str, float]:
    """The report's metric on ``data``: mean per-episode ratio in dB with its 95% interval."""
    mse, ref = [], []
    module.eval()
    with torch.no_grad():
        for i in range(0, len(data), batch):
            b = data.batch(torch.arange(i, min(i + batch, len(data))))
            x_hat, _ = module(b["y"], b["u"], b["mask"])
            err = (x_hat - b["x"]).double()
            mse.append((err**2).mean(dim=(1, 2)).cpu().numpy())
            ref.append((b["mse_ref"].double().mean(dim=1) / module.n).cpu().numpy())
    module.train()
    mse_all = np.concatenate(mse)
    if not np.isfinite(mse_all).all():  # a diverged estimator: never the best
        inf = float("inf")
        return {"mse_db": inf, "ci_low_db": inf, "ci_high_db": inf, "n_episodes": len(mse_all)}
    s = db_summary(mse_all, np.concatenate(ref))
    return {
        "mse_db": s.mean_db,
        "ci_low_db": s.ci_low_db,
        "ci_high_db": s.ci_high_db,
        "n_episodes": s.n_episodes,
    }


def _training_seeds(seed: int, epoch: int, n: int) -> np.ndarray:
    start = epoch * n
    if start + n > TRAIN_SEED:
        raise HyperparameterError(
            f"training episodes must stay below {TRAIN_SEED} per run seed; got epoch {epoch} "
            f"of {n} episodes (fewer epochs: lower n_timesteps or set fresh_data: false)"
        )
    return TRAIN_SEED * (seed + 1) + start + np.arange(n, dtype=np.int64)


def _write_history(run_dir: Path, history: list[dict[str, Any]]) -> None:
    """``eval_history.csv`` and ``.json`` (rewritten after every validation, atomically)."""
    buf = io.StringIO(newline="")
    out = csv.DictWriter(buf, fieldnames=HISTORY_FIELDS, extrasaction="ignore")
    out.writeheader()
    out.writerows(history)
    with writing(run_dir / "eval_history.csv"):
        write_text(run_dir / "eval_history.csv", buf.getvalue())
    with writing(run_dir / "eval_history.json"):
        write_json(run_dir / "eval_history.json", history)


@dataclass
class _Progress:
    """The counters of a training, saved with its state (plain values only)."""

    next_eval: int
    steps: int = 0
    epoch: int = 0
    batch: int = 0  # the next batch of the epoch, as an offset into ``order``
    order: list[int] | None = None  # the epoch's episode order, once drawn
    best_db: float = math.inf
    bad_evals: int = 0
    skipped: int = 0
    stopped_early: bool = False
    train_loss: list[float] = field(default_factory=list)
    history: list[dict[str, Any]] = field(default_factory=list)
    data_time: float = 0.0
    train_time: float = 0.0
    cpu_time: float = 0.0
    resumes: int = 0


@dataclass
class _Session:
    """What a training works on: built from the config, and from a saved state on resume."""

    config: dict[str, Any]
    run_dir: Path
    source: EpisodeSource
    module: Any
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    val: EpisodeDataset
    val_seeds: np.ndarray
    progress: _Progress
    best_state: dict[str, torch.Tensor] | None = None

    def state(self) -> dict[str, Any]:
        """Everything :func:`resume_run` needs, as tensors and plain values."""
        return {
            "format": _STATE_FORMAT,
            "module": {k: v.detach().cpu().clone() for k, v in self.module.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "best": self.best_state or {},
            "generator": self.generator.get_state(),
            "progress": asdict(self.progress),
        }


def _build(config: dict[str, Any]) -> tuple[EpisodeSource, Any, int]:
    """The episode source and the model of ``config`` (checked: nothing is written)."""
    hp = config["hyperparams"]
    try:
        source = EpisodeSource(config["env_id"], **config["env_kwargs"])
    except (TypeError, ValueError) as err:
        raise CLIError(f"env_kwargs of {config['env_id']}: {err}") from err
    module = build_model(config["algo"], PlantModel.from_problem(source.problem), hp)
    module = module.to(torch.device(config["device"]))
    n_train, B = hp["n_train_episodes"], hp["batch_size"]
    if B > n_train:
        raise HyperparameterError(
            f"batch_size must be at most n_train_episodes ({n_train}); got {B}"
        )
    n_epochs = math.ceil(hp["n_timesteps"] / (n_train * source.horizon))
    if hp["fresh_data"]:
        _training_seeds(int(config["seed"]), n_epochs - 1, n_train)  # fails now, not after hours
    return source, module, n_epochs


def _optimizer(module: Any, hp: dict[str, Any]) -> torch.optim.Optimizer:
    return torch.optim.Adam(
        module.parameters(), lr=hp["learning_rate"], weight_decay=hp["weight_decay"]
    )


def _validation(config: dict[str, Any], source: EpisodeSource) -> tuple[EpisodeDataset, Any, float]:
    t_data = time.perf_counter()
    val_seeds = config["validation_seed"] + np.arange(config["hyperparams"]["n_eval_episodes"])
    val = EpisodeDataset(source.episodes(val_seeds), device=torch.device(config["device"]))
    return val, val_seeds, time.perf_counter() - t_data


def _result(session: _Session, status: str, final: dict[str, Any] | None) -> dict[str, Any]:
    pr, module = session.progress, session.module
    result = {
        "status": status,
        "train_time_s": round(pr.train_time, 2),
        "timesteps": int(pr.steps),
        "n_timesteps": int(session.config["hyperparams"]["n_timesteps"]),
        "timesteps_unit": "training sequence steps",
        "steps_per_s": round(pr.steps / max(pr.train_time, 1e-9), 1),
        # CPU seconds of this process: on a shared machine, wall time / CPU time is the
        # share of a core the run got.
        "cpu_time_s": round(pr.cpu_time, 2),
        "steps_per_cpu_s": round(pr.steps / max(pr.cpu_time, 1e-9), 1),
        "data_time_s": round(pr.data_time, 3),
        "epochs": pr.epoch,
        "stopped_early": pr.stopped_early,
        "skipped_batches": pr.skipped,
        "resumes": pr.resumes,
        "final_validation": final,
        "best_validation_db": pr.best_db
        if math.isfinite(pr.best_db) or final is None
        else final["mse_db"],
        "validation_seeds": [int(session.val_seeds[0]), int(session.val_seeds[-1])],
        "n_parameters": int(sum(p.numel() for p in module.parameters())),
    }
    return result


def _batch_step(
    session: _Session, b: dict[str, torch.Tensor], T: int, writer: Any, bar: Any, t0: float
) -> None:
    """Train on one batch (chunked with truncated BPTT), then validate if one is due."""
    hp, pr, module = session.config["hyperparams"], session.progress, session.module
    chunk = hp["tbptt"] or T
    budget, lr0 = hp["n_timesteps"], hp["learning_rate"]
    state = None
    for k0 in range(0, T, chunk):
        sl = slice(k0, min(k0 + chunk, T))
        x_hat, state = module(b["y"][:, sl], b["u"][:, sl], b["mask"][:, sl], state)
        loss = normalised_loss(x_hat, b["x"][:, sl], b["mse_ref"][:, sl])
        done = b["y"].shape[0] * (sl.stop - sl.start)
        pr.steps += done
        bar.update(done)
        if not torch.isfinite(loss):
            # The estimate diverged (a learned gain can destabilise the error
            # dynamics): no update from this batch, the weights stay finite.
            pr.skipped += 1
            break
        if hp["lr_schedule"] == "cosine":
            lr = 0.5 * lr0 * (1 + math.cos(math.pi * min(pr.steps / budget, 1)))
            for group in session.optimizer.param_groups:
                group["lr"] = lr
        session.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clip = hp["grad_clip"] if hp["grad_clip"] > 0 else math.inf
        norm = torch.nn.utils.clip_grad_norm_(module.parameters(), clip)
        if not torch.isfinite(norm):  # an overflow in the backward pass: no update
            pr.skipped += 1
            break
        session.optimizer.step()
        state = tuple(s.detach() for s in state)
        pr.train_loss.append(float(loss.detach()))
    if pr.steps >= pr.next_eval or pr.steps >= budget:
        pr.next_eval += hp["eval_freq"]
        v = validation_summary(module, session.val)
        mean_loss = float(np.mean(pr.train_loss)) if pr.train_loss else math.inf
        loss_db = 10 * math.log10(max(mean_loss, 1e-300))
        pr.train_loss = []
        row = {"timesteps": pr.steps, "epoch": pr.epoch, "train_loss_db": loss_db, **v}
        pr.history.append(row)
        writer.add_scalar("train/loss_db", loss_db, pr.steps)
        writer.add_scalar("eval/mse_db", v["mse_db"], pr.steps)
        writer.add_scalar("time/steps_per_s", pr.steps / (time.perf_counter() - t0), pr.steps)
        bar.set_postfix_str(f"val {v['mse_db']:+.3f} dB")
        _write_history(session.run_dir, pr.history)
        if v["mse_db"] < pr.best_db:
            pr.best_db, pr.bad_evals = v["mse_db"], 0
            session.best_state = {k: t.detach().clone() for k, t in module.state_dict().items()}
            save_weights(module, session.run_dir / WEIGHTS["best"])
        else:
            pr.bad_evals += 1
            if hp["patience"] and pr.bad_evals >= hp["patience"]:
                pr.stopped_early = True


def _train(session: _Session, guard: Interrupts, *, progress: bool) -> None:
    """The epochs and batches from ``session.progress`` on, to the budget or early stop.

    Each batch is a held section of ``guard``: a signal stops training after the
    batch (and its validation), never inside it, so the saved state is that of a
    batch boundary.
    """
    config, pr = session.config, session.progress
    hp, seed = config["hyperparams"], int(config["seed"])
    algo, env_id = config["algo"], config["env_id"]
    device = torch.device(config["device"])
    n_train, T, B = hp["n_train_episodes"], session.source.horizon, hp["batch_size"]
    budget = hp["n_timesteps"]
    writer = SummaryWriter(str(session.run_dir / "tb" / f"{algo}_1"))
    bar = tqdm(
        total=budget, initial=pr.steps, desc=f"{algo} {env_id}", unit="step", disable=not progress
    )
    t0, cpu0 = time.perf_counter(), time.process_time()
    time_before, cpu_before = pr.train_time, pr.cpu_time
    dataset: EpisodeDataset | None = None
    try:
        while pr.steps < budget and not pr.stopped_early:
            if dataset is None or (hp["fresh_data"] and pr.order is None):
                t_data = time.perf_counter()
                data: EpisodeData = session.source.episodes(
                    _training_seeds(seed, pr.epoch if hp["fresh_data"] else 0, n_train)
                )
                dataset = EpisodeDataset(data, device=device)
                pr.data_time += time.perf_counter() - t_data
            if pr.order is None:
                with guard.held():
                    pr.order = torch.randperm(n_train, generator=session.generator).tolist()
                    pr.batch = 0
            order = torch.tensor(pr.order)
            while pr.batch + B <= n_train and pr.steps < budget and not pr.stopped_early:
                with guard.held():
                    _batch_step(
                        session, dataset.batch(order[pr.batch : pr.batch + B]), T, writer, bar, t0
                    )
                    pr.batch += B
                    pr.train_time = time_before + time.perf_counter() - t0
                    pr.cpu_time = cpu_before + time.process_time() - cpu0
            with guard.held():  # the epoch is over (or training is): as counted so far
                pr.epoch, pr.order, pr.batch = pr.epoch + 1, None, 0
    finally:
        pr.train_time = time_before + time.perf_counter() - t0
        pr.cpu_time = cpu_before + time.process_time() - cpu0
        bar.close()
        writer.close()


def _save_interrupted(session: _Session) -> None:
    """Weights (current as ``last``, best so far as the model), state, history, result."""
    run_dir, module = session.run_dir, session.module
    save_torch(session.state(), run_dir / STATE_FILE)
    save_weights(module, run_dir / WEIGHTS["last"])
    current = {k: t.detach().clone() for k, t in module.state_dict().items()}
    if session.best_state is not None:
        module.load_state_dict(session.best_state)
    save_weights(module, run_dir / WEIGHTS["final"])
    if session.best_state is None:
        save_weights(module, run_dir / WEIGHTS["best"])
    module.load_state_dict(current)
    _write_history(run_dir, session.progress.history)
    with writing(run_dir / "result.json"):
        write_json(run_dir / "result.json", _result(session, "interrupted", None))


def _finish(session: _Session) -> dict[str, Any]:
    """The final weights (best validation restored), the final validation, ``result.json``."""
    run_dir, module = session.run_dir, session.module
    save_weights(module, run_dir / WEIGHTS["last"])
    if session.best_state is not None:
        module.load_state_dict(session.best_state)
    save_weights(module, run_dir / WEIGHTS["final"])
    if session.best_state is None:
        save_weights(module, run_dir / WEIGHTS["best"])
    final = validation_summary(module, session.val)
    _write_history(run_dir, session.progress.history)
    result = _result(session, "complete", final)
    with writing(run_dir / "result.json"):
        write_json(run_dir / "result.json", result)
    (run_dir / STATE_FILE).unlink(missing_ok=True)
    return result


def _run(session: _Session, guard: Interrupts, *, progress: bool) -> dict[str, Any]:
    """Train, then finish; on a signal save the state and raise :class:`TrainingInterrupted`.

    A write that fails (during training, the final saves or the saves of an
    interrupt) stops the run with one :class:`RunWriteError`; ``result.json``
    then says ``failed`` if it can still be written.
    """
    budget = int(session.config["hyperparams"]["n_timesteps"])
    try:
        try:
            _train(session, guard, progress=progress)
        except KeyboardInterrupt:
            with guard.held(raise_after=False):
                _save_interrupted(session)
            raise TrainingInterrupted(session.run_dir, session.progress.steps, budget) from None
        with guard.held(raise_after=False):  # the last saves: a signal now changes nothing
            return _finish(session)
    except RunWriteError as err:
        with guard.held(raise_after=False), contextlib.suppress(OSError):
            write_json(
                session.run_dir / "result.json",
                {**_result(session, "failed", None), "error": str(err)},
            )
        raise RunWriteError(
            f"{err}; training stopped at {session.progress.steps} of {budget} steps "
            f"(the files saved before in {session.run_dir} are intact)"
        ) from None


def train_run(
    config: dict[str, Any],
    runs_root: Path | str = "runs",
    *,
    progress: bool = True,
    command: str | None = None,
    on_start: Any = None,
) -> RunResult:
    """Train the estimator of ``config`` (``resolve_run_config``) and save its run folder.

    BLAS runs on :func:`obsgym.threads.blas_threads` threads (one unless
    ``OBSGYM_BLAS_THREADS`` says otherwise), the episode generation included.
    ``on_start(run_dir)`` is called once the folder and ``config.yml`` exist.

    Raises
    ------
    TrainingInterrupted
        On SIGINT or SIGTERM, once the state is saved (:func:`resume_run` continues).
    RunWriteError
        If the run folder cannot be written (before training if it cannot take
        the training state at all; the new folder is then removed).
    """
    hp = config["hyperparams"]
    algo, env_id, seed = config["algo"], config["env_id"], int(config["seed"])
    with blas_limit(), Interrupts() as guard:
        torch.set_num_threads(int(config["torch_threads"]))
        torch.manual_seed(seed)
        source, module, _ = _build(config)
        val, val_seeds, data_time = _validation(config, source)
        run_dir = new_run_dir(Path(runs_root), env_id, algo, seed)
        with run_folder_lock(run_dir):
            config = dict(
                config,
                command=command or " ".join(sys.argv),
                versions=_versions(),
                run_dir=str(run_dir),
                dims={"n": source.n, "m": source.m, "p": source.p, "horizon": source.horizon},
                training_seeds=f"{TRAIN_SEED * (seed + 1)} + j",
            )
            generator = torch.Generator()
            generator.manual_seed(seed)
            session = _Session(
                config=config,
                run_dir=run_dir,
                source=source,
                module=module,
                optimizer=_optimizer(module, hp),
                generator=generator,
                val=val,
                val_seeds=val_seeds,
                progress=_Progress(next_eval=hp["eval_freq"], data_time=data_time),
            )
            try:
                with guard.held():
                    with writing(run_dir / "config.yml"):
                        write_yaml(run_dir / "config.yml", config)
                    probe_write(run_dir / f".{STATE_FILE}.probe", session.state())
            except RunWriteError as err:
                shutil.rmtree(run_dir, ignore_errors=True)  # nothing in it yet
                raise RunWriteError(f"{err}; nothing was trained") from None
            if on_start is not None:
                on_start(run_dir)
            result = _run(session, guard, progress=progress)
    return RunResult(run_dir=run_dir, model=session.module, config=config, result=result)


def is_supervised_run(run_dir: str | Path) -> bool:
    """Whether ``run_dir`` holds a supervised run (its ``config.yml`` names kalmannet or gru)."""
    try:
        config = safe_yaml(Path(run_dir) / "config.yml")
    except (OSError, ValueError, CLIError):
        return False
    return isinstance(config, dict) and config.get("algo") in SUPERVISED_ALGOS


def _read_interrupted(run_dir: Path, trust: bool) -> tuple[RunConfig, dict[str, Any]]:
    """The config and the saved training state of an interrupted supervised run."""
    config = read_run_config(run_dir, trust=trust)
    previous = read_result(run_dir)
    if config.algo not in SUPERVISED_ALGOS:
        raise CLIError(f"--resume: {run_dir} is not a {' or '.join(SUPERVISED_ALGOS)} run")
    status = previous.get("status", "complete")
    if status != "interrupted":
        raise CLIError(
            f"--resume must name an interrupted run; {run_dir} is {status}"
            if previous
            else f"--resume must name an interrupted run; {run_dir} has no result.json"
        )
    try:
        state = load_state(run_dir / STATE_FILE)
    except CheckpointError as err:
        raise CLIError(f"--resume: {err}") from None
    if state.get("format") != _STATE_FORMAT:
        raise CLIError(
            f"--resume: {run_dir / STATE_FILE} must be a {_STATE_FORMAT!r} state; "
            f"got {state.get('format')!r}"
        )
    return config, state


def resume_run(
    run_dir: str | Path,
    *,
    progress: bool = True,
    threads: int | None = None,
    on_start: Any = None,
    verbose: int = 0,
    trust: bool = False,
) -> RunResult:
    """Continue an interrupted supervised run in its folder from its last batch, to its budget.

    The weights, Adam's state, the batch order's random stream, the counters,
    the validation history and the best weights are restored, so the resumed run
    ends with the weights of the uninterrupted one. ``verbose`` is accepted for
    the command line's sake (the supervised trainer prints nothing more);
    ``trust`` as for :func:`train.run_config.read_run_config`.

    Raises
    ------
    CLIError
        If ``run_dir`` is not an interrupted supervised run.
    RunFolderBusyError
        If another process trains in ``run_dir``.
    """
    run_dir = Path(run_dir)
    with blas_limit(), Interrupts() as guard, run_folder_lock(run_dir):
        config, state = _read_interrupted(run_dir, trust)
        if threads is not None:
            config = dataclasses.replace(config, torch_threads=int(threads))
        torch.set_num_threads(config.torch_threads)
        source, module, _ = _build(config)
        optimizer = _optimizer(module, config["hyperparams"])
        generator = torch.Generator()
        try:
            module.load_state_dict(state["module"])
            optimizer.load_state_dict(state["optimizer"])
            generator.set_state(state["generator"])
            progress_state = _Progress(**state["progress"])
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise CLIError(
                f"--resume: {run_dir / STATE_FILE} does not fit the run: {first}"
            ) from None
        progress_state.resumes += 1
        val, val_seeds, data_time = _validation(config, source)
        progress_state.data_time += data_time
        session = _Session(
            config=config,
            run_dir=run_dir,
            source=source,
            module=module,
            optimizer=optimizer,
            generator=generator,
            val=val,
            val_seeds=val_seeds,
            progress=progress_state,
            best_state=dict(state["best"]) or None,
        )
        with guard.held():
            probe_write(run_dir / f".{STATE_FILE}.probe", session.state())
        if on_start is not None:
            on_start(run_dir)
        result = _run(session, guard, progress=progress)
    return RunResult(run_dir=run_dir, model=session.module, config=config, result=result)
