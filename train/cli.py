"""The ``obsgym`` command: ``list``, ``train``, ``evaluate``, ``report``, ``sweep``,
``leaderboard``, ``bench``.

Run ``obsgym <command> --help`` (or ``python -m train.cli <command> --help``)
for the options of each. Errors the user can fix (an unknown env id, a bad
``key=value``, a missing run folder) print one line and exit with status 2;
they never show a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from train.config import ALGOS, CLIError
from train.supervised.config import SUPERVISED_ALGOS  # trained by backpropagation, not SB3

__all__ = ["build_parser", "main"]

DEFAULT_ENV = "obsgym/LTIGain-v0"


# ----------------------------------------------------------------------------- list
def cmd_list(args: argparse.Namespace) -> int:
    from obsgym.registration import ENV_SPECS

    header = ("id", "plant", "sensing", "noise", "action", "reference")
    rows = [(s.id, s.plant, s.sensing, s.noise, s.kind, s.reference) for s in ENV_SPECS]
    if args.markdown:
        print("| " + " | ".join(header) + " |")
        print("| " + " | ".join("---" for _ in header) + " |")
        for row in rows:
            print("| " + " | ".join([f"`{row[0]}`", *row[1:]]) + " |")
        return 0
    widths = [max(len(str(r[i])) for r in (header, *rows)) for i in range(len(header))]
    for row in (header, tuple("-" * w for w in widths), *rows):
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip())
    return 0


# ---------------------------------------------------------------------------- train
def cmd_train(args: argparse.Namespace) -> int:
    from train.config import parse_assignments
    from train.io import check_writable_dir
    from train.run_config import resolve_run_config
    from train.sb3.train import resume_run, train_run

    if args.resume:
        given = [
            flag
            for flag, value in (
                ("--algo", args.algo),
                ("--env", args.env),
                ("--timesteps", args.timesteps),
                ("--seed", args.seed),
                ("--hyperparams", args.hyperparams),
                ("--env-kwargs", args.env_kwargs),
                ("--hyperparams-file", args.hyperparams_file),
                ("--runs-dir", args.runs_dir),
            )
            if value is not None
        ]
        if given:
            raise CLIError(
                f"--resume continues a run with its own config.yml; {', '.join(given)} "
                "cannot be combined with it"
            )
        check_writable_dir(args.resume, "--resume")

        def resumed(run_dir: Path) -> None:
            print(f"resuming the run in {run_dir}", flush=True)

        run = resume_run(
            args.resume,
            progress=not args.no_progress,
            verbose=args.verbose,
            threads=args.threads,
            on_start=resumed,
            trust=args.trust_code,
        )
    else:
        args.algo, args.env = args.algo or "ppo", args.env or DEFAULT_ENV
        args.seed = 0 if args.seed is None else args.seed
        args.threads = 1 if args.threads is None else args.threads
        args.runs_dir = args.runs_dir or "runs"
        check_writable_dir(args.runs_dir, "--runs-dir")
        if args.algo in SUPERVISED_ALGOS:
            return cmd_train_supervised(args)
        if args.device != "auto":
            raise CLIError(f"--device applies to {', '.join(SUPERVISED_ALGOS)}; got {args.algo}")
        config = resolve_run_config(
            args.algo,
            args.env,
            timesteps=args.timesteps,
            seed=args.seed,
            hyperparams=parse_assignments(args.hyperparams, "--hyperparams"),
            env_kwargs=parse_assignments(args.env_kwargs, "--env-kwargs"),
            hyperparams_file=Path(args.hyperparams_file) if args.hyperparams_file else None,
            threads=args.threads,
            validate_distributions=args.validate_distributions,
            trust=args.trust_code,
        )

        def announce(run_dir: Path) -> None:  # after every check, just before training
            print(
                f"training {config['algo']} on {config['env_id']} for {config['n_timesteps']} "
                f"steps (hyperparameters: {Path(config['hyperparams_file']).name} "
                f"[{config['hyperparams_key']}], seed {config['seed']}, "
                f"{config['torch_threads']} torch thread(s)); run folder {run_dir}",
                flush=True,
            )

        run = train_run(
            config,
            args.runs_dir,
            progress=not args.no_progress,
            verbose=args.verbose,
            command="obsgym " + " ".join(args.argv),
            on_start=announce,
        )
    final = run.result["final_validation"]
    print(
        f"done in {run.result['train_time_s']:.1f} s ({run.result['steps_per_s']:.0f} steps/s); "
        f"validation MSE {final['mse_db']:+.3f} dB "
        f"[{final['ci_low_db']:+.3f}, {final['ci_high_db']:+.3f}] "
        f"vs mse_ref over {final['n_episodes']} episodes"
    )
    print(f"run saved in {run.run_dir}")
    return 0


# ------------------------------------------------- train (supervised: kalmannet, gru)
def cmd_train_supervised(args: argparse.Namespace) -> int:
    """``obsgym train --algo kalmannet|gru``: :mod:`train.supervised.train`."""
    from train.config import parse_assignments
    from train.io import check_writable_dir
    from train.run_config import resolve_run_config
    from train.supervised.train import train_run

    check_writable_dir(args.runs_dir or "runs", "--runs-dir")
    config = resolve_run_config(
        args.algo,
        args.env or DEFAULT_ENV,
        timesteps=args.timesteps,
        seed=0 if args.seed is None else args.seed,
        hyperparams=parse_assignments(args.hyperparams, "--hyperparams"),
        env_kwargs=parse_assignments(args.env_kwargs, "--env-kwargs"),
        hyperparams_file=Path(args.hyperparams_file) if args.hyperparams_file else None,
        threads=1 if args.threads is None else args.threads,
        device=args.device,
        trust=args.trust_code,
    )
    print(
        f"training {config['algo']} on {config['env_id']} for {config['n_timesteps']} training "
        f"sequence steps (hyperparameters: {Path(config['hyperparams_file']).name} "
        f"[{config['hyperparams_key']}], seed {config['seed']}, device {config['device']}, "
        f"{config['torch_threads']} torch thread(s))"
    )
    run = train_run(
        config,
        args.runs_dir or "runs",
        progress=not args.no_progress,
        command="obsgym " + " ".join(args.argv),
    )
    final, res = run.result["final_validation"], run.result
    print(
        f"done in {res['train_time_s']:.1f} s ({res['steps_per_s']:.0f} sequence steps/s, "
        f"data {res['data_time_s']:.2f} s{', stopped early' if res['stopped_early'] else ''}); "
        f"validation MSE {final['mse_db']:+.3f} dB "
        f"[{final['ci_low_db']:+.3f}, {final['ci_high_db']:+.3f}] "
        f"vs mse_ref over {final['n_episodes']} episodes"
    )
    print(f"run saved in {run.run_dir}")
    return 0


# ------------------------------------------------------------------------- evaluate
def _print_summary(
    label: str, env_id: str, s: dict[str, Any], seeds: tuple[int, int], extra: str = ""
) -> None:
    ci = f"[{s['ci_low_db']:+.3f}, {s['ci_high_db']:+.3f}]"
    div = f", {s['diverged']} diverged" if s["diverged"] else ""
    print(
        f"{label:<28s} {env_id}: MSE {s['mse_db']:+.3f} dB vs mse_ref, 95% CI {ci} "
        f"({s['n_episodes']} episodes, seeds {seeds[0]}..{seeds[1]}{div}){extra}"
    )


def cmd_evaluate(args: argparse.Namespace) -> int:
    from train.config import resolve_env_id
    from train.evaluation.evaluate import (
        baseline_by_name,
        baseline_specs,
        evaluate_baseline,
        evaluate_run,
        load_run,
    )
    from train.evaluation.rollout import summarize
    from train.io import check_writable_file, write_json

    if args.json:
        check_writable_file(args.json, "--json")
    seeds = (args.seed, args.seed + args.episodes - 1)
    results: list[dict[str, Any]] = []
    if args.model:
        run = load_run(
            args.model, args.checkpoint, trust_pickle=args.trust_pickle, trust=args.trust_code
        )
        env_id = resolve_env_id(args.env) if args.env else run.env_id
        run.check()  # weights and arrays only; a bad file fails here, before any episode
        r = evaluate_run(run, args.episodes, args.seed, env_id)
        s = summarize(r)
        _print_summary(run.label, env_id, s, seeds)
        results.append({"estimator": run.label, "env_id": env_id, **s})
    else:
        env_id = resolve_env_id(args.env or DEFAULT_ENV)
        if args.baseline == "all":
            _, specs = baseline_specs(env_id)
        else:
            spec = baseline_by_name(env_id, args.baseline)
            specs = {spec.name: spec}
        for name, spec in specs.items():
            b = evaluate_baseline(spec, env_id, args.episodes, args.seed)
            s = summarize(b.rollout)
            note = f"; scored on {b.scored_on}" if b.scored_on != env_id else ""
            _print_summary(name, env_id, s, seeds, f"; design {b.design_time:.3f} s{note}")
            results.append(
                {
                    "estimator": name,
                    "env_id": env_id,
                    "scored_on": b.scored_on,
                    "design_time_s": b.design_time,
                    **s,
                }
            )
    if args.json:
        write_json(Path(args.json), results)
    return 0


# --------------------------------------------------------------------------- report
def cmd_report(args: argparse.Namespace) -> int:
    from train.evaluation.report import NoRunReportedError, quick_report, run_report
    from train.io import check_writable_dir

    out = args.out or ("reports/quick" if args.quick else "reports/latest")
    check_writable_dir(out, "--out")
    try:
        return _report(args, Path(out), quick_report, run_report)
    except NoRunReportedError as err:
        _report_error("report", str(err))
        return 1


def _report(args: argparse.Namespace, out: Path, quick_report: Any, run_report: Any) -> int:
    if args.quick:
        path = quick_report(
            out_dir=out,
            n_episodes=args.episodes,
            seed=args.seed,
            timesteps=args.timesteps,
            progress=not args.no_progress,
        )
    else:
        path = run_report(
            env_ids=args.env,
            runs_dir=Path(args.runs_dir),
            models=args.model,
            out_dir=out,
            n_episodes=args.episodes or 500,
            seed=args.seed,
            checkpoint=args.checkpoint,
            progress=not args.no_progress,
            trust_pickle=args.trust_pickle,
            trust=args.trust_code,
        )
    print(f"report written to {path}")
    return 0


# ---------------------------------------------------------------------------- sweep
def cmd_sweep(args: argparse.Namespace) -> int:
    from train.sweep.command import run

    return run(args)


# ---------------------------------------------------------------------- leaderboard
def add_leaderboard_parser(sub: Any) -> None:
    """``obsgym leaderboard``: its options."""
    from train.config import REPORT_SEED

    p = sub.add_parser(
        "leaderboard",
        help="the results page: every id, baseline, bound and learned entry found",
        description="Score every applicable baseline and bound of every registered id, and "
        "every learned entry (the runs of one algorithm and configuration, one per seed: IQM "
        "over seeds with a stratified-bootstrap interval) found under --runs-dir and in "
        "--sweep folders, on the ids' seeded report episodes; write <out>/<name>.md with its "
        "data (CSV, JSON) and a bar chart per id under <out>/<name>/.",
    )
    p.add_argument(
        "--runs-dir",
        nargs="+",
        default=[],
        help="folders to search for run folders (default: none)",
    )
    p.add_argument(
        "--sweep", nargs="+", default=[], help="sweep folders (<runs-dir>/sweeps/<name>)"
    )
    p.add_argument("--env", nargs="+", default=None, help="ids (default: every registered id)")
    p.add_argument(
        "--episodes",
        type=_integer_arg(2),
        default=200,
        help="report episodes per id (default: 200)",
    )
    p.add_argument(
        "--seed",
        type=_integer_arg(0),
        default=REPORT_SEED,
        help=f"first episode seed (default: {REPORT_SEED})",
    )
    p.add_argument(
        "--checkpoint", choices=("final", "best"), default="final", help="model of each run"
    )
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)
    p.add_argument("--out", default="docs", help="output folder (default: docs)")
    p.add_argument("--name", default="leaderboard", help="page name (default: leaderboard)")
    p.add_argument("--no-progress", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_leaderboard)


def cmd_leaderboard(args: argparse.Namespace) -> int:
    import shlex

    from train.evaluation.leaderboard import build_leaderboard, write_leaderboard
    from train.sweep.grid import check_name

    check_name(args.name)

    def progress(line: str) -> None:
        print(f"obsgym leaderboard: {line}", file=sys.stderr, flush=True)

    board = build_leaderboard(
        args.env,
        args.runs_dir,
        args.sweep,
        n_episodes=args.episodes,
        seed=args.seed,
        checkpoint=args.checkpoint,
        trust_pickle=args.trust_pickle,
        command="obsgym " + shlex.join(getattr(args, "argv", ["leaderboard"])),
        progress=None if args.no_progress else progress,
    )
    for path, reason in board.skipped:
        print(f"obsgym leaderboard: warning: left out {path}: {reason}", file=sys.stderr)
    page = write_leaderboard(board, args.out, args.name)
    print(f"leaderboard written to {page} ({len(board.rows)} rows, {len(board.ids)} ids)")
    return 0


# ---------------------------------------------------------------------------- bench
BENCH_MODULE = "train.bench"


def cmd_bench(argv: list[str]) -> int:
    """Delegate to ``train.bench``: ``main(argv)``, or ``add_arguments(parser)`` + ``run(args)``."""
    if importlib.util.find_spec(BENCH_MODULE) is None:
        raise CLIError(
            f"the benchmark module {BENCH_MODULE} is not installed (train/bench.py is missing); "
            "`obsgym bench` needs it"
        )
    bench = importlib.import_module(BENCH_MODULE)
    if hasattr(bench, "main"):
        return int(bench.main(argv) or 0)
    if hasattr(bench, "add_arguments") and hasattr(bench, "run"):
        parser = argparse.ArgumentParser(
            prog="obsgym bench", description=(bench.__doc__ or "").strip() or None
        )
        bench.add_arguments(parser)
        return int(bench.run(parser.parse_args(argv)) or 0)
    raise CLIError(
        f"{BENCH_MODULE} defines neither main(argv) nor add_arguments(parser) + run(args)"
    )


# --------------------------------------------------------------------------- parser
TRUST_PICKLE_HELP = (
    "also read pickle-based runs (model.zip, vecnormalize.pkl from older obsgym or plain SB3): "
    "unpickling runs any code the files name, so only for folders you trust (warns)"
)


TRUST_CODE_HELP = (
    "also import wrapper and callback classes that files name outside obsgym's, Gymnasium's "
    "and SB3's own (env_wrapper, vec_env_wrapper, callback): importing a module runs its code, "
    "so only for files you trust"
)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``obsgym train: error: ...``), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def _integer_arg(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``; integral floats (``1e4``) are accepted."""

    def parse(text: str) -> int:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not value.is_integer() or value < minimum:
            raise argparse.ArgumentTypeError(f"must be an integer >= {minimum}; got {text!r}")
        return int(value)

    return parse


def build_parser() -> argparse.ArgumentParser:
    from train.config import REPORT_SEED

    parser = _Parser(
        prog="obsgym",
        description="Learned state estimators vs analytic baselines on obsgym environments.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "list", help="list the registered env ids", description="List every registered obsgym id."
    )
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser(
        "train",
        help="train an SB3 agent on an id",
        description="Train PPO, SAC, TD3, RecurrentPPO (SB3) or KalmanNet, a GRU filter "
        "(supervised) with the shipped hyperparameters "
        "(train/hyperparams/<algo>.yml, keyed by env id) and save the run under "
        "<runs-dir>/<env>/<algo>_<seed>_<timestamp>/.",
    )
    p.add_argument(
        "--algo",
        choices=ALGOS + SUPERVISED_ALGOS,
        default=None,
        help="algorithm (default: ppo); kalmannet and gru are trained by backpropagation "
        "on the id's episodes (train/supervised/)",
    )
    p.add_argument("--env", default=None, help=f"env id (default: {DEFAULT_ENV})")
    p.add_argument(
        "--timesteps",
        type=_integer_arg(1),
        default=None,
        help="training budget, e.g. 20000 or 2e4 (default: the YAML's n_timesteps): env steps "
        "for the SB3 algorithms, training sequence steps for kalmannet and gru (every episode "
        "step through a forward and backward pass: a batch of B episodes of T steps is B*T)",
    )
    p.add_argument(
        "--seed",
        type=_integer_arg(0),
        default=None,
        help="seed of the agent and the training episodes (default: 0)",
    )
    p.add_argument(
        "--resume",
        metavar="RUN",
        default=None,
        help="continue an interrupted run folder (SIGINT / SIGTERM saved its state) "
        "to its budget, with its own config.yml",
    )
    p.add_argument(
        "--hyperparams",
        nargs="+",
        metavar="KEY=VALUE",
        default=None,
        help="override hyperparameters (YAML values; dotted keys nest: "
        "policy_kwargs.log_std_init=-1)",
    )
    p.add_argument(
        "--env-kwargs",
        nargs="+",
        metavar="KEY=VALUE",
        default=None,
        help="override env keyword arguments (e.g. history=8 residual=true)",
    )
    p.add_argument(
        "--hyperparams-file", default=None, help="a YAML file instead of the shipped one"
    )
    p.add_argument("--runs-dir", default=None, help="where runs are saved (default: runs)")
    p.add_argument(
        "--threads", type=_integer_arg(1), default=None, help="torch threads (default: 1)"
    )
    p.add_argument(
        "--device",
        choices=("auto", "cpu", "cuda"),
        default="auto",
        help="kalmannet, gru: auto uses a GPU when torch sees one (default: auto)",
    )
    p.add_argument(
        "--validate-distributions",
        action="store_true",
        help="keep torch's argument checks of the policy's distributions (off by default: "
        "slower, and NaN actions are rejected by the envs anyway)",
    )
    p.add_argument("--trust-code", action="store_true", help=TRUST_CODE_HELP)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (default: 0)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "evaluate",
        help="evaluate a saved model or a baseline",
        description="MSE in dB vs the Kalman reference mse_ref (0 dB) with a 95% confidence "
        "interval "
        "over N seeded episodes (episode i is reset(seed=SEED + i)).",
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--model",
        help="a run folder (or a model .pt inside one) written by `obsgym train`, or an "
        "rl-zoo3 run folder (<algo>/<env>_N, or its <env>.zip)",
    )
    what.add_argument("--baseline", help="a baseline name (e.g. kalman, kalman_ss, hinf), or 'all'")
    p.add_argument("--env", default=None, help=f"env id (default: the model's, or {DEFAULT_ENV})")
    p.add_argument(
        "--episodes", type=_integer_arg(1), default=200, help="number of episodes (default: 200)"
    )
    p.add_argument(
        "--seed",
        type=_integer_arg(0),
        default=REPORT_SEED,
        help=f"first episode seed (default: {REPORT_SEED})",
    )
    p.add_argument(
        "--checkpoint",
        choices=("final", "best"),
        default="final",
        help="model.pt or best_model.pt of a run folder (default: final)",
    )
    p.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)
    p.add_argument("--trust-code", action="store_true", help=TRUST_CODE_HELP)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser(
        "report",
        help="compare baselines and trained agents, write report.md",
        description="Evaluate every applicable baseline and every trained model on the same ids "
        "and "
        "seeds through the same rollout code; write report.md, PNG plots, CSV and JSON. "
        "--quick trains a PPO agent on obsgym/LTIGain-v0 on the spot and reports on "
        "obsgym/LTIGain-v0 and obsgym/LTIEstimate-v0 (into reports/quick/).",
    )
    p.add_argument(
        "--quick", action="store_true", help="the main job: train PPO on LTIGain-v0, then report"
    )
    p.add_argument(
        "--env",
        nargs="+",
        default=None,
        help="ids to report on (default: the ids of the models found, "
        "else LTIGain-v0 and LTIEstimate-v0)",
    )
    p.add_argument(
        "--runs-dir", default="runs", help="where to look for trained models (default: runs)"
    )
    p.add_argument(
        "--model",
        nargs="+",
        default=None,
        help="run folders to include (instead of scanning --runs-dir; rl-zoo3 run folders too)",
    )
    p.add_argument(
        "--episodes",
        type=_integer_arg(2),
        default=None,
        help="episodes per id (default: 500; --quick: 300)",
    )
    p.add_argument(
        "--seed",
        type=_integer_arg(0),
        default=REPORT_SEED,
        help=f"first episode seed (default: {REPORT_SEED})",
    )
    p.add_argument(
        "--timesteps",
        type=_integer_arg(1),
        default=None,
        help="--quick: training budget (default: the YAML's)",
    )
    p.add_argument(
        "--checkpoint",
        choices=("final", "best"),
        default="final",
        help="which model of each run: model.pt or best_model.pt (best also finds runs "
        "that were interrupted before their final model; default: final)",
    )
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)
    p.add_argument("--trust-code", action="store_true", help=TRUST_CODE_HELP)
    p.add_argument(
        "--out",
        default=None,
        help="output folder (default: reports/latest, --quick: reports/quick)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_report)

    from train.sweep.command import add_arguments as add_sweep_arguments

    p = sub.add_parser(
        "sweep",
        help="a grid of `obsgym train` runs (or an Optuna search) on Ray",
        description="Run env ids x algorithms x hyperparameter overrides x seeds, each trial "
        "exactly an `obsgym train` run, on an embedded local Ray (default) or a Ray cluster "
        "(--address). Failed trials are retried; --resume continues an interrupted sweep.",
    )
    add_sweep_arguments(p)
    p.set_defaults(func=cmd_sweep)

    add_leaderboard_parser(sub)

    sub.add_parser(
        "bench",
        help="throughput and design-time benchmarks (train/bench.py)",
        add_help=False,
        description="Delegates to train.bench; `obsgym bench --help` shows its options.",
    )
    return parser


def _report_error(command: str, message: str) -> None:
    print(f"obsgym {command}: error: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``obsgym`` console script; returns the exit status."""
    from baselines.errors import ObsGymError
    from train.sb3.train import TrainingInterrupted

    args_list = list(sys.argv[1:] if argv is None else argv)
    if args_list and args_list[0] == "bench":
        try:
            return cmd_bench(args_list[1:])
        except CLIError as err:
            _report_error("bench", str(err))
            return 2
    parser = build_parser()
    try:
        args = parser.parse_args(args_list)
    except SystemExit as exc:  # --help exits 0 as usual; a parse error (one line printed) is 2
        if not exc.code:
            raise
        return 2
    args.argv = args_list
    try:
        return int(args.func(args))
    except TrainingInterrupted as err:  # its state is saved: say where, and how to go on
        _report_error(args.command, str(err))
        return 130
    except CLIError as err:
        _report_error(args.command, str(err))
        return 2
    except (ObsGymError, FileNotFoundError) as err:
        _report_error(args.command, str(err))
        return 1
    except KeyboardInterrupt:
        _report_error(args.command, "interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
