"""Scenarios: a plant with its sensing schedule, noise, outliers, input and horizon.

A :class:`Scenario` is everything an environment needs to generate episodes. It is
a plain frozen dataclass: copy a preset with :func:`dataclasses.replace` (or
:meth:`Scenario.replace`) and change what you like. :meth:`Scenario.generate`
draws a whole batch of episodes at once in vectorised numpy: in an *estimation*
problem the agent's action never changes the plant, so an episode can be drawn
at reset and a step is only indexing and scoring.

Presets (:func:`names`, :func:`get`):

======================  ==================  ==============  ===========================
name                    plant               sensing         noise / outliers
======================  ==================  ==============  ===========================
``lti``                 ``second_order``    every step      Gaussian
``multirate``           ``okajima_multirate`` y1 /2, y2 /6  Gaussian
``outlier``             ``mcv_outlier``     every step      uniform; scheduled + random
``robust``              ``mass_spring_damper`` every step   uniform, sinusoid, steps
``gps_wheel``           ``gps_wheel``       GPS /10, wheel  Gaussian
``constant_velocity``   ``constant_velocity`` every step    Gaussian
``cartpole``            ``cartpole``        every step      Gaussian, under LQR feedback
======================  ==================  ==============  ===========================

Examples
--------
>>> import numpy as np
>>> from obsgym import scenarios
>>> sc = scenarios.get("multirate")
>>> ep = sc.generate(np.random.default_rng(0), n_episodes=2)
>>> ep.x.shape, ep.y.shape, ep.mask.shape
((2, 240, 3), (2, 240, 2), (2, 240, 2))
>>> ep.mask[0, :6].astype(int).T.tolist()
[[1, 0, 1, 0, 1, 0], [1, 0, 0, 0, 0, 0]]
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines._validation import as_positive_int
from baselines.errors import UnknownNameError
from obsgym import plants
from obsgym.noise import (
    BernoulliOutliers,
    CompositeOutliers,
    Excitation,
    GaussianInput,
    GaussianNoise,
    NoiseModel,
    NoOutliers,
    OutlierModel,
    ScheduledOutliers,
    SinusoidInput,
    SinusoidNoise,
    StepNoise,
    UniformNoise,
    noise_covariance_sqrt,
)
from obsgym.plants import Plant
from obsgym.sensing import SensingSchedule

__all__ = ["Episode", "MixedNoise", "Scenario", "get", "names"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Episode:
    """A batch of generated episodes (all arrays have leading shape ``(N, T)``).

    Attributes
    ----------
    x : ndarray, shape (N, T, n)
        True states ``x[0..T-1]``.
    u : ndarray, shape (N, T, m)
        Applied (known) inputs; ``u[k]`` drives ``x[k+1]``.
    y : ndarray, shape (N, T, p)
        Measurements with outliers; exactly 0 on unsampled channels.
    y_clean : ndarray, shape (N, T, p)
        Measurements without outliers (0 on unsampled channels).
    mask : ndarray of bool, shape (N, T, p)
        Sampling masks (True = sampled).
    outliers : ndarray of bool, shape (N, T, p)
        Which samples were corrupted by an outlier.
    w : ndarray, shape (N, T, q)
        Process disturbance, physical units (enters as ``G w``).
    v : ndarray, shape (N, T, r)
        Measurement disturbance, physical units (enters as ``D v``).
    start : ndarray of int, shape (N,)
        Absolute time index of step 0 (used by schedules of outliers and inputs).
    """

    x: FloatArray
    u: FloatArray
    y: FloatArray
    y_clean: FloatArray
    mask: NDArray[np.bool_]
    outliers: NDArray[np.bool_]
    w: FloatArray
    v: FloatArray
    start: NDArray[np.int64]

    @property
    def disturbance(self) -> FloatArray:
        """``[w, v]`` stacked on the last axis, shape (N, T, q + r)."""
        return np.concatenate([self.w, self.v], axis=-1)


@dataclass(frozen=True)
class MixedNoise(NoiseModel):
    """Each episode and channel draws one of several unit-power noise models.

    Parameters
    ----------
    models : tuple of NoiseModel
        The candidates, chosen uniformly per (episode, channel).
    """

    models: tuple[NoiseModel, ...] = ()
    name = "mixed"

    def __post_init__(self) -> None:
        if len(self.models) == 0 or not all(isinstance(m, NoiseModel) for m in self.models):
            raise ValueError(f"models must be a non-empty tuple of NoiseModel; got {self.models!r}")

    def sample(self, rng: np.random.Generator, shape: tuple[int, int, int]) -> FloatArray:
        N, _, d = shape
        draws = np.stack([m.sample(rng, shape) for m in self.models])  # (K, N, T, d)
        choice = rng.integers(len(self.models), size=(N, 1, d))
        return np.take_along_axis(draws, choice[None], axis=0)[0]

    def describe(self) -> str:
        return " / ".join(m.describe() for m in self.models)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A complete estimation problem.

    Parameters
    ----------
    plant : Plant
        The plant (``obsgym.plants``).
    schedule : SensingSchedule, optional
        Per-sensor sampling periods; every sensor every step by default.
    process_noise, measurement_noise : NoiseModel
        Unit-power generators, scaled by ``sqrt(Q)`` and ``sqrt(R)``.
    outliers : OutlierModel
        Outliers added to (or replacing) sampled measurements.
    excitation : Excitation
        Known reference input ``r``; the applied input is ``u = r - F x``
        when the plant has a stabilising feedback ``F``.
    horizon : int
        Episode length ``T`` (steps scored per episode).
    random_start : int
        Episodes start at an absolute time drawn uniformly from
        ``[0, random_start)`` (so scheduled outliers and inputs fall at
        different places); 0 means every episode starts at time 0.
    reference : str
        The reference estimator whose estimate goes to ``info["x_hat_ref"]``:
        ``"kalman"`` (time-varying Kalman filter) or ``"hinf"``. The reward
        normaliser ``mse_ref`` is always the covariance-matched Kalman filter's
        analytic ``trace(P[k|k])``.
    name, description : str
        Documentation.
    """

    plant: Plant
    schedule: SensingSchedule | None = None
    process_noise: NoiseModel = field(default_factory=GaussianNoise)
    measurement_noise: NoiseModel = field(default_factory=GaussianNoise)
    outliers: OutlierModel = field(default_factory=NoOutliers)
    excitation: Excitation = field(default_factory=GaussianInput)
    horizon: int = 200
    random_start: int = 0
    reference: str = "kalman"
    name: str = "scenario"
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.plant, Plant):
            raise TypeError(
                f"plant must be an obsgym.plants.Plant; got {type(self.plant).__name__}"
            )
        schedule = self.schedule
        if schedule is None:
            schedule = SensingSchedule.every_step(self.plant.p)
            object.__setattr__(self, "schedule", schedule)
        if not isinstance(schedule, SensingSchedule):
            raise TypeError(f"schedule must be a SensingSchedule; got {type(schedule).__name__}")
        if schedule.p != self.plant.p:
            raise ValueError(
                f"schedule must have one period per output (p = {self.plant.p}); "
                f"got {schedule.p} periods"
            )
        for attr, kind in (
            ("process_noise", NoiseModel),
            ("measurement_noise", NoiseModel),
            ("outliers", OutlierModel),
            ("excitation", Excitation),
        ):
            if not isinstance(getattr(self, attr), kind):
                raise TypeError(
                    f"{attr} must be an obsgym.noise.{kind.__name__}; "
                    f"got {type(getattr(self, attr)).__name__}"
                )
        as_positive_int("horizon", self.horizon)
        as_positive_int("random_start", self.random_start, minimum=0)
        if self.reference not in ("kalman", "hinf"):
            raise ValueError(f"reference must be 'kalman' or 'hinf'; got {self.reference!r}")

    @property
    def sensing(self) -> SensingSchedule:
        """The sensing schedule (never None after construction)."""
        assert self.schedule is not None
        return self.schedule

    @property
    def gaussian(self) -> bool:
        """True when the Kalman filter is the MMSE estimator (Gaussian, no outliers)."""
        return (
            self.process_noise.gaussian
            and self.measurement_noise.gaussian
            and isinstance(self.outliers, NoOutliers)
        )

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def generate(
        self, rng: np.random.Generator, n_episodes: int = 1, horizon: int | None = None
    ) -> Episode:
        """Draw ``n_episodes`` independent episodes.

        Parameters
        ----------
        rng : numpy.random.Generator
            The only source of randomness.
        n_episodes : int
            Batch size ``N``.
        horizon : int, optional
            Episode length ``T``; the scenario's horizon by default.

        Returns
        -------
        Episode
            Arrays of shape ``(N, T, ...)``.
        """
        N = as_positive_int("n_episodes", n_episodes)
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        return _generate(self, [rng], N, T)

    def generate_each(self, rngs: list[np.random.Generator], horizon: int | None = None) -> Episode:
        """One episode per generator, batched: episode ``i`` uses only ``rngs[i]``.

        Episode ``i`` is identical to ``generate(rngs[i], 1)`` on a fresh copy of
        that generator; this is what the native vector environment uses.
        """
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        return _generate(self, rngs, len(rngs), T)


def _draws(
    scenario: Scenario, rng: np.random.Generator, N: int, T: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.bool_], NDArray[np.int64]]:
    """All random draws of ``N`` episodes from one generator, in a fixed order."""
    plant = scenario.plant
    start = (
        rng.integers(scenario.random_start, size=N)
        if scenario.random_start > 0
        else np.zeros(N, dtype=np.int64)
    )
    z0 = rng.standard_normal((N, plant.n))
    w = scenario.process_noise.sample(rng, (N, T, plant.q))
    v = scenario.measurement_noise.sample(rng, (N, T, plant.r))
    r = np.stack([scenario.excitation.sample(rng, (1, T, plant.m), start=int(s))[0] for s in start])
    mask = np.stack([scenario.sensing.masks(T, rng=rng, start=int(s)) for s in start])
    return z0, w, v, r, mask, start.astype(np.int64)


def _generate(scenario: Scenario, rngs: list[np.random.Generator], N: int, T: int) -> Episode:
    plant = scenario.plant
    if len(rngs) == 1:
        parts = [_draws(scenario, rngs[0], N, T)]
    else:
        parts = [_draws(scenario, g, 1, T) for g in rngs]
    z0, w_unit, v_unit, r, mask, start = (np.concatenate(a, axis=0) for a in zip(*parts))

    x0 = plant.x0_mean + z0 @ noise_covariance_sqrt(plant.P0).T
    w = w_unit @ noise_covariance_sqrt(plant.Q).T
    v = v_unit @ noise_covariance_sqrt(plant.R).T
    x, u = simulate(plant, x0, r, w)
    y_clean = np.where(mask, x @ plant.C.T + v @ plant.D.T, 0.0)
    if isinstance(scenario.outliers, NoOutliers):
        y, flags = y_clean, np.zeros_like(mask)
    else:
        # Outliers draw from the episode's own generator after everything else.
        if len(rngs) == 1:
            ys, fl = _apply_outliers(scenario.outliers, rngs[0], y_clean, mask, start)
        else:
            out = [
                _apply_outliers(
                    scenario.outliers, g, y_clean[i : i + 1], mask[i : i + 1], start[i : i + 1]
                )
                for i, g in enumerate(rngs)
            ]
            ys = np.concatenate([o[0] for o in out])
            fl = np.concatenate([o[1] for o in out])
        y, flags = np.where(mask, ys, 0.0), fl & mask
    return Episode(x=x, u=u, y=y, y_clean=y_clean, mask=mask, outliers=flags, w=w, v=v, start=start)


def _apply_outliers(
    model: OutlierModel,
    rng: np.random.Generator,
    y: FloatArray,
    mask: NDArray[np.bool_],
    start: NDArray[np.int64],
) -> tuple[FloatArray, NDArray[np.bool_]]:
    if np.all(start == start[0]):
        return model.apply(rng, y, mask, start=int(start[0]))
    out = [
        model.apply(rng, y[i : i + 1], mask[i : i + 1], start=int(s)) for i, s in enumerate(start)
    ]
    return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])


def simulate(
    plant: Plant, x0: FloatArray, r: FloatArray, w: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Simulate ``x[k+1] = A x + B u + G w`` with ``u = r - F x``, batched.

    Parameters
    ----------
    plant : Plant
    x0 : ndarray, shape (N, n)
    r : ndarray, shape (N, T, m)
        Reference (excitation) input.
    w : ndarray, shape (N, T, q)
        Process disturbance in physical units.

    Returns
    -------
    x : ndarray, shape (N, T, n)
        States ``x[0..T-1]``.
    u : ndarray, shape (N, T, m)
        Applied inputs.
    """
    N, T, _ = r.shape
    A_cl_T = plant.A_cl.T
    # Everything that does not depend on x is one matmul over the whole episode.
    drive = r @ plant.B.T + w @ plant.G.T  # (N, T, n)
    x = np.empty((N, T, plant.n))
    xk = np.asarray(x0, dtype=np.float64)
    for k in range(T):
        x[:, k] = xk
        xk = xk @ A_cl_T + drive[:, k]
    u = r if plant.F is None else r - x @ plant.F.T
    return x, u


# --------------------------------------------------------------------------- presets


def _lti() -> Scenario:
    return Scenario(
        plant=plants.get("second_order"),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        name="lti",
        description="Seed 000's second-order plant, Gaussian noise, every sensor every step.",
    )


def _multirate() -> Scenario:
    return Scenario(
        plant=plants.get("okajima_multirate"),
        schedule=SensingSchedule(periods=(2, 6)),
        excitation=GaussianInput(std=1.0),
        horizon=240,
        name="multirate",
        description=(
            "Okajima, Hosoe, Hagiwara (IEEE Access 2023) 3-state plant; y1 every 2 steps, "
            "y2 every 6 steps (frame period M = 6); Gaussian noise."
        ),
    )


def _outlier() -> Scenario:
    return Scenario(
        plant=plants.get("mcv_outlier"),
        process_noise=UniformNoise(),
        measurement_noise=UniformNoise(),
        outliers=CompositeOutliers(
            ScheduledOutliers(periods=(200, 30), magnitudes=(100.0, 80.0), alternate_sign=True),
            BernoulliOutliers(probability=0.01, magnitude=50.0, mode="replace"),
        ),
        excitation=SinusoidInput(amplitude=1.0, frequency=0.01),
        horizon=300,
        random_start=600,
        name="outlier",
        description=(
            "MCV paper plant (Okajima, SICE JCMSI 2021): uniform disturbances, input sin(0.01 k), "
            "scheduled outliers (+-100 every 200 steps on y1, +-80 every 30 steps on y2, "
            "alternating signs) plus 1% random replacement outliers of magnitude up to 50."
        ),
    )


def _robust() -> Scenario:
    plant = plants.get("mass_spring_damper")
    return Scenario(
        plant=plant,
        process_noise=MixedNoise(
            models=(
                UniformNoise(),
                SinusoidNoise(frequency=_kalman_peak_frequency(plant)),
                StepNoise(),
            )
        ),
        measurement_noise=MixedNoise(
            models=(
                UniformNoise(),
                SinusoidNoise(frequency=_kalman_peak_frequency(plant)),
                StepNoise(),
            )
        ),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        reference="hinf",
        name="robust",
        description=(
            "Mass-spring-damper (m=1, c=0.5, k=2, ZOH Ts=0.1) under bounded-energy, non-Gaussian "
            "disturbances: per channel uniform, a sinusoid at the peak-gain frequency of the "
            "Kalman error system, or random steps; reference: H-infinity filter."
        ),
    )


def _kalman_peak_frequency(plant: Plant) -> float:
    """Frequency (rad/sample) where the steady-state Kalman error system peaks."""
    from baselines.hinf import peak_frequency
    from baselines.kalman import kalman_steady_state

    design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
    L = design.L
    Bd = np.hstack([plant.G, np.zeros((plant.n, plant.r))])
    Dd = np.hstack([np.zeros((plant.p, plant.q)), plant.D])
    A_e = plant.A - L @ plant.C
    B_e = Bd - L @ Dd
    return float(np.clip(peak_frequency(A_e, B_e, np.eye(plant.n)), 1e-3, np.pi))


def _gps_wheel() -> Scenario:
    return Scenario(
        plant=plants.get("gps_wheel"),
        schedule=SensingSchedule(periods=(10, 1)),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        name="gps_wheel",
        description="GPS position every 10 steps + wheel speed every step (dt = 0.1 s).",
    )


def _constant_velocity() -> Scenario:
    return Scenario(
        plant=plants.get("constant_velocity"),
        horizon=100,
        name="constant_velocity",
        description="KalmanNet's constant-velocity plant F = [[1, 1], [0, 1]], H = I.",
    )


def _cartpole() -> Scenario:
    return Scenario(
        plant=plants.get("cartpole"),
        excitation=GaussianInput(std=1.0),
        horizon=250,
        name="cartpole",
        description=(
            "Linearised cart-pole (unstable) under a fixed LQR state feedback plus a known "
            "Gaussian excitation; position and angle measured."
        ),
    )


_PRESETS: dict[str, Callable[[], Scenario]] = {
    "lti": _lti,
    "multirate": _multirate,
    "outlier": _outlier,
    "robust": _robust,
    "gps_wheel": _gps_wheel,
    "constant_velocity": _constant_velocity,
    "cartpole": _cartpole,
}


_PRESET_CACHE: dict[str, Scenario] = {}


def names() -> tuple[str, ...]:
    """Names of the scenario presets."""
    return tuple(_PRESETS)


def get(name: str, **changes: Any) -> Scenario:
    """A scenario preset, optionally with fields changed.

    Parameters
    ----------
    name : str
        One of :func:`names`.
    **changes
        Fields of :class:`Scenario` to replace (``horizon=500``, ``plant=...``).

    Raises
    ------
    UnknownNameError
        For an unknown name; the message lists the closest names.
    """
    if name not in _PRESETS:
        close = difflib.get_close_matches(str(name), _PRESETS, n=3, cutoff=0.3)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise UnknownNameError(f"name must be one of {', '.join(_PRESETS)}; got {name!r}{hint}")
    scenario = _PRESET_CACHE.get(name)
    if scenario is None:
        # Scenarios are immutable: one object per preset lets envs share their
        # precomputed problem (scales, reference covariances).
        scenario = _PRESET_CACHE[name] = _PRESETS[name]()
    return scenario.replace(**changes) if changes else scenario
