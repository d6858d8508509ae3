"""Central input validation: one function per concept, one message format.

Every public function of obsgym reports bad input through these helpers, so the
messages read alike: ``"<name> must <expectation>; got <actual>"``. The
``obsgym`` package validates its arguments with the same functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError

__all__ = [
    "as_choice",
    "as_covariance",
    "as_finite_array",
    "as_generator",
    "as_mask",
    "as_matrix",
    "as_positive_float",
    "as_positive_int",
    "as_probability",
    "as_sample",
    "as_shape",
    "as_square",
    "as_vector",
    "check_no_extra_kwargs",
    "describe",
]

FloatArray = NDArray[np.float64]

#: Relative tolerance used for symmetry checks of covariance-like matrices.
SYMMETRY_RTOL = 1e-8
#: Eigenvalue tolerance (relative to the largest |eigenvalue|) for PSD checks.
PSD_RTOL = 1e-10


def describe(value: Any) -> str:
    """Short description of a value for error messages (shape for arrays)."""
    if isinstance(value, np.ndarray):
        return f"array of shape {value.shape} and dtype {value.dtype}"
    if isinstance(value, (list, tuple)):
        try:
            return f"{type(value).__name__} of shape {np.shape(value)}"
        except ValueError:
            return f"ragged {type(value).__name__} of length {len(value)}"
    return repr(value)


def as_finite_array(name: str, value: ArrayLike) -> FloatArray:
    """Convert to a float64 array and require every entry to be finite."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a real numeric array; got {describe(value)}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values; got {arr.tolist()!r}")
    return arr


def as_matrix(
    name: str,
    value: ArrayLike,
    shape: tuple[int | None, int | None] = (None, None),
) -> FloatArray:
    """Validate a 2-D real matrix, optionally of a given shape.

    Scalars become ``(1, 1)`` matrices. ``None`` in ``shape`` accepts any size.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : array_like
        The matrix.
    shape : tuple of (int or None), length 2
        The required shape.

    Returns
    -------
    ndarray, shape (rows, cols)
    """
    arr = as_finite_array(name, value)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise DimensionError(f"{name} must be a 2-D matrix; got {describe(arr)}")
    for axis, want in enumerate(shape):
        if want is not None and arr.shape[axis] != want:
            expect = tuple("any" if s is None else s for s in shape)
            raise DimensionError(f"{name} must have shape {expect}; got shape {arr.shape}")
    return arr


def as_square(name: str, value: ArrayLike, n: int | None = None) -> FloatArray:
    """Validate a square matrix, of size ``n`` when given."""
    arr = as_matrix(name, value)
    if arr.shape[0] != arr.shape[1]:
        raise DimensionError(f"{name} must be square; got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise DimensionError(f"{name} must have shape ({n}, {n}); got shape {arr.shape}")
    return arr


def as_vector(name: str, value: ArrayLike, n: int | None = None) -> FloatArray:
    """Validate a 1-D vector (a scalar becomes length 1), of length ``n`` when given."""
    arr = as_finite_array(name, value)
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1:
        raise DimensionError(f"{name} must be a 1-D vector; got {describe(arr)}")
    if n is not None and arr.shape[0] != n:
        raise DimensionError(f"{name} must have length {n}; got length {arr.shape[0]}")
    return arr


def as_covariance(
    name: str,
    value: ArrayLike,
    n: int | None = None,
    *,
    definite: bool = False,
) -> FloatArray:
    """Validate a symmetric positive semidefinite (or definite) matrix.

    Parameters
    ----------
    name : str
        Argument name used in the error message.
    value : array_like, shape (n, n)
        The covariance. A scalar is accepted for ``n == 1``; a 1-D array is
        read as a diagonal.
    n : int, optional
        Required size.
    definite : bool
        Require positive definiteness instead of semidefiniteness.

    Returns
    -------
    ndarray, shape (n, n)
        The matrix, symmetrised exactly (``(M + M.T) / 2``).
    """
    arr = as_finite_array(name, value)
    if arr.ndim == 1:
        arr = np.diag(arr)
    arr = as_square(name, arr, n)
    scale = max(1.0, float(np.max(np.abs(arr))))
    asym = float(np.max(np.abs(arr - arr.T)))
    if asym > SYMMETRY_RTOL * scale:
        raise ValueError(f"{name} must be symmetric; got max |{name} - {name}.T| = {asym:.3g}")
    arr = 0.5 * (arr + arr.T)
    eig = np.linalg.eigvalsh(arr)
    tol = PSD_RTOL * max(1.0, float(np.max(np.abs(eig))))
    if definite and eig[0] <= tol:
        raise ValueError(f"{name} must be positive definite; got smallest eigenvalue {eig[0]:.3g}")
    if eig[0] < -tol:
        raise ValueError(
            f"{name} must be positive semidefinite; got smallest eigenvalue {eig[0]:.3g}"
        )
    return arr


def as_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """Validate an integer ``>= minimum`` (bools are rejected)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer >= {minimum}; got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def check_no_extra_kwargs(
    func_name: str, kwargs: dict[str, Any], allowed: Sequence[str] = ()
) -> None:
    """Raise ``TypeError`` for unknown keyword arguments, python-control style."""
    extra = sorted(set(kwargs) - set(allowed))
    if extra:
        raise TypeError(f"{func_name}() got unexpected keyword argument(s): {', '.join(extra)}")


def as_positive_float(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """Validate a finite real scalar ``> 0`` (``>= 0`` with ``allow_zero``); bools are rejected."""
    bound = ">= 0" if allow_zero else "> 0"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a finite real number {bound}; got {value!r}")
    out = float(value)
    if not np.isfinite(out) or out < 0.0 or (out == 0.0 and not allow_zero):
        raise ValueError(f"{name} must be a finite real number {bound}; got {value!r}")
    return out


def as_probability(name: str, value: Any, *, allow_one: bool = False) -> float:
    """Validate a probability in ``[0, 1)`` (``[0, 1]`` with ``allow_one``); bools are rejected."""
    interval = "[0, 1]" if allow_one else "[0, 1)"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a probability in {interval}; got {value!r}")
    out = float(value)
    if not (0.0 <= out <= 1.0) or (out == 1.0 and not allow_one):
        raise ValueError(f"{name} must be a probability in {interval}; got {value!r}")
    return out


def as_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """Validate that ``value`` is one of the strings ``choices``."""
    if not isinstance(value, str) or value not in choices:
        options = ", ".join(repr(c) for c in choices)
        raise ValueError(f"{name} must be one of {options}; got {value!r}")
    return value


def as_generator(name: str, value: Any) -> np.random.Generator:
    """Validate a ``numpy.random.Generator`` (all randomness flows through one)."""
    if not isinstance(value, np.random.Generator):
        raise TypeError(
            f"{name} must be a numpy.random.Generator (e.g. np.random.default_rng(seed)); "
            f"got {describe(value)}"
        )
    return value


def as_shape(name: str, value: Any, ndim: int) -> tuple[int, ...]:
    """Validate an array shape: a tuple of ``ndim`` integers ``>= 0``."""
    expect = f"a tuple of {ndim} integers >= 0"
    if not isinstance(value, (tuple, list)) or len(value) != ndim:
        raise DimensionError(f"{name} must be {expect}; got {value!r}")
    for entry in value:
        if isinstance(entry, bool) or not isinstance(entry, (int, np.integer)) or entry < 0:
            raise DimensionError(f"{name} must be {expect}; got {value!r}")
    return tuple(int(e) for e in value)


def as_mask(
    name: str, value: ArrayLike, shape: tuple[int | None, ...] | None = None
) -> NDArray[np.bool_]:
    """Validate a sampling mask: booleans (or 0/1 numbers), optionally of a given shape.

    ``None`` entries of ``shape`` accept any size. True (1) means "sampled".
    """
    arr = np.asarray(value)
    if arr.dtype != np.bool_:
        numeric = np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
        if not numeric or not np.all((arr == 0) | (arr == 1)):
            raise ValueError(f"{name} must hold booleans (or 0/1); got {describe(value)}")
        arr = arr.astype(bool)
    if shape is not None:
        ok = arr.ndim == len(shape) and all(w is None or w == s for w, s in zip(shape, arr.shape))
        if not ok:
            expect = tuple("any" if s is None else s for s in shape)
            raise DimensionError(f"{name} must have shape {expect}; got shape {arr.shape}")
    return arr


def as_sample(
    y: ArrayLike, u: ArrayLike | None, mask: ArrayLike | None, p: int, m: int
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Validate one runner step ``(y[k], u[k], mask[k])`` (see :mod:`baselines.protocol`).

    ``y`` may hold anything (even NaN) on unsampled channels; those entries are
    replaced by 0. ``u`` defaults to zeros, ``mask`` to all True.

    Returns
    -------
    y : ndarray, shape (p,)
    u : ndarray, shape (m,)
    mask : ndarray of bool, shape (p,)
    """
    if (
        mask is None
        and type(y) is np.ndarray
        and y.dtype == np.float64
        and y.shape == (p,)
        and math.isfinite(sum(y.tolist()))
    ):
        # Fast path of a runner's inner loop: a finite float64 sample, every channel
        # sampled (a finite sum means finite terms; an overflowing one takes the
        # general path, which decides).
        if u is None:
            u_fast = np.zeros(m)
        elif (
            type(u) is np.ndarray
            and u.dtype == np.float64
            and u.shape == (m,)
            and math.isfinite(sum(u.tolist()))
        ):
            u_fast = u.copy()
        else:
            u_fast = as_vector("u", u, m)
        return y.copy(), u_fast, np.ones(p, dtype=bool)
    if mask is None:
        mask_arr = np.ones(p, dtype=bool)
    else:
        mask_arr = as_mask("mask", np.reshape(mask, -1), (p,))
    try:
        y_arr = np.array(y, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"y must be a real numeric vector; got {describe(y)}") from exc
    if y_arr.shape != (p,):
        raise DimensionError(f"y must have length {p}; got {describe(np.asarray(y))}")
    y_arr = np.where(mask_arr, y_arr, 0.0)
    if not np.all(np.isfinite(y_arr)):
        raise ValueError(f"y must be finite on sampled channels; got {y_arr.tolist()!r}")
    u_arr = np.zeros(m) if u is None else as_vector("u", u, m)
    return y_arr, u_arr, mask_arr
