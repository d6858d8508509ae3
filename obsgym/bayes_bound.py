"""The Bayes bounds of a scenario with a low-dimensional box prior: a converged grid bank.

On an :class:`~obsgym.uncertain.UncertainScenario` whose unknowns ``theta``
are uniform on a box (in the units of ``theta``: a log-uniform noise factor
is uniform in dB) of at most :data:`MAX_DIMENSION` coordinates, the Bayes
estimators are integrals over ``theta`` of the models' Kalman filters
``x_theta[k|k]`` weighted by the posterior ``p(theta | y) ∝ pi(theta) L_k(theta)``
(``L_k`` the innovation likelihood), one per score:

- the absolute squared error ``sum_k ||x - x_hat||^2`` (the "abs MSE dB") has
  the posterior mean

      x_hat[k|k] = int p(theta | y) x_theta[k|k] d theta;

- the normalised error ``r = sum_k ||x - x_hat||^2 / M(theta)`` (the headline
  "MSE dB", ``10 log10`` of the mean of ``r`` over episodes), where ``M(theta)
  = sum_k trace P_theta[k|k]`` is the sum of ``mse_ref`` of the episode's
  clairvoyant filter, has the metric-weighted posterior mean

      x_hat[k|k] = E[x[k] / M(theta) | y] / E[1 / M(theta) | y]
                 = int p(theta | y) x_theta[k|k] / M(theta) d theta
                   / int p(theta | y) / M(theta) d theta.

  Each step's term of ``E[r | y]``, ``E[||x[k] - x_hat||^2 / M(theta) | y]``,
  is a quadratic in ``x_hat`` that only ``x_hat[k|k]`` enters, minimised there.
  ``M`` depends on ``theta`` and on the masks; it is known before the episode
  when the masks are the same in every episode (:func:`weighted_applies`).

The midpoint rule on a regular grid with equal prior weight per cell
(:func:`obsgym.uncertain.grid_points`) turns the integrals into sums over the
cells: a bank of Kalman filters with exact Bayesian weights
(:class:`baselines.bayes.PosteriorMeanFilter`, no switching floor; the
weighted estimator with ``loss_weights = 1 / M(theta_j)``). :func:`refine_grid`
doubles the points per axis from :data:`START_SIZE` until one doubling moves
both bounds by less than :data:`TOLERANCE_DB`, each in the score it bounds (on
the report episodes); the coarser of the two grids is the converged one, for
both. :data:`CONVERGED` caches the result for the presets (so reports do not
redo it); ``refine_grid(presets.scenario(name))`` reproduces an entry (its wall
time is the ``seconds`` of the result).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from baselines.bank import bank_filter
from baselines.bayes import PosteriorMeanFilter
from obsgym import presets
from obsgym.uncertain import RandomPlantPrior, UncertainEpisode, UncertainScenario

__all__ = [
    "CONVERGED",
    "MAX_DIMENSION",
    "REPORT_EPISODES",
    "REPORT_SEED",
    "START_SIZE",
    "TOLERANCE_DB",
    "GridRefinement",
    "applies",
    "bayes_filter",
    "cached_grid",
    "converged_grid",
    "fixed_masks",
    "reference_mse",
    "refine_grid",
    "refine_sizes",
    "weighted_applies",
]

FloatArray = NDArray[np.float64]

#: Largest number of coordinates of theta a grid bank integrates over.
MAX_DIMENSION = 3
#: Points per axis of the first grid of a refinement.
START_SIZE = 4
#: A refinement has converged when one doubling moves each bound by less than this.
TOLERANCE_DB = 0.005
#: Episodes ``reset(seed=REPORT_SEED + i)`` the refinement measures on: the report's.
REPORT_EPISODES = 1000
REPORT_SEED = 10_000
#: Largest points per axis :func:`refine_grid` tries.
MAX_SIZE = 128


@dataclass(frozen=True)
class GridRefinement:
    """The outcome of :func:`refine_grid`.

    Attributes
    ----------
    scenario : str
        The scenario's name.
    sizes : tuple of int
        Points per axis tried, each twice the previous.
    abs_db : tuple of float
        The posterior mean's absolute MSE dB on each grid (``10 log10`` of the
        mean over episodes of ``sum_k ||x - x_hat||^2 / (T n)``).
    mse_db : tuple of float
        The metric-weighted posterior mean's MSE dB against the clairvoyant
        filter on each grid; NaN where :func:`weighted_applies` does not hold.
    size : int
        Points per axis of the converged grid (the coarser of the last pair).
    change_db : float
        The larger of the two bounds' moves between the last pair, below
        ``tolerance_db`` when converged.
    tolerance_db : float
    n_episodes, seed : int
        The episodes measured on (``reset(seed=seed + i)``).
    seconds : float
        Wall time of the refinement (0 for a cached entry).
    """

    scenario: str
    sizes: tuple[int, ...]
    abs_db: tuple[float, ...]
    mse_db: tuple[float, ...]
    size: int
    change_db: float
    tolerance_db: float = TOLERANCE_DB
    n_episodes: int = REPORT_EPISODES
    seed: int = REPORT_SEED
    seconds: float = 0.0

    @property
    def converged(self) -> bool:
        return bool(self.change_db < self.tolerance_db)

    def describe(self, n_models: int) -> str:
        """One sentence for a report: the grid (of ``n_models`` models) and its convergence."""
        state = "converged" if self.converged else "NOT converged"
        return (
            f"{self.size}-per-axis midpoint grid ({n_models} model{'s' * (n_models != 1)}), "
            "exact Bayesian weights; "
            f"{state}: doubling to {2 * self.size} per axis moves either bound by at most "
            f"{self.change_db:.4f} dB (tolerance {self.tolerance_db:g}) on {self.n_episodes} "
            f"episodes from seed {self.seed}"
        )


#: Converged grids of the presets, as :func:`refine_grid` computes them (defaults).
CONVERGED: dict[str, GridRefinement] = {
    "mismatch": GridRefinement(
        "mismatch",
        (4, 8, 16, 32),
        (-13.0125, -13.1468, -13.1594, -13.1596),
        (1.0398, 0.9246, 0.9142, 0.914),
        16,
        0.000201,
    ),
    "noise_shift": GridRefinement(
        "noise_shift",
        (4, 8, 16, 32),
        (-3.1579, -3.3267, -3.3461, -3.3472),
        (0.6274, 0.3867, 0.371, 0.371),
        16,
        0.001085,
    ),
    "gps_wheel_mismatch": GridRefinement(
        "gps_wheel_mismatch",
        (4, 8, 16),
        (-2.2551, -2.2943, -2.2975),
        (0.3942, 0.3551, 0.3519),
        8,
        0.003257,
    ),
    # A prior of one point (the rotation is fixed): every grid is that point.
    "canonical": GridRefinement("canonical", (4, 8), (-7.3101, -7.3101), (0.0121, 0.0121), 4, 0.0),
    "canonical_rotated": GridRefinement(
        "canonical_rotated", (4, 8), (-7.3065, -7.3065), (0.0157, 0.0157), 4, 0.0
    ),
}


def applies(scenario: UncertainScenario) -> bool:
    """True when the scenario's prior is a box of at most :data:`MAX_DIMENSION` coordinates."""
    prior = scenario.prior
    if prior is None or isinstance(prior, RandomPlantPrior):
        return False
    try:
        bounds = prior.bounds()
    except NotImplementedError:
        return False
    return len(bounds) <= MAX_DIMENSION


def fixed_masks(scenario: UncertainScenario) -> NDArray[np.bool_] | None:
    """The masks (T, p) every episode of the scenario has, or None when they vary.

    They vary with dropout, and with a random start on a multirate schedule.
    """
    sensing = scenario.sensing
    if sensing.has_dropout or (scenario.random_start > 0 and not sensing.is_single_rate):
        return None
    return sensing.masks(scenario.horizon)


def weighted_applies(scenario: UncertainScenario) -> bool:
    """True when :func:`applies` holds and every episode has the same masks.

    The metric-weighted bound needs ``M(theta)`` before the episode starts.
    """
    return applies(scenario) and fixed_masks(scenario) is not None


def reference_mse(scenario: UncertainScenario, theta: FloatArray) -> FloatArray:
    """``M(theta) = sum_k trace P_theta[k|k]``, shape (L,), for ``theta`` of shape (L, d).

    The sum of ``mse_ref`` over an episode whose unknowns are ``theta``: the
    clairvoyant filter's Riccati recursion from the nominal ``(x0_mean, P0)``
    over the scenario's horizon on its :func:`fixed_masks`.

    Raises
    ------
    ValueError
        If the scenario's masks vary between episodes.
    """
    masks = fixed_masks(scenario)
    if masks is None:
        raise ValueError(
            "scenario must have the same masks in every episode (no dropout, no random start "
            f"on a multirate schedule); got {scenario.sensing!r} with random_start "
            f"{scenario.random_start} on {scenario.name!r}"
        )
    theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    L, (T, p) = len(theta), masks.shape
    plant = scenario.plant
    res = bank_filter(
        scenario.models(theta),
        plant.x0_mean,
        plant.P0,
        np.zeros((L, T, p)),
        np.zeros((L, T, plant.m)),
        np.broadcast_to(masks, (L, T, p)),
    )
    return np.asarray(res.mse.sum(axis=1), dtype=np.float64)


def bayes_filter(
    scenario: UncertainScenario, size: int | tuple[int, ...], weighted: bool = False
) -> PosteriorMeanFilter:
    """The grid bank of ``size`` midpoints per axis, equal prior weights, exact weights.

    With ``weighted`` its loss weights are ``1 / M(theta_j)`` (:func:`reference_mse`):
    the bound of the normalised MSE; else the posterior mean, the bound of the
    absolute MSE.
    """
    prior = scenario.prior
    assert prior is not None
    plant = scenario.plant
    grid = prior.grid(size)
    loss_weights = 1.0 / reference_mse(scenario, grid) if weighted else None
    return PosteriorMeanFilter(
        scenario.models(grid), plant.x0_mean, plant.P0, loss_weights=loss_weights
    )


def _grid_scores(
    scenario: UncertainScenario, size: int, ep: UncertainEpisode, ref_sum: FloatArray
) -> tuple[float, float]:
    """The posterior mean's abs MSE dB and the weighted one's MSE dB, from one bank pass."""
    plain = bayes_filter(scenario, size)
    weighted = bayes_filter(scenario, size, weighted=True) if weighted_applies(scenario) else None
    N, T, n = ep.x.shape
    err, err_w = np.zeros(N), np.zeros(N)
    for t, mixture in enumerate(plain.mixtures(ep.y, ep.u, ep.mask)):
        err += ((ep.x[:, t] - plain.estimate(mixture)) ** 2).sum(axis=-1)
        if weighted is not None:
            err_w += ((ep.x[:, t] - weighted.estimate(mixture)) ** 2).sum(axis=-1)
    abs_db = float(10.0 * np.log10(np.mean(err / (T * n))))
    mse_db = float(10.0 * np.log10(np.mean(err_w / ref_sum))) if weighted else float("nan")
    return abs_db, mse_db


def refine_sizes(
    measure: Callable[[int], tuple[float, ...]],
    start: int = START_SIZE,
    tolerance_db: float = TOLERANCE_DB,
    max_size: int = MAX_SIZE,
) -> tuple[list[int], list[tuple[float, ...]], int, float]:
    """The doubling rule of :func:`refine_grid`, on any measurement of a grid.

    Parameters
    ----------
    measure : callable
        ``measure(size)`` gives the dB of each bound on the grid of ``size``
        points per axis (NaN for a bound that does not apply).
    start, tolerance_db, max_size
        As in :func:`refine_grid`.

    Returns
    -------
    sizes : list of int
        ``start, 2 start, ...``: each grid measured.
    values : list of tuple of float
        ``measure`` of each.
    size : int
        The coarser grid of the first doubling that moves every bound by less
        than ``tolerance_db`` (else the coarser of the last pair).
    change_db : float
        The largest move of a bound over that doubling (inf with one grid).
    """

    def change(a: tuple[float, ...], b: tuple[float, ...]) -> float:
        moves = [abs(y - x) for x, y in zip(a, b) if np.isfinite(x) and np.isfinite(y)]
        return max(moves, default=0.0)

    sizes, values = [start], [measure(start)]
    while 2 * sizes[-1] <= max_size:
        sizes.append(2 * sizes[-1])
        values.append(measure(sizes[-1]))
        if change(values[-2], values[-1]) < tolerance_db:
            break
    if len(sizes) == 1:
        return sizes, values, start, float("inf")
    return sizes, values, sizes[-2], change(values[-2], values[-1])


def refine_grid(
    scenario: UncertainScenario,
    n_episodes: int = REPORT_EPISODES,
    seed: int = REPORT_SEED,
    start: int = START_SIZE,
    tolerance_db: float = TOLERANCE_DB,
    max_size: int = MAX_SIZE,
) -> GridRefinement:
    """Double the points per axis until one doubling moves both bounds by < ``tolerance_db``.

    Each bound is measured in the score it bounds on the same episodes: the
    posterior mean in absolute MSE dB, the metric-weighted posterior mean (where
    :func:`weighted_applies`) in MSE dB against the clairvoyant filter.

    Parameters
    ----------
    scenario : UncertainScenario
        A scenario for which :func:`applies` holds.
    n_episodes, seed : int
        The episodes ``reset(seed=seed + i)``, ``i < n_episodes`` (default: the report's).
    start : int
        Points per axis of the first grid.
    tolerance_db : float
    max_size : int
        The refinement stops (not converged) once a grid would exceed it.

    Raises
    ------
    ValueError
        If the prior is not a box of at most :data:`MAX_DIMENSION` coordinates.
    """
    if not applies(scenario):
        raise ValueError(
            f"scenario must have a box prior of at most {MAX_DIMENSION} coordinates; got "
            f"{type(scenario.prior).__name__} on {scenario.name!r}"
        )
    t0 = time.perf_counter()
    rngs = [seeding.np_random(seed + i)[0] for i in range(n_episodes)]
    ep = scenario.generate_each(rngs)
    plant = scenario.plant
    models = scenario.models(ep.theta)
    ref_sum = bank_filter(models, plant.x0_mean, plant.P0, ep.y, ep.u, ep.mask).mse.sum(axis=1)
    sizes, values, size, change = refine_sizes(
        lambda s: _grid_scores(scenario, s, ep, ref_sum), start, tolerance_db, max_size
    )
    return GridRefinement(
        scenario.name,
        tuple(sizes),
        tuple(round(v[0], 4) for v in values),
        tuple(round(v[1], 4) for v in values),
        size,
        round(change, 6),
        tolerance_db,
        n_episodes,
        seed,
        time.perf_counter() - t0,
    )


def cached_grid(scenario: UncertainScenario) -> GridRefinement | None:
    """The :data:`CONVERGED` entry of a preset, None for any other scenario.

    A scenario is the preset when it is the object :func:`obsgym.presets.scenario`
    returns for its name (an env made with no scenario changes).
    """
    name = scenario.name
    if name not in CONVERGED or name not in presets.scenario_names():
        return None
    return CONVERGED[name] if presets.scenario(name) is scenario else None


#: Refinements of scenarios other than the presets, by object (scenarios are immutable).
_REFINED: dict[int, tuple[UncertainScenario, GridRefinement]] = {}


def converged_grid(scenario: UncertainScenario) -> GridRefinement:
    """The cached refinement of a preset (:data:`CONVERGED`), else :func:`refine_grid`'s.

    Any change of a preset (horizon, noise, prior) refines afresh (:func:`cached_grid`),
    once per scenario object: the two Bayes rows of a scenario share the refinement.
    """
    hit = cached_grid(scenario)
    if hit is not None:
        return hit
    done = _REFINED.get(id(scenario))
    if done is not None and done[0] is scenario:
        return done[1]
    result = refine_grid(scenario)
    if len(_REFINED) >= 16:
        _REFINED.clear()
    _REFINED[id(scenario)] = (scenario, result)
    return result
