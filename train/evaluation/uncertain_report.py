"""Report sections of ids with per-episode unknowns (``obsgym.uncertain``).

On these ids 0 dB is the **clairvoyant** Kalman filter (it knows the
episode's ``theta``), the nominal filter ``kalman`` sits some dB above it,
and what matters is how much of that gap an estimator closes.
:func:`evaluate_uncertain` runs every applicable baseline at array level,
batched over the report episodes (episode ``i`` is the one
``reset(seed=seed + i)`` draws, the same episodes the rollout code scores
agents on), and :func:`uncertain_section` writes the Markdown table and the
plot of MSE against ``theta``:

- ``MSE dB``: ``10 log10(mean_i r_i)``, ``r_i = sum_k ||x - x_hat||^2 /
  sum_k mse_ref[k]``, Student-t 95% CI (:func:`baselines.metrics.db_summary`);
- ``Δ vs kalman``: paired ratio-estimator CI on the same episodes;
- ``Δ vs best baseline``: the same against the implementable baseline of lowest MSE;
- ``gap closed``: ``(dB_kalman - dB) / (dB_kalman - dB_oracle)``, the share of
  the nominal filter's gap to the clairvoyant bound that the estimator closes;
- ``kalman_oracle`` is shown as the bound (it is not implementable) and never
  ranked. Baselines are scored on their own output (no action clipping);
- ``bayes`` (box priors of at most three coordinates, :mod:`obsgym.bayes_bound`)
  is the **Bayes bound**: the posterior mean under the id's prior, the best
  any estimator can do on average; it is implementable and ranked. ``gap to
  Bayes`` is each row's paired dB difference to it (ratio-estimator CI);
- ``abs MSE dB``: the literature's number, ``10 log10`` of the mean over
  episodes of the per-episode mean squared error per state component,
  ``(1 / (T n)) sum_k ||x - x_hat||^2`` (over the scored steps), in the
  state's own units.

``steps=(start, stop)`` scores every row over those steps of each episode only
(:func:`window_ratios`: ``r_i = sum_{start <= k < stop} ||x - x_hat||^2 /
sum_{start <= k < stop} mse_ref[k]``), for example the second half of each
episode on RandomPlant, where an in-context estimator has had the first half
to learn the plant (``research/window_scores.py``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from baselines.metrics import DbSummary, db_summary
from obsgym.envs import make_problem
from obsgym.reference import available_estimators, oracle_estimates, training_episodes
from obsgym.uncertain import RandomPlantPrior, UncertainScenario
from train.evaluation.markdown import md
from train.evaluation.rollout import paired_db

__all__ = [
    "BAYES",
    "AgentScores",
    "UncertainRow",
    "UncertainTable",
    "evaluate_uncertain",
    "is_uncertain",
    "uncertain_scenario",
    "uncertain_section",
    "window_ratios",
]

FloatArray = NDArray[np.float64]

#: The name of the Bayes-bound row (:mod:`obsgym.bayes_bound`).
BAYES = "bayes"


def window_ratios(
    x: FloatArray,
    x_hat: FloatArray,
    mse_ref: FloatArray,
    steps: tuple[int, int] | None = None,
) -> FloatArray:
    """Per-episode ``sum_k ||x[k] - x_hat[k]||^2 / sum_k mse_ref[k]`` over ``start <= k < stop``.

    Parameters
    ----------
    x, x_hat : ndarray, shape (N, T, n)
    mse_ref : ndarray, shape (N, T)
    steps : (int, int), optional
        ``(start, stop)`` with ``0 <= start < stop <= T``; default: every step.

    Returns
    -------
    ndarray, shape (N,)
        ``10 log10`` of their mean is the MSE dB against ``mse_ref`` over the window.

    Raises
    ------
    ValueError
        If ``steps`` is not such a pair, or the shapes disagree.
    """
    x, x_hat, mse_ref = (np.asarray(a, dtype=np.float64) for a in (x, x_hat, mse_ref))
    if x.ndim != 3 or x_hat.shape != x.shape or mse_ref.shape != x.shape[:2]:
        raise ValueError(
            f"x, x_hat must have one shape (N, T, n) and mse_ref (N, T); got {x.shape}, "
            f"{x_hat.shape} and {mse_ref.shape}"
        )
    T = x.shape[1]
    start, stop = (0, T) if steps is None else steps
    if not (
        isinstance(start, (int, np.integer))
        and isinstance(stop, (int, np.integer))
        and 0 <= start < stop <= T
    ):
        raise ValueError(
            f"steps must be (start, stop) with 0 <= start < stop <= {T}; got {steps!r}"
        )
    sl = slice(int(start), int(stop))
    err = ((x[:, sl] - x_hat[:, sl]) ** 2).sum(axis=(1, 2))
    return np.asarray(err / mse_ref[:, sl].sum(axis=1), dtype=np.float64)


def uncertain_scenario(
    env_id: str, env_kwargs: dict[str, Any] | None = None
) -> UncertainScenario | None:
    """The scenario of ``env_id`` (with ``env_kwargs``) if it has unknowns theta, else None."""
    import gymnasium as gym

    env = gym.make(env_id, **(env_kwargs or {}))
    try:
        sc = env.unwrapped.scenario  # type: ignore[attr-defined]
    finally:
        env.close()
    return sc if isinstance(sc, UncertainScenario) else None


def is_uncertain(env_id: str) -> bool:
    """True for ids whose episodes draw unknowns ``theta``."""
    return uncertain_scenario(env_id) is not None


class AgentScores(NamedTuple):
    """A trained estimator scored by the rollout code on the report episodes.

    Attributes
    ----------
    label : str
    ratios : ndarray, shape (N,)
        Per-episode ``sum_k ||x - x_hat||^2 / sum_k mse_ref[k]``.
    train_time_s : float
        Its training wall time (``result.json``), NaN if unknown.
    run_time_s : float
        The rollout's wall time, NaN if unknown.
    first_x_hat : ndarray, shape (T, n), optional
        Its estimates on the first episode (for the plots).
    """

    label: str
    ratios: FloatArray
    train_time_s: float = float("nan")
    run_time_s: float = float("nan")
    first_x_hat: FloatArray | None = None


@dataclass
class UncertainRow:
    """One estimator on the report episodes.

    ``design_time`` is a baseline's design time, or an agent's training time.
    """

    name: str
    kind: str  # "baseline", "bound" or "agent"
    description: str
    ratios: FloatArray
    design_time: float = 0.0
    run_time: float = 0.0
    summary: DbSummary | None = None
    paired: dict[str, float] = field(default_factory=dict)
    gap_closed: float = float("nan")
    vs_best: dict[str, Any] = field(default_factory=dict)
    first_x_hat: FloatArray | None = None
    abs_mse: FloatArray | None = None
    bayes_gap: dict[str, float] = field(default_factory=dict)

    @property
    def abs_db(self) -> float:
        """``10 log10`` of the mean per-episode MSE per state component (literature's dB)."""
        if self.abs_mse is None or not np.all(np.isfinite(self.abs_mse)):
            return float("inf") if self.abs_mse is not None else float("nan")
        return float(10.0 * np.log10(np.mean(self.abs_mse)))


@dataclass
class UncertainTable:
    """Every estimator of one uncertain id on the same episodes."""

    env_id: str
    scenario: UncertainScenario
    theta: FloatArray
    n_episodes: int
    seed: int
    rows: list[UncertainRow]
    steps: tuple[int, int] | None = None
    first_x: FloatArray | None = None  # (T, n): the first episode's true states
    first_mse_ref: FloatArray | None = None  # (T,)

    def best_baseline(self) -> UncertainRow | None:
        """The implementable baseline of lowest MSE (bounds and agents are not ranked)."""
        ranked = [
            r
            for r in self.rows
            if r.kind == "baseline" and r.summary is not None and np.isfinite(r.summary.mean_db)
        ]
        return min(ranked, key=lambda r: r.summary.mean_db) if ranked else None  # type: ignore[union-attr]

    def row(self, name: str) -> UncertainRow | None:
        return next((r for r in self.rows if r.name == name), None)


def evaluate_uncertain(
    env_id: str,
    n_episodes: int,
    seed: int,
    agents: list[AgentScores] | list[tuple[str, FloatArray]] | None = None,
    names: list[str] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    steps: tuple[int, int] | None = None,
) -> UncertainTable:
    """Score every applicable baseline (and given agents' per-episode ratios) on ``env_id``.

    Parameters
    ----------
    env_id : str
        An id whose scenario is an :class:`~obsgym.uncertain.UncertainScenario`.
    n_episodes, seed : int
        Episode ``i`` is ``reset(seed=seed + i)``.
    agents : list of AgentScores (or of (label, ratios)), optional
        Agents scored by the rollout code on the same episodes.
    names : list of str, optional
        Only these baselines.
    env_kwargs : dict, optional
        Scenario keyword arguments of the env (``scenario="gps_wheel_mismatch"``).
    steps : (int, int), optional
        Score over steps ``start <= k < stop`` of each episode only
        (:func:`window_ratios`); ``agents`` must then hold ratios over the same steps.
    """
    sc = uncertain_scenario(env_id, env_kwargs)
    if sc is None:
        raise ValueError(f"env_id must be an id with unknowns theta; got {env_id!r}")
    ep = training_episodes(sc, n_episodes, seed)
    refs = make_problem(sc).references(ep)
    window_ratios(ep.x[:1], ep.x[:1], refs.mse[:1], steps)  # a bad window fails before any run
    rows: list[UncertainRow] = []
    for name, spec in available_estimators(sc).items():
        if names is not None and name not in names:
            continue
        t0 = time.perf_counter()
        if spec.implementable:
            runner = spec.build()
            t1 = time.perf_counter()
            x_hat = runner.filter(ep.y, ep.u, ep.mask)
        else:
            t1 = t0
            x_hat = oracle_estimates(sc, ep)
        t2 = time.perf_counter()
        ratios = window_ratios(ep.x, x_hat, refs.mse, steps)
        kind = "baseline" if spec.implementable else "bound"
        rows.append(
            UncertainRow(
                name, kind, spec.description, ratios, t1 - t0, t2 - t1, first_x_hat=x_hat[0]
            )
        )
    for agent in agents or []:
        a = AgentScores(*agent)
        rows.append(
            UncertainRow(
                a.label,
                "agent",
                "trained agent",
                np.asarray(a.ratios, float),
                a.train_time_s,
                a.run_time_s,
                first_x_hat=a.first_x_hat,
            )
        )
    # Absolute MSE per state component from the ratios: the ratio's denominator is known.
    T = ep.x.shape[1]
    start, stop = (0, T) if steps is None else steps
    ref_sum = refs.mse[:, start:stop].sum(axis=1)
    for r in rows:
        r.abs_mse = r.ratios * ref_sum / ((stop - start) * sc.plant.n)
    for r in rows:
        if np.all(np.isfinite(r.ratios)):
            r.summary = db_summary(r.ratios, 1.0)
        else:  # a diverged agent episode: unbounded MSE
            inf = float("inf")
            r.summary = DbSummary(inf, inf, inf, len(r.ratios), inf, float("nan"), inf, inf, 0.95)
    table = UncertainTable(
        env_id, sc, ep.theta, n_episodes, seed, rows, steps, ep.x[0], refs.mse[0]
    )
    kalman, oracle = table.row("kalman"), table.row("kalman_oracle")
    best = table.best_baseline()
    bayes = table.row(BAYES)
    for r in rows:
        if bayes is not None and r is not bayes:
            r.bayes_gap = paired_db(r.ratios, bayes.ratios)
    for r in rows:
        if kalman is not None and r is not kalman:
            r.paired = paired_db(r.ratios, kalman.ratios)
        if best is not None and r is not best:
            r.vs_best = {"baseline": best.name, **paired_db(r.ratios, best.ratios)}
        if kalman is not None and oracle is not None and r.summary is not None:
            assert kalman.summary is not None and oracle.summary is not None
            gap = kalman.summary.mean_db - oracle.summary.mean_db
            if gap != 0.0:  # 0 when the nominal model is the true one (no gap to close)
                r.gap_closed = (kalman.summary.mean_db - r.summary.mean_db) / gap
    return table


def _coordinates(table: UncertainTable) -> list[tuple[str, FloatArray]]:
    """What MSE is plotted against: each theta coordinate, or a random plant's spectral radius."""
    prior = table.scenario.prior
    if isinstance(prior, RandomPlantPrior):
        A = prior.split(table.theta)[0]
        return [("spectral radius of A", np.abs(np.linalg.eigvals(A)).max(axis=1))]
    return [(name, table.theta[:, j]) for j, name in enumerate(prior.theta_names if prior else ())]


def _fmt(v: float, spec: str = "+.2f") -> str:
    return "n/a" if not np.isfinite(v) else format(v, spec)


def uncertain_section(table: UncertainTable, out_dir: Path, n_bins: int = 8) -> list[str]:
    """Markdown lines for ``table`` (and its plot, written to ``out_dir``)."""
    sc = table.scenario
    assert sc.prior is not None
    lines = [
        f"## {md(table.env_id)}",
        "",
        f"{sc.description} Unknowns per episode: {sc.prior.describe()}. "
        f"0 dB = the clairvoyant Kalman filter (knows theta); {table.n_episodes} episodes, "
        f"seeds {table.seed}..{table.seed + table.n_episodes - 1}. Baselines scored at array "
        "level on the same episodes (fitted ones trained on seeds "
        "5000000.., disjoint)."
        + (
            f" **Scored over steps {table.steps[0]}..{table.steps[1] - 1} of each episode "
            "only** (per-episode ratio of the squared errors to mse_ref summed over them)."
            if table.steps
            else ""
        ),
        "",
        "| estimator | kind | MSE dB | 95% CI | Δ vs kalman dB (95% CI) | "
        "Δ vs best baseline dB (95% CI) | gap closed | gap to Bayes dB (95% CI) | abs MSE dB | "
        "design / training s | run s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    best = table.best_baseline()
    bayes = table.row(BAYES)
    if bayes is not None:
        lines[2:2] = [
            f"**Bayes bound**: row `{BAYES}`, the posterior mean under the prior (no estimator "
            f"does better on average). {bayes.description}.",
            "",
        ]
    for r in table.rows:
        s = r.summary
        assert s is not None
        delta = (
            f"{_fmt(r.paired['delta_db'])} ({_fmt(r.paired['ci_low_db'])}, "
            f"{_fmt(r.paired['ci_high_db'])})"
            if r.paired
            else ""
        )
        vs_best = (
            f"{_fmt(r.vs_best['delta_db'])} ({_fmt(r.vs_best['ci_low_db'])}, "
            f"{_fmt(r.vs_best['ci_high_db'])}) vs {md(r.vs_best['baseline'])}"
            if r.vs_best
            else ("best baseline" if r is best else "")
        )
        gap = "" if not np.isfinite(r.gap_closed) else f"{100 * r.gap_closed:.0f} %"
        kind = "bound (not implementable, not ranked)" if r.kind == "bound" else r.kind
        if r.name == BAYES and r.kind == "baseline":
            kind = "**Bayes bound** (baseline)"
        to_bayes = (
            f"{_fmt(r.bayes_gap['delta_db'], '+.3f')} ({_fmt(r.bayes_gap['ci_low_db'], '+.3f')}, "
            f"{_fmt(r.bayes_gap['ci_high_db'], '+.3f')})"
            if r.bayes_gap
            else ""
        )
        lines.append(
            f"| {md(r.name)} | {kind} | {_fmt(s.mean_db, '+.3f')} | "
            f"[{_fmt(s.ci_low_db, '+.3f')}, {_fmt(s.ci_high_db, '+.3f')}] | {delta} | "
            f"{vs_best} | {gap} | {to_bayes} | {_fmt(r.abs_db, '+.2f')} | "
            f"{_fmt(r.design_time, '.2f')} | {_fmt(r.run_time, '.2f')} |"
        )
    lines.append("")
    for r in table.rows:
        lines.append(f"- {md(r.name)}: {md(r.description)}")
    lines.append("")
    png = _plot(table, out_dir, n_bins)
    lines += [f"![{png}]({png})", ""]
    return lines


def _plot(table: UncertainTable, out_dir: Path, n_bins: int) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    coords = _coordinates(table)
    n_bins = max(1, min(n_bins, table.n_episodes))  # no empty bin with few episodes
    fig, axes = plt.subplots(1, len(coords), figsize=(5.5 * len(coords), 4), squeeze=False)
    for ax, (label, values) in zip(axes[0], coords):
        edges = np.quantile(values, np.linspace(0, 1, n_bins + 1))
        idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, n_bins - 1)
        centres = np.array([values[idx == b].mean() for b in range(n_bins)])
        for r in table.rows:
            finite = np.isfinite(r.ratios)
            db = [
                10 * np.log10(r.ratios[(idx == b) & finite].mean())
                if ((idx == b) & finite).any()
                else np.nan
                for b in range(n_bins)
            ]
            style: dict[str, Any] = {"linestyle": "--", "color": "k"} if r.kind == "bound" else {}
            ax.plot(centres, db, marker="o", label=r.name, **style)
        ax.set_xlabel(f"{label} (binned, {n_bins} equal-count bins)")
        ax.set_ylabel("MSE dB vs clairvoyant")
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    over = f", steps {table.steps[0]}..{table.steps[1] - 1}" if table.steps else ""
    fig.suptitle(f"{table.env_id}: MSE against theta{over}")
    fig.tight_layout()
    window = f"_steps{table.steps[0]}-{table.steps[1] - 1}" if table.steps else ""
    name = f"theta_{table.env_id.split('/')[-1]}{window}.png"
    fig.savefig(out_dir / name, dpi=110)
    plt.close(fig)
    return name
