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

On an :class:`~obsgym.uncertain.UncertainScenario` (per-episode unknowns
``theta``) the list is :func:`uncertain_estimators`:

==================  =========================================================  ===============
name                what                                                       applies to
==================  =========================================================  ===============
``kalman``          time-varying Kalman filter of the nominal model            a nominal model
``kalman_oracle``   the clairvoyant filter (knows theta): a **bound**, not     every family
                    implementable; ``build(theta=...)``
``mmae``            bank of Kalman filters over a theta grid, Bayesian         box priors
                    weights, switching probability 1e-4
``bayes``           the Bayes bound of the absolute MSE: posterior mean under  box priors,
                    the prior, a grid bank with exact weights refined to       d <= 3
                    convergence (:mod:`obsgym.bayes_bound`);
                    ``build(grid_size=...)``
``bayes_weighted``  the Bayes bound of the normalised MSE (the headline MSE    box priors,
                    dB): the same bank, each model's weight divided by its     d <= 3, masks
                    clairvoyant ``sum_k mse_ref[k]``;                          fixed
                    ``build(grid_size=...)``
``kalman_adaptive`` Sage-Husa adaptive Kalman filter (Q, R factors)            NoiseScalePrior
``kalman_tuned``    one Kalman filter with model and noise fitted to the MSE   a nominal model
                    of training episodes (Greenberg et al. 2023)
``window_ls``       least-squares linear estimator on a window of [y, mask,    every family
                    u] (no model)
``rls_kalman``      extended least squares (ARMAX of order n, forgetting       RandomPlant,
                    0.998) + certainty-equivalence Kalman filter of the        observability
                    identified model, rebuilt every step                       form, p = 1
``joint_ekf``       extended Kalman filter on the state augmented with the     RandomPlant,
                    companion row and B (Gaussian prior fitted to the          observability
                    family)                                                    form, p = 1
==================  =========================================================  ===============

The fitted estimators train on :data:`FIT_EPISODES` episodes seeded
``FIT_SEED + i`` (episode ``i`` is what ``reset(seed=FIT_SEED + i)`` draws),
disjoint from the report seeds (10000 onwards) and from the training seeds of
agents (small integers). Their ``build()`` fits, so the design time callers
measure is the fitting time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

import baselines
from baselines import (
    KalmanFilter,
    LuenbergerObserver,
    PeriodicKalmanFilter,
    RobustKalmanFilter,
    SteadyStateKalmanFilter,
    kalman_steady_state,
    luenberger_gain,
)
from baselines.adaptive import AdaptiveKalmanFilter
from baselines.bank import bank_filter
from baselines.joint_ekf import JointEKF
from baselines.mmae import MultipleModelFilter
from baselines.rls import RLSKalmanFilter
from baselines.tuned import fit_kalman
from baselines.window import fit_window_ls
from obsgym import bayes_bound
from obsgym.draws import draw
from obsgym.noise import noise_covariance_sqrt
from obsgym.outliers import NoOutliers
from obsgym.scenarios import Scenario
from obsgym.uncertain import (
    NoiseScalePrior,
    RandomPlantPrior,
    UncertainEpisode,
    UncertainScenario,
)

__all__ = [
    "COMPANION_PRIOR_DRAWS",
    "FIT_EPISODES",
    "FIT_SEED",
    "JOINT_EKF_STATE_BOUND",
    "MMAE_GRID",
    "EstimatorSpec",
    "available_estimators",
    "bayes_description",
    "companion_prior",
    "mcv_window",
    "oracle_estimates",
    "training_episodes",
    "uncertain_estimators",
]

FloatArray = NDArray[np.float64]
Model = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]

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
    bound_of : {None, "mse", "abs_mse"}
        The score this row is the Bayes bound of: ``"mse"`` the normalised MSE
        (the headline MSE dB), ``"abs_mse"`` the absolute MSE. None for every
        other row.
    """

    name: str
    form: str
    description: str
    build: Callable[..., Any]
    implementable: bool = True
    bound_of: str | None = None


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
    >>> from obsgym import presets
    >>> mcv_window(presets.scenario("outlier"))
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
    >>> from obsgym import presets
    >>> sorted(available_estimators(presets.scenario("multirate")))
    ['kalman', 'kalman_periodic', 'multirate_lmi']
    >>> runner = available_estimators(presets.scenario("lti"))["kalman_ss"].build()
    >>> runner.form
    'filter'
    """
    # Scenarios with per-episode unknowns (obsgym.uncertain) have their own list.
    if isinstance(scenario, UncertainScenario):
        return uncertain_estimators(scenario)

    plant = scenario.plant
    A, B, C, G, Q, R = plant.A, plant.B, plant.C, plant.G, plant.Q, plant.measurement_cov
    schedule = scenario.sensing
    # The nominal noise model of the fixed-gain observers' error covariances.
    noise = {"Q": Q, "R": R, "G": G, "P0": plant.P0}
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
            lambda phase=0: SteadyStateKalmanFilter(
                A, B, C, Q, R, G=G, x0=plant.x0_mean, P0=plant.P0
            ),
        )

        def luenberger(phase: int = 0) -> Any:
            design = kalman_steady_state(A, C, Q, R, G=G)
            radii = np.sort(np.abs(np.linalg.eigvals(A - design.L @ C)))
            # Real, distinct poles at the Kalman error poles' magnitudes.
            poles = np.maximum(radii, 0.05) * (1.0 - 0.02 * np.arange(plant.n))
            return LuenbergerObserver(
                A, B, C, L=luenberger_gain(A, C, poles), x0=plant.x0_mean, **noise
            )

        add("luenberger", "predictor", "pole placement at the Kalman error-pole radii", luenberger)

        def hinf(phase: int = 0) -> Any:
            # The LMI designs (cvxpy) are the package's lazy exports: imported on first use.
            Bd, Dd = _disturbance_model(scenario)
            return baselines.HinfFilter(
                A, B, C, baselines.hinf_filter(A, C, Bd, Dd), x0=plant.x0_mean, **noise
            )

        add("hinf", "predictor", "H-infinity filter (bounded-real-lemma LMI)", hinf)
    elif not schedule.has_dropout:
        masks = schedule.base_masks()
        add(
            "kalman_periodic",
            "filter",
            "periodic (multirate) steady-state Kalman filter",
            lambda phase=0: PeriodicKalmanFilter(
                A, B, C, Q, R, masks, G=G, x0=plant.x0_mean, phase=phase, P0=plant.P0
            ),
        )

        def multirate(phase: int = 0) -> Any:
            Bd, Dd = _disturbance_model(scenario)
            design = baselines.multirate_observer(A, Bd, C, Dd, masks)
            return baselines.PeriodicObserver(
                A, B, C, design, x0=plant.x0_mean, phase=phase, **noise
            )

        add("multirate_lmi", "predictor", "multirate periodic observer (cyclic LMI)", multirate)

    if not isinstance(scenario.outliers, NoOutliers):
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
                Gw = plant.G @ noise_covariance_sqrt(plant.Q) * UNIFORM_BOUND
                Dv = plant.D @ noise_covariance_sqrt(plant.R) * UNIFORM_BOUND
                design = baselines.mcv_design(
                    A, C, Gw, Dv, np.eye(plant.n), F1, form="filter", search="diagonal"
                )
                return baselines.MCVObserver(
                    A, B, C, design, selection="gated", x0=plant.x0_mean, startup="prior"
                )

            add(
                "mcv",
                "filter",
                f"MCV median-of-candidates filter (filter form, F1 = {F1}, gated)",
                mcv,
            )
    return specs


# --------------------------------------------------------------------------- unknowns theta

#: First seed of the training episodes of the fitted baselines.
FIT_SEED = 5_000_000
#: Training episodes of the fitted baselines.
FIT_EPISODES = 300
#: Default grid of the multiple-model bank: points per coordinate of theta.
MMAE_GRID = 7
#: Plants of the family the joint EKF's Gaussian parameter prior is fitted to.
COMPANION_PRIOR_DRAWS = 20_000
#: The joint EKF clips its state estimate to this many RMS of the family's state.
JOINT_EKF_STATE_BOUND = 10.0


def training_episodes(
    scenario: UncertainScenario, n: int = FIT_EPISODES, seed: int = FIT_SEED
) -> UncertainEpisode:
    """The episodes ``reset(seed=seed + i)``, ``i < n``, of an env on ``scenario``.

    Parameters
    ----------
    scenario : UncertainScenario
    n : int
        Number of episodes.
    seed : int
        Seed of the first episode.
    """
    rngs = [seeding.np_random(seed + i)[0] for i in range(n)]
    return scenario.generate_each(rngs)


def oracle_estimates(scenario: UncertainScenario, episode: UncertainEpisode) -> FloatArray:
    """The clairvoyant filter's ``x_hat[k|k]`` on episodes with known ``theta``.

    Parameters
    ----------
    scenario : UncertainScenario
        The family the episodes are drawn from (its nominal prior starts the filter).
    episode : UncertainEpisode
        Episodes (N, T, ...) with their unknowns ``theta`` (N, d).

    Returns
    -------
    ndarray, shape (N, T, n)
    """
    plant = scenario.plant
    models = scenario.models(episode.theta)
    return bank_filter(models, plant.x0_mean, plant.P0, episode.y, episode.u, episode.mask).x_post


def companion_prior(prior: RandomPlantPrior) -> tuple[FloatArray, FloatArray]:
    """Mean and covariance of ``(last row of A, vec(B))`` over the family's plants.

    Fitted to :data:`COMPANION_PRIOR_DRAWS` plants drawn with ``default_rng(FIT_SEED)``
    (observability form: the companion row and the Markov parameters).

    Parameters
    ----------
    prior : RandomPlantPrior
        A family in observability form.

    Returns
    -------
    mean : ndarray, shape (n + n m,)
    cov : ndarray, shape (n + n m, n + n m)
    """
    z, u = draw(np.random.default_rng(FIT_SEED), COMPANION_PRIOR_DRAWS, *prior.n_draws())
    A, B, _ = prior.split(prior.from_draws(z, u))
    params = np.concatenate([A[:, -1, :], B.reshape(len(B), -1)], axis=1)
    return params.mean(axis=0), np.atleast_2d(np.cov(params.T))


def bayes_description(scenario: UncertainScenario, weighted: bool = False) -> str:
    """A Bayes row's description: the converged grid (cached presets) or the method.

    Parameters
    ----------
    scenario : UncertainScenario
        A scenario with a box prior of at most three coordinates.
    weighted : bool
        The ``bayes_weighted`` row (the bound of the normalised MSE) rather than
        ``bayes`` (the bound of the absolute MSE).
    """
    prior = scenario.prior
    assert prior is not None
    what = (
        "Bayes bound of MSE dB: posterior mean with each model's weight divided by its "
        "clairvoyant sum_k mse_ref[k]"
        if weighted
        else "Bayes bound of abs MSE dB: posterior mean under the prior"
    )
    cached = bayes_bound.cached_grid(scenario)
    if cached is not None:
        return f"{what}; {cached.describe(len(prior.grid(cached.size)))}"
    return (
        f"{what}; midpoint grid refined until a doubling moves both bounds by < "
        f"{bayes_bound.TOLERANCE_DB:g} dB, exact Bayesian weights"
    )


def uncertain_estimators(scenario: UncertainScenario) -> dict[str, EstimatorSpec]:
    """Name -> :class:`EstimatorSpec` for a scenario with unknowns.

    Parameters
    ----------
    scenario : UncertainScenario
        The family; which estimators apply depends on its prior.
    """
    prior = scenario.prior
    assert prior is not None
    plant = scenario.plant
    has_model = not isinstance(prior, RandomPlantPrior)
    specs: dict[str, EstimatorSpec] = {}

    def add(
        name: str,
        description: str,
        build: Callable[..., Any],
        implementable: bool = True,
        bound_of: str | None = None,
    ) -> None:
        specs[name] = EstimatorSpec(
            name, "filter", description, build, implementable=implementable, bound_of=bound_of
        )

    def kalman_of(models: Any, i: int = 0) -> KalmanFilter:
        return KalmanFilter(
            models.A[i],
            models.B[i],
            models.C[i],
            models.Q[i],
            models.R[i],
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

    if has_model and bayes_bound.applies(scenario):

        def grid_bank(weighted: bool) -> Callable[..., Any]:
            def build(phase: int = 0, grid_size: Any = None) -> Any:
                size = bayes_bound.converged_grid(scenario).size if grid_size is None else grid_size
                return bayes_bound.bayes_filter(scenario, size, weighted=weighted)

            return build

        add("bayes", bayes_description(scenario), grid_bank(False), bound_of="abs_mse")
        if bayes_bound.weighted_applies(scenario):
            add(
                "bayes_weighted",
                bayes_description(scenario, weighted=True),
                grid_bank(True),
                bound_of="mse",
            )

    if isinstance(prior, NoiseScalePrior):

        def adaptive(phase: int = 0) -> Any:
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
            ep = training_episodes(scenario)
            if isinstance(prior, NoiseScalePrior):
                start = prior.nominal_theta()

                def make(params: FloatArray) -> Model:
                    mod = scenario.models(params[None])
                    return mod.A[0], mod.B[0], mod.C[0], mod.Q[0], mod.R[0]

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
                    return mod.A[0], mod.B[0], mod.C[0], fq * mod.Q[0], fr * mod.R[0]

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

    if isinstance(prior, RandomPlantPrior) and prior.basis == "observable" and prior.p == 1:
        n, m = prior.n, prior.m

        def rls_kalman(phase: int = 0, forgetting: float = 0.998) -> Any:
            return RLSKalmanFilter(
                n,
                m,
                plant.process_cov,
                plant.measurement_cov,
                plant.x0_mean,
                plant.P0,
                forgetting=forgetting,
                radius_max=prior.radius[1],
            )

        add(
            "rls_kalman",
            f"extended least squares on the ARMAX({n}, {n}, {n}) innovations model "
            "(forgetting 0.998) + Kalman filter of the identified model, every step",
            rls_kalman,
        )

        def joint_ekf(phase: int = 0) -> Any:
            mean, cov = companion_prior(prior)
            ep = training_episodes(scenario, 64)
            x_rms = np.sqrt(np.mean(ep.x**2, axis=(0, 1)))
            return JointEKF(
                n,
                m,
                plant.process_cov,
                plant.measurement_cov,
                mean,
                cov,
                plant.x0_mean,
                plant.P0,
                radius_max=prior.radius[1],
                state_bound=JOINT_EKF_STATE_BOUND * x_rms,
            )

        add(
            "joint_ekf",
            "extended Kalman filter on [x, companion row, B] (Gaussian prior fitted to "
            f"{COMPANION_PRIOR_DRAWS} plants of the family; x_hat clipped to "
            f"{JOINT_EKF_STATE_BOUND:g} RMS)",
            joint_ekf,
        )

    def window(phase: int = 0, window: int = 32) -> Any:
        ep = training_episodes(scenario)
        return fit_window_ls(ep.x, ep.y, ep.u, ep.mask, window=window)

    add(
        "window_ls",
        f"least-squares linear estimator on 32 frames of [y, mask, u] "
        f"({FIT_EPISODES} training episodes)",
        window,
    )
    return specs
