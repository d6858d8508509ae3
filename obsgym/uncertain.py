"""Scenarios whose episodes draw unknowns ``theta``: mismatched parameters, noise levels, plants.

A learned estimator earns its keep when the model is uncertain: parameters
differ from unit to unit, noise levels are unknown, the plant is new. An
:class:`UncertainScenario` is a :class:`~obsgym.scenarios.Scenario` (its
``plant`` is the **nominal** plant, the model an engineer without ``theta``
has) plus a :class:`Prior` over per-episode unknowns ``theta``. Every episode
draws its ``theta`` from the env's ``np_random`` (the same seed gives the same
unknowns), builds its true plant from it and simulates that plant.

The priors are plain frozen dataclasses: copy one with
:func:`dataclasses.replace` and change its ranges. Each maps ``theta`` to the
episode's true model (:meth:`Prior.models`), so the clairvoyant Kalman filter,
a bank of filters over a grid of ``theta`` (:meth:`Prior.grid`) and a tuned
filter all use one definition.

======================  ============================  ====================================
prior                   theta (physical units)        plant
======================  ============================  ====================================
:class:`SpringDamperPrior`  stiffness k [N/m],        mass-spring-damper (ZOH), A and B
                        damping c [N s/m], uniform    depend on theta
:class:`WheelScalePrior`    wheel-speed scale factor  GPS/wheel: C[1, 1] = s
                        s [-], uniform
:class:`NoiseScalePrior`    Q and R factors in dB,    any plant: Q -> 10^(q/10) Q,
                        uniform in dB (log-uniform)   R -> 10^(r/10) R
:class:`RandomPlantPrior`   the entries of A, B, C    a fresh random stable plant
======================  ============================  ====================================

What stays fixed across episodes: ``G``, ``D``, ``x0_mean`` and ``P0`` of the
nominal plant (the initial state is drawn from the nominal prior, which every
filter here also starts from), the sensing schedule, the excitation. Every
drawn plant is detectable, by construction: the sampled spring-damper with
``C = [1, 0]`` is observable whenever ``k < m (pi / dt)^2`` (the ZOH loses
observability only when the continuous eigenvalues differ by a multiple of
``2 pi j / dt``), which :class:`SpringDamperPrior` enforces; the wheel scale
factor is bounded away from 0; noise scaling does not touch ``(A, C)``; a
random plant is Schur stable (hence detectable whatever ``C``) and is
redrawn for an observability margin (:class:`RandomPlantPrior`).

Presets (:func:`obsgym.presets.scenario`): ``mismatch`` (spring-damper,
registered as ``obsgym/Mismatch*-v0``), ``gps_wheel_mismatch`` (reachable
through ``scenario=``), ``noise_shift`` (``obsgym/NoiseShift*-v0``) and
``random_plant_observable`` (``obsgym/RandomPlantEstimate-v1``).

Examples
--------
>>> import numpy as np
>>> from obsgym import presets
>>> sc = presets.scenario("mismatch")
>>> ep = sc.generate(np.random.default_rng(0), n_episodes=3)
>>> ep.theta.shape, sc.prior.theta_names
((3, 2), ('stiffness [N/m]', 'damping [N s/m]'))
>>> bool(((0.5 <= ep.theta[:, 0]) & (ep.theta[:, 0] <= 4.5)).all())
True
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from baselines.bank import LinearModels
from baselines.errors import DimensionError
from baselines.validation import as_positive_float, as_positive_int
from obsgym.draws import draw
from obsgym.noise import noise_covariance_sqrt
from obsgym.plants import Plant
from obsgym.scenarios import Episode, Scenario, _layout

__all__ = [
    "NoiseScalePrior",
    "Prior",
    "RandomPlantPrior",
    "RotationPrior",
    "SpringDamperPrior",
    "UncertainEpisode",
    "UncertainScenario",
    "WheelScalePrior",
    "grid_points",
]

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- validation
def _bounds(
    name: str, value: Any, *, lower: float | None = None, what: str = ""
) -> tuple[float, float]:
    """A pair ``(low, high)`` of finite floats with ``low <= high`` (and ``low > lower``)."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high) of numbers; got {value!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise ValueError(f"{name} must be a pair of finite numbers{what}; got {value!r}")
    if lo > hi:
        raise ValueError(f"{name} must satisfy low <= high; got {value!r} (reversed)")
    if lower is not None and lo <= lower:
        raise ValueError(f"{name} must lie above {lower:g}{what}; got {value!r}")
    return lo, hi


def grid_points(bounds: tuple[tuple[float, float], ...], size: int | tuple[int, ...]) -> FloatArray:
    """Cell midpoints of a regular grid over a box, shape (prod(size), d).

    Coordinate ``j`` takes ``lo + (hi - lo) (i + 1/2) / size_j``, ``i = 0 ..
    size_j - 1`` (a point of zero width once when ``lo == hi``); the last
    coordinate varies fastest.

    Raises
    ------
    ValueError
        If a size is not a positive int or the number of sizes is not ``d``.
    """
    d = len(bounds)
    sizes = (size,) * d if isinstance(size, (int, np.integer)) else tuple(size)
    if len(sizes) != d:
        raise ValueError(f"grid_size must be an int or {d} ints; got {size!r}")
    axes = []
    for (lo, hi), s in zip(bounds, sizes):
        s = as_positive_int("grid_size", s)
        s = 1 if hi == lo else s
        axes.append(lo + (hi - lo) * (np.arange(s) + 0.5) / s)
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


# --------------------------------------------------------------------------- priors
class Prior(ABC):
    """A distribution of per-episode unknowns ``theta`` and the models they define.

    Subclasses are frozen dataclasses; they draw ``theta`` from a fixed number
    of standard normals and uniforms per episode (:meth:`n_draws`), so an
    episode's draws are a fixed slice of its generator's stream.
    """

    #: Names of the coordinates of theta with their units (``info["theta"]``).
    theta_names: tuple[str, ...]

    @abstractmethod
    def n_draws(self) -> tuple[int, int]:
        """Standard normals and uniforms one episode's ``theta`` consumes."""

    @abstractmethod
    def from_draws(self, z: FloatArray, u: FloatArray) -> FloatArray:
        """``theta`` (N, d) from normals (N, n_normal) and uniforms (N, n_uniform)."""

    @abstractmethod
    def models(self, nominal: Plant, theta: FloatArray) -> LinearModels:
        """The true models of the episodes with unknowns ``theta`` (N, d)."""

    @abstractmethod
    def check(self, nominal: Plant) -> None:
        """Raise ``ValueError`` when the prior does not fit the nominal plant."""

    def nominal_theta(self) -> FloatArray | None:
        """The nominal value of ``theta`` (d,), or None when there is none (random plants)."""
        return None

    def grid(self, size: int | tuple[int, ...]) -> FloatArray:
        """A grid of ``theta`` values (M, d) covering the prior (multiple-model banks)."""
        raise NotImplementedError(f"{type(self).__name__} has no theta grid")

    def bounds(self) -> tuple[tuple[float, float], ...]:
        """The box the prior covers, one pair per coordinate of theta."""
        raise NotImplementedError(f"{type(self).__name__} is not a box")

    def describe(self) -> str:
        """One line for ``obsgym list``."""
        return ", ".join(self.theta_names)

    def extreme_models(self, nominal: Plant) -> LinearModels:
        """Models at which ``lambda_min(Q)`` and ``lambda_max(C^T R^-1 C)`` are extreme.

        Box priors: the corners of the box (the presets' ``Q``, ``R`` and
        ``C`` are monotone in each coordinate of theta).
        """
        corners = np.array(np.meshgrid(*self.bounds(), indexing="ij")).reshape(
            len(self.bounds()), -1
        )
        return self.models(nominal, corners.T)

    def information_bounds(self, nominal: Plant) -> tuple[float, float]:
        """``mu = min(lambda_min(P0), min_theta lambda_min(Q))`` and
        ``nu = max_theta lambda_max(C^T R^-1 C)`` over the prior."""
        mod = self.extreme_models(nominal)
        lam_Q = np.linalg.eigvalsh(mod.Q).min()
        info = np.swapaxes(mod.C, 1, 2) @ np.linalg.solve(mod.R, mod.C)
        nu = float(np.linalg.eigvalsh(0.5 * (info + np.swapaxes(info, 1, 2))).max())
        mu = float(min(lam_Q, np.linalg.eigvalsh(nominal.P0).min()))
        return mu, nu


class _BoxPrior(Prior):
    """Independent coordinates, uniform on a box (in the units of ``theta``)."""

    def n_draws(self) -> tuple[int, int]:
        return 0, len(self.theta_names)

    def from_draws(self, z: FloatArray, u: FloatArray) -> FloatArray:
        lo, hi = (np.array(b) for b in zip(*self.bounds()))
        return lo + (hi - lo) * u

    def grid(self, size: int | tuple[int, ...]) -> FloatArray:
        return grid_points(self.bounds(), size)

    def describe(self) -> str:
        return ", ".join(
            f"{name} ~ U[{lo:g}, {hi:g}]" for name, (lo, hi) in zip(self.theta_names, self.bounds())
        )


@dataclass(frozen=True)
class SpringDamperPrior(_BoxPrior):
    """Unknown stiffness and damping of the mass-spring-damper, uniform on a box.

    The plant is ``m x'' + c x' + k x = u`` under a zero-order hold of period
    ``dt`` (:func:`obsgym.presets.mass_spring_damper`), position measured;
    ``theta = (k, c)`` in N/m and N s/m. The defaults (``k`` in [0.5, 4.5]
    around the nominal 2, ``c`` in [0.1, 0.9] around 0.5) with position
    noise std 0.1 give the nominal Kalman filter several dB over the
    clairvoyant one.

    Parameters
    ----------
    stiffness : (float, float)
        Bounds of ``k``, N/m; ``0 < low <= high``.
    damping : (float, float)
        Bounds of ``c``, N s/m; ``0 < low <= high`` (``c > 0`` keeps every
        drawn plant observable under sampling).
    mass : float
        Known mass, kg, > 0.
    dt : float
        Sampling period, s, > 0.
    """

    stiffness: tuple[float, float] = (0.5, 4.5)
    damping: tuple[float, float] = (0.1, 0.9)
    mass: float = 1.0
    dt: float = 0.1
    theta_names: tuple[str, ...] = field(default=("stiffness [N/m]", "damping [N s/m]"), init=False)

    def __post_init__(self) -> None:
        unit = " (N/m, a stiffness must be positive)"
        object.__setattr__(
            self, "stiffness", _bounds("stiffness", self.stiffness, lower=0.0, what=unit)
        )
        unit = " (N s/m, a damping must be positive)"
        object.__setattr__(self, "damping", _bounds("damping", self.damping, lower=0.0, what=unit))
        object.__setattr__(self, "mass", as_positive_float("mass", self.mass))
        object.__setattr__(self, "dt", as_positive_float("dt", self.dt))
        with np.errstate(over="ignore"):
            k_max = float(self.mass * (np.pi / np.float64(self.dt)) ** 2)
        if self.stiffness[1] >= k_max:
            raise ValueError(
                f"stiffness must stay below m (pi / dt)^2 = {k_max:.4g} N/m (above it the "
                f"sampled plant can lose observability); got {self.stiffness!r}"
            )

    def bounds(self) -> tuple[tuple[float, float], ...]:
        return (self.stiffness, self.damping)

    def nominal_theta(self) -> FloatArray:
        return np.array([np.mean(self.stiffness), np.mean(self.damping)])

    def check(self, nominal: Plant) -> None:
        if nominal.n != 2 or nominal.m != 1 or nominal.p != 1:
            raise ValueError(
                "plant must be a mass-spring-damper (n = 2, m = 1, p = 1) for a SpringDamperPrior; "
                f"got n={nominal.n}, m={nominal.m}, p={nominal.p}"
            )
        if nominal.dt is not None and not np.isclose(self.dt, nominal.dt, rtol=1e-9, atol=0.0):
            raise ValueError(
                f"dt must be the nominal plant's sampling period {nominal.dt:g} s (the true "
                f"plants are sampled as the nominal one); got {self.dt!r}"
            )

    def models(self, nominal: Plant, theta: FloatArray) -> LinearModels:
        N = theta.shape[0]
        m, h = self.mass, self.dt
        # ZOH of [[A_c, B_c], [0, 0]] per episode (one 3x3 expm each).
        M = np.zeros((N, 3, 3))
        M[:, 0, 1] = 1.0
        M[:, 1, 0] = -theta[:, 0] / m
        M[:, 1, 1] = -theta[:, 1] / m
        M[:, 1, 2] = 1.0 / m
        E = np.stack([scipy.linalg.expm(Mi * h) for Mi in M])
        return _models(nominal, A=E[:, :2, :2], B=E[:, :2, 2:])


@dataclass(frozen=True)
class WheelScalePrior(_BoxPrior):
    """Unknown scale factor of a wheel-speed sensor: ``y_wheel = s v + noise``, uniform.

    ``theta = (s,)`` (dimensionless); it multiplies the entry
    ``C[channel, state]`` of the nominal plant (the GPS/wheel plant's wheel
    channel 1 reads velocity, state 1).

    Parameters
    ----------
    scale : (float, float)
        Bounds of ``s``; ``0 < low <= high`` (0 would blind the sensor).
    channel, state : int
        Which entry of ``C`` is scaled.
    """

    scale: tuple[float, float] = (0.9, 1.1)
    channel: int = 1
    state: int = 1
    theta_names: tuple[str, ...] = field(default=("wheel_scale [-]",), init=False)

    def __post_init__(self) -> None:
        what = " (a scale factor of 0 or below blinds or inverts the sensor)"
        object.__setattr__(self, "scale", _bounds("scale", self.scale, lower=0.0, what=what))
        as_positive_int("channel", self.channel, minimum=0)
        as_positive_int("state", self.state, minimum=0)

    def bounds(self) -> tuple[tuple[float, float], ...]:
        return (self.scale,)

    def nominal_theta(self) -> FloatArray:
        return np.array([1.0])

    def check(self, nominal: Plant) -> None:
        if self.channel >= nominal.p or self.state >= nominal.n:
            raise ValueError(
                f"channel and state must index C of shape {nominal.C.shape}; "
                f"got channel={self.channel}, state={self.state}"
            )
        if nominal.C[self.channel, self.state] == 0.0:
            raise ValueError(f"C[{self.channel}, {self.state}] must be nonzero to be scaled; got 0")

    def models(self, nominal: Plant, theta: FloatArray) -> LinearModels:
        C = np.broadcast_to(nominal.C, (theta.shape[0], *nominal.C.shape)).copy()
        C[:, self.channel, self.state] *= theta[:, 0]
        return _models(nominal, C=C)


@dataclass(frozen=True)
class NoiseScalePrior(_BoxPrior):
    """Unknown noise levels: ``Q`` and ``R`` scaled by independent log-uniform factors.

    ``theta = (q_db, r_db)``: the episode's ``Q = 10^(q_db / 10) Q_nominal``
    and ``R = 10^(r_db / 10) R_nominal``, each uniform in dB (log-uniform in
    the factor). Any finite dB bounds keep ``Q`` PSD and ``R`` positive
    definite.

    Parameters
    ----------
    q_db, r_db : (float, float)
        Bounds in dB (finite, ``low <= high``); default +-10 dB.
    """

    q_db: tuple[float, float] = (-10.0, 10.0)
    r_db: tuple[float, float] = (-10.0, 10.0)
    theta_names: tuple[str, ...] = field(default=("q_factor [dB]", "r_factor [dB]"), init=False)

    def __post_init__(self) -> None:
        what = " in dB (a factor of 0 or infinity is not a covariance)"
        object.__setattr__(self, "q_db", _bounds("q_db", self.q_db, what=what))
        object.__setattr__(self, "r_db", _bounds("r_db", self.r_db, what=what))

    def bounds(self) -> tuple[tuple[float, float], ...]:
        return (self.q_db, self.r_db)

    def nominal_theta(self) -> FloatArray:
        return np.zeros(2)

    def check(self, nominal: Plant) -> None:
        return None

    def models(self, nominal: Plant, theta: FloatArray) -> LinearModels:
        fq = 10.0 ** (theta[:, 0] / 10.0)
        fr = 10.0 ** (theta[:, 1] / 10.0)
        return _models(
            nominal,
            Q=fq[:, None, None] * nominal.process_cov,
            R=fr[:, None, None] * nominal.measurement_cov,
        )

    def noise_factors(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Standard-deviation factors of ``w`` and ``v``, each (N,)."""
        return 10.0 ** (theta[:, 0] / 20.0), 10.0 ** (theta[:, 1] / 20.0)


@dataclass(frozen=True)
class RotationPrior(_BoxPrior):
    """True model rotated from the nominal one by ``R(alpha)``, alpha uniform (degrees).

    ``R(alpha) = [[cos alpha, -sin alpha], [sin alpha, cos alpha]]``, ``theta =
    (alpha,)`` in degrees. ``matrix="C"``: the true ``C = C_nominal R(alpha)``
    (the observation-model mismatch of the KalmanNet papers, ``H_rotated = H
    R``); ``matrix="A"``: the true ``A = A_nominal R(alpha)`` (their
    evolution-model mismatch, ``F_rotated = F R``). ``angle_deg = (a, a)``
    fixes the rotation (a prior of one point: an estimator that knows the
    prior knows the true model).

    Parameters
    ----------
    angle_deg : (float, float)
        Bounds of ``alpha`` in degrees (finite, ``low <= high``).
    matrix : {"A", "C"}
        Which matrix is rotated.
    """

    angle_deg: tuple[float, float] = (10.0, 10.0)
    matrix: str = "C"
    theta_names: tuple[str, ...] = field(default=("rotation [deg]",), init=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "angle_deg", _bounds("angle_deg", self.angle_deg, what=" in degrees")
        )
        if self.matrix not in ("A", "C"):
            raise ValueError(f"matrix must be 'A' or 'C'; got {self.matrix!r}")

    def bounds(self) -> tuple[tuple[float, float], ...]:
        return (self.angle_deg,)

    def nominal_theta(self) -> FloatArray:
        return np.zeros(1)

    def check(self, nominal: Plant) -> None:
        if nominal.n != 2:
            raise ValueError(f"plant must have n = 2 states for a RotationPrior; got n={nominal.n}")

    def models(self, nominal: Plant, theta: FloatArray) -> LinearModels:
        a = np.deg2rad(theta[:, 0])
        c, s = np.cos(a), np.sin(a)
        R = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
        if self.matrix == "A":
            return _models(nominal, A=nominal.A @ R)
        return _models(nominal, C=nominal.C @ R)


@dataclass(frozen=True)
class RandomPlantPrior(Prior):
    """A fresh random stable observable plant per episode.

    Distribution (one candidate): ``A = rho M / max|eig(M)|`` with ``M``
    standard normal (n, n) and ``rho`` uniform in ``radius`` (so every
    eigenvalue lies inside radius ``rho <= radius[1] < 1``); ``B`` standard
    normal (n, m) divided by ``sqrt(n)``; ``C`` standard normal (p, n) with
    each row scaled to unit norm. Noise: ``G = I``, ``Q = q I``, ``D = I``,
    ``R = r I`` (the nominal plant's). Redraw rule: each episode draws
    ``candidates`` candidates and keeps the first whose PBH observability
    margin ``min_lambda sigma_min([lambda I - A; C])`` is at least
    ``min_margin``; if none is, the candidate of largest margin (still
    detectable: ``A`` is Schur).

    ``basis`` fixes the coordinates of the state:

    - ``"random"``: the candidate as drawn. The law of ``(A, B, C)`` is then
      invariant under ``(A, B, C) -> (A, -B, -C)`` (and the noise under
      ``x -> -x``), so a plant and its mirror give the same data and
      ``E[x | y, u] = 0``: without the plant, no estimator beats the prior
      mean (``obsgym/RandomPlantEstimate-v0``).
    - ``"observable"``: the same candidate in observability
      canonical form, ``x_o = O x`` with ``O = [C; C A; ...; C A^(n-1)]``:
      ``A_o = O A O^-1`` is the companion matrix of ``A``'s characteristic
      polynomial (ones on the superdiagonal, last row ``-a_0 ... -a_(n-1)``),
      ``B_o = O B``, ``C_o = [1, 0, ..., 0]``. ``G``, ``Q``, ``R`` and ``P0``
      stay the nominal plant's, in these coordinates. The state is then the
      noise-free output and its next ``n - 1`` predictions, which the data
      identify: the in-context problem of Balim et al. is well posed
      (``obsgym/RandomPlantEstimate-v1``). The eigenvalues, hence stability,
      and observability are those of the candidate (``O`` is invertible for
      an observable candidate; the rule above picks one). With ``p > 1``
      outputs (``p <= n``) the form is the Luenberger (Popov-order)
      observability form: ``x_o = T x`` with the rows of ``T`` taken from
      ``c_1, ..., c_p, c_1 A, ..., c_p A, c_1 A^2, ...`` in this order,
      skipping a row (and every later row of its chain ``c_i A^j``) that
      depends on those taken, until ``n`` are taken; ``A_o = T A T^-1``,
      ``B_o = T B``, ``C_o = C T^-1`` (``C_o`` has a 1 in the column of each
      ``c_i``). The state is again noise-free outputs and their predictions
      ``c_i A^j x``, which do not depend on the coordinates of the candidate.

    ``theta`` is the plant itself: ``vec(A), vec(B), vec(C)`` (row-major), so
    ``info["theta"]`` and the clairvoyant filter need nothing else.

    Parameters
    ----------
    n, m, p : int
        States, inputs, outputs (>= 1).
    radius : (float, float)
        Bounds of the spectral radius, ``0 < low <= high < 1``.
    min_margin : float
        Observability margin a candidate needs, >= 0.
    candidates : int
        Candidates per episode, >= 1.
    basis : {"random", "observable"}
        Coordinates of the state (above); ``"observable"`` needs ``p <= n``.

    Raises
    ------
    ValueError
        On bad bounds, an unknown ``basis`` or ``"observable"`` with ``p > n``,
        or when not one of 256 probe candidates reaches ``min_margin`` (the
        distribution cannot produce an observable plant).
    """

    n: int = 3
    m: int = 1
    p: int = 1
    radius: tuple[float, float] = (0.5, 0.95)
    min_margin: float = 0.02
    candidates: int = 4
    basis: str = "random"
    theta_names: tuple[str, ...] = field(default=(), init=False)

    BASES: ClassVar[tuple[str, ...]] = ("random", "observable")

    def __post_init__(self) -> None:
        for name in ("n", "m", "p", "candidates"):
            as_positive_int(name, getattr(self, name))
        if self.basis not in self.BASES:
            raise ValueError(f"basis must be one of {self.BASES}; got {self.basis!r}")
        if self.basis == "observable" and self.p > self.n:
            raise ValueError(
                f"p must be at most n={self.n} with basis='observable' (the outputs are "
                f"states of the observability form); got p={self.p!r}"
            )
        radius = _bounds("radius", self.radius, lower=0.0, what=" (a spectral radius in (0, 1))")
        if radius[1] >= 1.0:
            raise ValueError(f"radius must lie in (0, 1) (stable plants); got {self.radius!r}")
        object.__setattr__(self, "radius", radius)
        if not (np.isfinite(self.min_margin) and self.min_margin >= 0):
            raise ValueError(f"min_margin must be a finite number >= 0; got {self.min_margin!r}")
        n, m, p = self.n, self.m, self.p
        names = (
            [f"A[{i},{j}]" for i in range(n) for j in range(n)]
            + [f"B[{i},{j}]" for i in range(n) for j in range(m)]
            + [f"C[{i},{j}]" for i in range(p) for j in range(n)]
        )
        object.__setattr__(self, "theta_names", tuple(names))
        z, u = draw(np.random.default_rng(0), 256, *self._one_draw())
        if self._margins(*self._candidates(z, u)[:2]).max() < self.min_margin:
            raise ValueError(
                "min_margin must be reachable: the distribution cannot produce an observable "
                f"plant with n={n}, p={p}, radius={radius}; got min_margin={self.min_margin!r} "
                "(no probe candidate reached it)"
            )

    def _one_draw(self) -> tuple[int, int]:
        n, m, p = self.n, self.m, self.p
        return n * n + n * m + p * n, 1

    def n_draws(self) -> tuple[int, int]:
        kz, ku = self._one_draw()
        return self.candidates * kz, self.candidates * ku

    def _candidates(
        self, z: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """A (K, n, n), C (K, p, n), B (K, n, m) of K candidates from their draws."""
        n, m, p = self.n, self.m, self.p
        K = z.shape[0]
        Mx = z[:, : n * n].reshape(K, n, n)
        B = z[:, n * n : n * n + n * m].reshape(K, n, m) / np.sqrt(n)
        C = z[:, n * n + n * m :].reshape(K, p, n)
        C = C / np.maximum(np.linalg.norm(C, axis=-1, keepdims=True), 1e-12)
        lo, hi = self.radius
        rho = lo + (hi - lo) * u[:, 0]
        sr = np.max(np.abs(np.linalg.eigvals(Mx)), axis=-1)
        A = Mx * (rho / np.maximum(sr, 1e-12))[:, None, None]
        return A, C, B

    @staticmethod
    def _margins(A: FloatArray, C: FloatArray) -> FloatArray:
        """PBH margin ``min_lambda sigma_min([lambda I - A; C])`` per candidate, (K,)."""
        n = A.shape[-1]
        lam = np.linalg.eigvals(A)  # (K, n)
        eye = np.eye(n)
        stacked = np.concatenate(
            [
                lam[..., None, None] * eye - A[:, None].astype(complex),
                np.broadcast_to(C[:, None], (A.shape[0], n, *C.shape[1:])).astype(complex),
            ],
            axis=-2,
        )
        sv = np.linalg.svd(stacked, compute_uv=False)[..., -1]  # (K, n)
        return np.asarray(sv.min(axis=-1), dtype=np.float64)

    def from_draws(self, z: FloatArray, u: FloatArray) -> FloatArray:
        N, K = z.shape[0], self.candidates
        kz, ku = self._one_draw()
        A, C, B = self._candidates(z.reshape(N * K, kz), u.reshape(N * K, ku))
        margin = self._margins(A, C).reshape(N, K)
        ok = margin >= self.min_margin
        pick = np.where(ok.any(axis=1), np.argmax(ok, axis=1), np.argmax(margin, axis=1))
        idx = np.arange(N) * K + pick
        A, C, B = A[idx], C[idx], B[idx]
        if self.basis == "observable":
            form = self._observable_form if self.p == 1 else _popov_form
            A, B, C = form(A, B, C)
        return np.concatenate([A.reshape(N, -1), B.reshape(N, -1), C.reshape(N, -1)], axis=1)

    @staticmethod
    def _observable_form(
        A: FloatArray, B: FloatArray, C: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Observability canonical form of single-output plants, batched.

        Parameters
        ----------
        A : ndarray, shape (N, n, n)
        B : ndarray, shape (N, n, m)
        C : ndarray, shape (N, 1, n)

        Returns
        -------
        A_o : ndarray, shape (N, n, n)
            Companion matrix: ``A_o[i, i + 1] = 1`` for ``i < n - 1``, last row
            ``-(a_0, ..., a_(n-1))`` of ``det(lambda I - A) = lambda^n + a_(n-1)
            lambda^(n-1) + ... + a_0`` (Cayley-Hamilton: ``C A^n = -sum_i a_i C A^i``).
        B_o : ndarray, shape (N, n, m)
            ``O B`` with ``O = [C; C A; ...; C A^(n-1)]``.
        C_o : ndarray, shape (N, 1, n)
            ``[1, 0, ..., 0]``.
        """
        N, n = A.shape[0], A.shape[-1]
        rows = [C[:, 0, :]]
        for _ in range(n - 1):
            rows.append(np.einsum("ki,kij->kj", rows[-1], A))
        O = np.stack(rows, axis=1)  # (N, n, n)
        coeffs = np.ones((N, 1), dtype=complex)  # prod_i (lambda - lambda_i), highest power first
        for lam in np.linalg.eigvals(A).T:
            shifted = np.pad(coeffs, ((0, 0), (1, 0)))
            coeffs = np.pad(coeffs, ((0, 0), (0, 1))) - lam[:, None] * shifted
        coeffs = coeffs.real  # (N, n + 1): 1, a_(n-1), ..., a_0
        A_o = np.zeros_like(A)
        A_o[:, np.arange(n - 1), np.arange(1, n)] = 1.0
        A_o[:, -1, :] = -coeffs[:, :0:-1]
        C_o = np.zeros_like(C)
        C_o[:, 0, 0] = 1.0
        return A_o, O @ B, C_o

    def split(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``A`` (N, n, n), ``B`` (N, n, m), ``C`` (N, p, n) of plants ``theta`` (N, d)."""
        n, m, p = self.n, self.m, self.p
        N = theta.shape[0]
        A = theta[:, : n * n].reshape(N, n, n)
        B = theta[:, n * n : n * n + n * m].reshape(N, n, m)
        C = theta[:, n * n + n * m :].reshape(N, p, n)
        return A, B, C

    def check(self, nominal: Plant) -> None:
        if (nominal.n, nominal.m, nominal.p) != (self.n, self.m, self.p):
            raise ValueError(
                f"plant must have n={self.n}, m={self.m}, p={self.p} like the RandomPlantPrior; "
                f"got n={nominal.n}, m={nominal.m}, p={nominal.p}"
            )

    def models(self, nominal: Plant, theta: FloatArray) -> LinearModels:
        A, B, C = self.split(theta)
        return _models(nominal, A=A, B=B, C=C)

    def information_bounds(self, nominal: Plant) -> tuple[float, float]:
        """``mu`` from the fixed ``Q`` and ``P0``; ``nu = p / lambda_min(R)`` (unit-norm C rows).

        ``C^T R^-1 C <= lambda_min(R)^-1 C^T C`` and ``lambda_max(C^T C) <=
        ||C||_F^2 = p``.
        """
        mu = float(
            min(np.linalg.eigvalsh(nominal.process_cov).min(), np.linalg.eigvalsh(nominal.P0).min())
        )
        return mu, self.p / float(np.linalg.eigvalsh(nominal.measurement_cov).min())

    def describe(self) -> str:
        lo, hi = self.radius
        coordinates = (
            "observability canonical form" if self.basis == "observable" else "unit-norm C rows"
        )
        return (
            f"a random plant per episode (n={self.n}, m={self.m}, p={self.p}, spectral radius "
            f"~ U[{lo:g}, {hi:g}], {coordinates})"
        )


def _popov_form(
    A: FloatArray, B: FloatArray, C: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Luenberger observability form (Popov order) of multi-output plants, batched.

    Parameters
    ----------
    A : ndarray, shape (N, n, n)
    B : ndarray, shape (N, n, m)
    C : ndarray, shape (N, p, n)

    Returns
    -------
    A_o, B_o, C_o : ndarray, shapes (N, n, n), (N, n, m), (N, p, n)
        ``T A T^-1``, ``T B``, ``C T^-1`` with ``T``'s rows the first ``n``
        independent rows of ``c_1, ..., c_p, c_1 A, ..., c_p A, ...`` (a
        dependent row ends its chain; relative tolerance 1e-9).
    """
    N, n = A.shape[0], A.shape[-1]
    p = C.shape[1]
    T = np.empty((N, n, n))
    for k in range(N):
        rows: list[FloatArray] = []
        basis = np.zeros((0, n))
        live = list(range(p))
        current = C[k].copy()
        while len(rows) < n and live:
            for i in list(live):
                r = current[i]
                resid = r - basis.T @ (basis @ r)
                if np.linalg.norm(resid) <= 1e-9 * max(float(np.linalg.norm(r)), 1e-300):
                    live.remove(i)
                    continue
                rows.append(r)
                basis = np.vstack([basis, resid / np.linalg.norm(resid)])
                if len(rows) == n:
                    break
            current = current @ A[k]
        T[k] = np.array(rows)
    T_inv = np.linalg.inv(T)
    return T @ A @ T_inv, T @ B, C @ T_inv


def _check_finite_models(prior: Prior, nominal: Plant) -> None:
    """One clear error when the prior's models overflow or lose a positive definite ``R``.

    The information bounds of the prior (:meth:`Prior.information_bounds`, from its
    extreme models) must be finite, which needs finite ``A``, ``B``, ``C``, ``Q``
    and an invertible ``R`` at the ends of the prior.
    """
    try:
        with np.errstate(all="ignore"):
            mu, nu = prior.information_bounds(nominal)
            ok = bool(np.isfinite(mu) and np.isfinite(nu) and nu >= 0.0)
    except (ArithmeticError, np.linalg.LinAlgError):
        ok = False
    if not ok:
        raise ValueError(
            "prior must give finite models with a positive definite measurement covariance "
            f"on the plant {nominal.name!r} (its bounds overflow or underflow the model); "
            f"got {prior!r}"
        )


def _models(nominal: Plant, **given: FloatArray) -> LinearModels:
    """The nominal plant's model with some matrices replaced per episode (N taken from them)."""
    N = next(iter(given.values())).shape[0]
    base = {
        "A": nominal.A,
        "B": nominal.B,
        "C": nominal.C,
        "Q": nominal.process_cov,
        "R": nominal.measurement_cov,
    }
    arrays = {
        k: np.ascontiguousarray(given[k]) if k in given else np.broadcast_to(v, (N, *v.shape))
        for k, v in base.items()
    }
    return LinearModels(**arrays)


# --------------------------------------------------------------------------- scenario
@dataclass(frozen=True, eq=False)
class UncertainEpisode(Episode):
    """A batch of episodes with their unknowns.

    Attributes
    ----------
    theta : ndarray, shape (N, d)
        The episodes' unknowns in physical units (:attr:`Prior.theta_names`).
    """

    theta: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))


@dataclass(frozen=True, eq=False)
class UncertainScenario(Scenario):
    """A scenario whose episodes draw unknowns ``theta`` from a :class:`Prior`.

    ``plant`` is the nominal plant (what an estimator without ``theta`` knows;
    what a Gain env's observer runs); each episode simulates its own true plant
    ``prior.models(plant, theta)``. Noise models must be Gaussian and there are
    no outliers: the yardstick is the clairvoyant Kalman filter, the MMSE
    estimator of the episode's true plant.

    Parameters
    ----------
    prior : Prior
        The distribution of the unknowns.
    **fields
        Those of :class:`~obsgym.scenarios.Scenario` (``reference`` must stay
        ``"kalman"``; the plant must have no state feedback).
    """

    prior: Prior | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.prior, Prior):
            raise TypeError(f"prior must be an obsgym.uncertain.Prior; got {self.prior!r}")
        self.prior.check(self.plant)
        _check_finite_models(self.prior, self.plant)
        if self.reference != "kalman":
            raise ValueError(
                f"reference must be 'kalman' (the clairvoyant filter) on an UncertainScenario; "
                f"got {self.reference!r}"
            )
        if self.plant.F is not None:
            raise ValueError("plant must have no state feedback F on an UncertainScenario; got F")
        if not self.gaussian:
            raise ValueError(
                "process_noise, measurement_noise and outliers must be Gaussian and none on an "
                f"UncertainScenario (the clairvoyant Kalman filter is its yardstick); got "
                f"{self.process_noise.describe()}, {self.measurement_noise.describe()}, "
                f"{type(self.outliers).__name__}"
            )

    @property
    def theta_names(self) -> tuple[str, ...]:
        """Names (with units) of the coordinates of ``info["theta"]``."""
        assert self.prior is not None
        return self.prior.theta_names

    def models(self, theta: FloatArray) -> LinearModels:
        """The true models of episodes with unknowns ``theta`` (N, d)."""
        assert self.prior is not None
        return self.prior.models(self.plant, np.asarray(theta, dtype=np.float64))

    def generate(
        self, rng: np.random.Generator, n_episodes: int = 1, horizon: int | None = None
    ) -> UncertainEpisode:
        N = as_positive_int("n_episodes", n_episodes)
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        return _generate_uncertain(self, [rng], N, T)

    def generate_each(
        self, rngs: list[np.random.Generator], horizon: int | None = None
    ) -> UncertainEpisode:
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        return _generate_uncertain(self, rngs, len(rngs), T)

    #: Each episode's plant is simulated step by step over the whole horizon and its
    #: clairvoyant reference needs the whole episode: a prefix saves nothing.
    cheap_prefix = False

    def draw_each(
        self, rngs: list[np.random.Generator], horizon: int | None = None
    ) -> tuple[FloatArray, FloatArray]:
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        return _uncertain_draws(self, rngs, len(rngs), T)

    def episodes_from_draws(
        self, z: FloatArray, u: FloatArray, horizon: int | None = None, steps: int | None = None
    ) -> UncertainEpisode:
        T = self.horizon if horizon is None else as_positive_int("horizon", horizon)
        S = T if steps is None else as_positive_int("steps", steps)
        if S > T:
            raise ValueError(f"steps must be at most the horizon {T}; got {S}")
        nz, nu = self.n_draws(T)
        z, u = np.asarray(z, dtype=np.float64), np.asarray(u, dtype=np.float64)
        if z.ndim != 2 or u.ndim != 2 or z.shape != (len(z), nz) or u.shape != (len(z), nu):
            raise DimensionError(
                f"z and u must have shapes (N, {nz}) and (N, {nu}) (the draws of {T}-step "
                f"episodes); got {z.shape} and {u.shape}"
            )
        ep = _uncertain_episodes(self, z, u, T)
        if S == T:
            return ep
        return UncertainEpisode(
            **{
                name: getattr(ep, name)[:, :S]
                for name in ("x", "u", "y", "y_clean", "mask", "outliers", "w", "v")
            },
            start=ep.start,
            theta=ep.theta,
        )

    def n_draws(self, horizon: int | None = None) -> tuple[int, int]:
        kz, ku = super().n_draws(horizon)
        assert self.prior is not None
        pz, pu = self.prior.n_draws()
        return kz + pz, ku + pu


def _generate_uncertain(
    scenario: UncertainScenario, rngs: list[np.random.Generator], N: int, T: int
) -> UncertainEpisode:
    """Episodes of their own plants: each row's draws are its base draws, then theta's.

    Row ``i`` takes ``n_normal`` normals then ``n_uniform`` uniforms from
    ``rngs[i]`` (one generator: rows in turn), exactly as a plain scenario's
    episodes do, with the prior's normals and uniforms appended to each.
    """
    z, u = _uncertain_draws(scenario, rngs, N, T)
    return _uncertain_episodes(scenario, z, u, T)


def _uncertain_draws(
    scenario: UncertainScenario, rngs: list[np.random.Generator], N: int, T: int
) -> tuple[FloatArray, FloatArray]:
    nz, nu = scenario.n_draws(T)
    if len(rngs) == 1:
        return draw(rngs[0], N, nz, nu)
    z, u = np.empty((N, nz)), np.empty((N, nu))
    for i, gen in enumerate(rngs):
        gen.standard_normal(out=z[i])
        gen.random(out=u[i])
    return z, u


def _uncertain_episodes(
    scenario: UncertainScenario, z: FloatArray, u: FloatArray, T: int
) -> UncertainEpisode:
    assert scenario.prior is not None
    plant = scenario.plant
    lay = _layout(scenario, T)
    N = len(z)
    theta = scenario.prior.from_draws(z[:, lay.n_normal :], u[:, lay.n_uniform :])
    models = scenario.prior.models(plant, theta)
    start = np.zeros(N, dtype=np.int64)
    if scenario.random_start > 0:
        first = (u[:, lay.start.start] * scenario.random_start).astype(np.int64)
        start = np.minimum(first, scenario.random_start - 1)
    w_unit = scenario.process_noise.from_draws(z[:, lay.w[0]], u[:, lay.w[1]], T, plant.q)
    v_unit = scenario.measurement_noise.from_draws(z[:, lay.v[0]], u[:, lay.v[1]], T, plant.r)
    r = scenario.excitation.from_draws(z[:, lay.r[0]], u[:, lay.r[1]], T, plant.m, start)
    mask = scenario.sensing.masks_from_draws(u[:, lay.mask], T, start)
    sqrt_P0 = noise_covariance_sqrt(plant.P0)
    x0 = plant.x0_mean + z[:, lay.z0] @ sqrt_P0.T
    w = w_unit @ noise_covariance_sqrt(plant.Q).T
    v = v_unit @ noise_covariance_sqrt(plant.R).T
    if isinstance(scenario.prior, NoiseScalePrior):
        fw, fv = scenario.prior.noise_factors(theta)
        w = w * fw[:, None, None]
        v = v * fv[:, None, None]
    drive = np.einsum("nij,ntj->nti", models.B, r) + w @ plant.G.T
    x = np.empty((N, T, plant.n))
    xk = x0
    A_T = np.swapaxes(models.A, 1, 2)
    for k in range(T):
        x[:, k] = xk
        if k < T - 1:
            xk = np.matmul(xk[:, None, :], A_T)[:, 0] + drive[:, k]
    y_clean = np.where(mask, np.einsum("nij,ntj->nti", models.C, x) + v @ plant.D.T, 0.0)
    return UncertainEpisode(
        x=x,
        u=r,
        y=y_clean,
        y_clean=y_clean,
        mask=mask,
        outliers=np.zeros_like(mask),
        w=w,
        v=v,
        start=start,
        theta=theta,
    )
