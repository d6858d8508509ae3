"""``obsgym train --algo kalmannet|gru``: supervised training on an id's episodes.

:func:`train.runs.config.resolve_run_config` validates everything (no folder yet);
:class:`SupervisedTrainer` builds the episode source (:mod:`obsgym.datasets`), the model
(:mod:`train.supervised.models`) and the validation episodes, and trains with Adam on the env's
reward: the loss of a batch is ``mean_{i, k} ||x[k] - x_hat[k|k]||^2 / mse_ref[k]`` (minus the
env's mean reward), with full or truncated BPTT. Every ``eval_freq`` sequence steps it scores
the validation episodes in the report's metric (``10 log10`` of the mean per-episode ratio
``sum_k ||e||^2 / sum_k mse_ref``), keeps the best weights and stops after ``patience``
validations without improvement.

The run folder is the lifecycle's (:mod:`train.runs.lifecycle`), with ``model.pt`` the
state_dict of the best validation weights (restored at the end; also ``best_model.pt``) and
``last_model.pt`` the weights of the last step. A boundary is the end of a batch: the training
state there (``train_state.pt``) holds the weights, Adam's state, the best weights, the batch
order's random stream, the counters and the history, so a resumed run ends with the weights of
the uninterrupted one.

Seeds: training episodes of a run seeded ``s`` are ``reset(seed=TRAIN_SEED * (s + 1) + j)``, ``j
= 0, 1, ...`` (``j < TRAIN_SEED``); validation episodes ``VALIDATION_SEED + i`` (as the SB3
path); reports start at ``REPORT_SEED`` (10 000): the three never overlap. The seed also fixes
the initial weights and the order of the batches, and training runs on one torch thread by
default, so a run is deterministic on a machine.
"""

from __future__ import annotations

import copy
import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from baselines.metrics import db_summary
from obsgym.datasets import EpisodeData, EpisodeSource
from train.errors import ConfigError, RunFolderError
from train.runs import lifecycle
from train.runs.checkpoint import STATE_FILE, random_state, set_random_state
from train.runs.config import RunConfig
from train.runs.hyperparams import SUPERVISED_ALGOS
from train.runs.lifecycle import RunResult
from train.runs.records import write_history
from train.supervised.data import EpisodeDataset
from train.supervised.models import PlantModel, build_model
from train.supervised.runner import WEIGHTS, save_weights

__all__ = [
    "STATE_FILE", "TRAIN_SEED", "SupervisedTrainer", "normalised_loss", "resume_run",
    "train_run", "validation_summary",
]  # fmt: skip

#: Training episode seeds of a run seeded ``s``: ``TRAIN_SEED * (s + 1) + j``, ``j < TRAIN_SEED``.
TRAIN_SEED = 1_000_000

HISTORY_FIELDS = ("timesteps", "epoch", "train_loss_db", "mse_db", "ci_low_db", "ci_high_db")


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
        raise ConfigError(
            f"training episodes must stay below {TRAIN_SEED} per run seed; got epoch {epoch} "
            f"of {n} episodes (fewer epochs: lower n_timesteps or set fresh_data: false)"
        )
    return TRAIN_SEED * (seed + 1) + start + np.arange(n, dtype=np.int64)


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


def _build(config: RunConfig) -> tuple[EpisodeSource, Any]:
    """The episode source and the model of ``config`` (checked: nothing is written)."""
    hp = config.hyperparams
    try:
        source = EpisodeSource(config.env_id, **config.env_kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env_kwargs of {config.env_id}: {err}") from err
    module = build_model(config.algo, PlantModel.from_problem(source.problem), hp)
    module = module.to(torch.device(config.device or "cpu"))
    n_train, B = hp["n_train_episodes"], hp["batch_size"]
    if B > n_train:
        raise ConfigError(f"batch_size must be at most n_train_episodes ({n_train}); got {B}")
    if hp["fresh_data"]:  # the last epoch's seeds: fails now, not after hours
        n_epochs = math.ceil(hp["n_timesteps"] / (n_train * source.horizon))
        _training_seeds(config.seed, n_epochs - 1, n_train)
    return source, module


def _batch_step(
    job: SupervisedTrainer, b: dict[str, torch.Tensor], T: int, writer: Any, bar: Any, t0: float
) -> None:
    """Train on one batch (chunked with truncated BPTT), then validate if one is due."""
    hp, pr, module = job.config.hyperparams, job.progress, job.module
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
            for group in job.optimizer.param_groups:
                group["lr"] = lr
        job.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clip = hp["grad_clip"] if hp["grad_clip"] > 0 else math.inf
        norm = torch.nn.utils.clip_grad_norm_(module.parameters(), clip)
        if not torch.isfinite(norm):  # an overflow in the backward pass: no update
            pr.skipped += 1
            break
        job.optimizer.step()
        state = tuple(s.detach() for s in state)
        pr.train_loss.append(float(loss.detach()))
    if pr.steps >= pr.next_eval or pr.steps >= budget:
        pr.next_eval += hp["eval_freq"]
        v = validation_summary(module, job.val)
        mean_loss = float(np.mean(pr.train_loss)) if pr.train_loss else math.inf
        loss_db = 10 * math.log10(max(mean_loss, 1e-300))
        pr.train_loss = []
        row = {"timesteps": pr.steps, "epoch": pr.epoch, "train_loss_db": loss_db, **v}
        pr.history.append(row)
        writer.add_scalar("train/loss_db", loss_db, pr.steps)
        writer.add_scalar("eval/mse_db", v["mse_db"], pr.steps)
        writer.add_scalar("time/steps_per_s", pr.steps / (time.perf_counter() - t0), pr.steps)
        bar.set_postfix_str(f"val {v['mse_db']:+.3f} dB")
        write_history(job.run_dir, pr.history, HISTORY_FIELDS)
        if v["mse_db"] < pr.best_db:
            pr.best_db, pr.bad_evals = v["mse_db"], 0
            job.best_state = {k: t.detach().clone() for k, t in module.state_dict().items()}
            save_weights(module, job.run_dir / WEIGHTS["best"])
        else:
            pr.bad_evals += 1
            if hp["patience"] and pr.bad_evals >= hp["patience"]:
                pr.stopped_early = True


class SupervisedTrainer:
    """KalmanNet or the GRU filter on an id's episodes (a :class:`train.runs.lifecycle.Trainer`).

    Parameters
    ----------
    config : RunConfig
    progress : bool
        Show a progress bar.
    """

    state_format = "obsgym-supervised-state/2"

    def __init__(self, config: RunConfig, *, progress: bool = True) -> None:
        self.config, self.show_progress = config, progress
        torch.manual_seed(config.seed)
        self.source, self.module = _build(config)
        t_data = time.perf_counter()
        self.val_seeds = config.validation_seed + np.arange(config.hyperparams["n_eval_episodes"])
        self.val = EpisodeDataset(
            self.source.episodes(self.val_seeds), device=torch.device(config.device or "cpu")
        )
        data_time = time.perf_counter() - t_data
        self.optimizer = torch.optim.Adam(
            self.module.parameters(),
            lr=config.hyperparams["learning_rate"],
            weight_decay=config.hyperparams["weight_decay"],
        )
        self.generator = torch.Generator()
        self.generator.manual_seed(config.seed)
        self.progress = _Progress(next_eval=config.hyperparams["eval_freq"], data_time=data_time)
        self.best_state: dict[str, torch.Tensor] | None = None
        self.final: Any = None  # the module with the best weights, once evaluated
        self.run_dir = Path()

    @property
    def model(self) -> Any:
        return self.final if self.final is not None else self.module

    @property
    def timesteps(self) -> int:
        return int(self.progress.steps)

    def facts(self) -> dict[str, Any]:
        s = self.source
        return {
            "dims": {"n": s.n, "m": s.m, "p": s.p, "horizon": s.horizon},
            "training_seeds": f"{TRAIN_SEED * (self.config.seed + 1)} + j",
        }

    def state_bytes(self) -> int:
        """The weights four times (current, best, Adam's two moments) and the history."""
        params = sum(p.numel() * p.element_size() for p in self.module.parameters())
        n_evals = self.config.n_timesteps // self.config.hyperparams["eval_freq"] + 2
        return 4 * params + 512 * n_evals + (1 << 16)

    def open(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        if self.progress.history:
            write_history(run_dir, self.progress.history, HISTORY_FIELDS)

    def state(self) -> dict[str, Any]:
        return {
            "format": self.state_format,
            "module": {k: v.detach().cpu().clone() for k, v in self.module.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "best": self.best_state or {},
            "generator": self.generator.get_state(),
            "progress": asdict(self.progress),
            "random": random_state(),
        }

    def restore(self, state: dict[str, Any], path: Path) -> None:
        try:
            self.module.load_state_dict(state["module"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.generator.set_state(state["generator"])
            data_time = self.progress.data_time
            self.progress = _Progress(**state["progress"])
        except (KeyError, TypeError, ValueError, RuntimeError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise RunFolderError(f"{path} does not fit the run: {first}") from None
        self.progress.resumes += 1
        self.progress.data_time += data_time
        self.best_state = dict(state["best"]) or None
        set_random_state(state["random"], path)

    def learn(self, boundary: Callable[[], None]) -> None:
        """The epochs and batches from ``self.progress`` on, to the budget or early stop."""
        config, pr = self.config, self.progress
        hp, seed = config.hyperparams, config.seed
        device = torch.device(config.device or "cpu")
        n_train, T, B = hp["n_train_episodes"], self.source.horizon, hp["batch_size"]
        budget = hp["n_timesteps"]
        writer = SummaryWriter(str(self.run_dir / "tb" / f"{config.algo}_1"))
        bar = tqdm(
            total=budget,
            initial=pr.steps,
            desc=f"{config.algo} {config.env_id}",
            unit="step",
            disable=not self.show_progress,
        )
        t0, cpu0 = time.perf_counter(), time.process_time()
        time_before, cpu_before = pr.train_time, pr.cpu_time

        def clock() -> None:
            pr.train_time = time_before + time.perf_counter() - t0
            pr.cpu_time = cpu_before + time.process_time() - cpu0

        dataset: EpisodeDataset | None = None
        try:
            while pr.steps < budget and not pr.stopped_early:
                if dataset is None or (hp["fresh_data"] and pr.order is None):
                    t_data = time.perf_counter()
                    data: EpisodeData = self.source.episodes(
                        _training_seeds(seed, pr.epoch if hp["fresh_data"] else 0, n_train)
                    )
                    dataset = EpisodeDataset(data, device=device)
                    pr.data_time += time.perf_counter() - t_data
                if pr.order is None:
                    pr.order = torch.randperm(n_train, generator=self.generator).tolist()
                    pr.batch = 0
                order = torch.tensor(pr.order)
                while pr.batch + B <= n_train and pr.steps < budget and not pr.stopped_early:
                    _batch_step(
                        self, dataset.batch(order[pr.batch : pr.batch + B]), T, writer, bar, t0
                    )
                    pr.batch += B
                    clock()
                    boundary()
                pr.epoch, pr.order, pr.batch = pr.epoch + 1, None, 0  # as counted so far
                boundary()
        finally:
            clock()
            bar.close()
            writer.close()

    def save_agent(self) -> None:
        """``last_model.pt`` (the current weights), ``model.pt`` and ``best_model.pt`` (best)."""
        save_weights(self.module, self.run_dir / WEIGHTS["last"])
        best = self._best_module()
        save_weights(best, self.run_dir / WEIGHTS["final"])
        if self.best_state is None:
            save_weights(best, self.run_dir / WEIGHTS["best"])
        write_history(self.run_dir, self.progress.history, HISTORY_FIELDS)

    def _best_module(self) -> Any:
        if self.best_state is None:
            return self.module
        best = copy.deepcopy(self.module)
        best.load_state_dict(self.best_state)
        return best

    def evaluate(self) -> dict[str, Any]:
        self.final = self._best_module()
        return validation_summary(self.final, self.val)

    def result(self, status: str, final: dict[str, Any] | None) -> dict[str, Any]:
        pr = self.progress
        return {
            "status": status,
            "train_time_s": round(pr.train_time, 2),
            "timesteps": int(pr.steps),
            "n_timesteps": int(self.config.hyperparams["n_timesteps"]),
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
            "validation_seeds": [int(self.val_seeds[0]), int(self.val_seeds[-1])],
            "n_parameters": int(sum(p.numel() for p in self.module.parameters())),
        }

    def close(self) -> None:
        pass


def train_run(
    config: RunConfig,
    runs_root: Path | str = "runs",
    *,
    progress: bool = True,
    command: str | None = None,
    on_start: Callable[[Path], None] | None = None,
) -> RunResult:
    """Train the estimator of ``config`` and save its run folder (the lifecycle's ``train_run``).

    Raises
    ------
    TrainingInterrupted
        On SIGINT or SIGTERM, after the batch in progress, once the state is saved.
    RunWriteError
        If the run folder cannot be written.
    """
    build = functools.partial(SupervisedTrainer, progress=progress)
    return lifecycle.train_run(build, config, runs_root, command=command, on_start=on_start)


def resume_run(
    run_dir: str | Path,
    *,
    progress: bool = True,
    threads: int | None = None,
    checkpoint_every: float | None = None,
    on_start: Callable[[Path], None] | None = None,
    trust: bool = False,
) -> RunResult:
    """Continue a supervised run from its training state (:func:`train.runs.lifecycle.resume_run`).

    The weights, Adam's state, the batch order's random stream, the counters, the validation
    history and the best weights are restored, so the resumed run ends with the weights of the
    uninterrupted one.

    Raises
    ------
    RunFolderError
        If ``run_dir`` is not an unfinished supervised run.
    RunFolderBusyError
        If another process trains in ``run_dir``.
    """
    build = functools.partial(SupervisedTrainer, progress=progress)
    return lifecycle.resume_run(
        build, run_dir, algos=SUPERVISED_ALGOS, threads=threads,
        checkpoint_every=checkpoint_every, on_start=on_start, trust=trust,
    )  # fmt: skip
