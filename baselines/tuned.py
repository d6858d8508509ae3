"""A fixed Kalman filter whose model and noise parameters are fitted to minimise the MSE.

Greenberg, Yannay and Mannor ("Optimization or architecture: how to hack
Kalman filtering", NeurIPS 2023) show that learned filters are usually
compared with an *untuned* Kalman filter, and that a Kalman filter whose
``Q`` and ``R`` are optimised for the MSE on training data (their "OKF")
closes much of the gap. :func:`fit_kalman` does that for any
parametrisation: ``make(params) -> (A, B, C, W, V)`` maps a parameter vector
to a model, and the parameters minimise the mean squared error of the
time-varying Kalman filter of that model over training episodes
(Nelder-Mead; the filter's covariances depend only on the masks, so one
evaluation is one covariance recursion and one batched state recursion).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError
from baselines.kalman_filters import KalmanFilter
from baselines.validation import as_finite_array, as_positive_int

__all__ = ["TunedKalman", "fit_kalman"]

FloatArray = NDArray[np.float64]
ModelFactory = Callable[
    [FloatArray], tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
]


@dataclass(frozen=True, eq=False)
class TunedKalman:
    """Result of :func:`fit_kalman`.

    Attributes
    ----------
    params : ndarray, shape (d,)
        The fitted parameters.
    filter : KalmanFilter
        The Kalman filter of ``make(params)`` (the runner).
    train_mse : float
        Its mean squared error per state on the training episodes.
    initial_mse : float
        The same for the initial parameters.
    evaluations : int
        Objective evaluations.
    fit_time : float
        Seconds spent fitting.
    """

    params: FloatArray
    filter: KalmanFilter
    train_mse: float
    initial_mse: float
    evaluations: int
    fit_time: float


def fit_kalman(
    make: ModelFactory,
    params0: ArrayLike,
    xs: ArrayLike,
    ys: ArrayLike,
    us: ArrayLike,
    masks: ArrayLike,
    *,
    x0: ArrayLike | None = None,
    P0: ArrayLike | None = None,
    max_evaluations: int = 400,
    initial_step: ArrayLike | float = 0.5,
) -> TunedKalman:
    """Fit the parameters of a Kalman filter to minimise its MSE on training episodes.

    Parameters
    ----------
    make : callable
        ``make(params) -> (A, B, C, W, V)``: the model of a parameter vector
        (``W`` enters as the process covariance with ``G = I``, ``V`` is the
        measurement covariance).
    params0 : array_like, shape (d,)
        Starting point (the nominal model's parameters).
    xs : array_like, shape (N, T, n)
        True states of the training episodes.
    ys, us, masks : array_like, shapes (N, T, p), (N, T, m), (N, T, p)
    x0, P0 : array_like, optional
        Initial estimate and covariance of the filter.
    max_evaluations : int
        Budget of objective evaluations (>= 1).
    initial_step : float or array_like, shape (d,)
        Size of the initial Nelder-Mead simplex along each parameter.

    Returns
    -------
    TunedKalman
    """
    t0 = time.perf_counter()
    p0 = as_finite_array("params0", params0)
    if p0.ndim != 1:
        raise DimensionError(f"params0 must have shape (d,); got shape {p0.shape}")
    x_arr = as_finite_array("xs", xs)
    budget = as_positive_int("max_evaluations", max_evaluations)
    count = [0]

    def build(params: FloatArray) -> KalmanFilter:
        A, B, C, W, V = make(params)
        return KalmanFilter(A, B, C, W, V, x0=x0, P0=P0)

    def mse(params: FloatArray) -> float:
        count[0] += 1
        try:
            kf = build(params)
        except ValueError:
            return float("inf")
        err = x_arr - np.asarray(kf.filter(ys, us, masks))
        value = float(np.mean(err**2))
        return value if np.isfinite(value) else float("inf")

    import scipy.optimize  # on first use, so that importing the tuner stays cheap

    initial = mse(p0)
    step = np.broadcast_to(as_finite_array("initial_step", initial_step), p0.shape)
    simplex = np.vstack([p0, p0 + np.diag(step)])
    res = scipy.optimize.minimize(
        mse,
        p0,
        method="Nelder-Mead",
        options={
            "maxfev": budget,
            "xatol": 1e-3,
            "fatol": 1e-6 * initial,
            "initial_simplex": simplex,
        },
    )
    best = res.x if res.fun <= initial else p0
    return TunedKalman(
        params=np.asarray(best),
        filter=build(best),
        train_mse=float(min(res.fun, initial)),
        initial_mse=initial,
        evaluations=count[0],
        fit_time=time.perf_counter() - t0,
    )
