"""The Bayes bound of a scenario with a low-dimensional box prior: a converged grid bank.

On an :class:`~obsgym.uncertain.UncertainScenario` whose unknowns ``theta``
are uniform on a box (in the units of ``theta``: a log-uniform noise factor
is uniform in dB) of at most :data:`MAX_DIMENSION` coordinates, the
posterior-mean (Bayes, minimum-MSE) estimator is the integral over ``theta``

    x_hat[k|k] = int p(theta | y) E[x[k] | y, theta] d theta
               = int pi(theta) L_k(theta) x_theta[k|k] d theta / int pi(theta) L_k(theta) d theta

with ``x_theta`` the Kalman filter of model ``theta`` and ``L_k`` its
innovation likelihood. The midpoint rule on a regular grid with equal prior
weight per cell (:func:`obsgym.uncertain.grid_points`) turns both integrals
into sums over the cells: the bank of Kalman filters with exact Bayesian
weights (:class:`baselines.bayes.PosteriorMeanFilter`, no switching floor).
:func:`refine_grid` doubles the points per axis from :data:`START_SIZE`
until one doubling moves the bank's MSE dB (against the clairvoyant filter,
on the report episodes) by less than :data:`TOLERANCE_DB`; the coarser of
the two grids is the converged one. :data:`CONVERGED` caches the result for
the presets (so reports do not redo it); ``refine_grid(presets.scenario(name))``
reproduces an entry and reports its cost (the ``seconds`` of the result; the
performance page gives figures).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from gymnasium.utils import seeding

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
    "refine_grid",
]

#: Largest number of coordinates of theta a grid bank integrates over.
MAX_DIMENSION = 3
#: Points per axis of the first grid of a refinement.
START_SIZE = 4
#: A refinement has converged when one doubling moves the MSE dB by less than this.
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
    db : tuple of float
        The bank's MSE dB (against the clairvoyant filter) on each grid.
    size : int
        Points per axis of the converged grid (the coarser of the last pair).
    change_db : float
        ``|dB(2 size) - dB(size)|``, below ``tolerance_db`` when converged.
    tolerance_db : float
    n_episodes, seed : int
        The episodes measured on (``reset(seed=seed + i)``).
    seconds : float
        Wall time of the refinement (0 for a cached entry).
    """

    scenario: str
    sizes: tuple[int, ...]
    db: tuple[float, ...]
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
            f"{state}: doubling to {2 * self.size} per axis moves it by {self.change_db:.4f} dB "
            f"(tolerance {self.tolerance_db:g}) on {self.n_episodes} episodes from seed "
            f"{self.seed}"
        )


#: Converged grids of the presets, as :func:`refine_grid` computes them (defaults).
CONVERGED: dict[str, GridRefinement] = {
    "mismatch": GridRefinement(
        "mismatch", (4, 8, 16, 32), (1.0456, 0.9293, 0.9187, 0.9186), 16, 0.0001
    ),
    "noise_shift": GridRefinement(
        "noise_shift", (4, 8, 16, 32), (0.8112, 0.5140, 0.4897, 0.4889), 16, 0.0008
    ),
    "gps_wheel_mismatch": GridRefinement(
        "gps_wheel_mismatch", (4, 8, 16), (0.3941, 0.3551, 0.3518), 8, 0.0032
    ),
    # A prior of one point (the rotation is fixed): every grid is that point.
    "canonical": GridRefinement("canonical", (4, 8), (0.0121, 0.0121), 4, 0.0),
    "canonical_rotated": GridRefinement("canonical_rotated", (4, 8), (0.0157, 0.0157), 4, 0.0),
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


def bayes_filter(scenario: UncertainScenario, size: int) -> PosteriorMeanFilter:
    """The grid bank of ``size`` midpoints per axis, equal prior weights, exact weights."""
    prior = scenario.prior
    assert prior is not None
    plant = scenario.plant
    return PosteriorMeanFilter(scenario.models(prior.grid(size)), plant.x0_mean, plant.P0)


def _grid_db(
    scenario: UncertainScenario, size: int, ep: UncertainEpisode, mse_ref: np.ndarray
) -> float:
    x_hat = bayes_filter(scenario, size).filter(ep.y, ep.u, ep.mask)
    err = ((ep.x - x_hat) ** 2).sum(axis=(1, 2))
    return float(10.0 * np.log10(np.mean(err / mse_ref.sum(axis=1))))


def refine_grid(
    scenario: UncertainScenario,
    n_episodes: int = REPORT_EPISODES,
    seed: int = REPORT_SEED,
    start: int = START_SIZE,
    tolerance_db: float = TOLERANCE_DB,
    max_size: int = MAX_SIZE,
) -> GridRefinement:
    """Double the points per axis until one doubling moves the MSE dB by < ``tolerance_db``.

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
    mse_ref = bank_filter(models, plant.x0_mean, plant.P0, ep.y, ep.u, ep.mask).mse
    sizes, dbs = [start], [_grid_db(scenario, start, ep, mse_ref)]
    while True:
        nxt = 2 * sizes[-1]
        if nxt > max_size:
            break
        sizes.append(nxt)
        dbs.append(_grid_db(scenario, nxt, ep, mse_ref))
        if abs(dbs[-1] - dbs[-2]) < tolerance_db:
            break
    change = abs(dbs[-1] - dbs[-2]) if len(dbs) > 1 else float("inf")
    size = sizes[-2] if len(dbs) > 1 else sizes[-1]
    return GridRefinement(
        scenario.name,
        tuple(sizes),
        tuple(round(d, 4) for d in dbs),
        size,
        round(change, 4),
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


def converged_grid(scenario: UncertainScenario) -> GridRefinement:
    """The cached refinement of a preset (:data:`CONVERGED`), else :func:`refine_grid`'s.

    Any change of a preset (horizon, noise, prior) refines afresh (:func:`cached_grid`).
    """
    hit = cached_grid(scenario)
    return hit if hit is not None else refine_grid(scenario)
