"""The raw-draw protocol that every random model of obsgym shares.

Every noise, outlier and excitation model (and the sensing schedule) is a
deterministic map of raw draws: a model says how many standard normals and
uniforms on ``[0, 1)`` one episode consumes (``n_draws``) and maps those of
``N`` episodes to its signal in batched numpy (``from_draws``). :func:`draw`
takes them from a generator, normals first, then uniforms, so a scenario
that concatenates the draws of all its models generates an episode with two
generator calls however many models it has.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.validation import as_generator, as_positive_int, as_shape

__all__ = ["draw"]

FloatArray = NDArray[np.float64]


def generator(rng: Any, needed: bool) -> np.random.Generator | None:
    """Validate ``rng``; ``None`` is accepted only when no randomness is needed."""
    if rng is None and not needed:
        return None
    return as_generator("rng", rng)


def episode_shape(shape: Any) -> tuple[int, int, int]:
    """A validated ``(N, T, d)``: episodes, steps and channels of a model's signal."""
    N, T, d = as_shape("shape", shape, 3)
    return N, T, d


def time_index(start: Any, T: int) -> NDArray[np.int64]:
    first = as_positive_int("start", start, minimum=0)
    return np.arange(first, first + T, dtype=np.int64)


def start_array(start: Any, N: int) -> NDArray[np.int64]:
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
    gen = generator(rng, needed=n_normal + n_uniform > 0)
    if gen is None:
        return np.zeros((N, 0)), np.zeros((N, 0))
    return gen.standard_normal((N, n_normal)), gen.random((N, n_uniform))


def percent(probability: float) -> str:
    """``probability`` as a percentage for a model's description (``0.05`` -> ``"5%"``)."""
    return f"{100.0 * probability:g}%"


def finite_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a finite real number; got {value!r}")
    out = float(value)
    if not np.isfinite(out):
        raise ValueError(f"{name} must be a finite real number; got {value!r}")
    return out
