"""Consistency scores of a reported error covariance: ANEES, NIS, coverage, Gaussian NLL.

An estimator that reports ``x_hat[k|k]`` and a covariance ``P[k|k]`` claims that its
error ``e[k] = x[k] - x_hat[k|k]`` is distributed as ``N(0, P[k|k])``. These scores test
that claim on episodes where the true state is known.

Arrays of one episode have shape ``(T, n)`` (errors) and ``(T, n, n)``
(covariances); a batch of episodes ``(N, T, n)`` and ``(N, T, n, n)``, or
``(T, n, n)`` for a covariance shared by every episode (a Kalman filter's depends
on the sampling masks only).

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> P = np.broadcast_to(np.diag([2.0, 0.5]), (500, 40, 2, 2))
>>> e = rng.standard_normal((500, 40, 2)) * np.sqrt([2.0, 0.5])
>>> anees(e, P).verdict, anees(e, P / 10).verdict, anees(e, 10 * P).verdict
('consistent', 'overconfident', 'underconfident')
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.stats
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError
from baselines.validation import as_finite_array, as_mask, as_probability

__all__ = [
    "ChiSquareScore",
    "CoverageScore",
    "NLLComparison",
    "NLLScore",
    "anees",
    "anis",
    "coverage",
    "gaussian_nll",
    "nees",
    "nis",
    "nll_db",
]

FloatArray = NDArray[np.float64]

#: dB of the ratio of two variances per state dimension, per nat of NLL per dimension:
#: ``10 log10(sigma^2 / sigma_ref^2) = DB_PER_NAT * (NLL - NLL_ref) / n``.
DB_PER_NAT = 20.0 / math.log(10.0)


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ChiSquareScore:
    """A mean normalised squared error and its two-sided chi-square band.

    For ``d`` independent terms ``z_j ~ N(0, 1)``, ``sum_j z_j^2 ~ chi2(d)``: the
    score ``value = sum / d`` lies in ``[lower, upper] = chi2.ppf([a/2, 1 - a/2], d) / d``
    with probability ``1 - a`` (``a = 1 - level``).

    Attributes
    ----------
    value : float
        The score (ANEES or ANIS): the sum of the normalised squared errors over
        every scored step, divided by the degrees of freedom ``dof``. 1 when the
        covariance is right.
    lower, upper : float
        The band of ``value`` at ``level`` for ``dof`` degrees of freedom.
    level : float
        Probability of the band (0.95 by default).
    dof : int
        Degrees of freedom: ``N T n`` (ANEES) or the number of sampled channels
        summed over every step (ANIS).
    verdict : str
        ``"consistent"`` (inside the band), ``"overconfident"`` (above it: the
        errors are larger than the covariance says) or ``"underconfident"``
        (below it).
    per_step : ndarray, shape (T,)
        The score of each step over the episodes (sum over episodes / its dof);
        NaN at a step with nothing to score.
    per_step_lower, per_step_upper : ndarray, shape (T,)
        The band of each step's score (its dof: ``N n``, or the channels sampled
        at that step summed over episodes).
    standard_error : float
        Standard error of ``value`` from the per-episode sums (the ratio
        estimator's, ``sqrt(sum_i (t_i - value d_i)^2 / (N (N - 1))) / mean_i d_i``
        for the sums ``t_i`` and dofs ``d_i`` of episode ``i``): valid whatever
        the correlation in time, since episodes are independent. NaN for one
        episode.
    """

    value: float
    lower: float
    upper: float
    level: float
    dof: int
    verdict: str
    per_step: FloatArray
    per_step_lower: FloatArray
    per_step_upper: FloatArray
    standard_error: float

    @property
    def steps_inside(self) -> float:
        """Fraction of the scored steps whose score lies inside its own band."""
        ok = np.isfinite(self.per_step)
        inside = (self.per_step >= self.per_step_lower) & (self.per_step <= self.per_step_upper)
        return float(inside[ok].mean()) if ok.any() else math.nan


@dataclass(frozen=True)
class CoverageScore:
    """Fraction of the true states inside the reported ``level`` ellipsoids.

    Attributes
    ----------
    fraction : float
        Share of the steps with ``e^T P^-1 e <= threshold``.
    level : float
        The ellipsoids' nominal probability (and the expected fraction).
    threshold : float
        ``chi2.ppf(level, n)``.
    count : int
        Number of steps scored (``N T``).
    standard_error : float
        Standard error of ``fraction``: from the per-episode fractions
        (independent across episodes, whatever the correlation in time) when
        there are at least two episodes, else the binomial
        ``sqrt(level (1 - level) / count)`` (independent steps).
    """

    fraction: float
    level: float
    threshold: float
    count: int
    standard_error: float


@dataclass(frozen=True)
class NLLScore:
    """Gaussian negative log-likelihood of the errors under the reported covariances.

    Attributes
    ----------
    mean : float
        ``mean_k NLL[k]`` over every episode and step (nats per step).
    per_step : ndarray, shape (N, T) or (T,)
        ``NLL[k] = (e^T P^-1 e + log det(2 pi P)) / 2``.
    dim : int
        State dimension ``n``.
    """

    mean: float
    per_step: FloatArray
    dim: int


@dataclass(frozen=True)
class NLLComparison:
    """The NLL of an estimator against that of a reference estimator, in dB.

    Attributes
    ----------
    nll, nll_ref : float
        Mean NLL per step of the estimator and of the reference (nats).
    db : float
        ``DB_PER_NAT (nll - nll_ref) / n`` with ``DB_PER_NAT = 20 / ln 10``:
        0 dB = the reference, positive = worse. For two consistent Gaussian
        estimators it is ``10 log10`` of the ratio of their geometric-mean error
        variances (``det(P)^(1/n)``), the NLL counterpart of the MSE in dB.
    dim : int
        State dimension ``n``.
    """

    nll: float
    nll_ref: float
    db: float
    dim: int


# ----------------------------------------------------------------------------- validation
def _errors(name: str, value: ArrayLike) -> FloatArray:
    arr = as_finite_array(name, value)
    if arr.ndim not in (2, 3) or arr.shape[-1] < 1:
        raise DimensionError(f"{name} must have shape (T, n) or (N, T, n); got shape {arr.shape}")
    return arr


def _covariances(name: str, value: ArrayLike, lead: tuple[int, ...], n: int) -> FloatArray:
    """``value`` of shape ``lead + (n, n)`` (or its last ``(T, n, n)``), symmetric PD."""
    arr = as_finite_array(name, value)
    shapes = [(*lead, n, n)]
    if len(lead) == 2:
        shapes.append((lead[1], n, n))
    if arr.shape not in shapes:
        expect = " or ".join(str(s) for s in shapes)
        raise DimensionError(f"{name} must have shape {expect}; got shape {arr.shape}")
    scale = np.maximum(1.0, np.abs(arr).max(axis=(-2, -1)))
    asym = np.abs(arr - np.swapaxes(arr, -1, -2)).max(axis=(-2, -1))
    bad = np.argwhere(asym > 1e-8 * scale)
    if len(bad):
        at = tuple(int(i) for i in bad[0])
        raise ValueError(
            f"{name} must be symmetric; got max |{name} - {name}^T| = {asym[at]:.3g} at index {at}"
        )
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(0.5 * (arr + np.swapaxes(arr, -1, -2)))[..., 0]
        at = tuple(int(i) for i in np.unravel_index(int(np.argmin(eig)), eig.shape))
        raise ValueError(
            f"{name} must be positive definite; got smallest eigenvalue {eig[at]:.3g} at index {at}"
        ) from None
    return arr


def _level(level: float) -> float:
    out = as_probability("level", level)
    if out <= 0.0:
        raise ValueError(f"level must be a probability in (0, 1); got {level!r}")
    return out


def _pair(errors: ArrayLike, P: ArrayLike, names: tuple[str, str]) -> tuple[FloatArray, ...]:
    e = _errors(names[0], errors)
    return e, _covariances(names[1], P, e.shape[:-1], e.shape[-1])


def _quadratic(e: FloatArray, P: FloatArray) -> FloatArray:
    """``e^T P^-1 e`` over the leading axes (``P`` broadcast over episodes)."""
    P = np.broadcast_to(P, (*e.shape, e.shape[-1]))
    sol = np.linalg.solve(P, e[..., None])[..., 0]
    out: FloatArray = np.einsum("...i,...i->...", e, sol)
    return out


def _band(dof: ArrayLike, level: float) -> tuple[FloatArray, FloatArray]:
    """``chi2.ppf([a/2, 1 - a/2], dof) / dof`` with ``a = 1 - level``; NaN where ``dof = 0``."""
    d = np.asarray(dof, dtype=np.float64)
    safe = np.maximum(d, 1.0)
    a = 1.0 - level
    lo = np.where(d > 0, scipy.stats.chi2.ppf(a / 2, safe) / safe, np.nan)
    hi = np.where(d > 0, scipy.stats.chi2.ppf(1 - a / 2, safe) / safe, np.nan)
    return lo, hi


def _score(terms: FloatArray, dofs: FloatArray, level: float) -> ChiSquareScore:
    """A :class:`ChiSquareScore` from per-step sums ``terms`` and dofs ``dofs``, (N, T)."""
    dof = int(dofs.sum())
    if dof == 0:
        raise ValueError("nothing to score: no step has a sampled channel")
    total = float(np.nansum(terms))
    value = total / dof
    lo, hi = (float(b) for b in _band(dof, level))
    verdict = "overconfident" if value > hi else "underconfident" if value < lo else "consistent"
    step_dof = dofs.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_step = np.where(step_dof > 0, np.nansum(terms, axis=0) / step_dof, np.nan)
    step_lo, step_hi = _band(step_dof, level)
    N = terms.shape[0]
    se = math.nan
    if N >= 2:
        t_i, d_i = np.nansum(terms, axis=1), dofs.sum(axis=1)
        se = float(np.sqrt(np.sum((t_i - value * d_i) ** 2) / (N * (N - 1))) / d_i.mean())
    return ChiSquareScore(
        value=value,
        lower=lo,
        upper=hi,
        level=level,
        dof=dof,
        verdict=verdict,
        per_step=per_step,
        per_step_lower=step_lo,
        per_step_upper=step_hi,
        standard_error=se,
    )


# ----------------------------------------------------------------------------- NEES, ANEES
def nees(errors: ArrayLike, P: ArrayLike) -> FloatArray:
    """Normalised estimation error squared ``e^T P^-1 e`` of every step.

    Parameters
    ----------
    errors : array_like, shape (T, n) or (N, T, n)
        ``x[k] - x_hat[k|k]``.
    P : array_like, shape (T, n, n) or (N, T, n, n)
        The reported error covariances, symmetric positive definite.

    Returns
    -------
    ndarray, shape (T,) or (N, T)

    Raises
    ------
    DimensionError
        If the shapes do not match.
    ValueError
        If an entry is not finite, or a covariance is not symmetric positive definite.
    """
    e, P_ = _pair(errors, P, ("errors", "P"))
    return _quadratic(e, P_)


def anees(errors: ArrayLike, P: ArrayLike, *, level: float = 0.95) -> ChiSquareScore:
    """Average NEES per state dimension, with its chi-square band and verdict.

    ``ANEES = sum_{i,k} e_ik^T P_ik^-1 e_ik / (N T n)``. Under the reported
    covariances each term is ``chi2(n)``; the band is that of ``N T n`` degrees
    of freedom, which is exact for independent steps. The errors of one episode
    are correlated in time, which spreads the ANEES of a consistent estimator
    more widely than this band (a slow error, e.g. of a rarely sampled state,
    spreads it most); ``standard_error`` (from the independent episodes) and
    the per-step scores (over the independent episodes, ``N n`` dof each) are
    free of that.

    Parameters
    ----------
    errors : array_like, shape (T, n) or (N, T, n)
        ``x[k] - x_hat[k|k]``.
    P : array_like, shape (T, n, n) or (N, T, n, n)
        The reported covariances (``(T, n, n)`` is shared by the ``N`` episodes).
    level : float
        Probability of the band, in (0, 1).

    Returns
    -------
    ChiSquareScore

    Raises
    ------
    DimensionError
        If the shapes do not match.
    ValueError
        If an entry is not finite, a covariance is not symmetric positive
        definite or ``level`` is not in (0, 1).
    """
    lvl = _level(level)
    e, P_ = _pair(errors, P, ("errors", "P"))
    q = _quadratic(e, P_)
    q = q if q.ndim == 2 else q[None]
    return _score(q, np.full(q.shape, float(e.shape[-1])), lvl)


# ----------------------------------------------------------------------------- NIS, ANIS
def nis(innovations: ArrayLike, S: ArrayLike, mask: ArrayLike | None = None) -> FloatArray:
    """Normalised innovation squared ``nu^T S^-1 nu`` of every step, on its sampled channels.

    Parameters
    ----------
    innovations : array_like, shape (T, p) or (N, T, p)
        ``y[k] - C x_hat[k|k-1]``; entries of unsampled channels are ignored (they
        may be NaN).
    S : array_like, shape (T, p, p) or (N, T, p, p)
        The innovation covariances ``C P[k|k-1] C^T + R``; at each step only the
        block of the sampled channels is used, which must be symmetric positive
        definite.
    mask : array_like of bool, shape of ``innovations``, optional
        True where the channel was sampled; by default every channel is.

    Returns
    -------
    ndarray, shape (T,) or (N, T)
        NaN at a step where no channel was sampled.

    Raises
    ------
    DimensionError
        If the shapes do not match.
    ValueError
        If a sampled entry is not finite or a sampled block of ``S`` is not
        symmetric positive definite.
    """
    return _nis(innovations, S, mask)[0]


def _nis(
    innovations: ArrayLike, S: ArrayLike, mask: ArrayLike | None
) -> tuple[FloatArray, FloatArray]:
    """NIS (lead shape) and the number of sampled channels of every step."""
    nu = np.asarray(innovations, dtype=np.float64)
    if nu.ndim not in (2, 3) or nu.shape[-1] < 1:
        raise DimensionError(
            f"innovations must have shape (T, p) or (N, T, p); got shape {nu.shape}"
        )
    m = as_mask("mask", np.ones(nu.shape, bool) if mask is None else mask, nu.shape)
    S_arr = np.asarray(S, dtype=np.float64)
    p = nu.shape[-1]
    lead = nu.shape[:-1]
    shapes = [(*lead, p, p)] + ([(lead[1], p, p)] if len(lead) == 2 else [])
    if S_arr.shape not in shapes:
        expect = " or ".join(str(s) for s in shapes)
        raise DimensionError(f"S must have shape {expect}; got shape {S_arr.shape}")
    S_arr = np.broadcast_to(S_arr, (*lead, p, p))
    if not np.isfinite(np.where(m, nu, 0.0)).all():
        raise ValueError("innovations must be finite on the sampled channels (mask True)")
    pair = m[..., :, None] & m[..., None, :]
    if not np.isfinite(np.where(pair, S_arr, 0.0)).all():
        raise ValueError("S must be finite on the blocks of the sampled channels")
    out = np.full(lead, np.nan)
    flat_m = m.reshape(-1, p)
    flat_nu, flat_S = nu.reshape(-1, p), S_arr.reshape(-1, p, p)
    flat_out = out.reshape(-1)
    patterns, inverse = np.unique(flat_m, axis=0, return_inverse=True)
    for j, pattern in enumerate(patterns):
        if not pattern.any():
            continue
        rows = np.flatnonzero(inverse.reshape(-1) == j)
        ch = np.flatnonzero(pattern)
        v = flat_nu[rows][:, ch]
        block = flat_S[rows][:, ch[:, None], ch[None, :]]
        try:
            _covariances("S", block, (len(rows),), len(ch))
        except ValueError as exc:
            step = np.unravel_index(rows[0], lead)
            raise ValueError(
                f"{exc} (block of the sampled channels {ch.tolist()}, first at step index "
                f"{tuple(int(i) for i in step)})"
            ) from None
        flat_out[rows] = _quadratic(v, block)
    return out, m.sum(axis=-1).astype(np.float64)


def anis(
    innovations: ArrayLike,
    S: ArrayLike,
    mask: ArrayLike | None = None,
    *,
    level: float = 0.95,
) -> ChiSquareScore:
    """Average NIS per sampled channel, with its chi-square band and verdict.

    ``ANIS = sum_{i,k} NIS_ik / sum_{i,k} m_ik`` with ``m_ik`` the channels sampled
    at step ``k`` of episode ``i`` (steps without a sample count for nothing);
    the band is that of ``sum m_ik`` degrees of freedom. A Kalman filter's
    innovations are white, so for the right model the band is exact.

    Parameters
    ----------
    innovations, S, mask
        As in :func:`nis`.
    level : float
        Probability of the band, in (0, 1).

    Returns
    -------
    ChiSquareScore

    Raises
    ------
    DimensionError, ValueError
        As in :func:`nis`; ``ValueError`` also when no channel is ever sampled.
    """
    lvl = _level(level)
    q, dofs = _nis(innovations, S, mask)
    if q.ndim == 1:
        q, dofs = q[None], dofs[None]
    return _score(q, dofs, lvl)


# ----------------------------------------------------------------------------- coverage
def coverage(errors: ArrayLike, P: ArrayLike, *, level: float = 0.95) -> CoverageScore:
    """Fraction of steps whose true state lies in the reported ``level`` ellipsoid.

    The ellipsoid of step ``k`` is ``{x : (x - x_hat)^T P^-1 (x - x_hat) <=
    chi2.ppf(level, n)}``; a consistent Gaussian estimator covers ``level`` of
    the steps.

    Parameters
    ----------
    errors : array_like, shape (T, n) or (N, T, n)
        ``x[k] - x_hat[k|k]``.
    P : array_like, shape (T, n, n) or (N, T, n, n)
        The reported covariances.
    level : float
        Probability of the ellipsoids, in (0, 1).

    Returns
    -------
    CoverageScore

    Raises
    ------
    DimensionError, ValueError
        As in :func:`anees`.
    """
    lvl = _level(level)
    e, P_ = _pair(errors, P, ("errors", "P"))
    q = _quadratic(e, P_)
    q = q if q.ndim == 2 else q[None]
    threshold = float(scipy.stats.chi2.ppf(lvl, e.shape[-1]))
    inside = q <= threshold
    N = inside.shape[0]
    if N >= 2:
        se = float(inside.mean(axis=1).std(ddof=1) / math.sqrt(N))
    else:
        se = math.sqrt(lvl * (1 - lvl) / inside.size)
    return CoverageScore(
        fraction=float(inside.mean()),
        level=lvl,
        threshold=threshold,
        count=int(inside.size),
        standard_error=se,
    )


# ----------------------------------------------------------------------------- NLL
def gaussian_nll(errors: ArrayLike, P: ArrayLike) -> NLLScore:
    """Gaussian negative log-likelihood of the true states under ``N(x_hat, P)``.

    ``NLL[k] = (e^T P^-1 e + log det(2 pi P)) / 2`` in nats (natural log), per
    step: the density of the true state is that of the whole vector, not per
    dimension. For a consistent estimator its mean is ``(n + log det(2 pi P)) / 2``.

    Parameters
    ----------
    errors : array_like, shape (T, n) or (N, T, n)
        ``x[k] - x_hat[k|k]``.
    P : array_like, shape (T, n, n) or (N, T, n, n)
        The reported covariances.

    Returns
    -------
    NLLScore

    Raises
    ------
    DimensionError, ValueError
        As in :func:`anees`.
    """
    e, P_ = _pair(errors, P, ("errors", "P"))
    n = e.shape[-1]
    _, logdet = np.linalg.slogdet(P_)
    per_step = 0.5 * (_quadratic(e, P_) + np.broadcast_to(logdet, e.shape[:-1]))
    per_step = per_step + 0.5 * n * math.log(2 * math.pi)
    return NLLScore(mean=float(per_step.mean()), per_step=per_step, dim=n)


def nll_db(
    errors: ArrayLike, P: ArrayLike, reference_errors: ArrayLike, reference_P: ArrayLike
) -> NLLComparison:
    """The mean NLL of an estimator against a reference estimator's, in dB.

    ``db = (20 / ln 10) (NLL - NLL_ref) / n``, both means over every episode and
    step of the same episodes (:func:`gaussian_nll`).

    Parameters
    ----------
    errors : array_like, shape (T, n) or (N, T, n)
        The estimator's errors.
    P : array_like, shape (T, n, n) or (N, T, n, n)
        Its covariances.
    reference_errors, reference_P : array_like
        The reference's, with the same state dimension.

    Returns
    -------
    NLLComparison

    Raises
    ------
    DimensionError
        If the shapes do not match or the state dimensions differ.
    ValueError
        As in :func:`anees`.
    """
    mine = gaussian_nll(errors, P)
    e_ref, P_ref = _pair(reference_errors, reference_P, ("reference_errors", "reference_P"))
    if e_ref.shape[-1] != mine.dim:
        raise DimensionError(
            f"reference_errors must have state dimension {mine.dim} (that of errors); "
            f"got shape {e_ref.shape}"
        )
    ref = gaussian_nll(e_ref, P_ref)
    return NLLComparison(
        nll=mine.mean,
        nll_ref=ref.mean,
        db=DB_PER_NAT * (mine.mean - ref.mean) / mine.dim,
        dim=mine.dim,
    )
