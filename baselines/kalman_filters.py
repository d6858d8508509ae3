"""Kalman filters: time-varying, steady-state and periodic (multirate).

Plant, noise model and gains as in :mod:`baselines.kalman_designs`. Recursion
(step ``k`` first updates with ``y[k]``, then predicts with ``u[k]``)::

    S = C P[k|k-1] C^T + R,   K = P[k|k-1] C^T S^-1
    x_hat[k|k] = x_hat[k|k-1] + K (y[k] - C x_hat[k|k-1])
    P[k|k]     = (I - K C) P[k|k-1] (I - K C)^T + K R K^T       (Joseph form)
    x_hat[k+1|k] = A x_hat[k|k] + B u[k],   P[k+1|k] = A P[k|k] A^T + G Q G^T

with ``x_hat[0|-1] = x0`` (zeros) and ``P[0|-1] = P0`` (identity) by default.

Missing channels. With ``S_k = diag(mask[k])`` only the active rows of ``C`` and
the active block of ``R`` enter the update; only the active block of the
innovation covariance is inverted and the gain columns of inactive channels are
exactly zero. No active channel means no update. The batch filter does the same
in one batched solve, ``S_m = M S M + (I - M)``, ``K = P C^T M S_m^-1 M``, which
equals the active-block formula because ``S_m`` is block diagonal with blocks
``S_aa`` and ``I``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.arrays import freeze
from baselines.kalman_designs import (
    _active_update,
    _noise_model,
    kalman_steady_state,
    periodic_kalman,
)
from baselines.luenberger import GainObserver
from baselines.protocol import Runner, as_episode_batch
from baselines.validation import as_covariance, as_mask, as_matrix, as_sample, as_vector

__all__ = [
    "KalmanFilter",
    "KalmanFilterResult",
    "PeriodicKalmanFilter",
    "SteadyStateKalmanFilter",
    "masked_update",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


#: Entries of a filter's covariance-step cache (see :meth:`KalmanFilter._covariance_step`).
STEP_CACHE_SIZE = 1024


def masked_update(
    P: FloatArray, C: FloatArray, R: FloatArray, mask: BoolArray
) -> tuple[FloatArray, FloatArray]:
    """Kalman measurement updates of a batch, each with its own sampled channels.

    With ``M = diag(mask)``, ``S = C P C^T + R`` and ``S_m = M S M + (I - M)``,
    the gain is ``K = P C^T M S_m^-1 M`` (the update on the sampled channels
    only; unsampled columns exactly zero) and ``P[k|k]`` is the Joseph form
    ``(I - K C) P (I - K C)^T + K R K^T``, symmetrised. No validation: the
    runners call it in their inner loops.

    Parameters
    ----------
    P : ndarray, shape (N, n, n)
        Prior covariances ``P[k|k-1]``.
    C : ndarray, shape (p, n)
    R : ndarray, shape (p, p) or (N, p, p)
        Measurement noise covariance, shared or per row.
    mask : ndarray of bool, shape (N, p)
        Sampled (used) channels of each row.

    Returns
    -------
    K : ndarray, shape (N, n, p)
        Filter-form gains.
    P_post : ndarray, shape (N, n, n)
        Posterior covariances ``P[k|k]``.

    Examples
    --------
    >>> K, P = masked_update(np.eye(2)[None], np.eye(2), np.eye(2), np.array([[True, False]]))
    >>> K[0].tolist(), P[0].tolist()
    ([[0.5, 0.0], [0.0, 0.0]], [[0.5, 0.0], [0.0, 1.0]])
    """
    Mf = mask.astype(np.float64)
    PCt = P @ C.T  # (N, n, p)
    S = C @ PCt + R  # (N, p, p)
    K = PCt @ _masked_inverse(S, Mf)  # P C^T M S_m^-1 M
    # The Joseph form expanded, (I - K C) P (I - K C)^T + K R K^T
    # = P - K (P C^T)^T - (P C^T) K^T + K S K^T: the same for any K, in
    # products whose inner dimension is p.
    KPt = K @ np.swapaxes(PCt, 1, 2)
    P_post = P - KPt - np.swapaxes(KPt, 1, 2) + (K @ S) @ np.swapaxes(K, 1, 2)
    return K, 0.5 * (P_post + np.swapaxes(P_post, 1, 2))


def _masked_inverse(S: FloatArray, Mf: FloatArray) -> FloatArray:
    """``M S_m^-1 M`` with ``S_m = M S M + (I - M)``, ``M = diag(Mf)`` 0/1: (N, p, p).

    The inverse of the sampled block, zero elsewhere. One and two channels
    (the common cases) by the closed-form inverse, elementwise over the batch.
    """
    p = S.shape[-1]
    if p == 1:
        return Mf[:, :, None] / S
    if p == 2:
        m0, m1 = Mf[:, 0], Mf[:, 1]
        a = m0 * S[:, 0, 0] + (1.0 - m0)
        d = m1 * S[:, 1, 1] + (1.0 - m1)
        m01 = m0 * m1
        b = m01 * S[:, 0, 1]
        c = m01 * S[:, 1, 0]
        det = a * d - b * c
        out = np.empty_like(S)
        out[:, 0, 0] = m0 * d / det
        out[:, 0, 1] = -b / det
        out[:, 1, 0] = -c / det
        out[:, 1, 1] = m1 * a / det
        return out
    S_m = Mf[:, :, None] * S * Mf[:, None, :] + np.eye(p) * (1.0 - Mf)[:, None, :]
    return Mf[:, :, None] * np.linalg.inv(S_m) * Mf[:, None, :]


# ----------------------------------------------------------------------------- runners


@dataclass(frozen=True, eq=False)
class KalmanFilterResult:
    """Estimates and covariances of :meth:`KalmanFilter.filter` (``return_covariances=True``).

    Shapes are given for a batch; an unbatched call drops the leading ``N``.
    When every episode shares one mask sequence the covariances are computed
    once and broadcast (read-only views).

    Attributes
    ----------
    x_post : ndarray, shape (N, T, n)
        ``x_hat[k|k]``.
    x_prior : ndarray, shape (N, T, n)
        ``x_hat[k|k-1]``.
    P_post, P_prior : ndarray, shape (N, T, n, n)
        ``P[k|k]`` and ``P[k|k-1]``.
    mse : ndarray, shape (N, T)
        ``trace(P[k|k])``, the MMSE of ``x_hat[k|k]``.
    mse_prior : ndarray, shape (N, T)
        ``trace(P[k|k-1])``.
    """

    x_post: FloatArray
    x_prior: FloatArray
    P_post: FloatArray
    P_prior: FloatArray
    mse: FloatArray
    mse_prior: FloatArray


class KalmanFilter(Runner):
    """Time-varying Kalman filter (Joseph form) with missing-channel masks.

    filterpy vocabulary: :meth:`predict` and :meth:`update` (``update(None)``
    is a missing sample); the protocol of :mod:`baselines.protocol`:
    :meth:`reset`, :meth:`step` returning ``x_hat[k|k]`` and the batch
    :meth:`filter`.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    Q : array_like, shape (q, q)
        Process-noise covariance (PSD), entering as ``G Q G^T``.
    R : array_like, shape (p, p)
        Measurement-noise covariance (positive definite).
    G : array_like, shape (n, q), optional
        Process-noise input (identity by default).
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` (zeros by default).
    P0 : array_like, shape (n, n), optional
        ``P[0|-1]`` (identity by default).

    Attributes
    ----------
    x, P : ndarray
        Current estimate and covariance (prior after :meth:`predict`,
        posterior after :meth:`update`).
    x_prior, P_prior, x_post, P_post : ndarray
        Last prior and posterior (filterpy names).
    K : ndarray, shape (n, p)
        Last filter gain (zero columns on missing channels).

    Examples
    --------
    >>> kf = KalmanFilter([[0.9]], [[0.0]], [[1.0]], [[0.1]], [[1.0]], P0=[[10.0]])
    >>> kf.update([1.0])
    >>> round(float(kf.A[0, 0] * kf.K[0, 0]), 10)  # predictor gain A K
    0.8181818182
    >>> kf.predict()
    >>> round(float(kf.P[0, 0]), 10)
    0.8363636364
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
    ) -> None:
        model = _noise_model(A, C, Q, R, G)
        self.A, self.C, self.G, self.Q, self.R, self.W = (
            model.A,
            model.C,
            model.G,
            model.Q,
            model.R,
            model.W,
        )
        self.n, self.p = self.C.shape[1], self.C.shape[0]
        self.B = as_matrix("B", B, (self.n, None))
        self.m = self.B.shape[1]
        self.x0 = np.zeros(self.n) if x0 is None else as_vector("x0", x0, self.n)
        self.P0 = np.eye(self.n) if P0 is None else as_covariance("P0", P0, self.n)
        freeze(self.B, self.x0, self.P0)
        self._cov_cache: dict[bytes, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._steps: dict[bytes, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._predicts: dict[bytes, FloatArray] = {}
        self._all = np.ones(self.p, dtype=bool)
        self.reset()

    # -- filterpy-style interface
    def reset(self) -> None:
        """Return to ``x_hat[0|-1] = x0``, ``P[0|-1] = P0``."""
        self.x = self.x0.copy()
        self.P = self.P0.copy()
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        self.K = np.zeros((self.n, self.p))
        self.k = 0

    def predict(self, u: ArrayLike | None = None) -> None:
        """Time update: ``x = A x + B u``, ``P = A P A^T + G Q G^T``."""
        u_arr = np.zeros(self.m) if u is None else as_vector("u", u, self.m)
        self.x = self.A @ self.x + self.B @ u_arr
        self.P = self._predict_covariance(self.P).copy()
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()

    def update(self, y: ArrayLike | None, mask: ArrayLike | None = None) -> None:
        """Measurement update with ``y`` on the channels of ``mask``; ``None`` = missing sample."""
        if y is None:
            self.K = np.zeros((self.n, self.p))
        else:
            y_arr, _, mask_arr = as_sample(y, None, mask, self.p, 0)
            self._update(y_arr, mask_arr)
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    def _update(self, y: FloatArray, mask: BoolArray) -> None:
        K, P_post, _ = self._covariance_step(self.P, mask)
        self.K = K.copy()
        self.x = self.x + K @ (y - self.C @ self.x)
        self.P = P_post.copy()

    # -- covariance recursion, cached by value
    def _covariance_step(
        self, P: FloatArray, mask: BoolArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``K``, ``P[k|k]`` and ``P[k+1|k]`` from ``P[k|k-1]`` and the mask (read-only, cached).

        The Riccati recursion depends only on the prior covariance and the
        sampled channels, so its steps are cached by their exact value (the
        bytes of the mask and of ``P``): a hit returns what the recursion
        computed for that very input, bitwise. In floating point the recursion
        of a detectable, stabilisable plant enters an exact cycle (a fixed
        point, or a cycle of a few steps for a periodic schedule) within a few
        hundred steps, after which every step is a lookup.
        """
        key = mask.tobytes() + P.tobytes()
        hit = self._steps.get(key)
        if hit is None:
            K, P_post = _active_update(P, self.C, self.R, mask)
            P_next = self._predict_covariance(P_post)
            freeze(K, P_post)
            if len(self._steps) >= STEP_CACHE_SIZE:
                self._steps.clear()
            hit = self._steps[key] = (K, P_post, P_next)
        return hit

    def _predict_covariance(self, P_post: FloatArray) -> FloatArray:
        """``A P A^T + G Q G^T``, symmetrised (read-only, cached by value like the update)."""
        key = P_post.tobytes()
        P = self._predicts.get(key)
        if P is None:
            P = self.A @ P_post @ self.A.T + self.W
            P = 0.5 * (P + P.T)
            freeze(P)
            if len(self._predicts) >= STEP_CACHE_SIZE:
                self._predicts.clear()
            self._predicts[key] = P
        return P

    # -- protocol
    def step(
        self, y: ArrayLike | None, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Update with ``y[k]``, return ``x_hat[k|k]`` (shape (n,)), then predict with ``u[k]``."""
        if y is None or type(self)._update is not KalmanFilter._update:
            # A missing sample, or a subclass with its own measurement update.
            self.update(y, mask)
            x_post = self.x.copy()
            self.predict(u)
            self.k += 1
            return x_post
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, self.p, self.m)
        K, P_post, P_next = self._covariance_step(self.P, mask_arr)
        x_post = self.x + K @ (y_arr - self.C @ self.x)
        self.x = self.A @ x_post + self.B @ u_arr
        self.K = K.copy()
        self.x_post, self.P_post = x_post.copy(), P_post.copy()
        self.P = P_next.copy()
        self.x_prior, self.P_prior = self.x.copy(), P_next.copy()
        self.k += 1
        return x_post

    def covariance_sequence(self, masks: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Gains and covariances of one mask sequence from ``P0`` (cached, read-only).

        They do not depend on the data, only on which channels are sampled.

        Parameters
        ----------
        masks : array_like of bool, shape (T, p)

        Returns
        -------
        K : ndarray, shape (T, n, p)
            Filter gains (zero columns on unsampled channels).
        P_prior, P_post : ndarray, shape (T, n, n)
            ``P[k|k-1]`` and ``P[k|k]``.
        """
        mask_arr = as_mask("masks", masks, (None, self.p))
        return self._covariance_sequence(np.ascontiguousarray(mask_arr))

    def _covariance_sequence(self, masks: BoolArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Gains (T, n, p), ``P[k|k-1]`` and ``P[k|k]`` (T, n, n) for one mask sequence (cached)."""
        key = masks.tobytes() + masks.shape[0].to_bytes(8, "little")
        hit = self._cov_cache.get(key)
        if hit is not None:
            return hit
        T = masks.shape[0]
        Ks = np.empty((T, self.n, self.p))
        P_pri, P_pos = np.empty((T, self.n, self.n)), np.empty((T, self.n, self.n))
        P = self.P0
        step = self._covariance_step
        for t in range(T):
            P_pri[t] = P
            K, P_post, P = step(P, masks[t])
            Ks[t] = K
            P_pos[t] = P_post
        freeze(Ks, P_pri, P_pos)
        if len(self._cov_cache) >= 8:
            self._cov_cache.pop(next(iter(self._cov_cache)))
        self._cov_cache[key] = (Ks, P_pri, P_pos)
        return Ks, P_pri, P_pos

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[False] = False,
        return_covariances: Literal[False] = False,
    ) -> FloatArray: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[True],
        return_covariances: Literal[False] = False,
    ) -> tuple[FloatArray, FloatArray]: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[False] = False,
        return_covariances: Literal[True],
    ) -> KalmanFilterResult: ...

    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: bool = False,
        return_covariances: bool = False,
    ) -> FloatArray | tuple[FloatArray, FloatArray] | KalmanFilterResult:
        """As :meth:`Runner.filter`, or a :class:`KalmanFilterResult` with the covariances.

        Parameters
        ----------
        ys, us, masks, return_cov
            As in :meth:`Runner.filter` (``return_cov``: ``x_hat[k|k]`` and ``P[k|k]``).
        return_covariances : bool
            Return a :class:`KalmanFilterResult` (estimates, priors and
            covariances, unbatched like the estimates) instead of the estimates.
            Its ``x_post`` and ``P_post`` are what ``return_cov=True`` returns;
            the two cannot be asked for at once.

        Notes
        -----
        When all episodes share the mask sequence (the usual case: one
        schedule), the covariance recursion runs once (and is cached per
        mask sequence) and only the state recursion is batched; otherwise the
        covariances are propagated per episode with a batched masked solve.
        """
        if return_cov and return_covariances:
            raise ValueError(
                "return_cov and return_covariances must not both be True "
                "(the KalmanFilterResult holds P[k|k] as P_post); got both"
            )
        if not return_covariances:
            if return_cov:
                return super().filter(ys, us, masks, return_cov=True)
            return super().filter(ys, us, masks)
        y_arr, u_arr, mask_arr, batched = as_episode_batch(ys, us, masks, self.p, self.m)
        x_post, x_prior, P_pos, P_pri = self._run(y_arr, u_arr, mask_arr, keep=True)
        mse = np.trace(P_pos, axis1=-2, axis2=-1)
        mse_prior = np.trace(P_pri, axis1=-2, axis2=-1)
        if not batched:
            x_post, x_prior, P_pos, P_pri = x_post[0], x_prior[0], P_pos[0], P_pri[0]
            mse, mse_prior = mse[0], mse_prior[0]
        return KalmanFilterResult(
            x_post=x_post,
            x_prior=x_prior,
            P_post=P_pos,
            P_prior=P_pri,
            mse=mse,
            mse_prior=mse_prior,
        )

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """The Kalman recursion from ``(x0, P0)``, vectorised over the batch."""
        return self._run(ys, us, masks, keep=False)[0]

    def _filter_batch_cov(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]`` and the Riccati ``P[k|k]`` of the same recursion."""
        x_post, _, P_pos, _ = self._run(ys, us, masks, keep=True)
        return x_post, P_pos

    def _run(
        self, y_arr: FloatArray, u_arr: FloatArray, mask_arr: BoolArray, keep: bool
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``x_hat[k|k]``, ``x_hat[k|k-1]`` (N, T, n), ``P[k|k]`` and ``P[k|k-1]`` (N, T, n, n).

        With ``keep=False`` the covariances of episodes with their own masks are
        not stored (shape (N, 1, n, n), scratch).
        """
        N, T, _ = y_arr.shape
        x_post = np.empty((N, T, self.n))
        x_prior = np.empty((N, T, self.n))
        x = np.broadcast_to(self.x0, (N, self.n)).copy()
        shared = bool(np.all(mask_arr == mask_arr[:1]))
        if shared:
            Ks, P_pri_seq, P_pos_seq = self._covariance_sequence(np.ascontiguousarray(mask_arr[0]))
            # x_hat[k+1|k] = (A - A K_k C) x_hat[k|k-1] + A K_k y[k] + B u[k]: the
            # transitions and inputs of every step at once, then one small product a step.
            AK = self.A @ Ks  # (T, n, p)
            F_T = np.swapaxes(self.A - AK @ self.C, 1, 2)  # (T, n, n), row-vector form
            drive = np.einsum("ntj,tij->nti", y_arr, AK) + u_arr @ self.B.T  # (N, T, n)
            x_prior[:, 0] = x
            for t in range(T - 1):
                x = x @ F_T[t] + drive[:, t]
                x_prior[:, t + 1] = x
            innovation = y_arr - x_prior @ self.C.T  # (N, T, p)
            x_post[...] = x_prior + np.einsum("tij,ntj->nti", Ks, innovation)
            P_pri = np.broadcast_to(P_pri_seq, (N, T, self.n, self.n))
            P_pos = np.broadcast_to(P_pos_seq, (N, T, self.n, self.n))
        else:
            # Covariances are stored only when asked for (2 x N T n^2 floats).
            shape = (N, T, self.n, self.n) if keep else (N, 1, self.n, self.n)
            P_pri_w, P_pos_w = np.empty(shape), np.empty(shape)
            P = np.broadcast_to(self.P0, (N, self.n, self.n)).copy()
            Bu = u_arr @ self.B.T  # (N, T, n)
            for t in range(T):
                x_prior[:, t] = x
                if keep:
                    P_pri_w[:, t] = P
                K, P_post = masked_update(P, self.C, self.R, mask_arr[:, t])
                innovation = y_arr[:, t] - x @ self.C.T  # K's unsampled columns are zero
                x = x + (K @ innovation[:, :, None])[:, :, 0]
                x_post[:, t] = x
                if keep:
                    P_pos_w[:, t] = P_post
                x = x @ self.A.T + Bu[:, t]
                P = self.A @ P_post @ self.A.T + self.W
                P = 0.5 * (P + np.swapaxes(P, 1, 2))
            P_pri, P_pos = P_pri_w, P_pos_w
        return x_post, x_prior, P_pos, P_pri


class SteadyStateKalmanFilter(GainObserver):
    """Constant-gain (stationary) Kalman filter; design by :func:`kalman_steady_state`.

    Runs ``x_hat[k|k] = x_hat[k|k-1] + K S_k (y[k] - C x_hat[k|k-1])``,
    ``x_hat[k+1|k] = A x_hat[k|k] + B u[k]`` (an unsampled channel gets no
    correction: the optimal time-varying filter for dropouts is
    :class:`KalmanFilter`).

    Parameters
    ----------
    A, B, C, Q, R, G
        As in :class:`KalmanFilter`.
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` (zeros by default).
    P0 : array_like, shape (n, n), optional
        Covariance of ``x[0] - x0``; by default the design's stationary
        ``P[k|k-1]``, from which the reported ``P[k|k]`` is the Riccati
        solution's ``design.P_post`` at every fully sampled step.

    Attributes
    ----------
    design : KalmanDesign
    K, L : ndarray, shape (n, p)
        Filter- and predictor-form gains.

    Notes
    -----
    ``filter(..., return_cov=True)`` reports the exact error covariance of the
    constant gain from ``P0`` (the Lyapunov-type recursion of
    :class:`~baselines.luenberger.GainObserver`): from the stationary ``P0`` it
    is the Riccati ``P``; from another ``P0`` (an episode's prior) it converges to
    it, and with dropouts it is the covariance of the constant gain, larger than
    the time-varying filter's.

    Examples
    --------
    >>> kf = SteadyStateKalmanFilter([[0.9]], [[1.0]], [[1.0]], [[0.1]], [[1.0]])
    >>> round(float(kf.L[0, 0]), 10)
    0.1937928056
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
    ) -> None:
        self.design = kalman_steady_state(A, C, Q, R, G)
        P_start = self.design.P_prior if P0 is None else P0
        super().__init__(A, B, C, self.design.K, x0, form="filter", Q=Q, R=R, G=G, P0=P_start)
        self.K = self.design.K
        self.L = self.design.L


class PeriodicKalmanFilter(GainObserver):
    """Periodic-gain (multirate) Kalman filter; design by :func:`periodic_kalman`.

    Step ``k`` uses the phase ``j = (phase + k) mod M`` gain ``K_j`` (and the
    runtime mask, which zeroes the columns of unsampled channels).

    Parameters
    ----------
    A, B, C, Q, R, G
        As in :class:`KalmanFilter`.
    masks : array_like of bool, shape (M, p)
        The periodic schedule (see :func:`periodic_kalman`).
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` (zeros by default).
    phase : int
        Phase of step 0 (default 0).
    tol, max_iter
        Passed to :func:`periodic_kalman`.
    P0 : array_like, shape (n, n), optional
        Covariance of ``x[0] - x0``; by default the design's periodic
        ``P[k|k-1]`` at the phase of step 0, from which the reported ``P[k|k]``
        is the periodic Riccati solution ``design.P_post`` on the design schedule.

    Attributes
    ----------
    design : PeriodicKalmanDesign

    Notes
    -----
    ``filter(..., return_cov=True)`` reports the exact error covariance of the
    periodic gains from ``P0`` with the masks used (the recursion of
    :class:`~baselines.luenberger.GainObserver`), as for
    :class:`SteadyStateKalmanFilter`.

    Examples
    --------
    >>> kf = PeriodicKalmanFilter([[0.9]], [[1.0]], [[1.0]], [[0.1]], [[1.0]], [[True], [False]])
    >>> kf.period, kf.form
    (2, 'filter')
    """

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        Q: ArrayLike,
        R: ArrayLike,
        masks: ArrayLike,
        G: ArrayLike | None = None,
        x0: ArrayLike | None = None,
        phase: int = 0,
        tol: float = 1e-12,
        max_iter: int = 10_000,
        P0: ArrayLike | None = None,
    ) -> None:
        self.design = periodic_kalman(A, C, Q, R, masks, G, tol=tol, max_iter=max_iter)
        start = int(phase) % self.design.K.shape[0] if isinstance(phase, (int, np.integer)) else 0
        P_start = self.design.P_prior[start] if P0 is None else P0
        super().__init__(
            A,
            B,
            C,
            self.design.K,
            x0,
            phase=phase,
            form="filter",
            Q=Q,
            R=R,
            G=G,
            P0=P_start,
        )
