"""``obsgym leaderboard``: the results page, generated from run folders.

Rows, for every requested id (default: every registered id), all from one table of the scoring
engine (:func:`train.evaluation.engine.score_id`) on the id's seeded report episodes:

- every applicable baseline and bound: the MSE dB with its Student-t 95 % CI over
  episodes (lower is better; 0 dB is the id's ``mse_ref``);
- every learned entry found: the runs of one (id, algorithm, configuration)
  (:func:`train.evaluation.aggregate.config_key`, the seed excluded) form one entry; its
  value is the interquartile mean (IQM) of its runs' MSE dB with a 95 %
  stratified-bootstrap interval (:func:`train.evaluation.aggregate.iqm`,
  :func:`train.evaluation.aggregate.stratified_bootstrap_ci`; none for a single seed),
  with the mean training time per seed from each run's ``result.json`` (a time that is not
  a number of seconds in ``[0, MAX_TRAIN_TIME_S]`` is shown as unknown, with a note);
- on ids with unknowns, the gap closed of :meth:`train.evaluation.engine.Scores.gap_closed`
  (where defined) and the gap to the Bayes bound of MSE dB, where the id has one.

Above the sections, one :class:`Answer` per id: the bound, the best implementable classical
estimator, the best learned entry (IQM with its interval), the probability that the learned
entry beats the classical one on a report episode with its interval and verdict
(:mod:`train.evaluation.improvement`), and a performance profile across ids of the
distance to each id's bound.

:func:`build_leaderboard` computes a :class:`Leaderboard`; :func:`write_leaderboard`
writes the Markdown page, its data (CSV and JSON, every number of the page) and one bar
chart per id. The page names the commit, the machine, the date and the command that
regenerates it; no number on it is typed by hand.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import obsgym
from obsgym.envs import SCENARIO_KWARGS
from train.config import REPORT_SEED, resolve_env_id
from train.errors import ConfigError
from train.evaluation.aggregate import config_key, iqm, stratified_bootstrap_ci
from train.evaluation.engine import DEFAULT_EPISODES, Candidate, Scores, check_episodes, score_id
from train.evaluation.evaluate import agent_candidate, collect_runs
from train.evaluation.improvement import (
    Improvement,
    performance_profile,
    probability_of_improvement,
)
from train.evaluation.render import (
    Bar,
    _plt,
    bar_chart,
    consistency_lines,
    fenced,
    fmt,
    fmt_anis,
    fmt_interval,
    fmt_percent,
    fmt_time,
    md,
    nees_figure,
    save_figure,
    write_csv,
)
from train.evaluation.runs import SavedRun
from train.io import jsonable, slug, write_json, write_text

__all__ = [
    "EPISODES_FILE", "MAX_TRAIN_TIME_S", "Answer", "Entry", "Leaderboard", "Provenance",
    "build_leaderboard", "episode_ratios", "id_table", "learned_entries", "page_markdown",
    "profile_figure", "provenance", "read_leaderboard", "write_leaderboard",
]  # fmt: skip

FloatArray = NDArray[np.float64]

#: The kind of a learned entry (the others are the engine's ``baseline`` and ``bound``).
LEARNED = "learned"

#: Largest training time (seconds, about three years) the page takes from a ``result.json``.
MAX_TRAIN_TIME_S = 1e8

#: Why a run whose env kwargs change the scenario is left out.
_CHANGES_SCENARIO = "its env kwargs change the scenario, so not the same episodes"

#: The per-episode ratios of every row, beside ``leaderboard.json``: one array per id, shape
#: ``(n_rows, n_episodes)``, its rows named in order by the JSON's ``episodes.rows``.
EPISODES_FILE = "episodes.npz"

#: Columns of the CSV file (the fields of :class:`Entry`).
FIELDS = ("env_id", "entry", "kind", "statistic", "mse_db", "ci_low_db", "ci_high_db",
          "gap_closed", "to_bayes_db", "n_seeds", "seeds", "seed_mse_db", "train_time_s",
          "scored_on", "description", "runs", "commands", "anees", "anees_lower", "anees_upper",
          "anees_se", "anees_verdict", "coverage", "nll_db", "anis", "anis_lower", "anis_upper",
          "anis_verdict")  # fmt: skip


@dataclass(frozen=True)
class Entry:
    """One row of the leaderboard: an estimator on one id.

    Attributes
    ----------
    env_id : str
    entry : str
        The baseline's name, or ``<algo> [<config key>]`` for a learned entry.
    kind : {"baseline", "bound", "learned"}
    statistic : str
        ``"mean over episodes"`` (baselines, bounds) or ``"IQM over seeds"``.
    mse_db, ci_low_db, ci_high_db : float
        MSE dB vs the id's reference and its 95 % interval (NaN: none, one seed).
    gap_closed : float
        On ids with unknowns where defined; NaN elsewhere.
    to_bayes_db : float
        MSE dB minus that of the id's Bayes bound of MSE dB (NaN: the id has none).
    n_seeds : int
        Runs of a learned entry (0 for baselines and bounds).
    seeds : tuple of int
    seed_mse_db : tuple of float
        Each run's MSE dB on the report episodes, in the order of ``seeds``.
    train_time_s : float
        Mean training wall time per seed (``result.json``); NaN for baselines or unknown.
    scored_on : str
        The id whose episodes were rolled out (a Gain id's baselines run on its Estimate id).
    description : str
    runs : tuple of str
        The run folders of a learned entry.
    commands : tuple of str
        The ``obsgym train`` command of each run (its ``config.yml``), in the order of ``runs``.
    anees, anees_lower, anees_upper, anees_se, anees_verdict : float, float, float, float, str
        For a row that reports ``P[k|k]``: its ANEES, the 95 % chi-square band, its standard
        error from the episodes and the verdict (:mod:`train.evaluation.consistency`); NaN and
        ``""`` otherwise.
    coverage : float
        The share of the steps inside its reported 95 % ellipsoids (NaN: no covariance).
    nll_db : float
        Its Gaussian NLL against the reference filter's, in dB (NaN: no covariance).
    anis, anis_lower, anis_upper, anis_verdict : float, float, float, str
        A Kalman filter's ANIS, its 95 % band and verdict; NaN and ``""`` for other rows.
    """

    env_id: str
    entry: str
    kind: str
    statistic: str
    mse_db: float
    ci_low_db: float
    ci_high_db: float
    gap_closed: float = math.nan
    to_bayes_db: float = math.nan
    n_seeds: int = 0
    seeds: tuple[int, ...] = ()
    seed_mse_db: tuple[float, ...] = ()
    train_time_s: float = math.nan
    scored_on: str = ""
    description: str = ""
    runs: tuple[str, ...] = ()
    commands: tuple[str, ...] = ()
    anees: float = math.nan
    anees_lower: float = math.nan
    anees_upper: float = math.nan
    anees_se: float = math.nan
    anees_verdict: str = ""
    coverage: float = math.nan
    nll_db: float = math.nan
    anis: float = math.nan
    anis_lower: float = math.nan
    anis_upper: float = math.nan
    anis_verdict: str = ""

    @property
    def has_covariance(self) -> bool:
        return math.isfinite(self.anees)


@dataclass(frozen=True)
class Answer:
    """The summary row of one id: does its best learned entry beat its best classical one?

    Attributes
    ----------
    env_id : str
    bound, bound_db : str, float
        The id's bound of MSE dB (its Bayes bound, else its best clairvoyant row, else the
        reference ``mse_ref`` itself at 0 dB).
    classical, classical_db : str, float
        The best (lowest MSE dB) implementable baseline.
    learned, learned_db, learned_low_db, learned_high_db : str, float, float, float
        The best learned entry (IQM over seeds and its 95 % interval); ``""`` and NaN
        where the id has none.
    n_seeds : int
    p_improvement, p_low, p_high : float
        Probability that the learned entry's error is below the classical one's on a report
        episode (paired episodes, all seeds), with its 95 % interval; NaN without an entry.
    verdict : str
        ``"learned better"``, ``"classical better"``, ``"no difference at 95 %"``, or
        ``"no learned entry"``.
    seed_to_bound_db : tuple of float
        Each seed's MSE dB minus ``bound_db`` (the runs of the performance profile).
    """

    env_id: str
    bound: str
    bound_db: float
    classical: str
    classical_db: float
    learned: str = ""
    learned_db: float = math.nan
    learned_low_db: float = math.nan
    learned_high_db: float = math.nan
    n_seeds: int = 0
    p_improvement: float = math.nan
    p_low: float = math.nan
    p_high: float = math.nan
    verdict: str = "no learned entry"
    seed_to_bound_db: tuple[float, ...] = ()


@dataclass(frozen=True)
class Provenance:
    """Where and how a leaderboard was made."""

    commit: str
    date: str
    machine: str
    cpu_model: str
    cores: int
    python: str
    command: str


@dataclass(frozen=True)
class Leaderboard:
    """Every row of a leaderboard, with how it was made.

    Attributes
    ----------
    ids : tuple of str
    rows : tuple of Entry
    n_episodes, seed : int
        Episode ``i`` of every id is ``reset(seed=seed + i)``, ``0 <= i < n_episodes``.
    provenance : Provenance
    skipped : tuple of (str, str)
        Run folders left out, and why.
    notes : tuple of (str, str)
        Run folders used with a value shown as unknown, and why.
    answers : tuple of Answer
        The summary row of each id, in the order of ``ids``.
    episodes : tuple of (str, str, ndarray)
        ``(env_id, row, ratios)``: each baseline's, bound's (by name) and run's (by folder)
        per-episode ratios ``r_i``, shape ``(n_episodes,)``, that its row is computed from.
    nees : tuple of (str, str, ndarray)
        ``(env_id, row, curve)`` of each row that reports ``P[k|k]``: its average NEES per
        state against ``k`` and that step's 95 % band, shape ``(3, T)`` (value, lower, upper).
    """

    ids: tuple[str, ...]
    rows: tuple[Entry, ...]
    n_episodes: int
    seed: int
    provenance: Provenance
    skipped: tuple[tuple[str, str], ...] = field(default=())
    notes: tuple[tuple[str, str], ...] = field(default=())
    answers: tuple[Answer, ...] = field(default=())
    episodes: tuple[tuple[str, str, FloatArray], ...] = field(default=(), repr=False)
    nees: tuple[tuple[str, str, FloatArray], ...] = field(default=(), repr=False)

    def rows_of(self, env_id: str) -> list[Entry]:
        """The rows of one id, best (lowest MSE dB) first."""
        rows = [r for r in self.rows if r.env_id == env_id]
        return sorted(rows, key=lambda r: math.inf if math.isnan(r.mse_db) else r.mse_db)


# ----------------------------------------------------------------- provenance
def _git_commit(where: Path) -> str:
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(where), *args], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()  # fmt: skip

    try:
        head, dirty = git("rev-parse", "HEAD"), git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"
    return head + (" with uncommitted changes" if dirty else "")


def _cpu_model() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
    except OSError:
        return platform.processor() or "unknown"
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("model name", "Model", "Hardware", "cpu model"):
            return " ".join(value.split())
    return platform.processor() or "unknown"


def provenance(command: str) -> Provenance:
    """The commit of this checkout, the machine, the date (UTC) and ``command``."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return Provenance(
        commit=_git_commit(Path(__file__).resolve().parent),
        date=datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        machine=f"{platform.system()} {platform.machine()}", cpu_model=_cpu_model(),
        cores=int(cores or 0), python=platform.python_version(), command=command,
    )  # fmt: skip


# ---------------------------------------------------------------------- runs
def _shown(path: str | Path) -> str:
    """A run folder as the page shows it: relative to the working folder when under it."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def train_time(run: SavedRun) -> tuple[float, str]:
    """A run's ``train_time_s`` and, if it is not seconds in ``[0, MAX_TRAIN_TIME_S]``, why.

    Returns ``(seconds, "")``, or ``(nan, reason)`` for a missing, non-finite or absurd value.
    """
    v = run.result.get("train_time_s")
    if v is None:
        return math.nan, ""
    seconds = isinstance(v, (int, float)) and not isinstance(v, bool)
    if not seconds or not 0 <= float(v) <= MAX_TRAIN_TIME_S:
        shown = repr(v) if len(repr(v)) <= 40 else repr(v)[:40] + "..."
        return math.nan, (f"train_time_s of result.json must be seconds in "
                          f"[0, {MAX_TRAIN_TIME_S:g}]; got {shown}: shown as unknown")  # fmt: skip
    return float(v), ""


# ------------------------------------------------------------------- scoring
def learned_entries(
    scores: Scores, runs: dict[str, SavedRun], times: dict[str, float]
) -> tuple[list[Entry], dict[str, FloatArray]]:
    """The baseline and bound rows of ``scores``, and its agents grouped into learned entries.

    Parameters
    ----------
    scores : Scores
        One id's table; each ``agent`` row is named by its run folder.
    runs : dict of str to SavedRun
        The runs by folder (``algo``, ``config``, ``result``, ``path`` are read).
    times : dict of str to float
        Each run's training time (NaN: unknown).

    Returns
    -------
    entries : list of Entry
        The baseline and bound rows, then one learned row per (algorithm, configuration): the
        IQM of its seeds' MSE dB with its stratified-bootstrap interval, and its gap closed.
    ratios : dict of str to ndarray
        Each learned entry's per-episode ratios, shape ``(n_seeds, n_episodes)``.
    """
    bound = scores.bound("mse")
    bound_db = bound.mse_db if bound is not None else math.nan
    out = []
    for r in scores.rows:
        if r.kind in ("baseline", "bound"):
            st = scores.stats(r)
            cov: dict[str, Any] = r.consistency.columns() if r.consistency else {}
            out.append(Entry(
                env_id=scores.env_id, entry=r.name, kind=r.kind, statistic="mean over episodes",
                mse_db=st.mse_db, ci_low_db=st.ci_low_db, ci_high_db=st.ci_high_db,
                gap_closed=st.gap_closed,
                to_bayes_db=st.to_bound_mse.delta_db if st.to_bound_mse else math.nan,
                scored_on=r.scored_on, description=r.description, **cov,
            ))  # fmt: skip
    groups: dict[tuple[str, str], list[tuple[SavedRun, float, str, FloatArray]]] = {}
    for r in scores.rows:
        if r.kind == "agent":
            run = runs[r.name]
            groups.setdefault((run.algo, config_key(run.config)), []).append(
                (run, r.mse_db, r.scored_on, r.ratios)
            )
    ratios: dict[str, FloatArray] = {}
    for (algo, key), items in sorted(groups.items()):
        items.sort(key=lambda it: it[0].config.seed)
        dbs = [it[1] for it in items]
        ratios[f"{algo} [{key}]"] = np.stack([it[3] for it in items])
        centre = float(iqm(dbs))  # with its 95 % stratified-bootstrap interval (NaN: one seed)
        lo, hi = stratified_bootstrap_ci(dbs, iqm)[:2] if len(dbs) > 1 else (math.nan, math.nan)
        secs = [times[str(it[0].path)] for it in items]
        steps = items[0][0].result.get("timesteps", items[0][0].config.n_timesteps)
        out.append(Entry(
            env_id=scores.env_id, entry=f"{algo} [{key}]", kind=LEARNED,
            statistic="IQM over seeds", mse_db=centre, ci_low_db=lo, ci_high_db=hi,
            gap_closed=scores.gap_closed(centre), to_bayes_db=centre - bound_db,
            n_seeds=len(items), seeds=tuple(it[0].config.seed for it in items),
            seed_mse_db=tuple(dbs),
            train_time_s=float(np.mean(secs)) if all(map(math.isfinite, secs)) else math.nan,
            scored_on=items[0][2], description=f"{algo}, {steps} training steps per seed",
            runs=tuple(_shown(it[0].path) for it in items),
            commands=tuple(it[0].config.command or "" for it in items),
        ))  # fmt: skip
    return out, ratios


def _bound(scores: Scores) -> tuple[str, float]:
    """The id's bound of MSE dB: its Bayes bound, else its best clairvoyant row, else 0 dB."""
    bayes = scores.bound("mse")
    if bayes is not None:
        return bayes.name, scores.stats(bayes).mse_db
    clairvoyant = [r for r in scores.rows if r.kind == "bound" and r.bound_of is None]
    if clairvoyant:
        best = min(clairvoyant, key=lambda r: scores.stats(r).mse_db)
        return best.name, scores.stats(best).mse_db
    return "mse_ref", 0.0


def _answer(scores: Scores, entries: list[Entry], ratios: dict[str, FloatArray]) -> Answer:
    """The summary row of one id (see :class:`Answer`)."""
    bound, bound_db = _bound(scores)
    implementable = [r for r in scores.rows if r.kind == "baseline"]
    classical = min(implementable, key=lambda r: scores.stats(r).mse_db)
    classical_db = scores.stats(classical).mse_db
    learned = [e for e in entries if e.kind == LEARNED and math.isfinite(e.mse_db)]
    if not learned:
        return Answer(scores.env_id, bound, bound_db, classical.name, classical_db)
    best = min(learned, key=lambda e: e.mse_db)
    imp: Improvement = probability_of_improvement(ratios[best.entry], classical.ratios)
    return Answer(
        scores.env_id, bound, bound_db, classical.name, classical_db, best.entry, best.mse_db,
        best.ci_low_db, best.ci_high_db, best.n_seeds, imp.p, imp.low, imp.high, imp.verdict,
        tuple(db - bound_db for db in best.seed_mse_db),
    )


def build_leaderboard(
    env_ids: Sequence[str] | None = None, runs_dirs: Sequence[str | Path] = (),
    run_folders: Sequence[str | Path] = (), *, n_episodes: int = DEFAULT_EPISODES,
    seed: int = REPORT_SEED, checkpoint: str = "final", trust_pickle: bool = False,
    trust: bool = False, command: str = "", progress: Callable[[str], None] | None = None,
    skipped: Sequence[tuple[str, str]] = (),
) -> Leaderboard:  # fmt: skip
    """Score every baseline, bound and learned entry on every id (see the module docstring).

    Parameters
    ----------
    env_ids : sequence of str, optional
        Default: every registered id.
    runs_dirs : sequence of path
        Folders searched for run folders.
    run_folders : sequence of path
        Run folders given one by one (a sweep's finished trials).
    n_episodes : int
        Report episodes per id (>= 2: an interval needs two).
    seed : int
    checkpoint : {"final", "best"}
    trust_pickle : bool
        Read pickle-based (SB3 ``.zip``) runs too.
    trust : bool
        Admit wrapper and callback names of run folders outside the allowlist.
    command : str
        The command line written on the page.
    progress : callable, optional
        Called with a line before each id is scored.
    skipped : sequence of (str, str)
        Run folders the caller left out already, and why.
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 2:
        raise ConfigError(f"episodes must be an integer >= 2 (an interval needs two); "
                          f"got {n_episodes!r}")  # fmt: skip
    ids = (tuple(dict.fromkeys(resolve_env_id(e) for e in env_ids)) if env_ids
           else tuple(obsgym.env_ids()))  # fmt: skip
    for env_id in ids:
        check_episodes(n_episodes, env_id)
    for root in runs_dirs:
        if not Path(root).is_dir():
            raise ConfigError(f"--runs-dir must be an existing folder; got {str(root)!r}")
    runs, bad = collect_runs(runs_dirs, run_folders, checkpoint=checkpoint,
                             trust_pickle=trust_pickle, trust=trust,
                             command="obsgym leaderboard")  # fmt: skip
    left = [*skipped, *((_shown(s.path), s.reason) for s in bad)]
    notes, times = [], {}
    for run in runs:
        times[str(run.path)], why = train_time(run)
        notes += [(_shown(run.path), why)] if why else []
    by_name = {str(run.path): run for run in runs}

    def skip(c: Candidate, reason: str) -> None:
        left.append((_shown(c.name), reason))

    rows: list[Entry] = []
    answers: list[Answer] = []
    episodes: list[tuple[str, str, FloatArray]] = []
    nees: list[tuple[str, str, FloatArray]] = []
    cache: dict[Any, Any] = {}
    for env_id in ids:
        mine = []
        for run in (r for r in runs if r.env_id == env_id):
            if any(k in run.env_kwargs for k in ("scenario", *SCENARIO_KWARGS)):
                left.append((_shown(run.path), _CHANGES_SCENARIO))
            else:
                mine.append(agent_candidate(run, name=str(run.path)))
        if progress is not None:
            progress(f"{env_id}: baselines and {len(mine)} run(s)")
        scores = score_id(env_id, n_episodes, seed, candidates=mine, cache=cache, skip=skip)
        entries, ratios = learned_entries(scores, by_name, times)
        rows += entries
        answers.append(_answer(scores, entries, ratios))
        episodes += [(env_id, r.name if r.kind != "agent" else _shown(r.name), r.ratios)
                     for r in scores.rows if r.kind != "yours"]  # fmt: skip
        nees += [(env_id, r.name, r.consistency.nees_curve) for r in scores.rows
                 if r.kind in ("baseline", "bound") and r.consistency is not None]  # fmt: skip
    left += [(_shown(run.path), f"its id {run.env_id} is not among the ids of the leaderboard")
             for run in runs if run.env_id not in ids]  # fmt: skip
    return Leaderboard(ids, tuple(rows), n_episodes, seed, provenance(command), tuple(left),
                       tuple(notes), tuple(answers), tuple(episodes), tuple(nees))  # fmt: skip


# ------------------------------------------------------------------- writing
def _interval(e: Entry) -> str:
    if not (math.isfinite(e.ci_low_db) and math.isfinite(e.ci_high_db)):
        return "n/a (one seed)" if e.kind == LEARNED else "n/a"
    return fmt_interval(e.ci_low_db, e.ci_high_db)


#: Thresholds of the performance profile, dB above the bound.
PROFILE_TAU = np.linspace(0.0, 10.0, 201)


def profile_figure(answers: Sequence[Answer], path: Path) -> str | None:
    """The performance profile across ids of the best learned and best classical entries.

    For each family, the fraction of runs within ``tau`` dB of their id's bound (each id
    weighted equally; the classical estimator is one run per id), with its 95 %
    stratified-bootstrap band; only ids with a learned entry. Returns the file name, or
    None if no id has one.
    """
    shown = [a for a in answers if a.seed_to_bound_db]
    if not shown:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    families = (
        ("best learned entry", "tab:blue", [np.array(a.seed_to_bound_db) for a in shown]),
        ("best classical estimator", "tab:orange",
         [np.array([a.classical_db - a.bound_db]) for a in shown]),
    )  # fmt: skip
    for label, color, distances in families:
        prof = performance_profile([np.where(np.isnan(d), np.inf, d) for d in distances],
                                   PROFILE_TAU)  # fmt: skip
        ax.plot(prof.tau, prof.fraction, color=color, label=label)
        ax.fill_between(prof.tau, prof.low, prof.high, color=color, alpha=0.2, lw=0)
    ax.set_xlabel("distance to the id's bound, dB (tau)")
    ax.set_ylabel("fraction of runs within tau")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"Performance profile over {len(shown)} ids (bands: 95 % stratified bootstrap)",
                 fontsize=10)  # fmt: skip
    ax.legend(loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path)


def _answers(board: Leaderboard, profile: str | None) -> list[str]:
    """The summary table: one row per id answering the page's question."""
    lines = [
        "## Does a learned estimator beat the observers?",
        "",
        "Per id: the bound of MSE dB (the Bayes bound on ids with unknowns where there is "
        "one, else the clairvoyant filter), the best implementable classical estimator, the "
        "best learned entry (IQM over seeds, 95 % stratified-bootstrap interval), and the "
        "probability that the learned entry's error is below the classical one's on a report "
        "episode (ties count half; 95 % stratified bootstrap over seeds and episodes). The "
        "verdict reads that interval against 1/2. **Lower dB is better.**",
        "",
        "| id | bound dB | best classical dB | best learned dB (IQM) | seeds "
        "| P(learned better) | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for a in board.answers:
        bound = f"{fmt(a.bound_db)} ({md(a.bound)})"
        classical = f"{fmt(a.classical_db)} ({md(a.classical)})"
        if a.learned:
            ci = (f" {fmt_interval(a.learned_low_db, a.learned_high_db)}"
                  if math.isfinite(a.learned_low_db) else "")  # fmt: skip
            learned = f"{fmt(a.learned_db)}{ci} ({md(a.learned.split(' [')[0])})"
            p = f"{a.p_improvement:.2f} [{a.p_low:.2f}, {a.p_high:.2f}]"
            seeds = str(a.n_seeds)
        else:
            learned, p, seeds = "none", "", ""
        lines.append(f"| {md(a.env_id)} | {bound} | {classical} | {learned} | {seeds} | {p} "
                     f"| {a.verdict} |")  # fmt: skip
    if profile is not None:
        lines += [
            "",
            "The performance profile: for each distance tau to the bound, the fraction of runs "
            "within tau dB of their id's bound, each id weighted equally (higher is better).",
            "",
            f"![performance profile]({md(profile)})",
        ]
    return [*lines, ""]


def id_table(board: Leaderboard, env_id: str) -> list[str]:
    """The Markdown table of one id's rows, best first (the leaderboard's and the env pages')."""
    rows = board.rows_of(env_id)
    gap = any(math.isfinite(r.gap_closed) for r in rows)
    bayes = any(math.isfinite(r.to_bayes_db) for r in rows)
    head = ["entry", "kind", "MSE dB", "95 % interval"]
    head += (["gap closed"] if gap else []) + (["gap to Bayes dB"] if bayes else [])
    head += ["seeds", "training time"]
    on = sorted({r.scored_on for r in rows if r.kind != LEARNED and r.scored_on != env_id})
    lines = []
    if on:
        lines += [f"Baselines and bounds scored on {', '.join(md(o) for o in on)} (the same "
                  "episodes).", ""]  # fmt: skip
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [md(r.entry), r.kind, fmt(r.mse_db), _interval(r)]
        cells += [fmt_percent(r.gap_closed)] if gap else []
        cells += [fmt(r.to_bayes_db) if math.isfinite(r.to_bayes_db) else ""] if bayes else []
        cells.append(str(r.n_seeds) if r.kind == LEARNED else "")
        cells.append(fmt_time(r.train_time_s) if math.isfinite(r.train_time_s) else "")
        lines.append("| " + " | ".join(cells) + " |")
    cov = consistency_lines([
        (r.entry, r.anees, r.anees_lower, r.anees_upper, r.anees_se, r.anees_verdict, r.coverage,
         r.nll_db, fmt_anis(r.anis, r.anis_lower, r.anis_upper, r.anis_verdict))
        for r in rows if r.has_covariance])  # fmt: skip
    lines += ["", *cov] if cov else []
    learned = [r for r in rows if r.kind == LEARNED]
    if not learned:
        lines += ["", "No learned entry was found for this id."]
    elif any(c for r in learned for c in r.commands):
        lines += ["", "The learned entries' runs, each trained by its command:", ""]
        blocks = [fenced(f"{c}  # {run}") for r in learned for run, c in zip(r.runs, r.commands)
                  if c]  # fmt: skip
        fence = max((b[0] for b in blocks), key=len)  # each line escaped; one fence for all
        lines += [fence + "console", *(b[1] for b in blocks), fence]
    return lines


def _page(
    board: Leaderboard, data_dir: str, charts: dict[str, str], profile: str | None = None,
    nees: dict[str, str] | None = None,
) -> list[str]:  # fmt: skip
    p = board.provenance
    last = board.seed + board.n_episodes - 1
    lines = [
        "# obsgym leaderboard",
        "",
        "Generated by `obsgym leaderboard`; every number below comes from the run folders "
        "and baselines of this command:",
        "",
        *fenced(p.command, "console"),
        "",
        f"- commit: `{md(p.commit)}`",
        f"- machine: {md(p.machine)}, {p.cores} core(s), {md(p.cpu_model)}; Python {md(p.python)}",
        f"- date: {md(p.date)}",
        f"- data: [leaderboard.csv]({md(data_dir)}/leaderboard.csv), "
        f"[leaderboard.json]({md(data_dir)}/leaderboard.json)"
        + (f", and every row's per-episode ratios `r_i`: [{EPISODES_FILE}]"
           f"({md(data_dir)}/{EPISODES_FILE}) (one array per id, its rows named in the JSON's "
           "`episodes`)" if board.episodes else ""),
        "",
        f"Every row of an id is scored on the same {board.n_episodes} report episodes "
        f"(episode i is `reset(seed={board.seed} + i)`, seeds {board.seed}..{last}) by the "
        "scoring engine of `obsgym report`. **Lower is better.** MSE dB = "
        "`10 log10(mean_i r_i)`, `r_i = sum_k ||x[k] - x_hat[k|k]||^2 / sum_k mse_ref[k]`: "
        "0 dB is the id's reference (the covariance-matched Kalman filter; on ids with "
        "unknowns the clairvoyant one, which knows each episode's unknowns). Baselines and "
        "bounds: the mean over episodes with a Student-t 95 % interval. Learned entries (the "
        "runs of one algorithm and configuration, one per seed): the interquartile mean (IQM) "
        "of the runs' MSE dB with a 95 % stratified-bootstrap interval (2000 resamples), and "
        "the mean training time per seed. Gap closed (ids with unknowns, where the nominal "
        "filter's gap to the clairvoyant one is significant): "
        "`(dB_kalman - dB) / (dB_kalman - dB_kalman_oracle)`. Gap to Bayes: the MSE dB "
        "minus that of the Bayes bound of MSE dB.",
        "",
        *(_answers(board, profile) if board.answers else []),
    ]
    for env_id in board.ids:
        lines += [f"## {md(env_id)}", "", *id_table(board, env_id), "",
                  f"![{md(env_id)}]({md(charts[env_id])})", ""]  # fmt: skip
        if nees and env_id in nees:
            lines += [f"![NEES of {md(env_id)}]({md(nees[env_id])})", ""]
    for title, items in (("Runs left out", board.skipped), ("Notes", board.notes)):
        if items:
            lines += [f"## {title}", "", *(f"- {md(path)}: {md(why)}" for path, why in items), ""]
    return lines


def page_markdown(board: Leaderboard, name: str = "leaderboard") -> str:
    """The page :func:`write_leaderboard` writes as ``<name>.md``: a function of ``board`` only.

    Its charts are ``<name>/<id slug>.png`` and, when an id has a learned entry,
    ``<name>/profile.png``; so a board read back from its JSON (:func:`read_leaderboard`) gives
    the committed page again, byte for byte.
    """
    charts = {env_id: f"{name}/{slug(env_id)}.png" for env_id in board.ids}
    profile = f"{name}/profile.png" if any(a.seed_to_bound_db for a in board.answers) else None
    return "\n".join(_page(board, name, charts, profile, _nees_charts(board, name))) + "\n"


def _nees_charts(board: Leaderboard, name: str) -> dict[str, str]:
    """The NEES figure of each id with a row that reports ``P[k|k]``."""
    return {env_id: f"{name}/{slug(env_id)}_nees.png" for env_id in board.ids
            if any(r.has_covariance for r in board.rows_of(env_id))}  # fmt: skip


def write_leaderboard(board: Leaderboard, out_dir: str | Path, name: str = "leaderboard") -> Path:
    """Write ``<out_dir>/<name>.md`` and ``<out_dir>/<name>/`` (CSV, JSON, charts); the page.

    Raises
    ------
    ConfigError
        One line naming the path if a file cannot be written.
    """
    out = Path(out_dir)
    data = out / name
    try:
        data.mkdir(parents=True, exist_ok=True)
        for env_id in board.ids:
            bars = [Bar(r.entry, r.kind, r.mse_db, r.ci_low_db, r.ci_high_db)
                    for r in board.rows_of(env_id)]  # fmt: skip
            bar_chart(bars, f"{env_id} ({board.n_episodes} episodes)",
                      data / f"{slug(env_id)}.png")  # fmt: skip
        profile_figure(board.answers, data / "profile.png")
        for env_id, chart in _nees_charts(board, name).items():
            kind = {r.entry: r.kind for r in board.rows_of(env_id)}
            curves = [(row, kind.get(row, "baseline"), c) for e, row, c in board.nees
                      if e == env_id]  # fmt: skip
            nees_figure(curves, f"{env_id}: NEES over {board.n_episodes} episodes",
                        out / chart)  # fmt: skip
        flat = [{k: " ".join(map(str, v)) if isinstance(v, tuple) else v
                 for k, v in asdict(r).items()} for r in board.rows]  # fmt: skip
        write_csv(data / "leaderboard.csv", flat, FIELDS)
        doc: dict[str, Any] = {
            "provenance": asdict(board.provenance), "ids": list(board.ids),
            "n_episodes": board.n_episodes, "seed": board.seed,
            "rows": [asdict(r) for r in board.rows],
            "skipped": [{"path": p, "reason": why} for p, why in board.skipped],
            "notes": [{"path": p, "reason": why} for p, why in board.notes],
            "answers": [asdict(a) for a in board.answers],
        }  # fmt: skip
        if board.episodes:
            labels = {env_id: [row for e, row, _ in board.episodes if e == env_id]
                      for env_id in board.ids}  # fmt: skip
            doc["episodes"] = {"file": EPISODES_FILE, "rows": labels}
            arrays: dict[str, Any] = {
                slug(env_id): np.stack([r for e, _, r in board.episodes if e == env_id])
                for env_id in board.ids if labels[env_id]
            }  # fmt: skip
            nees_rows = {env_id: [row for e, row, _ in board.nees if e == env_id]
                         for env_id in board.ids}  # fmt: skip
            doc["episodes"]["nees_rows"] = {k: v for k, v in nees_rows.items() if v}
            arrays |= {f"nees_{slug(env_id)}": np.stack([c for e, _, c in board.nees
                                                         if e == env_id])
                       for env_id in board.ids if nees_rows[env_id]}  # fmt: skip
            with open(data / EPISODES_FILE, "wb") as fh:
                np.savez_compressed(fh, **arrays)
        write_json(data / "leaderboard.json", jsonable(doc))
        page = out / f"{name}.md"
        write_text(page, page_markdown(board, name))
    except OSError as err:
        where = err.filename or str(out)
        raise ConfigError(f"the leaderboard must be writable at {where}; "
                          f"got {err.strerror or err}") from None  # fmt: skip
    return page


# ------------------------------------------------------------------- reading
def _number(v: Any) -> float:
    """A float of the JSON file: ``None`` is NaN, ``"inf"`` and ``"-inf"`` infinities."""
    if v is None:
        return math.nan
    if v in ("inf", "-inf") or (isinstance(v, (int, float)) and not isinstance(v, bool)):
        return float(v)
    raise TypeError(f"a number, null, 'inf' or '-inf'; got {v!r}")


#: How a JSON value becomes a field of a given annotation.
_CONVERT: dict[str, Callable[[Any], Any]] = {"float": _number, "int": int, "str": str}


def _revive(cls: Any, item: Any, where: str) -> Any:
    """An :class:`Entry`, :class:`Answer` or :class:`Provenance` from its JSON object."""
    if not isinstance(item, dict):
        raise ConfigError(f"{where} must be a JSON object; got {type(item).__name__}")
    kw: dict[str, Any] = {}
    for f in fields(cls):
        if f.name not in item:
            raise ConfigError(f"{where} must have the key {f.name!r}; it has "
                              f"{', '.join(map(repr, item)) or 'none'}")  # fmt: skip
        v, kind = item[f.name], str(f.type)
        try:
            if kind.startswith("tuple["):
                each = _CONVERT[kind[6:].split(",")[0]]
                kw[f.name] = tuple(each(x) for x in v)
            else:
                kw[f.name] = _CONVERT[kind](v)
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{where}.{f.name} must be of type {kind}; got {v!r} ({err})") \
                from None
    return cls(**kw)


def _read_episodes(
    doc: dict[str, Any], path: Path, ids: tuple[str, ...], n_episodes: int
) -> tuple[tuple[tuple[str, str, FloatArray], ...], tuple[tuple[str, str, FloatArray], ...]]:
    """The ``episodes`` and ``nees`` of a :class:`Leaderboard` from the arrays beside its JSON."""
    if "episodes" not in doc:
        return (), ()
    try:
        labels, file = doc["episodes"]["rows"], doc["episodes"]["file"]
        nees_labels = doc["episodes"].get("nees_rows", {})
        with np.load(path.parent / Path(file).name, allow_pickle=False) as npz:
            arrays = {env_id: npz[slug(env_id)] for env_id in ids if labels.get(env_id)}
            curves = {env_id: npz[f"nees_{slug(env_id)}"] for env_id in ids
                      if nees_labels.get(env_id)}  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise ConfigError(f"the per-episode ratios of {path} must be readable; got {err!r}") \
            from None
    out = []
    for env_id, a in arrays.items():
        if a.shape != (len(labels[env_id]), n_episodes):
            raise ConfigError(f"the ratios of {env_id} beside {path} must have shape "
                              f"({len(labels[env_id])}, {n_episodes}); got {a.shape}")
        out += [(env_id, str(row), a[i].astype(np.float64)) for i, row in enumerate(labels[env_id])]
    nees = []
    for env_id, c in curves.items():
        if c.ndim != 3 or c.shape[:2] != (len(nees_labels[env_id]), 3):
            raise ConfigError(f"the NEES curves of {env_id} beside {path} must have shape "
                              f"({len(nees_labels[env_id])}, 3, T); got {c.shape}")  # fmt: skip
        nees += [(env_id, str(row), c[i].astype(np.float64))
                 for i, row in enumerate(nees_labels[env_id])]  # fmt: skip
    return tuple(out), tuple(nees)


def episode_ratios(board: Leaderboard) -> dict[str, dict[str, FloatArray]]:
    """``{env_id: {row: r_i}}``: a baseline's or bound's name, or a run's folder, to its ratios."""
    out: dict[str, dict[str, FloatArray]] = {}
    for env_id, row, ratios in board.episodes:
        out.setdefault(env_id, {})[row] = ratios
    return out


def read_leaderboard(path: str | Path) -> Leaderboard:
    """The :class:`Leaderboard` a :func:`write_leaderboard` call saved as ``leaderboard.json``.

    Its per-episode ratios (``episodes.npz`` beside it) come back as :attr:`Leaderboard.episodes`.

    Parameters
    ----------
    path : path
        ``<out>/<name>/leaderboard.json``.

    Raises
    ------
    ConfigError
        One line naming the file if it is missing, not JSON, or not a leaderboard's data.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ConfigError(f"the leaderboard data must be a readable JSON file at {path}; "
                          f"got {err}") from None  # fmt: skip
    if not isinstance(doc, dict):
        raise ConfigError(f"{path} must hold a JSON object; got {type(doc).__name__}")
    missing = [k for k in ("provenance", "ids", "n_episodes", "seed", "rows", "answers")
               if k not in doc]  # fmt: skip
    if missing:
        raise ConfigError(f"{path} must have the keys {', '.join(missing)}: it is not the data "
                          "of obsgym leaderboard")  # fmt: skip
    ids, n_episodes = tuple(str(i) for i in doc["ids"]), int(doc["n_episodes"])
    episodes, nees = _read_episodes(doc, path, ids, n_episodes)
    return Leaderboard(
        ids=ids,
        rows=tuple(_revive(Entry, r, f"{path}: rows[{i}]") for i, r in enumerate(doc["rows"])),
        n_episodes=n_episodes, seed=int(doc["seed"]),
        provenance=_revive(Provenance, doc["provenance"], f"{path}: provenance"),
        skipped=tuple((str(d["path"]), str(d["reason"])) for d in doc.get("skipped", ())),
        notes=tuple((str(d["path"]), str(d["reason"])) for d in doc.get("notes", ())),
        answers=tuple(_revive(Answer, a, f"{path}: answers[{i}]")
                      for i, a in enumerate(doc["answers"])),
        episodes=episodes, nees=nees,
    )  # fmt: skip
