"""The best fixed linear estimator on a window of past measurements, fitted by least squares.

``x_hat[k|k] = Theta^T phi_k`` with the regressor

    phi_k = [f_k, f_{k-1}, ..., f_{k-H+1}, 1],   f_j = [y[j], mask[j], u[j-1]]

(zeros before step 0; ``u[j-1]`` because ``x[j]`` depends on inputs up to
``j - 1`` only, as the runner protocol's timing says). ``Theta`` minimises the
squared estimation error over training episodes (ridge ``lam`` relative to
the mean diagonal of ``Phi^T Phi``). It needs no model at all, so it applies
where no nominal model exists (random plants): it is the linear
"learned estimator" every learned one must beat.

It reports no error covariance (``filter(..., return_cov=True)`` raises
:class:`~baselines.errors.CovarianceUnavailableError`): without a model there is
no noise model to propagate, and the training residuals would give an empirical
covariance of the training episodes, not one of the estimator.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError
from baselines.protocol import Runner, as_episode_batch
from baselines.validation import as_finite_array, as_positive_float, as_positive_int, as_sample

__all__ = ["WindowLSEstimator", "fit_window_ls", "window_features"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def window_features(
    ys: FloatArray, us: FloatArray, masks: NDArray[np.bool_], window: int
) -> FloatArray:
    """Regressors ``phi_k`` of every step, shape (N, T, window * (2 p + m) + 1)."""
    N, T = ys.shape[:2]
    m = us.shape[-1]
    u_prev = np.concatenate([np.zeros((N, 1, m)), us[:, :-1]], axis=1)
    frames = np.concatenate([ys * masks, masks.astype(np.float64), u_prev], axis=-1)
    f = frames.shape[-1]
    padded = np.concatenate([np.zeros((N, window - 1, f)), frames], axis=1)
    win = np.lib.stride_tricks.sliding_window_view(padded, window, axis=1)  # (N, T, f, H)
    phi = win[..., ::-1].transpose(0, 1, 3, 2).reshape(N, T, window * f)
    return np.concatenate([phi, np.ones((N, T, 1))], axis=-1)


def fit_window_ls(
    xs: ArrayLike,
    ys: ArrayLike,
    us: ArrayLike | None = None,
    masks: ArrayLike | None = None,
    *,
    window: int = 20,
    ridge: float = 1e-6,
) -> WindowLSEstimator:
    """Fit ``Theta`` on training episodes by (ridge) least squares.

    Parameters
    ----------
    xs : array_like, shape (N, T, n)
        True states of the training episodes.
    ys, us, masks : array_like, shapes (N, T, p), (N, T, m), (N, T, p)
    window : int
        ``H`` >= 1, the number of frames in the regressor.
    ridge : float
        ``lam`` >= 0.

    Returns
    -------
    WindowLSEstimator
    """
    x_arr = as_finite_array("xs", xs)
    if x_arr.ndim != 3:
        raise DimensionError(f"xs must have shape (N, T, n); got shape {x_arr.shape}")
    N, T, n = x_arr.shape
    p = np.shape(ys)[-1]
    m = 1 if us is None else np.shape(us)[-1]
    y_arr, u_arr, mask_arr, _ = as_episode_batch(ys, us, masks, p, m)
    if y_arr.shape[:2] != (N, T):
        raise DimensionError(f"ys must have shape ({N}, {T}, p) like xs; got {y_arr.shape}")
    H = as_positive_int("window", window)
    lam = as_positive_float("ridge", ridge, allow_zero=True)
    phi = window_features(y_arr, u_arr, mask_arr, H).reshape(N * T, -1)
    gram = phi.T @ phi
    gram += lam * np.mean(np.diag(gram)) * np.eye(gram.shape[0])
    theta = np.linalg.solve(gram, phi.T @ x_arr.reshape(N * T, n))
    return WindowLSEstimator(theta, H, p, m)


class WindowLSEstimator(Runner):
    """Runner of a fitted window estimator ``x_hat[k|k] = Theta^T phi_k``.

    Parameters
    ----------
    theta : ndarray, shape (H (2 p + m) + 1, n)
    window, p, m : int
    """

    form = "filter"
    no_covariance_reason = "a fitted linear map of the data, without a noise model"

    def __init__(self, theta: ArrayLike, window: int, p: int, m: int) -> None:
        self.window, self.p, self.m = as_positive_int("window", window), p, m
        self.theta = as_finite_array("theta", theta)
        rows = self.window * (2 * p + m) + 1
        if self.theta.ndim != 2 or self.theta.shape[0] != rows:
            raise DimensionError(f"theta must have shape ({rows}, n); got {self.theta.shape}")
        self.n = int(self.theta.shape[1])
        self.reset()

    def reset(self) -> None:
        """Empty window (zeros), no previous input."""
        f = 2 * self.p + self.m
        self._frames = np.zeros((self.window, f))
        self._u_prev = np.zeros(self.m)

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Push ``[y[k], mask[k], u[k-1]]`` into the window; return ``x_hat[k|k]``, (n,)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, self.p, self.m)
        frame = np.concatenate([y_arr, mask_arr.astype(np.float64), self._u_prev])
        self._frames = np.concatenate([frame[None], self._frames[:-1]])
        self._u_prev = u_arr
        phi = np.concatenate([self._frames.reshape(-1), [1.0]])
        return np.asarray(phi @ self.theta)

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """The window features of every step times ``theta``."""
        return np.asarray(window_features(ys, us, masks, self.window) @ self.theta)
