"""Scenarios: a plant with its sensing schedule, noise, outliers, input and horizon.

A :class:`Scenario` is everything an environment needs to generate episodes. It is
a plain frozen dataclass: copy one with :func:`dataclasses.replace` (or
:meth:`Scenario.replace`) and change what you like. :meth:`Scenario.generate`
draws a whole batch of episodes at once in vectorised numpy: in an *estimation*
problem the agent's action never changes the plant, so an episode can be drawn
at reset and a step is only indexing and scoring. The named presets
(``lti``, ``multirate``, ...) are in :mod:`obsgym.presets`.

Examples
--------
>>> import numpy as np
>>> from obsgym.plants import Plant
>>> from obsgym.scenarios import Scenario
>>> plant = Plant.from_arrays([[0.9]], [[1.0]], [[1.0]], Q=0.1, R=1.0)
>>> ep = Scenario(plant=plant, horizon=50).generate(np.random.default_rng(0), n_episodes=2)
>>> ep.x.shape, ep.y.shape, ep.mask.shape
((2, 50, 1), (2, 50, 1), (2, 50, 1))
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from baselines.errors import DimensionError
from baselines.validation import as_positive_int
from obsgym.draws import draw
from obsgym.excitation import Excitation, GaussianInput
from obsgym.noise import GaussianNoise, NoiseModel, noise_covariance_sqrt
from obsgym.outliers import NoOutliers, OutlierModel
from obsgym.plants import Plant
from obsgym.scan import AffineScan, block_size
from obsgym.sensing import SensingSchedule

__all__ = ["Episode", "Scenario", "simulate"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Episode:
    """A batch of generated episodes (all arrays have leading shape ``(N, T)``).

    Attributes
    ----------
    x : ndarray, shape (N, T, n)
        True states ``x[0..T-1]``.
    u : ndarray, shape (N, T, m)
        Known inputs of the scenario's plant; ``u[k]`` drives ``x[k+1]`` (for a
        closed loop, the reference ``r``: see :class:`Scenario`).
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
        Known input. For a plant with a stabilising feedback ``F`` it is the
        reference ``r`` of the closed loop ``u = r - F x``: such a plant is
        replaced by :meth:`~obsgym.plants.Plant.closed_loop` (state matrix
        ``A - B F``, input ``r``), so episodes, observations and every estimator
        get ``r``, never the applied ``u``, whose ``F x[k]`` would leak the true
        state.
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
        if self.plant.F is not None:
            # The estimator knows r and the closed-loop model, not u = r - F x.
            object.__setattr__(self, "plant", self.plant.closed_loop())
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
        for attr, kind, module in (
            ("process_noise", NoiseModel, "noise"),
            ("measurement_noise", NoiseModel, "noise"),
            ("outliers", OutlierModel, "outliers"),
            ("excitation", Excitation, "excitation"),
        ):
            if not isinstance(getattr(self, attr), kind):
                raise TypeError(
                    f"{attr} must be an obsgym.{module}.{kind.__name__}; "
                    f"got {type(getattr(self, attr)).__name__}"
                )
        self.outliers.check_channels(self.plant.p)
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

    #: True when :meth:`episodes_from_draws` builds only the ``steps`` asked for
    #: (so a prefix costs less than the whole episode); see :meth:`episodes_from_draws`.
    cheap_prefix: ClassVar[bool] = True

    def draw_each(
        self, rngs: list[np.random.Generator], horizon: int | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """The raw draws of one episode per generator, as :meth:`generate_each` takes them.

        Returns
        -------
        z : ndarray, shape (N, n_normal)
            Standard normals, row ``i`` from ``rngs[i]``.
        u : ndarray, shape (N, n_uniform)
            Uniforms on ``[0, 1)``.

        ``episodes_from_draws(*draw_each(rngs))`` is ``generate_each(rngs)``.
        """
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        lay = _layout(self, T)
        return _raw_draws(lay, rngs, len(rngs))

    def episodes_from_draws(
        self, z: FloatArray, u: FloatArray, horizon: int | None = None, steps: int | None = None
    ) -> Episode:
        """The first ``steps`` steps of the ``horizon``-step episodes whose draws are ``z, u``.

        Parameters
        ----------
        z, u : ndarray, shapes (N, n_normal) and (N, n_uniform)
            Raw draws (:meth:`draw_each`, :meth:`n_draws` of ``horizon``).
        horizon : int, optional
            Length of the episodes the draws are of (the scenario's by default).
        steps : int, optional
            Steps to build, ``1 <= steps <= horizon`` (all by default). The
            result equals the first ``steps`` steps of the whole episodes (up
            to floating-point rounding: the simulation and the reference sum in
            blocks): every signal is built from the whole episode's draws, and
            the simulation, the measurements and the outliers are causal (an
            outlier model sees each step's measurements alone). A single env
            builds a prefix of each episode and the rest only if the episode
            lasts that long.

        Returns
        -------
        Episode
            Arrays of shape ``(N, steps, ...)``.
        """
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        S = T if steps is None else as_positive_int("steps", steps)
        if S > T:
            raise ValueError(f"steps must be at most the horizon {T}; got {S}")
        lay = _layout(self, T)
        z, u = np.asarray(z, dtype=np.float64), np.asarray(u, dtype=np.float64)
        N = z.shape[0] if z.ndim else 0
        if z.shape != (N, lay.n_normal) or u.shape != (N, lay.n_uniform):
            raise DimensionError(
                f"z and u must have shapes (N, {lay.n_normal}) and (N, {lay.n_uniform}) (the "
                f"draws of {T}-step episodes); got {z.shape} and {u.shape}"
            )
        return _episodes(self, lay, z, u, T, S)

    def n_draws(self, horizon: int | None = None) -> tuple[int, int]:
        """Random numbers one episode consumes: ``(standard normals, uniforms)``.

        An episode of ``T`` steps is exactly ``noise.draw(rng, 1, *n_draws(T))``
        mapped to its signals: the initial state, the four noise and input
        models and the sensing schedule (see :func:`_layout` for the order).
        """
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        lay = _layout(self, T)
        return lay.n_normal, lay.n_uniform


@dataclass(frozen=True)
class _Layout:
    """Where each model's draws sit in an episode's row of normals and of uniforms."""

    n_normal: int
    n_uniform: int
    z0: slice
    w: tuple[slice, slice]
    v: tuple[slice, slice]
    r: tuple[slice, slice]
    mask: slice
    outliers: tuple[slice, slice]
    start: slice


_LAYOUTS: dict[tuple[int, int], tuple[Scenario, _Layout]] = {}


def _layout(scenario: Scenario, T: int) -> _Layout:
    """The draw layout of one episode of ``T`` steps (cached per scenario object).

    Normals: ``z0`` (n), process noise, measurement noise, excitation, outliers;
    uniforms: the random start, the same four, then the dropout. The order is
    part of the definition of an episode: changing it changes every seed's data.
    """
    hit = _LAYOUTS.get((id(scenario), T))
    if hit is not None and hit[0] is scenario:
        return hit[1]
    plant = scenario.plant
    z_at, u_at = plant.n, 1 if scenario.random_start > 0 else 0
    z0, start = slice(0, z_at), slice(0, u_at)
    spans = []
    for kz, ku in (
        scenario.process_noise.n_draws(T, plant.q),
        scenario.measurement_noise.n_draws(T, plant.r),
        scenario.excitation.n_draws(T, plant.m),
        scenario.outliers.n_draws(T, plant.p),
    ):
        spans.append((slice(z_at, z_at + kz), slice(u_at, u_at + ku)))
        z_at, u_at = z_at + kz, u_at + ku
    k_mask = scenario.sensing.n_draws(T)
    mask = slice(u_at, u_at + k_mask)
    layout = _Layout(z_at, u_at + k_mask, z0, spans[0], spans[1], spans[2], mask, spans[3], start)
    if len(_LAYOUTS) >= 256:
        _LAYOUTS.clear()
    _LAYOUTS[(id(scenario), T)] = (scenario, layout)
    return layout


def _raw_draws(
    layout: _Layout, rngs: list[np.random.Generator], N: int
) -> tuple[FloatArray, FloatArray]:
    """Normals (N, n_normal) and uniforms (N, n_uniform): two calls per generator."""
    if len(rngs) == 1:
        return draw(rngs[0], N, layout.n_normal, layout.n_uniform)
    z = np.empty((N, layout.n_normal))
    u = np.empty((N, layout.n_uniform))
    for i, gen in enumerate(rngs):
        gen.standard_normal(out=z[i])
        gen.random(out=u[i])
    return z, u


def _generate(scenario: Scenario, rngs: list[np.random.Generator], N: int, T: int) -> Episode:
    lay = _layout(scenario, T)
    z, u = _raw_draws(lay, rngs, N)
    return _episodes(scenario, lay, z, u, T, T)


def _episodes(
    scenario: Scenario, lay: _Layout, z: FloatArray, u: FloatArray, T: int, S: int
) -> Episode:
    """Steps ``0 .. S-1`` of the ``T``-step episodes of draws ``z, u`` (``episodes_from_draws``)."""
    plant = scenario.plant
    N = len(z)
    if scenario.random_start > 0:
        first = (u[:, lay.start.start] * scenario.random_start).astype(np.int64)
        start = np.minimum(first, scenario.random_start - 1)
    else:
        start = np.zeros(N, dtype=np.int64)
    if S == T:
        w_unit = scenario.process_noise.from_draws(z[:, lay.w[0]], u[:, lay.w[1]], T, plant.q)
        v_unit = scenario.measurement_noise.from_draws(z[:, lay.v[0]], u[:, lay.v[1]], T, plant.r)
        r = scenario.excitation.from_draws(z[:, lay.r[0]], u[:, lay.r[1]], T, plant.m, start)
        mask = scenario.sensing.masks_from_draws(u[:, lay.mask], T, start)
    else:
        w_unit = scenario.process_noise.prefix_from_draws(
            z[:, lay.w[0]], u[:, lay.w[1]], T, plant.q, S
        )
        v_unit = scenario.measurement_noise.prefix_from_draws(
            z[:, lay.v[0]], u[:, lay.v[1]], T, plant.r, S
        )
        r = scenario.excitation.prefix_from_draws(
            z[:, lay.r[0]], u[:, lay.r[1]], T, plant.m, start, S
        )
        mask = scenario.sensing.prefix_masks_from_draws(u[:, lay.mask], T, start, S)

    sqrt_P0, sqrt_Q, sqrt_R = _noise_roots(plant)
    x0 = plant.x0_mean + z[:, lay.z0] @ sqrt_P0.T
    w = w_unit @ sqrt_Q.T
    v = v_unit @ sqrt_R.T
    x, u_applied = simulate(plant, x0, r, w)
    y_clean = np.where(mask, x @ plant.C.T + v @ plant.D.T, 0.0)
    if isinstance(scenario.outliers, NoOutliers):
        y, flags = y_clean, np.zeros_like(mask)
    else:
        oz, ou = lay.outliers
        if S == T:
            ys, fl = scenario.outliers.from_draws(z[:, oz], u[:, ou], y_clean, mask, start)
        else:
            ys, fl = scenario.outliers.prefix_from_draws(
                z[:, oz], u[:, ou], y_clean, mask, start, T
            )
        y, flags = np.where(mask, ys, 0.0), fl & mask
    return Episode(
        x=x, u=u_applied, y=y, y_clean=y_clean, mask=mask, outliers=flags, w=w, v=v, start=start
    )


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
    # Everything that does not depend on x is one matmul over the whole episode.
    drive = r @ plant.B.T + w @ plant.G.T  # (N, T, n)
    scan = AffineScan.cached(plant.A_cl, T, block_size(N, plant.n, T))
    x = scan(np.asarray(x0, dtype=np.float64), drive[:, : T - 1])
    u = r if plant.F is None else r - x @ plant.F.T
    return x, u


# --------------------------------------------------------------------------- noise roots

_ROOTS: dict[int, tuple[Plant, FloatArray, FloatArray, FloatArray]] = {}


def _noise_roots(plant: Plant) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``noise_covariance_sqrt`` of ``P0``, ``Q`` and ``R`` (cached per plant object)."""
    hit = _ROOTS.get(id(plant))
    if hit is None or hit[0] is not plant:
        if len(_ROOTS) > 64:
            _ROOTS.clear()
        S_P0, S_Q, S_R = (noise_covariance_sqrt(M) for M in (plant.P0, plant.Q, plant.R))
        hit = _ROOTS[id(plant)] = (plant, S_P0, S_Q, S_R)
    return hit[1], hit[2], hit[3]
