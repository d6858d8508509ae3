"""Score your own estimator on an id's report episodes, next to every applicable baseline.

:func:`score` takes the estimator in one of four forms:

- an object with ``filter(ys, us, masks)`` (the :mod:`baselines` protocol): called once
  with the batch ``(N, T, p)``, ``(N, T, m)``, ``(N, T, p)``, it returns ``x_hat[k|k]``
  of shape ``(N, T, n)`` (one episode ``(T, ...)`` at a time is accepted too: if the
  batched call raises or returns the wrong shape, each episode is filtered alone);
- a callable ``f(y, u, mask) -> x_hat`` on one episode's arrays ``(T, p)``, ``(T, m)``,
  ``(T, p)``, returning ``(T, n)``;
- a ``torch.nn.Module`` called as ``module(y, u, mask)`` on float32 tensors of shape
  ``(N, T, p)``, ``(N, T, m)``, ``(N, T, p)`` (the mask as 0/1), returning ``(N, T, n)``;
- a Stable-Baselines3 model or policy (anything with SB3's ``predict``): it acts on the
  env of ``env_id`` (an Estimate or a Gain id) through
  :func:`train.evaluation.rollout.rollout`, as ``obsgym evaluate`` runs agents.

Episode ``i`` is the one ``reset(seed=seed + i)`` draws (default seed
:data:`train.config.REPORT_SEED`, the report's episodes). ``y`` is 0 on unsampled
channels; ``u[k]`` is the known input applied at step ``k``. Every row is scored by
its per-episode ratio ``r_i = sum_k ||x[k] - x_hat[k|k]||^2 / sum_k mse_ref[k]``:

- ``MSE dB`` is ``10 log10(mean_i r_i)`` with a Student-t 95 % interval
  (:func:`baselines.metrics.db_summary`);
- ``Δ vs kalman`` and ``Δ vs best`` are paired differences on the same episodes
  (:func:`train.evaluation.rollout.paired_db`) against the nominal Kalman filter
  and against the best implementable baseline;
- ``gap closed`` (ids with per-episode unknowns) is
  ``(dB_kalman - dB) / (dB_kalman - dB_oracle)``, the share of the nominal filter's gap
  to the clairvoyant bound that a row closes.

Baselines are scored on their own output at array level (no action clipping), as the
report scores the ids with unknowns (:func:`train.evaluation.uncertain_report.evaluate_uncertain`).

Examples
--------
>>> import numpy as np
>>> from train.evaluation.score import score
>>> def hold_last(y, u, mask):  # a poor estimator: the last position sample, velocity 0
...     x_hat = np.zeros((len(y), 2))
...     for k in range(len(y)):
...         x_hat[k, 0] = y[k, 0] if mask[k, 0] else x_hat[k - 1, 0]
...     return x_hat
>>> table = score(hold_last, "obsgym/LTIEstimate-v0", n_episodes=20, name="hold")
>>> [row.name for row in table.rows]
['hold', 'kalman', 'kalman_ss', 'luenberger', 'hinf']
>>> table.row("hold").mse_db > table.row("kalman").mse_db
True
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.errors import DimensionError, ObsGymError
from baselines.metrics import db_summary
from obsgym import datasets
from obsgym.reference import available_estimators
from obsgym.uncertain import UncertainScenario
from train.config import REPORT_SEED, paired_estimate_id, resolve_env_id
from train.evaluation.rollout import paired_db, rollout
from train.evaluation.uncertain_report import evaluate_uncertain, window_ratios

__all__ = ["EstimatorFormError", "ScoreRow", "ScoreTable", "estimator_form", "score"]

FloatArray = NDArray[np.float64]

#: Smallest gap (dB) between ``kalman`` and the clairvoyant bound for which ``gap closed``
#: is defined: where the nominal filter is the clairvoyant one, there is no gap to close.
GAP_MIN_DB = 1e-6

#: The columns of :meth:`ScoreTable.to_csv` and the keys of each row of :meth:`ScoreTable.to_json`.
COLUMNS = (
    "name",
    "kind",
    "mse_db",
    "ci_low_db",
    "ci_high_db",
    "delta_kalman_db",
    "delta_kalman_low_db",
    "delta_kalman_high_db",
    "delta_best_db",
    "delta_best_low_db",
    "delta_best_high_db",
    "gap_closed",
    "description",
)


class EstimatorFormError(ObsGymError, TypeError):
    """An estimator that has none of the four forms :func:`score` takes."""


@dataclass(frozen=True)
class ScoreRow:
    """One estimator on the scored episodes (dB against the id's ``mse_ref``).

    Attributes
    ----------
    name : str
    kind : str
        ``"yours"``, ``"baseline"`` or ``"bound"`` (not implementable: it knows the
        episode's unknowns; shown, never ranked).
    mse_db, ci_low_db, ci_high_db : float
        ``10 log10`` of the mean per-episode ratio and its 95 % interval.
    delta_kalman_db, delta_kalman_low_db, delta_kalman_high_db : float
        Paired difference to the nominal Kalman filter ``kalman`` (NaN on its own row).
    delta_best_db, delta_best_low_db, delta_best_high_db : float
        Paired difference to the best implementable baseline (NaN on its own row).
    gap_closed : float
        Share of the gap between ``kalman`` and the clairvoyant bound that the row
        closes (NaN on ids without per-episode unknowns).
    description : str
    """

    name: str
    kind: str
    mse_db: float
    ci_low_db: float
    ci_high_db: float
    delta_kalman_db: float
    delta_kalman_low_db: float
    delta_kalman_high_db: float
    delta_best_db: float
    delta_best_low_db: float
    delta_best_high_db: float
    gap_closed: float
    description: str


@dataclass(frozen=True)
class ScoreTable:
    """Every row of one :func:`score` call; prints as Markdown, saves as CSV or JSON.

    Attributes
    ----------
    env_id : str
        The id scored on.
    n_episodes, seed : int
        Episode ``i`` is ``reset(seed=seed + i)``.
    best : str
        The best implementable baseline (lowest MSE dB), the ``Δ vs best`` reference.
    rows : tuple of ScoreRow
    ratios : dict
        Name -> per-episode ratios, shape ``(n_episodes,)``.
    """

    env_id: str
    n_episodes: int
    seed: int
    best: str
    rows: tuple[ScoreRow, ...]
    ratios: dict[str, FloatArray]

    def row(self, name: str) -> ScoreRow:
        """The row called ``name``.

        Parameters
        ----------
        name : str
            A row name (the estimator's ``name``, or a baseline's).

        Raises
        ------
        KeyError
            Naming the rows, if there is no such row.
        """
        for r in self.rows:
            if r.name == name:
                return r
        raise KeyError(f"no row {name!r}; the rows are {', '.join(r.name for r in self.rows)}")

    def to_markdown(self) -> str:
        """A Markdown table, one line per row (the estimator names escaped)."""

        def f(v: float, spec: str = "+.3f") -> str:
            return "n/a" if not math.isfinite(v) else format(v, spec)

        def delta(v: float, lo: float, hi: float) -> str:
            return "" if math.isnan(v) else f"{f(v)} [{f(lo)}, {f(hi)}]"

        lines = [
            f"{self.env_id}: MSE in dB against mse_ref, {self.n_episodes} episodes "
            f"(seeds {self.seed}..{self.seed + self.n_episodes - 1}), "
            f"best baseline {self.best}.",
            "",
            "| estimator | kind | MSE dB | 95% CI | Δ vs kalman dB (95% CI) | "
            "Δ vs best dB (95% CI) | gap closed |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in self.rows:
            gap = "" if math.isnan(r.gap_closed) else f"{100 * r.gap_closed:.0f} %"
            name = _escape(r.name)
            lines.append(
                f"| {name} | {r.kind} | {f(r.mse_db)} | [{f(r.ci_low_db)}, {f(r.ci_high_db)}] | "
                f"{delta(r.delta_kalman_db, r.delta_kalman_low_db, r.delta_kalman_high_db)} | "
                f"{delta(r.delta_best_db, r.delta_best_low_db, r.delta_best_high_db)} | {gap} |"
            )
        return "\n".join(lines) + "\n"

    def __str__(self) -> str:
        return self.to_markdown()

    def to_dicts(self) -> list[dict[str, Any]]:
        """One plain dict per row (non-finite numbers as ``None``: valid JSON)."""
        return [
            {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(r).items()
            }
            for r in self.rows
        ]

    def to_csv(self, path: str | Path) -> Path:
        """Write one line per row with the columns :data:`COLUMNS`.

        Parameters
        ----------
        path : str or Path
            The CSV file to write.

        Returns
        -------
        Path
        """
        path = Path(path)
        with path.open("w", encoding="utf-8", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(COLUMNS))
            writer.writeheader()
            for r in self.rows:
                writer.writerow(asdict(r))
        return path

    def to_json(self, path: str | Path) -> Path:
        """Write the table (id, episodes, seed, best, rows) as JSON.

        Parameters
        ----------
        path : str or Path
            The JSON file to write (non-finite numbers become ``null``).

        Returns
        -------
        Path
        """
        path = Path(path)
        doc = {
            "env_id": self.env_id,
            "n_episodes": self.n_episodes,
            "seed": self.seed,
            "best": self.best,
            "rows": self.to_dicts(),
        }
        path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        return path


def _escape(text: str) -> str:
    """One Markdown table cell: no line breaks, no column separators."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _is_sb3(estimator: Any) -> bool:
    try:
        from stable_baselines3.common.base_class import BaseAlgorithm
        from stable_baselines3.common.policies import BasePolicy
    except ImportError:  # without the train extra nothing can be an SB3 model
        return False
    return isinstance(estimator, (BaseAlgorithm, BasePolicy))


def _is_torch_module(estimator: Any) -> bool:
    try:
        import torch
    except ImportError:
        return False
    return isinstance(estimator, torch.nn.Module)


def estimator_form(estimator: Any) -> str:
    """Which of the four forms ``estimator`` takes.

    Parameters
    ----------
    estimator : object
        The estimator to classify.

    Returns
    -------
    str
        ``"sb3"`` (an SB3 model or policy), ``"torch"`` (a ``torch.nn.Module``),
        ``"filter"`` (an object with a ``filter`` method) or ``"callable"``.

    Raises
    ------
    EstimatorFormError
        If it is none of them (a ``TypeError``).
    """
    if _is_sb3(estimator):
        return "sb3"
    if _is_torch_module(estimator):
        return "torch"
    if callable(getattr(estimator, "filter", None)):
        return "filter"
    if callable(estimator):
        return "callable"
    raise EstimatorFormError(
        "estimator must be an object with filter(ys, us, masks), a callable on one episode's "
        "(y, u, mask), a torch.nn.Module or a Stable-Baselines3 model or policy; "
        f"got {type(estimator).__name__}"
    )


def _checked(name: str, x_hat: Any, shape: tuple[int, ...]) -> FloatArray:
    arr = np.asarray(x_hat, dtype=np.float64)
    if arr.shape != shape:
        raise DimensionError(f"{name} must return x_hat of shape {shape}; got shape {arr.shape}")
    return arr


def _array_estimates(estimator: Any, form: str, data: datasets.EpisodeData) -> FloatArray:
    """``x_hat[k|k]`` (N, T, n) of an array-level estimator on ``data``."""
    shape = data.x.shape
    if form == "torch":
        import torch

        was_training = estimator.training
        estimator.eval()
        try:
            with torch.no_grad():
                out = estimator(
                    torch.as_tensor(data.y, dtype=torch.float32),
                    torch.as_tensor(data.u, dtype=torch.float32),
                    torch.as_tensor(data.mask, dtype=torch.float32),
                )
        finally:
            estimator.train(was_training)
        return _checked("the torch module", out.detach().cpu().numpy(), shape)
    if form == "filter":
        try:
            batched = np.asarray(estimator.filter(data.y, data.u, data.mask), dtype=np.float64)
        except (ValueError, TypeError, IndexError):  # one episode at a time only
            batched = None
        if batched is not None and batched.shape == shape:
            return batched
        fn: Callable[..., Any] = estimator.filter
    else:
        fn = estimator
    one = shape[1:]
    return np.stack(
        [
            _checked("the estimator", fn(data.y[i], data.u[i], data.mask[i]), one)
            for i in range(data.n_episodes)
        ]
    )


def _ratios(x: FloatArray, x_hat: FloatArray, mse_ref: FloatArray) -> FloatArray:
    """Per-episode ratios; ``inf`` for an episode with a non-finite estimate (diverged)."""
    finite = np.all(np.isfinite(x_hat), axis=(1, 2))
    safe = np.where(finite[:, None, None], x_hat, 0.0)
    return np.where(finite, window_ratios(x, safe, mse_ref), np.inf)


def _baseline_ratios(
    est_id: str, n_episodes: int, seed: int, env_kwargs: dict[str, Any], data: datasets.EpisodeData
) -> tuple[dict[str, tuple[str, str, FloatArray]], bool]:
    """Name -> (kind, description, ratios) of every applicable baseline and bound."""
    import gymnasium as gym

    env = gym.make(est_id, **env_kwargs)
    try:
        scenario = env.unwrapped.scenario  # type: ignore[attr-defined]
    finally:
        env.close()
    out: dict[str, tuple[str, str, FloatArray]] = {}
    if isinstance(scenario, UncertainScenario):
        table = evaluate_uncertain(est_id, n_episodes, seed, env_kwargs=env_kwargs)
        for r in table.rows:
            out[r.name] = (r.kind, r.description, np.asarray(r.ratios, dtype=np.float64))
        return out, True
    period = scenario.sensing.period
    phases = np.asarray(data.start) % period
    for name, spec in available_estimators(scenario).items():
        x_hat = np.empty_like(data.x)
        for phase in np.unique(phases):
            rows = np.flatnonzero(phases == phase)
            runner = spec.build(phase=int(phase))
            x_hat[rows] = runner.filter(data.y[rows], data.u[rows], data.mask[rows])
        kind = "baseline" if spec.implementable else "bound"
        out[name] = (kind, spec.description, _ratios(data.x, x_hat, data.mse_ref))
    return out, False


def _summary(ratios: FloatArray) -> tuple[float, float, float]:
    if not np.all(np.isfinite(ratios)):
        return math.inf, math.inf, math.inf
    s = db_summary(ratios, 1.0)
    return s.mean_db, s.ci_low_db, s.ci_high_db


def _paired(a: FloatArray, b: FloatArray, same: bool) -> tuple[float, float, float]:
    if same:
        return math.nan, math.nan, math.nan
    d = paired_db(a, b)
    return d["delta_db"], d["ci_low_db"], d["ci_high_db"]


def score(
    estimator: Any | None,
    env_id: str = "obsgym/LTIEstimate-v0",
    *,
    n_episodes: int = 300,
    seed: int = REPORT_SEED,
    name: str = "yours",
    env_kwargs: dict[str, Any] | None = None,
) -> ScoreTable:
    """Score ``estimator`` and every applicable baseline and bound on the same episodes.

    Parameters
    ----------
    estimator : object, callable, torch.nn.Module, SB3 model or policy, or None
        One of the four forms of :func:`estimator_form`; ``None`` scores the baselines only.
    env_id : str
        A registered id (the ``obsgym/`` namespace may be left out). Array-level
        estimators are scored on its Estimate id (a Gain id's episodes are the
        same); an SB3 policy acts on ``env_id`` itself.
    n_episodes : int
        Number of episodes (at least 2, for the intervals).
    seed : int
        Episode ``i`` is ``reset(seed=seed + i)``; default the report's seed.
    name : str
        The estimator's row name.
    env_kwargs : dict, optional
        Keyword arguments of ``gym.make`` (``history=4``, ``scenario=...``).

    Returns
    -------
    ScoreTable
        The estimator's row first, then the baselines, then the bounds.

    Raises
    ------
    EstimatorFormError
        If ``estimator`` has none of the four forms (a ``TypeError``).
    DimensionError
        If the estimator returns estimates of the wrong shape (a ``ValueError``).
    ValueError
        If ``n_episodes`` is below 2, or ``name`` is a baseline's name.
    """
    if (
        isinstance(n_episodes, bool)
        or not isinstance(n_episodes, (int, np.integer))
        or n_episodes < 2
    ):
        raise ValueError(f"n_episodes must be an integer >= 2; got {n_episodes!r}")
    n_episodes = int(n_episodes)
    env_id = resolve_env_id(env_id)
    kwargs = dict(env_kwargs or {})
    est_id = paired_estimate_id(env_id)
    form = None if estimator is None else estimator_form(estimator)
    # The Estimate id's keyword arguments: the Gain-only ones (gain_scale) do not apply there.
    est_kwargs = {k: v for k, v in kwargs.items() if k not in ("gain_scale",)}
    data = datasets.episodes(est_id, seed=seed, n_episodes=n_episodes, **est_kwargs)
    baselines, uncertain = _baseline_ratios(est_id, n_episodes, seed, est_kwargs, data)
    entries: list[tuple[str, str, str, FloatArray]] = []
    if form == "sb3":
        r = rollout(estimator, env_id, n_episodes, seed, kwargs)
        entries.append((name, "yours", f"SB3 policy on {env_id}", r.ratios()))
    elif form is not None:
        x_hat = _array_estimates(estimator, form, data)
        entries.append((name, "yours", f"{form} estimator", _ratios(data.x, x_hat, data.mse_ref)))
    if name in baselines:
        raise ValueError(f"name must differ from the baselines' names; got {name!r}")
    for wanted in ("baseline", "bound"):
        entries += [
            (n, k, desc, ratios) for n, (k, desc, ratios) in baselines.items() if k == wanted
        ]
    summaries = {n: _summary(ratios) for n, _, _, ratios in entries}
    ratios_of = {n: ratios for n, _, _, ratios in entries}
    implementable = [n for n, (kind, _, _) in baselines.items() if kind == "baseline"]
    best = min(implementable, key=lambda n: summaries[n][0])
    nominal = ratios_of.get("kalman")  # RandomPlant ids have no nominal model
    gap = math.nan
    if uncertain and nominal is not None and "kalman_oracle" in summaries:
        gap = summaries["kalman"][0] - summaries["kalman_oracle"][0]
    rows = []
    for n, kind, desc, ratios in entries:
        db, lo, hi = summaries[n]
        closed = math.nan
        if math.isfinite(gap) and abs(gap) > GAP_MIN_DB:
            closed = (summaries["kalman"][0] - db) / gap
        rows.append(
            ScoreRow(
                n,
                kind,
                db,
                lo,
                hi,
                *_paired(
                    ratios, ratios if nominal is None else nominal, n == "kalman" or nominal is None
                ),
                *_paired(ratios, ratios_of[best], n == best),
                closed,
                desc,
            )
        )
    return ScoreTable(env_id, n_episodes, seed, best, tuple(rows), ratios_of)
