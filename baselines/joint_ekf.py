"""Joint state and parameter estimation of an unknown plant in observability form (EKF).

The plant (``n`` states, ``m`` inputs, one output) is in observability
canonical form with unknown last row ``alpha`` of its companion matrix and
unknown input matrix ``beta`` (row-major ``vec``)::

    x[k+1] = S x[k] + e_n (alpha . x[k]) + beta u[k] + w[k],   y[k] = x_1[k] + v[k]

with ``S`` the shift (ones on the superdiagonal) and ``w ~ N(0, Q)``,
``v ~ N(0, R)`` known. :class:`JointEKF` runs the extended Kalman filter on
the augmented state ``z = (x, alpha, beta)`` whose parameters are constant
(plus an optional random walk of variance ``param_noise`` per step). The
measurement is linear in ``z``; the time update is bilinear, with Jacobian::

    dz'/dz = [[S + e_n alpha^T, e_n x^T, I_n (x) u^T],
              [0,               I_n,     0          ],
              [0,               0,       I_(n m)    ]]

The prior of ``(alpha, beta)`` is a Gaussian (mean and covariance; the
caller fits them to the family's prior), independent of ``x[0]``.

Covariance. ``filter(..., return_cov=True)`` reports the state block
``P_xx[k|k]`` (the first ``n`` rows and columns) of the EKF's covariance of
``z``: its linearised covariance of ``x[k] - x_hat[k|k]``, the parameter
uncertainty propagated into it through the Jacobian. The projections of the
estimate (``radius_max``, ``beta_bound``, ``state_bound``) keep the covariance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.bank import kalman_update
from baselines.protocol import Runner
from baselines.validation import as_covariance, as_sample, as_vector

__all__ = ["JointEKF"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class JointEKF(Runner):
    """Extended Kalman filter on the state augmented with the unknown ``alpha`` and ``beta``.

    Parameters
    ----------
    n, m : int
        States and inputs; one output, ``C = [1, 0, ..., 0]``.
    Q : array_like, shape (n, n)
        Process-noise covariance.
    R : array_like, shape (1, 1)
        Measurement-noise variance.
    theta_mean : array_like, shape (n + n m,)
        Prior mean of ``(alpha, vec(beta))``.
    theta_cov : array_like, shape (n + n m, n + n m)
        Prior covariance of ``(alpha, vec(beta))``.
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` (zeros by default).
    P0 : array_like, shape (n, n), optional
        ``P[0|-1]`` of the state (identity by default).
    param_noise : float
        Variance of the parameters' random walk per step, >= 0.
    radius_max : float, optional
        Largest spectral radius of the estimated companion matrix: an estimate
        ``alpha`` beyond it has its roots scaled onto it before each time
        update (a projection onto the prior's support; the covariance is kept).
    beta_bound : float, optional
        Entries of the estimated ``beta`` are clipped to ``[-beta_bound, beta_bound]``
        before each time update (the prior's support).
    state_bound : array_like, shape (n,), optional
        Entries of ``x_hat[k|k]`` are clipped to ``[-state_bound, state_bound]``
        (a few stationary standard deviations of the family's state): the
        guard against the divergence of a joint EKF whose parameter estimate
        is still far off (the covariance is kept).

    Examples
    --------
    >>> import numpy as np
    >>> f = JointEKF(2, 1, 0.1 * np.eye(2), [[0.1]], np.zeros(4), np.eye(4))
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
        theta_mean: ArrayLike,
        theta_cov: ArrayLike,
        x0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        *,
        param_noise: float = 0.0,
        radius_max: float | None = None,
        beta_bound: float | None = None,
        state_bound: ArrayLike | None = None,
    ) -> None:
        self.n, self.m = int(n), int(m)
        if self.n < 1 or self.m < 1:
            raise ValueError(f"n and m must be positive ints; got n={n!r}, m={m!r}")
        n, m = self.n, self.m
        d = n + n * m
        self.Q = as_covariance("Q", Q, n)
        self.R = np.asarray(R, dtype=np.float64).reshape(1, 1)
        if not self.R[0, 0] > 0:
            raise ValueError(f"R must be a positive variance; got {self.R[0, 0]!r}")
        self.theta_mean = as_vector("theta_mean", theta_mean, d)
        self.theta_cov = as_covariance("theta_cov", theta_cov, d)
        self.x0 = np.zeros(n) if x0 is None else as_vector("x0", x0, n)
        self.P0 = np.eye(n) if P0 is None else as_covariance("P0", P0, n)
        if not (np.isfinite(param_noise) and param_noise >= 0):
            raise ValueError(f"param_noise must be a finite number >= 0; got {param_noise!r}")
        self.param_noise = float(param_noise)
        self.radius_max = radius_max
        if beta_bound is not None and not beta_bound > 0:
            raise ValueError(f"beta_bound must be > 0 or None; got {beta_bound!r}")
        self.beta_bound = beta_bound
        self.state_bound = None if state_bound is None else as_vector("state_bound", state_bound, n)
        if self.state_bound is not None and not (self.state_bound > 0).all():
            raise ValueError(f"state_bound must be positive; got {self.state_bound}")
        self.nz = n + d
        self.H = np.zeros((1, self.nz))
        self.H[0, 0] = 1.0
        Qz = np.zeros((self.nz, self.nz))
        Qz[:n, :n] = self.Q
        Qz[n:, n:] += self.param_noise * np.eye(d)
        self.Qz = Qz
        self.reset()

    def _start(self, N: int) -> tuple[FloatArray, FloatArray]:
        n = self.n
        z0 = np.concatenate([self.x0, self.theta_mean])
        Pz0 = np.zeros((self.nz, self.nz))
        Pz0[:n, :n] = self.P0
        Pz0[n:, n:] = self.theta_cov
        return np.broadcast_to(z0, (N, self.nz)).copy(), np.broadcast_to(
            Pz0, (N, *Pz0.shape)
        ).copy()

    def _advance(
        self, z: FloatArray, Pz: FloatArray, yt: FloatArray, ut: FloatArray, mt: NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Update with ``y[k]`` and predict.

        Returns ``x_hat[k|k]`` (N, n), ``P_z[k|k]`` (N, nz, nz), and ``z``, ``P_z`` next.
        """
        n, m = self.n, self.m
        N = z.shape[0]
        z_post, P_post, _, _ = kalman_update(z, Pz, yt, mt, self.H, self.R)
        if self.radius_max is not None:  # project alpha onto the prior's stable set
            z_post = z_post.copy()
            z_post[:, n : 2 * n] = _stable_alpha(z_post[:, n : 2 * n], self.radius_max)
        if self.beta_bound is not None:
            z_post = z_post.copy()
            np.clip(z_post[:, 2 * n :], -self.beta_bound, self.beta_bound, out=z_post[:, 2 * n :])
        if self.state_bound is not None:
            z_post = z_post.copy()
            np.clip(z_post[:, :n], -self.state_bound, self.state_bound, out=z_post[:, :n])
        x, alpha = z_post[:, :n], z_post[:, n : 2 * n]
        beta = z_post[:, 2 * n :].reshape(N, n, m)
        x_next = np.empty_like(x)
        x_next[:, :-1] = x[:, 1:]
        x_next[:, -1] = np.einsum("ni,ni->n", alpha, x)
        x_next += np.einsum("nij,nj->ni", beta, ut)
        F = np.broadcast_to(np.eye(self.nz), (N, self.nz, self.nz)).copy()
        F[:, :n, :n] = 0.0
        F[:, np.arange(n - 1), np.arange(1, n)] = 1.0
        F[:, n - 1, :n] = alpha
        F[:, n - 1, n : 2 * n] = x
        for i in range(n):  # d x'_i / d beta_ij = u_j
            F[:, i, 2 * n + i * m : 2 * n + (i + 1) * m] = ut
        z_next = np.concatenate([x_next, z_post[:, n:]], axis=1)
        P_next = F @ P_post @ np.swapaxes(F, 1, 2) + self.Qz
        return x, P_post, z_next, 0.5 * (P_next + np.swapaxes(P_next, 1, 2))

    def reset(self) -> None:
        """Back to the prior of ``(x[0], alpha, beta)``."""
        self._z, self._Pz = self._start(1)

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Update with ``y[k]``, then predict; return ``x_hat[k|k]``, (n,)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, 1, self.m)
        x, _, self._z, self._Pz = self._advance(
            self._z, self._Pz, y_arr[None], u_arr[None], np.atleast_2d(mask_arr)
        )
        return np.asarray(x[0])

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """``x_hat[k|k]``, (N, T, n), of every row from the prior."""
        return self._run(ys, us, masks, keep=False)[0]

    def _filter_batch_cov(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]`` and the state block of the EKF's ``P_z[k|k]``, (N, T, n, n)."""
        return self._run(ys, us, masks, keep=True)

    def _run(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray, keep: bool
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]`` (N, T, n) and, with ``keep``, ``P_xx[k|k]`` (N, T, n, n; else empty)."""
        N, T, _ = ys.shape
        n = self.n
        z, Pz = self._start(N)
        out = np.empty((N, T, n))
        P = np.empty((N, T if keep else 0, n, n))
        for t in range(T):
            out[:, t], P_post, z, Pz = self._advance(z, Pz, ys[:, t], us[:, t], masks[:, t])
            if keep:
                P[:, t] = P_post[:, :n, :n]
        return out, P

    @property
    def theta_hat(self) -> FloatArray:
        """The current estimate of ``(alpha, vec(beta))`` after the last :meth:`step`."""
        return np.asarray(self._z[0, self.n :])


def _stable_alpha(alpha: FloatArray, radius_max: float) -> FloatArray:
    """``alpha`` (N, n) (last companion row ``alpha_0 .. alpha_(n-1)``) with roots in the radius."""
    N, n = alpha.shape
    A = np.zeros((N, n, n))
    A[:, np.arange(n - 1), np.arange(1, n)] = 1.0
    A[:, -1, :] = alpha
    rho = np.abs(np.linalg.eigvals(A)).max(axis=-1)
    s = np.where(rho > radius_max, radius_max / np.maximum(rho, 1e-300), 1.0)
    # det(lambda I - A) = lambda^n - sum_i alpha_i lambda^i: roots * s <=> alpha_i * s^(n - i)
    return alpha * s[:, None] ** np.arange(n, 0, -1)
