"""Disturbance generators, measurement-outlier models and known excitation inputs.

Everything is batched over episodes and time, shape ``(N, T, dim)``, and every
random draw comes from a ``numpy.random.Generator`` passed in by the caller.

- :class:`NoiseModel` generates *unit* noise: zero mean, unit variance per entry,
  independent across episodes and channels. The caller scales it by a square
  root of the plant's covariance (:func:`noise_covariance_sqrt`), so every model
  has exactly the covariance the Kalman reference assumes: Gaussian (Kalman's
  world), uniform, sinusoidal and piecewise-constant steps (bounded, H-infinity's
  world), or a heavy-tailed Gaussian mixture.
- :class:`OutlierModel` corrupts sampled measurements (MCV's world): at random
  (:class:`BernoulliOutliers`), on a fixed schedule (:class:`ScheduledOutliers`)
  or both (:class:`CompositeOutliers`). Outliers fall only on sampled channels.
- :class:`Excitation` generates the known input ``u`` (or the reference ``r`` of
  a plant under state feedback).

Every model is a deterministic map of raw draws: :meth:`NoiseModel.n_draws` says
how many standard normals and uniforms on ``[0, 1)`` one episode consumes, and
:meth:`NoiseModel.from_draws` turns those of ``N`` episodes into the noise, in
batched numpy. ``sample`` / ``apply`` draw them from a generator (normals first,
then uniforms: :func:`draw`). A scenario concatenates the draws of all its models,
so generating an episode takes two generator calls however many models it has
(:meth:`obsgym.scenarios.Scenario.generate`).

Examples
--------
>>> import numpy as np
>>> from obsgym.noise import UniformNoise, ScheduledOutliers, SinusoidInput
>>> rng = np.random.default_rng(0)
>>> w = UniformNoise().sample(rng, (2, 1000, 3))
>>> w.shape, bool(np.abs(w).max() <= np.sqrt(3))
((2, 1000, 3), True)
>>> y = np.zeros((1, 8, 1)); mask = np.ones((1, 8, 1), dtype=bool)
>>> y_out, flags = ScheduledOutliers(periods=(3,), magnitudes=(10.0,)).apply(rng, y, mask)
>>> y_out[0, :, 0].tolist()
[10.0, 0.0, 0.0, -10.0, 0.0, 0.0, 10.0, 0.0]
>>> SinusoidInput(amplitude=2.0, frequency=0.01).describe()
'sinusoid amplitude 2, 0.01 rad/sample'
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines._validation import (
    as_choice,
    as_covariance,
    as_finite_array,
    as_generator,
    as_positive_float,
    as_positive_int,
    as_probability,
    as_shape,
    describe,
)
from baselines.errors import DimensionError

__all__ = [
    "BernoulliOutliers",
    "CompositeOutliers",
    "Excitation",
    "GaussianInput",
    "GaussianNoise",
    "MixtureNoise",
    "NoOutliers",
    "NoiseModel",
    "OutlierModel",
    "PRBSInput",
    "ScheduledOutliers",
    "SinusoidInput",
    "SinusoidNoise",
    "StepNoise",
    "UniformNoise",
    "ZeroInput",
    "draw",
    "mcv_paper_outliers",
    "noise_covariance_sqrt",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_SQRT3 = float(np.sqrt(3.0))
_SQRT2 = float(np.sqrt(2.0))


def _generator(rng: Any, needed: bool) -> np.random.Generator | None:
    """Validate ``rng``; ``None`` is accepted only when no randomness is needed."""
    if rng is None and not needed:
        return None
    return as_generator("rng", rng)


def _shape3(shape: Any) -> tuple[int, int, int]:
    N, T, d = as_shape("shape", shape, 3)
    return N, T, d


def _time_index(start: Any, T: int) -> NDArray[np.int64]:
    first = as_positive_int("start", start, minimum=0)
    return np.arange(first, first + T, dtype=np.int64)


def _starts(start: Any, N: int) -> NDArray[np.int64]:
    """A validated scalar ``start`` as the per-episode array ``from_draws`` takes, (N,)."""
    return np.full(N, as_positive_int("start", start, minimum=0), dtype=np.int64)


def draw(
    rng: np.random.Generator | None, N: int, n_normal: int, n_uniform: int
) -> tuple[FloatArray, FloatArray]:
    """The raw draws of ``N`` episodes: standard normals, then uniforms on ``[0, 1)``.

    Parameters
    ----------
    rng : numpy.random.Generator or None
        Source of all randomness; ``None`` only when nothing is drawn.
    N : int
        Episodes.
    n_normal, n_uniform : int
        Draws per episode (a model's :meth:`NoiseModel.n_draws`).

    Returns
    -------
    z : ndarray, shape (N, n_normal)
    u : ndarray, shape (N, n_uniform)

    Examples
    --------
    >>> z, u = draw(np.random.default_rng(0), 2, 3, 1)
    >>> z.shape, u.shape, bool(((0 <= u) & (u < 1)).all())
    ((2, 3), (2, 1), True)
    """
    gen = _generator(rng, needed=n_normal + n_uniform > 0)
    if gen is None:
        return np.zeros((N, 0)), np.zeros((N, 0))
    return gen.standard_normal((N, n_normal)), gen.random((N, n_uniform))


def _pct(probability: float) -> str:
    return f"{100.0 * probability:g}%"


def noise_covariance_sqrt(Q: ArrayLike, name: str = "Q") -> FloatArray:
    """Symmetric positive semidefinite square root ``S`` with ``S S = S S^T = Q``.

    Computed by an eigendecomposition (eigenvalues below zero from rounding are
    clipped), so it works for singular ``Q``. Unit noise ``e`` of shape
    ``(N, T, q)`` becomes noise of covariance ``Q`` as ``e @ S.T``.

    Parameters
    ----------
    Q : array_like, shape (q, q)
        Symmetric positive semidefinite matrix (a scalar for q = 1).
    name : str
        Name used in error messages.

    Returns
    -------
    ndarray, shape (q, q)

    Examples
    --------
    >>> S = noise_covariance_sqrt([[4.0, 0.0], [0.0, 0.0]])
    >>> S.tolist()
    [[2.0, 0.0], [0.0, 0.0]]
    """
    cov = as_covariance(name, Q)
    eig, vec = np.linalg.eigh(cov)
    root = (vec * np.sqrt(np.clip(eig, 0.0, None))) @ vec.T
    return np.asarray(0.5 * (root + root.T), dtype=np.float64)


# ---------------------------------------------------------------------------
# Unit-covariance noise
# ---------------------------------------------------------------------------


class NoiseModel(ABC):
    """Generator of zero-mean, unit-variance noise, batched as ``(N, T, dim)``.

    Entries are independent across episodes and channels; a model may be
    correlated in time (sinusoid, steps). Subclasses are frozen dataclasses that
    implement :meth:`n_draws` and :meth:`from_draws`; :meth:`sample` draws and
    maps.

    Attributes
    ----------
    name : str
        Short identifier.
    gaussian : bool
        True only for :class:`GaussianNoise`: the Kalman filter is then optimal.
    """

    name: str = "noise"
    gaussian: bool = False

    @abstractmethod
    def n_draws(self, T: int, d: int) -> tuple[int, int]:
        """Draws one episode of ``T`` steps and ``d`` channels consumes.

        Returns
        -------
        n_normal, n_uniform : int
            Standard normals and uniforms on ``[0, 1)``.
        """

    @abstractmethod
    def from_draws(self, z: FloatArray, u: FloatArray, T: int, d: int) -> FloatArray:
        """Noise of ``N`` episodes from their draws.

        Parameters
        ----------
        z : ndarray, shape (N, n_normal)
            Standard normals, one row per episode.
        u : ndarray, shape (N, n_uniform)
            Uniforms on ``[0, 1)``.
        T, d : int
            Steps and channels.

        Returns
        -------
        ndarray, shape (N, T, d)
            Zero mean and unit variance per entry.
        """

    def prefix_from_draws(
        self, z: FloatArray, u: FloatArray, T: int, d: int, steps: int
    ) -> FloatArray:
        """The first ``steps`` steps of :meth:`from_draws` (N, steps, d), from the same draws.

        Override it where the prefix costs less than the whole episode; the
        default slices the whole one.
        """
        return self.from_draws(z, u, T, d)[:, :steps]

    def sample(self, rng: np.random.Generator, shape: tuple[int, int, int]) -> FloatArray:
        """Draw noise.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of all randomness.
        shape : tuple of 3 int
            ``(N, T, dim)``: episodes, time steps, channels.

        Returns
        -------
        ndarray, shape (N, T, dim)
            Zero mean and unit variance per entry.
        """
        N, T, d = _shape3(shape)
        z, u = draw(rng, N, *self.n_draws(T, d))
        return self.from_draws(z, u, T, d)

    @abstractmethod
    def describe(self) -> str:
        """Short human string for tables."""


@dataclass(frozen=True)
class GaussianNoise(NoiseModel):
    """Standard normal white noise.

    Examples
    --------
    >>> GaussianNoise().describe()
    'Gaussian'
    """

    name = "gaussian"
    gaussian = True

    def n_draws(self, T: int, d: int) -> tuple[int, int]:
        return T * d, 0

    def from_draws(self, z: FloatArray, u: FloatArray, T: int, d: int) -> FloatArray:
        return z.reshape(len(z), T, d)

    def prefix_from_draws(
        self, z: FloatArray, u: FloatArray, T: int, d: int, steps: int
    ) -> FloatArray:
        return z[:, : steps * d].reshape(len(z), steps, d)

    def describe(self) -> str:
        return "Gaussian"


@dataclass(frozen=True)
class UniformNoise(NoiseModel):
    """White noise uniform on ``[-sqrt(3), sqrt(3)]`` (unit variance, bounded).

    Examples
    --------
    >>> UniformNoise().describe()
    'uniform'
    """

    name = "uniform"

    def n_draws(self, T: int, d: int) -> tuple[int, int]:
        return 0, T * d

    def from_draws(self, z: FloatArray, u: FloatArray, T: int, d: int) -> FloatArray:
        return (2.0 * _SQRT3) * u.reshape(len(u), T, d) - _SQRT3

    def prefix_from_draws(
        self, z: FloatArray, u: FloatArray, T: int, d: int, steps: int
    ) -> FloatArray:
        return (2.0 * _SQRT3) * u[:, : steps * d].reshape(len(u), steps, d) - _SQRT3

    def describe(self) -> str:
        return "uniform"


@dataclass(frozen=True)
class SinusoidNoise(NoiseModel):
    """A sinusoid ``sqrt(2) sin(frequency k + phase)``: unit power, bounded by sqrt(2).

    Every entry uses the same frequency. With ``random_phase`` each (episode,
    channel) draws an independent phase uniform in ``[0, 2 pi)``, which makes
    every entry zero-mean with unit variance over the ensemble; otherwise the
    phase is 0 and the unit power holds as a time average.

    Parameters
    ----------
    frequency : float
        Angular frequency in rad/sample, in ``(0, pi]`` (``pi`` needs
        ``random_phase``, since ``sin(pi k) = 0``).
    random_phase : bool
        Draw a random phase per (episode, channel).

    Examples
    --------
    >>> SinusoidNoise(frequency=0.42).describe()
    'sinusoid 0.42 rad/sample'
    """

    frequency: float
    random_phase: bool = True
    name = "sinusoid"

    def __post_init__(self) -> None:
        freq = as_positive_float("frequency", self.frequency)
        if freq > np.pi:
            raise ValueError(f"frequency must be in (0, pi] rad/sample; got {self.frequency!r}")
        if not isinstance(self.random_phase, bool):
            raise TypeError(f"random_phase must be a bool; got {self.random_phase!r}")
        if freq == np.pi and not self.random_phase:
            raise ValueError(
                "frequency must be < pi when random_phase is False (sqrt(2) sin(pi k) is "
                f"identically 0); got {self.frequency!r}"
            )
        object.__setattr__(self, "frequency", freq)

    def n_draws(self, T: int, d: int) -> tuple[int, int]:
        return 0, (d if self.random_phase else 0)

    def from_draws(self, z: FloatArray, u: FloatArray, T: int, d: int) -> FloatArray:
        N = u.shape[0]
        k = np.arange(T, dtype=np.float64)[None, :, None]
        phase = (2.0 * np.pi) * u.reshape(N, 1, d) if self.random_phase else np.zeros((N, 1, d))
        return np.asarray(_SQRT2 * np.sin(self.frequency * k + phase), dtype=np.float64)

    def describe(self) -> str:
        return f"sinusoid {self.frequency:.3g} rad/sample"


@dataclass(frozen=True)
class StepNoise(NoiseModel):
    """Piecewise-constant levels +-1 (a random telegraph signal): unit power, bounded by 1.

    Each (episode, channel) starts at a random sign; at every later step the sign
    flips with probability ``switch_probability``. The process is stationary with
    zero mean, unit variance and autocorrelation ``(1 - 2 switch_probability)^lag``.

    Parameters
    ----------
    switch_probability : float
        Flip probability per step, in [0, 1].

    Examples
    --------
    >>> StepNoise().describe()
    'steps +-1, switch 5%/step'
    """

    switch_probability: float = 0.05
    name = "step"

    def __post_init__(self) -> None:
        prob = as_probability("switch_probability", self.switch_probability, allow_one=True)
        object.__setattr__(self, "switch_probability", prob)

    def n_draws(self, T: int, d: int) -> tuple[int, int]:
        return 0, d + max(T - 1, 0) * d  # the first signs, then a flip per later step

    def from_draws(self, z: FloatArray, u: FloatArray, T: int, d: int) -> FloatArray:
        N = u.shape[0]
        first = np.where(u[:, :d] < 0.5, -1.0, 1.0)[:, None, :]
        flips = np.zeros((N, T, d), dtype=np.int64)
        if T > 1:
            flips[:, 1:] = u[:, d:].reshape(N, T - 1, d) < self.switch_probability
        parity = np.cumsum(flips, axis=1) % 2
        return np.asarray(first * (1.0 - 2.0 * parity), dtype=np.float64)

    def describe(self) -> str:
        return f"steps +-1, switch {_pct(self.switch_probability)}/step"


@dataclass(frozen=True)
class MixtureNoise(NoiseModel):
    """Heavy-tailed contaminated Gaussian, scaled to unit variance.

    Each entry is ``N(0, 1)`` with probability ``1 - probability`` and
    ``N(0, scale^2)`` otherwise, divided by ``sqrt(1 - probability +
    probability scale^2)``.

    Parameters
    ----------
    probability : float
        Contamination probability, in [0, 1].
    scale : float
        Standard deviation ratio of the contaminating component, > 0.

    Examples
    --------
    >>> MixtureNoise(probability=0.05, scale=10.0).describe()
    'Gaussian mixture 5% x10'
    """

    probability: float = 0.05
    scale: float = 10.0
    name = "mixture"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "probability", as_probability("probability", self.probability, allow_one=True)
        )
        object.__setattr__(self, "scale", as_positive_float("scale", self.scale))

    def n_draws(self, T: int, d: int) -> tuple[int, int]:
        return T * d, T * d

    def from_draws(self, z: FloatArray, u: FloatArray, T: int, d: int) -> FloatArray:
        wide = u.reshape(len(u), T, d) < self.probability
        norm = np.sqrt(1.0 - self.probability + self.probability * self.scale**2)
        base = z.reshape(len(z), T, d)
        return np.asarray(np.where(wide, self.scale, 1.0) * base / norm, dtype=np.float64)

    def describe(self) -> str:
        return f"Gaussian mixture {_pct(self.probability)} x{self.scale:g}"


# ---------------------------------------------------------------------------
# Outliers
# ---------------------------------------------------------------------------

_MODES = ("additive", "replace")


def _check_measurements(y: Any, mask: Any) -> tuple[FloatArray, BoolArray]:
    y_arr = as_finite_array("y", y)
    if y_arr.ndim != 3:
        raise DimensionError(f"y must have shape (N, T, p); got {describe(y_arr)}")
    mask_arr = np.asarray(mask)
    if mask_arr.shape != y_arr.shape:
        raise DimensionError(
            f"mask must have the shape of y {y_arr.shape}; got shape {mask_arr.shape}"
        )
    if mask_arr.dtype != np.bool_:
        if not np.all(np.isin(mask_arr, (0, 1))):
            raise ValueError(f"mask must be boolean (or 0/1); got dtype {mask_arr.dtype}")
        mask_arr = mask_arr.astype(bool)
    return y_arr, mask_arr


def _magnitudes(name: str, value: Any, *, positive: bool) -> float | tuple[float, ...]:
    if isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, str):
        entries = list(value)
        if not entries:
            raise ValueError(f"{name} must be a float or a non-empty sequence; got {value!r}")
        if positive:
            return tuple(as_positive_float(name, v) for v in entries)
        return tuple(_finite_float(name, v) for v in entries)
    return as_positive_float(name, value) if positive else _finite_float(name, value)


def _finite_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a finite real number; got {value!r}")
    out = float(value)
    if not np.isfinite(out):
        raise ValueError(f"{name} must be a finite real number; got {value!r}")
    return out


def _per_channel(name: str, value: float | tuple[float, ...], p: int) -> FloatArray:
    if isinstance(value, tuple):
        if len(value) != p:
            raise DimensionError(
                f"{name} must have one entry per output channel ({p}); got {len(value)}"
            )
        return np.asarray(value, dtype=np.float64)
    return np.full(p, float(value))


def _fmt_magnitude(value: float | tuple[float, ...]) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(f"{v:g}" for v in value) + ")"
    return f"{value:g}"


class OutlierModel(ABC):
    """Corrupts sampled measurements; subclasses are frozen dataclasses.

    ``apply`` never modifies its input and only touches sampled entries
    (``mask`` True). Subclasses implement :meth:`n_draws` and
    :meth:`from_draws` (and :meth:`check_channels` if they fix ``p``).
    """

    name: str = "outliers"

    @abstractmethod
    def n_draws(self, T: int, p: int) -> tuple[int, int]:
        """Standard normals and uniforms one episode of ``T`` steps and ``p`` channels consumes."""

    @abstractmethod
    def from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
    ) -> tuple[FloatArray, BoolArray]:
        """Corrupt ``N`` episodes given their draws (inputs already validated).

        Parameters
        ----------
        z, u : ndarray, shapes (N, n_normal) and (N, n_uniform)
            The episodes' draws (:meth:`n_draws`).
        y : ndarray, shape (N, T, p)
        mask : ndarray of bool, shape (N, T, p)
        start : ndarray of int, shape (N,)
            Time index of each episode's step 0.

        Returns
        -------
        y_out, flags : as :meth:`apply`.
        """

    def prefix_from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
        T: int,
    ) -> tuple[FloatArray, BoolArray]:
        """:meth:`from_draws` of the first ``S`` steps (``y``, ``mask``: (N, S, p)) of ``T`` steps.

        Equals the first ``S`` steps of :meth:`from_draws` on the whole
        episodes: every shipped model corrupts each step from that step's
        measurement, mask and draws alone. The default runs :meth:`from_draws`
        on measurements padded with unsampled steps; override it where a
        prefix costs less.
        """
        N, S, p = y.shape
        if S == T:
            return self.from_draws(z, u, y, mask, start)
        y_in = np.zeros((N, T, p))
        y_in[:, :S] = y
        mask_in = np.zeros((N, T, p), dtype=bool)
        mask_in[:, :S] = mask
        y_out, flags = self.from_draws(z, u, y_in, mask_in, start)
        return y_out[:, :S], flags[:, :S]

    def check_channels(self, p: int) -> None:  # noqa: B027 (a hook; most models take any p)
        """Raise ``DimensionError`` if the model cannot corrupt ``p`` channels."""

    def apply(
        self, rng: np.random.Generator, y: FloatArray, mask: BoolArray, start: int = 0
    ) -> tuple[FloatArray, BoolArray]:
        """Corrupt a batch of measurements.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of all randomness.
        y : array_like, shape (N, T, p)
            Measurements in physical units (0 on unsampled channels).
        mask : array_like of bool, shape (N, T, p)
            True where a sample was taken.
        start : int
            Time index of ``y[:, 0]`` (>= 0); schedules use ``k = start + t``.

        Returns
        -------
        y_out : ndarray, shape (N, T, p)
            A new array: ``y`` with the outliers applied.
        flags : ndarray of bool, shape (N, T, p)
            True where a sample was corrupted (always within ``mask``).
        """
        y_arr, mask_arr = _check_measurements(y, mask)
        N, T, p = y_arr.shape
        self.check_channels(p)
        starts = _starts(start, N)
        z, u = draw(rng, N, *self.n_draws(T, p))
        return self.from_draws(z, u, y_arr, mask_arr, starts)

    @abstractmethod
    def describe(self) -> str:
        """Short human string for tables."""


@dataclass(frozen=True)
class NoOutliers(OutlierModel):
    """No outliers: returns a copy of ``y`` and no flags.

    Examples
    --------
    >>> NoOutliers().describe()
    'none'
    """

    name = "none"

    def n_draws(self, T: int, p: int) -> tuple[int, int]:
        return 0, 0

    def from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
    ) -> tuple[FloatArray, BoolArray]:
        return y.copy(), np.zeros(mask.shape, dtype=bool)

    def prefix_from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
        T: int,
    ) -> tuple[FloatArray, BoolArray]:
        return self.from_draws(z, u, y, mask, start)

    def describe(self) -> str:
        return "none"


@dataclass(frozen=True)
class BernoulliOutliers(OutlierModel):
    """Each sampled entry is an outlier independently with a given probability.

    The outlier value has a random sign and a size set by ``distribution``:
    ``"uniform"``: uniform on ``[-magnitude, magnitude]``; ``"gaussian"``:
    ``N(0, magnitude^2)``; ``"fixed"``: exactly ``+-magnitude``. With
    ``mode="replace"`` it replaces the sample (a glitching sensor); with
    ``"additive"`` it is added to it.

    Parameters
    ----------
    probability : float
        Outlier probability per sampled entry, in [0, 1].
    magnitude : float or sequence of float
        Size in physical output units, > 0, for all channels or per channel.
    mode : {"additive", "replace"}
    distribution : {"uniform", "gaussian", "fixed"}

    Examples
    --------
    >>> BernoulliOutliers(0.05, 20.0, mode="replace").describe()
    'Bernoulli 5% replace +-20'
    """

    probability: float
    magnitude: float | tuple[float, ...]
    mode: str = "additive"
    distribution: str = "uniform"
    name = "bernoulli"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "probability", as_probability("probability", self.probability, allow_one=True))
        set_(self, "magnitude", _magnitudes("magnitude", self.magnitude, positive=True))
        as_choice("mode", self.mode, _MODES)
        as_choice("distribution", self.distribution, ("uniform", "gaussian", "fixed"))

    def check_channels(self, p: int) -> None:
        _per_channel("magnitude", self.magnitude, p)

    def n_draws(self, T: int, p: int) -> tuple[int, int]:
        # A uniform per entry decides the hit; the size is a normal or a second uniform.
        if self.distribution == "gaussian":
            return T * p, T * p
        return 0, 2 * T * p

    def from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
    ) -> tuple[FloatArray, BoolArray]:
        return self.prefix_from_draws(z, u, y, mask, start, y.shape[1])

    def prefix_from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
        T: int,
    ) -> tuple[FloatArray, BoolArray]:
        S, p = y.shape[1:]
        size, part = T * p, S * p  # the hit uniforms of all T steps come first
        scale = _per_channel("magnitude", self.magnitude, p)
        hits = (u[:, :part].reshape(y.shape) < self.probability) & mask
        if self.distribution == "uniform":
            unit = 2.0 * u[:, size : size + part].reshape(y.shape) - 1.0
        elif self.distribution == "gaussian":
            unit = z[:, :part].reshape(y.shape)
        else:
            unit = np.where(u[:, size : size + part].reshape(y.shape) < 0.5, -1.0, 1.0)
        value = unit * scale
        new = value if self.mode == "replace" else y + value
        return np.where(hits, new, y), hits

    def describe(self) -> str:
        size = {
            "uniform": f"+-{_fmt_magnitude(self.magnitude)}",
            "fixed": f"fixed +-{_fmt_magnitude(self.magnitude)}",
            "gaussian": f"gaussian std {_fmt_magnitude(self.magnitude)}",
        }[self.distribution]
        return f"Bernoulli {_pct(self.probability)} {self.mode} {size}"


@dataclass(frozen=True)
class ScheduledOutliers(OutlierModel):
    """Outliers at fixed times, one period per channel (the MCV paper's test).

    Channel ``i`` has its ``j``-th outlier (``j = 0, 1, ...``) at time
    ``k = offsets[i] + j periods[i]`` (``k = start + t``), of value
    ``magnitudes[i]``, times ``(-1)^j`` with ``alternate_sign``. An outlier is
    applied only if the channel is sampled at that time (otherwise it is lost,
    and the sign sequence is unaffected).

    Parameters
    ----------
    periods : sequence of (int or None), length p
        Steps between outliers of each channel, >= 1; ``None`` = never.
    magnitudes : sequence of float, length p
        Value of the first outlier of each channel in output units (its sign is
        the first outlier's sign; 0 is allowed, e.g. a sample replaced by 0).
    offsets : sequence of int, length p, optional
        Time of the first outlier of each channel, >= 0 (may exceed the period).
        Default zeros.
    alternate_sign : bool
        Alternate the sign of consecutive outliers of a channel; otherwise every
        outlier equals ``magnitudes[i]``.
    mode : {"replace", "additive"}
        Replace the sample by the outlier value, or add it.

    Examples
    --------
    >>> ScheduledOutliers(periods=(200, 30), magnitudes=(100.0, 80.0)).describe()
    'scheduled replace: y1 +-100 every 200, y2 +-80 every 30'
    """

    periods: tuple[int | None, ...]
    magnitudes: tuple[float, ...]
    offsets: tuple[int, ...] | None = None
    alternate_sign: bool = True
    mode: str = "replace"
    name = "scheduled"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if isinstance(self.periods, (str, bytes)) or not isinstance(
            self.periods, (Sequence, np.ndarray)
        ):
            raise TypeError(f"periods must be a tuple of (int >= 1 or None); got {self.periods!r}")
        periods: list[int | None] = []
        for entry in self.periods:
            if entry is None:
                periods.append(None)
                continue
            if isinstance(entry, (bool, np.bool_)) or not isinstance(entry, (int, np.integer)):
                raise TypeError(
                    f"periods must be a tuple of (int >= 1 or None); got {tuple(self.periods)!r}"
                )
            if entry < 1:
                raise ValueError(
                    f"periods must be a tuple of (int >= 1 or None); got {tuple(self.periods)!r}"
                )
            periods.append(int(entry))
        p = len(periods)
        if p == 0:
            raise ValueError("periods must have at least one channel; got ()")
        mags = _magnitudes("magnitudes", self.magnitudes, positive=False)
        if not isinstance(mags, tuple) or len(mags) != p:
            raise ValueError(
                f"magnitudes must have one entry per channel ({p}); got {self.magnitudes!r}"
            )
        if self.offsets is None:
            offsets = (0,) * p
        else:
            if isinstance(self.offsets, (str, bytes)) or not isinstance(
                self.offsets, (Sequence, np.ndarray)
            ):
                raise TypeError(
                    f"offsets must be a tuple of {p} integers >= 0; got {self.offsets!r}"
                )
            offsets = tuple(as_positive_int("offsets", o, minimum=0) for o in self.offsets)
            if len(offsets) != p:
                raise ValueError(
                    f"offsets must have one entry per channel ({p}); got {len(offsets)}"
                )
        if not isinstance(self.alternate_sign, bool):
            raise TypeError(f"alternate_sign must be a bool; got {self.alternate_sign!r}")
        as_choice("mode", self.mode, _MODES)
        set_(self, "periods", tuple(periods))
        set_(self, "magnitudes", mags)
        set_(self, "offsets", offsets)

    @property
    def p(self) -> int:
        """Number of channels."""
        return len(self.periods)

    def schedule(self, T: int, start: int = 0) -> tuple[FloatArray, BoolArray]:
        """Outlier values and times for steps ``start .. start + T - 1`` (ignoring masks).

        Returns
        -------
        values : ndarray, shape (T, p)
            The outlier value where one is due, 0 elsewhere.
        due : ndarray of bool, shape (T, p)
        """
        T_ = as_positive_int("T", T, minimum=0)
        k = _time_index(start, T_)
        values = np.zeros((T_, self.p))
        due = np.zeros((T_, self.p), dtype=bool)
        offsets = self.offsets or (0,) * self.p
        for i, (period, mag, off) in enumerate(zip(self.periods, self.magnitudes, offsets)):
            if period is None:
                continue
            rel = k - off
            hit = (rel >= 0) & (rel % period == 0)
            j = rel // period
            sign = np.where((j % 2 == 1) & self.alternate_sign, -1.0, 1.0)
            due[:, i] = hit
            values[:, i] = np.where(hit, mag * sign, 0.0)
        return values, due

    def check_channels(self, p: int) -> None:
        if p != self.p:
            raise DimensionError(
                f"y must have {self.p} channels (one per period); got {p} channels"
            )

    def n_draws(self, T: int, p: int) -> tuple[int, int]:
        return 0, 0

    def from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
    ) -> tuple[FloatArray, BoolArray]:
        T = y.shape[1]
        length = (int(start.max()) if len(start) else 0) + T
        # Rows of one cached table of absolute times 0, 1, ... (its length rounded up).
        values, due = _schedule_table(self, -(-length // 4096) * 4096)
        first = int(start[0]) if len(start) else 0
        if bool((start == first).all()):
            vals, hits = values[None, first : first + T], due[None, first : first + T] & mask
        else:
            k = start[:, None] + np.arange(T)
            vals, hits = values[k], due[k] & mask
        new = vals if self.mode == "replace" else y + vals
        return np.where(hits, new, y), hits

    def prefix_from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
        T: int,
    ) -> tuple[FloatArray, BoolArray]:
        return self.from_draws(z, u, y, mask, start)  # no draws: absolute time alone

    def describe(self) -> str:
        sign = "+-" if self.alternate_sign else ""
        parts = []
        offsets = self.offsets or (0,) * self.p
        for i, (period, mag, off) in enumerate(zip(self.periods, self.magnitudes, offsets)):
            if period is None:
                continue
            text = f"y{i + 1} {sign}{abs(mag) if sign else mag:g} every {period}"
            parts.append(text + (f" from {off}" if off else ""))
        return f"scheduled {self.mode}: " + (", ".join(parts) if parts else "never")


@functools.lru_cache(maxsize=64)
def _schedule_table(model: ScheduledOutliers, length: int) -> tuple[FloatArray, BoolArray]:
    """``model.schedule(length)`` (absolute times ``0 .. length - 1``), cached and read-only."""
    values, due = model.schedule(length)
    values.setflags(write=False)
    due.setflags(write=False)
    return values, due


@dataclass(frozen=True, init=False)
class CompositeOutliers(OutlierModel):
    """Several outlier models applied in turn (e.g. scheduled + random).

    Each model sees the output of the previous one; flags are OR-ed. With
    ``mode="replace"`` a later model wins where both hit.

    Parameters
    ----------
    *models : OutlierModel

    Examples
    --------
    >>> model = CompositeOutliers(ScheduledOutliers((30,), (80.0,)), BernoulliOutliers(0.01, 50.0))
    >>> model.describe()
    'scheduled replace: y1 +-80 every 30 + Bernoulli 1% additive +-50'
    """

    models: tuple[OutlierModel, ...]
    name = "composite"

    def __init__(self, *models: OutlierModel) -> None:
        for model in models:
            if not isinstance(model, OutlierModel):
                raise TypeError(f"models must be OutlierModel instances; got {describe(model)}")
        object.__setattr__(self, "models", tuple(models))

    def check_channels(self, p: int) -> None:
        for model in self.models:
            model.check_channels(p)

    def n_draws(self, T: int, p: int) -> tuple[int, int]:
        counts = [model.n_draws(T, p) for model in self.models]
        return sum(c[0] for c in counts), sum(c[1] for c in counts)

    def from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
    ) -> tuple[FloatArray, BoolArray]:
        y_out = y.copy()
        flags = np.zeros(mask.shape, dtype=bool)
        T, p = y.shape[1:]
        iz = iu = 0
        for model in self.models:
            kz, ku = model.n_draws(T, p)
            y_out, hit = model.from_draws(
                z[:, iz : iz + kz], u[:, iu : iu + ku], y_out, mask, start
            )
            iz, iu = iz + kz, iu + ku
            flags |= hit
        return y_out, flags

    def prefix_from_draws(
        self,
        z: FloatArray,
        u: FloatArray,
        y: FloatArray,
        mask: BoolArray,
        start: NDArray[np.int64],
        T: int,
    ) -> tuple[FloatArray, BoolArray]:
        flags = np.zeros(mask.shape, dtype=bool)
        p = y.shape[2]
        iz = iu = 0
        for model in self.models:
            kz, ku = model.n_draws(T, p)
            y, hit = model.prefix_from_draws(
                z[:, iz : iz + kz], u[:, iu : iu + ku], y, mask, start, T
            )
            iz, iu = iz + kz, iu + ku
            flags |= hit
        return y, flags

    def describe(self) -> str:
        return " + ".join(m.describe() for m in self.models) if self.models else "none"


def mcv_paper_outliers(include_zero_samples: bool = False) -> OutlierModel:
    """The outlier pattern of the MCV paper's script, in obsgym's 0-based time.

    ``main1.m`` (Hiroshi-Okajima/MATLAB_state_estimation) replaces samples: sensor 1
    by -100, +100, -100, ... at MATLAB steps 200, 400, 600, ... and sensor 2 by
    +80, -80, ... at steps 5, 35, 65, ... MATLAB's ``ya(:, k)`` is our ``y[k - 1]``,
    hence offsets 199 and 4. The script also replaces sensor 1 by 0 at steps 100,
    300, 500, ...; ``include_zero_samples`` adds those (our 99, 299, ...).

    Examples
    --------
    >>> model = mcv_paper_outliers()
    >>> values, due = model.schedule(240)
    >>> [(int(k), float(values[k, 1])) for k in np.flatnonzero(due[:, 1])[:3]]
    [(4, 80.0), (34, -80.0), (64, 80.0)]
    >>> int(np.flatnonzero(due[:, 0])[0]), float(values[199, 0])
    (199, -100.0)
    """
    main = ScheduledOutliers(
        periods=(200, 30), magnitudes=(-100.0, 80.0), offsets=(199, 4), mode="replace"
    )
    if not include_zero_samples:
        return main
    zeros = ScheduledOutliers(
        periods=(200, None), magnitudes=(0.0, 0.0), offsets=(99, 0), mode="replace"
    )
    return CompositeOutliers(main, zeros)


# ---------------------------------------------------------------------------
# Known excitation inputs
# ---------------------------------------------------------------------------


class Excitation(ABC):
    """Generator of the known input ``u`` (shape ``(N, T, m)``); frozen dataclasses.

    Subclasses implement :meth:`n_draws` and :meth:`from_draws`; :meth:`sample`
    draws and maps.
    """

    name: str = "excitation"

    @abstractmethod
    def n_draws(self, T: int, m: int) -> tuple[int, int]:
        """Standard normals and uniforms one episode of ``T`` steps and ``m`` inputs consumes."""

    @abstractmethod
    def from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64]
    ) -> FloatArray:
        """Inputs (N, T, m) of ``N`` episodes from their draws ``z`` (N, n_normal),
        ``u`` (N, n_uniform) and first time indices ``start`` (N,)."""

    def prefix_from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64], steps: int
    ) -> FloatArray:
        """The first ``steps`` steps of :meth:`from_draws` (N, steps, m), from the same draws.

        Override it where the prefix costs less; the default slices the whole input.
        """
        return self.from_draws(z, u, T, m, start)[:, :steps]

    def sample(
        self, rng: np.random.Generator, shape: tuple[int, int, int], start: int = 0
    ) -> FloatArray:
        """Draw an input batch.

        Parameters
        ----------
        rng : numpy.random.Generator
            Source of all randomness (may be None for a deterministic input).
        shape : tuple of 3 int
            ``(N, T, m)``.
        start : int
            Time index of the first step (>= 0): ``k = start + t``.

        Returns
        -------
        ndarray, shape (N, T, m)
        """
        N, T, m = _shape3(shape)
        starts = _starts(start, N)
        z, u = draw(rng, N, *self.n_draws(T, m))
        return self.from_draws(z, u, T, m, starts)

    @abstractmethod
    def describe(self) -> str:
        """Short human string for tables."""


@dataclass(frozen=True)
class ZeroInput(Excitation):
    """No input: ``u = 0``.

    Examples
    --------
    >>> ZeroInput().sample(None, (1, 2, 1)).tolist()
    [[[0.0], [0.0]]]
    """

    name = "zero"

    def n_draws(self, T: int, m: int) -> tuple[int, int]:
        return 0, 0

    def from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64]
    ) -> FloatArray:
        return np.zeros((len(start), T, m))

    def prefix_from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64], steps: int
    ) -> FloatArray:
        return np.zeros((len(start), steps, m))

    def describe(self) -> str:
        return "zero"


@dataclass(frozen=True)
class SinusoidInput(Excitation):
    """``u = amplitude sin(frequency k + phase)`` with ``k = start + t``.

    Parameters
    ----------
    amplitude : float
        >= 0.
    frequency : float
        rad/sample, in [0, pi] (0 gives the constant ``amplitude sin(phase)``).
    phase : float
        Phase in rad.
    random_phase : bool
        Add an independent phase uniform in ``[0, 2 pi)`` per (episode, channel).

    Examples
    --------
    >>> SinusoidInput(frequency=0.01).sample(None, (1, 3, 1), start=100)[0, :, 0].round(6).tolist()
    [0.841471, 0.846832, 0.852108]
    """

    amplitude: float = 1.0
    frequency: float = 0.01
    phase: float = 0.0
    random_phase: bool = False
    name = "sinusoid"

    def __post_init__(self) -> None:
        amp = as_positive_float("amplitude", self.amplitude, allow_zero=True)
        freq = as_positive_float("frequency", self.frequency, allow_zero=True)
        if freq > np.pi:
            raise ValueError(f"frequency must be in [0, pi] rad/sample; got {self.frequency!r}")
        phase = _finite_float("phase", self.phase)
        if not isinstance(self.random_phase, bool):
            raise TypeError(f"random_phase must be a bool; got {self.random_phase!r}")
        object.__setattr__(self, "amplitude", amp)
        object.__setattr__(self, "frequency", freq)
        object.__setattr__(self, "phase", phase)

    def n_draws(self, T: int, m: int) -> tuple[int, int]:
        return 0, (m if self.random_phase else 0)

    def from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64]
    ) -> FloatArray:
        N = len(start)
        k = (start[:, None] + np.arange(T)).astype(np.float64)[:, :, None]
        extra = (2.0 * np.pi) * u.reshape(N, 1, m) if self.random_phase else 0.0
        out = self.amplitude * np.sin(self.frequency * k + self.phase + extra)
        return np.asarray(np.broadcast_to(out, (N, T, m)), dtype=np.float64).copy()

    def prefix_from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64], steps: int
    ) -> FloatArray:
        return self.from_draws(z, u, steps, m, start)  # its draws (phases) do not depend on T

    def describe(self) -> str:
        text = f"sinusoid amplitude {self.amplitude:g}, {self.frequency:g} rad/sample"
        return text + (", random phase" if self.random_phase else "")


@dataclass(frozen=True)
class GaussianInput(Excitation):
    """White Gaussian input ``u ~ N(0, std^2)``.

    Examples
    --------
    >>> GaussianInput(std=0.5).describe()
    'Gaussian std 0.5'
    """

    std: float = 1.0
    name = "gaussian"

    def __post_init__(self) -> None:
        object.__setattr__(self, "std", as_positive_float("std", self.std, allow_zero=True))

    def n_draws(self, T: int, m: int) -> tuple[int, int]:
        return T * m, 0

    def from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64]
    ) -> FloatArray:
        return self.std * z.reshape(len(z), T, m)

    def prefix_from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64], steps: int
    ) -> FloatArray:
        return self.std * z[:, : steps * m].reshape(len(z), steps, m)

    def describe(self) -> str:
        return f"Gaussian std {self.std:g}"


@dataclass(frozen=True)
class PRBSInput(Excitation):
    """Pseudo-random binary input: ``+-amplitude``, held for ``hold`` steps.

    The blocks are aligned to absolute time: a new random sign is drawn at every
    ``k`` (``= start + t``) divisible by ``hold``.

    Parameters
    ----------
    amplitude : float
        >= 0.
    hold : int
        Steps each level is held, >= 1.

    Examples
    --------
    >>> u = PRBSInput(amplitude=2.0, hold=3).sample(np.random.default_rng(1), (1, 9, 1))
    >>> sorted(set(np.abs(u).ravel().tolist())), bool(np.all(u[0, 0:3] == u[0, 0]))
    ([2.0], True)
    """

    amplitude: float = 1.0
    hold: int = 5
    name = "prbs"

    def __post_init__(self) -> None:
        amp = as_positive_float("amplitude", self.amplitude, allow_zero=True)
        object.__setattr__(self, "amplitude", amp)
        object.__setattr__(self, "hold", as_positive_int("hold", self.hold))

    def n_draws(self, T: int, m: int) -> tuple[int, int]:
        # Steps start .. start + T - 1 touch at most this many blocks, whatever start is.
        blocks = (T + self.hold - 2) // self.hold + 1 if T > 0 else 0
        return 0, blocks * m

    def from_draws(
        self, z: FloatArray, u: FloatArray, T: int, m: int, start: NDArray[np.int64]
    ) -> FloatArray:
        N = len(start)
        if T == 0:
            return np.zeros((N, 0, m))
        signs = np.where(u.reshape(N, -1, m) < 0.5, -1.0, 1.0)
        k = start[:, None] + np.arange(T)
        block = k // self.hold - (start // self.hold)[:, None]  # (N, T), from 0
        out = np.take_along_axis(signs, block[:, :, None], axis=1)
        return np.asarray(self.amplitude * out, dtype=np.float64)

    def describe(self) -> str:
        return f"PRBS +-{self.amplitude:g}, hold {self.hold}"
