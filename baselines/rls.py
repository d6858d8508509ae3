"""Certainty-equivalence Kalman filtering of an unknown single-output plant identified by RLS.

For a plant in observability canonical form (``n`` states, ``m`` inputs, one
output: ``A`` the companion matrix with last row ``-(a_0, ..., a_(n-1))``,
``B = [h_1; ...; h_n]`` its first Markov parameters ``h_i = C A^(i-1) B``,
``C = [1, 0, ..., 0]``, known noise covariances ``Q``, ``R``), the output obeys the
ARMAX innovations model of order ``n``::

    y[k] + a_(n-1) y[k-1] + ... + a_0 y[k-n]
         = b_1 u[k-1] + ... + b_n u[k-n] + e[k] + c_1 e[k-1] + ... + c_n e[k-n]

:class:`RLSKalmanFilter` identifies it by extended least squares (RLS on the
regressor ``phi = [-y[k-1..k-n], u[k-1..k-n], eps[k-1..k-n]]`` with the
a-posteriori residuals ``eps`` standing in for ``e``; Ljung and Soederstroem
1983), with a forgetting factor ``lambda``::

    K = P phi / (lambda + phi^T P phi),  theta += K (y - phi^T theta),
    P = (P - K phi^T P) / lambda

and runs the Kalman filter of the identified model, rebuilt at every step
(certainty equivalence): the Markov parameters follow from ``a`` and ``b`` by
``h_k = b_k - sum_(j<k) alpha_j h_(k-j)`` (``alpha_j = a_(n-j)``), and an
identified polynomial with spectral radius above ``radius_max`` has its roots
scaled onto that radius (``a_(n-j) -> a_(n-j) s^j``). Every row of a batch has
its own identification: ``filter`` runs ``N`` episodes at once.

Covariance. ``filter(..., return_cov=True)`` reports the ``P[k|k]`` of that
Kalman filter: the covariance of ``x[k] - x_hat[k|k]`` if the identified models
were the plant (certainty equivalence; the uncertainty of the identification
is not in it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.bank import kalman_predict, kalman_update
from baselines.protocol import Runner
from baselines.validation import as_covariance, as_sample, as_vector

__all__ = ["RLSKalmanFilter", "companion_model"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def companion_model(
    a: FloatArray, b: FloatArray, radius_max: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """``A`` (N, n, n) and ``B`` (N, n, m) of the observability form of ``(a, b)``.

    Parameters
    ----------
    a : ndarray, shape (N, n)
        ``(a_(n-1), ..., a_0)``: ``alpha_j = a[:, j - 1]`` multiplies ``y[k-j]``.
    b : ndarray, shape (N, n, m)
        ``b_j = b[:, j - 1]`` multiplies ``u[k-j]``.
    radius_max : float, optional
        Roots of the polynomial outside this radius are pulled onto it (all
        roots scaled by one factor).
    """
    n = a.shape[1]
    alpha = a.copy()
    if radius_max is not None:
        A0 = _companion(alpha)
        rho = np.abs(np.linalg.eigvals(A0)).max(axis=-1)
        s = np.where(rho > radius_max, radius_max / np.maximum(rho, 1e-300), 1.0)
        alpha = alpha * s[:, None] ** np.arange(1, n + 1)
    h = np.empty_like(b)
    for k in range(n):
        h[:, k] = b[:, k] - np.einsum("nj,njm->nm", alpha[:, :k], h[:, k - 1 :: -1][:, :k])
    return _companion(alpha), h


def _companion(alpha: FloatArray) -> FloatArray:
    """Companion matrices with last row ``-(alpha_n, ..., alpha_1)``, (N, n, n)."""
    N, n = alpha.shape
    A = np.zeros((N, n, n))
    A[:, np.arange(n - 1), np.arange(1, n)] = 1.0
    A[:, -1, :] = -alpha[:, ::-1]
    return A


class RLSKalmanFilter(Runner):
    """Extended-least-squares identification + certainty-equivalence Kalman filter.

    Parameters
    ----------
    n, m : int
        States (the ARMAX order) and inputs; one output.
    Q : array_like, shape (n, n)
        Process-noise covariance in the observability coordinates.
    R : array_like, shape (1, 1)
        Measurement-noise variance.
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` (zeros by default).
    P0 : array_like, shape (n, n), optional
        ``P[0|-1]`` (identity by default).
    forgetting : float
        ``lambda`` in (0, 1].
    delta : float
        Initial RLS covariance ``delta I``, > 0.
    radius_max : float, optional
        Largest spectral radius of an identified model (the prior's bound).

    Examples
    --------
    >>> import numpy as np
    >>> f = RLSKalmanFilter(2, 1, 0.1 * np.eye(2), [[0.1]])
    >>> f.filter(np.ones((5, 1)), np.zeros((5, 1))).shape
    (5, 2)
    """

    form = "filter"
    p = 1
    has_covariance = True

    def __init__(
        self,
        n: int,
        m: int,
        Q: ArrayLike,
        R: ArrayLike,
        x0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        *,
        forgetting: float = 0.998,
        delta: float = 100.0,
        radius_max: float | None = None,
    ) -> None:
        self.n, self.m = int(n), int(m)
        if self.n < 1 or self.m < 1:
            raise ValueError(f"n and m must be positive ints; got n={n!r}, m={m!r}")
        self.Q = as_covariance("Q", Q, self.n)
        self.R = np.asarray(R, dtype=np.float64).reshape(1, 1)
        if not self.R[0, 0] > 0:
            raise ValueError(f"R must be a positive variance; got {self.R[0, 0]!r}")
        self.x0 = np.zeros(self.n) if x0 is None else as_vector("x0", x0, self.n)
        self.P0 = np.eye(self.n) if P0 is None else as_covariance("P0", P0, self.n)
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting must lie in (0, 1]; got {forgetting!r}")
        if not delta > 0:
            raise ValueError(f"delta must be > 0; got {delta!r}")
        self.forgetting, self.delta, self.radius_max = float(forgetting), float(delta), radius_max
        self.C = np.zeros((1, self.n))
        self.C[0, 0] = 1.0
        self.reset()

    def _start(self, N: int) -> tuple[FloatArray, ...]:
        n, m = self.n, self.m
        d = n + n * m + n
        return (
            np.zeros((N, d)),  # theta = (a_(n-1)..a_0, b_1..b_n, c_1..c_n)
            np.broadcast_to(self.delta * np.eye(d), (N, d, d)).copy(),  # RLS covariance
            np.zeros((N, n)),  # y[k-1], ..., y[k-n]
            np.zeros((N, n, m)),  # u[k-1], ..., u[k-n]
            np.zeros((N, n)),  # eps[k-1], ..., eps[k-n]
            np.broadcast_to(self.x0, (N, n)).copy(),  # x_hat[k|k-1]
            np.broadcast_to(self.P0, (N, n, n)).copy(),  # P[k|k-1]
        )

    def _advance(
        self, state: tuple[FloatArray, ...], yt: FloatArray, ut: FloatArray, mt: NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray, tuple[FloatArray, ...]]:
        """One step of every row: ``x_hat[k|k]`` (N, n), ``P[k|k]`` (N, n, n), the next state."""
        theta, P_rls, y_hist, u_hist, e_hist, x, P = state
        N = theta.shape[0]
        n, m, lam = self.n, self.m, self.forgetting
        x_post, P_post, _, _ = kalman_update(x, P, yt, mt, self.C, self.R)
        ok = mt[:, 0]
        # y of an unsampled step: the filter's estimate of the noise-free output
        y_used = np.where(ok, yt[:, 0], x_post[:, 0])
        phi = np.concatenate([-y_hist, u_hist.reshape(N, n * m), e_hist], axis=1)
        Pphi = np.einsum("nij,nj->ni", P_rls, phi)
        gain = Pphi / (lam + np.einsum("ni,ni->n", phi, Pphi))[:, None]
        resid = y_used - np.einsum("ni,ni->n", phi, theta)
        theta = theta + np.where(ok[:, None], gain * resid[:, None], 0.0)
        P_new = (P_rls - gain[:, :, None] * Pphi[:, None, :]) / lam
        P_rls = np.where(ok[:, None, None], 0.5 * (P_new + np.swapaxes(P_new, 1, 2)), P_rls)
        eps = y_used - np.einsum("ni,ni->n", phi, theta)
        y_hist = np.concatenate([y_used[:, None], y_hist[:, :-1]], axis=1)
        u_hist = np.concatenate([ut[:, None, :], u_hist[:, :-1]], axis=1)
        e_hist = np.concatenate([np.where(ok, eps, 0.0)[:, None], e_hist[:, :-1]], axis=1)
        A, B = companion_model(
            theta[:, :n], theta[:, n : n + n * m].reshape(N, n, m), self.radius_max
        )
        x, P = kalman_predict(x_post, P_post, ut, A, B, self.Q)
        return x_post, P_post, (theta, P_rls, y_hist, u_hist, e_hist, x, P)

    def reset(self) -> None:
        """Back to the prior: no identified model, ``x_hat[0|-1] = x0``, ``P[0|-1] = P0``."""
        self._state = self._start(1)

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Update with ``y[k]`` (identification, then filter); return ``x_hat[k|k]``, (n,)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, 1, self.m)
        x_post, _, self._state = self._advance(
            self._state, y_arr[None], u_arr[None], np.atleast_2d(mask_arr)
        )
        return np.asarray(x_post[0])

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """``x_hat[k|k]``, (N, T, n), of every row from the prior."""
        return self._run(ys, us, masks, keep=False)[0]

    def _filter_batch_cov(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]`` and the Kalman filter's ``P[k|k]``, (N, T, n, n)."""
        return self._run(ys, us, masks, keep=True)

    def _run(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray, keep: bool
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]`` (N, T, n) and, with ``keep``, ``P[k|k]`` (N, T, n, n; else empty)."""
        N, T, _ = ys.shape
        state = self._start(N)
        out = np.empty((N, T, self.n))
        P = np.empty((N, T if keep else 0, self.n, self.n))
        for t in range(T):
            out[:, t], P_post, state = self._advance(state, ys[:, t], us[:, t], masks[:, t])
            if keep:
                P[:, t] = P_post
        return out, P
