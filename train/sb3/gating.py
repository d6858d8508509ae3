"""The arithmetic of obsgym's transforms (:mod:`train.sb3.transforms`), on batches of rows.

The transforms read the env's observer view (:mod:`obsgym.envs.observer`) and compute
with the functions and the :class:`Chi2GateFilter` here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.stats
from numpy.typing import NDArray

from baselines.kalman_filters import masked_update
from baselines.robust import GATE_PROBABILITY, RobustKalmanFilter
from obsgym.envs.observer import GainLayout, ObserverStep
from obsgym.reference import available_estimators
from train.errors import ConfigError

__all__ = [
    "REWARD_KINDS",
    "Chi2GateFilter",
    "check_reward_transform",
    "innovation_log",
    "innovation_scale",
    "transform_rewards",
]

FloatArray = NDArray[np.float64]

REWARD_KINDS = ("log", "clip", "scale")


def check_reward_transform(kind: Any, value: Any) -> tuple[str, float]:
    """The validated ``(kind, value)`` of a reward transform."""
    if kind not in REWARD_KINDS:
        raise ConfigError(
            f"reward_transform type must be one of {', '.join(REWARD_KINDS)}; got {kind!r}"
        )
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if not (np.isfinite(number) and number > 0):
        raise ConfigError(f"reward_transform value must be a positive number; got {value!r}")
    return str(kind), number


def _compress(kind: str, value: float, r: FloatArray) -> FloatArray:
    if kind == "log":
        return np.asarray(-np.log1p(np.maximum(-r, 0.0)))
    if kind == "clip":
        return np.maximum(r, -value)
    return value * r


def transform_rewards(
    kind: str,
    value: float,
    rewards: Any,
    diverged: Any = None,
    penalty: float | None = None,
) -> NDArray[np.float32]:
    """Rewards (N,) through a monotone transform; a divergence lump per remaining step.

    A Gain env ends a diverged episode with ``-penalty * (horizon - k)``: rows flagged
    ``diverged`` (terminated with a negative reward) get ``(horizon - k) * f(-penalty)``.
    """
    r = np.asarray(rewards, dtype=np.float64)
    out = _compress(kind, value, r)
    if penalty is not None and diverged is not None:
        lump = np.asarray(diverged, dtype=bool) & (r < 0)
        if lump.any():
            remaining = -r[lump] / penalty
            out = np.array(out, copy=True)
            out[lump] = remaining * _compress(kind, value, np.array([-penalty]))[0]
    return np.asarray(out, dtype=np.float32)


def innovation_scale(layout: GainLayout) -> FloatArray:
    """The steady-state innovation standard deviations in observation units, per slot."""
    sigma = np.sqrt(np.diag(layout.innovation_cov)) / layout.y_scale
    return np.asarray(np.tile(sigma, layout.history), dtype=np.float64)


def innovation_log(obs: Any, index: NDArray[np.int64], scale: FloatArray) -> NDArray[np.float32]:
    """Innovation slots whitened and log-compressed: ``sign(z) log(1 + |z|)``.

    ``z = obs[..., index] / scale``; the other entries are unchanged (any leading shape).
    """
    out = np.array(obs, dtype=np.float32, copy=True)
    z = out[..., index] / scale
    out[..., index] = np.sign(z) * np.log1p(np.abs(z))
    return out


class Chi2GateFilter:
    """The covariance recursion and statistics of the chi-square gate, for ``N`` observers.

    The scheme is :class:`train.sb3.transforms.Chi2GateT`'s. The estimate is the env's
    (:class:`~obsgym.envs.observer.ObserverStep`); this object keeps the gated filter's
    covariance ``P`` (N, n, n), the current step's gate and, for the residual reward, a
    shadow ``robust_chi2`` (prior, covariance, posterior) the actions never reach.

    Parameters
    ----------
    scenario : Scenario
        The env's scenario (its estimators name the baseline).
    num_envs : int
    baseline : str
        A chi-square channel-gated :class:`~baselines.robust.RobustKalmanFilter`.
    dead_zone : float
        In ``[0, 1)``.
    reward : {"env", "residual"}
    """

    def __init__(
        self,
        scenario: Any,
        num_envs: int,
        baseline: str = "robust_chi2",
        dead_zone: float = 0.0,
        reward: str = "env",
    ) -> None:
        specs = available_estimators(scenario)
        if baseline not in specs:
            raise ConfigError(
                f"action_transform chi2_gate: baseline must be one of {', '.join(specs)}; "
                f"got {baseline!r}"
            )
        f = specs[baseline].build()
        if not (isinstance(f, RobustKalmanFilter) and f.method == "chi2" and f.gating == "channel"):
            raise ConfigError(
                f"action_transform chi2_gate: {baseline} is not a chi-square channel-gated "
                "RobustKalmanFilter"
            )
        self.dead_zone = float(dead_zone)
        if not (0.0 <= self.dead_zone < 1.0):
            raise ConfigError(
                f"action_transform chi2_gate: dead_zone must be in [0, 1); got {dead_zone!r}"
            )
        if reward not in ("env", "residual"):
            raise ConfigError(
                f"action_transform chi2_gate: reward must be 'env' or 'residual'; got {reward!r}"
            )
        self.residual_reward = reward == "residual"
        self.filter, self.baseline = f, baseline
        self.num_envs = int(num_envs)
        self.n, self.p = f.A.shape[0], f.C.shape[0]
        self.threshold = float(
            f.threshold if f.threshold is not None else scipy.stats.chi2.ppf(GATE_PROBABILITY, 1)
        )
        self._R_half = np.linalg.cholesky(f.R)
        N, n = self.num_envs, self.n
        self.P = np.broadcast_to(f.P0, (N, n, n)).copy()
        self.gate = np.ones((N, self.p), dtype=bool)
        self._xs = np.zeros((N, n))
        self._Ps = self.P.copy()
        self._xs_post = np.zeros((N, n))

    def reset_rows(self, rows: NDArray[np.int64], x_prior: FloatArray) -> None:
        """Start new episodes on ``rows`` (the observer's prior ``x_prior`` (len(rows), n))."""
        self.P[rows] = self.filter.P0
        self._Ps[rows] = self.filter.P0
        self._xs[rows] = x_prior

    def _gated(
        self, x: FloatArray, P: FloatArray, y: FloatArray, mask: NDArray[np.bool_]
    ) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
        """The gate (N, p), innovations and whitened innovations ``z`` of priors ``x``, ``P``."""
        C, R = self.filter.C, self.filter.R
        nu = (y - x @ C.T) * mask
        S = np.einsum("ij,njk,lk->nil", C, P, C) + R
        z = nu / np.sqrt(np.diagonal(S, axis1=1, axis2=2))
        return mask & (z**2 <= self.threshold), nu, z

    def statistics(self, step: ObserverStep) -> FloatArray:
        """The gate's ``log(1 + |z|)`` and leave-one-out ``log(1 + |z_loo|)``, (N, 2 p).

        Sets the gate of the current step.
        """
        C, R = self.filter.C, self.filter.R
        mask = step.mask
        gate, nu, z = self._gated(step.x_prior, self.P, step.y, mask)
        loo = np.zeros_like(z)
        for i in range(self.p):
            others = gate.copy()
            others[:, i] = False
            K, P_i = masked_update(self.P, C, R, others)
            resid = nu[:, i] - np.einsum("nj,nj->n", (K.transpose(0, 2, 1) @ C[i]), nu * others)
            var = np.einsum("j,njk,k->n", C[i], P_i, C[i]) + R[i, i]
            loo[:, i] = resid / np.sqrt(var) * mask[:, i]
        self.gate = gate
        return np.asarray(np.log1p(np.abs(np.concatenate([z, loo], axis=1))))

    def weights(self, actions: Any) -> FloatArray:
        """Per-sensor weights (N, p) in [0, 1] of actions (N, p) at the current step."""
        a = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1), -1.0, 1.0)
        h = np.clip((1.0 + a) / (1.0 - self.dead_zone), 0.0, 1.0)
        return np.asarray(self.gate * h)

    def gains(self, actions: Any) -> FloatArray:
        """The gains (N, n, p) of the weighted update; advances ``P``."""
        f = self.filter
        w = self.weights(actions)
        used = w > 0.0
        inv = np.where(used, 1.0 / np.where(used, w, 1.0), 1.0)
        R_w = (self._R_half[None] * inv[:, None, :]) @ self._R_half.T[None]
        K, P_post = masked_update(self.P, f.C, R_w, used)
        P = f.A @ P_post @ f.A.T + f.W
        self.P = 0.5 * (P + np.swapaxes(P, 1, 2))
        return K

    def shadow_update(self, step: ObserverStep) -> None:
        """Filter the current samples with the shadow ``robust_chi2``; advance its prior."""
        f = self.filter
        gate, nu, _ = self._gated(self._xs, self._Ps, step.y, step.mask)
        K, P_post = masked_update(self._Ps, f.C, f.R, gate)
        self._xs_post = self._xs + np.einsum("nij,nj->ni", K, nu * gate)
        self._xs = self._xs_post @ f.A.T + step.u @ f.B.T
        P = f.A @ P_post @ f.A.T + f.W
        self._Ps = 0.5 * (P + np.swapaxes(P, 1, 2))

    def shadow_reward(self, state: FloatArray, mse_ref: FloatArray) -> FloatArray:
        """``||x - x_hat_chi2||^2 / mse_ref`` of the step :meth:`shadow_update` filtered."""
        err = np.asarray(state, dtype=np.float64) - self._xs_post
        return np.asarray(np.einsum("ij,ij->i", err, err) / np.asarray(mse_ref, dtype=np.float64))
