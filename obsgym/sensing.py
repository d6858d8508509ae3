"""Multirate sensing schedules: which sensor is sampled at which step.

Sensor ``i`` is sampled at step ``k`` iff ``(k - offset_i) % period_i == 0``; the
pattern repeats with the frame period ``M = lcm(periods)``. A sampled value may
additionally be lost with a per-sensor dropout probability. An unsampled channel
reads 0 and its mask bit is False.

Examples
--------
>>> import numpy as np
>>> from obsgym.sensing import SensingSchedule
>>> sched = SensingSchedule(periods=(2, 6))
>>> sched.period
6
>>> sched.base_masks().astype(int).T.tolist()
[[1, 0, 1, 0, 1, 0], [1, 0, 0, 0, 0, 0]]
>>> sched.masks(4, start=3).astype(int).T.tolist()
[[0, 1, 0, 1], [0, 0, 0, 1]]
>>> SensingSchedule((1, 1), dropout=0.1).masks(5, rng=np.random.default_rng(0)).shape
(5, 2)
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.validation import as_generator, as_positive_int, as_probability

__all__ = ["MAX_FRAME_PERIOD", "SensingSchedule"]

BoolArray = NDArray[np.bool_]

#: Largest frame period ``M = lcm(periods)`` a schedule may have. The gain and
#: estimate envs put an ``M``-long one-hot of the phase in every observation
#: and the periodic baselines design ``M`` phases (the periodic Riccati
#: recursion, the cyclic LMI of size ``M n``), so coprime periods such as
#: ``(997, 991)`` would silently build million-phase frames.
MAX_FRAME_PERIOD = 1024


def _int_tuple(name: str, value: Any, expectation: str) -> tuple[int, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"{name} must be {expectation}; got {value!r}")
    out = []
    for entry in value:
        if isinstance(entry, (bool, np.bool_)) or not isinstance(entry, (int, np.integer)):
            raise TypeError(f"{name} must be {expectation}; got {tuple(value)!r}")
        out.append(int(entry))
    return tuple(out)


@dataclass(frozen=True)
class SensingSchedule:
    """Periodic sampling of ``p`` sensors, with optional random dropout.

    Parameters
    ----------
    periods : sequence of int, length p
        Sampling period of each sensor, each >= 1.
    offsets : sequence of int, length p, optional
        Phase of each sensor, ``0 <= offset_i < period_i``. Default zeros (every
        sensor sampled at ``k = 0``).
    dropout : float or sequence of float (length p)
        Probability that a scheduled sample is lost, in [0, 1), for all sensors
        or per sensor.

    Attributes
    ----------
    p : int
        Number of sensors.
    period : int
        Frame period ``M = lcm(periods)``.
    has_dropout : bool
        Whether any dropout probability is positive.

    Raises
    ------
    ValueError
        For a period < 1, a frame period ``lcm(periods)`` above
        :data:`MAX_FRAME_PERIOD`, an offset outside ``[0, period)``, a dropout
        outside [0, 1) or inconsistent lengths.
    """

    periods: tuple[int, ...]
    offsets: tuple[int, ...] | None = None
    dropout: float | tuple[float, ...] = 0.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        periods = _int_tuple("periods", self.periods, "a non-empty tuple of integers >= 1")
        if len(periods) == 0 or min(periods) < 1:
            raise ValueError(f"periods must be a non-empty tuple of integers >= 1; got {periods!r}")
        frame = math.lcm(*periods)
        if frame > MAX_FRAME_PERIOD:
            raise ValueError(
                f"periods must have a frame period lcm{periods} <= {MAX_FRAME_PERIOD}; "
                f"got lcm = {frame}"
            )
        p = len(periods)
        if self.offsets is None:
            offsets = (0,) * p
        else:
            offsets = _int_tuple("offsets", self.offsets, f"a tuple of {p} integers")
            if len(offsets) != p:
                raise ValueError(
                    f"offsets must have one entry per sensor ({p}); got {len(offsets)} entries"
                )
            for i, (off, per) in enumerate(zip(offsets, periods)):
                if not 0 <= off < per:
                    raise ValueError(
                        f"offsets must satisfy 0 <= offset < period for every sensor; "
                        f"got offsets[{i}] = {off} with period {per}"
                    )
        dropout: float | tuple[float, ...]
        if isinstance(self.dropout, (Sequence, np.ndarray)) and not isinstance(self.dropout, str):
            rates = tuple(as_probability("dropout", d) for d in self.dropout)
            if len(rates) != p:
                raise ValueError(
                    f"dropout must be a float or have one entry per sensor ({p}); "
                    f"got {len(rates)} entries"
                )
            dropout = rates
        else:
            dropout = as_probability("dropout", self.dropout)
        set_(self, "periods", periods)
        set_(self, "offsets", offsets)
        set_(self, "dropout", dropout)

    @classmethod
    def every_step(cls, p: int) -> SensingSchedule:
        """All ``p`` sensors sampled at every step, no dropout."""
        return cls(periods=(1,) * as_positive_int("p", p))

    @property
    def p(self) -> int:
        """Number of sensors."""
        return len(self.periods)

    @property
    def period(self) -> int:
        """Frame period ``M = lcm(periods)``."""
        return math.lcm(*self.periods)

    @property
    def dropout_rates(self) -> tuple[float, ...]:
        """Dropout probability of each sensor, length p."""
        if isinstance(self.dropout, tuple):
            return self.dropout
        return (float(self.dropout),) * self.p

    @property
    def has_dropout(self) -> bool:
        """Whether any sensor loses samples at random."""
        return any(d > 0.0 for d in self.dropout_rates)

    @property
    def is_single_rate(self) -> bool:
        """Whether every sensor is sampled at every step (dropout aside)."""
        return all(per == 1 for per in self.periods)

    def base_masks(self) -> BoolArray:
        """One frame of the deterministic schedule.

        Returns
        -------
        ndarray of bool, shape (M, p)
            ``mask[j, i]`` is True iff ``(j - offset_i) % period_i == 0``.
        """
        return self._scheduled(np.arange(self.period))

    def _scheduled(self, k: NDArray[np.int64]) -> BoolArray:
        periods = np.asarray(self.periods, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.int64)
        out: BoolArray = (k[:, None] - offsets[None, :]) % periods[None, :] == 0
        return out

    def n_draws(self, T: int) -> int:
        """Uniforms on ``[0, 1)`` the dropout of one episode of ``T`` steps consumes."""
        return T * self.p if self.has_dropout else 0

    def masks_from_draws(
        self, u: NDArray[np.float64], T: int, start: NDArray[np.int64]
    ) -> BoolArray:
        """Masks of ``N`` episodes from their draws (inputs already validated).

        Parameters
        ----------
        u : ndarray, shape (N, n_draws(T))
            Uniforms; entry ``(t, i)`` drops sensor ``i`` at step ``t`` when it is
            below the sensor's dropout rate.
        T : int
            Steps.
        start : ndarray of int, shape (N,)
            Time index of each episode's step 0.

        Returns
        -------
        ndarray of bool, shape (N, T, p)
        """
        N, p = len(start), self.p
        frame = _frame(self)
        M = len(frame)
        if N and bool((start == start[0]).all()):
            s0 = int(start[0]) % M
            reps = -(-(s0 + T) // M)
            base = np.tile(frame, (reps, 1))[s0 : s0 + T] if reps > 1 else frame[s0 : s0 + T]
            out: BoolArray = np.repeat(base[None], N, axis=0)
        else:
            out = frame[(start[:, None] + np.arange(T)) % M]
        if self.has_dropout:
            out &= u.reshape(N, T, p) >= np.asarray(self.dropout_rates)
        return out

    def prefix_masks_from_draws(
        self, u: NDArray[np.float64], T: int, start: NDArray[np.int64], steps: int
    ) -> BoolArray:
        """The first ``steps`` steps of :meth:`masks_from_draws` (N, steps, p), same draws."""
        if self.has_dropout:  # the dropout uniforms are step-major: a prefix is a prefix
            u = u[:, : steps * self.p]
        return self.masks_from_draws(u, steps, start)

    def masks(
        self,
        T: int,
        rng: np.random.Generator | None = None,
        n_episodes: int | None = None,
        start: int = 0,
    ) -> BoolArray:
        """Sampling masks of steps ``start .. start + T - 1``.

        Parameters
        ----------
        T : int
            Number of steps, >= 0.
        rng : numpy.random.Generator, optional
            Required iff the schedule has dropout; unused otherwise.
        n_episodes : int, optional
            With a number of episodes, a leading batch axis is added (each episode
            draws its own dropout).
        start : int
            Time index of the first step, >= 0.

        Returns
        -------
        ndarray of bool, shape (T, p) or (n_episodes, T, p)
        """
        T_ = as_positive_int("T", T, minimum=0)
        start_ = as_positive_int("start", start, minimum=0)
        N = 1 if n_episodes is None else as_positive_int("n_episodes", n_episodes)
        u = np.zeros((N, 0))
        if self.has_dropout:
            if rng is None:
                raise ValueError(
                    f"rng must be a numpy.random.Generator when dropout > 0; "
                    f"got None with dropout {self.dropout!r}"
                )
            u = as_generator("rng", rng).random((N, self.n_draws(T_)))
        out = self.masks_from_draws(u, T_, np.full(N, start_, dtype=np.int64))
        return out[0] if n_episodes is None else out

    def describe(self) -> str:
        """Short human string for tables, e.g. ``"periods (2, 6)"`` or ``"every step"``.

        Examples
        --------
        >>> SensingSchedule((10, 1), offsets=(3, 0), dropout=0.05).describe()
        'periods (10, 1), offsets (3, 0), dropout 5%'
        """
        text = "every step" if self.is_single_rate else f"periods {self.periods}"
        if any(self.offsets or ()):
            text += f", offsets {self.offsets}"
        if self.has_dropout:
            rates = self.dropout_rates
            if len(set(rates)) == 1:
                text += f", dropout {100 * rates[0]:g}%"
            else:
                text += ", dropout (" + ", ".join(f"{100 * r:g}%" for r in rates) + ")"
        return text


@functools.lru_cache(maxsize=256)
def _frame(schedule: SensingSchedule) -> BoolArray:
    """``schedule.base_masks()``, cached and read-only (the schedule repeats with period M)."""
    frame = schedule.base_masks()
    frame.setflags(write=False)
    return frame
