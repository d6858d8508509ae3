"""Measurement-outlier models: what corrupts sampled measurements.

:class:`OutlierModel` corrupts sampled measurements (MCV's world): at random
(:class:`BernoulliOutliers`), on a fixed schedule (:class:`ScheduledOutliers`)
or both (:class:`CompositeOutliers`). Outliers fall only on sampled channels.
Like every random model, each is a deterministic map of raw draws
(:mod:`obsgym.draws`), batched over episodes, shape ``(N, T, p)``.

Examples
--------
>>> import numpy as np
>>> from obsgym.outliers import ScheduledOutliers
>>> y = np.zeros((1, 8, 1)); mask = np.ones((1, 8, 1), dtype=bool)
>>> rng = np.random.default_rng(0)
>>> y_out, flags = ScheduledOutliers(periods=(3,), magnitudes=(10.0,)).apply(rng, y, mask)
>>> y_out[0, :, 0].tolist()
[10.0, 0.0, 0.0, -10.0, 0.0, 0.0, 10.0, 0.0]
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.errors import DimensionError
from baselines.validation import (
    as_choice,
    as_finite_array,
    as_positive_float,
    as_positive_int,
    as_probability,
    describe,
)
from obsgym.draws import draw, finite_float, percent, start_array, time_index

__all__ = [
    "BernoulliOutliers",
    "CompositeOutliers",
    "NoOutliers",
    "OutlierModel",
    "ScheduledOutliers",
    "mcv_paper_outliers",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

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
        return tuple(finite_float(name, v) for v in entries)
    return as_positive_float(name, value) if positive else finite_float(name, value)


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
        starts = start_array(start, N)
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
        return f"Bernoulli {percent(self.probability)} {self.mode} {size}"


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
        k = time_index(start, T_)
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
