"""Innovation-based adaptive Kalman filter for unknown noise levels (covariance matching).

The noise covariances are known up to scalar factors, ``Q = alpha Q_0`` and
``R = beta R_0``. A common factor (``alpha = beta``) leaves the Kalman gain,
hence the estimate, unchanged: only the ratio ``rho = alpha / beta`` matters
for the estimate, and lag-0 moments of the innovations cannot identify it
(which is why Sage-Husa's estimator fails here). Mehra (1970) identifies it
from the innovation **autocorrelation**: with the optimal gain the
innovations are white, a gain too small leaves them positively correlated at
lag 1, a gain too large negatively. The filter runs the Kalman filter with
the current factors and, after each sampled step, adapts them by stochastic
approximation (``nu = V_0^-1/2 e`` on the sampled channels, fading averages
with factor ``b``)::

    c0 <- b c0 + (1 - b) nu_k^T nu_k,   c1 <- b c1 + (1 - b) nu_k^T nu_{k-1}
    log rho <- log rho + mu c1 / c0                     (whiten the innovations)
    log s   <- log s + eta (e^T S^-1 e / |a| - 1)       (match their variance)
    alpha = s sqrt(rho),  beta = s / sqrt(rho)

both clipped to the known range of the factors. References: R. K. Mehra,
"On the identification of variances and adaptive Kalman filtering", IEEE TAC
15, 1970; the stochastic-approximation form follows the covariance-matching
family of Mehra (1972) and Myers and Tapley (1976).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.bank import kalman_predict, kalman_update
from baselines.kalman_designs import _noise_model
from baselines.protocol import Runner
from baselines.validation import (
    as_covariance,
    as_matrix,
    as_positive_float,
    as_probability,
    as_sample,
    as_vector,
)

__all__ = ["AdaptiveKalmanFilter"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class AdaptiveKalmanFilter(Runner):
    """Kalman filter adapting scalar factors of ``Q`` and ``R`` from its innovations.

    Parameters
    ----------
    A, B, C : array_like
        The model, shapes (n, n), (n, m), (p, n).
    Q, R : array_like
        Nominal covariances ``Q_0`` (q, q) and ``R_0`` (p, p); the factors start at 1.
    G : array_like, shape (n, q), optional
        Process-noise input (identity by default).
    x0, P0 : array_like, optional
        ``x_hat[0|-1]`` (zeros) and ``P[0|-1]`` (identity).
    forgetting : float
        ``b`` in (0, 1): memory of the correlation averages.
    ratio_rate, scale_rate : float
        Step sizes ``mu`` and ``eta`` (>= 0).
    factor_min, factor_max : float
        Known range of each factor, ``0 < min <= 1 <= max``.

    Attributes
    ----------
    factors : ndarray, shape (2,)
        Current ``(alpha, beta)`` after :meth:`step`.

    Notes
    -----
    ``filter(..., return_cov=True)`` reports the covariance the filter
    propagates: the Joseph-form ``P[k|k]`` of the Kalman update with ``beta R_0``,
    where ``P[k|k-1] = A P[k-1|k-1] A^T + alpha G Q_0 G^T`` uses the factors of
    the step before (data dependent, hence one sequence per episode).
    """

    form = "filter"
    has_covariance = True

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        Q: ArrayLike,
        R: ArrayLike,
        G: ArrayLike | None = None,
        x0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        *,
        forgetting: float = 0.95,
        ratio_rate: float = 0.2,
        scale_rate: float = 0.05,
        factor_min: float = 0.1,
        factor_max: float = 10.0,
    ) -> None:
        model = _noise_model(A, C, Q, R, G)
        self.A, self.C, self.W0, self.V0 = model.A, model.C, model.W, model.R
        self.n, self.p = self.C.shape[1], self.C.shape[0]
        self.B = as_matrix("B", B, (self.n, None))
        self.m = self.B.shape[1]
        self.x0 = np.zeros(self.n) if x0 is None else as_vector("x0", x0, self.n)
        self.P0 = np.eye(self.n) if P0 is None else as_covariance("P0", P0, self.n)
        self.forgetting = as_probability("forgetting", forgetting)
        if self.forgetting == 0.0:
            raise ValueError(f"forgetting must be in (0, 1); got {forgetting!r}")
        self.ratio_rate = as_positive_float("ratio_rate", ratio_rate, allow_zero=True)
        self.scale_rate = as_positive_float("scale_rate", scale_rate, allow_zero=True)
        self.factor_min = as_positive_float("factor_min", factor_min)
        self.factor_max = as_positive_float("factor_max", factor_max)
        if not self.factor_min <= 1.0 <= self.factor_max:
            raise ValueError(
                "factor_min and factor_max must satisfy factor_min <= 1 <= factor_max; "
                f"got {factor_min!r}, {factor_max!r}"
            )
        evals, evecs = np.linalg.eigh(self.V0)
        self._V0_isqrt = (evecs / np.sqrt(evals)) @ evecs.T
        self._Cb: FloatArray | None = None
        self.reset()

    def _start(self, N: int) -> dict[str, FloatArray]:
        return {
            "x": np.broadcast_to(self.x0, (N, self.n)).copy(),
            "P": np.broadcast_to(self.P0, (N, self.n, self.n)).copy(),
            "log_rho": np.zeros(N),
            "log_s": np.zeros(N),
            "c0": np.zeros(N),
            "c1": np.zeros(N),
            "nu_prev": np.zeros((N, self.p)),
            "mask_prev": np.zeros((N, self.p)),
        }

    def _factors(self, st: dict[str, FloatArray]) -> tuple[FloatArray, FloatArray]:
        half = 0.5 * st["log_rho"]
        lo, hi = np.log(self.factor_min), np.log(self.factor_max)
        return np.exp(np.clip(st["log_s"] + half, lo, hi)), np.exp(
            np.clip(st["log_s"] - half, lo, hi)
        )

    def _advance(
        self, st: dict[str, FloatArray], y: FloatArray, u: FloatArray, mask: NDArray[np.bool_]
    ) -> FloatArray:
        N = y.shape[0]
        alpha, beta = self._factors(st)
        Mf = mask.astype(np.float64)
        x, P = st["x"], st["P"]
        C = np.broadcast_to(self.C, (N, self.p, self.n))
        V = beta[:, None, None] * self.V0
        e = (y - x @ self.C.T) * Mf
        S = np.einsum("ij,njk,lk->nil", self.C, P, self.C) + V
        x_post, P_post, _, loglik = kalman_update(x, P, y, mask, C, V)
        n_act = Mf.sum(axis=1)
        active = n_act > 0
        # Normalised innovation (sampled channels) and its fading lag-0/lag-1 moments.
        nu = (e @ self._V0_isqrt.T) * Mf
        b = self.forgetting
        both = Mf * st["mask_prev"]
        c0 = np.where(active, b * st["c0"] + (1 - b) * np.sum(nu * nu, axis=1), st["c0"])
        lag1 = np.sum(nu * st["nu_prev"] * both, axis=1)
        has_lag = both.sum(axis=1) > 0
        c1 = np.where(has_lag, b * st["c1"] + (1 - b) * lag1, st["c1"])
        span = np.log(self.factor_max / self.factor_min)
        log_rho = np.where(
            has_lag, st["log_rho"] + self.ratio_rate * c1 / np.maximum(c0, 1e-12), st["log_rho"]
        )
        S_m = Mf[:, :, None] * S * Mf[:, None, :] + np.eye(self.p) * (1.0 - Mf)[:, None, :]
        quad = np.sum(e * np.linalg.solve(S_m, e[..., None])[..., 0], axis=1)
        log_s = np.where(
            active,
            st["log_s"] + self.scale_rate * (quad / np.maximum(n_act, 1.0) - 1.0),
            st["log_s"],
        )
        st["log_rho"] = np.clip(log_rho, -span, span)
        st["log_s"] = np.clip(log_s, np.log(self.factor_min), np.log(self.factor_max))
        st["c0"], st["c1"] = c0, c1
        st["nu_prev"] = np.where(mask, nu, st["nu_prev"])
        st["mask_prev"] = np.where(active[:, None], Mf, st["mask_prev"])
        st["P_post"] = P_post
        st["x"], st["P"] = kalman_predict(
            x_post, P_post, u, self.A, self.B, alpha[:, None, None] * self.W0
        )
        del loglik
        return x_post

    # -- protocol
    def reset(self) -> None:
        """Back to ``x0``, ``P0`` and factors 1."""
        self._state = self._start(1)
        self.factors = np.array([1.0, 1.0])

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Update with ``y[k]`` (and the factors); return ``x_hat[k|k]``, (n,)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, self.p, self.m)
        x_post = self._advance(self._state, y_arr[None], u_arr[None], mask_arr[None])
        alpha, beta = self._factors(self._state)
        self.factors = np.array([alpha[0], beta[0]])
        return np.asarray(x_post[0])

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """The adaptive recursion from ``x0``, ``P0`` and factors 1, vectorised over the batch."""
        N, T, _ = ys.shape
        state = self._start(N)
        out = np.empty((N, T, self.n))
        for t in range(T):
            out[:, t] = self._advance(state, ys[:, t], us[:, t], masks[:, t])
        return out

    def _filter_batch_cov(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """The same recursion, with the ``P[k|k]`` it propagates, (N, T, n, n)."""
        N, T, _ = ys.shape
        state = self._start(N)
        out = np.empty((N, T, self.n))
        P = np.empty((N, T, self.n, self.n))
        for t in range(T):
            out[:, t] = self._advance(state, ys[:, t], us[:, t], masks[:, t])
            P[:, t] = state["P_post"]
        return out, P
