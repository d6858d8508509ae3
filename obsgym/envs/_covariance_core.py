"""The estimate core of ``covariance=True``: actions carry the estimate and its covariance.

:class:`CovarianceEstimateCore` is an :class:`~obsgym.envs._core.EstimateCore` whose
action is ``[estimate (n), covariance entries (n (n + 1) / 2)]``
(:mod:`obsgym.envs.covariance`), whose reward is the MSE reward or the Gaussian NLL
reward (``reward="mse"`` / ``"nll"``), and whose ``info`` adds ``P_ref`` (the
reference filter's ``P[k|k]``, every step and at reset), ``P_ref_next`` and ``P`` (the decoded
covariance, every step). Per episode it keeps ``P_ref`` (N, T, n, n) and its
normalised log-determinant (N, T) beside the core's other tables. ``P_ref_next``
is a reference-action key as ``x_hat_ref_next``: the ``P_ref`` of the step whose
observation is returned (step 0 at reset), so ``estimate_to_action(info["x_hat_ref_next"],
info["P_ref_next"])`` is the reference's next action.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.validation import as_choice
from obsgym.envs._core import EstimateCore, OneRowPath, _check_flag
from obsgym.envs._problem import References
from obsgym.envs.covariance import (
    CORR_MAX,
    COVARIANCE_KWARGS,
    REWARDS,
    STD_MAX,
    STD_MIN,
    CovarianceAction,
    nll_reward,
)
from obsgym.scenarios import Episode, Scenario

__all__ = ["CovarianceEstimateCore"]

FloatArray = NDArray[np.float64]


class CovarianceEstimateCore(EstimateCore):
    """Batched estimate env whose actions also carry the error covariance (module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int,
        *,
        covariance: bool = True,
        reward: str = "mse",
        std_min: float = STD_MIN,
        std_max: float = STD_MAX,
        corr_max: float = CORR_MAX,
        **kwargs: Any,
    ) -> None:
        if covariance is not True:
            raise ValueError(f"CovarianceEstimateCore needs covariance=True; got {covariance!r}")
        super().__init__(scenario, num_envs, **kwargs)
        self.reward_kind = as_choice("reward", reward, REWARDS)
        self.cov_action = CovarianceAction(self.n, self.x_scale, std_min, std_max, corr_max)
        self._init_kwargs = {
            **self._init_kwargs,
            "reward": reward,
            "std_min": std_min,
            "std_max": std_max,
            "corr_max": corr_max,
        }
        self.act_dim = self.n + self.cov_action.size
        self._action_checks()
        self._scale_outer = np.outer(self.x_scale, self.x_scale)
        n = self.n
        self._P_ref = np.zeros((self.num_envs, self.horizon, n, n))
        self._logdet_ref = np.zeros((self.num_envs, self.horizon))

    # ------------------------------------------------------------------ tables
    def _store(self, rows: NDArray[np.int64], new: Episode, refs: References) -> None:
        whole = self._ep is None or self._refs is None or len(rows) == self.num_envs
        super()._store(rows, new, refs)
        P = self.problem.posterior_covariances(new)
        logdet = np.linalg.slogdet(P / self._scale_outer)[1]
        if whole:
            self._P_ref, self._logdet_ref = P, logdet
        else:
            self._P_ref[rows], self._logdet_ref[rows] = P, logdet

    def _adopt(self, src: EstimateCore, j: int) -> None:
        assert isinstance(src, CovarianceEstimateCore)
        super()._adopt(src, j)
        self._P_ref, self._logdet_ref = src._P_ref[j : j + 1], src._logdet_ref[j : j + 1]

    def _bind_single(self, src: OneRowPath | None = None, j: int = 0) -> None:
        super()._bind_single(src, j)
        owner = self if src is None else src
        assert isinstance(owner, CovarianceEstimateCore)
        self._row_P_ref = owner._P_ref[j]
        self._row_logdet_ref = owner._logdet_ref[j]

    # -------------------------------------------------------------------- info
    def _info_at(
        self,
        flat: NDArray[np.int64],
        k: NDArray[np.int64],
        F: FloatArray | None = None,
        flat_next: NDArray[np.int64] | None = None,
    ) -> dict[str, Any]:
        info = super()._info_at(flat, k, F, flat_next)
        table = self._P_ref.reshape(-1, self.n, self.n)
        info["P_ref"] = table.take(flat, axis=0)
        info["P_ref_next"] = table.take(flat if flat_next is None else flat_next, axis=0)
        return info

    def _single_info(self, k: int, copy: bool = False) -> dict[str, Any]:
        info = super()._single_info(k, copy)
        P = self._row_P_ref
        info["P_ref"] = P[k].copy()
        info["P_ref_next"] = P[k if copy else min(k + 1, len(P) - 1)].copy()
        return info

    # ------------------------------------------------------------- actions
    def decode_covariance(self, actions: FloatArray) -> FloatArray:
        """Physical covariances (N, n, n) of (N, act_dim) actions (entries clipped to the box)."""
        out: FloatArray = self.cov_action.covariance(np.asarray(actions)[..., self.n :])
        return out

    def encode(self, x_hat: Any, P: Any = None) -> NDArray[np.float32]:
        """Actions (N, act_dim) that report ``x_hat`` (N, n) and ``P`` (N, n, n), clipped.

        Raises
        ------
        TypeError
            If ``P`` is missing.
        DimensionError, ValueError
            If ``P`` is not (N, n, n) symmetric positive definite
            (:meth:`~obsgym.envs.covariance.CovarianceAction.encode`).
        """
        if P is None:
            raise TypeError(
                "P is required: an env made with covariance=True takes the estimate and its "
                "covariance (estimate_to_action(x_hat, P))"
            )
        a_x = super().encode(x_hat)
        a_c = self.cov_action.encode(P)
        a_c = np.broadcast_to(a_c, (*a_x.shape[:-1], self.cov_action.size))
        return np.concatenate([a_x, a_c.astype(np.float32)], axis=-1)

    def _score(
        self, a_cov: FloatArray, state: FloatArray, x_hat: FloatArray, logdet_ref: Any
    ) -> tuple[FloatArray, FloatArray]:
        """NLL rewards and physical covariances of covariance entries ``a_cov`` (..., size)."""
        _, L = self.cov_action.factor(a_cov)
        P = (L @ np.swapaxes(L, -1, -2)) * self._scale_outer
        e_n = (state - x_hat) / self.x_scale
        return nll_reward(e_n, L, logdet_ref), P

    # --------------------------------------------------------------- steps
    def step(
        self, actions: NDArray[np.floating[Any]]
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Score (N, act_dim) actions; returns rewards, terminated, truncated, info; advances k."""
        n = self.n
        flat = self.rows * self.horizon + self.k
        a = np.minimum(np.maximum(np.asarray(actions, dtype=np.float64), -1.0), 1.0)
        rewards, terminated, truncated, info = super().step(a[:, :n])
        logdet_ref = self._logdet_ref.reshape(-1).take(flat)
        nll, info["P"] = self._score(a[:, n:], info["state"], info["x_hat"], logdet_ref)
        if self.reward_kind == "nll":
            rewards = nll
        return rewards, terminated, truncated, info

    def step_single(
        self, action: Any
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """:meth:`step` of a one-row core: one action (act_dim,), Python scalars."""
        k = self._single_k
        if k >= self._extend_at:
            self._extend()
        n = self.n
        a = self._single_action(action).astype(np.float64)
        x_hat = a[:n] * self.action_unit
        if self.residual:
            x_hat = x_hat + self._row_x_hat_ref[k]
        info = self._single_info(k)
        err = info["state"] - x_hat
        error_sq = float(err.dot(err))
        info["x_hat"] = x_hat
        info["error_sq"] = error_sq
        nll, info["P"] = self._score(a[n:], info["state"], x_hat, self._row_logdet_ref[k])
        reward = float(nll) if self.reward_kind == "nll" else -error_sq / info["mse_ref"]
        k_next = self._single_k = k + 1
        T = self.horizon
        obs = self._row_observations[k_next if k_next < T else T - 1].copy()
        return obs, reward, False, k_next >= T, info


def make_estimate_core(
    scenario: Scenario,
    num_envs: int,
    *,
    covariance: bool = False,
    reward: str = "mse",
    **kwargs: Any,
) -> EstimateCore:
    """The core of an Estimate env: :class:`EstimateCore`, or :class:`CovarianceEstimateCore`.

    ``covariance=True`` makes the actions carry the covariance and allows
    ``reward="nll"`` and the keywords of the parameterisation
    (:mod:`obsgym.envs.covariance`).
    """
    if _check_flag("covariance", covariance):
        return CovarianceEstimateCore(scenario, num_envs, reward=reward, **kwargs)
    if as_choice("reward", reward, REWARDS) != "mse":
        raise ValueError(
            f"reward={reward!r} needs covariance=True (the NLL scores the covariance the "
            "action reports); got covariance=False"
        )
    extra = [name for name in COVARIANCE_KWARGS if name in kwargs]
    if extra:
        raise ValueError(f"{', '.join(extra)} need covariance=True; got covariance=False")
    return EstimateCore(scenario, num_envs, **kwargs)
