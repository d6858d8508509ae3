"""The posterior-mean estimator of a plant known up to ``theta`` on a finite set of models.

When ``theta`` takes one of ``M`` values ``theta_j`` with prior weights
``pi_j``, the conditional law of the state given the data is a Gaussian
mixture, one component per model (each component is model ``j``'s Kalman
filter), with the exact Bayesian weights::

    log w_j[k] = log pi_j + sum_{i <= k} log N(e_j[i]; 0, S_j[i])  (normalised)
    x_hat[k|k] = sum_j w_j[k] x_j[k|k]                               (posterior mean)
    Cov[k|k]   = sum_j w_j[k] (P_j[k|k] + (x_j - x_hat)(x_j - x_hat)^T)

``x_hat`` is then the minimum-mean-square-error (Bayes) estimator and
``trace Cov[k|k]`` its own conditional error variance: on data drawn from the
mixture, ``E ||x[k] - x_hat[k|k]||^2 = E trace Cov[k|k]``. For a continuous
prior (a box) the sums are a quadrature of the posterior integral over
``theta``: with the midpoint grid of :func:`obsgym.uncertain.grid_points` and
equal weights per cell it converges to the Bayes estimator of the box prior
as the grid is refined (:mod:`obsgym.bayes_bound`).

This is :class:`baselines.mmae.MultipleModelFilter` without its switching
floor (``eps = 0``), plus the mixture covariance.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import logsumexp

from baselines.bank import LinearModels, kalman_predict, kalman_update, log_prior_weights
from baselines.protocol import as_episode_batch
from baselines.validation import as_covariance, as_sample, as_vector

__all__ = ["PosteriorMeanFilter"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class PosteriorMeanFilter:
    """Exact posterior mean (and variance) of the state over ``M`` candidate models.

    Parameters
    ----------
    models : LinearModels
        The ``M`` models the unknowns can take, ``M >= 1``.
    x0 : array_like, shape (n,), optional
        ``x_hat[0|-1]`` of every model (zeros by default).
    P0 : array_like, shape (n, n), optional
        ``P[0|-1]`` of every model (identity by default).
    prior_weights : array_like, shape (M,), optional
        Prior probabilities of the models (uniform by default), positive,
        normalised here.

    Attributes
    ----------
    weights : ndarray, shape (M,)
        Posterior model probabilities after the last :meth:`step`.

    Examples
    --------
    >>> import numpy as np
    >>> models = LinearModels(*(np.array([[[a]], [[b]]]) for a, b in
    ...                         [(0.9, 0.5), (1.0, 1.0), (1.0, 1.0), (0.1, 0.1), (1.0, 1.0)]))
    >>> f = PosteriorMeanFilter(models)
    >>> x_hat, var = f.filter(np.ones((4, 1)), return_variance=True)
    >>> x_hat.shape, var.shape
    ((4, 1), (4,))
    """

    form = "filter"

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
        variance: bool,
    ) -> tuple[FloatArray, FloatArray | None, FloatArray, FloatArray, FloatArray]:
        """One step of every row; ``mask`` is (p,) when the rows share it, else (N, p)."""
        mod = self.models
        mk = mask if mask.ndim == 1 else mask[:, None, :]
        if mask.ndim > 1 and P.ndim == 3:
            P = np.broadcast_to(P, (x.shape[0], *P.shape)).copy()
        x_post, P_post, _, loglik = kalman_update(x, P, y[:, None, :], mk, mod.C, mod.V)
        log_w = log_w + np.broadcast_to(loglik, log_w.shape)
        log_w = log_w - logsumexp(log_w, axis=1, keepdims=True)
        w = np.exp(log_w)
        x_hat = np.einsum("nm,nmi->ni", w, x_post)
        var = None
        if variance:
            tr_P = np.trace(P_post, axis1=-2, axis2=-1)  # (M,) or (N, M)
            spread = ((x_post - x_hat[:, None, :]) ** 2).sum(axis=-1)  # (N, M)
            var = np.einsum("nm,nm->n", w, np.broadcast_to(tr_P, w.shape) + spread)
        x, P = kalman_predict(x_post, P_post, u[:, None, :], mod.A, mod.B, mod.W)
        return x_hat, var, x, P, log_w

    def reset(self) -> None:
        """Back to ``x_hat[0|-1] = x0``, ``P[0|-1] = P0`` and the prior weights."""
        self._x, self._P, self._log_w = self._start(1)
        self.weights = np.exp(self._log_w[0])

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Update every model and the weights with ``y[k]``; return ``x_hat[k|k]``, (n,)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, self.p, self.m)
        x_hat, _, self._x, self._P, self._log_w = self._advance(
            self._x, self._P, self._log_w, y_arr[None], u_arr[None], mask_arr, False
        )
        self.weights = np.exp(self._log_w[0])
        return np.asarray(x_hat[0])

    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_variance: bool = False,
    ) -> FloatArray | tuple[FloatArray, FloatArray]:
        """Filter one episode ``(T, p)`` or a batch ``(N, T, p)``; returns ``x_hat[k|k]``.

        With ``return_variance=True`` also ``trace Cov[k|k]`` of the mixture,
        shape ``(T,)`` or ``(N, T)``: the estimator's own expected squared error.
        """
        y_arr, u_arr, mask_arr, batched = as_episode_batch(ys, us, masks, self.p, self.m)
        N, T, _ = y_arr.shape
        shared = bool(np.all(mask_arr == mask_arr[:1]))
        x, P, log_w = self._start(N)
        out = np.empty((N, T, self.n))
        var_out = np.empty((N, T)) if return_variance else None
        for t in range(T):
            mask_t = mask_arr[0, t] if shared else mask_arr[:, t]
            out[:, t], var, x, P, log_w = self._advance(
                x, P, log_w, y_arr[:, t], u_arr[:, t], mask_t, return_variance
            )
            if var_out is not None:
                assert var is not None
                var_out[:, t] = var
        x_hats = out if batched else out[0]
        if var_out is None:
            return x_hats
        return x_hats, (var_out if batched else var_out[0])
