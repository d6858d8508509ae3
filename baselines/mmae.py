"""Multiple-model adaptive estimation (MMAE): a bank of Kalman filters with Bayesian weights.

For a plant known only up to a parameter ``theta`` with a prior, run one
time-varying Kalman filter per grid point ``theta_j`` (j = 1..M) and weigh
them by their innovation likelihoods (Magill 1965; Lainiotis 1976)::

    w_j[k] ∝ w_j[k-1] N(e_j[k]; 0, S_j[k])        (Bayes)
    w_j[k] <- (1 - eps) w_j[k] + eps / M            (switching / weight floor)
    x_hat[k|k] = sum_j w_j[k] x_hat_j[k|k]
    P[k|k]     = sum_j w_j[k] (P_j[k|k] + (x_hat_j - x_hat)(x_hat_j - x_hat)^T)

The second line is the weight propagation of a Markov chain that leaves its
model with probability ``eps`` (the weight recursion of an IMM without the
state mixing): no weight falls below ``eps / M``, so the bank cannot lock onto
a wrong model, and with ``eps = 0`` it is the exact posterior-weighted MMAE,
which for a prior concentrated on the grid is the Bayes-optimal estimator.
``P[k|k]`` is the covariance of the weighted mixture
(``filter(..., return_cov=True)``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.bank import FilterBank, LinearModels
from baselines.validation import as_probability

__all__ = ["MultipleModelFilter"]

FloatArray = NDArray[np.float64]


class MultipleModelFilter(FilterBank):
    """A bank of ``M`` Kalman filters with Bayesian model weights (MMAE).

    ``filter(..., return_cov=True, return_weights=True)`` also returns the
    mixture covariance and the weights (:meth:`baselines.bank.FilterBank.filter`).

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
    >>> x_hat, P, w = f.filter(np.ones((4, 1)), return_cov=True, return_weights=True)
    >>> x_hat.shape, P.shape, w.shape
    ((4, 1), (4, 1, 1), (4, 2))
    """

    def __init__(
        self,
        models: LinearModels,
        x0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        *,
        switch_probability: float = 1e-3,
        prior_weights: ArrayLike | None = None,
    ) -> None:
        super().__init__(models, x0, P0, prior_weights=prior_weights)
        self.switch_probability = as_probability("switch_probability", switch_probability)

    def _reweigh(self, log_w: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The posterior weights floored at ``eps / M``; the floored ones are carried on."""
        eps = self.switch_probability
        w = np.exp(log_w)
        if eps > 0:
            w = (1.0 - eps) * w + eps / self.M
            log_w = np.log(w)
        return w, log_w
