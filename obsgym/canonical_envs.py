"""The literature's canonical linear task: ``obsgym/Canonical*`` and its rotated variant."""

from __future__ import annotations

from typing import Any

from obsgym.envs.estimate import EstimateEnv
from obsgym.envs.vector import EstimateVectorEnv

__all__ = ["CanonicalEstimateEnv", "make_estimate_env", "make_estimate_vector_env"]

_DOC = """
    ## Description

    The 2-state "linear canonical" model of KalmanNet (G. Revach, N. Shlezinger,
    X. Ni, A. L. Escoriza, R. J. G. van Sloun and Y. C. Eldar, IEEE Trans. Signal
    Processing 70, 2022): ``x[k+1] = F x[k] + w[k]``, ``y[k] = H x[k] + v[k]`` with
    ``F = [[1, 1], [0, 1]]``, ``H = I``, ``Q = q^2 I``, ``R = r^2 I`` and a known
    start ``x_0 = 0`` one step before the first measurement (obsgym's ``x[0] ~
    N(0, Q)`` is the papers' ``x_1``, ``P0 = Q``), ``T = 100`` by default
    (``horizon=``). The registered noise is the papers' ``1/r^2 = 0 dB``,
    ``nu = q^2 / r^2 = -20 dB`` (``q^2 = 0.01``, ``r^2 = 1``); other points of
    their grid: ``plant=obsgym.presets.canonical_plant(q2=..., r2=...)``.

    - ``obsgym/CanonicalEstimate-v0``: the model is known; 0 dB is its Kalman filter.
    - ``obsgym/CanonicalRotatedEstimate-v0``: the true ``H`` is the nominal one
      rotated by 10 degrees (``H R(10 deg)``, the papers' observation-model
      mismatch); the nominal filter ``kalman`` keeps ``H = I``, the reference
      (0 dB) is the clairvoyant filter of the true model. Their evolution-model
      mismatch ``F R(10 deg)`` is unstable (eigenvalues 1.457 and 0.686: over
      100 steps the state grows by about 1e16, beyond what the rewards can be
      normalised over); it is ``dataclasses.replace(obsgym.presets.scenario(
      "canonical"), prior=RotationPrior(angle_deg=(10, 10), matrix="A"),
      horizon=20)``.

    The papers' grid (``nu = -20 dB``, ``T = 100``) and the absolute MSE dB of the
    Kalman filter of the true model that obsgym computes for it (Riccati recursion):

    =============  ========  =========  ==================
    ``1/r^2`` dB   ``r2``    ``q2``     KF abs MSE dB
    =============  ========  =========  ==================
    -10            10        0.1        +2.68
    0 (default)    1         0.01       -7.32
    10             0.1       0.001      -17.32
    20             0.01      1e-4       -27.32
    30             0.001     1e-5       -37.32
    =============  ========  =========  ==================

    Reports give, beside the normalised MSE dB, the papers' **absolute MSE dB**:
    ``10 log10`` of the mean over episodes of ``(1 / (T n)) sum_k ||x[k] -
    x_hat[k]||^2``. For the Kalman filter of the true model its expectation is
    ``10 log10(mean_k trace P[k|k] / n)`` of the Riccati recursion.

    Spaces, rewards, ``info`` and arguments are those of
    :class:`obsgym.envs.estimate.EstimateEnv` (no Gain variant: on this random-walk
    plant float32 gain actions reproduce the reference filter only to about 4e-4).

    ## Version History

    - v0: initial release.
"""


class CanonicalEstimateEnv(EstimateEnv):
    __doc__ = _DOC


#: ``gym.make`` entry point of ``obsgym/Canonical*Estimate-v0``: the class itself, so that
#: Gymnasium reads its ``metadata`` (render modes) as for any class entry point.
make_estimate_env = CanonicalEstimateEnv


def make_estimate_vector_env(num_envs: int = 1, **kwargs: Any) -> EstimateVectorEnv:
    """Native vector entry point of ``obsgym/Canonical*Estimate-v0``."""
    return EstimateVectorEnv(num_envs, **kwargs)
