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
``cartpole``            ``cartpole``        every step      Gaussian; LQR loop, input r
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
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from baselines._validation import as_positive_int
from baselines.errors import DimensionError, UnknownNameError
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
    draw,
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

    def n_draws(self, T: int, d: int) -> tuple[int, int]:
        counts = [m.n_draws(T, d) for m in self.models]
        return sum(c[0] for c in counts), sum(c[1] for c in counts) + d  # + the choices

    def from_draws(self, z: FloatArray, u: FloatArray, T: int, d: int) -> FloatArray:
        K = len(self.models)
        parts, iz, iu = [], 0, 0
        for model in self.models:
            kz, ku = model.n_draws(T, d)
            parts.append(model.from_draws(z[:, iz : iz + kz], u[:, iu : iu + ku], T, d))
            iz, iu = iz + kz, iu + ku
        draws = np.stack(parts)  # (K, N, T, d)
        choice = np.minimum((u[:, iu : iu + d] * K).astype(np.int64), K - 1)[:, None, :]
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


# --------------------------------------------------------------------------- linear recursions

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


def block_size(N: int, n: int, T: int) -> int:
    """Steps per block for :class:`AffineScan` of ``N`` sequences of ``n`` states, ``T`` steps.

    A block trades ``b`` Python-level steps for small matmuls whose cost grows
    with ``N n^2 b``: long blocks pay off for a single episode (``reset`` of a
    single env) and up to a few dozen, the plain loop (1) for a wide batch
    (measured: 256 episodes of 3 states). The block matrices are kept below
    about 4 MB.
    """
    if N * n * n > 1024:
        return 1
    b = 32 if N <= 4 else 16
    while b > 4 and T * n * n * (b + 1) > 2**19:
        b //= 2
    return b


class AffineScan:
    """Evaluate ``x[k+1] = F_k x[k] + e[k]`` (``k = 0 .. T-2``) for a fixed ``F`` sequence.

    The states of ``b`` consecutive steps are an affine map of the block's first
    state and its ``b`` inputs: ``X_j = x[jb] Psi_j + E_j Gamma_j`` (row
    vectors), with the transition products in ``Psi_j`` and the block-Toeplitz
    ``Gamma_j`` built once. The inputs of all blocks go through one matmul and
    only the block starts are propagated in Python, so a recursion of ``T``
    steps costs ``T / b`` small operations instead of ``T``. ``b = 1`` is the
    plain loop. Results equal the loop up to floating-point rounding (sums
    taken in a different order).

    Parameters
    ----------
    F : ndarray, shape (n, n) or (T - 1, n, n)
        Constant or time-varying transition matrices.
    T : int
        Number of states ``x[0 .. T-1]``.
    b : int
        Steps per block (see :func:`block_size`).
    """

    _cache: ClassVar[dict[tuple[bytes, tuple[int, ...], int, int], AffineScan]] = {}

    def __init__(self, F: FloatArray, T: int, b: int) -> None:
        F = np.asarray(F, dtype=np.float64)
        n = F.shape[-1]
        self.T, self.b, self.n = T, b, n
        self.constant = F.ndim == 2
        if not self.constant and F.shape[0] != T - 1:
            raise ValueError(f"F must have shape ({T - 1}, {n}, {n}); got shape {F.shape}")
        self.F_T = np.swapaxes(F, -1, -2)
        self.Psi: NDArray[np.float64]
        self.Gamma: NDArray[np.float64]
        if b == 1:
            return
        nb = -(-T // b)  # blocks of b states cover x[0 .. T-1]
        self.nb = nb
        eye = np.eye(n)
        lag = np.arange(b + 1)[None, :] - np.arange(b)[:, None] - 1  # (l, i) -> i - l - 1
        causal = (lag >= 0)[:, None, :, None]
        lag = np.maximum(lag, 0)
        if self.constant:
            powers = [eye]
            for _ in range(b):
                powers.append(F @ powers[-1])
            P = np.stack(powers)  # P[d] = F^d
            # Row-vector form: x[s + i] = x[s] P[i]^T + sum_l e[s + l] P[i - l - 1]^T.
            self.Psi = P.transpose(2, 0, 1).reshape(n, (b + 1) * n)
            G = P[lag].transpose(0, 3, 1, 2) * causal  # (l, a, i, c) = P[i-l-1][c, a]
            self.Gamma = np.ascontiguousarray(G.reshape(b * n, (b + 1) * n))
        else:
            L = nb * b + 1
            Fp = np.broadcast_to(eye, (L + b, n, n)).copy()
            Fp[: T - 1] = F
            prod = np.empty((b + 1, L, n, n))  # prod[d, t] = F_{t+d-1} ... F_t
            prod[0] = eye
            for d in range(1, b + 1):
                prod[d] = Fp[d - 1 : d - 1 + L] @ prod[d - 1]
            starts = np.arange(nb) * b
            self.Psi = prod[:, starts].transpose(1, 3, 0, 2).reshape(nb, n, (b + 1) * n)
            t = starts[:, None, None] + np.arange(b)[None, :, None] + 1  # (j, l, 1)
            G = prod[lag[None], t].transpose(0, 1, 4, 2, 3) * causal[None]
            self.Gamma = np.ascontiguousarray(G.reshape(nb, b * n, (b + 1) * n))

    @classmethod
    def cached(cls, F: FloatArray, T: int, b: int) -> AffineScan:
        """A scan of ``F`` (built once per matrix, horizon and block size)."""
        F = np.asarray(F, dtype=np.float64)
        key = (F.tobytes(), F.shape, T, b)
        scan = cls._cache.get(key)
        if scan is None:
            if len(cls._cache) >= 64:
                cls._cache.pop(next(iter(cls._cache)))
            scan = cls._cache[key] = cls(F, T, b)
        return scan

    def __call__(self, x0: FloatArray, e: FloatArray) -> FloatArray:
        """States ``x`` (N, T, n) from ``x[0] = x0`` (N, n) and inputs ``e`` (N, T - 1, n)."""
        N, T, n, b = x0.shape[0], self.T, self.n, self.b
        if b == 1:
            x = np.empty((N, T, n))
            xk = x0
            for k in range(T - 1):
                x[:, k] = xk
                xk = xk @ (self.F_T if self.constant else self.F_T[k]) + e[:, k]
            x[:, T - 1] = xk
            return x
        nb, bn = self.nb, b * n
        E = np.zeros((N, nb * b, n))
        E[:, : T - 1] = e
        # Block-local responses, (nb, N, (b+1) n). A few episodes: one product;
        # more: one (N, bn) x (bn, (b+1) n) product per block (matmul over the
        # block axis), never one large product, which OpenBLAS would thread.
        if self.constant and N <= 4:
            local = (E.reshape(N * nb, bn) @ self.Gamma).reshape(N, nb, bn + n).transpose(1, 0, 2)
        else:
            local = np.matmul(E.reshape(N, nb, bn).transpose(1, 0, 2), self.Gamma)
        # Block starts: the only sequential part, nb small steps.
        starts = np.empty((nb, N, n))
        starts[0] = x0
        ends = local[:, :, bn:]
        if self.constant:
            end_map = self.Psi[:, bn:]
            for j in range(nb - 1):
                np.add(np.dot(starts[j], end_map), ends[j], out=starts[j + 1])
            if N <= 4:
                X = (starts.reshape(nb * N, n) @ self.Psi[:, :bn]).reshape(nb, N, bn)
            else:
                X = np.matmul(starts, self.Psi[:, :bn])
        else:
            end_maps = self.Psi[:, :, bn:]
            for j in range(nb - 1):
                np.add(np.dot(starts[j], end_maps[j]), ends[j], out=starts[j + 1])
            X = np.matmul(starts, self.Psi[:, :, :bn])
        X += local[:, :, :bn]
        return np.ascontiguousarray(X.transpose(1, 0, 2).reshape(N, nb * b, n)[:, :T])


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
    """Frequency (rad/sample) where the steady-state Kalman error system peaks.

    The error system is the one the disturbances actually drive: with unit-power
    ``w`` and ``v`` (the noise models' scaling), ``e[k+1|k] = (A - L C) e[k|k-1] +
    G sqrt(Q) w[k] - L D sqrt(R) v[k]``, the model the baselines use
    (:func:`obsgym.reference._disturbance_model`). Its largest singular value over
    frequency peaks at ``peak_frequency``; the result is clipped to
    ``[1e-3, pi]`` because :class:`~obsgym.noise.SinusoidNoise` needs a positive
    frequency (on ``mass_spring_damper`` the peak is at DC, so the sinusoid is the
    slowest one allowed: a random bias over an episode).
    """
    from baselines.hinf import peak_frequency
    from baselines.kalman_designs import kalman_steady_state

    design = kalman_steady_state(plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G)
    L = design.L
    sqrt_Q = noise_covariance_sqrt(plant.Q)
    sqrt_R = noise_covariance_sqrt(plant.R)
    A_e = plant.A - L @ plant.C
    B_e = np.hstack([plant.G @ sqrt_Q, -L @ plant.D @ sqrt_R])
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
            "Linearised cart-pole (unstable) under a fixed LQR state feedback u = r - F x; "
            "the estimator knows the closed loop A - B F and the Gaussian reference r (not "
            "u, which would reveal F x); position and angle measured."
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
    from obsgym import uncertain  # scenarios with per-episode unknowns (obsgym.uncertain)

    if name in uncertain.names():
        return uncertain.get(name, **changes)
    if name not in _PRESETS:
        choices = (*_PRESETS, *uncertain.names())
        close = difflib.get_close_matches(str(name), choices, n=3, cutoff=0.3)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise UnknownNameError(f"name must be one of {', '.join(choices)}; got {name!r}{hint}")
    scenario = _PRESET_CACHE.get(name)
    if scenario is None:
        # Scenarios are immutable: one object per preset lets envs share their
        # precomputed problem (scales, reference covariances).
        scenario = _PRESET_CACHE[name] = _PRESETS[name]()
    return scenario.replace(**changes) if changes else scenario
