"""Kalman filters with one model per row, run in lockstep (batched numpy).

The building block of everything that needs many *different* linear-Gaussian
models at once: the clairvoyant filter of a batch of episodes whose plants
differ (one model per episode), a bank of filters over a parameter grid
(:class:`FilterBank`, behind :mod:`baselines.mmae` and :mod:`baselines.bayes`),
or a filter whose noise levels adapt per episode (:mod:`baselines.adaptive`).
Conventions are those of :mod:`baselines.kalman_filters` (update with ``y[k]``,
then predict with ``u[k]``; Joseph form; unsampled channels drop out of the
update through ``S_m = M S M + (I - M)``), with every model array carrying
leading batch axes that broadcast against the state's::

    S = C P C^T + R,   K = P C^T M S_m^-1 M
    x_post = x + K (y - C x),   P_post = (I - K C) P (I - K C)^T + K R K^T
    x_next = A x_post + B u,    P_next = A P_post A^T + Q

with ``Q`` the process-noise covariance as it enters the state (``G Q_w G^T``
for a noise ``w`` of covariance ``Q_w`` through ``G``) and ``R`` the
measurement-noise covariance (``D R_v D^T``). The innovation log-likelihood
``log N(e_a; 0, S_aa)`` of the sampled channels ``a`` is returned by
:func:`kalman_update` (0 when nothing is sampled): a bank of filters weighs its
models with it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from baselines.errors import DimensionError
from baselines.protocol import Runner, as_episode_batch
from baselines.validation import as_covariance, as_sample, as_vector

__all__ = [
    "BankResult",
    "FilterBank",
    "LinearModels",
    "Mixture",
    "bank_filter",
    "kalman_predict",
    "kalman_update",
    "log_prior_weights",
    "mixture_covariance",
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
    Q : ndarray, shape (L, n, n)
        Process-noise covariance as it enters the state, ``G Q_w G^T``.
    R : ndarray, shape (L, p, p)
        Measurement-noise covariance, ``D R_v D^T`` (positive definite).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    Q: FloatArray
    R: FloatArray

    def __post_init__(self) -> None:
        L, n = self.A.shape[0], self.A.shape[-1]
        p, m = self.C.shape[-2], self.B.shape[-1]
        expected = {
            "A": (L, n, n),
            "B": (L, n, m),
            "C": (L, p, n),
            "Q": (L, n, n),
            "R": (L, p, p),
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
        return LinearModels(self.A[rows], self.B[rows], self.C[rows], self.Q[rows], self.R[rows])


def kalman_update(
    x: FloatArray,
    P: FloatArray,
    y: FloatArray,
    mask: BoolArray,
    C: FloatArray,
    R: FloatArray,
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
    R : ndarray, shape (..., p, p)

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
    S = C @ PCt + R
    S_m = Mf[..., :, None] * S * Mf[..., None, :] + np.eye(p) * (1.0 - Mf)[..., None, :]
    e = (y - (C @ x[..., None])[..., 0]) * Mf
    Kt = np.linalg.solve(S_m, Mf[..., :, None] * _t(PCt))  # (..., p, n)
    K = _t(Kt * Mf[..., :, None])
    x_post = x + (K @ e[..., None])[..., 0]
    IKC = np.eye(n) - K @ C
    P_post = IKC @ P @ _t(IKC) + K @ R @ _t(K)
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
    Q: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Time update ``x = A x_post + B u``, ``P = A P_post A^T + Q`` (leading axes broadcast)."""
    x = (A @ x_post[..., None])[..., 0] + (B @ u[..., None])[..., 0]
    P = A @ P_post @ _t(A) + Q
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
    P_post : ndarray, shape (N, T, n, n), or None
        ``P[k|k]`` (only with ``covariances=True``).
    """

    x_post: FloatArray
    mse: FloatArray
    K: FloatArray
    P_post: FloatArray | None = None


def bank_filter(
    models: LinearModels,
    x0: FloatArray,
    P0: FloatArray,
    ys: FloatArray,
    us: FloatArray,
    masks: BoolArray,
    *,
    covariances: bool = False,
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
    covariances : bool
        Keep every ``P[k|k]`` (``BankResult.P_post``).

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
    P_all = np.empty((N, T, n, n)) if covariances else None
    x = np.broadcast_to(x0, (N, n)).copy()
    P = np.broadcast_to(P0, (N, n, n)).copy()
    for t in range(T):
        xp, Pp, K, _ = kalman_update(x, P, ys[:, t], masks[:, t], models.C, models.R)
        x_post[:, t], K_all[:, t] = xp, K
        mse[:, t] = np.trace(Pp, axis1=-2, axis2=-1)
        if P_all is not None:
            P_all[:, t] = Pp
        x, P = kalman_predict(xp, Pp, us[:, t], models.A, models.B, models.Q)
    return BankResult(x_post=x_post, mse=mse, K=K_all, P_post=P_all)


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


@dataclass(frozen=True, eq=False)
class Mixture:
    """The Gaussian mixture of a :class:`FilterBank` after the update with ``y[k]``.

    Attributes
    ----------
    weights : ndarray, shape (N, M)
        The model weights ``w_j[k]`` of every row (each row sums to 1).
    x : ndarray, shape (N, M, n)
        The models' ``x_j[k|k]``.
    P : ndarray, shape (M, n, n) or (N, M, n, n)
        The models' ``P_j[k|k]``: one per model when the rows share their masks.
    """

    weights: FloatArray
    x: FloatArray
    P: FloatArray


def mixture_covariance(mixture: Mixture, x_hat: FloatArray) -> FloatArray:
    """``sum_j w_j (P_j + (x_j - x_hat)(x_j - x_hat)^T)``: the second moment about ``x_hat``.

    Parameters
    ----------
    mixture : Mixture
    x_hat : ndarray, shape (N, n)

    Returns
    -------
    ndarray, shape (N, n, n)
        With ``x_hat`` the mixture's mean, its covariance; about any other
        ``x_hat`` it adds ``(mean - x_hat)(mean - x_hat)^T``, so its trace is the
        expected squared error of ``x_hat`` under the mixture.
    """
    w, x, P = mixture.weights, mixture.x, mixture.P
    d = x - x_hat[:, None, :]
    within = np.einsum("nm,mij->nij" if P.ndim == 3 else "nm,nmij->nij", w, P)
    out = within + np.einsum("nm,nmi,nmj->nij", w, d, d)
    return 0.5 * (out + _t(out))


class FilterBank(Runner):
    """``M`` Kalman filters over candidate models with Bayesian model weights.

    The recursion of :class:`baselines.mmae.MultipleModelFilter` and
    :class:`baselines.bayes.PosteriorMeanFilter`: every model ``j`` runs its
    Kalman filter (:func:`kalman_update`, :func:`kalman_predict`) and its weight
    follows Bayes' rule on the innovation likelihood::

        log w_j[k] = log w_j[k-1] + log N(e_j[k]; 0, S_j[k])   (normalised)

    A subclass sets what the weights become before they are carried on
    (:meth:`_reweigh`) and how the mixture is turned into ``x_hat[k|k]``
    (:meth:`estimate`). ``P[k|k]`` is the mixture's second moment about that
    estimate (:func:`mixture_covariance`).

    Parameters
    ----------
    models : LinearModels
        The ``M`` candidate models, ``M >= 1``.
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` of every filter (zeros by default).
    P0 : array_like, shape (n, n), optional
        ``P[0|-1]`` of every filter (identity by default).
    prior_weights : array_like, shape (M,), optional
        Initial weights (uniform by default), positive, normalised here.

    Attributes
    ----------
    weights : ndarray, shape (M,)
        Model weights after the last :meth:`step`.
    """

    form = "filter"
    has_covariance = True

    def __init__(
        self,
        models: LinearModels,
        x0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        *,
        prior_weights: ArrayLike | None = None,
    ) -> None:
        if not isinstance(models, LinearModels):
            raise TypeError(f"models must be a baselines.bank.LinearModels; got {models!r}")
        if models.size < 1:
            raise ValueError(f"models must hold at least one model; got {models.size}")
        self.models = models
        self.M, self.n, self.p, self.m = models.size, models.n, models.p, models.m
        self.x0 = np.zeros(self.n) if x0 is None else as_vector("x0", x0, self.n)
        self.P0 = np.eye(self.n) if P0 is None else as_covariance("P0", P0, self.n)
        self.log_w0 = log_prior_weights(prior_weights, self.M)
        self.reset()

    # -- what a subclass refines
    def _reweigh(self, log_w: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The weights of the mixture (N, M) and the log-weights carried to the next step.

        ``log_w`` is the normalised log posterior of the step; the exact bank keeps it.
        """
        return np.exp(log_w), log_w

    def estimate(self, mixture: Mixture) -> FloatArray:
        """``x_hat[k|k]`` (N, n) of a step's mixture: here its mean ``sum_j w_j x_j``."""
        return np.einsum("nm,nmi->ni", mixture.weights, mixture.x)

    # -- the recursion (rows: episodes; models on the second axis)
    def _start(self, N: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        x = np.broadcast_to(self.x0, (N, self.M, self.n)).copy()
        P = np.broadcast_to(self.P0, (self.M, self.n, self.n)).copy()
        return x, P, np.broadcast_to(self.log_w0, (N, self.M)).copy()

    def _advance(
        self,
        x: FloatArray,
        P: FloatArray,
        log_w: FloatArray,
        y: FloatArray,
        u: FloatArray,
        mask: BoolArray,
    ) -> tuple[Mixture, FloatArray, FloatArray, FloatArray]:
        """One step of every row; ``mask`` is (p,) when the rows share it, else (N, p)."""
        mod = self.models
        mk = mask if mask.ndim == 1 else mask[:, None, :]
        if mask.ndim > 1 and P.ndim == 3:
            P = np.broadcast_to(P, (x.shape[0], *P.shape)).copy()
        x_post, P_post, _, loglik = kalman_update(x, P, y[:, None, :], mk, mod.C, mod.R)
        log_w = log_w + np.broadcast_to(loglik, log_w.shape)
        log_w = log_w - logsumexp(log_w, axis=1, keepdims=True)
        w, log_w = self._reweigh(log_w)
        x, P = kalman_predict(x_post, P_post, u[:, None, :], mod.A, mod.B, mod.Q)
        return Mixture(w, x_post, P_post), x, P, log_w

    def _mixtures(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> Iterator[Mixture]:
        N, T, _ = ys.shape
        shared = bool(np.all(masks == masks[:1]))
        x, P, log_w = self._start(N)
        for t in range(T):
            mask_t = masks[0, t] if shared else masks[:, t]
            mixture, x, P, log_w = self._advance(x, P, log_w, ys[:, t], us[:, t], mask_t)
            yield mixture

    def mixtures(
        self, ys: ArrayLike, us: ArrayLike | None = None, masks: ArrayLike | None = None
    ) -> Iterator[Mixture]:
        """The bank's mixture after each step ``k = 0 .. T-1`` of a batch ``(N, T, p)``.

        Episodes of shape ``(T, p)`` count as a batch of one. Every view of the
        bank (:meth:`estimate` under several losses, :func:`mixture_covariance`)
        can be taken from one pass.
        """
        y_arr, u_arr, mask_arr, _ = as_episode_batch(ys, us, masks, self.p, self.m)
        return self._mixtures(y_arr, u_arr, mask_arr)

    # -- protocol
    def reset(self) -> None:
        """Back to ``x_hat[0|-1] = x0``, ``P[0|-1] = P0`` and the prior weights."""
        self._x, self._P, self._log_w = self._start(1)
        self.weights = np.exp(self._log_w[0])

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Update every filter and the weights with ``y[k]``; return ``x_hat[k|k]``, (n,)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, self.p, self.m)
        mixture, self._x, self._P, self._log_w = self._advance(
            self._x, self._P, self._log_w, y_arr[None], u_arr[None], mask_arr
        )
        self.weights = mixture.weights[0]
        return np.asarray(self.estimate(mixture)[0])

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[False] = False,
        return_weights: Literal[False] = False,
    ) -> FloatArray: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[True],
        return_weights: Literal[False] = False,
    ) -> tuple[FloatArray, FloatArray]: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[False] = False,
        return_weights: Literal[True],
    ) -> tuple[FloatArray, FloatArray]: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[True],
        return_weights: Literal[True],
    ) -> tuple[FloatArray, FloatArray, FloatArray]: ...

    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: bool = False,
        return_weights: bool = False,
    ) -> FloatArray | tuple[FloatArray, FloatArray] | tuple[FloatArray, FloatArray, FloatArray]:
        """As :meth:`Runner.filter`, with the mixture covariance and the weights on request.

        Parameters
        ----------
        ys, us, masks
            As in :meth:`Runner.filter`.
        return_cov : bool
            Also return ``P[k|k]``, shape ``(T, n, n)`` or ``(N, T, n, n)``: the
            mixture's second moment about ``x_hat[k|k]`` (:func:`mixture_covariance`).
        return_weights : bool
            Also return the model weights after each step, shape ``(T, M)`` or
            ``(N, T, M)``.

        Returns
        -------
        x_hats, then ``P`` if ``return_cov``, then the weights if ``return_weights``.
        """
        y_arr, u_arr, mask_arr, batched = as_episode_batch(ys, us, masks, self.p, self.m)
        out = self._run(y_arr, u_arr, mask_arr, return_cov, return_weights)
        parts = [out[0], *(a for a, keep in zip(out[1:], (return_cov, return_weights)) if keep)]
        if not batched:
            parts = [a[0] for a in parts]
        return parts[0] if len(parts) == 1 else tuple(parts)  # type: ignore[return-value]

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """The bank recursion from ``x0``, ``P0`` and the prior weights, over the batch."""
        return self._run(ys, us, masks, False, False)[0]

    def _filter_batch_cov(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        x_hats, P, _ = self._run(ys, us, masks, True, False)
        return x_hats, P

    def _run(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray, cov: bool, weights: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``x_hat[k|k]`` (N, T, n), ``P[k|k]`` (N, T, n, n) and the weights (N, T, M).

        What is not asked for has a time axis of length 0.
        """
        N, T, _ = ys.shape
        x_hats = np.empty((N, T, self.n))
        P_out = np.empty((N, T if cov else 0, self.n, self.n))
        w_out = np.empty((N, T if weights else 0, self.M))
        for t, mixture in enumerate(self._mixtures(ys, us, masks)):
            x_hats[:, t] = self.estimate(mixture)
            if cov:
                P_out[:, t] = mixture_covariance(mixture, x_hats[:, t])
            if weights:
                w_out[:, t] = mixture.weights
        return x_hats, P_out, w_out
