"""Read-only arrays: how designs and runners hand out arrays that must not change."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["freeze", "readonly"]


def readonly(arr: ArrayLike) -> NDArray[np.float64]:
    """A read-only float64 copy of ``arr`` (same shape).

    Examples
    --------
    >>> readonly([1, 2]).flags.writeable
    False
    """
    out = np.array(arr, dtype=np.float64)
    out.setflags(write=False)
    return out


def freeze(*arrays: NDArray[np.generic]) -> None:
    """Make each of ``arrays`` read-only in place (no copy)."""
    for arr in arrays:
        arr.setflags(write=False)
