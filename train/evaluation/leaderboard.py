"""``obsgym leaderboard``: the results page, generated from run folders and sweep records.

Rows, for every requested id (default: every registered id):

- every applicable baseline and bound (:func:`train.evaluation.evaluate.baseline_specs`;
  on an id with unknowns :func:`train.evaluation.uncertain_report.evaluate_uncertain`),
  scored on the id's seeded report episodes (episode ``i`` is
  ``reset(seed=seed + i)``) by the code of ``obsgym report``; the column is the
  MSE dB vs the id's reference with its Student-t 95 % CI over episodes;
- every learned entry found in the run folders and sweeps given: the runs of one
  (id, algorithm, configuration) (:func:`train.evaluation.aggregate.config_key`,
  the seed excluded) form one entry; each run is scored on the same episodes,
  and the entry's value is the interquartile mean (IQM) of its runs' MSE dB with
  a 95 % stratified-bootstrap interval (:func:`train.evaluation.aggregate.iqm`,
  :func:`train.evaluation.aggregate.stratified_bootstrap_ci`; no interval for a
  single seed), with the mean training time per seed from each run's ``result.json``;
- on ids with unknowns, the gap closed ``(dB_kalman - dB) / (dB_kalman - dB_oracle)``:
  the share of the nominal filter's gap to the clairvoyant bound an entry closes.

:func:`build_leaderboard` computes a :class:`Leaderboard`;
:func:`write_leaderboard` writes the Markdown page, its data (CSV and JSON, every
number of the page) and one bar chart with intervals per id. The page names the
commit, the machine, the date and the command that regenerates it; no number on
it is typed by hand.
"""

from __future__ import annotations

import csv
import datetime
import math
import os
import platform
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import obsgym
from baselines.errors import ObsGymError
from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.threads import blas_threads, limit_blas_threads
from train.config import REPORT_SEED, CLIError, resolve_env_id
from train.evaluation.aggregate import config_key, iqm, stratified_bootstrap_ci
from train.evaluation.evaluate import baseline_specs, evaluate_baseline, evaluate_run
from train.evaluation.rollout import summarize
from train.evaluation.runs import SavedRun, SkippedRun, load_run, scan_runs
from train.evaluation.uncertain_report import evaluate_uncertain, is_uncertain
from train.io import jsonable, slug, write_json
from train.sweep.records import DONE, SweepRecords

__all__ = [
    "Entry",
    "Leaderboard",
    "Provenance",
    "build_leaderboard",
    "collect_runs",
    "provenance",
    "write_leaderboard",
]

#: Kinds of rows.
BASELINE, BOUND, LEARNED = "baseline", "bound", "learned"

#: Columns of the CSV file (the fields of :class:`Entry`).
FIELDS = (
    "env_id",
    "entry",
    "kind",
    "statistic",
    "mse_db",
    "ci_low_db",
    "ci_high_db",
    "gap_closed",
    "n_seeds",
    "seeds",
    "seed_mse_db",
    "train_time_s",
    "scored_on",
    "description",
    "runs",
)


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
        On ids with unknowns; NaN elsewhere.
    n_seeds : int
        Runs of a learned entry (0 for baselines and bounds).
    seeds : tuple of int
    seed_mse_db : tuple of float
        Each run's MSE dB on the report episodes, in the order of ``seeds``.
    train_time_s : float
        Mean training wall time per seed (``result.json``); NaN for baselines.
    scored_on : str
        The id whose episodes were rolled out (a Gain id's baselines run on its Estimate id).
    description : str
    runs : tuple of str
        The run folders of a learned entry.
    """

    env_id: str
    entry: str
    kind: str
    statistic: str
    mse_db: float
    ci_low_db: float
    ci_high_db: float
    gap_closed: float = math.nan
    n_seeds: int = 0
    seeds: tuple[int, ...] = ()
    seed_mse_db: tuple[float, ...] = ()
    train_time_s: float = math.nan
    scored_on: str = ""
    description: str = ""
    runs: tuple[str, ...] = ()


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
    """

    ids: tuple[str, ...]
    rows: tuple[Entry, ...]
    n_episodes: int
    seed: int
    provenance: Provenance
    skipped: tuple[tuple[str, str], ...] = field(default=())

    def rows_of(self, env_id: str) -> list[Entry]:
        """The rows of one id, best (lowest MSE dB) first."""
        rows = [r for r in self.rows if r.env_id == env_id]
        return sorted(rows, key=lambda r: math.inf if math.isnan(r.mse_db) else r.mse_db)


# ----------------------------------------------------------------- provenance
def _git_commit(where: Path) -> str:
    try:
        head = subprocess.run(
            ["git", "-C", str(where), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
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
        machine=f"{platform.system()} {platform.machine()}",
        cpu_model=_cpu_model(),
        cores=int(cores or 0),
        python=platform.python_version(),
        command=command,
    )


# ---------------------------------------------------------------------- runs
def collect_runs(
    runs_dirs: Sequence[str | Path] = (),
    sweeps: Sequence[str | Path] = (),
    *,
    checkpoint: str = "final",
    trust_pickle: bool = False,
    trust: bool = False,
) -> tuple[list[SavedRun], list[SkippedRun]]:
    """The usable runs under ``runs_dirs`` and of the finished trials of ``sweeps``.

    Each run folder counts once (a sweep's runs usually lie under a runs folder
    given too). Folders that cannot be used are returned with their reason.
    ``trust_pickle`` and ``trust`` are :func:`train.evaluation.runs.load_run`'s.
    """
    runs: dict[Path, SavedRun] = {}
    skipped: list[SkippedRun] = []
    for root in runs_dirs:
        if not Path(root).is_dir():
            raise CLIError(f"--runs-dir must be an existing folder; got {str(root)!r}")
        found, bad = scan_runs(root, checkpoint=checkpoint, trust_pickle=trust_pickle, trust=trust)
        for run in found:
            runs.setdefault(run.path.resolve(), run)
        skipped += bad
    for sweep in sweeps:
        try:
            records = SweepRecords.load(Path(sweep))
        except CLIError as err:
            raise CLIError(str(err).replace("--resume", "--sweep", 1)) from None
        for tid, t in sorted(records.trials.items()):
            run_dir = records.run_dir(tid)
            if t["state"] != DONE or run_dir is None or run_dir.resolve() in runs:
                continue
            try:
                run = load_run(run_dir, checkpoint, trust_pickle=trust_pickle, trust=trust)
                run.check()
            except (CLIError, ObsGymError, OSError, ValueError, TypeError) as err:
                skipped.append(SkippedRun(run_dir, str(err).splitlines()[0]))
                continue
            runs[run_dir.resolve()] = run
    return sorted(runs.values(), key=lambda r: str(r.path)), skipped


def _shown(path: str | Path) -> str:
    """A run folder as the page shows it: relative to the working folder when under it."""
    p = Path(path).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


# ------------------------------------------------------------------- scoring
def _seed_stats(scores: list[float]) -> tuple[float, float, float]:
    """IQM of per-seed dB with its 95 % stratified-bootstrap interval (NaN for one seed)."""
    x = np.asarray(scores, dtype=float)
    centre = float(iqm(x))
    if len(x) < 2:
        return centre, math.nan, math.nan
    lo, hi, _ = stratified_bootstrap_ci(x, iqm)
    return centre, lo, hi


def _learned_entries(
    env_id: str,
    scored: list[tuple[SavedRun, float, str]],
    gap: Callable[[float], float],
) -> list[Entry]:
    """Group runs by (algorithm, configuration) into entries (IQM over seeds)."""
    groups: dict[tuple[str, str], list[tuple[SavedRun, float, str]]] = {}
    for item in scored:
        run = item[0]
        groups.setdefault((run.algo, config_key(run.config.as_dict())), []).append(item)
    out = []
    for (algo, key), items in sorted(groups.items()):
        items.sort(key=lambda it: it[0].config.seed)
        scores = [db for _, db, _ in items]
        centre, lo, hi = _seed_stats(scores)
        times = [float(it[0].result.get("train_time_s", math.nan)) for it in items]
        steps = items[0][0].result.get("timesteps", items[0][0].config.n_timesteps)
        out.append(
            Entry(
                env_id=env_id,
                entry=f"{algo} [{key}]",
                kind=LEARNED,
                statistic="IQM over seeds",
                mse_db=centre,
                ci_low_db=lo,
                ci_high_db=hi,
                gap_closed=gap(centre),
                n_seeds=len(items),
                seeds=tuple(it[0].config.seed for it in items),
                seed_mse_db=tuple(scores),
                train_time_s=float(np.mean(times)) if times else math.nan,
                scored_on=items[0][2],
                description=f"{algo}, {steps} training steps per seed",
                runs=tuple(_shown(it[0].path) for it in items),
            )
        )
    return out


def _same_episodes(run: SavedRun) -> bool:
    return not any(k in run.env_kwargs for k in ("scenario", *SCENARIO_KWARGS))


def _score_uncertain(
    env_id: str,
    runs: list[SavedRun],
    n_episodes: int,
    seed: int,
    skip: Callable[[SavedRun, str], None],
) -> list[Entry]:
    agents: list[tuple[str, Any]] = []
    kept: list[tuple[SavedRun, str]] = []
    for run in runs:
        try:
            r = evaluate_run(run, n_episodes, seed, env_id)
        except (CLIError, ValueError, TypeError, RuntimeError, OSError) as err:
            skip(run, str(err).strip().splitlines()[0] if str(err).strip() else repr(err))
            continue
        agents.append((str(run.path), r.ratios()))
        kept.append((run, r.env_id))
    table = evaluate_uncertain(env_id, n_episodes, seed, agents)
    kalman, oracle = table.row("kalman"), table.row("kalman_oracle")

    def gap(db: float) -> float:
        if kalman is None or oracle is None or kalman.summary is None or oracle.summary is None:
            return math.nan
        width = kalman.summary.mean_db - oracle.summary.mean_db
        return (kalman.summary.mean_db - db) / width if width else math.nan

    rows = []
    for u in table.rows:
        if u.kind == "agent":
            continue
        assert u.summary is not None
        rows.append(
            Entry(
                env_id=env_id,
                entry=u.name,
                kind=BOUND if u.kind == "bound" else BASELINE,
                statistic="mean over episodes",
                mse_db=float(u.summary.mean_db),
                ci_low_db=float(u.summary.ci_low_db),
                ci_high_db=float(u.summary.ci_high_db),
                gap_closed=float(u.gap_closed),
                scored_on=env_id,
                description=u.description,
            )
        )
    scored = []
    for run, scored_on in kept:
        row = table.row(str(run.path))
        assert row is not None and row.summary is not None
        scored.append((run, float(row.summary.mean_db), scored_on))
    return rows + _learned_entries(env_id, scored, gap)


def _score_plain(
    env_id: str,
    runs: list[SavedRun],
    n_episodes: int,
    seed: int,
    skip: Callable[[SavedRun, str], None],
    cache: dict[tuple[str, str], Entry],
) -> list[Entry]:
    est_id, specs = baseline_specs(env_id)
    rows = []
    for name, spec in specs.items():
        key = (est_id, name)
        if key not in cache:
            s = summarize(evaluate_baseline(spec, env_id, n_episodes, seed).rollout)
            cache[key] = Entry(
                env_id=est_id,
                entry=name,
                kind=BASELINE if spec.implementable else BOUND,
                statistic="mean over episodes",
                mse_db=float(s["mse_db"]),
                ci_low_db=float(s["ci_low_db"]),
                ci_high_db=float(s["ci_high_db"]),
                scored_on=est_id,
                description=spec.description,
            )
        rows.append(Entry(**{**asdict(cache[key]), "env_id": env_id}))
    scored = []
    for run in runs:
        try:
            r = evaluate_run(run, n_episodes, seed, env_id)
        except (CLIError, ValueError, TypeError, RuntimeError, OSError) as err:
            skip(run, str(err).strip().splitlines()[0] if str(err).strip() else repr(err))
            continue
        scored.append((run, float(summarize(r)["mse_db"]), r.env_id))
    return rows + _learned_entries(env_id, scored, lambda db: math.nan)


def build_leaderboard(
    env_ids: Sequence[str] | None = None,
    runs_dirs: Sequence[str | Path] = (),
    sweeps: Sequence[str | Path] = (),
    *,
    n_episodes: int = 200,
    seed: int = REPORT_SEED,
    checkpoint: str = "final",
    trust_pickle: bool = False,
    trust: bool = False,
    command: str = "",
    progress: Callable[[str], None] | None = None,
) -> Leaderboard:
    """Score every baseline, bound and learned entry on every id (see the module docstring).

    Parameters
    ----------
    env_ids : sequence of str, optional
        Default: every registered id.
    runs_dirs, sweeps : sequence of path
        Run folders are found under ``runs_dirs`` and among the finished
        trials of the sweep folders ``sweeps``.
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

    The scoring runs with the BLAS thread limit of :mod:`obsgym.threads`
    (``OBSGYM_BLAS_THREADS``; one thread unless the user asks otherwise).
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 2:
        raise CLIError(
            f"episodes must be an integer >= 2 (an interval needs two); got {n_episodes!r}"
        )
    ids = (
        tuple(dict.fromkeys(resolve_env_id(e) for e in env_ids))
        if env_ids
        else tuple(obsgym.env_ids())
    )
    runs, bad = collect_runs(
        runs_dirs, sweeps, checkpoint=checkpoint, trust_pickle=trust_pickle, trust=trust
    )
    skipped = [(_shown(s.path), s.reason) for s in bad]

    def skip(run: SavedRun, reason: str) -> None:
        skipped.append((_shown(run.path), reason))

    try:
        limit = blas_threads()
    except ValueError as err:
        raise CLIError(str(err)) from None
    with limit_blas_threads(limit):
        rows = _score_all(ids, runs, n_episodes, seed, skip, progress)
    for run in runs:
        if run.env_id not in ids:
            skip(run, f"its id {run.env_id} is not among the ids of the leaderboard")
    return Leaderboard(
        ids=ids,
        rows=tuple(rows),
        n_episodes=n_episodes,
        seed=seed,
        provenance=provenance(command),
        skipped=tuple(skipped),
    )


def _score_all(
    ids: tuple[str, ...],
    runs: list[SavedRun],
    n_episodes: int,
    seed: int,
    skip: Callable[[SavedRun, str], None],
    progress: Callable[[str], None] | None,
) -> list[Entry]:
    """The rows of every id, in the order of ``ids``."""
    rows: list[Entry] = []
    cache: dict[tuple[str, str], Entry] = {}
    for env_id in ids:
        mine = []
        for run in runs:
            if run.env_id != env_id:
                continue
            if _same_episodes(run):
                mine.append(run)
            else:
                skip(run, "its env kwargs change the scenario, so not the same episodes")
        if progress is not None:
            progress(f"{env_id}: baselines and {len(mine)} run(s)")
        if is_uncertain(env_id):
            rows += _score_uncertain(env_id, mine, n_episodes, seed, skip)
        else:
            rows += _score_plain(env_id, mine, n_episodes, seed, skip, cache)
    return rows


# ------------------------------------------------------------------- writing
def _md(text: Any) -> str:
    """``text`` safe inside a Markdown table cell (no line breaks, pipes escaped)."""
    out = " ".join(str(text).split())
    for ch in ("\\", "|", "`", "*", "[", "]", "<", ">"):
        out = out.replace(ch, "\\" + ch)
    return out


def _db(v: float) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:+.3f}"


def _interval(e: Entry) -> str:
    if not (math.isfinite(e.ci_low_db) and math.isfinite(e.ci_high_db)):
        return "n/a (one seed)" if e.kind == LEARNED else "n/a"
    return f"[{e.ci_low_db:+.3f}, {e.ci_high_db:+.3f}]"


def _percent(v: float) -> str:
    return "" if not math.isfinite(v) else f"{100 * v:.1f} %"


def _seconds(v: float) -> str:
    if not math.isfinite(v):
        return ""
    return f"{v:.1f} s" if v < 600 else f"{v / 60:.1f} min"


def _bar_chart(board: Leaderboard, env_id: str, path: Path) -> None:
    """One horizontal bar per row of ``env_id`` (MSE dB) with its interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in board.rows_of(env_id) if math.isfinite(r.mse_db)]
    colours = {BASELINE: "tab:blue", BOUND: "tab:gray", LEARNED: "tab:orange"}
    fig, ax = plt.subplots(figsize=(8.5, 1.2 + 0.32 * max(len(rows), 1)))
    y = np.arange(len(rows))
    values = np.array([r.mse_db for r in rows])
    low = np.array([r.mse_db - r.ci_low_db if math.isfinite(r.ci_low_db) else 0.0 for r in rows])
    high = np.array([r.ci_high_db - r.mse_db if math.isfinite(r.ci_high_db) else 0.0 for r in rows])
    ax.barh(y, values, xerr=np.vstack([low, high]) if rows else None,
            color=[colours[r.kind] for r in rows], capsize=3)  # fmt: skip
    ax.set_yticks(y, [r.entry for r in rows])
    ax.invert_yaxis()
    ax.axvline(0.0, color="black", linewidth=0.8)
    ax.set_xlabel("MSE dB vs the reference (95 % interval)")
    ax.set_title(f"{env_id} ({board.n_episodes} episodes)", fontsize=10)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    ax.legend(handles, ["baseline", "bound", "learned\n(IQM over seeds)"], fontsize=7,
              loc="upper left", bbox_to_anchor=(1.01, 1.0))  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _page(board: Leaderboard, data_dir: str, charts: dict[str, str]) -> list[str]:
    p = board.provenance
    last = board.seed + board.n_episodes - 1
    lines = [
        "# obsgym leaderboard",
        "",
        "Generated by `obsgym leaderboard`; every number below comes from the run folders, "
        "sweep records and baselines of this command:",
        "",
        "```",
        p.command,
        "```",
        "",
        f"- commit: `{p.commit}`",
        f"- machine: {_md(p.machine)}, {p.cores} core(s), {_md(p.cpu_model)}; Python {p.python}",
        f"- date: {p.date}",
        f"- data: [leaderboard.csv]({data_dir}/leaderboard.csv), "
        f"[leaderboard.json]({data_dir}/leaderboard.json)",
        "",
        f"Every row of an id is scored on the same {board.n_episodes} report episodes "
        f"(episode i is `reset(seed={board.seed} + i)`, seeds {board.seed}..{last}) by the "
        "code of `obsgym report`. MSE dB = `10 log10(mean_i r_i)`, "
        "`r_i = sum_k ||x[k] - x_hat[k|k]||^2 / sum_k mse_ref[k]`: 0 dB is the id's reference "
        "(the covariance-matched Kalman filter; on ids with unknowns the clairvoyant one, "
        "which knows each episode's unknowns). Baselines and bounds: the mean over episodes "
        "with a Student-t 95 % interval. Learned entries (the runs of one algorithm and "
        "configuration, one per seed): the interquartile mean (IQM) of the runs' MSE dB "
        "with a 95 % stratified-bootstrap interval (2000 resamples), and the mean training "
        "time per seed. Gap closed (ids with unknowns): "
        "`(dB_kalman - dB) / (dB_kalman - dB_kalman_oracle)`.",
        "",
    ]
    for env_id in board.ids:
        rows = board.rows_of(env_id)
        uncertain = any(math.isfinite(r.gap_closed) for r in rows)
        head = ["entry", "kind", "MSE dB", "95 % interval"]
        head += ["gap closed"] if uncertain else []
        head += ["seeds", "training time", "scored on"]
        lines += [f"## {env_id}", "", "| " + " | ".join(head) + " |",
                  "|" + "|".join("---" for _ in head) + "|"]  # fmt: skip
        for r in rows:
            cells = [_md(r.entry), r.kind, _db(r.mse_db), _interval(r)]
            cells += [_percent(r.gap_closed)] if uncertain else []
            cells += [str(r.n_seeds) if r.kind == LEARNED else "", _seconds(r.train_time_s),
                      f"`{r.scored_on}`"]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
        if not any(r.kind == LEARNED for r in rows):
            lines += ["", "No learned entry was found for this id."]
        lines += ["", f"![{_md(env_id)}]({charts[env_id]})", ""]
    if board.skipped:
        lines += ["## Runs left out", ""]
        lines += [f"- {_md(path)}: {_md(reason)}" for path, reason in board.skipped]
        lines.append("")
    return lines


def write_leaderboard(board: Leaderboard, out_dir: str | Path, name: str = "leaderboard") -> Path:
    """Write ``<out_dir>/<name>.md`` and ``<out_dir>/<name>/`` (CSV, JSON, charts); the page.

    Raises
    ------
    CLIError
        One line naming the path if a file cannot be written.
    """
    out = Path(out_dir)
    data = out / name
    try:
        data.mkdir(parents=True, exist_ok=True)
        charts = {}
        for env_id in board.ids:
            file = f"{slug(env_id)}.png"
            _bar_chart(board, env_id, data / file)
            charts[env_id] = f"{name}/{file}"
        with open(data / "leaderboard.csv", "w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(FIELDS)
            for r in board.rows:
                d = asdict(r)
                writer.writerow(
                    [" ".join(map(str, d[f])) if isinstance(d[f], tuple) else d[f] for f in FIELDS]
                )
        write_json(
            data / "leaderboard.json",
            jsonable(
                {
                    "provenance": asdict(board.provenance),
                    "ids": list(board.ids),
                    "n_episodes": board.n_episodes,
                    "seed": board.seed,
                    "rows": [asdict(r) for r in board.rows],
                    "skipped": [{"path": p, "reason": why} for p, why in board.skipped],
                }
            ),
        )
        page = out / f"{name}.md"
        page.write_text("\n".join(_page(board, name, charts)) + "\n", encoding="utf-8")
    except OSError as err:
        where = err.filename or str(out)
        raise CLIError(
            f"the leaderboard must be writable at {where}; got {err.strerror or err}"
        ) from None
    return page
