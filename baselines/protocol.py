"""The one runner protocol shared by every estimator in :mod:`baselines`.

Timing convention: at step ``k`` a runner receives
the measurement ``y[k]`` (zeros on unsampled channels), the known input ``u[k]``
applied at step ``k`` and the sampling mask ``mask[k]`` (True = sampled). It
returns ``x_hat[k|k]``, which uses ``y[0..k]`` and ``u[0..k-1]`` only; ``u[k]`` is
stored and enters the prediction of ``x_hat[k+1|k]``.

``filter`` runs a whole episode, or a batch of episodes at once:

- ``ys`` of shape ``(T, p)``, ``us`` of shape ``(T, m)``, ``masks`` of shape
  ``(T, p)`` -> ``x_hats`` of shape ``(T, n)``;
- with a leading batch axis ``(N, T, ...)`` -> ``(N, T, n)``.

``filter`` starts from the runner's initial condition (as after ``reset()``)
and leaves the runner's step state untouched. With ``return_cov=True`` it also
returns the runner's error covariance ``P[k|k]``, shape ``(T, n, n)`` or
``(N, T, n, n)``, for runners whose theory gives one (``has_covariance``); the
others raise :class:`~baselines.errors.CovarianceUnavailableError`.
"""

from __future__ import annotations

import abc
from typing import Literal, Protocol, overload, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import CovarianceUnavailableError, DimensionError
from baselines.validation import as_finite_array, as_mask

__all__ = ["Estimator", "Runner", "as_episode_batch"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@runtime_checkable
class Estimator(Protocol):
    """What every baseline runner provides."""

    #: "filter" if the underlying gain is filter form, "predictor" otherwise.
    form: str
    #: Number of states.
    n: int

    def reset(self) -> None:
        """Return to the initial condition ``x_hat[0|-1]``."""

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Process one sample and return ``x_hat[k|k]``, shape ``(n,)``."""
        ...

    def filter(
        self, ys: ArrayLike, us: ArrayLike | None = None, masks: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Filter one episode or a batch; the contract is that of :meth:`Runner.filter`."""
        ...


class Runner(abc.ABC):
    """Base class of the runners in :mod:`baselines`: the ``filter`` contract, written once.

    A subclass sets ``n``, ``p``, ``m`` and ``form`` and implements :meth:`reset`,
    :meth:`step` and :meth:`_filter_batch` (the recursion over validated episode
    arrays); :meth:`filter` validates, batches and unbatches. Every runner is an
    :class:`Estimator`.
    """

    #: "filter" if the underlying gain is filter form, "predictor" otherwise.
    form: str
    #: Numbers of states, outputs and inputs.
    n: int
    p: int
    m: int
    #: Whether ``filter(..., return_cov=True)`` reports an error covariance.
    has_covariance: bool = False
    #: Why a runner without a covariance has none (ends the error's message).
    no_covariance_reason: str = "its theory gives none"

    @abc.abstractmethod
    def reset(self) -> None:
        """Return to the initial condition ``x_hat[0|-1]``."""

    @abc.abstractmethod
    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Process ``y[k]`` (storing ``u[k]`` for the prediction); return ``x_hat[k|k]``, (n,)."""

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[False] = False,
    ) -> FloatArray: ...

    @overload
    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: Literal[True],
    ) -> tuple[FloatArray, FloatArray]: ...

    def filter(
        self,
        ys: ArrayLike,
        us: ArrayLike | None = None,
        masks: ArrayLike | None = None,
        *,
        return_cov: bool = False,
    ) -> FloatArray | tuple[FloatArray, FloatArray]:
        """Filter one episode or a batch of episodes from the initial condition.

        The runner's step state is left untouched (the run starts as after
        :meth:`reset`); the estimates are those that :meth:`step` would return.

        Parameters
        ----------
        ys : array_like, shape (T, p) or (N, T, p)
            Measurements; values on unsampled channels are ignored (they may
            be NaN), sampled ones must be finite.
        us : array_like, shape (T, m) or (N, T, m), optional
            Known inputs, ``us[k]`` applied at step ``k``; zeros by default.
        masks : array_like of bool, shape (T, p) or (N, T, p), optional
            Sampled channels (True = sampled); all sampled by default.

        return_cov : bool, default False
            Also return the error covariance ``P[k|k]`` the runner reports.

        Returns
        -------
        x_hats : ndarray, shape (T, n) or (N, T, n)
            ``x_hat[k|k]``, with the batch axis when ``ys`` has one.
        P : ndarray, shape (T, n, n) or (N, T, n, n)
            Only with ``return_cov=True``: the covariance of ``x[k] - x_hat[k|k]``
            under the runner's own model. The estimates are those of
            ``return_cov=False``, bit for bit.

        Raises
        ------
        DimensionError
            Arrays of the wrong shapes.
        ValueError
            Non-finite sampled measurements or inputs, masks that are not boolean.
        CovarianceUnavailableError
            ``return_cov=True`` on a runner without a covariance (``has_covariance``
            is False).
        """
        y_arr, u_arr, mask_arr, batched = as_episode_batch(ys, us, masks, self.p, self.m)
        if not return_cov:
            x_hats = self._filter_batch(y_arr, u_arr, mask_arr)
            return x_hats if batched else x_hats[0]
        if not self.has_covariance:
            raise CovarianceUnavailableError(
                f"{type(self).__name__} reports no error covariance "
                f"({self.no_covariance_reason}): call filter(..., return_cov=False)"
            )
        x_hats, P = self._filter_batch_cov(y_arr, u_arr, mask_arr)
        return (x_hats, P) if batched else (x_hats[0], P[0])

    @abc.abstractmethod
    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """``x_hat[k|k]``, (N, T, n), of validated ``ys``, ``us``, ``masks``: (N, T, p|m|p)."""

    def _filter_batch_cov(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]``, (N, T, n), and ``P[k|k]``, (N, T, n, n): runners with a covariance.

        Only called when ``has_covariance`` is True; such a runner overrides it.
        """
        raise CovarianceUnavailableError(f"{type(self).__name__} reports no error covariance")


def as_episode_batch(
    ys: ArrayLike,
    us: ArrayLike | None,
    masks: ArrayLike | None,
    p: int,
    m: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], bool]:
    """Validate and broadcast episode arrays to a batch.

    Parameters
    ----------
    ys : array_like, shape (T, p) or (N, T, p)
        Measurements (values on unsampled channels are ignored).
    us : array_like, shape (T, m) or (N, T, m), optional
        Known inputs; zeros when ``None``.
    masks : array_like, shape (T, p) or (N, T, p), optional
        Sampling masks; all True when ``None``.
    p, m : int
        Output and input dimensions.

    Returns
    -------
    ys : ndarray, shape (N, T, p)
    us : ndarray, shape (N, T, m)
    masks : ndarray of bool, shape (N, T, p)
    batched : bool
        Whether the input had a batch axis (so the caller can squeeze it).
    """
    y_arr = np.asarray(ys, dtype=np.float64)
    if y_arr.ndim not in (2, 3) or y_arr.shape[-1] != p:
        raise DimensionError(f"ys must have shape (T, {p}) or (N, T, {p}); got shape {y_arr.shape}")
    batched = y_arr.ndim == 3
    if not batched:
        y_arr = y_arr[None]
    N, T, _ = y_arr.shape
    if masks is None:
        mask_arr = np.ones((N, T, p), dtype=bool)
    else:
        # The same validator as a runner's step(): booleans or 0/1 numbers only.
        mask_arr = as_mask("masks", masks)
        if mask_arr.shape not in ((T, p), (N, T, p)):
            raise DimensionError(
                f"masks must have shape {(T, p)} or {(N, T, p)}; got shape {mask_arr.shape}"
            )
        mask_arr = np.broadcast_to(mask_arr, (N, T, p))
    if us is None:
        u_arr = np.zeros((N, T, m))
    else:
        u_arr = as_finite_array("us", us)
        if u_arr.shape not in ((T, m), (N, T, m)):
            raise DimensionError(
                f"us must have shape {(T, m)} or {(N, T, m)}; got shape {u_arr.shape}"
            )
        u_arr = np.broadcast_to(u_arr, (N, T, m))
    # Unsampled channels may hold anything (even NaN); only sampled ones must be finite.
    y_arr = np.where(mask_arr, y_arr, 0.0)
    if not np.all(np.isfinite(y_arr)):
        raise ValueError("ys must be finite on sampled channels; got NaN or inf")
    return y_arr, u_arr, mask_arr, batched
