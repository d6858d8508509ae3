"""Independent re-implementations the env tests compare against (plain numpy, no env tables).

Everything here is written from the equations of the env docstrings and the
plant's matrices, step by step, without the env's precomputed tables.
"""

from __future__ import annotations

import numpy as np


class PlainObserver:
    """``x_post = x_prior + K S (y - C x_prior)``, ``x_prior' = A x_post + B u``.

    Built from one episode's ``y`` (T, p), ``u`` (T, m) and ``mask`` (T, p).
    """

    def __init__(self, plant, y, u, mask) -> None:
        self.A, self.B, self.C = plant.A, plant.B, plant.C
        self.y, self.u, self.mask = np.array(y), np.array(u), np.array(mask)
        self.x_prior = plant.x0_mean.astype(np.float64).copy()
        self.k = 0

    def innovation(self):
        """``S_k (y[k] - C x_prior)``: 0 on the unsampled channels."""
        k = self.k
        return np.where(self.mask[k], self.y[k] - self.C @ self.x_prior, 0.0)

    def update(self, K):
        """Apply the gain ``K`` (n, p) at the current step; returns ``x_hat[k|k]``."""
        x_post = self.x_prior + K @ self.innovation()
        self.x_prior = self.A @ x_post + self.B @ self.u[self.k]
        self.k += 1
        return x_post


def kalman_gain(P_prior, C, R, mask):
    """Filter-form gain of one step: ``P C_s^T (C_s P C_s^T + R_s)^-1`` on the sampled channels."""
    n, p = P_prior.shape[0], C.shape[0]
    K = np.zeros((n, p))
    s = np.flatnonzero(mask)
    if len(s):
        Cs = C[s]
        S = Cs @ P_prior @ Cs.T + R[np.ix_(s, s)]
        K[:, s] = np.linalg.solve(S, Cs @ P_prior).T
    return K


def phase_onehot(start: int, k: int, M: int) -> np.ndarray:
    """One-hot of ``(start + k) mod M`` (empty when ``M = 1``)."""
    if M == 1:
        return np.zeros(0)
    return np.eye(M)[(start + k) % M]


def stack_newest_first(frames: list[np.ndarray], history: int) -> np.ndarray:
    """The last ``history`` frames, newest first, zeros before step 0."""
    f = len(frames[-1])
    out = [frames[-1 - j] if j < len(frames) else np.zeros(f) for j in range(history)]
    return np.concatenate(out)
