"""The estimators that apply to a scenario with unknowns (:mod:`obsgym.uncertain`).

:func:`uncertain_estimators` is what :func:`obsgym.reference.available_estimators`
returns for an :class:`~obsgym.uncertain.UncertainScenario`:

==================  =========================================================  ===============
name                what                                                       applies to
==================  =========================================================  ===============
``kalman``          time-varying Kalman filter of the nominal model            a nominal model
``kalman_oracle``   the clairvoyant filter (knows theta): a **bound**, not     every family
                    implementable; ``build(theta=...)``
``mmae``            bank of Kalman filters over a theta grid, Bayesian         box priors
                    weights, switching probability 1e-4
``kalman_adaptive`` Sage-Husa adaptive Kalman filter (Q, R factors)            NoiseScalePrior
``kalman_tuned``    one Kalman filter with model and noise fitted to the MSE   a nominal model
                    of training episodes (Greenberg et al. 2023)
``window_ls``       least-squares linear estimator on a window of [y, mask,    every family
                    u] (no model)
==================  =========================================================  ===============

The fitted estimators train on :data:`FIT_EPISODES` episodes seeded
``FIT_SEED + i`` (episode ``i`` is what ``reset(seed=FIT_SEED + i)`` draws),
disjoint from the report seeds (``train.config.REPORT_SEED`` = 10000 onwards)
and from the training seeds of agents (small integers). Their ``build()``
fits, so the design time callers measure is the fitting time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from baselines.bank import bank_filter
from obsgym.uncertain import (
    NoiseScalePrior,
    RandomPlantPrior,
    UncertainEpisode,
    UncertainScenario,
)

__all__ = [
    "FIT_EPISODES",
    "FIT_SEED",
    "MMAE_GRID",
    "oracle_estimates",
    "training_episodes",
    "uncertain_estimators",
]

FloatArray = NDArray[np.float64]
Model = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]

#: First seed of the training episodes of the fitted baselines.
FIT_SEED = 5_000_000
#: Training episodes of the fitted baselines.
FIT_EPISODES = 300
#: Default grid of the multiple-model bank: points per coordinate of theta.
MMAE_GRID = 7


def training_episodes(
    scenario: UncertainScenario, n: int = FIT_EPISODES, seed: int = FIT_SEED
) -> UncertainEpisode:
    """The episodes ``reset(seed=seed + i)``, ``i < n``, of an env on ``scenario``."""
    rngs = [seeding.np_random(seed + i)[0] for i in range(n)]
    return scenario.generate_each(rngs)


def oracle_estimates(scenario: UncertainScenario, episode: UncertainEpisode) -> FloatArray:
    """The clairvoyant filter's ``x_hat[k|k]`` (N, T, n) on episodes with known ``theta``."""
    plant = scenario.plant
    models = scenario.models(episode.theta)
    return bank_filter(models, plant.x0_mean, plant.P0, episode.y, episode.u, episode.mask).x_post


def uncertain_estimators(scenario: UncertainScenario) -> dict[str, Any]:
    """Name -> :class:`~obsgym.reference.EstimatorSpec` for a scenario with unknowns."""
    from baselines.kalman_filters import KalmanFilter
    from obsgym.reference import EstimatorSpec

    prior = scenario.prior
    assert prior is not None
    plant = scenario.plant
    has_model = not isinstance(prior, RandomPlantPrior)
    specs: dict[str, EstimatorSpec] = {}

    def add(
        name: str, description: str, build: Callable[..., Any], implementable: bool = True
    ) -> None:
        specs[name] = EstimatorSpec(name, "filter", description, build, implementable=implementable)

    def kalman_of(models: Any, i: int = 0) -> KalmanFilter:
        return KalmanFilter(
            models.A[i],
            models.B[i],
            models.C[i],
            models.W[i],
            models.V[i],
            x0=plant.x0_mean,
            P0=plant.P0,
        )

    if has_model:
        add(
            "kalman",
            "time-varying Kalman filter of the nominal model (theta unknown)",
            lambda phase=0: plant.kalman_filter(),
        )

    def oracle(phase: int = 0, theta: Any = None) -> KalmanFilter:
        if theta is None:
            raise ValueError(
                "theta must be given to build kalman_oracle (it knows the episode's unknowns: "
                "a bound, not an implementable estimator); got None"
            )
        return kalman_of(scenario.models(np.atleast_2d(np.asarray(theta, dtype=np.float64))))

    add(
        "kalman_oracle",
        "clairvoyant Kalman filter (knows theta): a bound, not ranked",
        oracle,
        False,
    )

    if has_model:

        def mmae(
            phase: int = 0, grid_size: Any = MMAE_GRID, switch_probability: float = 1e-4
        ) -> Any:
            from baselines.mmae import MultipleModelFilter

            grid = prior.grid(grid_size)
            return MultipleModelFilter(
                scenario.models(grid),
                plant.x0_mean,
                plant.P0,
                switch_probability=switch_probability,
            )

        add(
            "mmae",
            f"bank of Kalman filters on a {MMAE_GRID}-per-axis theta grid, Bayesian weights, "
            "switching probability 1e-4",
            mmae,
        )

    if isinstance(prior, NoiseScalePrior):

        def adaptive(phase: int = 0) -> Any:
            from baselines.adaptive import AdaptiveKalmanFilter

            lo = min(prior.q_db[0], prior.r_db[0])
            hi = max(prior.q_db[1], prior.r_db[1])
            return AdaptiveKalmanFilter(
                plant.A,
                plant.B,
                plant.C,
                plant.Q,
                plant.measurement_cov,
                G=plant.G,
                x0=plant.x0_mean,
                P0=plant.P0,
                factor_min=min(10 ** (lo / 10), 1.0),
                factor_max=max(10 ** (hi / 10), 1.0),
            )

        add("kalman_adaptive", "Sage-Husa adaptive Kalman filter (Q and R factors)", adaptive)

    if has_model:

        def tuned(phase: int = 0) -> Any:
            from baselines.tuned import fit_kalman

            ep = training_episodes(scenario)
            if isinstance(prior, NoiseScalePrior):
                start = prior.nominal_theta()

                def make(params: FloatArray) -> Model:
                    mod = scenario.models(params[None])
                    return mod.A[0], mod.B[0], mod.C[0], mod.W[0], mod.V[0]

            else:
                theta0 = prior.nominal_theta()
                assert theta0 is not None
                start = np.concatenate([theta0, [0.0, 0.0]])
                d = theta0.size
                lo, hi = (np.array(b) for b in zip(*prior.bounds()))

                def make(params: FloatArray) -> Model:
                    # Model parameters clipped to the prior's box; noise as log-factors.
                    mod = scenario.models(np.clip(params[:d], lo, hi)[None])
                    fq, fr = np.exp(np.clip(params[d:], -5.0, 5.0))
                    return mod.A[0], mod.B[0], mod.C[0], fq * mod.W[0], fr * mod.V[0]

            if isinstance(prior, NoiseScalePrior):
                step = np.full(start.size, 3.0)  # dB
            else:
                widths = np.array([hi_ - lo_ for lo_, hi_ in prior.bounds()])
                step = np.concatenate([0.25 * widths, [0.5, 0.5]])
            fit = fit_kalman(
                make,
                start,
                ep.x,
                ep.y,
                ep.u,
                ep.mask,
                x0=plant.x0_mean,
                P0=plant.P0,
                initial_step=step,
            )
            kf = fit.filter
            kf.tuned = fit  # type: ignore[attr-defined]
            return kf

        add(
            "kalman_tuned",
            f"one Kalman filter, model and noise fitted to the MSE of {FIT_EPISODES} training "
            "episodes",
            tuned,
        )

    def window(phase: int = 0, window: int = 32) -> Any:
        from baselines.window import fit_window_ls

        ep = training_episodes(scenario)
        return fit_window_ls(ep.x, ep.y, ep.u, ep.mask, window=window)

    add(
        "window_ls",
        f"least-squares linear estimator on 32 frames of [y, mask, u] "
        f"({FIT_EPISODES} training episodes)",
        window,
    )
    return specs
