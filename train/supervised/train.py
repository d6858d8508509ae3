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
           result.json         status (complete / interrupted by Ctrl-C), wall and CPU time,
                               sequence steps per second, data time, validation
           tb/                 TensorBoard scalars

Seeds: training episodes of a run seeded ``s`` are ``reset(seed=TRAIN_SEED *
(s + 1) + j)``, ``j = 0, 1, ...`` (``j < TRAIN_SEED``); validation episodes
``VALIDATION_SEED + i`` (as the SB3 path); reports start at ``REPORT_SEED``
(10 000): the three never overlap. The seed also fixes the initial weights and
the order of the batches, and training runs on one torch thread by default, so
a run is deterministic on a given machine.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from baselines.metrics import db_summary
from obsgym.datasets import EpisodeData, EpisodeSource
from train.config import CLIError
from train.io import write_json
from train.supervised.config import HyperparameterError
from train.supervised.data import EpisodeDataset
from train.supervised.models import PlantModel, build_model
from train.supervised.runner import WEIGHTS, save_weights

__all__ = ["TRAIN_SEED", "RunResult", "normalised_loss", "train_run", "validation_summary"]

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
    """``eval_history.csv`` and ``.json`` (rewritten after every validation)."""
    with open(run_dir / "eval_history.csv", "w", newline="", encoding="utf-8") as fh:
        out = csv.DictWriter(fh, fieldnames=HISTORY_FIELDS, extrasaction="ignore")
        out.writeheader()
        out.writerows(history)
    write_json(run_dir / "eval_history.json", history)


def train_run(
    config: dict[str, Any],
    runs_root: Path | str = "runs",
    *,
    progress: bool = True,
    command: str | None = None,
) -> RunResult:
    """Train the estimator of ``config`` (``resolve_run_config``) and save its run folder."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from train.sb3.train import _versions, new_run_dir

    hp = config["hyperparams"]
    algo, env_id, seed = config["algo"], config["env_id"], int(config["seed"])
    torch.set_num_threads(int(config["torch_threads"]))
    torch.manual_seed(seed)
    device = torch.device(config["device"])
    try:
        source = EpisodeSource(env_id, **config["env_kwargs"])
    except (TypeError, ValueError) as err:
        raise CLIError(f"env_kwargs of {env_id}: {err}") from err
    plant_model = PlantModel.from_problem(source.problem)
    module = build_model(algo, plant_model, hp).to(device)
    n_train, T, B = hp["n_train_episodes"], source.horizon, hp["batch_size"]
    if B > n_train:
        raise HyperparameterError(
            f"batch_size must be at most n_train_episodes ({n_train}); got {B}"
        )
    n_epochs = math.ceil(hp["n_timesteps"] / (n_train * T))
    if hp["fresh_data"]:
        _training_seeds(seed, n_epochs - 1, n_train)  # fails now, not after hours
    t_data = time.perf_counter()
    val_seeds = config["validation_seed"] + np.arange(hp["n_eval_episodes"])
    val = EpisodeDataset(source.episodes(val_seeds), device=device)
    data_time = time.perf_counter() - t_data

    run_dir = new_run_dir(Path(runs_root), env_id, algo, seed)
    config = dict(
        config,
        command=command or " ".join(sys.argv),
        versions=_versions(),
        run_dir=str(run_dir),
        dims={"n": source.n, "m": source.m, "p": source.p, "horizon": T},
        training_seeds=f"{TRAIN_SEED * (seed + 1)} + j",
    )
    with open(run_dir / "config.yml", "w", encoding="utf-8") as fh:
        yaml.safe_dump(config, fh, sort_keys=False)
    writer = SummaryWriter(str(run_dir / "tb" / f"{algo}_1"))
    optimizer = torch.optim.Adam(
        module.parameters(), lr=hp["learning_rate"], weight_decay=hp["weight_decay"]
    )
    gen = torch.Generator()
    gen.manual_seed(seed)
    chunk = hp["tbptt"] or T
    lr0 = hp["learning_rate"]
    budget, eval_freq = hp["n_timesteps"], hp["eval_freq"]
    history: list[dict[str, Any]] = []
    best_db, best_state, bad_evals = math.inf, None, 0
    steps, next_eval, epoch = 0, eval_freq, 0
    train_loss: list[float] = []
    stopped_early = False
    skipped = 0
    bar = tqdm(total=budget, desc=f"{algo} {env_id}", unit="step", disable=not progress)
    t0, cpu0 = time.perf_counter(), time.process_time()
    train_data: EpisodeData | None = None
    interrupted = False
    try:
        while steps < budget and not stopped_early:
            if train_data is None or hp["fresh_data"]:
                t_data = time.perf_counter()
                train_data = source.episodes(_training_seeds(seed, epoch, n_train))
                dataset = EpisodeDataset(train_data, device=device)
                data_time += time.perf_counter() - t_data
            order = torch.randperm(n_train, generator=gen)
            for i in range(0, n_train - B + 1, B):
                b = dataset.batch(order[i : i + B])
                state = None
                for k0 in range(0, T, chunk):
                    sl = slice(k0, min(k0 + chunk, T))
                    x_hat, state = module(b["y"][:, sl], b["u"][:, sl], b["mask"][:, sl], state)
                    loss = normalised_loss(x_hat, b["x"][:, sl], b["mse_ref"][:, sl])
                    done = B * (sl.stop - sl.start)
                    steps += done
                    bar.update(done)
                    if not torch.isfinite(loss):
                        # The estimate diverged (a learned gain can destabilise the error
                        # dynamics): no update from this batch, the weights stay finite.
                        skipped += 1
                        break
                    if hp["lr_schedule"] == "cosine":
                        lr = 0.5 * lr0 * (1 + math.cos(math.pi * min(steps / budget, 1)))
                        for group in optimizer.param_groups:
                            group["lr"] = lr
                    optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    clip = hp["grad_clip"] if hp["grad_clip"] > 0 else math.inf
                    norm = torch.nn.utils.clip_grad_norm_(module.parameters(), clip)
                    if not torch.isfinite(norm):  # an overflow in the backward pass: no update
                        skipped += 1
                        break
                    optimizer.step()
                    state = tuple(s.detach() for s in state)
                    train_loss.append(float(loss.detach()))
                if steps >= next_eval or steps >= budget:
                    next_eval += eval_freq
                    v = validation_summary(module, val)
                    mean_loss = float(np.mean(train_loss)) if train_loss else math.inf
                    loss_db = 10 * math.log10(max(mean_loss, 1e-300))
                    train_loss = []
                    row = {"timesteps": steps, "epoch": epoch, "train_loss_db": loss_db, **v}
                    history.append(row)
                    writer.add_scalar("train/loss_db", loss_db, steps)
                    writer.add_scalar("eval/mse_db", v["mse_db"], steps)
                    writer.add_scalar("time/steps_per_s", steps / (time.perf_counter() - t0), steps)
                    bar.set_postfix_str(f"val {v['mse_db']:+.3f} dB")
                    _write_history(run_dir, history)
                    if v["mse_db"] < best_db:
                        best_db, bad_evals = v["mse_db"], 0
                        best_state = {k: t.detach().clone() for k, t in module.state_dict().items()}
                        save_weights(module, run_dir / WEIGHTS["best"])
                    else:
                        bad_evals += 1
                        if hp["patience"] and bad_evals >= hp["patience"]:
                            stopped_early = True
                            break
                if steps >= budget:
                    break
            epoch += 1
    except KeyboardInterrupt:  # Ctrl-C: keep what was trained, say so in result.json
        interrupted = True
    train_time = time.perf_counter() - t0
    cpu_time = time.process_time() - cpu0
    bar.close()
    writer.close()
    save_weights(module, run_dir / WEIGHTS["last"])
    if best_state is not None:
        module.load_state_dict(best_state)
    save_weights(module, run_dir / WEIGHTS["final"])
    if best_state is None:
        save_weights(module, run_dir / WEIGHTS["best"])
    final = validation_summary(module, val)
    _write_history(run_dir, history)
    result = {
        "status": "interrupted" if interrupted else "complete",
        "train_time_s": round(train_time, 2),
        "timesteps": int(steps),
        "timesteps_unit": "training sequence steps",
        "steps_per_s": round(steps / max(train_time, 1e-9), 1),
        # CPU seconds of this process: on a shared machine, wall time / CPU time is the
        # share of a core the run got.
        "cpu_time_s": round(cpu_time, 2),
        "steps_per_cpu_s": round(steps / max(cpu_time, 1e-9), 1),
        "data_time_s": round(data_time, 3),
        "epochs": epoch,
        "stopped_early": stopped_early,
        "skipped_batches": skipped,
        "final_validation": final,
        "best_validation_db": best_db if math.isfinite(best_db) else final["mse_db"],
        "validation_seeds": [int(val_seeds[0]), int(val_seeds[-1])],
        "n_parameters": int(sum(p.numel() for p in module.parameters())),
    }
    write_json(run_dir / "result.json", result)
    return RunResult(run_dir=run_dir, model=module, config=config, result=result)
