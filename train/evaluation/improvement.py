"""Does the learned entry beat the classical one? Probability of improvement and profiles.

Both statistics follow rliable (Agarwal et al., NeurIPS 2021) on obsgym's scores, the
per-episode MSE ratios of the report episodes (lower is better):

- :func:`probability_of_improvement`: the probability that, on a report episode drawn
  at random and a seed drawn at random, the learned entry's error is below the
  classical estimator's on the same episode,
  ``P = 1/(S N) sum_{s,i} ([l_si < c_i] + [l_si == c_i] / 2)`` for the ratios ``l_si`` of
  seed ``s`` and ``c_i`` of the classical estimator on episode ``i``,
  with a 95 % interval from the stratified bootstrap over seeds and episodes (each
  resample draws the seeds with replacement and the episodes with replacement, the
  same episodes for both estimators, which keeps the pairing). The verdict is
  "learned better" when the interval lies above 1/2, "classical better" when it lies
  below, and "no difference at 95 %" when it holds 1/2.
- :func:`performance_profile`: the fraction of runs (seeds) whose distance to the
  id's bound, in dB, is at most ``tau``, averaged over ids with equal weight, against
  ``tau``, with its stratified-bootstrap band (runs resampled within each id).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from train.evaluation.aggregate import BOOTSTRAP_REPS, BOOTSTRAP_SEED

__all__ = [
    "Improvement",
    "Profile",
    "performance_profile",
    "probability_of_improvement",
    "verdict",
]

FloatArray = NDArray[np.float64]

#: The three verdicts of :func:`verdict`.
LEARNED_BETTER, CLASSICAL_BETTER, NO_DIFFERENCE = (
    "learned better",
    "classical better",
    "no difference at 95 %",
)


@dataclass(frozen=True)
class Improvement:
    """The probability that the learned entry beats the classical one, with its interval.

    Attributes
    ----------
    p : float
        Probability of improvement, in [0, 1].
    low, high : float
        Its percentile interval (stratified bootstrap over seeds and episodes).
    n_seeds, n_episodes : int
    verdict : str
        :data:`LEARNED_BETTER`, :data:`CLASSICAL_BETTER` or :data:`NO_DIFFERENCE`.
    """

    p: float
    low: float
    high: float
    n_seeds: int
    n_episodes: int
    verdict: str


def verdict(low: float, high: float) -> str:
    """The verdict of a probability-of-improvement interval ``[low, high]`` against 1/2."""
    if low > 0.5:
        return LEARNED_BETTER
    if high < 0.5:
        return CLASSICAL_BETTER
    return NO_DIFFERENCE


def _wins(learned: FloatArray, classical: FloatArray) -> FloatArray:
    """``[l < c] + [l == c] / 2`` elementwise (inf == inf is a tie: both diverged)."""
    return (learned < classical) + 0.5 * (learned == classical)


def _scores(name: str, value: ArrayLike, ndim: int) -> FloatArray:
    x = np.asarray(value, dtype=float)
    if x.ndim != ndim or 0 in x.shape:
        want = "(n_seeds, n_episodes)" if ndim == 2 else "(n_episodes,)"
        raise ValueError(f"{name} must have shape {want} with no empty axis; got {x.shape}")
    if np.isnan(x).any():
        raise ValueError(f"{name} must hold no NaN (inf marks a diverged episode)")
    return x


def probability_of_improvement(
    learned: ArrayLike,
    classical: ArrayLike,
    *,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = BOOTSTRAP_SEED,
) -> Improvement:
    """P(the learned entry's error < the classical one's) on the same report episodes.

    Parameters
    ----------
    learned : array_like, shape (n_seeds, n_episodes)
        Per-episode error ratios of each seed of the learned entry.
    classical : array_like, shape (n_episodes,)
        Per-episode error ratios of the classical estimator on the same episodes.
    reps : int
        Bootstrap resamples.
    confidence : float
        In (0, 1).
    seed : int
        Of the bootstrap generator.

    Returns
    -------
    Improvement
    """
    ell = _scores("learned", learned, 2)
    c = _scores("classical", classical, 1)
    if ell.shape[1] != c.shape[0]:
        raise ValueError(
            f"learned and classical must score the same episodes; got {ell.shape[1]} "
            f"and {c.shape[0]} episodes"
        )
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    if reps < 1:
        raise ValueError(f"reps must be >= 1; got {reps}")
    wins = _wins(ell, c[None, :])  # (S, N)
    n_seeds, n_episodes = wins.shape
    rng = np.random.default_rng(seed)
    boot = np.empty(reps)
    per_seed_rows = np.arange(n_seeds)
    for r in range(reps):
        seeds = rng.choice(per_seed_rows, size=n_seeds, replace=True)
        episodes = rng.integers(0, n_episodes, size=n_episodes)
        boot[r] = wins[np.ix_(seeds, episodes)].mean()
    alpha = (1 - confidence) / 2
    low, high = np.quantile(boot, [alpha, 1 - alpha], method="inverted_cdf")
    return Improvement(
        float(wins.mean()), float(low), float(high), n_seeds, n_episodes,
        verdict(float(low), float(high)),
    )


@dataclass(frozen=True)
class Profile:
    """A performance profile: the fraction of runs within ``tau`` dB of their id's bound.

    Attributes
    ----------
    tau : ndarray, shape (K,)
        Distances to the bound, dB.
    fraction : ndarray, shape (K,)
        Fraction of runs with distance <= ``tau`` (each id weighted equally).
    low, high : ndarray, shape (K,)
        The stratified-bootstrap band.
    """

    tau: FloatArray
    fraction: FloatArray
    low: FloatArray
    high: FloatArray


def _profile(distances: Sequence[FloatArray], tau: FloatArray) -> FloatArray:
    per_id = [np.mean(d[:, None] <= tau[None, :], axis=0) for d in distances]
    return np.mean(per_id, axis=0)


def performance_profile(
    distances: Sequence[ArrayLike],
    tau: ArrayLike,
    *,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = 0.95,
    seed: int = BOOTSTRAP_SEED,
) -> Profile:
    """The fraction of runs within ``tau`` dB of their id's bound, averaged over ids.

    Parameters
    ----------
    distances : sequence of array_like, each shape (n_runs_i,)
        Per id, each run's distance to the id's bound in dB (its MSE dB minus the
        bound's; inf for a diverged run). Ids may have different numbers of runs.
    tau : array_like, shape (K,)
        The thresholds, dB.
    reps, confidence, seed
        Of the stratified bootstrap (runs resampled with replacement within each id).

    Returns
    -------
    Profile
    """
    ds = [_scores(f"distances[{i}]", d, 1) for i, d in enumerate(distances)]
    if not ds:
        raise ValueError("distances must hold at least one id; got none")
    t = np.asarray(tau, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError(f"tau must be a 1-D array of finite thresholds; got shape {t.shape}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    rng = np.random.default_rng(seed)
    boot = np.empty((reps, t.size))
    for r in range(reps):
        boot[r] = _profile([d[rng.integers(0, d.size, size=d.size)] for d in ds], t)
    alpha = (1 - confidence) / 2
    low, high = np.quantile(boot, [alpha, 1 - alpha], axis=0, method="inverted_cdf")
    return Profile(t, _profile(ds, t), low, high)
