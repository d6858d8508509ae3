"""Gain environment: the agent outputs the observer gain ``K_k``; the env runs the observer."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from obsgym.envs._base import SingleEnvBase
from obsgym.envs._core import GainCore
from obsgym.envs.observer import GainLayout, ObserverStep, gain_layout, observer_step

__all__ = ["GainEnv"]


class GainEnv(SingleEnvBase):
    """
    ## Description

    The same plants and episodes as :class:`~obsgym.envs.estimate.EstimateEnv`,
    but the env runs the observer and the agent chooses its gain:

        x_hat[k|k]   = x_hat[k|k-1] + K_k S_k (y[k] - C x_hat[k|k-1])
        x_hat[k+1|k] = A x_hat[k|k] + B u[k]

    ``S_k`` zeroes the columns of unsampled sensors. The constant policy
    ``K_k = K_kf`` reproduces the steady-state Kalman filter and the policy
    ``gain_to_action(info["K_ref"])`` the time-varying one, exactly (to the
    float32 rounding of the action): ``info["K_ref"]``, after ``reset()`` and
    after ``step()``, is the reference gain of the step the returned
    observation belongs to. A clever time-varying policy can reject outliers
    (it sees the innovation first).

    ## Action Space

    ``Box(-1, 1, (n * p,), float32)``: the gain in normalised units, row-major
    ``(n, p)``; ``K = diag(x_scale) (gain_scale * action) diag(1 / y_scale)``,
    plus the reference Kalman gain ``K_ref[k]`` when ``residual=True``. Actions
    outside the box are clipped; NaN, infinite or non-real (complex) actions
    raise ``ValueError``, a wrong size raises ``DimensionError``.
    :meth:`gain_to_action` maps a physical gain to its action. ``gain_scale``
    is at most ``problem.gain_scale_max`` (about 1e35 or more on the
    registered ids), beyond which the float32 action of the reference gain
    would underflow.

    ## Observation Space

    ``Box(-1000, 1000, (history * (2 p + n + m) + M' + n',), float32)``. For each
    of the last ``history`` steps, newest first: the normalised innovation
    ``(y[k] - C x_hat[k|k-1]) / y_scale`` (0 on unsampled channels), the
    sampling mask, the normalised prior estimate ``x_hat[k|k-1] / x_scale`` and
    the normalised input ``u[k] / u_scale``. Then the one-hot sampling phase
    (when ``M > 1``) and, with ``reference_in_obs=True``, the reference estimate
    ``x_hat_ref[k] / x_scale``. Entries are clipped to +-1000.

    ## Rewards

    ``-||x[k] - x_hat[k|k]||^2 / mse_ref[k]`` as in the estimate env (-1 per
    step on average for the Kalman filter under Gaussian noise). If the
    estimate diverges (non-finite, or ``||(x - x_hat) / x_scale||^2 >
    divergence_threshold``) the episode terminates with the bounded reward
    ``-divergence_penalty * (horizon - k)``.

    The default penalty makes diverging cost more than any continuation that
    does not diverge: a step that does not diverge has ``||x - x_hat||^2 <=
    divergence_threshold * max(x_scale)^2`` and ``mse_ref[k] >= mse_floor``
    (``min_k trace P[k|k]`` of the Kalman filter sampling every channel, a
    lower bound over all mask sequences), so it costs at most
    ``max_step_cost = divergence_threshold * max(x_scale)^2 / mse_floor``;
    the default ``divergence_penalty = 2 * max_step_cost`` per remaining step
    exceeds what the remaining ``horizon - k`` steps can cost. Both are
    attributes of ``env.unwrapped.core``. A smaller explicit penalty can make
    diverging pay.

    ## Starting State

    As the estimate env; the observer starts from ``x_hat[0|-1] = x0_mean``.

    ## Episode End

    Termination on divergence; truncation after ``horizon`` steps. The
    registered ids' specs declare ``max_episode_steps = horizon``, so
    ``gym.make`` adds ``TimeLimit(horizon)``; an episode lasts
    ``min(horizon, max_episode_steps)`` steps, so a longer ``horizon=`` needs
    ``max_episode_steps=`` too (the same value, or ``-1``).

    ## Arguments

    Those of :class:`~obsgym.envs.estimate.EstimateEnv` (without
    ``action_scale``) plus ``gain_scale=2.0`` (half-width of the action box in
    normalised gain units), ``divergence_threshold=1e6`` and
    ``divergence_penalty=None`` (derived, see Rewards); both are refused when a reward
    could overflow (``divergence_penalty * horizon`` and the largest step cost stay
    finite). ``render_mode`` and ``horizon`` are as there. ``info`` has the keys of the
    estimate env; ``x_hat`` is the observer's ``x_hat[k|k]``, ``K`` the applied gain
    ``K_k`` and ``diverged`` the divergence flag. As there, the info of step
    ``k`` describes step ``k`` (``state``, ``x_hat_ref``, ``mse_ref``, ...)
    except the reference-action keys: ``K_ref`` is ``K_ref[k + 1]``, the gain
    for the next action (``K_ref[k]`` is the previous info's ``K_ref``); after
    the last step, whose observation repeats, ``K_ref[T - 1]``.

    ## Version History

    - v1 (``obsgym/Robust*`` only): the sinusoid "at the Kalman error peak" is placed at
      the peak of the error system driven by the scaled disturbances ``G sqrt(Q) w``,
      ``D sqrt(R) v``. Earlier versions were removed before the first release.
    - v0: initial release. ``info["K_ref"]`` is the reference gain of the next step,
      ``info["x_hat_ref_next"]`` the next step's reference estimate; the default
      ``divergence_penalty`` is derived (see Rewards); specs declare
      ``max_episode_steps``.

    ## Example

    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import obsgym
    >>> env = gym.make("obsgym/LTIGain-v0")
    >>> obs, info = env.reset(seed=0)
    >>> a = env.unwrapped.gain_to_action(info["K_ref"])  # the Kalman filter's own gain
    >>> obs, reward, terminated, truncated, info = env.step(a)
    >>> bool(np.allclose(info["x_hat"], info["x_hat_ref"]))
    True
    """

    core_class = GainCore

    def gain_to_action(self, K: Any) -> NDArray[np.float32]:
        """The action that applies the filter-form gain ``K`` (n, p) at the current step."""
        return self.core.encode(np.asarray(K, dtype=np.float64)[None])[0]

    # -- the public view of the observer (obsgym.envs.observer): what wrappers read
    def observer_step(self) -> ObserverStep:
        """The observer at the current step, before the action (batch axis of length 1)."""
        core = self.core
        assert isinstance(core, GainCore)
        if core.ep is None:
            raise RuntimeError("reset() must be called before observer_step()")
        return observer_step(core, core._row_x_prior, core._row_innov)

    @property
    def gain_layout(self) -> GainLayout:
        """Plant, scales, observation slots and penalty of this env (fixed per env)."""
        if not hasattr(self, "_gain_layout"):
            self._gain_layout = gain_layout(self.core)
        return self._gain_layout
