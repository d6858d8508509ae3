"""The covariance part of a covariance action, and the Gaussian NLL reward.

An Estimate env made with ``covariance=True`` takes as action the estimate
(``n`` entries, as without it) followed by ``n (n + 1) / 2`` entries in
``[-1, 1]`` that encode the error covariance ``P`` the agent reports, in the
env's normalised units ``P_n = D^-1 P D^-1`` with ``D = diag(x_scale)``:

- ``n`` entries ``a_s`` give the standard deviations ``sigma_i = exp(ln s_min +
  (a_s_i + 1) / 2 * ln(s_max / s_min))`` of ``P_n``, geometric between ``s_min``
  and ``s_max``;
- ``n (n - 1) / 2`` entries ``a_c`` give the partial correlations ``z_ij =
  r_max a_c`` (``i > j``, row by row: ``(1, 0), (2, 0), (2, 1), ...``; ``z_ij`` is
  the correlation of ``x_i`` and ``x_j`` given ``x_0 .. x_{j-1}``);
- the Cholesky factor ``W`` of the correlation matrix is built from them row by
  row, ``W_i0 = z_i0``, ``W_ij = z_ij sqrt(1 - sum_{l<j} W_il^2)``, ``W_ii =
  sqrt(1 - sum_{l<i} W_il^2)`` (every row has unit norm), and
  ``P_n = L L^T`` with ``L = diag(sigma) W``.

Every action of the box gives a symmetric positive definite ``P`` with
``sqrt(P_n,ii) = sigma_i``: ``W_ii >= (1 - r_max^2)^(i / 2) > 0``, ``ln det P_n =
2 sum_i ln sigma_i + sum_{i>j} ln(1 - z_ij^2)``, and the correlation matrix
``W W^T`` has its smallest eigenvalue at least ``c_min = (1 - r_max^2)^(n (n - 1) / 2)
/ n^(n - 1)`` (since ``|det W| = prod W_ii`` and the largest singular value of
``W`` is at most ``sqrt(n)``), so its condition number is bounded whatever
``sigma``.

The NLL reward of a step with error ``e = x - x_hat`` is

    reward = -(e^T P^-1 e + ln det P - ln det P_ref) / n

with ``P_ref`` the reference filter's ``P[k|k]``: twice the Gaussian NLL of the
true state under ``N(x_hat, P)`` less that constant of the step, per state
dimension. The reference filter reporting ``P_ref`` earns ``-1`` per step in
expectation when its covariance is right (``E[e^T P_ref^-1 e] = n``), as the MSE
reward's reference does; no ``P`` does better on average for those errors. For
every action the reward is finite and bounded:

    -(|e_n|^2 / (s_min^2 c_min) + 2 n ln s_max - ln det P_ref_n) / n
        <= reward <= -(2 n ln s_min + n (n - 1) / 2 ln(1 - r_max^2) - ln det P_ref_n) / n

with ``e_n = e / x_scale`` and ``P_ref_n`` the normalised ``P_ref``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.errors import DimensionError
from baselines.validation import as_finite_array

__all__ = [
    "CORR_MAX",
    "COVARIANCE_KWARGS",
    "REWARDS",
    "STD_MAX",
    "STD_MIN",
    "CovarianceAction",
    "nll_reward",
]

FloatArray = NDArray[np.float64]

#: Default smallest standard deviation ``s_min`` (state scales): below the posterior spread
#: of every registered id.
STD_MIN = 1e-6
#: Default largest standard deviation ``s_max`` (state scales): beyond the estimate's box.
STD_MAX = 10.0
#: Default bound ``r_max`` of the partial correlations: beyond those of every registered id.
CORR_MAX = 0.9999
#: The rewards of an Estimate env: the normalised squared error and the Gaussian NLL.
REWARDS = ("mse", "nll")
#: The keywords of the covariance parameterisation (only with ``covariance=True``).
COVARIANCE_KWARGS = ("std_min", "std_max", "corr_max")


@dataclass(frozen=True)
class CovarianceAction:
    """The map between the covariance entries of an action and ``P`` (module docstring).

    Parameters
    ----------
    n : int
        State dimension.
    x_scale : ndarray, shape (n,)
        The env's state scales (``P_n = D^-1 P D^-1``).
    std_min, std_max : float
        Bounds ``s_min < s_max`` of the standard deviations of ``P_n``.
    corr_max : float
        Bound ``r_max`` in (0, 1) of the partial correlations.
    """

    n: int
    x_scale: FloatArray
    std_min: float = STD_MIN
    std_max: float = STD_MAX
    corr_max: float = CORR_MAX
    _rows: NDArray[np.int64] = field(init=False, repr=False, compare=False)
    _cols: NDArray[np.int64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("std_min", "std_max", "corr_max"):
            value = getattr(self, name)
            ok = not isinstance(value, bool) and isinstance(value, (int, float, np.number))
            if not (ok and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number; got {value!r}")
        if not self.std_min < self.std_max:
            raise ValueError(
                f"std_min must be below std_max; got std_min={self.std_min!r}, "
                f"std_max={self.std_max!r}"
            )
        if not self.corr_max < 1.0:
            raise ValueError(f"corr_max must be below 1; got {self.corr_max!r}")
        rows, cols = np.tril_indices(self.n, -1)
        object.__setattr__(self, "_rows", rows)
        object.__setattr__(self, "_cols", cols)

    @property
    def size(self) -> int:
        """Entries of the covariance part of an action: ``n (n + 1) / 2``."""
        return self.n * (self.n + 1) // 2

    @property
    def log_range(self) -> float:
        """``ln(s_max / s_min)``."""
        return math.log(self.std_max / self.std_min)

    @property
    def min_correlation_eigenvalue(self) -> float:
        """``c_min``: a lower bound of the smallest eigenvalue of every correlation matrix."""
        n = self.n
        return float((1.0 - self.corr_max**2) ** (n * (n - 1) / 2) / n ** (n - 1))

    def factor(self, a: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``sigma`` (..., n) and the normalised Cholesky factor ``L`` (..., n, n) of ``a``.

        ``a`` (..., size) is clipped to ``[-1, 1]`` first.
        """
        n = self.n
        a = np.clip(np.asarray(a, dtype=np.float64), -1.0, 1.0)
        sigma = np.exp(math.log(self.std_min) + 0.5 * (a[..., :n] + 1.0) * self.log_range)
        z = self.corr_max * a[..., n:]
        W = np.zeros((*a.shape[:-1], n, n))
        W[..., 0, 0] = 1.0
        pos = 0
        for i in range(1, n):
            rest = np.ones(a.shape[:-1])  # 1 - sum_{l<j} W_il^2
            for j in range(i):
                W[..., i, j] = z[..., pos] * np.sqrt(rest)
                rest = rest - W[..., i, j] ** 2
                pos += 1
            W[..., i, i] = np.sqrt(rest)
        L: FloatArray = sigma[..., :, None] * W
        return sigma, L

    def covariance(self, a: Any) -> FloatArray:
        """The physical ``P`` (..., n, n) of the covariance entries ``a`` (..., size)."""
        _, L = self.factor(np.asarray(a, dtype=np.float64))
        P_n = L @ np.swapaxes(L, -1, -2)
        out: FloatArray = P_n * np.multiply.outer(self.x_scale, self.x_scale)
        return out

    def encode(self, P: Any) -> FloatArray:
        """Covariance entries (..., size) whose ``P`` is ``P`` (..., n, n), clipped to the box.

        Raises
        ------
        DimensionError
            If ``P`` does not end in ``(n, n)``.
        ValueError
            If an entry is not finite or a ``P`` is not symmetric positive definite.
        """
        n = self.n
        P_arr = as_finite_array("P", P)
        if P_arr.ndim < 2 or P_arr.shape[-2:] != (n, n):
            raise DimensionError(f"P must have shape (..., {n}, {n}); got shape {P_arr.shape}")
        scale = np.maximum(1.0, np.abs(P_arr).max(axis=(-2, -1)))
        if (np.abs(P_arr - np.swapaxes(P_arr, -1, -2)).max(axis=(-2, -1)) > 1e-8 * scale).any():
            raise ValueError("P must be symmetric")
        P_n = P_arr / np.multiply.outer(self.x_scale, self.x_scale)
        try:
            L = np.linalg.cholesky(0.5 * (P_n + np.swapaxes(P_n, -1, -2)))
        except np.linalg.LinAlgError:
            low = float(np.linalg.eigvalsh(P_arr).min())
            raise ValueError(
                f"P must be positive definite; got smallest eigenvalue {low:.3g}"
            ) from None
        sigma = np.sqrt(np.einsum("...ij,...ij->...i", L, L))
        W = L / sigma[..., :, None]
        a_s = 2.0 * (np.log(sigma) - math.log(self.std_min)) / self.log_range - 1.0
        z = np.empty((*P_arr.shape[:-2], len(self._rows)))
        pos = 0
        for i in range(1, n):
            rest = np.ones(P_arr.shape[:-2])
            for j in range(i):
                z[..., pos] = W[..., i, j] / np.sqrt(np.maximum(rest, 1e-300))
                rest = rest - W[..., i, j] ** 2
                pos += 1
        a_c = z / self.corr_max
        out: FloatArray = np.clip(np.concatenate([a_s, a_c], axis=-1), -1.0, 1.0)
        return out

    def reward_bounds(self, e_n_sq: Any, logdet_ref_n: Any) -> tuple[Any, Any]:
        """The NLL reward's bounds for ``|e_n|^2`` and ``ln det P_ref_n`` (module docstring)."""
        n = self.n
        worst = e_n_sq / (self.std_min**2 * self.min_correlation_eigenvalue)
        lower = -(worst + 2 * n * math.log(self.std_max) - logdet_ref_n) / n
        logdet_min = 2 * n * math.log(self.std_min) + n * (n - 1) / 2 * math.log(
            1.0 - self.corr_max**2
        )
        upper = -(logdet_min - logdet_ref_n) / n
        return lower, upper


def nll_reward(e_n: FloatArray, L: FloatArray, logdet_ref_n: FloatArray | float) -> FloatArray:
    """``-(e^T P^-1 e + ln det P - ln det P_ref) / n`` in normalised units.

    Parameters
    ----------
    e_n : ndarray, shape (..., n)
        ``(x - x_hat) / x_scale``.
    L : ndarray, shape (..., n, n)
        The normalised Cholesky factor of the action (:meth:`CovarianceAction.factor`).
    logdet_ref_n : ndarray, shape (...)
        ``ln det`` of the normalised reference covariance.

    Returns
    -------
    ndarray, shape (...)
    """
    n = e_n.shape[-1]
    # Forward substitution L z = e_n (n is small: a loop over the states).
    z = np.empty_like(e_n)
    for i in range(n):
        acc = e_n[..., i] - np.einsum("...j,...j->...", L[..., i, :i], z[..., :i])
        z[..., i] = acc / L[..., i, i]
    d2 = np.einsum("...i,...i->...", z, z)
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(axis=-1)
    out: FloatArray = -(d2 + logdet - logdet_ref_n) / n
    return out
