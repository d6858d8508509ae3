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
  ``<id>_error.png`` (error norms), ``<id>_mse_db.png`` (bar chart);
- ``results.csv`` / ``results.json`` (every number of the tables) and
  ``episodes.csv`` (per-episode MSE, reference, l2 gain and peak error).

Baselines are estimators: on a Gain id they are scored on its paired Estimate
id (same scenario and seeds, hence the same episodes; checked). The Estimate
env clips estimates at ``action_scale * x_scale``; under outliers this can
change a baseline's score, so Outlier tables also give each baseline's
unclipped MSE from ``runner.filter`` on the same episodes.
"""

from __future__ import annotations

import csv
import datetime
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from baselines.errors import ObsGymError
from obsgym.envs._base import SCENARIO_KWARGS
from train.config import CLIError, env_info, paired_estimate_id, resolve_env_id
from train.evaluation.aggregate import SeedGroup, report_sections, seed_groups, write_group_rows
from train.evaluation.evaluate import (
    REPORT_SEED,
    SavedRun,
    SkippedRun,
    baseline_specs,
    evaluate_baseline,
    load_run,
    scan_runs,
)
from train.evaluation.rollout import Rollout, paired_db, summarize
from train.io import slug, write_json

__all__ = ["DEFAULT_IDS", "QUICK_IDS", "NoRunReportedError", "Row", "quick_report", "run_report"]

#: The ids of ``obsgym report --quick`` (the agent is trained on the first).
QUICK_IDS = ("obsgym/LTIGain-v0", "obsgym/LTIEstimate-v0")

DEFAULT_IDS = QUICK_IDS


@dataclass
class Row:
    """One estimator on one id."""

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


def _has_outliers(env_id: str) -> bool:
    import gymnasium as gym

    from obsgym.outliers import NoOutliers

    env = gym.make(paired_estimate_id(env_id))
    try:
        return not isinstance(env.unwrapped.scenario.outliers, NoOutliers)  # type: ignore[attr-defined]
    finally:
        env.close()


def _is_robust(env_id: str) -> bool:
    return env_info(env_id).scenario == "robust"


def _unclipped_db(spec: Any, est_id: str, n: int, seed: int) -> float:
    """A baseline's MSE dB from ``runner.filter`` on the same episodes (no action clipping)."""
    from baselines.metrics import db_summary
    from train.sb3.vec_env import NativeVecEnv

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
    from train.evaluation.evaluate import evaluate_run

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
            f"{run.algo} trained {run.result.get('timesteps', run.config.get('n_timesteps'))} "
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


# ---------------------------------------------------------------------------- plots
def _plots(env_id: str, rows: list[Row], out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = slug(env_id)
    shown = [r for r in rows if r.kind == "agent" or r.estimator == "kalman"]
    others = sorted(
        (r for r in rows if r not in shown and np.isfinite(r.summary["mse_db"])),
        key=lambda r: r.summary["mse_db"],
    )
    shown += others[:1]
    files = []

    T = min(rows[0].rollout.x.shape[1], 120)  # the first steps: a whole episode is too dense
    episode_seed = int(rows[0].rollout.seeds[0])
    n = rows[0].rollout.x.shape[2]
    # Small multiples: one panel per estimator, its own error x - x_hat per state,
    # on a shared axis, against the Kalman reference's RMS error (a band).
    band = np.sqrt(rows[0].rollout.mse_ref[0, :T] / n)
    steps = np.arange(T)
    colors = [f"C{i}" for i in range(n)]
    fig, axes = plt.subplots(
        len(shown), 1, figsize=(9, 1.9 * len(shown) + 0.9), sharex=True, sharey=True, squeeze=False
    )
    errs = [r.rollout.x[0, :T] - r.rollout.x_hat[0, :T] for r in shown]
    peaks = [float(np.nanmax(np.abs(e))) if np.isfinite(e).any() else 0.0 for e in errs]
    # A shared scale, capped so that one diverging estimator does not flatten the others.
    cap = 10 * max(peaks[0], float(np.nanmax(band)) if np.isfinite(band).any() else 0.0)
    lim = 1.15 * min(max(peaks), cap) if cap > 0 else 1.0
    for ax, r, err, peak in zip(axes[:, 0], shown, errs, peaks):
        ax.fill_between(steps, -band, band, color="0.85", lw=0, label="±sqrt(mse_ref / n)")
        for i in range(n):
            ax.plot(steps, err[:, i], color=colors[i], lw=1.0, label=f"x{i + 1} - x_hat{i + 1}")
        ax.axhline(0.0, color="black", lw=0.6)
        ep_db = (
            10 * np.log10(r.rollout.ratios()[0]) if np.isfinite(r.rollout.ratios()[0]) else np.inf
        )
        clipped = f" (clipped: peak {peak:.3g})" if peak > lim else ""
        ax.set_title(
            f"{r.estimator} ({r.kind}): this episode {ep_db:+.2f} dB vs mse_ref{clipped}",
            fontsize=9,
            loc="left",
        )
        ax.set_ylabel("error")
        ax.set_ylim(-lim, lim)
    axes[-1, 0].set_xlabel("step k")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle(
        f"{env_id}: estimation error per estimator, episode seed {episode_seed}, first {T} steps",
        fontsize=10,
    )
    fig.tight_layout()
    top = fig.subplotpars.top
    fig.subplots_adjust(top=top - 0.3 / fig.get_figheight())  # room for the legend
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, top + 0.2 / fig.get_figheight()),
        ncol=n + 1,
        fontsize=8,
        frameon=False,
    )
    name = f"{base}_episode.png"
    fig.savefig(out_dir / name, dpi=110)
    plt.close(fig)
    files.append(name)

    fig, ax = plt.subplots(figsize=(9, 3.2))
    for r in shown:
        ax.semilogy(np.linalg.norm(r.rollout.errors[0], axis=1), lw=1.0, label=r.estimator)
    ax.semilogy(
        np.sqrt(rows[0].rollout.mse_ref[0]), color="black", ls="--", lw=1.0, label="sqrt(mse_ref)"
    )
    ax.set_xlabel("step k")
    ax.set_ylabel("||x - x_hat||")
    ax.set_title(f"{env_id}: error norm, episode seed {int(rows[0].rollout.seeds[0])}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    name = f"{base}_error.png"
    fig.savefig(out_dir / name, dpi=110)
    plt.close(fig)
    files.append(name)

    finite = [r for r in rows if np.isfinite(r.summary["mse_db"])]
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(finite) + 1.5))
    vals = np.array([r.summary["mse_db"] for r in finite])
    lo = vals - np.array([r.summary["ci_low_db"] for r in finite])
    hi = np.array([r.summary["ci_high_db"] for r in finite]) - vals
    lo = np.where(np.isfinite(lo), lo, 0.0)
    colors = ["tab:orange" if r.kind == "agent" else "tab:blue" for r in finite]
    ax.barh(range(len(finite)), vals, xerr=[lo, hi], color=colors, capsize=3)
    ax.set_yticks(range(len(finite)), [r.estimator for r in finite], fontsize=8)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.invert_yaxis()
    ax.set_xlabel("MSE, dB vs mse_ref (0 dB = Kalman MMSE); bars: 95% CI")
    ax.set_title(f"{env_id}: {rows[0].rollout.n_episodes} episodes")
    fig.tight_layout()
    name = f"{base}_mse_db.png"
    fig.savefig(out_dir / name, dpi=110)
    plt.close(fig)
    files.append(name)
    return files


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
            r.estimator,
            r.kind,
            r.form,
            _fmt(s["mse_db"]) + (f" ({s['diverged']} diverged)" if s["diverged"] else ""),
            f"[{_fmt(s['ci_low_db'])}, {_fmt(s['ci_high_db'])}]",
            "reference row"
            if r.estimator == "kalman"
            else f"{_fmt(pd_.get('delta_db'))} "
            f"[{_fmt(pd_.get('ci_low_db'))}, {_fmt(pd_.get('ci_high_db'))}]",
            f"{_fmt(r.vs_best['delta_db'])} [{_fmt(r.vs_best['ci_low_db'])}, "
            f"{_fmt(r.vs_best['ci_high_db'])}] vs {r.vs_best['baseline']}"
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


def _write_files(
    out_dir: Path, tables: dict[str, list[Row]], meta: dict[str, Any], sections: list[str]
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
        w = csv.DictWriter(fh, fieldnames=fields)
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


def _collect_runs(
    runs_dir: Path | str,
    models: list[str] | None,
    checkpoint: str,
    trust_pickle: bool,
    trust: bool = False,
) -> tuple[list[SavedRun], list[SkippedRun]]:
    """The runs to report (models loaded, weights only) and the ones skipped, with reasons."""
    if not models:
        return scan_runs(runs_dir, checkpoint=checkpoint, trust_pickle=trust_pickle, trust=trust)
    runs, bad = [], []
    for m in models:
        try:
            run = load_run(m, checkpoint, trust_pickle=trust_pickle, trust=trust)
            run.check()
        except (CLIError, ObsGymError, OSError) as err:
            bad.append(SkippedRun(Path(m), str(err).splitlines()[0]))
            continue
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
    """
    from tqdm import tqdm

    if n_episodes < 2:
        raise CLIError(f"episodes must be >= 2 (a confidence interval needs two); got {n_episodes}")
    requested = [resolve_env_id(e) for e in env_ids] if env_ids else None
    runs, bad = _collect_runs(runs_dir, models, checkpoint, trust_pickle, trust)
    for skip in bad:
        print(f"obsgym report: warning: skipped run {skip.path}: {skip.reason}", file=sys.stderr)
    if not runs and not bad:
        where = "in the --model folders" if models else f"under {runs_dir}"
        print(
            f"obsgym report: no trained runs found {where}; the report covers the baselines only",
            file=sys.stderr,
        )
    ids = requested or sorted({r.env_id for r in runs}) or list(DEFAULT_IDS)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    skipped: list[str] = []
    tasks: list[tuple[str, str, Any]] = []
    from train.evaluation import uncertain_report  # ids with unknowns: own section

    uncertain_ids = {env_id for env_id in ids if uncertain_report.is_uncertain(env_id)}
    for env_id in ids:
        est_id, specs = baseline_specs(env_id)
        if env_id not in uncertain_ids:
            tasks += [(env_id, "baseline", spec) for spec in specs.values()]
        for run in runs:
            if run.env_id != env_id:
                continue
            if any(k in run.env_kwargs for k in ("scenario", *SCENARIO_KWARGS)):
                skipped.append(
                    f"{run.path} (its env kwargs change the scenario, so not the same episodes)"
                )
                continue
            tasks.append((env_id, "agent", run))

    tables: dict[str, list[Row]] = {env_id: [] for env_id in ids}
    cache: dict[tuple[str, str], Row] = {}
    bar = tqdm(tasks, desc="report", unit="estimator", disable=not progress, file=sys.stderr)
    for env_id, kind, item in bar:
        bar.set_postfix_str(
            f"{env_id.split('/')[-1]}: {item.name if kind == 'baseline' else item.label}"
        )
        if kind == "baseline":
            est_id = paired_estimate_id(env_id)
            key = (est_id, item.name)
            if key not in cache:
                b = evaluate_baseline(item, env_id, n_episodes, seed)
                cache[key] = Row(
                    item.name,
                    "baseline",
                    item.form,
                    b.rollout,
                    b.design_time,
                    b.scored_on,
                    description=item.description,
                )
                if _has_outliers(env_id):
                    cache[key].unclipped_db = _unclipped_db(item, est_id, n_episodes, seed)
            c = cache[key]
            tables[env_id].append(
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
        else:
            try:
                tables[env_id].append(_agent_row(item, env_id, n_episodes, seed))
            except (CLIError, ValueError, TypeError, RuntimeError) as err:
                reason = str(err).strip().splitlines()[0] if str(err).strip() else repr(err)
                print(f"obsgym report: warning: skipped run {item.path}: {reason}", file=sys.stderr)
                bad.append(SkippedRun(item.path, reason))
    bar.close()

    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M:%S")
    meta = {
        "generated": now,
        "n_episodes": n_episodes,
        "seeds": [seed, seed + n_episodes - 1],
        "ids": ids,
        "runs": [str(r.path) for r in runs],
        "skipped": skipped,
        "skipped_runs": [{"path": str(s.path), "reason": s.reason} for s in bad],
        "command": " ".join(sys.argv),
    }
    where_runs = "in the --model folders" if models else f"under `{runs_dir}`"
    sections = [
        f"# {title}",
        "",
        *(intro or []),
        *(
            [
                f"**No trained runs were found** ({where_runs}): "
                "this report covers the analytic baselines only. Train an agent with "
                "`obsgym train` (or run `obsgym report --quick`).",
                "",
            ]
            if not runs and not bad
            else []
        ),
        f"Generated {now}. Every estimator of a table ran on the same {n_episodes} episodes "
        f"(episode i is `reset(seed={seed} + i)`, seeds {seed}..{seed + n_episodes - 1}) "
        "through the "
        "same rollout code (SB3's `evaluate_policy`; baselines act through "
        "`train.evaluation.policies.BaselinePolicy`). The true state trajectories of all rows were "
        "checked equal.",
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
    groups: list[SeedGroup] = []
    for env_id in ids:
        rows = tables[env_id]
        if env_id in uncertain_ids:  # baselines at array level, dB vs the clairvoyant bound
            for r in rows:
                r.summary = summarize(r.rollout)
            agents = [(r.estimator, r.rollout.ratios()) for r in rows]
            table = uncertain_report.evaluate_uncertain(env_id, n_episodes, seed, agents)
            sections += uncertain_report.uncertain_section(table, out)
            continue
        _check_same_episodes(env_id, rows)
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
                r.vs_best = {
                    "baseline": best.estimator,
                    **paired_db(r.rollout.ratios(), best.rollout.ratios()),
                }
        info = env_info(env_id)
        robust, outl = _is_robust(env_id), _has_outliers(env_id)
        ref0 = rows[0].rollout
        sections += [
            f"## {env_id}",
            "",
            f"{info.plant}; sensing: {info.sensing}; noise: {info.noise}; action: {info.kind}; "
            f"reference estimate in info: {info.reference}. Mean mse_ref per state "
            f"{np.nanmean(ref0.mse_ref) / ref0.x.shape[2]:.4g}.",
            "",
        ]
        if info.kind == "gain":
            sections += [
                f"Baselines are estimators, not gain policies: they are scored on "
                f"`{paired_estimate_id(env_id)}` (same scenario and seeds, so the same episodes, "
                "checked); "
                "agents act in this Gain env.",
                "",
            ]
        if outl:
            sections += [
                "Under outliers the Estimate env clips estimates at `action_scale * x_scale` "
                "(6 state scales by default; 8 on Robust ids): the MSE column is what the env "
                "scored (clipped); "
                "'unclipped dB' is the baseline's own `runner.filter` output on the same episodes.",
                "",
            ]
        if robust:
            sections += [
                "l2 gain: per episode `sqrt(sum_k ||e[k]||^2 / sum_k ||[w[k], v[k]]||^2)` "
                "(physical disturbances from `info['disturbance']`), max over episodes.",
                "",
            ]
        if not any(r.kind == "agent" for r in rows):
            sections += [_no_agent_note(env_id, ids, runs), ""]
        sections += _table(env_id, rows, robust, outl)
        sections.append("")
        for r in rows:
            if r.description:
                sections.append(f"- {r.estimator}: {r.description}")
        sections.append("")
        files = _plots(env_id, rows, out)
        sections += [f"![{f}]({f})" for f in files]
        sections.append("")
        # results across seeds (train/evaluation/aggregate.py)
        id_groups = seed_groups(env_id, rows, runs)
        sections += report_sections(env_id, id_groups, out)
        groups += id_groups
    if skipped:
        sections += ["## Runs left out", "", *[f"- {s}" for s in skipped], ""]
    if bad:
        sections += [
            "## Skipped runs",
            "",
            "These run folders could not be loaded or evaluated and are not in the tables:",
            "",
            *[f"- `{s.path}`: {s.reason}" for s in bad],
            "",
        ]
    sections += [
        "Files: `results.csv` and `results.json` (every number above), `episodes.csv` "
        "(per-episode MSE, reference, l2 gain, peak error).",
        "",
    ]
    _write_files(out, tables, meta, sections)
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
    from train.run_config import resolve_run_config
    from train.sb3.train import train_run

    out = Path(out_dir)
    config = resolve_run_config("ppo", QUICK_IDS[0], timesteps=timesteps, seed=0)
    print(
        f"obsgym report --quick: training PPO on {QUICK_IDS[0]} for {config['n_timesteps']} steps "
        f"(train/hyperparams/ppo.yml [{config['hyperparams_key']}], 1 torch thread)",
        flush=True,
    )
    t0 = time.perf_counter()
    run = train_run(config, out / "runs", progress=progress, command="obsgym report --quick")
    print(f"trained in {time.perf_counter() - t0:.1f} s; run saved in {run.run_dir}", flush=True)
    intro = [
        f"The main job (`obsgym report --quick`): a PPO agent trained on the spot on "
        f"`{QUICK_IDS[0]}` "
        f"({config['n_timesteps']} steps, shipped hyperparameters, seed 0, run `{run.run_dir}`) "
        f"against every applicable analytic baseline.",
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
