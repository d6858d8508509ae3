"""Outlier-robust Kalman filter: chi-square gating or a Huber-weighted update.

Same model, conventions and interface as :class:`baselines.kalman_filters.KalmanFilter`
(``predict``/``update``, ``reset``/``step``/``filter``, masks); only the
measurement update changes.

``method="chi2"`` (gating). With the prior innovation ``nu = y - C x_hat[k|k-1]``
and its covariance ``S = C P[k|k-1] C^T + R``:

- ``gating="channel"``: channel ``i`` is rejected when ``nu_i^2 / S_ii >
  threshold`` (default ``chi2.ppf(GATE_PROBABILITY, 1)``, about 15.14, i.e.
  ``|nu_i| > 3.89 sqrt(S_ii)``);
- ``gating="vector"``: all active channels are rejected when ``nu_a^T S_aa^-1
  nu_a > threshold`` (default ``chi2.ppf(GATE_PROBABILITY, n_active)``).

Rejected channels are treated as missing (no update, ``P`` does not shrink).
Gating rejects an outlier completely, whatever its size, but it needs a
consistent prior: an outlier that arrives while ``P`` is large (e.g. the first
samples after ``P0 = I``) is accepted, and the estimate it corrupts can make the
gate reject the good samples that follow ("lock-out"). Each false rejection of a
Gaussian sample also costs accuracy, which is why the gate is wide and why
vector gating (one large channel rejects all) loses more than channel gating.

``method="huber"`` (M-estimation by iteratively reweighted least squares). The
update minimises ``(x - x_hat[k|k-1])^T P^-1 (x - x_hat[k|k-1]) + sum_i rho_c(r_i)``
with ``r = R_a^-1/2 (y_a - C_a x)`` the measurement residuals whitened by the
Cholesky factor of the active block of ``R`` and ``rho_c`` Huber's loss
(quadratic for ``|r| <= c``, linear beyond; ``c = threshold``, default 1.345,
95 % efficiency at the Gaussian). IRLS: start with weights 1 (the Kalman
update), then repeat ``w_i = min(1, c / |r_i|)``, ``R_w = R_a^1/2 diag(1/w)
R_a^T/2`` and the Kalman update with ``R_w`` until the weights change by less than
``1e-6`` or ``max_iter`` updates have run. The covariance is the Joseph update
with the final ``R_w``. Without outliers (all ``|r_i| <= c``) it is the Kalman
update exactly. The influence of an outlier is bounded, not removed: the
estimate moves by at most about ``c P C^T R^-1/2`` (per channel), which is
small only when the prediction is not much less precise than the sensor. For
gross outliers on precise sensors (``C P C^T >> R``) chi-square gating rejects
far more of the damage.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.kalman_filters import KalmanFilter, masked_update
from baselines.validation import as_choice, as_positive_float, as_positive_int

__all__ = ["GATE_PROBABILITY", "HUBER_THRESHOLD", "RobustKalmanFilter"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Probability of the chi-square gate used by default (false rejection rate 1e-4).
GATE_PROBABILITY = 0.9999
#: Default Huber constant on whitened residuals (95 % asymptotic efficiency).
HUBER_THRESHOLD = 1.345
#: IRLS stops when no weight changes by more than this.
WEIGHT_TOL = 1e-6


class RobustKalmanFilter(KalmanFilter):
    """Kalman filter with a chi-square-gated or Huber-weighted measurement update.

    Parameters
    ----------
    A, B, C, Q, R, G, x0, P0
        As in :class:`baselines.kalman_filters.KalmanFilter`.
    method : {"huber", "chi2"}
        Robust update (see the module docstring).
    threshold : float, optional
        ``"huber"``: the constant ``c`` on whitened residuals (default 1.345).
        ``"chi2"``: the gate on the normalised innovation squared (default the
        ``GATE_PROBABILITY`` chi-square quantile with 1 or ``n_active`` degrees
        of freedom).
    gating : {"channel", "vector"}
        ``"chi2"`` only: gate each channel or the whole active vector.
    max_iter : int
        ``"huber"`` only: maximum number of IRLS updates.

    Attributes
    ----------
    weights : ndarray, shape (p,)
        Last step's measurement weights (1 = full weight; 0 = rejected or
        missing channel for ``"chi2"``).

    Examples
    --------
    >>> kf = RobustKalmanFilter([[0.9]], [[0.0]], [[1.0]], [[0.1]], [[1.0]], method="chi2")
    >>> kf.step([100.0])  # rejected: 100^2 / 2 > 15.14
    array([0.])
    >>> kf.weights
    array([0.])
    """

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
        method: str = "huber",
        threshold: float | None = None,
        gating: str = "channel",
        max_iter: int = 10,
    ) -> None:
        self.method = as_choice("method", method, ("huber", "chi2"))
        self.gating = as_choice("gating", gating, ("channel", "vector"))
        self.max_iter = as_positive_int("max_iter", max_iter)
        if threshold is None:
            self.threshold: float | None = HUBER_THRESHOLD if self.method == "huber" else None
        else:
            self.threshold = as_positive_float("threshold", threshold)
        super().__init__(A, B, C, Q, R, G, x0, P0)

    def reset(self) -> None:
        """Return to ``x_hat[0|-1] = x0``, ``P[0|-1] = P0``."""
        super().reset()
        self.weights = np.ones(self.p)

    # -- batched core, shared by step() and filter()
    def _robust_update(
        self, x: FloatArray, P: FloatArray, y: FloatArray, mask: BoolArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One robust update for a batch: x (N, n), P (N, n, n), y and mask (N, p).

        Returns ``x[k|k]``, ``P[k|k]``, the gains (N, n, p) and the weights (N, p).
        """
        if self.method == "chi2":
            return self._gated_update(x, P, y, mask)
        return self._huber_update(x, P, y, mask)

    def _gated_update(
        self, x: FloatArray, P: FloatArray, y: FloatArray, mask: BoolArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        import scipy.stats  # on first use, so that importing the filter stays cheap

        C, R = self.C, self.R
        nu = (y - x @ C.T) * mask
        S = np.einsum("ij,njk,lk->nil", C, P, C) + R
        if self.gating == "channel":
            thr = (
                self.threshold
                if self.threshold is not None
                else scipy.stats.chi2.ppf(GATE_PROBABILITY, 1)
            )
            stat = nu**2 / np.diagonal(S, axis1=1, axis2=2)
            accept = mask & (stat <= thr)
        else:
            Mf = mask.astype(np.float64)
            S_m = Mf[:, :, None] * S * Mf[:, None, :] + np.eye(self.p) * (1.0 - Mf)[:, None, :]
            stat_v = np.einsum("ni,ni->n", nu, np.linalg.solve(S_m, nu[:, :, None])[:, :, 0])
            dof = mask.sum(axis=1)
            if self.threshold is not None:
                thr_v = np.full(dof.shape, self.threshold)
            else:
                thr_v = scipy.stats.chi2.ppf(GATE_PROBABILITY, np.maximum(dof, 1))
            accept = mask & (stat_v <= thr_v)[:, None]
        K, P_post = masked_update(P, C, R, accept)
        x_post = x + np.einsum("nij,nj->ni", K, nu * accept)
        return x_post, P_post, K, accept.astype(np.float64)

    def _huber_update(
        self, x: FloatArray, P: FloatArray, y: FloatArray, mask: BoolArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        C, p = self.C, self.p
        c = float(self.threshold if self.threshold is not None else HUBER_THRESHOLD)
        Mf = mask.astype(np.float64)
        R_m = Mf[:, :, None] * self.R * Mf[:, None, :] + np.eye(p) * (1.0 - Mf)[:, None, :]
        chol = np.linalg.cholesky(R_m)  # block diagonal: chol(R_aa) and I
        nu = (y - x @ C.T) * mask
        w = np.ones_like(Mf)
        for _ in range(self.max_iter):
            R_w = (chol / w[:, None, :]) @ np.swapaxes(chol, 1, 2)
            K, P_post = masked_update(P, C, R_w, mask)
            x_post = x + np.einsum("nij,nj->ni", K, nu)
            e = (y - x_post @ C.T) * mask
            r = np.linalg.solve(chol, e[:, :, None])[:, :, 0]
            w_new = np.where(mask, c / np.maximum(np.abs(r), c), 1.0)
            converged = float(np.max(np.abs(w_new - w))) <= WEIGHT_TOL if w.size else True
            if converged:
                break
            w = w_new
        return x_post, P_post, K, np.where(mask, w, 0.0)

    def update(self, y: ArrayLike | None, mask: ArrayLike | None = None) -> None:
        """Robust measurement update; ``None`` = missing sample (all weights 0)."""
        if y is None:
            self.weights = np.zeros(self.p)
        super().update(y, mask)

    def _update(self, y: FloatArray, mask: BoolArray) -> None:
        x_post, P_post, K, w = self._robust_update(self.x[None], self.P[None], y[None], mask[None])
        self.x, self.P, self.K, self.weights = x_post[0], P_post[0], K[0], w[0]

    def _run(
        self, y_arr: FloatArray, u_arr: FloatArray, mask_arr: BoolArray, keep: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The robust recursion from ``(x0, P0)``; outputs as in ``KalmanFilter._run``.

        The covariances are data dependent, hence per episode; with ``keep=False``
        they are not stored (shape (N, 1, n, n), scratch).
        """
        N, T, _ = y_arr.shape
        n = self.n
        x_post, x_prior = np.empty((N, T, n)), np.empty((N, T, n))
        shape = (N, T, n, n) if keep else (N, 1, n, n)
        P_pos_w, P_pri_w = np.empty(shape), np.empty(shape)
        x = np.broadcast_to(self.x0, (N, n)).copy()
        P = np.broadcast_to(self.P0, (N, n, n)).copy()
        for t in range(T):
            x_prior[:, t] = x
            if keep:
                P_pri_w[:, t] = P
            x, P, _, _ = self._robust_update(x, P, y_arr[:, t], mask_arr[:, t])
            x_post[:, t] = x
            if keep:
                P_pos_w[:, t] = P
            x = x @ self.A.T + u_arr[:, t] @ self.B.T
            P = self.A @ P @ self.A.T + self.W
            P = 0.5 * (P + np.swapaxes(P, 1, 2))
        return x_post, x_prior, P_pos_w, P_pri_w
