"""BLAS threads for workloads made of many small linear-algebra problems.

obsgym's episodes, references and baselines solve many tiny problems (3x3 ``expm``,
small solves and Riccati steps). With OpenBLAS's default thread pool each call pays a
thread hand-off that costs far more than the arithmetic, and on a loaded machine the
threads of two processes fight over the cores. One BLAS thread per process is then
the fast setting. :func:`limit_blas_threads` sets it inside this process (through
threadpoolctl, so it also applies after numpy has loaded), and :func:`blas_thread_env`
gives the environment variables that set it in a worker process before numpy loads.

``obsgym`` commands apply the limit unless the user asks otherwise
(``OBSGYM_BLAS_THREADS=0`` lifts it, ``OBSGYM_BLAS_THREADS=N`` sets ``N``).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping

from threadpoolctl import threadpool_limits

__all__ = [
    "BLAS_ENV_VARS",
    "DEFAULT_BLAS_THREADS",
    "blas_thread_env",
    "blas_threads",
    "limit_blas_threads",
]

#: The threads per process obsgym uses for BLAS unless the user asks otherwise.
DEFAULT_BLAS_THREADS = 1

#: Environment variables that fix the BLAS pool of a process before numpy loads.
BLAS_ENV_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

_USER_VAR = "OBSGYM_BLAS_THREADS"


def blas_threads(environ: Mapping[str, str] | None = None) -> int | None:
    """The BLAS thread limit asked for, ``None`` for no limit.

    Parameters
    ----------
    environ : mapping, optional
        Where to read ``OBSGYM_BLAS_THREADS`` (default ``os.environ``). Unset gives
        :data:`DEFAULT_BLAS_THREADS`; ``0`` gives ``None`` (BLAS keeps its own default).

    Raises
    ------
    ValueError
        If the variable is not a non-negative integer.
    """
    env = os.environ if environ is None else environ
    text = env.get(_USER_VAR, "").strip()
    if not text:
        return DEFAULT_BLAS_THREADS
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise ValueError(f"{_USER_VAR} must be a non-negative integer; got {text!r}")
    return value or None


@contextlib.contextmanager
def limit_blas_threads(limit: int | None = DEFAULT_BLAS_THREADS) -> Iterator[None]:
    """Limit this process's BLAS thread pools to ``limit`` threads inside the block.

    Parameters
    ----------
    limit : int or None
        Threads per BLAS pool; ``None`` leaves the pools as they are.

    Examples
    --------
    >>> import numpy as np
    >>> with limit_blas_threads(1):
    ...     x = np.linalg.solve(np.eye(3), np.ones(3))
    >>> x.tolist()
    [1.0, 1.0, 1.0]
    """
    if limit is None:
        yield
        return
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(f"limit must be a positive integer or None; got {limit!r}")
    with threadpool_limits(limits=limit, user_api="blas"):
        yield


def blas_thread_env(limit: int | None = DEFAULT_BLAS_THREADS) -> dict[str, str]:
    """Environment variables that start a worker process with ``limit`` BLAS threads.

    Parameters
    ----------
    limit : int or None
        Threads per BLAS pool; ``None`` gives an empty mapping (no change).

    Returns
    -------
    dict of str to str
        ``{"OPENBLAS_NUM_THREADS": "1", ...}``, to merge into the worker's environment.

    Examples
    --------
    >>> blas_thread_env(1)["OPENBLAS_NUM_THREADS"]
    '1'
    """
    if limit is None:
        return {}
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ValueError(f"limit must be a positive integer or None; got {limit!r}")
    return {name: str(limit) for name in BLAS_ENV_VARS}
