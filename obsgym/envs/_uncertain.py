"""Per-episode references of scenarios with unknowns: the clairvoyant yardstick.

On an :class:`~obsgym.uncertain.UncertainScenario` every episode has its own
true plant, so the reference cannot be cached per mask pattern as in
:class:`~obsgym.envs._problem.EstimationProblem`. :class:`UncertainProblem`
keeps everything else of it and replaces two things:

- ``references``: ``mse_ref[k] = trace P[k|k]`` and ``x_hat_ref[k]`` of the
  **clairvoyant** time-varying Kalman filter, the one that knows the
  episode's true plant and noise (:func:`baselines.bank.bank_filter`: one
  batched Riccati recursion over the episodes' different matrices, started
  from the nominal prior ``(x0_mean, P0)`` the initial state is drawn from).
  ``K_ref`` stays the **nominal** filter's gain: it is what a Gain env's
  nominal observer needs to reproduce the nominal Kalman filter, and it
  reveals nothing about ``theta``;
- ``scales``: measured on a fixed probe of 64 episodes (``default_rng(0)``)
  of the family (fewer, at least 8, for horizons beyond 2048 steps), since the
  state variance depends on ``theta``.
"""

from __future__ import annotations

import numpy as np

from baselines.bank import bank_filter
from obsgym.envs._problem import EstimationProblem, References, Scales, _mask_groups
from obsgym.scenarios import Episode
from obsgym.uncertain import UncertainEpisode, UncertainScenario

__all__ = ["PROBE_EPISODES", "UncertainProblem", "probe_episodes"]

#: Episodes of the fixed probe the scales are measured on (at most).
PROBE_EPISODES = 64
#: ... and at least this many: horizons beyond ``PROBE_STEPS / PROBE_EPISODES`` have
#: fewer, so that the probe holds about ``PROBE_STEPS`` steps.
PROBE_EPISODES_MIN = 8
PROBE_STEPS = 2**17


def probe_episodes(horizon: int) -> int:
    """Episodes of the scale probe for ``horizon`` steps (64 up to 2048 steps)."""
    return max(PROBE_EPISODES_MIN, min(PROBE_EPISODES, PROBE_STEPS // horizon))


class UncertainProblem(EstimationProblem):
    """Scales and clairvoyant references of an :class:`~obsgym.uncertain.UncertainScenario`."""

    scenario: UncertainScenario

    def _scales(self) -> Scales:
        """RMS of state, sampled output and input over a fixed probe of the family."""
        ep = self.scenario.generate(np.random.default_rng(0), probe_episodes(self.horizon))
        x_var = np.mean(ep.x**2, axis=(0, 1))
        counts = np.maximum(ep.mask.sum(axis=(0, 1)), 1)
        y_var = np.sum(np.where(ep.mask, ep.y_clean**2, 0.0), axis=(0, 1)) / counts
        u_var = np.mean(ep.u**2, axis=(0, 1))
        return Scales(
            x=np.sqrt(np.maximum(x_var, 1e-12)),
            y=np.sqrt(np.maximum(y_var, 1e-12)),
            u=np.where(u_var > 1e-12, np.sqrt(np.maximum(u_var, 1e-12)), 1.0),
        )

    @property
    def mse_floor(self) -> float:
        """A lower bound of the clairvoyant ``mse_ref[k]`` over every episode of the prior.

        ``P[k|k-1] >= mu I`` with ``mu = min(lambda_min(P0), min_theta
        lambda_min(Q_theta))`` (``P[0|-1] = P0``, ``P[k|k-1] = A P A^T + Q >=
        Q``), and the information a step's measurements add is at most
        ``nu I``, ``nu = max_theta lambda_max(C^T R^-1 C)`` (fewer sampled
        channels add less), so ``P[k|k] >= (1 / mu + nu)^-1 I`` and ``trace
        P[k|k] >= n / (1 / mu + nu)``. The extremes over theta are taken from
        :meth:`~obsgym.uncertain.Prior.extreme_models` (the corners of a box
        prior, where these eigenvalues are extreme for the presets; the
        analytic bounds for random plants). If ``Q`` is singular the bound is
        0 and the floor falls back to half the smallest ``mse_ref`` of the
        scale probe (then an estimate, not a bound).
        """
        prior = self.scenario.prior
        assert prior is not None
        mu, nu = prior.information_bounds(self.plant)
        if mu > 0:
            return float(self.n / (1.0 / mu + nu))
        ep = self.scenario.generate(np.random.default_rng(0), probe_episodes(self.horizon))
        return 0.5 * float(self.references(ep).mse.min())

    def references(self, episode: Episode) -> References:
        """Clairvoyant ``x_hat_ref`` and ``mse_ref``; the nominal filter's gains as ``K_ref``."""
        if not isinstance(episode, UncertainEpisode):
            raise TypeError(
                f"episode must be an UncertainEpisode (with theta); got {type(episode).__name__}"
            )
        plant = self.plant
        models = self.scenario.models(episode.theta)
        res = bank_filter(models, plant.x0_mean, plant.P0, episode.y, episode.u, episode.mask)
        N, T = episode.x.shape[:2]
        K = np.empty((N, T, self.n, self.p))
        for rows in _mask_groups(episode.mask):
            K[rows] = self.covariances(episode.mask[rows[0]])[1]
        return References(x_hat=res.x_post, mse=res.mse, K=K)

    def posterior_covariances(self, episode: Episode) -> np.ndarray:
        """``P[k|k]`` (N, S, n, n) of the clairvoyant filter (``trace = mse_ref``)."""
        if not isinstance(episode, UncertainEpisode):
            raise TypeError(
                f"episode must be an UncertainEpisode (with theta); got {type(episode).__name__}"
            )
        plant = self.plant
        models = self.scenario.models(episode.theta)
        res = bank_filter(
            models, plant.x0_mean, plant.P0, episode.y, episode.u, episode.mask, covariances=True
        )
        assert res.P_post is not None
        return res.P_post
