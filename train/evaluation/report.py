"""``obsgym report``: baselines and trained agents on the same ids, seeds and rollout code.

For every id: every applicable baseline (:func:`obsgym.reference.available_estimators`)
through :class:`train.evaluation.policies.BaselinePolicy`, and every trained model found,
each over the same ``N`` seeded episodes (episode ``i`` is ``reset(seed=seed + i)``)
through :func:`train.evaluation.rollout.rollout` (SB3's ``evaluate_policy``). The report
checks that every row of a table saw the same true state trajectories.

Written to the output folder:

- ``report.md``: one table per id (estimator, form, MSE dB vs ``mse_ref`` with
  a 95% CI, the paired difference to the Kalman filter on the same episodes,
  worst-case l2 gain on Robust ids, peak error on Outlier ids, design or
  training time);
- ``<id>_episode.png`` (each estimator's error x - x_hat on the first episode, one panel each),
  ``<id>_error.png`` (error norms), ``<id>_mse_db.png`` (bar chart), on every id
  (:mod:`train.evaluation.report_plots`); ids with unknowns add the plot of MSE
  against ``theta`` (:mod:`train.evaluation.uncertain_report`);
- ``results.csv`` / ``results.json`` (every number of the tables) and
  ``episodes.csv`` (per-episode MSE, reference, l2 gain and peak error).

Baselines are estimators: on a Gain id they are scored on its paired Estimate
id (same scenario and seeds, hence the same episodes; checked). The Estimate
env clips estimates at ``action_scale * x_scale``; under outliers this can
change a baseline's score, so Outlier tables also give each baseline's
unclipped MSE from ``runner.filter`` on the same episodes.

Names and text read from run folders are escaped (:func:`train.evaluation.markdown.md`):
a folder name cannot add lines to ``report.md``.

:func:`run_report` goes in steps: collect the runs (:func:`_collect_runs`), plan
the rows of every id (:func:`_plan`), evaluate them (:func:`_evaluate`), write one
section per id (:func:`_id_section`, :func:`_uncertain_id_section`), then the files.
"""

from __future__ import annotations

import csv
import datetime
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from baselines.errors import ObsGymError
from baselines.metrics import db_summary
from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.outliers import NoOutliers
from train.config import CLIError, env_info, paired_estimate_id, resolve_env_id
from train.evaluation import uncertain_report
from train.evaluation.aggregate import SeedGroup, report_sections, seed_groups, write_group_rows
from train.evaluation.evaluate import (
    REPORT_SEED,
    SavedRun,
    SkippedRun,
    baseline_specs,
    evaluate_baseline,
    evaluate_run,
    load_run,
    scan_runs,
)
from train.evaluation.markdown import md
from train.evaluation.memory import check_episode_memory
from train.evaluation.report_plots import Bar, Trace, id_plots
from train.evaluation.rollout import Rollout, paired_db, summarize
from train.evaluation.uncertain_report import AgentScores, UncertainTable
from train.io import write_json
from train.runs.config import resolve_run_config
from train.sb3.train import train_run
from train.sb3.vec_env import NativeVecEnv

__all__ = ["DEFAULT_IDS", "QUICK_IDS", "NoRunReportedError", "Row", "quick_report", "run_report"]

#: The ids of ``obsgym report --quick`` (the agent is trained on the first).
QUICK_IDS = ("obsgym/LTIGain-v0", "obsgym/LTIEstimate-v0")

DEFAULT_IDS = QUICK_IDS


@dataclass(eq=False)
class Row:
    """One estimator on one id (compared by identity: it holds arrays)."""

    estimator: str
    kind: str  # "baseline" or "agent"
    form: str
    rollout: Rollout
    time_s: float  # design time (baseline) or training wall time (agent)
    scored_on: str
    description: str = ""
    summary: dict[str, Any] = field(default_factory=dict)
    paired: dict[str, float] = field(default_factory=dict)
    unclipped_db: float | None = None
    vs_best: dict[str, Any] = field(default_factory=dict)
    gap_closed: float | None = None  # ids with unknowns only


def _has_outliers(env_id: str) -> bool:
    env = gym.make(paired_estimate_id(env_id))
    try:
        return not isinstance(env.unwrapped.scenario.outliers, NoOutliers)  # type: ignore[attr-defined]
    finally:
        env.close()


def _is_robust(env_id: str) -> bool:
    return env_info(env_id).scenario == "robust"


def _unclipped_db(spec: Any, est_id: str, n: int, seed: int) -> float:
    """A baseline's MSE dB from ``runner.filter`` on the same episodes (no action clipping)."""
    venv = NativeVecEnv(est_id, n_envs=n, seed=seed)
    venv.reset()
    core = venv.venv.unwrapped.core
    ep, refs = core.ep, core.refs
    phases = (ep.start % core.period).astype(int)
    x_hat = np.empty_like(ep.x)
    for phase in np.unique(phases):
        rows = np.flatnonzero(phases == phase)
        x_hat[rows] = spec.build(phase=int(phase)).filter(ep.y[rows], ep.u[rows], ep.mask[rows])
    venv.close()
    mse = np.mean((ep.x - x_hat) ** 2, axis=(1, 2))
    return db_summary(mse, refs.mse.mean(axis=1) / core.n).mean_db


def _agent_row(run: SavedRun, env_id: str, n: int, seed: int) -> Row:
    r = evaluate_run(run, n, seed, env_id)
    kind = env_info(env_id).kind
    kw = ", ".join(f"{k}={v}" for k, v in sorted(run.env_kwargs.items()))
    supervised = run.supervised  # kalmannet / gru (train.supervised)
    return Row(
        estimator=run.label,
        kind="agent",
        # a kalmannet on a Gain id drives that env with its gain (LearnedGainPolicy)
        form=(
            f"supervised {'gain' if env_info(r.env_id).kind == 'gain' else 'filter'}"
            if supervised
            else f"{kind} policy"
        ),
        rollout=r,
        time_s=float(run.result.get("train_time_s", float("nan"))),
        scored_on=r.env_id,
        description=(
            f"{run.algo} trained {run.result.get('timesteps', run.config.n_timesteps)} "
            + ("training sequence steps" if supervised else "steps")
            + (f"; env kwargs {kw}" if kw else "")
        ),
    )


def _check_same_episodes(env_id: str, rows: list[Row]) -> None:
    x0 = rows[0].rollout.x
    for row in rows[1:]:
        x = row.rollout.x
        n = min(x.shape[1], x0.shape[1])
        both = np.isfinite(x[:, :n]) & np.isfinite(x0[:, :n])
        if x.shape[0] != x0.shape[0] or not np.allclose(
            x[:, :n][both], x0[:, :n][both], rtol=1e-9, atol=1e-9
        ):
            raise RuntimeError(
                f"{env_id}: {row.estimator} did not see the same episodes as {rows[0].estimator} "
                "(same seeds must give the same true states)"
            )


def _fmt(v: Any, spec: str = "+.3f") -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        if np.isnan(v):
            return "n/a"
        if np.isinf(v):
            return "inf" if v > 0 else "-inf"
    return format(v, spec)


def _time(s: float) -> str:
    if not np.isfinite(s):
        return "n/a"
    if s < 1:
        return f"{s * 1000:.1f} ms"
    if s < 120:
        return f"{s:.1f} s"
    return f"{s / 60:.1f} min"


# --------------------------------------------------------------------------- tables
def _table(env_id: str, rows: list[Row], robust: bool, outliers: bool) -> list[str]:
    head = [
        "estimator",
        "type",
        "form",
        "MSE dB vs ref",
        "95% CI",
        "Δ vs kalman (paired 95% CI)",
        "Δ vs best baseline (paired 95% CI)",
    ]
    if outliers:
        head.append("unclipped dB")
    if robust:
        head.append("l2 gain (max)")
    if outliers:
        head.append("peak error (mean / max)")
    head.append("design / training time")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        s, pd_ = r.summary, r.paired
        cells = [
            md(r.estimator),
            r.kind,
            md(r.form),
            _fmt(s["mse_db"]) + (f" ({s['diverged']} diverged)" if s["diverged"] else ""),
            f"[{_fmt(s['ci_low_db'])}, {_fmt(s['ci_high_db'])}]",
            "reference row"
            if r.estimator == "kalman"
            else f"{_fmt(pd_.get('delta_db'))} "
            f"[{_fmt(pd_.get('ci_low_db'))}, {_fmt(pd_.get('ci_high_db'))}]",
            f"{_fmt(r.vs_best['delta_db'])} [{_fmt(r.vs_best['ci_low_db'])}, "
            f"{_fmt(r.vs_best['ci_high_db'])}] vs {md(r.vs_best['baseline'])}"
            if r.vs_best
            else "",
        ]
        if outliers:
            cells.append(_fmt(r.unclipped_db) if r.unclipped_db is not None else "")
        if robust:
            cells.append(_fmt(s["l2_gain_max"], ".3f"))
        if outliers:
            cells.append(
                f"{_fmt(s['peak_error_mean'], '.2f')} / {_fmt(s['peak_error_max'], '.2f')}"
            )
        cells.append(_time(r.time_s))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _uncertain_records(table: UncertainTable) -> list[dict[str, Any]]:
    """The baseline and bound rows of an id with unknowns, as rows of ``results.csv``."""
    records = []
    for r in table.rows:
        if r.kind == "agent" or r.summary is None:
            continue  # agents are written from their rollouts
        s = r.summary
        records.append(
            {
                "env_id": table.env_id,
                "estimator": r.name,
                "type": r.kind,
                "form": "array level" + (" (a bound, not ranked)" if r.kind == "bound" else ""),
                "scored_on": table.env_id,
                "n_episodes": s.n_episodes,
                "mse_db": s.mean_db,
                "ci_low_db": s.ci_low_db,
                "ci_high_db": s.ci_high_db,
                "mean_ratio": s.mean_ratio,
                "median_db": float(10 * np.log10(np.median(r.ratios))),
                "delta_vs_kalman_db": r.paired.get("delta_db", 0.0),
                "delta_ci_low_db": r.paired.get("ci_low_db", 0.0),
                "delta_ci_high_db": r.paired.get("ci_high_db", 0.0),
                "best_baseline": r.vs_best.get("baseline"),
                "delta_vs_best_db": r.vs_best.get("delta_db"),
                "delta_best_ci_low_db": r.vs_best.get("ci_low_db"),
                "delta_best_ci_high_db": r.vs_best.get("ci_high_db"),
                "gap_closed": r.gap_closed,
                "diverged": int(np.sum(~np.isfinite(r.ratios))),
                "time_s": r.design_time,
                "rollout_wall_s": r.run_time,
                "description": r.description,
            }
        )
    return records


def _write_files(
    out_dir: Path,
    tables: dict[str, list[Row]],
    uncertain: dict[str, UncertainTable],
    meta: dict[str, Any],
    sections: list[str],
) -> None:
    fields = [
        "env_id",
        "estimator",
        "type",
        "form",
        "scored_on",
        "n_episodes",
        "mse_db",
        "ci_low_db",
        "ci_high_db",
        "mean_ratio",
        "median_db",
        "delta_vs_kalman_db",
        "delta_ci_low_db",
        "delta_ci_high_db",
        "best_baseline",
        "delta_vs_best_db",
        "delta_best_ci_low_db",
        "delta_best_ci_high_db",
        "unclipped_db",
        "gap_closed",
        "l2_gain_max",
        "l2_gain_mean",
        "peak_error_mean",
        "peak_error_max",
        "mean_return",
        "diverged",
        "time_s",
        "rollout_wall_s",
        "description",
    ]
    records = []
    for env_id, rows in tables.items():
        if env_id in uncertain:
            records += _uncertain_records(uncertain[env_id])
        for r in rows:
            s = r.summary
            records.append(
                {
                    "env_id": env_id,
                    "estimator": r.estimator,
                    "type": r.kind,
                    "form": r.form,
                    "scored_on": r.scored_on,
                    "n_episodes": s["n_episodes"],
                    "mse_db": s["mse_db"],
                    "ci_low_db": s["ci_low_db"],
                    "ci_high_db": s["ci_high_db"],
                    "mean_ratio": s["mean_ratio"],
                    "median_db": s["median_db"],
                    "delta_vs_kalman_db": r.paired.get("delta_db", 0.0),
                    "delta_ci_low_db": r.paired.get("ci_low_db", 0.0),
                    "delta_ci_high_db": r.paired.get("ci_high_db", 0.0),
                    "best_baseline": r.vs_best.get("baseline"),
                    "delta_vs_best_db": r.vs_best.get("delta_db"),
                    "delta_best_ci_low_db": r.vs_best.get("ci_low_db"),
                    "delta_best_ci_high_db": r.vs_best.get("ci_high_db"),
                    "unclipped_db": r.unclipped_db,
                    "gap_closed": r.gap_closed,
                    "l2_gain_max": s["l2_gain_max"],
                    "l2_gain_mean": s["l2_gain_mean"],
                    "peak_error_mean": s["peak_error_mean"],
                    "peak_error_max": s["peak_error_max"],
                    "mean_return": s["mean_return"],
                    "diverged": s["diverged"],
                    "time_s": r.time_s,
                    "rollout_wall_s": s["wall_time_s"],
                    "description": r.description,
                }
            )
    with open(out_dir / "results.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(records)
    with open(out_dir / "episodes.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "env_id",
                "estimator",
                "seed",
                "length",
                "diverged",
                "mse",
                "mse_ref",
                "ratio",
                "l2_gain",
                "peak_error",
            ]
        )
        for env_id, rows in tables.items():
            for r in rows:
                ro = r.rollout
                for vals in zip(
                    ro.seeds,
                    ro.length,
                    ro.diverged,
                    ro.episode_mse(),
                    ro.episode_ref(),
                    ro.ratios(),
                    ro.l2_gains(),
                    ro.peak_errors(),
                ):
                    w.writerow(
                        [
                            env_id,
                            r.estimator,
                            *(v.item() if hasattr(v, "item") else v for v in vals),
                        ]
                    )
    write_json(out_dir / "results.json", {"meta": meta, "results": records})
    (out_dir / "report.md").write_text("\n".join(sections) + "\n", encoding="utf-8")


class NoRunReportedError(CLIError):
    """Every run found was skipped: the report holds the baselines only (exit status 1)."""

    exit_status = 1


def _collect_runs(
    runs_dir: Path | str,
    models: list[str] | None,
    checkpoint: str,
    trust_pickle: bool,
    trust: bool = False,
) -> tuple[list[SavedRun], list[SkippedRun]]:
    """The runs to report (models loaded, weights only) and the ones skipped, with reasons.

    A run named twice in ``models`` (the same folder, or a model file inside it) is
    reported once.
    """
    if not models:
        return scan_runs(runs_dir, checkpoint=checkpoint, trust_pickle=trust_pickle, trust=trust)
    runs: list[SavedRun] = []
    bad: list[SkippedRun] = []
    seen: set[Path] = set()
    for m in models:
        try:
            run = load_run(m, checkpoint, trust_pickle=trust_pickle, trust=trust)
            if run.path.resolve() in seen:
                print(
                    f"obsgym report: warning: --model names {m} more than once; "
                    "it is reported once",
                    file=sys.stderr,
                )
                continue
            run.check()
        except (CLIError, ObsGymError, OSError) as err:
            bad.append(SkippedRun(Path(m), str(err).splitlines()[0]))
            continue
        seen.add(run.path.resolve())
        runs.append(run)
    return runs, bad


def _no_agent_note(env_id: str, ids: list[str], runs: list[SavedRun]) -> str:
    """Why a table has baseline rows only."""
    gains = [
        i
        for i in ids
        if i != env_id
        and env_info(i).kind == "gain"
        and paired_estimate_id(i) == env_id
        and any(r.env_id == i for r in runs)
    ]
    if gains:
        return (
            f"No agent in this table: no run trained on `{env_id}` was included (an agent acts "
            f"only in the env it was trained in). The table is here because the baselines of "
            f"{', '.join(f'`{g}`' for g in gains)} are scored on this id's episodes (same "
            "scenario and seeds): its rows are those baselines' numbers. "
            f"`obsgym train --env {env_id}` trains an Estimate agent for it."
        )
    return (
        f"No agent in this table: no run trained on `{env_id}` was included; "
        f"`obsgym train --env {env_id}` trains one."
    )


# ----------------------------------------------------------------------------- steps
@dataclass(frozen=True)
class _Task:
    """One row to evaluate: a baseline spec or a saved run, on one id."""

    env_id: str
    kind: str  # "baseline" or "agent"
    item: Any  # EstimatorSpec or SavedRun

    @property
    def label(self) -> str:
        return str(self.item.name if self.kind == "baseline" else self.item.label)


def _plan(
    ids: list[str], runs: list[SavedRun], uncertain_ids: set[str]
) -> tuple[list[_Task], list[str]]:
    """The rows of every id, and the runs left out (their env kwargs change the episodes).

    On ids with unknowns the baselines are scored at array level
    (:func:`train.evaluation.uncertain_report.evaluate_uncertain`), not as tasks.
    """
    tasks: list[_Task] = []
    left_out: list[str] = []
    for env_id in ids:
        if env_id not in uncertain_ids:
            tasks += [
                _Task(env_id, "baseline", spec) for spec in baseline_specs(env_id)[1].values()
            ]
        for run in runs:
            if run.env_id != env_id:
                continue
            if any(k in run.env_kwargs for k in ("scenario", *SCENARIO_KWARGS)):
                left_out.append(
                    f"{run.path} (its env kwargs change the scenario, so not the same episodes)"
                )
                continue
            tasks.append(_Task(env_id, "agent", run))
    return tasks, left_out


def _baseline_row(spec: Any, env_id: str, n: int, seed: int) -> Row:
    b = evaluate_baseline(spec, env_id, n, seed)
    row = Row(
        spec.name,
        "baseline",
        spec.form,
        b.rollout,
        b.design_time,
        b.scored_on,
        description=spec.description,
    )
    if _has_outliers(env_id):
        row.unclipped_db = _unclipped_db(spec, paired_estimate_id(env_id), n, seed)
    return row


def _evaluate(
    tasks: list[_Task], ids: list[str], n: int, seed: int, progress: bool, bad: list[SkippedRun]
) -> dict[str, list[Row]]:
    """Every task's row, by id; a run that fails is added to ``bad`` with its reason.

    A baseline is evaluated once per Estimate id: a Gain id and its paired
    Estimate id share the rows (same episodes).
    """
    tables: dict[str, list[Row]] = {env_id: [] for env_id in ids}
    cache: dict[tuple[str, str], Row] = {}
    bar = tqdm(tasks, desc="report", unit="estimator", disable=not progress, file=sys.stderr)
    for task in bar:
        bar.set_postfix_str(f"{task.env_id.split('/')[-1]}: {task.label}")
        if task.kind == "baseline":
            key = (paired_estimate_id(task.env_id), task.item.name)
            if key not in cache:
                cache[key] = _baseline_row(task.item, task.env_id, n, seed)
            c = cache[key]
            tables[task.env_id].append(
                Row(
                    c.estimator,
                    c.kind,
                    c.form,
                    c.rollout,
                    c.time_s,
                    c.scored_on,
                    c.description,
                    unclipped_db=c.unclipped_db,
                )
            )
            continue
        try:
            tables[task.env_id].append(_agent_row(task.item, task.env_id, n, seed))
        except (CLIError, ValueError, TypeError, RuntimeError) as err:
            reason = str(err).strip().splitlines()[0] if str(err).strip() else repr(err)
            print(
                f"obsgym report: warning: skipped run {task.item.path}: {reason}", file=sys.stderr
            )
            bad.append(SkippedRun(task.item.path, reason))
    bar.close()
    return tables


def _preamble(
    title: str,
    intro: list[str],
    no_runs: bool,
    where_runs: str,
    now: str,
    n_episodes: int,
    seed: int,
) -> list[str]:
    """The title, the intro and what every table measures."""
    return [
        f"# {md(title)}",
        "",
        *intro,
        *(
            [
                f"**No trained runs were found** ({where_runs}): "
                "this report covers the analytic baselines only. Train an agent with "
                "`obsgym train` (or run `obsgym report --quick`).",
                "",
            ]
            if no_runs
            else []
        ),
        f"Generated {now}. Every estimator of a table ran on the same {n_episodes} episodes "
        f"(episode i is `reset(seed={seed} + i)`, seeds {seed}..{seed + n_episodes - 1}) "
        "through the same rollout code (SB3's `evaluate_policy`; baselines act through "
        "`train.evaluation.policies.BaselinePolicy`). The true state trajectories of all rows "
        "were checked equal.",
        "",
        "MSE dB = `10 log10(mean_i r_i)` with "
        "`r_i = sum_k ||x[k] - x_hat[k|k]||^2 / sum_k mse_ref[k]` "
        "for episode i (0 dB = `mse_ref`, the analytic MMSE of the covariance-matched Kalman "
        "filter; on ids with unknowns (Mismatch, NoiseShift, RandomPlant) that of the "
        "clairvoyant Kalman filter, which knows each episode's plant and noise); "
        "the 95% CI is Student-t over episodes on the ratio scale "
        "(`baselines.metrics.db_summary`). "
        "Δ vs kalman is `10 log10(mean r / mean r_kalman)` on the same episodes with a paired "
        "(ratio-estimator) 95% CI; Δ vs best baseline likewise against the baseline of lowest MSE "
        "in the table. Design time: `spec.build()` of a baseline (all sampling phases "
        "used); training time: wall time of `obsgym train` (including its evaluations).",
        "",
    ]


def _rank(rows: list[Row]) -> None:
    """Fill each row's summary, its paired Δ vs kalman, and the agents' Δ vs best baseline."""
    for r in rows:
        r.summary = summarize(r.rollout)
    kalman = next((r for r in rows if r.estimator == "kalman"), None)
    for r in rows:
        if kalman is not None and r is not kalman:
            r.paired = paired_db(r.rollout.ratios(), kalman.rollout.ratios())
    base = [r for r in rows if r.kind == "baseline" and np.isfinite(r.summary["mse_db"])]
    best = min(base, key=lambda r: r.summary["mse_db"]) if base else None
    for r in rows:
        if best is not None and r.kind == "agent":
            delta = paired_db(r.rollout.ratios(), best.rollout.ratios())
            r.vs_best = {"baseline": best.estimator, **delta}


def _id_notes(env_id: str, rows: list[Row], robust: bool, outliers: bool) -> list[str]:
    """The paragraphs above an id's table: the id, and how its columns are measured."""
    info = env_info(env_id)
    ref0 = rows[0].rollout
    lines = [
        f"## {md(env_id)}",
        "",
        f"{info.plant}; sensing: {info.sensing}; noise: {info.noise}; action: {info.kind}; "
        f"reference estimate in info: {info.reference}. Mean mse_ref per state "
        f"{np.nanmean(ref0.mse_ref) / ref0.x.shape[2]:.4g}.",
        "",
    ]
    if info.kind == "gain":
        lines += [
            f"Baselines are estimators, not gain policies: they are scored on "
            f"`{paired_estimate_id(env_id)}` (same scenario and seeds, so the same episodes, "
            "checked); agents act in this Gain env.",
            "",
        ]
    if outliers:
        lines += [
            "Under outliers the Estimate env clips estimates at `action_scale * x_scale` "
            "(6 state scales by default; 8 on Robust ids): the MSE column is what the env "
            "scored (clipped); "
            "'unclipped dB' is the baseline's own `runner.filter` output on the same episodes.",
            "",
        ]
    if robust:
        lines += [
            "l2 gain: per episode `sqrt(sum_k ||e[k]||^2 / sum_k ||[w[k], v[k]]||^2)` "
            "(physical disturbances from `info['disturbance']`), max over episodes.",
            "",
        ]
    return lines


def _traces(rows: list[Row]) -> list[Trace]:
    """The rows drawn on the first episode: the agents, kalman, and the best other baseline."""
    shown = [r for r in rows if r.kind == "agent" or r.estimator == "kalman"]
    others = sorted(
        (r for r in rows if r not in shown and np.isfinite(r.summary["mse_db"])),
        key=lambda r: r.summary["mse_db"],
    )
    shown += others[:1]
    return [
        Trace(r.estimator, r.kind, r.rollout.x[0], r.rollout.x_hat[0], r.rollout.mse_ref[0])
        for r in shown
    ]


def _bars(rows: list[Row]) -> list[Bar]:
    return [
        Bar(
            r.estimator,
            r.kind,
            r.summary["mse_db"],
            r.summary["ci_low_db"],
            r.summary["ci_high_db"],
        )
        for r in rows
    ]


def _agents_block(
    env_id: str, rows: list[Row], ids: list[str], runs: list[SavedRun], out: Path
) -> tuple[list[str], list[SeedGroup]]:
    """The results across seeds of an id's agents (:mod:`train.evaluation.aggregate`)."""
    groups = seed_groups(env_id, rows, runs)
    return report_sections(env_id, groups, out), groups


def _id_section(
    env_id: str, rows: list[Row], ids: list[str], runs: list[SavedRun], out: Path
) -> tuple[list[str], list[SeedGroup]]:
    """An id without unknowns: notes, the table, descriptions, plots, results across seeds."""
    _check_same_episodes(env_id, rows)
    _rank(rows)
    robust, outliers = _is_robust(env_id), _has_outliers(env_id)
    lines = _id_notes(env_id, rows, robust, outliers)
    if not any(r.kind == "agent" for r in rows):
        lines += [_no_agent_note(env_id, ids, runs), ""]
    lines += _table(env_id, rows, robust, outliers)
    lines.append("")
    lines += [f"- {md(r.estimator)}: {md(r.description)}" for r in rows if r.description]
    lines.append("")
    ro = rows[0].rollout
    files = id_plots(env_id, _traces(rows), _bars(rows), int(ro.seeds[0]), ro.n_episodes, out)
    lines += [f"![{f}]({f})" for f in files]
    lines.append("")
    more, groups = _agents_block(env_id, rows, ids, runs, out)
    return lines + more, groups


def _uncertain_id_section(
    env_id: str,
    rows: list[Row],
    ids: list[str],
    runs: list[SavedRun],
    n: int,
    seed: int,
    out: Path,
) -> tuple[list[str], list[SeedGroup], UncertainTable]:
    """An id with unknowns: every baseline and bound at array level, the agents' rollouts.

    The table and the theta plot are :func:`train.evaluation.uncertain_report.uncertain_section`;
    then the plots of every id, and the results across seeds.
    """
    for r in rows:
        r.summary = summarize(r.rollout)
    agents = [
        AgentScores(
            r.estimator, r.rollout.ratios(), r.time_s, r.rollout.wall_time, r.rollout.x_hat[0]
        )
        for r in rows
    ]
    table = uncertain_report.evaluate_uncertain(env_id, n, seed, agents)
    assert table.first_x is not None and table.first_mse_ref is not None
    for r in rows:
        x = r.rollout.x[0]
        ok = np.isfinite(x)
        if not np.allclose(x[ok], table.first_x[ok], rtol=1e-9, atol=1e-9):
            raise RuntimeError(
                f"{env_id}: {r.estimator} did not see the same episodes as the baselines "
                "(same seeds must give the same true states)"
            )
        scored = table.row(r.estimator)
        if scored is not None:  # the agent's paired numbers, as the table shows them
            r.paired, r.vs_best, r.gap_closed = scored.paired, scored.vs_best, scored.gap_closed
    lines = uncertain_report.uncertain_section(table, out)
    best = table.best_baseline()
    shown = [r for r in table.rows if r.kind == "agent" or r.name in ("kalman", "kalman_oracle")]
    if best is not None and best not in shown:
        shown.append(best)
    traces = [
        Trace(r.name, r.kind, table.first_x, r.first_x_hat, table.first_mse_ref)
        for r in shown
        if r.first_x_hat is not None
    ]
    bars = [
        Bar(r.name, r.kind, r.summary.mean_db, r.summary.ci_low_db, r.summary.ci_high_db)
        for r in table.rows
        if r.summary is not None
    ]
    if not rows:
        lines += [_no_agent_note(env_id, ids, runs), ""]
    files = id_plots(env_id, traces, bars, seed, n, out)
    lines += [f"![{f}]({f})" for f in files]
    lines.append("")
    more, groups = _agents_block(env_id, rows, ids, runs, out)
    return lines + more, groups, table


def _closing(left_out: list[str], bad: list[SkippedRun]) -> list[str]:
    """The runs left out or skipped, and the files written."""
    lines: list[str] = []
    if left_out:
        lines += ["## Runs left out", "", *[f"- {md(s)}" for s in left_out], ""]
    if bad:
        lines += [
            "## Skipped runs",
            "",
            "These run folders could not be loaded or evaluated and are not in the tables:",
            "",
            *[f"- {md(s.path)}: {md(s.reason)}" for s in bad],
            "",
        ]
    return [
        *lines,
        "Files: `results.csv` and `results.json` (every number above), `episodes.csv` "
        "(per-episode MSE, reference, l2 gain, peak error).",
        "",
    ]


# --------------------------------------------------------------------------- report
def run_report(
    env_ids: list[str] | None = None,
    runs_dir: Path | str = "runs",
    models: list[str] | None = None,
    out_dir: Path | str = "reports/latest",
    n_episodes: int = 500,
    seed: int = REPORT_SEED,
    checkpoint: str = "final",
    progress: bool = True,
    title: str = "obsgym report",
    intro: list[str] | None = None,
    trust_pickle: bool = False,
    trust: bool = False,
) -> Path:
    """Evaluate baselines and models on ``env_ids``, write the report; returns ``report.md``.

    ``trust`` admits the wrapper and callback names of run folders outside
    :data:`train.config.ALLOWED_NAMES` (``--trust-code``).

    A run that cannot be loaded or evaluated (a truncated model, an unreadable
    ``config.yml``, a pickle-based run without ``trust_pickle``, ...) is
    skipped with a one-line warning on stderr and listed in a "Skipped runs"
    section; the report is written all the same.

    Raises
    ------
    NoRunReportedError
        After writing the report, if runs were found but every one was skipped.
    EpisodeMemoryError
        Before any work, if ``n_episodes`` episodes of an id do not fit in memory.
    """
    if n_episodes < 2:
        raise CLIError(f"episodes must be >= 2 (a confidence interval needs two); got {n_episodes}")
    requested = [resolve_env_id(e) for e in env_ids] if env_ids else None
    for env_id in requested or []:
        check_episode_memory(env_id, n_episodes)
    runs, bad = _collect_runs(runs_dir, models, checkpoint, trust_pickle, trust)
    for skip in bad:
        print(f"obsgym report: warning: skipped run {skip.path}: {skip.reason}", file=sys.stderr)
    where = "in the --model folders" if models else f"under {runs_dir}"
    if not runs and not bad:
        print(
            f"obsgym report: no trained runs found {where}; the report covers the baselines only",
            file=sys.stderr,
        )
    ids = requested or sorted({r.env_id for r in runs}) or list(DEFAULT_IDS)
    for env_id in ids if requested is None else []:
        check_episode_memory(env_id, n_episodes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    uncertain_ids = {env_id for env_id in ids if uncertain_report.is_uncertain(env_id)}
    tasks, left_out = _plan(ids, runs, uncertain_ids)
    tables = _evaluate(tasks, ids, n_episodes, seed, progress, bad)

    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    where_md = "in the --model folders" if models else f"under `{md(runs_dir)}`"
    sections = _preamble(title, intro or [], not runs and not bad, where_md, now, n_episodes, seed)
    groups: list[SeedGroup] = []
    uncertain: dict[str, UncertainTable] = {}
    for env_id in ids:
        if env_id in uncertain_ids:
            lines, id_groups, uncertain[env_id] = _uncertain_id_section(
                env_id, tables[env_id], ids, runs, n_episodes, seed, out
            )
        else:
            lines, id_groups = _id_section(env_id, tables[env_id], ids, runs, out)
        sections += lines
        groups += id_groups
    sections += _closing(left_out, bad)
    meta = {
        "generated": now,
        "n_episodes": n_episodes,
        "seeds": [seed, seed + n_episodes - 1],
        "ids": ids,
        "runs": [str(r.path) for r in runs],
        "skipped": left_out,
        "skipped_runs": [{"path": str(s.path), "reason": s.reason} for s in bad],
        "command": " ".join(sys.argv),
    }
    _write_files(out, tables, uncertain, meta, sections)
    write_group_rows(out, groups)
    if bad and not any(r.kind == "agent" for rows in tables.values() for r in rows):
        raise NoRunReportedError(
            f"every run was skipped ({len(bad)}; see the warnings above); "
            f"the baselines-only report is in {out / 'report.md'}"
        )
    return out / "report.md"


def quick_report(
    out_dir: Path | str = "reports/quick",
    n_episodes: int | None = None,
    seed: int = REPORT_SEED,
    timesteps: int | None = None,
    progress: bool = True,
) -> Path:
    """The main job: train PPO on ``obsgym/LTIGain-v0`` (shipped hyperparameters), then report.

    The run goes to ``<out_dir>/runs/``; the report covers :data:`QUICK_IDS`
    with every applicable baseline and the new agent (``n_episodes`` default 300).
    """
    out = Path(out_dir)
    check_episode_memory(QUICK_IDS[0], n_episodes or 300)
    config = resolve_run_config("ppo", QUICK_IDS[0], timesteps=timesteps, seed=0)
    print(
        f"obsgym report --quick: training PPO on {QUICK_IDS[0]} for {config.n_timesteps} steps "
        f"(train/hyperparams/ppo.yml [{config.hyperparams_key}], 1 torch thread)",
        flush=True,
    )
    t0 = time.perf_counter()
    run = train_run(config, out / "runs", progress=progress, command="obsgym report --quick")
    print(f"trained in {time.perf_counter() - t0:.1f} s; run saved in {run.run_dir}", flush=True)
    intro = [
        f"The main job (`obsgym report --quick`): a PPO agent trained on the spot on "
        f"`{QUICK_IDS[0]}` "
        f"({config.n_timesteps} steps, shipped hyperparameters, seed 0, run "
        f"{md(run.run_dir)}) against every applicable analytic baseline.",
        "",
    ]
    return run_report(
        env_ids=list(QUICK_IDS),
        models=[str(run.run_dir)],
        out_dir=out,
        n_episodes=n_episodes or 300,
        seed=seed,
        progress=progress,
        title="obsgym quick report",
        intro=intro,
    )
