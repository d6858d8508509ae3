"""``obsgym train``: an SB3 agent (PPO, SAC, TD3, RecurrentPPO) or a supervised filter.

SB3 runs go through :func:`train.sb3.train.train_run`, KalmanNet and the GRU filter through
:func:`train.supervised.train.train_run`; both need the ``train`` extra.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from train.assignments import parse_assignments
from train.commands.extras import CommandInterrupted, require_extra
from train.commands.options import (
    DEFAULT_ENV,
    TRUST_CODE_HELP,
    CLIError,
    add_progress_option,
    integer_arg,
)
from train.config import ALGOS
from train.io import check_writable_dir
from train.runs.config import CHECKPOINT_EVERY_S, RunConfig, resolve_run_config
from train.runs.hyperparams import SUPERVISED_ALGOS
from train.runs.records import run_algo

__all__ = ["NAME", "add_parser", "run"]

NAME = "train"

#: The flags (their ``dest``) that a resumed run takes from its own config.yml instead.
_NEW_RUN_FLAGS = (
    "algo", "env", "timesteps", "seed", "hyperparams", "env_kwargs", "hyperparams_file", "runs_dir"
)


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="train an SB3 agent on an id",
        description="Train PPO, SAC, TD3, RecurrentPPO (SB3) or KalmanNet, a GRU filter "
        "(supervised) with the shipped hyperparameters "
        "(train/hyperparams/<algo>.yml, keyed by env id) and save the run under "
        "<runs-dir>/<env>/<algo>_<seed>_<timestamp>/.",
    )
    p.add_argument(
        "--algo", choices=ALGOS + SUPERVISED_ALGOS,
        help="algorithm (default: ppo); kalmannet and gru are trained by backpropagation "
        "on the id's episodes (train/supervised/)",
    )  # fmt: skip
    p.add_argument("--env", help=f"env id (default: {DEFAULT_ENV})")
    p.add_argument(
        "--timesteps", type=integer_arg(1),
        help="training budget, e.g. 20000 or 2e4 (default: the YAML's n_timesteps): env steps "
        "for the SB3 algorithms, training sequence steps for kalmannet and gru (every episode "
        "step through a forward and backward pass: a batch of B episodes of T steps is B*T)",
    )  # fmt: skip
    p.add_argument(
        "--seed", type=integer_arg(0),
        help="seed of the agent and the training episodes (default: 0)",
    )  # fmt: skip
    p.add_argument(
        "--resume", metavar="RUN",
        help="continue an unfinished run folder (interrupted, failed or killed) from its "
        "last checkpoint to its budget, with its own config.yml",
    )  # fmt: skip
    p.add_argument(
        "--checkpoint-every", type=float, metavar="SECONDS",
        help="wall-clock seconds between two checkpoints of the training state "
        f"(train_state.pt; default: {CHECKPOINT_EVERY_S:g}; 0: at every rollout or batch)",
    )  # fmt: skip
    p.add_argument(
        "--hyperparams", nargs="+", metavar="KEY=VALUE",
        help="override hyperparameters (YAML values; dotted keys nest: "
        "policy_kwargs.log_std_init=-1)",
    )  # fmt: skip
    p.add_argument(
        "--env-kwargs", nargs="+", metavar="KEY=VALUE",
        help="override env keyword arguments (e.g. history=8 residual=true)",
    )  # fmt: skip
    p.add_argument("--hyperparams-file", help="a YAML file instead of the shipped one")
    p.add_argument("--runs-dir", help="where runs are saved (default: runs)")
    p.add_argument("--threads", type=integer_arg(1), help="torch threads (default: 1)")
    p.add_argument(
        "--device", choices=("auto", "cpu", "cuda"), default="auto",
        help="kalmannet, gru: auto uses a GPU when torch sees one (default: auto)",
    )  # fmt: skip
    p.add_argument(
        "--validate-distributions", action="store_true",
        help="keep torch's argument checks of the policy's distributions (off by default: "
        "slower, and NaN actions are rejected by the envs anyway)",
    )  # fmt: skip
    p.add_argument("--trust-code", action="store_true", help=TRUST_CODE_HELP)
    add_progress_option(p)
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (default: 0)")
    return p


def run(args: argparse.Namespace) -> int:
    require_extra(NAME, "train")
    from train.runs.interrupts import TrainingInterrupted

    if args.checkpoint_every is not None and not args.checkpoint_every >= 0:
        raise CLIError(f"--checkpoint-every must be >= 0 seconds; got {args.checkpoint_every}")

    try:
        return _run(args)
    except TrainingInterrupted as err:  # its state is saved: say where, and how to go on
        raise CommandInterrupted(str(err)) from None


def _run(args: argparse.Namespace) -> int:
    if args.resume:
        return _resume(args)
    args.algo, args.env = args.algo or "ppo", args.env or DEFAULT_ENV
    args.seed = 0 if args.seed is None else args.seed
    args.threads = 1 if args.threads is None else args.threads
    args.runs_dir = args.runs_dir or "runs"
    check_writable_dir(args.runs_dir, "--runs-dir")
    supervised = args.algo in SUPERVISED_ALGOS
    if not supervised and args.device != "auto":
        raise CLIError(f"--device applies to {', '.join(SUPERVISED_ALGOS)}; got {args.algo}")
    config = resolve_run_config(
        args.algo, args.env, timesteps=args.timesteps, seed=args.seed,
        hyperparams=parse_assignments(args.hyperparams, "--hyperparams"),
        env_kwargs=parse_assignments(args.env_kwargs, "--env-kwargs"),
        hyperparams_file=Path(args.hyperparams_file) if args.hyperparams_file else None,
        threads=args.threads, device=args.device,
        validate_distributions=args.validate_distributions,
        checkpoint_every=(
            CHECKPOINT_EVERY_S if args.checkpoint_every is None else args.checkpoint_every
        ),
        trust=args.trust_code,
    )  # fmt: skip
    options: dict[str, Any] = {
        "progress": not args.no_progress, "command": "obsgym " + " ".join(args.argv),
        "on_start": lambda run_dir: _announce(config, run_dir),
    }  # fmt: skip
    if supervised:
        from train.supervised.train import train_run as train_supervised  # the train extra

        run_ = train_supervised(config, args.runs_dir, **options)
    else:
        from train.sb3.train import train_run  # the train extra (torch, SB3)

        run_ = train_run(config, args.runs_dir, verbose=args.verbose, **options)
    _done(run_.result, run_.run_dir)
    return 0


def _announce(config: RunConfig, run_dir: Path) -> None:
    """What is trained, with what, where: after every check, just before training."""
    what, where = f"{config.n_timesteps} steps", ""
    if config.supervised:
        what, where = f"{config.n_timesteps} training sequence steps", f", device {config.device}"
    print(
        f"training {config.algo} on {config.env_id} for {what} (hyperparameters: "
        f"{Path(config.hyperparams_file or '').name} [{config.hyperparams_key}], seed "
        f"{config.seed}{where}, {config.torch_threads} torch thread(s)); run folder {run_dir}",
        flush=True,
    )


def _resume(args: argparse.Namespace) -> int:
    given = [f"--{f.replace('_', '-')}" for f in _NEW_RUN_FLAGS if getattr(args, f) is not None]
    if given:
        raise CLIError(
            f"--resume continues a run with its own config.yml; {', '.join(given)} "
            "cannot be combined with it"
        )
    check_writable_dir(args.resume, "--resume")

    def resumed(run_dir: Path) -> None:
        print(f"resuming the run in {run_dir}", flush=True)

    options: dict[str, Any] = {
        "progress": not args.no_progress, "threads": args.threads,
        "checkpoint_every": args.checkpoint_every, "on_start": resumed, "trust": args.trust_code,
    }  # fmt: skip
    if run_algo(args.resume) in SUPERVISED_ALGOS:
        from train.supervised.train import resume_run as resume_supervised  # the train extra

        run_ = resume_supervised(args.resume, **options)
    else:
        from train.sb3.train import resume_run  # the train extra (torch, SB3)

        run_ = resume_run(args.resume, verbose=args.verbose, **options)
    _done(run_.result, run_.run_dir)
    return 0


def _done(result: dict[str, Any], run_dir: Path) -> None:
    final = result["final_validation"]
    rate = "steps/s"
    if "data_time_s" in result:  # supervised
        early = ", stopped early" if result["stopped_early"] else ""
        rate = f"sequence steps/s, data {result['data_time_s']:.2f} s{early}"
    print(
        f"done in {result['train_time_s']:.1f} s ({result['steps_per_s']:.0f} {rate}); "
        f"validation MSE {final['mse_db']:+.3f} dB "
        f"[{final['ci_low_db']:+.3f}, {final['ci_high_db']:+.3f}] "
        f"vs mse_ref over {final['n_episodes']} episodes"
    )
    print(f"run saved in {run_dir}")
