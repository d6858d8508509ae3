"""Results across seeds: runs grouped by (id, algorithm, configuration), rliable statistics.

One seed of one configuration says little about an RL estimator; the RL reporting standard (Agarwal
et al., "Deep RL at the edge of the statistical precipice", NeurIPS 2021, and its library rliable)
is several seeds with interval estimates. For every id of a report, the agent rows whose runs share
the algorithm and the resolved configuration (the run's ``config.yml`` hyperparameters, env kwargs
and budget included; the seed excluded) form a group. Per group, over the runs' report MSE dB (each
run scored on the same report episodes):

- the mean and the interquartile mean (IQM: the mean of the middle 50 % of the runs,
  ``scipy.stats.trim_mean(x, 0.25)``, rliable's ``aggregate_iqm``), each with a 95 %
  stratified-bootstrap confidence interval (:func:`stratified_bootstrap_ci`: runs resampled with
  replacement within each task, here the group's one id; percentile interval of the empirical
  bootstrap distribution, 2000 resamples, fixed seed); no interval for a single seed;
- the number of seeds;
- ``<id>_seeds.png``: each seed's point with the group's mean and IQM (with CIs);
- ``<id>_learning_curves.png``: validation dB against training steps from each
  run's ``eval_history.json``: with several seeds the across-seed mean and its
  stratified-bootstrap band over seeds; with one seed the run's own validation
  points, each with its 95 % CI over that evaluation's validation episodes (the
  title says which band is drawn; none is promised where none is drawn).

:func:`seed_groups` builds the groups, :func:`report_sections` the Markdown and
the plots, :func:`group_records` adds one row per group to ``results.csv`` and
``results.json`` (the per-run rows stay, their group named).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from train.evaluation.render import _plt, fmt, md, save_figure
from train.io import jsonable, slug
from train.runs.config import RunConfig

__all__ = [
    "BOOTSTRAP_REPS", "SeedGroup", "config_key", "group_records", "iqm", "learning_curve",
    "report_sections", "seed_groups", "stratified_bootstrap_ci",
]  # fmt: skip

FloatArray = NDArray[np.float64]

#: Bootstrap resamples of every interval (rliable's ``get_interval_estimates`` default).
BOOTSTRAP_REPS = 2000
#: Seed of the bootstrap generator (reports are reproducible).
BOOTSTRAP_SEED = 0


# ------------------------------------------------------------------- statistics
def iqm(scores: ArrayLike, axis: int | None = None) -> Any:
    """Interquartile mean: the mean after cutting ``floor(n / 4)`` scores at each end.

    Parameters
    ----------
    scores : array_like, shape (..., n, ...)
    axis : int, optional
        The axis to reduce (None: all scores flattened).

    Returns
    -------
    float or ndarray
        ``scipy.stats.trim_mean(scores, 0.25, axis)`` (rliable's ``aggregate_iqm``).
    """
    x = np.asarray(scores, dtype=float)
    if axis is None:
        x, axis = x.reshape(-1), 0
    x = np.sort(np.moveaxis(x, axis, -1), axis=-1)
    n = x.shape[-1]
    if n == 0:
        raise ValueError("scores must hold at least one value; got none")
    cut = n // 4
    return np.mean(x[..., cut : n - cut], axis=-1)


def stratified_bootstrap_ci(
    scores: ArrayLike, statistic: Callable[..., Any] = iqm, *, reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95, seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float, FloatArray]:  # fmt: skip
    """Percentile confidence interval of ``statistic`` by the stratified bootstrap (rliable).

    Each resample draws, for every task (column) independently, ``n_runs`` runs with replacement
    from that task's runs, and evaluates ``statistic`` over the whole resampled ``(n_runs,
    n_tasks)`` matrix. The interval is the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2``
    quantiles of the bootstrap distribution (empirical quantiles: ``method="inverted_cdf"``, so an
    infinite score, a diverged run, needs no interpolation).

    Parameters
    ----------
    scores : array_like, shape (n_runs,) or (n_runs, n_tasks)
        One score per run and task.
    statistic : callable
        ``statistic(x, axis=1)`` on a stack of resamples of shape ``(reps, n_runs * n_tasks)``
        (flattened per resample) returns ``(reps,)``; :func:`iqm` and ``np.mean`` qualify.
    reps : int
    confidence : float
        In (0, 1).
    seed : int

    Returns
    -------
    low, high : float
    boot : ndarray, shape (reps,)
        The bootstrap distribution.
    """
    x = np.asarray(scores, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"scores must have shape (n_runs,) or (n_runs, n_tasks); got {x.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    if reps < 1:
        raise ValueError(f"reps must be >= 1; got {reps}")
    n_runs, n_tasks = x.shape
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n_runs, size=(reps, n_runs, n_tasks))
    resampled = np.take_along_axis(x[None, :, :], idx, axis=1)  # (reps, n_runs, n_tasks)
    boot = np.asarray(statistic(resampled.reshape(reps, -1), axis=1), dtype=float)
    alpha = (1 - confidence) / 2
    lo, hi = np.quantile(boot, [alpha, 1 - alpha], method="inverted_cdf")
    return float(lo), float(hi), boot


# ---------------------------------------------------------------------- groups
def config_key(config: RunConfig) -> str:
    """Eight hex digits naming a run's configuration (algorithm, id, hyperparameters; no seed)."""
    what = {"algo": config.algo, "env_id": config.env_id, "hyperparams": config.hyperparams}
    text = json.dumps(jsonable(what), sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def _describe(config: RunConfig) -> str:
    over = config.overrides.get("hyperparams") or {}
    env_kw = config.overrides.get("env_kwargs") or {}

    def pairs(d: dict[str, Any]) -> str:
        return " ".join(f"{k}={json.dumps(v)}" for k, v in sorted(d.items()))

    parts = [f"{config.n_timesteps} steps"]
    parts += [pairs(over)] if over else []
    parts += [f"env {pairs(env_kw)}"] if env_kw else ["shipped hyperparameters"] if not over else []
    return "; ".join(parts)


@dataclass
class SeedGroup:
    """The runs of one (id, algorithm, configuration) and their across-seed statistics."""

    env_id: str
    algo: str
    key: str
    description: str
    labels: list[str]
    seeds: list[int]
    run_dirs: list[Path]
    scores_db: FloatArray
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """``<algo> [<key>]``: the group's row name in tables and results.csv."""
        return f"{self.algo} [{self.key}]"

    @property
    def n_seeds(self) -> int:
        return len(self.seeds)

    def compute(self) -> None:
        """Fill :attr:`stats` (mean, IQM and their stratified-bootstrap 95 % CIs)."""
        x = self.scores_db
        self.stats = {"mean_db": float(np.mean(x)), "iqm_db": float(iqm(x))}
        several = self.n_seeds >= 2
        for name, statistic in (("mean", np.mean), ("iqm", iqm)):
            lo, hi = stratified_bootstrap_ci(x, statistic)[:2] if several else (math.nan,) * 2
            self.stats.update({f"{name}_ci_low_db": lo, f"{name}_ci_high_db": hi})


def seed_groups(env_id: str, rows: Sequence[Any], runs: Sequence[Any]) -> list[SeedGroup]:
    """The groups of the agent rows of one report table.

    Parameters
    ----------
    env_id : str
    rows : sequence of train.evaluation.engine.Row
        The rows of the table; agent rows are matched to runs by label.
    runs : sequence of train.evaluation.runs.SavedRun
    """
    by_label = {r.label: r for r in runs}
    groups: dict[tuple[str, str], SeedGroup] = {}
    for row in rows:
        run = by_label.get(row.name) if row.kind == "agent" else None
        if run is None:
            continue
        key = config_key(run.config)
        if (g := groups.get((run.algo, key))) is None:
            g = groups[(run.algo, key)] = SeedGroup(env_id, run.algo, key, _describe(run.config),
                                                    [], [], [], np.empty(0))  # fmt: skip
        g.labels.append(row.name)
        g.seeds.append(run.config.seed)
        g.run_dirs.append(Path(run.path))
        g.scores_db = np.append(g.scores_db, float(row.summary["mse_db"]))
    out = sorted(groups.values(), key=lambda g: (g.algo, g.key))
    for g in out:
        g.compute()
    return out


# -------------------------------------------------------------- learning curves
#: Two evaluations closer than this share of the run's last step are one point (the later).
MERGE_SHARE = 0.01


def _db(v: Any) -> float:
    return float("inf") if v in (None, "inf") else float("nan") if v == "nan" else float(v)


def _history(run_dir: Path) -> dict[int, tuple[float, float, float]]:
    """``timesteps -> (mse_db, ci_low_db, ci_high_db)`` of a run's evaluations.

    The last evaluation of a step wins, and so does the later of two evaluations
    closer than :data:`MERGE_SHARE` of the last step (a final evaluation one
    rollout after the last periodic one: the curve ends in one point, not in a
    vertical segment). The CI is NaN where the history does not record it.
    """
    path = run_dir / "eval_history.json"
    if not path.is_file():
        return {}
    rows = json.loads(path.read_text(encoding="utf-8"))
    out = {int(r["timesteps"]): (_db(r.get("mse_db")), _db(r.get("ci_low_db", "nan")),
                                 _db(r.get("ci_high_db", "nan"))) for r in rows}  # fmt: skip
    steps = sorted(out)
    if steps:
        gap = MERGE_SHARE * steps[-1]
        for a, b in itertools.pairwise(steps):
            if b - a < gap:
                del out[a]
    return out


def learning_curve(run_dirs: Sequence[Path]) -> tuple[FloatArray, ...]:
    """Validation curve: steps, mean dB, and its 95 % band (low, high).

    Only the steps every run evaluated at are kept (runs of one configuration evaluate at the same
    steps). With several runs the band is the stratified-bootstrap interval of the across-seed
    mean; with one run it is each evaluation's own CI over its validation episodes (NaN where the
    history does not record one: no band).

    Returns
    -------
    steps, mean, low, high : ndarray, shape (n_steps,)
    """
    hist = [_history(Path(d)) for d in run_dirs]
    common = sorted(set.intersection(*(set(h) for h in hist))) if hist else []
    steps = np.array(common, dtype=float)
    # (n_runs, n_steps, 3): mse_db, ci_low_db, ci_high_db
    vals = np.array([[h[s] for s in common] for h in hist], dtype=float)
    vals = vals.reshape(len(hist), len(common), 3)
    if vals.size == 0:
        return steps, np.empty(0), np.empty(0), np.empty(0)
    mean = vals[:, :, 0].mean(axis=0)
    if len(hist) < 2:
        return steps, mean, vals[0, :, 1].copy(), vals[0, :, 2].copy()
    band = np.array([stratified_bootstrap_ci(v, np.mean)[:2] for v in vals[:, :, 0].T])
    return steps, mean, band[:, 0], band[:, 1]


def _curve_title(env_id: str, curves: list[tuple[SeedGroup, Any]]) -> str:
    """What the learning-curve figure draws, band included only where one is drawn."""
    banded = [g for g, c in curves if np.isfinite(c[2]).any() and np.isfinite(c[3]).any()]
    several = any(g.n_seeds > 1 for g in banded)
    single = any(g.n_seeds == 1 for g in banded)
    if not banded:
        what = "validation MSE (no interval recorded)"
    elif several and single:
        what = "mean over seeds with a 95% bootstrap band; one seed: 95% CI per evaluation"
    elif several:
        what = "mean over seeds with its 95% stratified-bootstrap band"
    else:
        what = "one seed, 95% CI of each evaluation over its validation episodes"
    return f"{env_id}: learning curves, {what}"


# -------------------------------------------------------------------- report
def _plots(env_id: str, groups: list[SeedGroup], out_dir: Path) -> list[str]:
    plt = _plt()
    base = slug(env_id)
    files = []
    fig, ax = plt.subplots(figsize=(9, 0.6 * len(groups) + 1.6))
    for i, g in enumerate(groups):
        finite = np.isfinite(g.scores_db)
        jitter = np.linspace(-0.15, 0.15, len(g.scores_db)) if g.n_seeds > 1 else np.zeros(1)
        ax.scatter(g.scores_db[finite], i + jitter[finite], color="tab:gray", s=18, zorder=3,
                   label="one seed" if i == 0 else None)  # fmt: skip
        for stat, dy, color in (("mean", -0.3, "tab:orange"), ("iqm", 0.3, "tab:green")):
            v = g.stats[f"{stat}_db"]
            lo, hi = g.stats[f"{stat}_ci_low_db"], g.stats[f"{stat}_ci_high_db"]
            err = [[v - lo], [hi - v]] if np.isfinite(lo) and np.isfinite(hi) else None
            if np.isfinite(v):
                ax.errorbar(v, i + dy, xerr=err, fmt="D", color=color, capsize=3,
                            label=(f"{stat.upper()} (95% CI)" if i == 0 else None))  # fmt: skip
    ax.set_yticks(range(len(groups)), [f"{g.name} (n={g.n_seeds})" for g in groups], fontsize=8)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.invert_yaxis()
    ax.set_xlabel("report MSE, dB vs mse_ref; CIs: stratified bootstrap over seeds")
    ax.set_title(f"{env_id}: results across seeds")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    files.append(save_figure(fig, out_dir / f"{base}_seeds.png"))

    curves = [(g, learning_curve(g.run_dirs)) for g in groups]
    curves = [(g, c) for g, c in curves if c[0].size]
    if curves:
        fig, ax = plt.subplots(figsize=(9, 4))
        for g, (steps, mean, low, high) in curves:
            (line,) = ax.plot(steps, mean, lw=1.4, marker=".", label=f"{g.name} (n={g.n_seeds})")
            ok = np.isfinite(low) & np.isfinite(high)
            ax.fill_between(steps[ok], low[ok], high[ok], color=line.get_color(), alpha=0.2)
        ax.axhline(0.0, color="black", lw=0.8)
        ax.set_xlabel("training steps")
        ax.set_ylabel("validation MSE, dB vs mse_ref")
        ax.set_title(_curve_title(env_id, curves), fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        files.append(save_figure(fig, out_dir / f"{base}_learning_curves.png"))
    return files


def report_sections(env_id: str, groups: list[SeedGroup], out_dir: Path) -> list[str]:
    """The Markdown of one id's groups (a table and the plots); empty without agents."""
    if not groups:
        return []
    lines = [
        f"### {md(env_id)}: results across seeds",
        "",
        "Agent runs grouped by algorithm and configuration (seed excluded). Over the runs' "
        "report MSE dB (lower is better; 0 dB = mse_ref): mean and IQM (mean of the middle "
        f"50 % of seeds) with 95 % stratified-bootstrap CIs ({BOOTSTRAP_REPS} resamples of "
        "the seeds, percentile interval; rliable's method); no CI for one seed.",
        "",
        "| group | configuration | seeds | mean dB (95% CI) | IQM dB (95% CI) | per seed |",
        "|---|---|---|---|---|---|",
    ]
    for g in groups:
        s = g.stats
        per_seed = ", ".join(f"{seed}: {fmt(v)}" for seed, v in zip(g.seeds, g.scores_db))
        lines.append(
            f"| {md(g.name)} | {md(g.description)} | {g.n_seeds} | "
            f"{fmt(s['mean_db'])} [{fmt(s['mean_ci_low_db'])}, {fmt(s['mean_ci_high_db'])}] | "
            f"{fmt(s['iqm_db'])} [{fmt(s['iqm_ci_low_db'])}, {fmt(s['iqm_ci_high_db'])}] | "
            f"{per_seed} |"
        )
    lines.append("")
    lines += [f"![{f}]({f})" for f in _plots(env_id, groups, out_dir)]
    lines.append("")
    return lines


#: The columns a group adds to ``results.csv``.
GROUP_FIELDS = ("group", "n_seeds", "seeds", "iqm_db", "mean_ci_low_db", "mean_ci_high_db",
                "iqm_ci_low_db", "iqm_ci_high_db")  # fmt: skip


def group_records(records: list[dict[str, Any]], groups: list[SeedGroup]) -> list[dict[str, Any]]:
    """``records`` (rows of ``results.csv``) with their group named, then one row per group.

    A group row has kind ``group``; its ``mse_db`` is the across-seed mean, and ``run_dirs``
    and ``scores_db`` list its runs (``results.json``).
    """
    member = {(g.env_id, label): g.name for g in groups for label in g.labels}
    out = [{**r, "group": member.get((r["env_id"], r["estimator"]), "")} for r in records]
    for g in groups:
        s = g.stats
        out.append({"env_id": g.env_id, "estimator": g.name, "kind": "group",
                    "form": f"{g.algo}, {g.n_seeds} seed(s)", "mse_db": s["mean_db"],
                    "description": g.description, "group": g.name, "n_seeds": g.n_seeds,
                    "seeds": " ".join(map(str, g.seeds)), **{k: s[k] for k in GROUP_FIELDS[3:]},
                    "run_dirs": [str(p) for p in g.run_dirs],
                    "scores_db": g.scores_db})  # fmt: skip
    return out
