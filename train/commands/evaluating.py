"""``obsgym evaluate``: a saved model or the baselines of an id, over seeded episodes.

Baselines are scored as ``obsgym report`` scores them
(:func:`train.evaluation.evaluate.score_baselines`): the same episodes, the same numbers, bounds
(``kalman_oracle``) marked as bounds.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from train.commands.extras import require_extra
from train.commands.options import (
    DEFAULT_ENV,
    add_episode_options,
    add_progress_option,
    add_run_options,
)
from train.config import resolve_env_id
from train.io import check_writable_file, write_json
from train.runs.files import writing

__all__ = ["NAME", "add_parser", "run"]

NAME = "evaluate"


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="evaluate a saved model or a baseline",
        description="MSE in dB vs the Kalman reference mse_ref (0 dB) with a 95% confidence "
        "interval over N seeded episodes (episode i is reset(seed=SEED + i)); on ids with "
        "unknowns 0 dB is the clairvoyant Kalman filter, and the baselines are scored as "
        "`obsgym report` scores them.",
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--model",
        help="a run folder (or a model .pt inside one) written by `obsgym train`, or an "
        "rl-zoo3 run folder (<algo>/<env>_N, or its <env>.zip)",
    )
    what.add_argument("--baseline", help="a baseline name (e.g. kalman, kalman_ss, hinf), or 'all'")
    p.add_argument("--env", default=None, help=f"env id (default: the model's, or {DEFAULT_ENV})")
    add_episode_options(p, default=1000, minimum=2, help_default="1000")
    add_run_options(p)
    p.add_argument("--json", help="also write the numbers to this JSON file")
    add_progress_option(p)
    return p


def _print_summary(
    label: str, env_id: str, s: dict[str, Any], seeds: tuple[int, int], extra: str = ""
) -> None:
    from train.evaluation.render import fmt

    ci = f"[{fmt(s['ci_low_db'])}, {fmt(s['ci_high_db'])}]"
    div = f", {s['diverged']} diverged" if s["diverged"] else ""
    print(
        f"{label:<28s} {env_id}: MSE {fmt(s['mse_db'])} dB vs mse_ref, 95% CI {ci} "
        f"({s['n_episodes']} episodes, seeds {seeds[0]}..{seeds[1]}{div}){extra}"
    )


def run(args: argparse.Namespace) -> int:
    require_extra(NAME, "train")
    from train.evaluation.engine import baseline_specs, check_episodes  # the train extra
    from train.evaluation.evaluate import baseline_by_name, evaluate_run, load_run, score_baselines
    from train.evaluation.memory import check_episode_memory
    from train.sb3.rollout import summarize

    if args.json:
        check_writable_file(args.json, "--json")
    seeds = (args.seed, args.seed + args.episodes - 1)
    results: list[dict[str, Any]] = []
    if args.model:
        run_ = load_run(
            args.model, args.checkpoint, trust_pickle=args.trust_pickle, trust=args.trust_code
        )
        env_id = resolve_env_id(args.env) if args.env else run_.env_id
        run_.check()  # weights and arrays only; a bad file fails here, before any episode
        check_episode_memory(env_id, args.episodes)
        s = summarize(evaluate_run(run_, args.episodes, args.seed, env_id))
        _print_summary(run_.label, env_id, s, seeds)
        results.append({"estimator": run_.label, "env_id": env_id, **s})
    else:
        env_id = resolve_env_id(args.env or DEFAULT_ENV)
        names = None if args.baseline == "all" else [baseline_by_name(env_id, args.baseline).name]
        check_episodes(args.episodes, env_id)
        for b in score_baselines(env_id, args.episodes, args.seed, names):
            note = f"; scored on {b.scored_on}" if b.scored_on != env_id else ""
            bound = "; a bound" if b.kind == "bound" else ""
            _print_summary(
                b.name, env_id, b.summary, seeds, f"; design {b.design_time_s:.3f} s{note}{bound}"
            )
            results.append({
                "estimator": b.name, "kind": b.kind, "env_id": env_id, "scored_on": b.scored_on,
                "design_time_s": b.design_time_s, **b.summary,
            })  # fmt: skip
    uncertain = "kalman_oracle" in baseline_specs(env_id)[1]
    zero = "the clairvoyant Kalman filter" if uncertain else "the Kalman reference"
    print(f"MSE dB vs mse_ref: lower is better; 0 dB = {zero} (mse_ref).")
    if args.json:
        with writing(args.json):  # a full disk: one line naming the file, no partial file
            write_json(Path(args.json), results)
    return 0
