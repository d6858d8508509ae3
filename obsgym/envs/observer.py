"""The public view of a Gain env's observer: what a gate or a transform may read.

A Gain env runs the observer ``x_hat[k|k] = x_hat[k|k-1] + K_k (y[k] - C x_hat[k|k-1])``
with the agent's gain. Wrappers that act on that observer (a chi-square gate, an
observation transform, a residual-learning baseline) need, at step ``k`` before
the action, the prior estimate, the sample and its innovation, and the
observer's fixed layout (scales, observation slots). :class:`ObserverStep` and
:class:`GainLayout` are that view, in physical units, read through
:meth:`obsgym.envs.gain.GainEnv.observer_step` / ``.gain_layout`` (and the same
members of the native :class:`~obsgym.envs.vector.GainVectorEnv`), so a wrapper
works on ``gym.make`` envs under any VecEnv and on the native vector env alike.

Arrays carry a leading batch axis ``N`` (1 for a single env). The reference
filter's covariance is not part of the view: the references of the Outlier and
Robust ids are not Kalman filters with the plant's noise (covariance-matched,
H-infinity); :attr:`GainLayout.innovation_cov` is the steady-state Kalman
innovation covariance of the plant, all channels sampled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines import kalman_steady_state

__all__ = ["GainLayout", "ObserverStep", "gain_layout", "observer_step"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ObserverStep:
    """The observer at step ``k``, before the action (physical units; batch axis ``N``).

    Attributes
    ----------
    k : ndarray of int, shape (N,)
        The step of the sample about to be filtered (``horizon`` once an episode ended).
    phase : ndarray of int, shape (N,)
        The sampling phase of step ``k`` (``(start + k) mod M``).
    x_prior : ndarray, shape (N, n)
        ``x_hat[k|k-1]``, the observer's prior estimate.
    y : ndarray, shape (N, p)
        The measurement ``y[k]`` (outliers included; 0 on unsampled channels).
    mask : ndarray of bool, shape (N, p)
        Sampled channels at step ``k``.
    innovation : ndarray, shape (N, p)
        ``y[k] - C x_hat[k|k-1]`` on sampled channels, 0 elsewhere.
    u : ndarray, shape (N, m)
        The known input ``u[k]`` (it drives ``x[k+1]``).
    K_ref : ndarray, shape (N, n, p)
        The reference gain of step ``k`` (what ``residual=True`` adds to the action's gain).
    """

    k: NDArray[np.int64]
    phase: NDArray[np.int64]
    x_prior: FloatArray
    y: FloatArray
    mask: NDArray[np.bool_]
    innovation: FloatArray
    u: FloatArray
    K_ref: FloatArray


@dataclass(frozen=True)
class GainLayout:
    """What does not change during an episode of a Gain env.

    Attributes
    ----------
    n, p, m, horizon, history, period : int
    A, B, C : ndarray, shapes (n, n), (n, m), (p, n)
        The plant (the observer's model).
    x_scale, y_scale : ndarray, shapes (n,), (p,)
        The normalisation of states and outputs.
    gain_unit : ndarray, shape (n, p)
        ``K = gain_unit * action`` elementwise (plus ``K_ref`` with ``residual=True``).
    residual : bool
    innovation_index : ndarray of int, shape (history * p,)
        Positions in the observation of the normalised innovations
        ``innovation / y_scale``, every history frame (newest first).
    innovation_cov : ndarray, shape (p, p)
        ``C P C^T + R`` of the plant's steady-state Kalman filter (all channels sampled).
    divergence_penalty : float
        A diverged episode ends with ``-divergence_penalty * (horizon - k)``.
    """

    n: int
    p: int
    m: int
    horizon: int
    history: int
    period: int
    A: FloatArray
    B: FloatArray
    C: FloatArray
    x_scale: FloatArray
    y_scale: FloatArray
    gain_unit: FloatArray
    residual: bool
    innovation_index: NDArray[np.int64]
    innovation_cov: FloatArray
    divergence_penalty: float


def observer_step(core: Any, x_prior: FloatArray, innovation: FloatArray) -> ObserverStep:
    """The :class:`ObserverStep` of a :class:`~obsgym.envs._core.GainCore`'s rows (copies).

    ``x_prior`` and ``innovation`` (N, n) and (N, p) are the core's current
    ones (its batched state, or the one-row path's for a single env).
    """
    ep, refs = core.ep, core.refs
    if ep is None or refs is None:
        raise RuntimeError("reset() must be called before observer_step()")
    k = np.asarray(core.k, dtype=np.int64).copy()
    kk = np.minimum(k, core.horizon - 1)
    rows = core.rows
    return ObserverStep(
        k=k,
        phase=np.asarray((ep.start + k) % core.period, dtype=np.int64),
        x_prior=np.array(x_prior, dtype=np.float64).reshape(core.num_envs, core.n),
        y=ep.y[rows, kk].astype(np.float64),
        mask=ep.mask[rows, kk].astype(bool),
        innovation=np.array(innovation, dtype=np.float64).reshape(core.num_envs, core.p),
        u=ep.u[rows, kk].astype(np.float64),
        K_ref=np.array(refs.K[rows, kk], dtype=np.float64),
    )


def gain_layout(core: Any) -> GainLayout:
    """The :class:`GainLayout` of a :class:`~obsgym.envs._core.GainCore`."""
    plant = core.scenario.plant
    design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
    S = plant.C @ design.P_prior @ plant.C.T + plant.measurement_cov
    p, f = core.p, core.frame_size
    index = (np.arange(core.history)[:, None] * f + np.arange(p)[None, :]).ravel()
    return GainLayout(
        n=core.n,
        p=p,
        m=core.m,
        horizon=core.horizon,
        history=core.history,
        period=core.period,
        A=np.array(core.A, dtype=np.float64),
        B=np.array(core.B, dtype=np.float64),
        C=np.array(core.C, dtype=np.float64),
        x_scale=np.array(core.x_scale, dtype=np.float64),
        y_scale=np.array(core.y_scale, dtype=np.float64),
        gain_unit=np.array(core.gain_unit, dtype=np.float64),
        residual=bool(core.residual),
        innovation_index=index.astype(np.int64),
        innovation_cov=np.asarray(S, dtype=np.float64),
        divergence_penalty=float(core.divergence_penalty),
    )
