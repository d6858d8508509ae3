"""Known excitation inputs: the input ``u`` an estimator is given.

An :class:`Excitation` generates the known input ``u`` (or the reference ``r``
of a plant under state feedback), batched, shape ``(N, T, m)``, as a
deterministic map of raw draws (:mod:`obsgym.draws`).

Examples
--------
>>> from obsgym.excitation import SinusoidInput
>>> SinusoidInput(amplitude=2.0, frequency=0.01).describe()
'sinusoid amplitude 2, 0.01 rad/sample'
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from baselines.validation import as_positive_float, as_positive_int
from obsgym.draws import draw, episode_shape, finite_float, start_array

__all__ = ["Excitation", "GaussianInput", "PRBSInput", "SinusoidInput", "ZeroInput"]

FloatArray = NDArray[np.float64]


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
        N, T, m = episode_shape(shape)
        starts = start_array(start, N)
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
        phase = finite_float("phase", self.phase)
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
