"""The one scoring engine: estimators x one id's seeded report episodes -> one :class:`Scores`.

Every number ``obsgym evaluate``, ``report``, ``score`` and ``leaderboard`` prints, and the docs'
score tables, comes from :func:`score_id`. Episode ``i`` is the one ``reset(seed=seed + i)``
draws; every row of one :class:`Scores` is scored on the same episodes, at the seed the caller
passes (candidates are called with it).

How each row is scored:

- ``baseline`` and ``bound`` rows (:func:`obsgym.reference.available_estimators`): on an id with
  per-episode unknowns ``theta`` at array level (``runner.filter`` on the episodes;
  ``kalman_oracle`` from the known ``theta``); on the other ids as the env scores them, through
  :func:`train.sb3.rollout.rollout` with :class:`train.sb3.policies.BaselinePolicy` on the paired
  Estimate id. A row is a ``bound`` when it is not implementable (``kalman_oracle``) or is the
  Bayes bound of a score (:attr:`obsgym.reference.EstimatorSpec.bound_of`);
- ``agent`` and ``yours`` rows are :class:`Candidate` objects: ``estimate(episodes)`` returns a
  :class:`~train.sb3.rollout.Rollout` (a policy that acted on the env) or the estimates ``x_hat``
  of shape ``(N, T, n)`` on :attr:`Episodes.data`, or ``(x_hat, P)`` with its error covariances
  ``P[k|k]`` of shape ``(N, T, n, n)``.

Each row keeps its per-episode ratios ``r_i = sum_k ||x[k] - x_hat[k|k]||^2 / sum_k mse_ref[k]``
(``inf`` for a diverged episode) and its per-episode absolute errors ``(1 / (T n)) sum_k ||x[k] -
x_hat[k|k]||^2``. :meth:`Scores.stats` derives every column (lower is better everywhere; 0 dB is
the id's ``mse_ref``: the covariance-matched Kalman filter, on ids with unknowns the clairvoyant
one):

- ``MSE dB`` = ``10 log10(mean_i r_i)`` with a Student-t 95 % interval
  (:func:`baselines.metrics.db_summary`);
- ``Δ vs kalman`` and ``Δ vs best baseline``: paired differences on the same episodes
  (:func:`train.sb3.rollout.paired_db`); the best baseline is the ``baseline`` row of lowest MSE
  dB (bounds are never ranked);
- ``gap closed`` (ids with unknowns only): ``(dB_kalman - dB) / (dB_kalman - dB_oracle)``, the
  share of the nominal filter's gap to the clairvoyant bound ``kalman_oracle`` that a row closes;
  defined only where that gap is significant (the lower end of the paired 95 % interval of
  ``kalman`` against ``kalman_oracle`` at least :data:`GAP_MIN_DB`); elsewhere (the nominal filter
  is the clairvoyant one) it is NaN;
- ``gap to Bayes``: the paired difference to the Bayes bound of that column: the row with
  ``bound_of == "mse"`` beside ``MSE dB``, the one with ``bound_of == "abs_mse"`` beside ``abs MSE
  dB`` (``10 log10`` of the mean absolute error, in the state's units).

A row whose estimator reports ``P[k|k]`` (a baseline with ``has_covariance``, a candidate that
returns ``(x_hat, P)``) also gets its :class:`~train.evaluation.consistency.Consistency`:
ANEES with its chi-square band and verdict, the coverage of the 95 % ellipsoids, and the NLL in
dB against the id's reference filter (:func:`~train.evaluation.consistency.reference_nll` of the
``kalman`` runner's ``P[k|k]``; on ids with unknowns, of the clairvoyant filter's). A baseline's
consistency comes from ``runner.filter(..., return_cov=True)`` on the report episodes (its
estimates with its covariances: on ids with outliers, before the env's action clipping).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from baselines.bank import bank_filter
from baselines.errors import ObsGymError
from baselines.metrics import db_summary
from obsgym import datasets
from obsgym.envs import SCENARIO_KWARGS, make_problem
from obsgym.outliers import NoOutliers
from obsgym.reference import EstimatorSpec, available_estimators, training_episodes
from obsgym.uncertain import UncertainScenario
from train.config import REPORT_SEED, paired_estimate_id, resolve_env_id
from train.evaluation.consistency import (
    Consistency,
    consistency,
    innovation_score,
    kalman_innovations,
)
from train.evaluation.memory import check_episode_memory
from train.sb3.policies import BaselinePolicy
from train.sb3.rollout import Rollout, paired_db, rollout, summarize

__all__ = [
    "DEFAULT_EPISODES", "GAP_MIN_DB", "KINDS", "Candidate", "Episodes", "Paired", "Row",
    "RowStats", "Scores", "baseline_specs", "check_episodes", "score_id", "uncertain_scenario",
    "window_ratios",
]  # fmt: skip

FloatArray = NDArray[np.float64]

#: Report episodes per id, the default of every command: one number per baseline, id, count.
DEFAULT_EPISODES = 1000

#: The row kinds, in table order.
KINDS = ("yours", "agent", "baseline", "bound")

#: Smallest gap (dB, the lower end of its paired 95 % interval) from ``kalman`` to the
#: clairvoyant bound for which ``gap closed`` is defined.
GAP_MIN_DB = 0.05


def window_ratios(
    x: FloatArray, x_hat: FloatArray, mse_ref: FloatArray, steps: tuple[int, int] | None = None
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
        ``inf`` for an episode whose estimate is not finite (diverged).

    Raises
    ------
    ValueError
        If ``steps`` is not such a pair, or the shapes disagree.
    """
    x, x_hat, mse_ref = (np.asarray(a, dtype=np.float64) for a in (x, x_hat, mse_ref))
    if x.ndim != 3 or x_hat.shape != x.shape or mse_ref.shape != x.shape[:2]:
        raise ValueError(f"x, x_hat must have one shape (N, T, n) and mse_ref (N, T); got "
                         f"{x.shape}, {x_hat.shape} and {mse_ref.shape}")  # fmt: skip
    sl = _window(x.shape[1], steps)
    finite = np.all(np.isfinite(x_hat[:, sl]), axis=(1, 2))
    err = ((x[:, sl] - np.where(finite[:, None, None], x_hat[:, sl], 0.0)) ** 2).sum(axis=(1, 2))
    return np.where(finite, err / mse_ref[:, sl].sum(axis=1), np.inf)


def _window(T: int, steps: tuple[int, int] | None) -> slice:
    start, stop = (0, T) if steps is None else steps
    integers = isinstance(start, (int, np.integer)) and isinstance(stop, (int, np.integer))
    if not (integers and 0 <= start < stop <= T):
        raise ValueError(f"steps must be (start, stop) with 0 <= start < stop <= {T}; "
                         f"got {steps!r}")  # fmt: skip
    return slice(int(start), int(stop))


def check_episodes(n_episodes: Any, env_id: str) -> int:
    """``n_episodes`` as an int >= 2 that fits in memory for ``env_id``; one-line errors.

    Raises
    ------
    ValueError
        If it is not an integer >= 2 (an interval needs two episodes).
    train.evaluation.memory.InsufficientMemoryError
        If that many episodes of ``env_id`` do not fit in the available memory.
    """
    integer = isinstance(n_episodes, (int, np.integer)) and not isinstance(n_episodes, bool)
    if not integer or n_episodes < 2:
        raise ValueError(f"n_episodes must be an integer >= 2; got {n_episodes!r}")
    check_episode_memory(env_id, int(n_episodes))
    return int(n_episodes)


@dataclass(frozen=True)
class Episodes:
    """The seeded report episodes a :class:`Candidate` is scored on.

    Attributes
    ----------
    env_id : str
        The id of the table (a Gain or an Estimate id).
    est_id : str
        Its Estimate id (array-level estimates are scored on its episodes, the same ones).
    n_episodes, seed : int
        Episode ``i`` is ``reset(seed=seed + i)``.
    env_kwargs : dict
        Keyword arguments of ``gym.make``.
    """

    env_id: str
    est_id: str
    n_episodes: int
    seed: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    @functools.cached_property
    def data(self) -> datasets.EpisodeData:
        """The episodes' arrays (``y``, ``u``, ``mask``, ``x``, ``mse_ref``) on the Estimate id."""
        kwargs = {k: v for k, v in self.env_kwargs.items() if k != "gain_scale"}
        return datasets.episodes(self.est_id, seed=self.seed, n_episodes=self.n_episodes, **kwargs)


@dataclass(frozen=True)
class Candidate:
    """An estimator to score beside the baselines: a trained run (``agent``) or ``yours``.

    Attributes
    ----------
    name, kind, description, form : str
    estimate : callable
        ``estimate(episodes)`` with an :class:`Episodes`: a :class:`~train.sb3.rollout.Rollout`
        of those episodes (a policy acting on the env), ``x_hat`` (N, T, n) on
        ``episodes.data``, or ``(x_hat, P)`` with ``P[k|k]`` of shape (N, T, n, n).
    time_s : float
        Training wall time (NaN if unknown).
    """

    name: str
    kind: str
    description: str
    estimate: Callable[[Episodes], Rollout | FloatArray | tuple[FloatArray, FloatArray]]
    form: str = ""
    time_s: float = math.nan


@dataclass(frozen=True, eq=False)
class Row:
    """One estimator on the episodes of a :class:`Scores` (compared by identity: arrays).

    Attributes
    ----------
    name : str
    kind : {"yours", "agent", "baseline", "bound"}
    description, form : str
    ratios : ndarray, shape (N,)
        Per-episode ``sum_k ||x - x_hat||^2 / sum_k mse_ref[k]`` (inf: diverged).
    abs_mse : ndarray, shape (N,)
        Per-episode mean squared error per state component.
    summary : dict
        ``n_episodes``, ``mse_db``, ``ci_low_db``, ``ci_high_db``, ``mean_ratio``, ``diverged``;
        rows that acted on the env add every metric of :func:`train.sb3.rollout.summarize`.
    bound_of : {None, "mse", "abs_mse"}
        The score this row is the Bayes bound of.
    time_s : float
        Design time of a baseline (``spec.build``, all phases), training time of an agent.
    scored_on : str
        The id whose env it ran on (a Gain id's baselines run on its Estimate id).
    unclipped_db : float or None
        On ids with outliers, a baseline's MSE dB from ``runner.filter`` (no action clipping).
    first_x_hat : ndarray, shape (T, n), optional
        Its estimates on the first episode (plots).
    rollout : Rollout or None
        The rollout, for rows that acted on the env.
    consistency : Consistency or None
        For rows that report a covariance ``P[k|k]`` (None: no covariance, or not finite).
    """

    name: str
    kind: str
    description: str
    ratios: FloatArray
    abs_mse: FloatArray
    summary: dict[str, Any]
    form: str = ""
    bound_of: str | None = None
    time_s: float = math.nan
    scored_on: str = ""
    unclipped_db: float | None = None
    first_x_hat: FloatArray | None = None
    rollout: Rollout | None = None
    consistency: Consistency | None = None

    @property
    def mse_db(self) -> float:
        return float(self.summary["mse_db"])


@dataclass(frozen=True)
class Paired:
    """A paired difference on the same episodes: ``10 log10(mean a / mean b)`` and its 95 % CI."""

    against: str
    delta_db: float
    ci_low_db: float
    ci_high_db: float

    @classmethod
    def of(cls, a: FloatArray, b: FloatArray, against: str) -> Paired:
        d = paired_db(a, b)
        return cls(against, d["delta_db"], d["ci_low_db"], d["ci_high_db"])


@dataclass(frozen=True)
class RowStats:
    """Every derived column of one row (see the module docstring). None/NaN: not defined."""

    mse_db: float
    ci_low_db: float
    ci_high_db: float
    diverged: int
    vs_kalman: Paired | None
    vs_best: Paired | None
    gap_closed: float
    to_bound_mse: Paired | None
    abs_db: float
    to_bound_abs: Paired | None


@dataclass(frozen=True)
class Scores:
    """Every row of one id on the same seeded episodes: the engine's one result type.

    Attributes
    ----------
    env_id : str
    n_episodes, seed : int
        Episode ``i`` is ``reset(seed=seed + i)``.
    uncertain : bool
        The id draws unknowns ``theta`` per episode (0 dB is then the clairvoyant filter).
    rows : tuple of Row
        Yours, agents, baselines, bounds (in that order).
    scenario : object
        The id's scenario (its description, prior and outlier model).
    steps : (int, int) or None
        Rows scored over steps ``start <= k < stop`` only.
    first_x : ndarray, shape (T, n)
        The first episode's true states.
    first_mse_ref : ndarray, shape (T,)
    theta : ndarray, shape (N, d), optional
        The episodes' unknowns (ids with unknowns).
    """

    env_id: str
    n_episodes: int
    seed: int
    uncertain: bool
    rows: tuple[Row, ...]
    scenario: Any
    steps: tuple[int, int] | None = None
    first_x: FloatArray | None = None
    first_mse_ref: FloatArray | None = None
    theta: FloatArray | None = None

    def row(self, name: str) -> Row:
        """The row called ``name``; ``KeyError`` naming the rows otherwise."""
        for r in self.rows:
            if r.name == name:
                return r
        raise KeyError(f"no row {name!r}; the rows are {', '.join(r.name for r in self.rows)}")

    def find(self, name: str) -> Row | None:
        return next((r for r in self.rows if r.name == name), None)

    @property
    def has_outliers(self) -> bool:
        return not isinstance(getattr(self.scenario, "outliers", None), (NoOutliers, type(None)))

    def best(self) -> Row | None:
        """The ``baseline`` row of lowest MSE dB (bounds, agents and yours are not ranked)."""
        ranked = [r for r in self.rows if r.kind == "baseline" and math.isfinite(r.mse_db)]
        return min(ranked, key=lambda r: r.mse_db) if ranked else None

    def bound(self, metric: str) -> Row | None:
        """The Bayes bound of ``metric`` (``"mse"`` or ``"abs_mse"``), if the id has one."""
        return next((r for r in self.rows if r.bound_of == metric), None)

    @functools.cached_property
    def _gap(self) -> tuple[Row, Row] | None:
        kalman, oracle = self.find("kalman"), self.find("kalman_oracle")
        if not self.uncertain or kalman is None or oracle is None:
            return None
        if Paired.of(kalman.ratios, oracle.ratios, oracle.name).ci_low_db < GAP_MIN_DB:
            return None
        return kalman, oracle

    @property
    def gap_defined(self) -> bool:
        """``gap closed`` is defined on this id (see :data:`GAP_MIN_DB`)."""
        return self._gap is not None

    def gap_closed(self, mse_db: float) -> float:
        """``(dB_kalman - mse_db) / (dB_kalman - dB_oracle)``; NaN where not defined."""
        if self._gap is None:
            return math.nan
        k, o = self._gap
        return (k.mse_db - mse_db) / (k.mse_db - o.mse_db)

    def stats(self, row: Row | str) -> RowStats:
        """The derived columns of ``row`` (a row or its name)."""
        r = self.row(row) if isinstance(row, str) else row
        s = r.summary

        def vs(other: Row | None, metric: str = "ratios") -> Paired | None:
            if other is None or other is r:
                return None
            return Paired.of(getattr(r, metric), getattr(other, metric), other.name)

        finite = np.all(np.isfinite(r.abs_mse))
        return RowStats(
            mse_db=float(s["mse_db"]),
            ci_low_db=float(s["ci_low_db"]),
            ci_high_db=float(s["ci_high_db"]),
            diverged=int(s["diverged"]),
            vs_kalman=vs(self.find("kalman")),
            vs_best=vs(self.best()),
            gap_closed=self.gap_closed(r.mse_db),
            to_bound_mse=vs(self.bound("mse")),
            abs_db=float(10 * np.log10(np.mean(r.abs_mse))) if finite else math.inf,
            to_bound_abs=vs(self.bound("abs_mse"), "abs_mse"),
        )


# ------------------------------------------------------------------------ scoring
def _scenario(env_id: str, env_kwargs: dict[str, Any]) -> Any:
    env = gym.make(env_id, **env_kwargs)
    try:
        return env.unwrapped.scenario  # type: ignore[attr-defined]
    finally:
        env.close()


def _scenario_kwargs(env_kwargs: dict[str, Any] | None) -> dict[str, Any]:
    return {k: v for k, v in (env_kwargs or {}).items() if k in ("scenario", *SCENARIO_KWARGS)}


def uncertain_scenario(
    env_id: str, env_kwargs: dict[str, Any] | None = None
) -> UncertainScenario | None:
    """The scenario of ``env_id`` (with ``env_kwargs``) if it has unknowns theta, else None."""
    sc = _scenario(resolve_env_id(env_id), dict(env_kwargs or {}))
    return sc if isinstance(sc, UncertainScenario) else None


def baseline_specs(
    env_id: str, env_kwargs: dict[str, Any] | None = None
) -> tuple[str, dict[str, EstimatorSpec]]:
    """The Estimate id baselines of ``env_id`` run on, and the estimators that apply there."""
    est_id = paired_estimate_id(env_id)
    return est_id, available_estimators(_scenario(est_id, _scenario_kwargs(env_kwargs)))


def _spec_fields(spec: EstimatorSpec, eps: Episodes, time_s: float) -> dict[str, Any]:
    """The :class:`Row` fields of a baseline or bound, from its spec."""
    kind = "bound" if not spec.implementable or spec.bound_of is not None else "baseline"
    return {"name": spec.name, "kind": kind, "description": spec.description, "form": spec.form,
            "bound_of": spec.bound_of, "time_s": time_s, "scored_on": eps.est_id}  # fmt: skip


def _array_summary(ratios: FloatArray) -> dict[str, Any]:
    db = lo = hi = mean = math.inf
    if np.all(np.isfinite(ratios)):
        s = db_summary(ratios, 1.0)
        db, lo, hi, mean = s.mean_db, s.ci_low_db, s.ci_high_db, s.mean_ratio
    return {"n_episodes": len(ratios), "mse_db": db, "ci_low_db": lo, "ci_high_db": hi,
            "mean_ratio": mean, "diverged": int(np.sum(~np.isfinite(ratios)))}  # fmt: skip


def _abs_mse(x: FloatArray, x_hat: FloatArray, steps: tuple[int, int] | None) -> FloatArray:
    sl = _window(x.shape[1], steps)
    err = np.mean((x[:, sl] - x_hat[:, sl]) ** 2, axis=(1, 2))
    return np.where(np.isfinite(err), err, np.inf)


def _rollout_row(r: Rollout, steps: tuple[int, int] | None, **fields: Any) -> Row:
    if steps is None:
        ratios, summary = r.ratios(), summarize(r)
        abs_mse = np.where(r.diverged, np.inf, r.episode_mse())
    else:
        ratios = window_ratios(r.x, r.x_hat, r.mse_ref, steps)
        summary, abs_mse = _array_summary(ratios), _abs_mse(r.x, r.x_hat, steps)
    return Row(ratios=np.asarray(ratios, dtype=np.float64),
               abs_mse=np.asarray(abs_mse, dtype=np.float64), summary=summary,
               first_x_hat=r.x_hat[0], rollout=r, **fields)  # fmt: skip


def _array_row(
    x: FloatArray, x_hat: FloatArray, mse_ref: FloatArray, steps: Any, **fields: Any
) -> Row:
    ratios = window_ratios(x, x_hat, mse_ref, steps)
    return Row(ratios=ratios, abs_mse=_abs_mse(x, x_hat, steps), summary=_array_summary(ratios),
               first_x_hat=x_hat[0], **fields)  # fmt: skip


@dataclass(frozen=True)
class _ArrayRun:
    """A baseline's ``runner.filter`` on the episodes: ``x_hat``, ``P`` and innovations."""

    x_hat: FloatArray
    P: FloatArray | None
    innovations: tuple[FloatArray, FloatArray] | None


def _array_filter(
    spec: EstimatorSpec, data: datasets.EpisodeData, period: int, outliers: bool
) -> _ArrayRun | None:
    """A baseline's ``runner.filter`` on the episodes (no action clipping) and its ``P[k|k]``.

    One design per sampling phase of step 0 (``spec.build(phase=...)``). ``P`` is None for a
    runner without a covariance (``has_covariance``); such a runner is not run at all (None)
    unless the id has ``outliers`` (its unclipped MSE dB needs its estimates). A Kalman
    filter's innovations ``(nu, S)`` come along (:func:`~train.evaluation.consistency.
    kalman_innovations`).
    """
    phases = np.asarray(data.start) % period
    runners = {int(phase): spec.build(phase=int(phase)) for phase in np.unique(phases)}
    with_cov = all(getattr(r, "has_covariance", False) for r in runners.values())
    if not (with_cov or outliers):
        return None
    N, T, n = data.x.shape
    x_hat = np.empty_like(data.x)
    P = np.empty((N, T, n, n)) if with_cov else None
    p = data.y.shape[-1]
    nu, S = np.zeros((N, T, p)), np.zeros((N, T, p, p))
    kalman = True
    for phase, runner in runners.items():
        rows = np.flatnonzero(phases == phase)
        args = (data.y[rows], data.u[rows], data.mask[rows])
        if P is not None:
            x_hat[rows], P[rows] = runner.filter(*args, return_cov=True)
        else:
            x_hat[rows] = runner.filter(*args)
        inn = kalman_innovations(runner, *args) if kalman else None
        kalman = inn is not None
        if inn is not None:
            nu[rows], S[rows] = inn
    return _ArrayRun(x_hat, P, (nu, S) if kalman else None)


def _unclipped_db(x_hat: FloatArray, data: datasets.EpisodeData) -> float:
    """The MSE dB of array-level estimates (a baseline's ``runner.filter``, no clipping)."""
    mse = np.mean((data.x - x_hat) ** 2, axis=(1, 2))
    return float(db_summary(mse, data.mse_ref.mean(axis=1) / data.x.shape[2]).mean_db)


def _plain_reference(sc: Any, data: datasets.EpisodeData) -> FloatArray:
    """``P[k|k]`` of the reference filter of an id without unknowns (its ``kalman`` runner)."""
    out = _array_filter(available_estimators(sc)["kalman"], data, sc.sensing.period, False)
    assert out is not None and out.P is not None  # the Kalman filter has a covariance
    return out.P


def _rollout_baseline(spec: EstimatorSpec, eps: Episodes) -> Row:
    """A baseline acting on the Estimate env through :class:`BaselinePolicy`."""
    policies: list[BaselinePolicy] = []

    def make(env: Any) -> BaselinePolicy:
        policies.append(BaselinePolicy(spec, env))
        return policies[-1]

    t0 = time.perf_counter()
    r = rollout(make, eps.est_id, eps.n_episodes, eps.seed, _scenario_kwargs(eps.env_kwargs))
    r.wall_time = time.perf_counter() - t0
    return _rollout_row(r, None, **_spec_fields(spec, eps, policies[-1].design_time))


def _plain_baselines(
    specs: dict[str, EstimatorSpec], eps: Episodes, sc: Any, cache: dict[Any, Row] | None,
    P_ref: Callable[[], FloatArray],
) -> list[Row]:  # fmt: skip
    outliers = not isinstance(sc.outliers, NoOutliers)
    rows = []
    for name, spec in specs.items():
        key = (eps.est_id, repr(sorted(_scenario_kwargs(eps.env_kwargs).items())), name,
               eps.n_episodes, eps.seed)  # fmt: skip
        row = None if cache is None else cache.get(key)
        if row is None:
            row = _rollout_baseline(spec, eps)
            run = _array_filter(spec, eps.data, sc.sensing.period, outliers)
            extra: dict[str, Any] = {}
            if run is not None and outliers:
                extra["unclipped_db"] = _unclipped_db(run.x_hat, eps.data)
            if run is not None and run.P is not None:
                c = consistency(eps.data.x, run.x_hat, run.P, P_ref())
                if c is not None and run.innovations is not None:
                    c = dataclasses.replace(c, anis=innovation_score(*run.innovations,
                                                                     eps.data.mask))  # fmt: skip
                extra["consistency"] = c
            row = dataclasses.replace(row, **extra)
            if cache is not None:
                cache[key] = row
        rows.append(row)
    return rows


def _uncertain_baselines(
    sc: UncertainScenario, specs: dict[str, EstimatorSpec], eps: Episodes, steps: Any
) -> tuple[list[Row], Any, FloatArray, FloatArray]:
    ep = training_episodes(sc, eps.n_episodes, eps.seed)
    refs = make_problem(sc).references(ep)
    _window(ep.x.shape[1], steps)  # a bad window fails before any run
    plant = sc.plant
    oracle = bank_filter(sc.models(ep.theta), plant.x0_mean, plant.P0, ep.y, ep.u, ep.mask,
                         covariances=True)  # fmt: skip
    assert oracle.P_post is not None
    P_ref = oracle.P_post
    rows = []
    for spec in specs.values():
        t0 = time.perf_counter()
        P: FloatArray | None = None
        if spec.implementable:
            runner = spec.build()
            t1 = time.perf_counter()
            if getattr(runner, "has_covariance", False):
                x_hat, P = runner.filter(ep.y, ep.u, ep.mask, return_cov=True)
            else:
                x_hat = runner.filter(ep.y, ep.u, ep.mask)
        else:  # the clairvoyant filter, the id's reference
            t1, x_hat, P = t0, oracle.x_post, P_ref
        row = _array_row(ep.x, x_hat, refs.mse, steps, **_spec_fields(spec, eps, t1 - t0))
        c = None if P is None else consistency(ep.x, x_hat, P, P_ref, steps)
        inn = kalman_innovations(runner, ep.y, ep.u, ep.mask) if spec.implementable else None
        if c is not None and inn is not None:
            c = dataclasses.replace(c, anis=innovation_score(*inn, ep.mask, steps))
        rows.append(dataclasses.replace(row, consistency=c) if c is not None else row)
    return rows, ep, refs.mse, P_ref


def _candidate_row(
    c: Candidate, eps: Episodes, steps: Any, P_ref: Callable[[], FloatArray]
) -> Row:
    fields = {"name": c.name, "kind": c.kind, "description": c.description, "form": c.form,
              "time_s": c.time_s}  # fmt: skip
    out = c.estimate(eps)
    if isinstance(out, Rollout):
        return _rollout_row(out, steps, scored_on=out.env_id, **fields)
    data = eps.data
    x_hat, P = out if isinstance(out, tuple) else (out, None)
    row = _array_row(data.x, x_hat, data.mse_ref, steps, scored_on=eps.est_id, **fields)
    if P is None:
        return row
    return dataclasses.replace(row, consistency=consistency(data.x, x_hat, P, P_ref(), steps))


class EpisodeMismatchError(ObsGymError, RuntimeError):
    """Two rows of one table did not see the same true states."""


def _check_same(env_id: str, eps: Episodes, first_x: FloatArray, rows: Sequence[Row]) -> None:
    """Every candidate row saw the baselines' true states (array rows: ``eps.data``)."""
    for r in rows:
        if r.rollout is None and not np.allclose(eps.data.x[0], first_x, rtol=1e-9, atol=1e-9):
            raise EpisodeMismatchError(f"{env_id}: {r.name} did not see the baselines' episodes")
    for r in rows:
        if r.rollout is None:
            continue
        x = r.rollout.x[0]
        ok = np.isfinite(x)
        if x.shape != first_x.shape or not np.allclose(x[ok], first_x[ok], rtol=1e-9, atol=1e-9):
            raise EpisodeMismatchError(
                f"{env_id}: {r.name} did not see the same episodes as the baselines "
                "(same seeds must give the same true states)"
            )


def score_id(
    env_id: str, n_episodes: int = DEFAULT_EPISODES, seed: int = REPORT_SEED, *,
    candidates: Sequence[Candidate] = (), names: Sequence[str] | None = None,
    env_kwargs: dict[str, Any] | None = None, steps: tuple[int, int] | None = None,
    cache: dict[Any, Row] | None = None, skip: Callable[[Candidate, str], None] | None = None,
) -> Scores:  # fmt: skip
    """Score the candidates and every applicable baseline and bound of ``env_id``.

    Parameters
    ----------
    env_id : str
        A registered id (the ``obsgym/`` namespace may be left out).
    n_episodes : int
        At least 2 (an interval needs two); checked against the available memory.
    seed : int
        Episode ``i`` is ``reset(seed=seed + i)``, for every row.
    candidates : sequence of Candidate
        Agents and your estimators, each called with the :class:`Episodes` of this table.
    names : sequence of str, optional
        Only these baselines and bounds (default: all).
    env_kwargs : dict, optional
        Keyword arguments of ``gym.make`` (``scenario=...``).
    steps : (int, int), optional
        Score over steps ``start <= k < stop`` of each episode only.
    cache : dict, optional
        Baseline rows scored by earlier calls given the same dict, reused (a Gain id shares
        its Estimate id's baseline rows: the same episodes).
    skip : callable, optional
        ``skip(candidate, reason)``: a candidate that fails (a run that cannot act on the id, a
        truncated model) is left out with its one-line reason; without it the error propagates.

    Returns
    -------
    Scores
    """
    env_id = resolve_env_id(env_id)
    n_episodes = check_episodes(n_episodes, env_id)
    kwargs = dict(env_kwargs or {})
    eps = Episodes(env_id, paired_estimate_id(env_id), n_episodes, int(seed), kwargs)
    sc = _scenario(eps.est_id, _scenario_kwargs(kwargs))
    specs = {k: v for k, v in available_estimators(sc).items() if names is None or k in names}
    uncertain = isinstance(sc, UncertainScenario)
    theta = None
    if uncertain:
        base, ep, mse_ref, known = _uncertain_baselines(sc, specs, eps, steps)
        first_x, first_ref, theta = ep.x[0], mse_ref[0], ep.theta
        P_ref: Callable[[], FloatArray] = functools.cache(lambda: known)
    elif steps is not None:
        raise ValueError("steps applies to ids with unknowns theta only")
    else:
        P_ref = functools.cache(lambda: _plain_reference(sc, eps.data))
        base = _plain_baselines(specs, eps, sc, cache, P_ref)
        first: Any = base[0].rollout if base else eps.data
        first_x, first_ref = first.x[0], first.mse_ref[0]
    mine = []
    for c in candidates:
        try:
            mine.append(_candidate_row(c, eps, steps, P_ref))
        except (ObsGymError, ValueError, TypeError, RuntimeError, OSError) as err:
            if skip is None:
                raise
            skip(c, str(err).strip().splitlines()[0] if str(err).strip() else repr(err))
    _check_same(env_id, eps, first_x, mine)
    order = {k: i for i, k in enumerate(KINDS)}
    rows = sorted([*mine, *base], key=lambda r: order[r.kind])
    return Scores(env_id, n_episodes, int(seed), uncertain, tuple(rows), sc, steps, first_x,
                  first_ref, theta)  # fmt: skip
