"""Estimate environment: the agent outputs the state estimate ``x_hat[k|k]``."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from obsgym.envs._base import SingleEnvBase
from obsgym.envs._core import EstimateCore
from obsgym.envs._covariance_core import make_estimate_core
from obsgym.scenarios import Scenario

__all__ = ["EstimateEnv"]


class EstimateEnv(SingleEnvBase):
    """
    ## Description

    A discrete-time LTI plant ``x[k+1] = A x[k] + B u[k] + G w[k]`` is observed
    through ``y[k] = S_k (C x[k] + D v[k]) + outliers``, where ``S_k`` masks the
    sensors not sampled at step ``k`` (multirate schedules, dropout). At every
    step the agent has seen ``y[0..k]`` and the known inputs ``u[0..k]`` and
    outputs its estimate ``x_hat[k|k]`` of the hidden state. The action never
    changes the plant: the whole episode is drawn at reset.

    ## Action Space

    ``Box(-1, 1, (n,), float32)``: the estimate in normalised units,
    ``x_hat = action_scale * x_scale * action`` (plus the reference estimate
    ``x_hat_ref[k]`` when ``residual=True``). ``x_scale`` is the square root of
    the noise-driven state variance. Actions outside the box are clipped; NaN,
    infinite or non-real (complex) actions raise ``ValueError``, a wrong shape
    raises ``DimensionError``.

    With ``covariance=True``: ``Box(-1, 1, (n + n (n + 1) / 2,), float32)``, the
    estimate as above followed by the entries of the reported error covariance
    ``P`` (log-spaced standard deviations, then bounded partial correlations, in
    state-scale units; the map and its bounds: :mod:`obsgym.envs.covariance`).
    Every action of the box gives a symmetric positive definite ``P``.

    ## Observation Space

    ``Box(-1000, 1000, (history * (2 p + m) + M' + n',), float32)``. For each of the
    last ``history`` steps, newest first: the normalised measurement
    ``y[k] / y_scale`` (0 on unsampled channels), the sampling mask (0/1) and the
    normalised input ``u[k] / u_scale``; steps before 0 are all zeros. Then the
    one-hot sampling phase ``(start + k) mod M`` (only when the frame period
    ``M > 1``) and, when ``reference_in_obs=True``, the reference estimate
    ``x_hat_ref[k] / x_scale`` (``n' = n``). Entries are clipped to +-1000; the
    true state is never observed.

    ## Rewards

    ``-||x[k] - x_hat[k|k]||^2 / mse_ref[k]``, where ``mse_ref[k]`` is the
    trace of ``P[k|k]`` of the covariance-matched time-varying Kalman filter
    started from the initial-state prior: an agent that matches the Kalman
    filter earns -1 per step on average under Gaussian noise.

    ## Starting State

    ``x[0] ~ N(x0_mean, P0)`` of the plant; noises, inputs, masks and outliers
    are drawn from the env's ``np_random`` at reset.

    ## Episode End

    Truncation after ``horizon`` steps; the episode never terminates. The
    registered ids' specs declare ``max_episode_steps = horizon``, so
    ``gym.make`` adds ``TimeLimit(horizon)``; an episode lasts
    ``min(horizon, max_episode_steps)`` steps, so a longer ``horizon=`` needs
    ``max_episode_steps=`` too (the same value, or ``-1``).

    ## Arguments

    ``gym.make("obsgym/LTIEstimate-v0", scenario=None, plant=None, schedule=None,
    horizon=None, process_noise=None, measurement_noise=None, outliers=None,
    excitation=None, history=1, reference_in_obs=False, residual=False,
    action_scale=6.0, covariance=False, reward="mse", std_min=1e-6, std_max=10.0,
    corr_max=0.9999, render_mode=None)``

    - ``scenario``: an :class:`obsgym.scenarios.Scenario` or a preset name.
    - ``plant``, ``schedule``, ``horizon``, ``process_noise``,
      ``measurement_noise``, ``outliers``, ``excitation``: replace the
      scenario's fields (``plant`` may be a preset name of ``obsgym.plants``).
    - ``history``: number of past steps in the observation (``1`` for recurrent policies).
    - ``reference_in_obs``: put the reference estimate in the observation.
    - ``residual``: the action is a correction around the reference estimate.
    - ``action_scale``: half-width of the action box in state-scale units, at most
      ``1e6`` (so every reward is finite).
    - ``covariance``: the action also reports the error covariance (Action Space).
    - ``reward``: ``"mse"`` (the default) or ``"nll"`` (needs ``covariance=True``).
    - ``std_min``, ``std_max``, ``corr_max``: bounds of the covariance entries (only
      with ``covariance=True``): standard deviations in ``[std_min, std_max]`` state
      scales, partial correlations in ``[-corr_max, corr_max]``.
    - ``horizon``: at most ``100_000`` steps (``obsgym.envs._problem.MAX_HORIZON``).
    - ``render_mode``: ``"rgb_array"`` (a frame of the episode so far: true state,
      the agent's and the reference estimate, samples and outliers; see
      :mod:`obsgym.envs.render`), ``"ansi"`` (a line of text) or ``None``.

    ``info`` (physical units) of step ``k``: ``k``, ``state`` (x[k]), ``x_hat``
    (the decoded action), ``x_hat_ref`` (the reference estimate of step ``k``),
    ``mse_ref``, ``mask``, ``outlier`` (which samples are outliers),
    ``disturbance`` (``[w[k], v[k]]``) and ``error_sq``; then the
    reference-action keys, which belong to the step of the returned
    observation (the next action): ``K_ref`` (the reference Kalman gain,
    filter form, of step ``k + 1``) and ``x_hat_ref_next`` (the reference
    estimate of step ``k + 1``: ``estimate_to_action(info["x_hat_ref_next"])``
    is the reference estimator's action). After the last step (truncation),
    whose returned observation repeats that of step ``T - 1``, they are those
    of step ``T - 1``. At reset every key describes step 0 (without
    ``x_hat``, ``error_sq``). With ``covariance=True`` also ``P_ref`` (the
    reference filter's ``P[k|k]`` of step ``k``, ``trace = mse_ref``; at reset
    too), ``P_ref_next`` (a reference-action key, as ``x_hat_ref_next``: the
    ``P_ref`` of step ``k + 1``, step 0's at reset, so
    ``estimate_to_action(info["x_hat_ref_next"], info["P_ref_next"])`` is the
    reference's next action) and ``P`` (the decoded covariance; steps only).

    ## Version History

    - v1 (``obsgym/Robust*`` only): the sinusoid "at the Kalman error peak" is placed at
      the peak of the error system driven by the scaled disturbances ``G sqrt(Q) w``,
      ``D sqrt(R) v``. Earlier versions were removed before the first release.
    - v1 (``obsgym/RandomPlantEstimate`` only): the random plants are drawn in
      observability canonical form (scenario ``random_plant_observable``), so the data
      identify the state. Earlier versions were removed before the first release.
    - v1 (``obsgym/RandomPlantEstimate`` only): ``n``, ``m``, ``p`` and
      ``spectral_radius`` are arguments (:mod:`obsgym.random_plant_envs`); without
      them the episodes are unchanged.
    - v0: initial release. ``info["K_ref"]`` is the reference gain of the next step and
      ``info["x_hat_ref_next"]`` the next step's reference estimate; specs declare
      ``max_episode_steps``.

    ## Example

    >>> import gymnasium as gym
    >>> import numpy as np
    >>> import obsgym  # registers the ids
    >>> env = gym.make("obsgym/LTIEstimate-v0", history=4)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((12,), dtype('float32'))
    >>> a = env.unwrapped.estimate_to_action(info["x_hat_ref"])
    >>> obs, reward, terminated, truncated, info = env.step(a)
    >>> bool(np.allclose(info["x_hat"], info["x_hat_ref"])), terminated, truncated
    (True, False, False)
    """

    core_class = EstimateCore

    @classmethod
    def _make_core(cls, scenario: Scenario, num_envs: int, **kwargs: Any) -> Any:
        """:func:`~obsgym.envs._covariance_core.make_estimate_core` (``covariance=`` picks)."""
        return make_estimate_core(scenario, num_envs, **kwargs)

    def estimate_to_action(self, x_hat: Any, P: Any = None) -> NDArray[np.float32]:
        """The action that makes the env score ``x_hat`` (n,) at the current step.

        With ``covariance=True`` the action also reports the covariance ``P``
        (n, n), required there and refused otherwise.
        """
        x = np.asarray(x_hat, dtype=np.float64)[None]
        if P is None and not self.covariance:
            return self.core.encode(x)[0]
        if not self.covariance:
            raise TypeError("P is only taken by an env made with covariance=True")
        return self.core.encode(x, None if P is None else np.asarray(P, dtype=np.float64)[None])[0]

    @property
    def covariance(self) -> bool:
        """Whether the actions carry the covariance (``covariance=True``)."""
        return hasattr(self.core, "cov_action")
