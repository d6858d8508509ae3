"""``obsgym report``: baselines and trained agents on the same ids, seeds and episodes.

For every id, one table of the scoring engine (:func:`train.evaluation.engine.score_id`):
every applicable baseline and bound, and every trained model found, over the same ``N``
seeded episodes (episode ``i`` is ``reset(seed=seed + i)``; the engine checks that every
row saw the same true states). Written to the output folder:

- ``report.md``: per id its notes, the table (:func:`train.evaluation.render.table`), the
  figures (:func:`train.evaluation.render.id_plots`) and the agents' results across seeds
  (:mod:`train.evaluation.aggregate`);
- ``results.csv`` / ``results.json``: every number of the tables
  (:func:`train.evaluation.render.records`), and ``episodes.csv``: each row's per-episode
  ratio and absolute MSE.

Baselines are estimators: on a Gain id they are scored on its paired Estimate id (same scenario and
seeds, hence the same episodes). Names and text read from run folders are escaped
(:func:`train.evaluation.render.md`): a folder name cannot add lines to ``report.md``.
"""

from __future__ import annotations

import datetime
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from obsgym.envs import SCENARIO_KWARGS
from train.config import env_info, paired_estimate_id, resolve_env_id
from train.errors import ConfigError, RunFolderError
from train.evaluation.aggregate import (
    GROUP_FIELDS,
    SeedGroup,
    group_records,
    report_sections,
    seed_groups,
)
from train.evaluation.engine import DEFAULT_EPISODES, Candidate, Scores, score_id
from train.evaluation.evaluate import (
    REPORT_SEED,
    SavedRun,
    SkippedRun,
    agent_candidate,
    collect_runs,
)
from train.evaluation.memory import check_episode_memory
from train.evaluation.render import FIELDS, fmt, id_plots, md, records, score_table, write_csv
from train.io import slug, write_json, write_text
from train.runs.config import resolve_run_config
from train.runs.files import writing
from train.sb3.train import train_run

__all__ = ["DEFAULT_IDS", "QUICK_IDS", "quick_report", "run_report"]

#: The ids of ``obsgym report --quick`` (the agent is trained on the first).
QUICK_IDS = ("obsgym/LTIGain-v0", "obsgym/LTIEstimate-v0")

DEFAULT_IDS = QUICK_IDS


def _no_agent_note(env_id: str, ids: list[str], runs: list[SavedRun]) -> str:
    """Why a table has baseline rows only."""
    gains = [i for i in ids if i != env_id and env_info(i).kind == "gain"
             and paired_estimate_id(i) == env_id and any(r.env_id == i for r in runs)]  # fmt: skip
    none = f"No agent in this table: no run trained on `{env_id}` was included"
    if not gains:
        return f"{none}; `obsgym train --env {env_id}` trains one."
    return (f"{none} (an agent acts only in the env it was trained in). The table is here "
            f"because the baselines of {', '.join(f'`{g}`' for g in gains)} are scored on this "
            "id's episodes (same scenario and seeds): its rows are those baselines' numbers. "
            f"`obsgym train --env {env_id}` trains an Estimate agent for it.")  # fmt: skip


def _preamble(title: str, intro: list[str], no_runs: str | None, now: str, n: int,
              seed: int) -> list[str]:  # fmt: skip
    """The title, the intro and what every table measures."""
    none = [f"**No trained runs were found** ({no_runs}): this report covers the analytic "
            "baselines only. Train an agent with `obsgym train` (or run `obsgym report "
            "--quick`).", ""]  # fmt: skip
    return [
        f"# {md(title)}",
        "",
        *intro,
        *(none if no_runs else []),
        f"Generated {now}. Every estimator of a table ran on the same {n} episodes "
        f"(episode i is `reset(seed={seed} + i)`, seeds {seed}..{seed + n - 1}); the true "
        "state trajectories of all rows were checked equal.",
        "",
        "**Lower is better everywhere.** MSE dB = `10 log10(mean_i r_i)` with "
        "`r_i = sum_k ||x[k] - x_hat[k|k]||^2 / sum_k mse_ref[k]` for episode i: 0 dB = "
        "`mse_ref`, the analytic MMSE of the covariance-matched Kalman filter; on ids with "
        "unknowns (Mismatch, NoiseShift, RandomPlant, ...) that of the clairvoyant Kalman "
        "filter, which knows each episode's plant and noise. The 95% CI is Student-t over "
        "episodes on the ratio scale. Δ vs kalman is `10 log10(mean r / mean r_kalman)` on "
        "the same episodes with a paired (ratio-estimator) 95% CI; Δ vs best baseline "
        "likewise against the baseline of lowest MSE (bounds are not ranked). Gap closed "
        "(ids with unknowns, where the nominal filter's gap to the clairvoyant one is "
        "significant): `(dB_kalman - dB) / (dB_kalman - dB_kalman_oracle)`. Gap to Bayes: "
        "the paired Δ to the Bayes bound of that column's score. Design time: "
        "`spec.build()` of a baseline; training time: wall time of `obsgym train`.",
        "",
    ]


def _id_notes(scores: Scores, ids: list[str], runs: list[SavedRun]) -> list[str]:
    """The paragraphs above an id's table: the id, and how its columns are measured."""
    env_id = scores.env_id
    info = env_info(env_id)
    assert scores.first_mse_ref is not None and scores.first_x is not None
    lines = [f"## {md(env_id)}", ""]
    if scores.uncertain:
        prior = scores.scenario.prior
        lines += [f"{md(scores.scenario.description)} Unknowns per episode: "
                  f"{md(prior.describe())}. Baselines are scored at array level on the same "
                  "episodes (fitted ones trained on disjoint seeds).", ""]  # fmt: skip
    else:
        lines += [f"{info.plant}; sensing: {info.sensing}; noise: {info.noise}; action: "
                  f"{info.kind}; reference estimate in info: {info.reference}. Mean mse_ref "
                  f"per state {np.nanmean(scores.first_mse_ref) / scores.first_x.shape[1]:.4g}.",
                  ""]  # fmt: skip
    if info.kind == "gain":
        lines += [f"Baselines are estimators, not gain policies: they are scored on "
                  f"`{paired_estimate_id(env_id)}` (same scenario and seeds, so the same "
                  "episodes, checked); agents act in this Gain env.", ""]  # fmt: skip
    if scores.has_outliers and not scores.uncertain:
        lines += ["Under outliers the Estimate env clips estimates at `action_scale * "
                  "x_scale`: the MSE column is what the env scored (clipped); 'unclipped dB' "
                  "is the baseline's own `runner.filter` output on the same episodes.",
                  ""]  # fmt: skip
    if info.scenario == "robust":
        lines += ["l2 gain: per episode `sqrt(sum_k ||e[k]||^2 / sum_k ||[w[k], v[k]]||^2)`, "
                  "max over episodes.", ""]  # fmt: skip
    if not any(r.kind == "agent" for r in scores.rows):
        lines += [_no_agent_note(env_id, ids, runs), ""]
    return lines


def _section(scores: Scores, ids: list[str], runs: list[SavedRun], out: Path
             ) -> tuple[list[str], list[SeedGroup]]:  # fmt: skip
    lines = [*_id_notes(scores, ids, runs), *score_table(scores).split("\n")]
    lines += [*(f"![{f}]({f})" for f in id_plots(scores, out)), ""]
    groups = seed_groups(scores.env_id, scores.rows, runs)
    return lines + report_sections(scores.env_id, groups, out), groups


def _write_files(out: Path, tables: list[Scores], groups: list[SeedGroup], meta: dict[str, Any],
                 text: list[str]) -> None:  # fmt: skip
    recs = group_records([rec for s in tables for rec in records(s)], groups)
    write_csv(out / "results.csv", recs, (*FIELDS, *GROUP_FIELDS))
    episodes = ({"env_id": s.env_id, "estimator": r.name, "seed": s.seed + i, "ratio": float(ratio),
                 "abs_mse": float(err)} for s in tables for r in s.rows
                for i, (ratio, err) in enumerate(zip(r.ratios, r.abs_mse)))  # fmt: skip
    write_csv(out / "episodes.csv", episodes, ("env_id", "estimator", "seed", "ratio", "abs_mse"))
    rows = [r for r in recs if r["kind"] != "group"]
    groups_ = [r for r in recs if r["kind"] == "group"]
    with writing(out / "results.json"):
        write_json(out / "results.json", {"meta": meta, "results": rows, "groups": groups_})
    with writing(out / "report.md"):
        write_text(out / "report.md", "\n".join(text) + "\n")


def run_report(
    env_ids: list[str] | None = None, runs_dir: Path | str = "runs",
    models: list[str] | None = None, out_dir: Path | str = "reports/latest",
    n_episodes: int = DEFAULT_EPISODES, seed: int = REPORT_SEED, checkpoint: str = "final",
    progress: bool = True, title: str = "obsgym report", intro: list[str] | None = None,
    trust_pickle: bool = False, trust: bool = False,
) -> Path:  # fmt: skip
    """Score baselines and models on ``env_ids``, write the report; returns ``report.md``.

    ``trust`` admits the wrapper and callback names of run folders outside
    :data:`train.names.ALLOWED_NAMES` (``--trust-code``). A run that cannot be loaded or
    evaluated is skipped with a one-line warning on stderr and listed in a "Skipped runs"
    section; the report is written all the same.

    Raises
    ------
    RunFolderError
        After writing the report, if runs were found but every one was skipped.
    InsufficientMemoryError
        Before any work, if ``n_episodes`` episodes of an id do not fit in memory.
    """
    if n_episodes < 2:
        raise ConfigError(f"episodes must be >= 2 (a confidence interval needs two); "
                          f"got {n_episodes}")  # fmt: skip
    requested = [resolve_env_id(e) for e in env_ids] if env_ids else None
    for env_id in requested or []:
        check_episode_memory(env_id, n_episodes)
    runs, bad = collect_runs([] if models else [runs_dir], models or [], checkpoint=checkpoint,
                             trust_pickle=trust_pickle, trust=trust,
                             command="obsgym report")  # fmt: skip
    for s in bad:
        print(f"obsgym report: warning: skipped run {s.path}: {s.reason}", file=sys.stderr)
    where = "in the --model folders" if models else "under {}"
    if not runs and not bad:
        print(f"obsgym report: no trained runs found {where.format(runs_dir)}; the report covers "
              "the baselines only", file=sys.stderr)  # fmt: skip
    ids = requested or sorted({r.env_id for r in runs}) or list(DEFAULT_IDS)
    for env_id in ids if requested is None else []:
        check_episode_memory(env_id, n_episodes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    left_out = [f"{r.path} (its env kwargs change the scenario, so not the same episodes)"
                for r in runs if r.env_id in ids
                and any(k in r.env_kwargs for k in ("scenario", *SCENARIO_KWARGS))]  # fmt: skip
    kept = [r for r in runs if not any(k in r.env_kwargs for k in ("scenario", *SCENARIO_KWARGS))]

    def skip(c: Candidate, reason: str) -> None:
        path = next(r.path for r in kept if r.label == c.name)
        print(f"obsgym report: warning: skipped run {path}: {reason}", file=sys.stderr)
        bad.append(SkippedRun(path, reason))

    tables: list[Scores] = []
    cache: dict[Any, Any] = {}
    bar = tqdm(ids, desc="report", unit="id", disable=not progress, file=sys.stderr)
    for env_id in bar:
        mine = [r for r in kept if r.env_id == env_id]
        bar.set_postfix_str(f"{env_id.split('/')[-1]}: baselines and {len(mine)} run(s)")
        candidates = [agent_candidate(r, time_s=float(r.result.get("train_time_s", np.nan)))
                      for r in mine]  # fmt: skip
        tables.append(score_id(env_id, n_episodes, seed, candidates=candidates, cache=cache,
                               skip=skip))  # fmt: skip
    bar.close()
    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    no_runs = where.format(f"`{md(runs_dir)}`") if not runs and not bad else None
    text = _preamble(title, intro or [], no_runs, now, n_episodes, seed)
    groups: list[SeedGroup] = []
    for scores in tables:
        lines, id_groups = _section(scores, ids, runs, out)
        text += lines
        groups += id_groups
    if left_out:
        text += ["## Runs left out", "", *[f"- {md(s)}" for s in left_out], ""]
    if bad:
        text += ["## Skipped runs", "", "These run folders could not be loaded or evaluated and "
                 "are not in the tables:", "", *[f"- {md(s.path)}: {md(s.reason)}" for s in bad],
                 ""]  # fmt: skip
    text += ["Files: `results.csv` and `results.json` (every number above), `episodes.csv` "
             "(per-episode ratio and absolute MSE).", ""]  # fmt: skip
    meta = {"generated": now, "n_episodes": n_episodes, "seeds": [seed, seed + n_episodes - 1],
            "ids": ids, "runs": [str(r.path) for r in runs], "skipped": left_out,
            "skipped_runs": [{"path": str(s.path), "reason": s.reason} for s in bad],
            "command": " ".join(sys.argv)}  # fmt: skip
    _write_files(out, tables, groups, meta, text)
    if bad and not any(r.kind == "agent" for s in tables for r in s.rows):
        raise RunFolderError(f"every run was skipped ({len(bad)}; see the warnings above); "
                             f"the baselines-only report is in {out / 'report.md'}",
                             failed=True)  # fmt: skip
    return out / "report.md"


#: Training steps per second of the main job's PPO (one torch thread), when no earlier run
#: under the output folder recorded its own (``steps_per_s`` of its ``result.json``).
QUICK_TYPICAL_STEPS_PER_S = 4000.0

#: Seconds the main job's scoring takes per report episode (both ids, every row).
QUICK_TYPICAL_SCORING_S_PER_EPISODE = 0.05


def _duration(seconds: float) -> str:
    """``"about 40 s"``, ``"about 4.5 min"``: a rough duration for a message."""
    if seconds < 90:
        return f"about {max(seconds, 1):.0f} s"
    return f"about {seconds / 60:.1f} min"


def _recorded_rate(runs_root: Path, env_id: str, algo: str) -> float | None:
    """The training steps/s the newest ``algo`` run of ``env_id`` under ``runs_root`` recorded."""
    best: tuple[float, float] | None = None
    for path in (runs_root / slug(env_id)).glob(f"{algo}_*/result.json"):
        try:
            rate = float(json.loads(path.read_text(encoding="utf-8")).get("steps_per_s"))
            mtime = path.stat().st_mtime
        except (OSError, ValueError, TypeError, AttributeError):
            continue  # unreadable, or not a number: not a measurement
        if np.isfinite(rate) and 1.0 <= rate <= 1e7 and (best is None or mtime > best[0]):
            best = (mtime, rate)
    return None if best is None else best[1]


def _quick_plan(config: Any, n_episodes: int, out: Path) -> tuple[str, float]:
    """What the main job will do and about how long it takes; and the training rate assumed."""
    steps = int(config.n_timesteps)
    recorded = _recorded_rate(out / "runs", QUICK_IDS[0], config.algo)
    rate = recorded or QUICK_TYPICAL_STEPS_PER_S
    where = "as the last run here measured" if recorded else "a typical rate on one core"
    train_s = steps / rate
    score_s = n_episodes * QUICK_TYPICAL_SCORING_S_PER_EPISODE
    text = (
        f"obsgym report --quick: the main job, {_duration(train_s + score_s)} in all:\n"
        f"  1. train PPO on {QUICK_IDS[0]} for {steps} steps (train/hyperparams/ppo.yml, "
        "1 torch thread):\n"
        f"     {_duration(train_s)} at {rate:,.0f} steps/s ({where}); a line per validation "
        "gives PPO's\n"
        "     MSE in dB against the Kalman filter's (0 dB = optimal; lower is better);\n"
        f"  2. score it and every applicable baseline on the same {n_episodes} seeded "
        "episodes of\n"
        f"     {' and '.join(QUICK_IDS)} into {out / 'report.md'}: {_duration(score_s)}."
    )
    return text, rate


def quick_headline(report: Path) -> str:
    """The main job's last line: the agent against the Kalman filter, and where the report is.

    Read from the ``results.json`` beside ``report`` (the agent's and the ``kalman`` row of
    ``QUICK_IDS[0]``).
    """
    results = json.loads((report.parent / "results.json").read_text(encoding="utf-8"))
    rows = [r for r in results["results"] if r["env_id"] == QUICK_IDS[0]]
    kalman = next(r for r in rows if r["estimator"] == "kalman")
    agent = next((r for r in rows if r["kind"] == "agent"), None)
    where = f"on {QUICK_IDS[0]} (0 dB = optimal; lower is better); report: {report}"
    if agent is None:
        return f"the Kalman filter {fmt(float(kalman['mse_db']))} dB {where}"
    d = [fmt(float(agent[f"delta_kalman{end}_db"])) for end in ("", "_low", "_high")]
    return (f"PPO {fmt(float(agent['mse_db']))} dB vs the Kalman filter's "
            f"{fmt(float(kalman['mse_db']))} dB (paired Δ {d[0]} [{d[1]}, {d[2]}]) {where}")


def quick_report(
    out_dir: Path | str = "reports/quick", n_episodes: int | None = None,
    seed: int = REPORT_SEED, timesteps: int | None = None, progress: bool = True,
) -> Path:  # fmt: skip
    """The main job: train PPO on ``obsgym/LTIGain-v0`` (shipped hyperparameters), then report.

    The run goes to ``<out_dir>/runs/``; the report covers :data:`QUICK_IDS`
    with every applicable baseline and the new agent (``n_episodes`` default
    :data:`~train.evaluation.engine.DEFAULT_EPISODES`).
    It prints its plan and an estimate of its duration first (training steps over the
    rate the last run under ``out_dir`` recorded, else :data:`QUICK_TYPICAL_STEPS_PER_S`),
    then a line per validation with the time left; :func:`quick_headline` is its result.
    """
    out = Path(out_dir)
    n = n_episodes or DEFAULT_EPISODES
    check_episode_memory(QUICK_IDS[0], n)
    config = resolve_run_config("ppo", QUICK_IDS[0], timesteps=timesteps, seed=0)
    plan, rate = _quick_plan(config, n, out)
    print(plan, flush=True)
    steps = int(config.n_timesteps)
    t0 = time.perf_counter()

    def validation(row: dict[str, Any]) -> None:
        """One line per validation during training: where it is, its score, the time left."""
        done = int(row["timesteps"])
        elapsed = time.perf_counter() - t0
        measured = done / elapsed if elapsed > 0 and done > 0 else rate
        left = ("training done" if done >= steps
                else f"{_duration(max(steps - done, 0) / measured)} left")  # fmt: skip
        print(f"  validation at {done}/{steps} steps ({100 * done / max(steps, 1):.0f} %): "
              f"PPO {fmt(float(row['mse_db']))} dB; {elapsed:.0f} s in, {left}", flush=True)

    run = train_run(config, out / "runs", progress=progress, command="obsgym report --quick",
                    on_evaluation=validation)  # fmt: skip
    print(f"trained in {time.perf_counter() - t0:.1f} s; run saved in {run.run_dir}", flush=True)
    print(f"scoring on {n} episodes of {' and '.join(QUICK_IDS)} ...", flush=True)
    intro = [
        f"The main job (`obsgym report --quick`): a PPO agent trained on the spot on "
        f"`{QUICK_IDS[0]}` ({config.n_timesteps} steps, shipped hyperparameters, seed 0, "
        f"run {md(run.run_dir)}) against every applicable analytic baseline.",
        "",
    ]
    return run_report(env_ids=list(QUICK_IDS), models=[str(run.run_dir)], out_dir=out,
                      n_episodes=n, seed=seed, progress=progress, title="obsgym quick report",
                      intro=intro)  # fmt: skip
