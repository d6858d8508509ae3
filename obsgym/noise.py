"""Unit-power disturbance generators: what drives the process and the measurements.

Everything is batched over episodes and time, shape ``(N, T, dim)``, and every
random draw comes from a ``numpy.random.Generator`` passed in by the caller.
A :class:`NoiseModel` generates *unit* noise: zero mean, unit variance per
entry, independent across episodes and channels. The caller scales it by a
square root of the plant's covariance (:func:`noise_covariance_sqrt`), so every
model has exactly the covariance the Kalman reference assumes: Gaussian
(Kalman's world), uniform, sinusoidal and piecewise-constant steps (bounded,
H-infinity's world), a heavy-tailed Gaussian mixture, or a per-channel choice
among several models (:class:`MixedNoise`).

Every model is a deterministic map of raw draws (:mod:`obsgym.draws`):
:meth:`NoiseModel.n_draws` says how many standard normals and uniforms on
``[0, 1)`` one episode consumes, and :meth:`NoiseModel.from_draws` turns those of
``N`` episodes into the noise, in batched numpy; ``sample`` draws them from a
generator. Outliers live in :mod:`obsgym.outliers`, known inputs in
:mod:`obsgym.excitation`.

Examples
--------
>>> import numpy as np
>>> from obsgym.noise import UniformNoise
>>> w = UniformNoise().sample(np.random.default_rng(0), (2, 1000, 3))
>>> w.shape, bool(np.abs(w).max() <= np.sqrt(3))
((2, 1000, 3), True)
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.validation import (
    as_covariance,
    as_positive_float,
    as_probability,
)
from obsgym.draws import draw, episode_shape, percent

__all__ = [
    "GaussianNoise",
    "MixedNoise",
    "MixtureNoise",
    "NoiseModel",
    "SinusoidNoise",
    "StepNoise",
    "UniformNoise",
    "noise_covariance_sqrt",
]

FloatArray = NDArray[np.float64]

_SQRT3 = float(np.sqrt(3.0))
_SQRT2 = float(np.sqrt(2.0))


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
        N, T, d = episode_shape(shape)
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
        return f"steps +-1, switch {percent(self.switch_probability)}/step"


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
        return f"Gaussian mixture {percent(self.probability)} x{self.scale:g}"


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
