"""The analytic estimators that apply to a scenario, ready to run on its episodes.

:func:`available_estimators` maps a :class:`~obsgym.scenarios.Scenario` to the
baselines of :mod:`baselines` that make sense for it, each as an
:class:`EstimatorSpec` whose ``build()`` designs the estimator (timed by the
caller: the design time goes into reports) and returns a runner of the
:mod:`baselines.protocol`. Every runner returns ``x_hat[k|k]`` so all are
scored alike; ``form`` says whether the underlying gain is filter or predictor
form.

Which estimators apply:

- always: ``kalman`` (time-varying Kalman filter from the prior: the reference);
- one-rate schedules: ``kalman_ss`` (steady-state), ``luenberger`` (poles at
  the magnitudes of the steady-state Kalman error poles, made distinct) and
  ``hinf`` (bounded-real-lemma H-infinity filter);
- multirate schedules: ``kalman_periodic`` and ``multirate_lmi`` (periodic
  observer from the cyclic reformulation);
- scenarios with outliers: ``robust_huber``, ``robust_chi2`` and ``mcv`` (the
  filter-form MCV observer of :mod:`baselines.mcv`, its candidate count from
  :func:`mcv_window`, gated selection, prior start-up; one-rate schedules only).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from obsgym.noise import NoOutliers, noise_covariance_sqrt
from obsgym.scenarios import Scenario

__all__ = ["EstimatorSpec", "available_estimators", "mcv_window"]

#: Ratio of the bound to the standard deviation of a uniform disturbance: the
#: bounded-disturbance designs (MCV) take |w| <= 1 after this scaling.
UNIFORM_BOUND = float(np.sqrt(3.0))


@dataclass(frozen=True)
class EstimatorSpec:
    """One applicable estimator.

    Attributes
    ----------
    name : str
        Short name used in reports.
    form : str
        ``"filter"`` or ``"predictor"``: the form of the designed gain (the
        runner always returns ``x_hat[k|k]``).
    description : str
        One line for report tables.
    build : callable
        ``build(phase=0)`` designs the estimator and returns a runner;
        ``phase`` is the sampling phase of step 0 (multirate schedules).
    implementable : bool
        False for a bound that needs what no estimator has (``kalman_oracle``
        knows the episode's unknowns): reports show it, never rank it.
    """

    name: str
    form: str
    description: str
    build: Callable[..., Any]
    implementable: bool = True


def _disturbance_model(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """``[w; v]`` as one unit disturbance: ``Bd = [G sqrt(Q), 0]``, ``Dd = [0, D sqrt(R)]``."""
    plant = scenario.plant
    Gw = plant.G @ noise_covariance_sqrt(plant.Q)
    Dv = plant.D @ noise_covariance_sqrt(plant.R)
    Bd = np.hstack([Gw, np.zeros((plant.n, Dv.shape[1]))])
    Dd = np.hstack([np.zeros((plant.p, Gw.shape[1])), Dv])
    return Bd, Dd


#: Largest mean number of windows per episode in which outliers hold a majority of the
#: ``F1`` samples (the median can then fail) that :func:`mcv_window` accepts.
MCV_MAX_BROKEN_WINDOWS = 0.05
#: Window lengths :func:`mcv_window` tries (odd: a strict majority exists).
MCV_WINDOWS = (3, 5, 7, 9, 11, 13, 15)
#: Episodes (seed 0) on which :func:`mcv_window` counts broken windows.
MCV_WINDOW_EPISODES = 500

_WINDOW_CACHE: dict[int, tuple[Scenario, int]] = {}


def mcv_window(scenario: Scenario) -> int:
    """Number of MCV candidates ``F1`` that the scenario's outliers leave a clean majority.

    The median of ``F1`` candidates (each using one sample) holds while fewer than
    ``F1 / 2`` of the last ``F1`` samples are outliers. On
    :data:`MCV_WINDOW_EPISODES` episodes of the scenario (``default_rng(0)``) this
    counts, per episode, the windows of ``F1`` consecutive samples in which samples
    with an outlier in any channel hold a majority, and returns the smallest ``F1``
    of :data:`MCV_WINDOWS` whose mean count is at most
    :data:`MCV_MAX_BROKEN_WINDOWS` (the largest when none is). More candidates
    cost accuracy (older candidates are longer predictions), so the smallest safe
    window is the one to use.

    On the ``outlier`` scenario (scheduled +-100 every 200 steps on y1 and +-80 every
    30 on y2, plus 1 % random replacements per channel: 5.6 % of the samples) the
    counts are 1.5 (F1 = 3), 0.16 (5) and 0.017 (7) broken windows per episode
    (1000 episodes), so ``F1 = 7``.

    Examples
    --------
    >>> from obsgym import scenarios
    >>> mcv_window(scenarios.get("outlier"))
    7
    """
    hit = _WINDOW_CACHE.get(id(scenario))
    if hit is not None and hit[0] is scenario:
        return hit[1]
    ep = scenario.generate(np.random.default_rng(0), MCV_WINDOW_EPISODES)
    bad = ep.outliers.any(axis=2).astype(np.int64)  # (N, T)
    counts = np.concatenate([np.zeros((bad.shape[0], 1), np.int64), np.cumsum(bad, axis=1)], 1)
    choice = MCV_WINDOWS[-1]
    for F1 in MCV_WINDOWS:
        if F1 > bad.shape[1]:
            break
        in_window = counts[:, F1:] - counts[:, :-F1]
        if np.mean(np.sum(in_window > F1 // 2, axis=1)) <= MCV_MAX_BROKEN_WINDOWS:
            choice = F1
            break
    if len(_WINDOW_CACHE) >= 64:
        _WINDOW_CACHE.clear()
    _WINDOW_CACHE[id(scenario)] = (scenario, choice)
    return choice


def available_estimators(scenario: Scenario) -> dict[str, EstimatorSpec]:
    """The baselines that apply to ``scenario`` (name -> :class:`EstimatorSpec`).

    Examples
    --------
    >>> from obsgym import scenarios
    >>> sorted(available_estimators(scenarios.get("multirate")))
    ['kalman', 'kalman_periodic', 'multirate_lmi']
    >>> runner = available_estimators(scenarios.get("lti"))["kalman_ss"].build()
    >>> runner.form
    'filter'
    """
    from baselines.kalman_designs import kalman_steady_state
    from baselines.kalman_filters import PeriodicKalmanFilter, SteadyStateKalmanFilter

    # Scenarios with per-episode unknowns (obsgym.uncertain) have their own list.
    from obsgym.uncertain import UncertainScenario

    if isinstance(scenario, UncertainScenario):
        from obsgym.uncertain_reference import uncertain_estimators

        return uncertain_estimators(scenario)

    plant = scenario.plant
    A, B, C, G, Q, R = plant.A, plant.B, plant.C, plant.G, plant.Q, plant.measurement_cov
    schedule = scenario.sensing
    specs: dict[str, EstimatorSpec] = {}

    def add(name: str, form: str, description: str, build: Callable[..., Any]) -> None:
        specs[name] = EstimatorSpec(name, form, description, build)

    add(
        "kalman",
        "filter",
        "time-varying Kalman filter from the prior (reference)",
        lambda phase=0: plant.kalman_filter(),
    )
    if schedule.period == 1:
        add(
            "kalman_ss",
            "filter",
            "steady-state Kalman filter",
            lambda phase=0: SteadyStateKalmanFilter(A, B, C, Q, R, G=G, x0=plant.x0_mean),
        )

        def luenberger(phase: int = 0) -> Any:
            from baselines.luenberger import LuenbergerObserver, luenberger_gain

            design = kalman_steady_state(A, C, Q, R, G=G)
            radii = np.sort(np.abs(np.linalg.eigvals(A - design.L @ C)))
            # Real, distinct poles at the Kalman error poles' magnitudes.
            poles = np.maximum(radii, 0.05) * (1.0 - 0.02 * np.arange(plant.n))
            return LuenbergerObserver(A, B, C, L=luenberger_gain(A, C, poles), x0=plant.x0_mean)

        add("luenberger", "predictor", "pole placement at the Kalman error-pole radii", luenberger)

        def hinf(phase: int = 0) -> Any:
            from baselines.hinf import HinfFilter, hinf_filter

            Bd, Dd = _disturbance_model(scenario)
            return HinfFilter(A, B, C, hinf_filter(A, C, Bd, Dd), x0=plant.x0_mean)

        add("hinf", "predictor", "H-infinity filter (bounded-real-lemma LMI)", hinf)
    elif not schedule.has_dropout:
        masks = schedule.base_masks()
        add(
            "kalman_periodic",
            "filter",
            "periodic (multirate) steady-state Kalman filter",
            lambda phase=0: PeriodicKalmanFilter(
                A, B, C, Q, R, masks, G=G, x0=plant.x0_mean, phase=phase
            ),
        )

        def multirate(phase: int = 0) -> Any:
            from baselines.multirate import PeriodicObserver, multirate_observer

            Bd, Dd = _disturbance_model(scenario)
            design = multirate_observer(A, Bd, C, Dd, masks)
            return PeriodicObserver(A, B, C, design, x0=plant.x0_mean, phase=phase)

        add("multirate_lmi", "predictor", "multirate periodic observer (cyclic LMI)", multirate)

    if not isinstance(scenario.outliers, NoOutliers):
        from baselines.robust import RobustKalmanFilter

        for method in ("huber", "chi2"):
            add(
                f"robust_{method}",
                "filter",
                f"robust Kalman filter ({method} update)",
                lambda phase=0, method=method: RobustKalmanFilter(
                    A, B, C, Q, R, G=G, x0=plant.x0_mean, P0=plant.P0, method=method
                ),
            )
        if schedule.period == 1:
            F1 = mcv_window(scenario)

            def mcv(phase: int = 0) -> Any:
                from baselines.mcv import MCVObserver, mcv_design

                Gw = plant.G @ noise_covariance_sqrt(plant.Q) * UNIFORM_BOUND
                Dv = plant.D @ noise_covariance_sqrt(plant.R) * UNIFORM_BOUND
                design = mcv_design(
                    A, C, Gw, Dv, np.eye(plant.n), F1, form="filter", search="diagonal"
                )
                return MCVObserver(
                    A, B, C, design, selection="gated", x0=plant.x0_mean, startup="prior"
                )

            add(
                "mcv",
                "filter",
                f"MCV median-of-candidates filter (filter form, F1 = {F1}, gated)",
                mcv,
            )
    return specs
