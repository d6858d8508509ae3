"""Bayes estimators of a plant known up to ``theta`` on a finite set of models.

When ``theta`` takes one of ``M`` values ``theta_j`` with prior weights
``pi_j``, the conditional law of the state given the data is a Gaussian
mixture, one component per model (each component is model ``j``'s Kalman
filter), with the exact Bayesian weights::

    log w_j[k] = log pi_j + sum_{i <= k} log N(e_j[i]; 0, S_j[i])  (normalised)

The estimate that minimises the posterior expected loss
``E[c(theta) ||x[k] - x_hat||^2 | data]`` for a positive loss weight ``c`` is

    x_hat[k|k] = sum_j w_j[k] c_j x_j[k|k] / sum_j w_j[k] c_j

(set the gradient of the quadratic ``sum_j w_j c_j (tr P_j + ||x_j - x_hat||^2)``
to zero). With ``c = 1`` it is the posterior mean, the minimum-mean-square-error
(Bayes) estimator of the absolute squared error. With ``c_j = 1 / M(theta_j)``,
``M`` the sum over the episode of a reference's ``trace P[k|k]``, it is the
Bayes estimator of the normalised error ``sum_k ||x - x_hat||^2 / M(theta)``
(:mod:`obsgym.bayes_bound`). Either way the reported covariance is the
posterior second moment of the error about the estimate,

    P[k|k] = sum_j w_j[k] (P_j[k|k] + (x_j - x_hat)(x_j - x_hat)^T),

so ``E ||x[k] - x_hat[k|k]||^2 = E trace P[k|k]`` on data drawn from the
mixture (for the posterior mean it is the mixture's covariance). For a
continuous prior (a box) the sums are a quadrature of the posterior integral
over ``theta``: with the midpoint grid of :func:`obsgym.uncertain.grid_points`
and equal weights per cell it converges to the Bayes estimator of the box
prior as the grid is refined.

This is :class:`baselines.mmae.MultipleModelFilter` without its switching
floor (``eps = 0``), plus the loss weights.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.bank import FilterBank, LinearModels, Mixture
from baselines.validation import as_vector

__all__ = ["PosteriorMeanFilter"]

FloatArray = NDArray[np.float64]


class PosteriorMeanFilter(FilterBank):
    """Exact posterior mean of the state over ``M`` candidate models, or its loss-weighted form.

    ``filter(..., return_cov=True)`` also returns ``P[k|k]``, the posterior
    second moment about the estimate, and ``return_weights=True`` the
    posterior model weights (:meth:`baselines.bank.FilterBank.filter`).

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
    loss_weights : array_like, shape (M,), optional
        ``c_j > 0``: the estimate minimises ``E[c(theta) ||x - x_hat||^2 | data]``,
        ``x_hat = sum_j w_j c_j x_j / sum_j w_j c_j``. None (``c = 1``): the
        posterior mean.

    Attributes
    ----------
    weights : ndarray, shape (M,)
        Posterior model probabilities after the last :meth:`step`.
    loss_weights : ndarray, shape (M,) or None

    Examples
    --------
    >>> import numpy as np
    >>> models = LinearModels(*(np.array([[[a]], [[b]]]) for a, b in
    ...                         [(0.9, 0.5), (1.0, 1.0), (1.0, 1.0), (0.1, 0.1), (1.0, 1.0)]))
    >>> f = PosteriorMeanFilter(models)
    >>> x_hat, P = f.filter(np.ones((4, 1)), return_cov=True)
    >>> x_hat.shape, P.shape
    ((4, 1), (4, 1, 1))
    """

    def __init__(
        self,
        models: LinearModels,
        x0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        *,
        prior_weights: ArrayLike | None = None,
        loss_weights: ArrayLike | None = None,
    ) -> None:
        super().__init__(models, x0, P0, prior_weights=prior_weights)
        self.loss_weights: FloatArray | None = None
        if loss_weights is not None:
            c = as_vector("loss_weights", loss_weights, self.M)
            if not (c > 0).all():
                raise ValueError(f"loss_weights must be positive; got {c}")
            self.loss_weights = c

    def estimate(self, mixture: Mixture) -> FloatArray:
        """``x_hat[k|k]`` (N, n): ``sum_j w_j c_j x_j / sum_j w_j c_j`` (the mean for ``c = 1``)."""
        if self.loss_weights is None:
            return super().estimate(mixture)
        v = mixture.weights * self.loss_weights
        v = v / v.sum(axis=1, keepdims=True)
        return np.einsum("nm,nmi->ni", v, mixture.x)
