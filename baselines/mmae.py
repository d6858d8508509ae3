"""Multiple-model adaptive estimation (MMAE): a bank of Kalman filters with Bayesian weights.

For a plant known only up to a parameter ``theta`` with a prior, run one
time-varying Kalman filter per grid point ``theta_j`` (j = 1..M) and weigh
them by their innovation likelihoods (Magill 1965; Lainiotis 1976)::

    w_j[k] ∝ w_j[k-1] N(e_j[k]; 0, S_j[k])        (Bayes)
    w_j[k] <- (1 - eps) w_j[k] + eps / M            (switching / weight floor)
    x_hat[k|k] = sum_j w_j[k] x_hat_j[k|k]

The second line is the weight propagation of a Markov chain that leaves its
model with probability ``eps`` (the weight recursion of an IMM without the
state mixing): no weight falls below ``eps / M``, so the bank cannot lock onto
a wrong model, and with ``eps = 0`` it is the exact posterior-weighted MMAE,
which for a prior concentrated on the grid is the Bayes-optimal estimator.
"""

from __future__ import annotations

from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from baselines.bank import LinearModels, kalman_predict, kalman_update, log_prior_weights
from baselines.protocol import Runner, as_episode_batch
from baselines.validation import as_covariance, as_probability, as_sample, as_vector

__all__ = ["MultipleModelFilter"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class MultipleModelFilter(Runner):
    """A bank of ``M`` Kalman filters with Bayesian model weights (MMAE).

    Parameters
    ----------
    models : LinearModels
        The ``M`` candidate models (a grid over the unknowns), ``M >= 1``.
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` of every filter (zeros by default).
    P0 : array_like, shape (n, n), optional
        ``P[0|-1]`` of every filter (identity by default).
    switch_probability : float
        ``eps`` in [0, 1): probability of leaving a model per step; the
        weight floor is ``eps / M``.
    prior_weights : array_like, shape (M,), optional
        Initial weights (uniform by default), positive, normalised here.

    Attributes
    ----------
    weights : ndarray, shape (M,)
        Model weights after the last :meth:`step`.

    Examples
    --------
    >>> import numpy as np
    >>> from baselines.bank import LinearModels
    >>> models = LinearModels(*(np.array([[[a]], [[b]]]) for a, b in
    ...                         [(0.9, 0.5), (1.0, 1.0), (1.0, 1.0), (0.1, 0.1), (1.0, 1.0)]))
    >>> f = MultipleModelFilter(models, switch_probability=0.0)
    >>> f.filter(np.ones((4, 1))).shape
    (4, 1)
    """

    form = "filter"

    def __init__(
        self,
        models: LinearModels,
        x0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        *,
        switch_probability: float = 1e-3,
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
        self.switch_probability = as_probability("switch_probability", switch_probability)
        self.log_w0 = log_prior_weights(prior_weights, self.M)
        self.reset()

    # -- batched state machine (rows: episodes; models on the second axis)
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
        mask: NDArray[np.bool_],
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One step for every row; ``mask`` is (p,) when all rows share it, else (N, p)."""
        mod = self.models
        mk = mask if mask.ndim == 1 else mask[:, None, :]
        if mask.ndim > 1 and P.ndim == 3:
            P = np.broadcast_to(P, (x.shape[0], *P.shape)).copy()
        x_post, P_post, _, loglik = kalman_update(x, P, y[:, None, :], mk, mod.C, mod.V)
        log_w = log_w + np.broadcast_to(loglik, log_w.shape)
        log_w = log_w - logsumexp(log_w, axis=1, keepdims=True)
        eps = self.switch_probability
        w = np.exp(log_w)
        if eps > 0:
            w = (1.0 - eps) * w + eps / self.M
            log_w = np.log(w)
        x_hat = np.einsum("nm,nmi->ni", w, x_post)
        x, P = kalman_predict(x_post, P_post, u[:, None, :], mod.A, mod.B, mod.W)
        return x_hat, x, P, log_w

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
        x_hat, self._x, self._P, self._log_w = self._advance(
            self._x, self._P, self._log_w, y_arr[None], u_arr[None], mask_arr
        )
        self.weights = np.exp(self._log_w[0])
        return np.asarray(x_hat[0])

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_weights: Literal[False] = False,
        return_cov: Literal[False] = False,
    ) -> FloatArray: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_weights: Literal[True],
        return_cov: Literal[False] = False,
    ) -> tuple[FloatArray, FloatArray]: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_weights: Literal[False] = False,
        return_cov: Literal[True],
    ) -> tuple[FloatArray, FloatArray]: ...

    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_weights: bool = False,
        return_cov: bool = False,
    ) -> FloatArray | tuple[FloatArray, FloatArray]:
        """As :meth:`Runner.filter`, or with the model weights too.

        Parameters
        ----------
        ys, us, masks
            As in :meth:`Runner.filter`.
        return_weights : bool
            Also return the weights after each step, shape ``(T, M)`` or
            ``(N, T, M)``.
        """
        if return_cov:
            return super().filter(ys, us, masks, return_cov=True)
        if not return_weights:
            return super().filter(ys, us, masks)
        y_arr, u_arr, mask_arr, batched = as_episode_batch(ys, us, masks, self.p, self.m)
        x_hats, weights = self._run(y_arr, u_arr, mask_arr, keep_weights=True)
        return (x_hats, weights) if batched else (x_hats[0], weights[0])

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """The bank recursion from ``x0``, ``P0`` and the prior weights, over the batch."""
        return self._run(ys, us, masks, keep_weights=False)[0]

    def _run(
        self, y_arr: FloatArray, u_arr: FloatArray, mask_arr: BoolArray, keep_weights: bool
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]`` (N, T, n) and the weights (N, T, M; (N, 0, M) unless kept)."""
        N, T, _ = y_arr.shape
        shared = bool(np.all(mask_arr == mask_arr[:1]))
        x, P, log_w = self._start(N)
        out = np.empty((N, T, self.n))
        weights = np.empty((N, T if keep_weights else 0, self.M))
        for t in range(T):
            mask_t = mask_arr[0, t] if shared else mask_arr[:, t]
            out[:, t], x, P, log_w = self._advance(x, P, log_w, y_arr[:, t], u_arr[:, t], mask_t)
            if keep_weights:
                weights[:, t] = np.exp(log_w)
        return out, weights
