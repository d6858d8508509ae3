"""Kalman filters with one model per row, run in lockstep (batched numpy).

The building block of everything that needs many *different* linear-Gaussian
models at once: the clairvoyant filter of a batch of episodes whose plants
differ (one model per episode), a bank of filters over a parameter grid
(:mod:`baselines.mmae`), or a filter whose noise levels adapt per episode
(:mod:`baselines.adaptive`). Conventions are those of :mod:`baselines.kalman_filters`
(update with ``y[k]``, then predict with ``u[k]``; Joseph form; unsampled
channels drop out of the update through ``S_m = M S M + (I - M)``), with
every model array carrying leading batch axes that broadcast against the
state's::

    S = C P C^T + V,   K = P C^T M S_m^-1 M
    x_post = x + K (y - C x),   P_post = (I - K C) P (I - K C)^T + K V K^T
    x_next = A x_post + B u,    P_next = A P_post A^T + W

with ``W = G Q G^T`` and ``V = D R D^T``. The innovation log-likelihood
``log N(e_a; 0, S_aa)`` of the sampled channels ``a`` is returned by
:func:`kalman_update` (0 when nothing is sampled): a multiple-model filter
weighs its models with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError
from baselines.validation import as_vector

__all__ = [
    "BankResult",
    "LinearModels",
    "bank_filter",
    "kalman_predict",
    "kalman_update",
    "log_prior_weights",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_LOG_2PI = float(np.log(2.0 * np.pi))


def _t(M: FloatArray) -> FloatArray:
    return np.swapaxes(M, -1, -2)


@dataclass(frozen=True, eq=False)
class LinearModels:
    """A batch of linear-Gaussian models ``x' = A x + B u + w``, ``y = C x + v``.

    Attributes
    ----------
    A : ndarray, shape (L, n, n)
    B : ndarray, shape (L, n, m)
    C : ndarray, shape (L, p, n)
    W : ndarray, shape (L, n, n)
        Process-noise covariance as it enters the state, ``G Q G^T``.
    V : ndarray, shape (L, p, p)
        Measurement-noise covariance, ``D R D^T`` (positive definite).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    W: FloatArray
    V: FloatArray

    def __post_init__(self) -> None:
        L, n = self.A.shape[0], self.A.shape[-1]
        p, m = self.C.shape[-2], self.B.shape[-1]
        expected = {
            "A": (L, n, n),
            "B": (L, n, m),
            "C": (L, p, n),
            "W": (L, n, n),
            "V": (L, p, p),
        }
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise DimensionError(f"{name} must have shape {shape}; got shape {got}")

    @property
    def size(self) -> int:
        """Number of models ``L``."""
        return int(self.A.shape[0])

    @property
    def n(self) -> int:
        return int(self.A.shape[-1])

    @property
    def p(self) -> int:
        return int(self.C.shape[-2])

    @property
    def m(self) -> int:
        return int(self.B.shape[-1])

    def take(self, rows: NDArray[np.int64]) -> LinearModels:
        """The models of ``rows`` (a new batch)."""
        return LinearModels(self.A[rows], self.B[rows], self.C[rows], self.W[rows], self.V[rows])


def kalman_update(
    x: FloatArray,
    P: FloatArray,
    y: FloatArray,
    mask: BoolArray,
    C: FloatArray,
    V: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Masked measurement update of a batch of filters (leading axes broadcast).

    Parameters
    ----------
    x : ndarray, shape (..., n)
        Prior estimates ``x_hat[k|k-1]``.
    P : ndarray, shape (..., n, n)
        Prior covariances.
    y : ndarray, shape (..., p)
        Measurements (values on unsampled channels are ignored).
    mask : ndarray of bool, shape (..., p)
    C : ndarray, shape (..., p, n)
    V : ndarray, shape (..., p, p)

    Returns
    -------
    x_post : ndarray, shape (..., n)
    P_post : ndarray, shape (..., n, n)
    K : ndarray, shape (..., n, p)
        Filter gains, zero columns on unsampled channels.
    loglik : ndarray, shape (...)
        ``log N(e_a; 0, S_aa)`` of the sampled channels (0 when none is).
    """
    n, p = P.shape[-1], C.shape[-2]
    Mf = mask.astype(np.float64)
    PCt = P @ _t(C)  # (..., n, p)
    S = C @ PCt + V
    S_m = Mf[..., :, None] * S * Mf[..., None, :] + np.eye(p) * (1.0 - Mf)[..., None, :]
    e = (y - (C @ x[..., None])[..., 0]) * Mf
    Kt = np.linalg.solve(S_m, Mf[..., :, None] * _t(PCt))  # (..., p, n)
    K = _t(Kt * Mf[..., :, None])
    x_post = x + (K @ e[..., None])[..., 0]
    IKC = np.eye(n) - K @ C
    P_post = IKC @ P @ _t(IKC) + K @ V @ _t(K)
    P_post = 0.5 * (P_post + _t(P_post))
    _, logdet = np.linalg.slogdet(S_m)
    quad = np.sum(e * np.linalg.solve(S_m, e[..., None])[..., 0], axis=-1)
    loglik = -0.5 * (quad + logdet + Mf.sum(axis=-1) * _LOG_2PI)
    return x_post, P_post, K, loglik


def kalman_predict(
    x_post: FloatArray,
    P_post: FloatArray,
    u: FloatArray,
    A: FloatArray,
    B: FloatArray,
    W: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Time update ``x = A x_post + B u``, ``P = A P_post A^T + W`` (leading axes broadcast)."""
    x = (A @ x_post[..., None])[..., 0] + (B @ u[..., None])[..., 0]
    P = A @ P_post @ _t(A) + W
    return x, 0.5 * (P + _t(P))


@dataclass(frozen=True, eq=False)
class BankResult:
    """What :func:`bank_filter` returns (leading axes: the rows).

    Attributes
    ----------
    x_post : ndarray, shape (N, T, n)
        ``x_hat[k|k]``.
    mse : ndarray, shape (N, T)
        ``trace(P[k|k])``: the filter's own error variance (the MMSE when the
        model is the true one).
    K : ndarray, shape (N, T, n, p)
        Filter gains.
    """

    x_post: FloatArray
    mse: FloatArray
    K: FloatArray


def bank_filter(
    models: LinearModels,
    x0: FloatArray,
    P0: FloatArray,
    ys: FloatArray,
    us: FloatArray,
    masks: BoolArray,
) -> BankResult:
    """Time-varying Kalman filter of row ``i``'s data with row ``i``'s model, all rows at once.

    The batched Riccati recursion: the covariances of every row are propagated
    together (one batched solve per step), so ``N`` episodes with ``N``
    different plants cost ``T`` numpy steps, not ``N T``.

    Parameters
    ----------
    models : LinearModels
        ``N`` models, one per row.
    x0 : ndarray, shape (n,) or (N, n)
        ``x_hat[0|-1]``.
    P0 : ndarray, shape (n, n) or (N, n, n)
        ``P[0|-1]``.
    ys : ndarray, shape (N, T, p)
    us : ndarray, shape (N, T, m)
    masks : ndarray of bool, shape (N, T, p)

    Returns
    -------
    BankResult

    Examples
    --------
    >>> import numpy as np
    >>> one = LinearModels(*(np.array([[[v]]]) for v in (0.9, 0.0, 1.0, 0.1, 1.0)))
    >>> r = bank_filter(one, np.zeros(1), np.eye(1), np.ones((1, 2, 1)), np.zeros((1, 2, 1)),
    ...                 np.ones((1, 2, 1), bool))
    >>> round(float(r.mse[0, 0]), 6)  # P0 R / (P0 + R)
    0.5
    """
    N, T, p = ys.shape
    n = models.n
    if models.size != N:
        raise DimensionError(f"models must hold one model per row ({N}); got {models.size}")
    x_post = np.empty((N, T, n))
    mse = np.empty((N, T))
    K_all = np.empty((N, T, n, p))
    x = np.broadcast_to(x0, (N, n)).copy()
    P = np.broadcast_to(P0, (N, n, n)).copy()
    for t in range(T):
        xp, Pp, K, _ = kalman_update(x, P, ys[:, t], masks[:, t], models.C, models.V)
        x_post[:, t], K_all[:, t] = xp, K
        mse[:, t] = np.trace(Pp, axis1=-2, axis2=-1)
        x, P = kalman_predict(xp, Pp, us[:, t], models.A, models.B, models.W)
    return BankResult(x_post=x_post, mse=mse, K=K_all)


def log_prior_weights(prior_weights: ArrayLike | None, M: int) -> FloatArray:
    """The log of a bank's prior model weights, shape (M,), normalised to sum 1.

    ``None`` gives equal weights; otherwise the weights must be positive.
    """
    if prior_weights is None:
        w0 = np.full(M, 1.0 / M)
    else:
        w0 = as_vector("prior_weights", prior_weights, M)
        if not (w0 > 0).all():
            raise ValueError(f"prior_weights must be positive; got {w0}")
        w0 = w0 / w0.sum()
    return np.log(w0)
