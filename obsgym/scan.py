"""Batched linear recursions ``x[k+1] = F_k x[k] + e[k]``, evaluated in blocks.

Episodes are simulated (:func:`obsgym.scenarios.simulate`) and fixed-gain
references evaluated (:class:`obsgym.envs._problem.EstimationProblem`) by
:class:`AffineScan`: the states of a block of steps are an affine map of the
block's first state and its inputs, so a recursion of ``T`` steps costs
``T / b`` small operations instead of ``T``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

__all__ = ["AffineScan", "block_size"]

FloatArray = NDArray[np.float64]


def block_size(N: int, n: int, T: int) -> int:
    """Steps per block for :class:`AffineScan` of ``N`` sequences of ``n`` states, ``T`` steps.

    A block trades ``b`` Python-level steps for small matmuls whose cost grows
    with ``N n^2 b``: long blocks pay off for a single episode (``reset`` of a
    single env) and up to a few dozen, the plain loop (1) for a wide batch
    (``N n^2 > 1024``, e.g. 256 episodes of 3 states). The block matrices are
    kept below about 4 MB.
    """
    if N * n * n > 1024:
        return 1
    b = 32 if N <= 4 else 16
    while b > 4 and T * n * n * (b + 1) > 2**19:
        b //= 2
    return b


class AffineScan:
    """Evaluate ``x[k+1] = F_k x[k] + e[k]`` (``k = 0 .. T-2``) for a fixed ``F`` sequence.

    The states of ``b`` consecutive steps are an affine map of the block's first
    state and its ``b`` inputs: ``X_j = x[jb] Psi_j + E_j Gamma_j`` (row
    vectors), with the transition products in ``Psi_j`` and the block-Toeplitz
    ``Gamma_j`` built once. The inputs of all blocks go through one matmul and
    only the block starts are propagated in Python, so a recursion of ``T``
    steps costs ``T / b`` small operations instead of ``T``. ``b = 1`` is the
    plain loop. Results equal the loop up to floating-point rounding (sums
    taken in a different order).

    Parameters
    ----------
    F : ndarray, shape (n, n) or (T - 1, n, n)
        Constant or time-varying transition matrices.
    T : int
        Number of states ``x[0 .. T-1]``.
    b : int
        Steps per block (see :func:`block_size`).
    """

    _cache: ClassVar[dict[tuple[bytes, tuple[int, ...], int, int], AffineScan]] = {}

    def __init__(self, F: FloatArray, T: int, b: int) -> None:
        F = np.asarray(F, dtype=np.float64)
        n = F.shape[-1]
        self.T, self.b, self.n = T, b, n
        self.constant = F.ndim == 2
        if not self.constant and F.shape[0] != T - 1:
            raise ValueError(f"F must have shape ({T - 1}, {n}, {n}); got shape {F.shape}")
        self.F_T = np.swapaxes(F, -1, -2)
        self.Psi: NDArray[np.float64]
        self.Gamma: NDArray[np.float64]
        if b == 1:
            return
        nb = -(-T // b)  # blocks of b states cover x[0 .. T-1]
        self.nb = nb
        eye = np.eye(n)
        lag = np.arange(b + 1)[None, :] - np.arange(b)[:, None] - 1  # (l, i) -> i - l - 1
        causal = (lag >= 0)[:, None, :, None]
        lag = np.maximum(lag, 0)
        if self.constant:
            powers = [eye]
            for _ in range(b):
                powers.append(F @ powers[-1])
            P = np.stack(powers)  # P[d] = F^d
            # Row-vector form: x[s + i] = x[s] P[i]^T + sum_l e[s + l] P[i - l - 1]^T.
            self.Psi = P.transpose(2, 0, 1).reshape(n, (b + 1) * n)
            G = P[lag].transpose(0, 3, 1, 2) * causal  # (l, a, i, c) = P[i-l-1][c, a]
            self.Gamma = np.ascontiguousarray(G.reshape(b * n, (b + 1) * n))
        else:
            L = nb * b + 1
            Fp = np.broadcast_to(eye, (L + b, n, n)).copy()
            Fp[: T - 1] = F
            prod = np.empty((b + 1, L, n, n))  # prod[d, t] = F_{t+d-1} ... F_t
            prod[0] = eye
            for d in range(1, b + 1):
                prod[d] = Fp[d - 1 : d - 1 + L] @ prod[d - 1]
            starts = np.arange(nb) * b
            self.Psi = prod[:, starts].transpose(1, 3, 0, 2).reshape(nb, n, (b + 1) * n)
            t = starts[:, None, None] + np.arange(b)[None, :, None] + 1  # (j, l, 1)
            G = prod[lag[None], t].transpose(0, 1, 4, 2, 3) * causal[None]
            self.Gamma = np.ascontiguousarray(G.reshape(nb, b * n, (b + 1) * n))

    @classmethod
    def cached(cls, F: FloatArray, T: int, b: int) -> AffineScan:
        """A scan of ``F`` (built once per matrix, horizon and block size)."""
        F = np.asarray(F, dtype=np.float64)
        key = (F.tobytes(), F.shape, T, b)
        scan = cls._cache.get(key)
        if scan is None:
            if len(cls._cache) >= 64:
                cls._cache.pop(next(iter(cls._cache)))
            scan = cls._cache[key] = cls(F, T, b)
        return scan

    def __call__(self, x0: FloatArray, e: FloatArray) -> FloatArray:
        """States ``x`` (N, T, n) from ``x[0] = x0`` (N, n) and inputs ``e`` (N, T - 1, n)."""
        N, T, n, b = x0.shape[0], self.T, self.n, self.b
        if b == 1:
            x = np.empty((N, T, n))
            xk = x0
            for k in range(T - 1):
                x[:, k] = xk
                xk = xk @ (self.F_T if self.constant else self.F_T[k]) + e[:, k]
            x[:, T - 1] = xk
            return x
        nb, bn = self.nb, b * n
        E = np.zeros((N, nb * b, n))
        E[:, : T - 1] = e
        # Block-local responses, (nb, N, (b+1) n). A few episodes: one product;
        # more: one (N, bn) x (bn, (b+1) n) product per block (matmul over the
        # block axis), never one large product, which OpenBLAS would thread.
        if self.constant and N <= 4:
            local = (E.reshape(N * nb, bn) @ self.Gamma).reshape(N, nb, bn + n).transpose(1, 0, 2)
        else:
            local = np.matmul(E.reshape(N, nb, bn).transpose(1, 0, 2), self.Gamma)
        # Block starts: the only sequential part, nb small steps.
        starts = np.empty((nb, N, n))
        starts[0] = x0
        ends = local[:, :, bn:]
        if self.constant:
            end_map = self.Psi[:, bn:]
            for j in range(nb - 1):
                np.add(np.dot(starts[j], end_map), ends[j], out=starts[j + 1])
            if N <= 4:
                X = (starts.reshape(nb * N, n) @ self.Psi[:, :bn]).reshape(nb, N, bn)
            else:
                X = np.matmul(starts, self.Psi[:, :bn])
        else:
            end_maps = self.Psi[:, :, bn:]
            for j in range(nb - 1):
                np.add(np.dot(starts[j], end_maps[j]), ends[j], out=starts[j + 1])
            X = np.matmul(starts, self.Psi[:, :, :bn])
        X += local[:, :, :bn]
        return np.ascontiguousarray(X.transpose(1, 0, 2).reshape(N, nb * b, n)[:, :T])
