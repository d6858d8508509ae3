"""The consistency columns of a row that reports its error covariance ``P[k|k]``.

A row whose estimator reports ``P[k|k]`` beside ``x_hat[k|k]`` claims that its error ``e[k] =
x[k] - x_hat[k|k]`` is distributed as ``N(0, P[k|k])``. Its :class:`Consistency` tests that
claim on the report episodes (:mod:`baselines.consistency` defines each score):

- ``ANEES`` = ``sum_{i,k} e^T P^-1 e / (N T n)`` with its two-sided 95 % chi-square band for
  ``N T n`` degrees of freedom and a verdict (consistent, overconfident above the band,
  underconfident below it);
- ``coverage``: the share of the steps whose true state lies in the reported 95 % ellipsoid;
- ``ANIS`` (Kalman filters, which have an innovation): the average normalised innovation
  squared ``nu^T S^-1 nu`` per sampled channel, ``nu[k] = y[k] - C x_hat[k|k-1]`` and ``S = C
  P[k|k-1] C^T + R`` on the sampled channels, with its chi-square band and verdict
  (:func:`kalman_innovations`): it tests the filter's model from the measurements alone;
- ``NLL dB``: ``(20 / ln 10) (NLL - NLL_ref) / n``, the mean Gaussian negative log-likelihood
  per step against ``NLL_ref = mean_k (n + ln det(2 pi P_ref[k|k])) / 2``, the NLL the id's
  reference filter (the covariance-matched Kalman filter; on ids with unknowns the clairvoyant
  one) earns when its ``P_ref`` is right, the constant of the envs' NLL reward. 0 dB is the
  reference, lower is better; for a consistent estimator it is ``10 log10`` of the ratio of the
  geometric-mean error variances (``det(P)^(1/n)``) to the reference's. On ids with outliers
  the reference's ``P_ref`` is not right (it ignores the outliers): its own NLL is above 0 dB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from baselines.consistency import (
    DB_PER_NAT,
    ChiSquareScore,
    CoverageScore,
    NLLComparison,
    anees,
    anis,
    coverage,
    gaussian_nll,
)
from baselines.kalman_filters import KalmanFilter

__all__ = [
    "Consistency", "consistency", "innovation_score", "kalman_innovations", "reference_nll",
]  # fmt: skip

FloatArray = NDArray[np.float64]

#: Probability of the ANEES band and of the coverage ellipsoids.
LEVEL = 0.95


@dataclass(frozen=True)
class Consistency:
    """A row's consistency scores on the report episodes (see the module docstring).

    Attributes
    ----------
    anees : ChiSquareScore
        Its ``per_step`` (T,) and band are the average NEES against ``k`` of the NEES plot.
    coverage : CoverageScore
    nll : NLLComparison
        Against the id's reference filter (:func:`reference_nll`); ``nll.db`` is ``NLL dB``.
    anis : ChiSquareScore or None
        Of a Kalman filter's innovations (:func:`kalman_innovations`); None for others.
    """

    anees: ChiSquareScore
    coverage: CoverageScore
    nll: NLLComparison
    anis: ChiSquareScore | None = None

    @property
    def nll_db(self) -> float:
        return float(self.nll.db)

    def columns(self) -> dict[str, float | str]:
        """The flat columns of the tables and data files (``anis*`` only for a Kalman filter)."""
        a = self.anees
        out: dict[str, float | str] = {
            "anees": a.value, "anees_lower": a.lower, "anees_upper": a.upper,
            "anees_se": a.standard_error, "anees_verdict": a.verdict,
            "coverage": self.coverage.fraction, "nll_db": self.nll_db,
        }  # fmt: skip
        if self.anis is not None:
            i = self.anis
            out |= {"anis": i.value, "anis_lower": i.lower, "anis_upper": i.upper,
                    "anis_verdict": i.verdict}  # fmt: skip
        return out

    @property
    def nees_curve(self) -> FloatArray:
        """Shape (3, T): the average NEES per state of each step, and its 95 % band."""
        a = self.anees
        return np.stack([a.per_step, a.per_step_lower, a.per_step_upper])


def reference_nll(P_ref: FloatArray) -> float:
    """``mean_k (n + ln det(2 pi P_ref[k|k])) / 2``: the reference's NLL if ``P_ref`` is right.

    Parameters
    ----------
    P_ref : ndarray, shape (..., n, n)
        The reference filter's covariances, symmetric positive definite.
    """
    n = P_ref.shape[-1]
    sign, logdet = np.linalg.slogdet(P_ref)
    if not np.all(sign > 0):
        raise ValueError("P_ref must be positive definite at every step")
    return float(0.5 * (n + n * math.log(2 * math.pi) + logdet.mean()))


def kalman_innovations(
    runner: object, ys: FloatArray, us: FloatArray, masks: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray] | None:
    """A :class:`~baselines.KalmanFilter`'s innovations and their covariances; None for others.

    ``nu[k] = y[k] - C x_hat[k|k-1]`` (0 on unsampled channels) and ``S[k] = C P[k|k-1] C^T +
    R``, of shapes ``(N, T, p)`` and ``(N, T, p, p)``. Only the exact class has them: a
    subclass that gates or reweights its measurements does not use this ``S``.
    """
    if type(runner) is not KalmanFilter:
        return None
    res = runner.filter(ys, us, masks, return_covariances=True)
    nu = np.where(masks, ys - res.x_prior @ runner.C.T, 0.0)
    return nu, runner.C @ res.P_prior @ runner.C.T + runner.R


def innovation_score(
    nu: FloatArray, S: FloatArray, masks: NDArray[np.bool_], steps: tuple[int, int] | None = None
) -> ChiSquareScore:
    """The ANIS of innovations ``nu`` (N, T, p) with covariances ``S`` (N, T, p, p).

    On the sampled channels (``masks``), over steps ``start <= k < stop`` if ``steps`` is given
    (:func:`baselines.consistency.anis`).
    """
    sl = slice(None) if steps is None else slice(*steps)
    return anis(nu[:, sl], S[:, sl], masks[:, sl], level=LEVEL)


def consistency(
    x: FloatArray, x_hat: FloatArray, P: FloatArray, P_ref: FloatArray,
    steps: tuple[int, int] | None = None,
) -> Consistency | None:  # fmt: skip
    """The consistency scores of ``(x_hat, P)`` on episodes with true states ``x``.

    Parameters
    ----------
    x, x_hat : ndarray, shape (N, T, n)
    P : ndarray, shape (N, T, n, n) or (T, n, n)
        The row's reported ``P[k|k]`` (``(T, n, n)``: shared by every episode).
    P_ref : ndarray, shape (N, T, n, n) or (T, n, n)
        The reference filter's ``P[k|k]`` on the same episodes (the NLL's 0 dB).
    steps : (int, int), optional
        Score steps ``start <= k < stop`` only.

    Returns
    -------
    Consistency or None
        None when an estimate or a covariance is not finite (a diverged row has no
        consistency to score).

    Raises
    ------
    DimensionError
        If ``P`` does not have the shape of ``x_hat`` with a trailing ``(n, n)``.
    ValueError
        If a covariance is not symmetric positive definite.
    """
    x_hat, P = np.asarray(x_hat, dtype=np.float64), np.asarray(P, dtype=np.float64)
    if not (np.all(np.isfinite(x_hat)) and np.all(np.isfinite(P))):
        return None
    sl = slice(None) if steps is None else slice(*steps)
    e = x[:, sl] - x_hat[:, sl]
    P_ = P[sl] if P.ndim == 3 else P[:, sl]
    ref = reference_nll(np.asarray(P_ref)[..., sl, :, :])
    mine, n = gaussian_nll(e, P_).mean, e.shape[-1]
    return Consistency(
        anees=anees(e, P_, level=LEVEL),
        coverage=coverage(e, P_, level=LEVEL),
        nll=NLLComparison(nll=mine, nll_ref=ref, db=DB_PER_NAT * (mine - ref) / n, dim=n),
    )
