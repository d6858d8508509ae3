"""Estimation metrics shared by every estimator.

Arrays of one episode have shape ``(T, n)``; a batch of episodes ``(N, T, n)``
gives one value per episode.

Examples
--------
>>> import numpy as np
>>> x = np.zeros((4, 2)); x_hat = np.ones((4, 2))
>>> episode_mse(x, x_hat)
1.0
>>> float(mse_db(0.5, 1.0)).__round__(4)
-3.0103
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError
from baselines.validation import as_finite_array, as_matrix, as_probability

__all__ = [
    "DbSummary",
    "db_summary",
    "episode_mse",
    "l2_gain",
    "mse_db",
    "outlier_move_fraction",
    "peak_error",
]

FloatArray = NDArray[np.float64]


def _as_trajectory(name: str, value: ArrayLike) -> tuple[FloatArray, bool]:
    """Validate ``(T,)``, ``(T, n)`` or ``(N, T, n)``; return ``(N, T, n)`` and whether batched."""
    arr = as_finite_array(name, value)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim not in (2, 3):
        raise DimensionError(f"{name} must have shape (T, n) or (N, T, n); got shape {arr.shape}")
    batched = arr.ndim == 3
    return (arr if batched else arr[None]), batched


def _burn_in(burn_in: int, T: int) -> int:
    if isinstance(burn_in, bool) or not isinstance(burn_in, (int, np.integer)):
        raise TypeError(f"burn_in must be an integer; got {burn_in!r}")
    if not 0 <= burn_in < T:
        raise ValueError(f"burn_in must be in [0, T) = [0, {T}); got {burn_in}")
    return int(burn_in)


def _out(values: FloatArray, batched: bool) -> float | FloatArray:
    return values if batched else float(values[0])


def episode_mse(x: ArrayLike, x_hat: ArrayLike, burn_in: int = 0) -> float | FloatArray:
    """Mean squared estimation error over time and state entries.

    Parameters
    ----------
    x, x_hat : array_like, shape (T, n) or (N, T, n)
        True states and estimates (same shape).
    burn_in : int
        Number of initial steps left out.

    Returns
    -------
    float, or ndarray of shape (N,)
        ``mean_{k >= burn_in, i} (x[k, i] - x_hat[k, i])^2``, per episode for a batch.
    """
    x_arr, batched = _as_trajectory("x", x)
    x_hat_arr, _ = _as_trajectory("x_hat", x_hat)
    if x_arr.shape != x_hat_arr.shape:
        raise DimensionError(
            f"x_hat must have the shape of x {np.shape(x)}; got shape {np.shape(x_hat)}"
        )
    b = _burn_in(burn_in, x_arr.shape[1])
    err = (x_arr - x_hat_arr)[:, b:]
    return _out(np.mean(err**2, axis=(1, 2)), batched)


def mse_db(mse: ArrayLike, mse_ref: ArrayLike) -> float | FloatArray:
    """``10 log10(mse / mse_ref)`` (0 dB = the reference; ``mse = 0`` gives -inf).

    Parameters
    ----------
    mse : array_like
        Nonnegative.
    mse_ref : array_like
        Positive, broadcastable with ``mse``.

    Returns
    -------
    float or ndarray
    """
    m = as_finite_array("mse", mse)
    ref = as_finite_array("mse_ref", mse_ref)
    if np.any(m < 0):
        raise ValueError(f"mse must be >= 0; got minimum {float(np.min(m)):.6g}")
    if np.any(ref <= 0):
        raise ValueError(f"mse_ref must be > 0; got minimum {float(np.min(ref)):.6g}")
    with np.errstate(divide="ignore"):
        out = 10.0 * np.log10(m / ref)
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True)
class DbSummary:
    """Mean MSE over episodes relative to a reference, in dB, with a confidence interval.

    Attributes
    ----------
    mean_db : float
        ``10 log10(mean_i mse_i / mse_ref_i)``.
    ci_low_db, ci_high_db : float
        Confidence bounds mapped to dB (``-inf`` when the lower ratio bound is
        ``<= 0``; NaN for a single episode).
    n_episodes : int
    mean_ratio : float
        ``mean_i mse_i / mse_ref_i``.
    std_ratio : float
        Sample standard deviation of the ratios (``ddof=1``; NaN for one episode).
    ci_low_ratio, ci_high_ratio : float
        Confidence bounds on the ratio scale.
    confidence : float
        Confidence level (0.95 by default).
    """

    mean_db: float
    ci_low_db: float
    ci_high_db: float
    n_episodes: int
    mean_ratio: float
    std_ratio: float
    ci_low_ratio: float
    ci_high_ratio: float
    confidence: float


def db_summary(
    mse_per_episode: ArrayLike, mse_ref_per_episode: ArrayLike, confidence: float = 0.95
) -> DbSummary:
    """Mean MSE relative to ``mse_ref`` in dB with a t confidence interval over episodes.

    Method: the per-episode ratios ``r_i = mse_i / mse_ref_i`` are averaged,
    ``r_bar``; the interval is ``r_bar +- t_{N-1, (1 + confidence)/2} s / sqrt(N)``
    (``s`` the sample standard deviation of the ``r_i``, Student t with
    ``N - 1`` degrees of freedom) on the ratio scale, then mapped to dB by
    ``10 log10`` (so it is asymmetric in dB). A lower ratio bound ``<= 0``
    maps to ``-inf`` dB; a single episode has no interval (NaN).

    Parameters
    ----------
    mse_per_episode : array_like, shape (N,)
        Nonnegative episode MSEs (e.g. from :func:`episode_mse`).
    mse_ref_per_episode : array_like, shape (N,) or scalar
        Positive reference MSE of each episode.
    confidence : float
        Confidence level in (0, 1).

    Returns
    -------
    DbSummary

    Examples
    --------
    >>> s = db_summary([1.0, 2.0, 3.0], 2.0)
    >>> s.mean_db, s.n_episodes
    (0.0, 3)
    >>> round(s.ci_high_ratio, 4)  # 1 + t(2, 0.975) * 0.5 / sqrt(3)
    2.2421
    """
    mse = as_finite_array("mse_per_episode", mse_per_episode)
    if mse.ndim != 1 or mse.size == 0:
        raise DimensionError(
            f"mse_per_episode must have shape (N,) with N >= 1; got shape {mse.shape}"
        )
    ref = as_finite_array("mse_ref_per_episode", mse_ref_per_episode)
    if ref.shape not in ((), mse.shape):
        raise DimensionError(
            f"mse_ref_per_episode must be a scalar or have shape {mse.shape}; got shape {ref.shape}"
        )
    conf = as_probability("confidence", confidence)
    if conf == 0.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence!r}")
    if np.any(mse < 0):
        raise ValueError(f"mse_per_episode must be >= 0; got minimum {float(np.min(mse)):.6g}")
    if np.any(ref <= 0):
        raise ValueError(f"mse_ref_per_episode must be > 0; got minimum {float(np.min(ref)):.6g}")
    ratio = mse / ref
    N = int(ratio.size)
    mean = float(np.mean(ratio))
    if N >= 2:
        import scipy.stats  # on first use, so that importing the metrics stays cheap

        std = float(np.std(ratio, ddof=1))
        half = float(scipy.stats.t.ppf(0.5 + conf / 2.0, N - 1)) * std / np.sqrt(N)
        lo, hi = mean - half, mean + half
    else:
        std = lo = hi = float("nan")

    def to_db(r: float) -> float:
        if np.isnan(r):
            return float("nan")
        return float("-inf") if r <= 0 else float(10.0 * np.log10(r))

    return DbSummary(
        mean_db=to_db(mean),
        ci_low_db=to_db(lo),
        ci_high_db=to_db(hi),
        n_episodes=N,
        mean_ratio=mean,
        std_ratio=std,
        ci_low_ratio=float(lo),
        ci_high_ratio=float(hi),
        confidence=conf,
    )


def l2_gain(e: ArrayLike, w: ArrayLike) -> float | FloatArray:
    """Empirical l2 gain ``sqrt(sum_k ||e[k]||^2 / sum_k ||w[k]||^2)``.

    Parameters
    ----------
    e : array_like, shape (T,), (T, q) or (N, T, q)
        Error (performance output) sequence.
    w : array_like, shape (T,), (T, r) or (N, T, r)
        Disturbance sequence, same ``T`` (and ``N``) as ``e``, nonzero energy.

    Returns
    -------
    float, or ndarray of shape (N,)

    Examples
    --------
    >>> l2_gain([[3.0], [0.0]], [[1.0], [1.0]]).__round__(6)
    2.12132
    """
    e_arr, batched = _as_trajectory("e", e)
    w_arr, w_batched = _as_trajectory("w", w)
    if w_batched != batched or e_arr.shape[:2] != w_arr.shape[:2]:
        raise DimensionError(
            f"w must have the same leading (N, T) axes as e {np.shape(e)}; got shape {np.shape(w)}"
        )
    num = np.sum(e_arr**2, axis=(1, 2))
    den = np.sum(w_arr**2, axis=(1, 2))
    if np.any(den <= 0):
        raise ValueError("w must have nonzero energy sum_k ||w[k]||^2 > 0; got 0")
    return _out(np.sqrt(num / den), batched)


def peak_error(e: ArrayLike, E: ArrayLike | None = None, burn_in: int = 0) -> float | FloatArray:
    """Peak error ``max_{k >= burn_in} ||E e[k]||_2`` (``|E e[k]|`` for a row ``E``).

    Parameters
    ----------
    e : array_like, shape (T, n) or (N, T, n)
        Estimation error ``x - x_hat``.
    E : array_like, shape (q, n) or (n,), optional
        Output weighting (identity by default).
    burn_in : int
        Number of initial steps left out.

    Returns
    -------
    float, or ndarray of shape (N,)

    Examples
    --------
    >>> peak_error([[1.0, -2.0], [0.5, 0.5]], E=[1.0, 1.0])
    1.0
    """
    e_arr, batched = _as_trajectory("e", e)
    n = e_arr.shape[2]
    E_arr = (
        np.eye(n)
        if E is None
        else as_matrix("E", np.atleast_2d(np.asarray(E, dtype=float)), (None, n))
    )
    b = _burn_in(burn_in, e_arr.shape[1])
    z = np.einsum("qi,nti->ntq", E_arr, e_arr[:, b:])
    return _out(np.max(np.linalg.norm(z, axis=2), axis=1), batched)


def outlier_move_fraction(
    x_hat: ArrayLike,
    x_hat_clean: ArrayLike,
    outliers: ArrayLike,
    threshold: float,
    E: ArrayLike | None = None,
) -> float | FloatArray:
    """Fraction of outlier steps at which an outlier moved the estimate by more than ``threshold``.

    The displacement at step ``k`` is ``||E (x_hat[k] - x_hat_clean[k])||_2``,
    with ``x_hat`` the estimator's ``x_hat[k|k]`` on the data with outliers and
    ``x_hat_clean`` the same estimator on the same data without them (the
    immediate effect of the outlier of step ``k``, which ``x_hat[k|k]`` uses).

    Parameters
    ----------
    x_hat, x_hat_clean : array_like, shape (T, n) or (N, T, n)
    outliers : array_like of bool, shape (T,), (T, p), (N, T) or (N, T, p)
        Steps (or channels) hit by an outlier; trailing channel axes are
        combined with "any".
    threshold : float
        Displacement threshold (>= 0).
    E : array_like, shape (q, n) or (n,), optional
        Output weighting (identity by default).

    Returns
    -------
    float, or ndarray of shape (N,)
        NaN for an episode without outliers.

    Examples
    --------
    >>> moved = [[0.0], [5.0], [0.2]]
    >>> outlier_move_fraction(moved, [[0.0], [0.0], [0.0]], [False, True, True], 1.0)
    0.5
    """
    a, batched = _as_trajectory("x_hat", x_hat)
    b, _ = _as_trajectory("x_hat_clean", x_hat_clean)
    if a.shape != b.shape:
        raise DimensionError(
            f"x_hat_clean must have the shape of x_hat {np.shape(x_hat)}; "
            f"got shape {np.shape(x_hat_clean)}"
        )
    N, T, n = a.shape
    hits: NDArray[np.bool_] = np.asarray(outliers).astype(bool)
    lead = (N, T) if batched else (T,)
    if hits.shape[: len(lead)] != lead or hits.ndim > len(lead) + 1:
        raise DimensionError(
            f"outliers must have shape {lead} (optionally with a channel axis); "
            f"got shape {hits.shape}"
        )
    if not batched:
        hits = hits[None]
    if hits.ndim == 3:
        hits = np.any(hits, axis=2)
    thr = float(threshold)
    if not np.isfinite(thr) or thr < 0:
        raise ValueError(f"threshold must be a finite number >= 0; got {threshold!r}")
    E_arr = (
        np.eye(n)
        if E is None
        else as_matrix("E", np.atleast_2d(np.asarray(E, dtype=float)), (None, n))
    )
    moved = np.linalg.norm(np.einsum("qi,nti->ntq", E_arr, a - b), axis=2) > thr
    count = hits.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(count > 0, (moved & hits).sum(axis=1) / np.maximum(count, 1), np.nan)
    return _out(frac.astype(np.float64), batched)
