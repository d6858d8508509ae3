"""Research: clairvoyant gain ceilings of the nominal-model observer of a Gain env.

Usage::

    python research/gain_ceiling.py                       # obsgym/MismatchGain-v0, 1000 episodes
    python research/gain_ceiling.py --episodes 200 --mc-episodes 200 --nm-check 5
    python research/gain_ceiling.py --objective reward --mc-episodes 0 --nm-check 0 --no-emulate

The default run takes about 12 minutes on one loaded core.

A Gain env's observer runs the **nominal** model ``(A_nom, B_nom, C)``; the
agent only picks the gain ``K_k``:

    x_hat[k|k]   = x_hat[k|k-1] + K_k (y[k] - C x_hat[k|k-1])
    x_hat[k+1|k] = A_nom x_hat[k|k] + B_nom u[k]

while the episode's true plant is ``x[k+1] = A x[k] + B u[k] + w[k]``,
``y[k] = C x[k] + v[k]`` (``theta`` drawn per episode). For a gain sequence
fixed in advance (not a function of the data) the joint second moment
``S_k = E [x; e] [x; e]^T`` of the state and the prior error ``e = x -
x_hat[k|k-1]`` obeys an exact linear recursion (:func:`observer_mse`), so the
expected squared error of every step is computed, not sampled. This script
gives, for the report episodes' ``theta`` (episode ``i`` is ``reset(seed=seed +
i)``, seed 10000 by default, the episodes ``obsgym report`` scores):

- ``kalman``: the nominal time-varying Kalman gains (what the ``kalman``
  baseline applies), exact; and the nominal filter on the sampled report
  episodes (the report's number);
- ``const_oracle``: the best **constant** gain per episode knowing ``theta``
  (L-BFGS-B over the gains of all episodes at once, the objective being
  separable, started from the nominal and from the true plant's steady-state
  Kalman gain; the better of the two per episode);
- ``tv_greedy_oracle``: the time-varying gain chosen **greedily** step by step
  knowing ``theta`` (each ``K_k`` minimises ``E ||x[k] - x_hat[k|k]||^2``
  given the gains before it; closed form). Greedy, not the optimum over
  sequences: a gain that costs more now could leave a state-error correlation
  that costs less later;
- ``tv_oracle``: a **local** optimum over gain sequences fixed in advance
  knowing ``theta`` (L-BFGS-B on the ``T n p`` gains of each episode, exact
  adjoint gradient, :func:`observer_cost_grad`), started from the greedy and
  the ``const_oracle`` sequences and never worse than either: the best
  deterministic clairvoyant gain sequence found, not a proven global optimum;
- ``true_model_greedy``: the greedy gain with the **true** model in the
  observer, which is the clairvoyant Kalman filter (0 dB, a check).

Scores are those of the report (:func:`train.evaluation.engine.window_ratios`):
episode ``i`` scores ``r_i = sum_k ||x - x_hat[k|k]||^2 / sum_k mse_ref[k]``
and the dB is ``10 log10(mean_i r_i)``; here ``E[r_i | theta_i] = sum_k
E||x - x_hat||^2 / sum_k mse_ref[k]`` exactly (``mse_ref`` depends on
``theta`` only), so ``const_oracle`` minimises that per episode (``--objective
reward`` minimises the sum of the per-step ratios, the env's return,
instead; ``tv_oracle`` likewise). ``gap closed`` is ``(dB_kalman - dB) / dB_kalman`` with the exact
``kalman`` dB (the clairvoyant bound is 0 dB exactly).

Last, a Monte-Carlo check through the env: ``--mc-episodes`` episodes of
``gym.make(env_id)`` seeded ``seed + i`` (so episode ``i`` has the ``theta`` of
report episode ``i``) played with episode ``i``'s ``const_oracle`` gain
(``env.unwrapped.gain_to_action``; ``residual=False`` on the registered ids, so
the action is the gain itself), the empirical dB set against the exact dB of the
same episodes, with a 95% interval of the mean of ``r_i - E[r_i | theta_i]``;
``--nm-check`` episodes re-optimised one by one by Nelder-Mead from 7 starts
(:func:`nelder_mead_check`). And, to show that the ceilings are no impossibility
proof, ``mmae`` emulated by a **data-dependent** gain ``K_k = (x_mmae[k] -
x_hat[k|k-1]) / innovation`` clipped to the action box, through the vector env
(:func:`emulation_ratios`; ``--no-emulate`` skips it).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import scipy.optimize
from numpy.typing import ArrayLike, NDArray

from baselines.bank import LinearModels, bank_filter
from baselines.errors import DimensionError

__all__ = [
    "GainCeilings",
    "emulation_ratios",
    "env_ratios",
    "gain_ceilings",
    "main",
    "minimize_separable",
    "nelder_mead_check",
    "observer_cost_grad",
    "observer_mse",
]

FloatArray = NDArray[np.float64]

#: A target on MismatchGain-v0: 70 % of the nominal filter's gap closed (dB).
GAP_TARGET_DB = 1.157


def _batched(name: str, value: ArrayLike, N: int, shape: tuple[int, ...]) -> FloatArray:
    """``value`` of shape ``shape`` or ``(N, *shape)``, as ``(N, *shape)`` float64."""
    a = np.asarray(value, dtype=np.float64)
    if a.shape == shape:
        return np.broadcast_to(a, (N, *shape))
    if a.shape != (N, *shape):
        raise DimensionError(f"{name} must have shape {shape} or {(N, *shape)}; got {a.shape}")
    return a


def observer_mse(
    models: LinearModels,
    A_obs: ArrayLike,
    B_obs: ArrayLike,
    C_obs: ArrayLike,
    x0_mean: ArrayLike,
    P0: ArrayLike,
    u_cov: ArrayLike,
    K: ArrayLike | None = None,
    horizon: int | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Exact ``E ||x[k] - x_hat[k|k]||^2`` of an observer with gains fixed in advance.

    The true plants ``x[k+1] = A x[k] + B u[k] + w[k]``, ``y[k] = C x[k] +
    v[k]`` (``w ~ N(0, W)``, ``v ~ N(0, V)``, ``u ~ N(0, u_cov)`` white, a
    signal the observer knows; ``x[0] ~ N(x0_mean, P0)``), one per row of
    ``models``, are observed by ``x_hat[k|k] = x_hat[k|k-1] + K_k (y[k] - C_obs
    x_hat[k|k-1])``, ``x_hat[k+1|k] = A_obs x_hat[k|k] + B_obs u[k]``,
    ``x_hat[0|-1] = x0_mean``. The second moment ``S_k`` of ``z = [x; e]``,
    ``e = x - x_hat[k|k-1]``, obeys ``S_{k+1} = F_k S_k F_k^T + N_k`` with the
    innovation ``y - C_obs x_hat = H z + v``, ``H = [C - C_obs, C_obs]``, and
    ``e_post = J_k z - K_k v``, ``J_k = [0, I] - K_k H``::

        F_k = [[A, 0], [A - A_obs, 0] + A_obs J_k]
        N_k = Bz u_cov Bz^T + [I; I] W [I; I]^T + [0; A_obs K_k] V [0; A_obs K_k]^T,
        Bz = [B; B - B_obs]

    and ``E ||e_post||^2 = trace(J_k S_k J_k^T) + trace(K_k V K_k^T)``. With
    ``K=None`` each ``K_k = S_ez H^T (H S_k H^T + V)^-1`` minimises that
    step's error given the gains before it (greedy). With the true model in
    the observer, ``e`` is independent of ``x``'s future and the greedy gains
    are the Kalman filter's (``S_ee = P[k|k-1]``).

    Parameters
    ----------
    models : LinearModels
        ``N`` true plants (``A, B, C, W, V``).
    A_obs : array_like, shape (n, n) or (N, n, n)
    B_obs : array_like, shape (n, m) or (N, n, m)
    C_obs : array_like, shape (p, n) or (N, p, n)
        The observer's model.
    x0_mean : array_like, shape (n,)
    P0 : array_like, shape (n, n)
        Initial-state prior (``x_hat[0|-1] = x0_mean``).
    u_cov : array_like, shape (m, m)
        Covariance of the white zero-mean input.
    K : array_like, shape (N, T, n, p) or (N, n, p), optional
        Gains per step, or one constant gain per row (then ``horizon`` is
        required); None: greedy.
    horizon : int, optional
        ``T`` when ``K`` is constant or None (a time-varying ``K`` gives it).

    Returns
    -------
    mse : ndarray, shape (N, T)
        ``E ||x[k] - x_hat[k|k]||^2``.
    K : ndarray, shape (N, T, n, p)
        The gains applied.

    Raises
    ------
    DimensionError
        If an array has the wrong shape.
    ValueError
        If ``horizon`` is missing or disagrees with ``K``.

    Examples
    --------
    >>> import numpy as np
    >>> one = LinearModels(*(np.array([[[v]]]) for v in (0.9, 0.0, 1.0, 0.1, 1.0)))
    >>> mse, K = observer_mse(one, [[0.9]], [[0.0]], [[1.0]], [0.0], [[1.0]], [[1.0]], horizon=2)
    >>> round(float(mse[0, 0]), 6), round(float(K[0, 0, 0, 0]), 6)  # P0 R / (P0 + R)
    (0.5, 0.5)
    """
    prep = _prepare(models, A_obs, B_obs, C_obs, x0_mean, P0, u_cov)
    gains, T = _gains(prep, K, horizon)
    mse, K_all, _ = _forward(prep, gains, T, store=False)
    return mse, K_all


def observer_cost_grad(
    models: LinearModels,
    A_obs: ArrayLike,
    B_obs: ArrayLike,
    C_obs: ArrayLike,
    x0_mean: ArrayLike,
    P0: ArrayLike,
    u_cov: ArrayLike,
    K: ArrayLike,
    weight: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """``sum_k weight[k] E ||x[k] - x_hat[k|k]||^2`` per row and its gradient in the gains.

    The arguments are those of :func:`observer_mse` (the gains given per step)
    plus the weights; the gradient is exact, by the adjoint of the
    second-moment recursion: with ``G_k = dcost / dS_k``, ``G_k = weight[k]
    J_k^T J_k + F_k^T G_{k+1} F_k`` and::

        dcost / dK_k = weight[k] (2 K_k V - 2 J_k S_k H^T)
                       - 2 A_obs^T (G_{k+1} F_k S_k)[e rows] H^T
                       + 2 A_obs^T G_{k+1}[e, e] A_obs K_k V

    Parameters
    ----------
    models, A_obs, B_obs, C_obs, x0_mean, P0, u_cov
        As in :func:`observer_mse`.
    K : array_like, shape (N, T, n, p)
    weight : array_like, shape (N, T) or (N, 1)

    Returns
    -------
    cost : ndarray, shape (N,)
    grad : ndarray, shape (N, T, n, p)

    Raises
    ------
    DimensionError
        If an array has the wrong shape.
    """
    prep = _prepare(models, A_obs, B_obs, C_obs, x0_mean, P0, u_cov)
    gains = np.asarray(K, dtype=np.float64)
    N, n, p = prep["N"], prep["n"], prep["p"]
    if gains.ndim != 4 or gains.shape[0] != N or gains.shape[2:] != (n, p):
        raise DimensionError(
            f"K must have shape (N, T, n, p) with N, n, p = {(N, n, p)}; got {gains.shape}"
        )
    T = gains.shape[1]
    w = np.asarray(weight, dtype=np.float64)
    if w.shape not in ((N, T), (N, 1)):
        raise DimensionError(f"weight must have shape {(N, T)} or {(N, 1)}; got {w.shape}")
    w = np.broadcast_to(w, (N, T))
    mse, _, S_all = _forward(prep, gains, T, store=True)
    assert S_all is not None
    A_o, H, V, E, dA = prep["A_o"], prep["H"], prep["V"], prep["E"], prep["dA"]
    H_T = np.swapaxes(H, 1, 2)
    A_o_T = np.swapaxes(A_o, 1, 2)
    d = 2 * n
    F = np.zeros((N, d, d))
    F[:, :n, :n] = prep["A"]
    grad = np.empty((N, T, n, p))
    G = np.zeros((N, d, d))
    for k in range(T - 1, -1, -1):
        Kk, S = gains[:, k], S_all[:, k]
        J = E - Kk @ H
        wk = w[:, k, None, None]
        SH = S @ H_T
        g = wk * (2 * Kk @ V - 2 * J @ SH)
        if k < T - 1:
            F[:, n:, :] = A_o @ J
            F[:, n:, :n] += dA
            GFS = G @ F @ S
            g -= 2 * A_o_T @ GFS[:, n:] @ H_T
            g += 2 * A_o_T @ G[:, n:, n:] @ A_o @ Kk @ V
            G = np.swapaxes(F, 1, 2) @ G @ F
        grad[:, k] = g
        G = G + wk * (np.swapaxes(J, 1, 2) @ J)
        G = 0.5 * (G + np.swapaxes(G, 1, 2))
    return np.asarray((w * mse).sum(axis=1)), grad


def _prepare(
    models: LinearModels,
    A_obs: ArrayLike,
    B_obs: ArrayLike,
    C_obs: ArrayLike,
    x0_mean: ArrayLike,
    P0: ArrayLike,
    u_cov: ArrayLike,
) -> dict[str, Any]:
    """The validated arrays of the joint second-moment recursion."""
    N, n, m, p = models.size, models.n, models.B.shape[-1], models.C.shape[-2]
    A, B, C, W, V = models.A, models.B, models.C, models.Q, models.R
    A_o = _batched("A_obs", A_obs, N, (n, n))
    B_o = _batched("B_obs", B_obs, N, (n, m))
    C_o = _batched("C_obs", C_obs, N, (p, n))
    m0 = np.asarray(x0_mean, dtype=np.float64)
    if m0.shape != (n,):
        raise DimensionError(f"x0_mean must have shape {(n,)}; got {m0.shape}")
    P = np.asarray(P0, dtype=np.float64)
    if P.shape != (n, n):
        raise DimensionError(f"P0 must have shape {(n, n)}; got {P.shape}")
    Su = np.asarray(u_cov, dtype=np.float64)
    if Su.shape != (m, m):
        raise DimensionError(f"u_cov must have shape {(m, m)}; got {Su.shape}")
    d = 2 * n
    E = np.zeros((n, d))
    E[:, n:] = np.eye(n)
    Bz = np.concatenate([B, B - B_o], axis=1)  # (N, 2n, m)
    II = np.concatenate([np.eye(n), np.eye(n)], axis=0)
    return {
        "N": N,
        "n": n,
        "p": p,
        "A": A,
        "A_o": A_o,
        "dA": A - A_o,
        "V": V,
        "E": E,
        "H": np.concatenate([C - C_o, C_o], axis=-1),  # (N, p, 2n)
        "S0": np.block([[P + np.outer(m0, m0), P], [P, P]]),
        "drive": Bz @ Su @ np.swapaxes(Bz, 1, 2) + II @ W @ II.T,  # (N, 2n, 2n)
    }


def _gains(prep: dict[str, Any], K: ArrayLike | None, horizon: int | None) -> tuple[Any, int]:
    """The gains (N, T, n, p) or None (greedy) and the horizon."""
    N, n, p = prep["N"], prep["n"], prep["p"]
    if K is None:
        if horizon is None:
            raise ValueError("horizon must be given when K is None (greedy); got None")
        return None, int(horizon)
    gains = np.asarray(K, dtype=np.float64)
    if gains.shape == (N, n, p):
        if horizon is None:
            raise ValueError("horizon must be given with a constant K (N, n, p); got None")
        gains = np.broadcast_to(gains[:, None], (N, int(horizon), n, p))
    elif gains.ndim != 4 or gains.shape[0] != N or gains.shape[2:] != (n, p):
        raise DimensionError(
            f"K must have shape (N, T, n, p) or (N, n, p) = {(N, n, p)}; got {gains.shape}"
        )
    if horizon is not None and gains.shape[1] != horizon:
        raise ValueError(f"horizon must equal K's {gains.shape[1]} steps; got {horizon}")
    return gains, gains.shape[1]


def _forward(
    prep: dict[str, Any], gains: FloatArray | None, T: int, store: bool
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """The recursion of :func:`observer_mse`; ``store``: also every ``S_k`` (N, T, 2n, 2n)."""
    N, n, p = prep["N"], prep["n"], prep["p"]
    A_o, dA, V, E, H, drive = (prep[k] for k in ("A_o", "dA", "V", "E", "H", "drive"))
    d = 2 * n
    S = np.empty((N, d, d))
    S[:] = prep["S0"]
    H_T = np.swapaxes(H, 1, 2)
    F = np.zeros((N, d, d))
    F[:, :n, :n] = prep["A"]
    mse = np.empty((N, T))
    K_all = np.empty((N, T, n, p))
    S_all = np.empty((N, T, d, d)) if store else None
    for k in range(T):
        if S_all is not None:
            S_all[:, k] = S
        if gains is None:
            Sh = S @ H_T  # (N, 2n, p)
            Kk = np.linalg.solve(H @ Sh + V, np.swapaxes(Sh[:, n:], 1, 2))
            Kk = np.swapaxes(Kk, 1, 2)
        else:
            Kk = gains[:, k]
        K_all[:, k] = Kk
        J = E - Kk @ H  # (N, n, 2n)
        JS = J @ S
        KV = Kk @ V
        mse[:, k] = np.einsum("nij,nij->n", JS, J) + np.einsum("nij,nij->n", KV, Kk)
        if k == T - 1:
            break
        F[:, n:, :] = A_o @ J
        F[:, n:, :n] += dA
        AK = A_o @ Kk  # (N, n, p)
        S = F @ S @ np.swapaxes(F, 1, 2) + drive
        S[:, n:, n:] += AK @ V @ np.swapaxes(AK, 1, 2)
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
    return mse, K_all, S_all


def minimize_separable(
    cost_and_grad: Any, starts: list[FloatArray], *, maxiter: int = 3000
) -> tuple[FloatArray, FloatArray, dict[str, Any]]:
    """Minimise a cost separable over rows, from each start; each row keeps its best end point.

    ``cost_and_grad(K)`` maps gains ``(N, ...)`` to per-row costs ``(N,)`` and
    their gradient ``(N, ...)``, row ``i`` depending on ``K[i]`` only.
    L-BFGS-B (scipy) minimises the mean of the rows' costs over all rows at
    once (the rows do not interact; one call per iteration serves them all).

    Parameters
    ----------
    cost_and_grad : callable
        ``(N, ...) -> ((N,), (N, ...))``.
    starts : list of ndarray, shape (N, ...)
        Starting gains, one shape.
    maxiter : int
        L-BFGS-B iterations per start.

    Returns
    -------
    K : ndarray, shape (N, ...)
    cost : ndarray, shape (N,)
    info : dict
        ``start`` (N,) index of the winning start, ``results`` the scipy results,
        ``grad_max`` the largest per-row gradient norm at the returned gains.

    Raises
    ------
    DimensionError
        If the starts do not share one shape (N, ...).
    """
    if not starts or any(np.shape(s) != np.shape(starts[0]) or np.ndim(s) < 2 for s in starts):
        raise DimensionError(
            "starts must be a non-empty list of gains of one shape (N, ...); got shapes "
            f"{[np.shape(s) for s in starts]}"
        )
    shape = np.shape(starts[0])
    N = shape[0]

    def fun(flat: FloatArray) -> tuple[float, FloatArray]:
        c, g = cost_and_grad(flat.reshape(shape))
        if not (np.isfinite(c).all() and np.isfinite(g).all()):
            return float("inf"), np.zeros(flat.size)
        return float(c.sum() / N), np.ravel(g) / N

    best_K = np.asarray(starts[0], dtype=np.float64).copy()
    best_c = np.full(N, np.inf)
    best_start = np.zeros(N, dtype=np.int64)
    results = []
    for j, K0 in enumerate(starts):
        res = scipy.optimize.minimize(
            fun,
            np.asarray(K0, dtype=np.float64).ravel(),
            jac=True,
            method="L-BFGS-B",
            options={"maxiter": maxiter, "ftol": 1e-15, "gtol": 1e-13, "maxcor": 30},
        )
        results.append(res)
        K = res.x.reshape(shape)
        c, _ = cost_and_grad(K)
        better = c < best_c
        best_K[better], best_c[better], best_start[better] = K[better], c[better], j
    _, g = cost_and_grad(best_K)
    info = {
        "start": best_start,
        "results": results,
        "grad_max": float(np.linalg.norm(np.reshape(g, (N, -1)), axis=1).max()),
    }
    return best_K, best_c, info


class GainCeilings:
    """Exact per-episode ratios ``E[r_i | theta_i]`` of the gain policies of one scenario.

    Attributes
    ----------
    theta : ndarray, shape (N, d)
    mse_ref : ndarray, shape (N, T)
        ``trace P[k|k]`` of the clairvoyant filter.
    mse : dict of str to ndarray, shape (N, T)
        ``E ||x - x_hat[k|k]||^2`` per policy.
    gains : dict of str to ndarray, shape (N, T, n, p)
    const_K : ndarray, shape (N, n, p)
        The ``const_oracle`` gains.
    info, info_tv : dict
        What :func:`minimize_separable` reports for ``const_oracle`` and ``tv_oracle``.
    """

    def __init__(self, theta: FloatArray, mse_ref: FloatArray) -> None:
        self.theta = theta
        self.mse_ref = mse_ref
        self.mse: dict[str, FloatArray] = {}
        self.gains: dict[str, FloatArray] = {}
        self.const_K = np.zeros((0,))
        self.info: dict[str, Any] = {}
        self.info_tv: dict[str, Any] = {}

    def ratios(self, name: str) -> FloatArray:
        """``sum_k E||x - x_hat||^2 / sum_k mse_ref[k]`` per episode, shape (N,)."""
        return np.asarray(self.mse[name].sum(axis=1) / self.mse_ref.sum(axis=1))

    def db(self, name: str) -> float:
        """``10 log10(mean_i r_i)``, the report's estimator."""
        return float(10 * np.log10(self.ratios(name).mean()))


def _steady_gain(A: FloatArray, C: FloatArray, W: FloatArray, V: FloatArray) -> FloatArray:
    """Filter-form steady-state Kalman gain ``P C^T (C P C^T + V)^-1`` of one model."""
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(A.T, C.T, W, V)
    return np.asarray(P @ C.T @ np.linalg.inv(C @ P @ C.T + V))


def gain_ceilings(
    scenario: Any, theta: ArrayLike, objective: str = "report", tv_maxiter: int = 3000
) -> GainCeilings:
    """The exact scores of the nominal-observer gain policies on episodes of ``theta``.

    Parameters
    ----------
    scenario : obsgym.uncertain.UncertainScenario
        With a white Gaussian input (:class:`obsgym.noise.GaussianInput`),
        every channel sampled every step.
    theta : array_like, shape (N, d)
        The episodes' unknowns.
    objective : {"report", "reward"}
        What ``const_oracle`` minimises per episode: ``sum_k E||e_k||^2 /
        sum_k mse_ref[k]`` (the report's score) or ``sum_k E||e_k||^2 /
        mse_ref[k]`` (the env's return).
    tv_maxiter : int
        L-BFGS-B iterations per start of ``tv_oracle`` (0: skip it).

    Returns
    -------
    GainCeilings
        Policies ``kalman``, ``kalman_ss`` (the nominal steady-state gain),
        ``const_oracle``, ``tv_greedy_oracle``, ``tv_oracle`` (a local optimum
        over gain sequences fixed in advance, from the greedy and the
        ``const_oracle`` sequences, never worse than either) and
        ``true_model_greedy``.

    Raises
    ------
    DimensionError
        If ``theta`` is not (N, d) with the prior's d.
    ValueError
        For an unknown objective, a non-Gaussian input or a sensing schedule
        that skips samples.
    """
    from obsgym.excitation import GaussianInput

    if objective not in ("report", "reward"):
        raise ValueError(f"objective must be 'report' or 'reward'; got {objective!r}")
    d = len(scenario.theta_names)
    th = np.asarray(theta, dtype=np.float64)
    if th.ndim != 2 or th.shape[1] != d or th.shape[0] == 0:
        raise DimensionError(f"theta must have shape (N, {d}) with N >= 1; got {th.shape}")
    if not isinstance(scenario.excitation, GaussianInput):
        raise ValueError(
            f"scenario.excitation must be a GaussianInput (white); got {scenario.excitation!r}"
        )
    sens = scenario.sensing
    if tuple(sens.periods) != (1,) * len(sens.periods) or sens.dropout != 0.0:
        raise ValueError(f"scenario.sensing must sample every channel every step; got {sens!r}")
    plant = scenario.plant
    N, T, n, m, p = len(th), int(scenario.horizon), plant.n, plant.m, plant.p
    true = scenario.models(th)
    nominal = LinearModels(*(np.broadcast_to(a, (1, *a.shape)) for a in _nominal_arrays(plant)))
    ones = np.ones((N, T, p), dtype=bool)
    zeros_y, zeros_u = np.zeros((N, T, p)), np.zeros((N, T, m))
    mse_ref = bank_filter(true, plant.x0_mean, plant.P0, zeros_y, zeros_u, ones).mse
    out = GainCeilings(th, mse_ref)
    u_cov = scenario.excitation.std**2 * np.eye(m)
    obs = (plant.A, plant.B, plant.C, plant.x0_mean, plant.P0, u_cov)

    def run(name: str, K: FloatArray | None, observer: Any = (plant.A, plant.B, plant.C)) -> None:
        A_obs, B_obs, C_obs = observer
        out.mse[name], out.gains[name] = observer_mse(
            true, A_obs, B_obs, C_obs, plant.x0_mean, plant.P0, u_cov, K=K, horizon=T
        )

    K_nom = bank_filter(nominal, plant.x0_mean, plant.P0, zeros_y[:1], zeros_u[:1], ones[:1]).K
    run("kalman", np.broadcast_to(K_nom, (N, T, n, p)))
    A_n, _, C_n, W_n, V_n = _nominal_arrays(plant)
    K_ss_nom = _steady_gain(A_n, C_n, W_n, V_n)
    run("kalman_ss", np.broadcast_to(K_ss_nom, (N, n, p)))
    run("tv_greedy_oracle", None)
    run("true_model_greedy", None, (true.A, true.B, true.C))
    weight = 1.0 / (mse_ref.sum(axis=1, keepdims=True) if objective == "report" else mse_ref)

    def cost_tv(K: FloatArray) -> tuple[FloatArray, FloatArray]:
        return observer_cost_grad(true, *obs, K=K, weight=weight)

    def cost_const(K: FloatArray) -> tuple[FloatArray, FloatArray]:
        c, g = cost_tv(np.broadcast_to(K[:, None], (N, T, n, p)))
        return c, g.sum(axis=1)

    K_ss_true = np.stack(
        [_steady_gain(true.A[i], true.C[i], true.Q[i], true.R[i]) for i in range(N)]
    )
    starts = [np.broadcast_to(K_ss_nom, (N, n, p)).copy(), K_ss_true]
    out.const_K, _, out.info = minimize_separable(cost_const, starts)
    run("const_oracle", out.const_K)
    if tv_maxiter:
        K_starts = [out.gains["tv_greedy_oracle"], out.gains["const_oracle"]]
        K_tv, c_tv, out.info_tv = minimize_separable(cost_tv, K_starts, maxiter=tv_maxiter)
        # never worse than its starts row by row (the sum, not each row, is what descends)
        for K0 in K_starts:
            c0, _ = cost_tv(K0)
            worse = c0 < c_tv
            K_tv[worse], c_tv[worse] = K0[worse], c0[worse]
        run("tv_oracle", K_tv)
    return out


def _nominal_arrays(plant: Any) -> tuple[FloatArray, ...]:
    """``A, B, C, W = G Q G^T, V = D R D^T`` of the nominal plant."""
    return (plant.A, plant.B, plant.C, plant.process_cov, plant.measurement_cov)


def env_ratios(
    env_id: str,
    K: FloatArray,
    seed: int,
    theta: FloatArray | None = None,
    vector: bool = False,
) -> tuple[FloatArray, float]:
    """Per-episode ``sum_k ||x - x_hat||^2 / sum_k mse_ref[k]`` of ``gym.make(env_id)``.

    Episode ``i`` is ``reset(seed=seed + i)`` played with the gains ``K[i]``
    (constant (N, n, p) or per step (N, T, n, p)) through ``gain_to_action``.

    Parameters
    ----------
    env_id : str
        A Gain id with ``residual=False``.
    K : ndarray, shape (N, n, p) or (N, T, n, p)
    seed : int
    theta : ndarray, shape (N, d), optional
        When given, each episode's ``info["theta"]`` must equal ``theta[i]``.
    vector : bool
        Play the ``N`` episodes at once in the id's native vector env
        (``gym.make_vec(..., vectorization_mode="vector_entry_point")``, whose
        sub-env ``i`` is ``reset(seed=seed + i)`` of ``gym.make``), not one by one.

    Returns
    -------
    ratios : ndarray, shape (N,)
    max_gain_error : float
        Largest ``|info["K"] - K| / max(1, |K|)``: the float32 rounding of the
        action, or clipping to the action box when large.

    Raises
    ------
    ValueError
        If the env is residual, or an episode's theta is not ``theta[i]``.
    DimensionError
        If ``K`` is not (N, n, p) or (N, T, n, p).
    RuntimeError
        If an episode diverges.
    """
    import gymnasium as gym

    import obsgym  # noqa: F401  (registers the ids)

    K = np.asarray(K, dtype=np.float64)
    N = len(K)
    env: Any = (
        gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point")
        if vector
        else gym.make(env_id)
    )
    try:
        core = env.unwrapped.core if not vector else env.core
        if core.residual:
            raise ValueError(f"env_id must be a Gain id with residual=False; got {env_id!r}")
        n, p = core.n, core.p
        if K.ndim == 3 and K.shape[1:] == (n, p):
            K = K[:, None]
        elif K.ndim != 4 or K.shape[2:] != (n, p):
            raise DimensionError(
                f"K must have shape (N, {n}, {p}) or (N, T, {n}, {p}); got {K.shape}"
            )
        encode = env.gain_to_action if vector else env.unwrapped.gain_to_action
        batches = [np.arange(N)] if vector else [np.array([i]) for i in range(N)]
        ratios = np.empty(N)
        worst = 0.0
        for rows in batches:
            _, info = env.reset(seed=seed + int(rows[0]))
            got = np.atleast_2d(info["theta"])
            if theta is not None and not np.allclose(got, theta[rows], rtol=0, atol=1e-12):
                raise ValueError(
                    f"theta must match the episodes' info['theta'] from seed {seed + rows[0]}; "
                    f"got {theta[rows][:3]}, the env {got[:3]}"
                )
            err = np.zeros(len(rows))
            ref = np.zeros(len(rows))
            k, done = 0, False
            while not done:
                Kk = K[rows, min(k, K.shape[1] - 1)]
                action = encode(Kk if vector else Kk[0])
                _, _, terminated, truncated, info = env.step(action)
                if np.any(terminated):
                    raise RuntimeError(f"episodes {rows[np.atleast_1d(terminated)]} diverged")
                applied = np.reshape(info["K"], Kk.shape)
                rel = np.abs(applied - Kk) / np.maximum(1.0, np.abs(Kk))
                worst = max(worst, float(rel.max()))
                err += info["error_sq"]
                ref += info["mse_ref"]
                k += 1
                done = bool(np.all(truncated))
            ratios[rows] = err / ref
    finally:
        env.close()
    return ratios, worst


def emulation_ratios(
    env_id: str, x_target: FloatArray, seed: int
) -> tuple[FloatArray, float, FloatArray]:
    """A data-dependent gain that steers the nominal observer onto another estimator.

    Sub-env ``i`` of the id's native vector env (``reset(seed=seed + i)``)
    plays ``K_k = (x_target[i, k] - x_hat[k|k-1]) / (y[k] - C x_hat[k|k-1])``
    (one output, ``p = 1``), clipped to the action box by ``gain_to_action``:
    whenever the gain fits the box the observer's ``x_hat[k|k]`` is
    ``x_target[i, k]`` (to the float32 rounding of the action).

    Parameters
    ----------
    env_id : str
        A Gain id with ``residual=False`` and ``p = 1``.
    x_target : ndarray, shape (N, T, n)
        The estimates to reproduce (of the episodes ``reset(seed=seed + i)``).
    seed : int

    Returns
    -------
    ratios : ndarray, shape (N,)
        Per-episode ``sum_k ||x - x_hat||^2 / sum_k mse_ref[k]``.
    clipped : float
        Share of steps whose gain left the action box.
    target_ratios : ndarray, shape (N,)
        The same score of ``x_target`` itself.

    Raises
    ------
    ValueError
        If the env is residual or has more than one output.
    DimensionError
        If ``x_target`` is not (N, T, n).
    """
    import gymnasium as gym

    import obsgym  # noqa: F401  (registers the ids)

    x_target = np.asarray(x_target, dtype=np.float64)
    N = len(x_target)
    env: Any = gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point")
    try:
        core = env.core
        if core.residual or core.p != 1:
            raise ValueError(
                f"env_id must be a Gain id with residual=False and p = 1; got {env_id!r}"
            )
        if x_target.shape != (N, core.horizon, core.n):
            raise DimensionError(
                f"x_target must have shape (N, {core.horizon}, {core.n}); got {x_target.shape}"
            )
        env.reset(seed=seed)
        bound = core.gain_unit[:, 0]
        err = np.zeros(N)
        ref = np.zeros(N)
        err_t = np.zeros(N)
        n_clipped = 0
        for k in range(core.horizon):
            step = env.observer_step()
            with np.errstate(divide="ignore", invalid="ignore"):
                K = (x_target[:, k] - step.x_prior) / step.innovation
            K = np.where(np.isfinite(K), K, 0.0)
            n_clipped += int((np.abs(K) > bound).any(axis=1).sum())
            _, _, terminated, _, info = env.step(env.gain_to_action(K[:, :, None]))
            if np.any(terminated):
                raise RuntimeError(f"{int(np.sum(terminated))} episodes diverged at step {k}")
            err += info["error_sq"]
            ref += info["mse_ref"]
            err_t += ((info["state"] - x_target[:, k]) ** 2).sum(axis=1)
    finally:
        env.close()
    return err / ref, n_clipped / (N * core.horizon), err_t / ref


def nelder_mead_check(
    scenario: Any, ce: GainCeilings, rows: int, objective: str = "report"
) -> tuple[float, FloatArray]:
    """Per-episode Nelder-Mead from several starts on the first ``rows`` episodes.

    A check that L-BFGS-B over all episodes at once found each episode's best
    constant gain, not a worse local minimum: starts are the ``const_oracle``
    gain, the nominal and the true steady-state Kalman gains and those scaled by
    0.5 and 2.

    Returns
    -------
    improvement : float
        Largest relative decrease ``1 - best_NM / const_oracle`` of an episode's
        objective (0 or a round-off negative when L-BFGS-B found the best).
    costs : ndarray, shape (rows, 2)
        The ``const_oracle`` and the best Nelder-Mead objective per episode.
    """
    plant = scenario.plant
    T = int(scenario.horizon)
    u_cov = scenario.excitation.std**2 * np.eye(plant.m)
    A_n, _, C_n, W_n, V_n = _nominal_arrays(plant)
    K_nom = _steady_gain(A_n, C_n, W_n, V_n)
    shape = (1, plant.n, plant.p)
    costs = np.empty((rows, 2))
    for i in range(rows):
        true = scenario.models(ce.theta[i : i + 1])
        ref = ce.mse_ref[i : i + 1]
        weight = 1.0 / (ref.sum() if objective == "report" else ref)

        def cost(flat: FloatArray, true: LinearModels = true, weight: Any = weight) -> float:
            mse, _ = observer_mse(
                true,
                plant.A,
                plant.B,
                plant.C,
                plant.x0_mean,
                plant.P0,
                u_cov,
                K=flat.reshape(shape),
                horizon=T,
            )
            c = float((weight * mse).sum())
            return c if np.isfinite(c) else float("inf")

        K_true = _steady_gain(true.A[0], true.C[0], true.Q[0], true.R[0])
        starts = [ce.const_K[i]] + [f * K for K in (K_nom, K_true) for f in (0.5, 1.0, 2.0)]
        best = min(
            scipy.optimize.minimize(
                cost,
                np.ravel(K0),
                method="Nelder-Mead",
                options={"xatol": 1e-10, "fatol": 1e-14, "maxiter": 4000},
            ).fun
            for K0 in starts
        )
        costs[i] = cost(np.ravel(ce.const_K[i])), best
    return float((1 - costs[:, 1] / costs[:, 0]).max()), costs


def main(argv: list[str] | None = None) -> None:
    from obsgym.reference import training_episodes
    from train.config import REPORT_SEED
    from train.evaluation.engine import uncertain_scenario, window_ratios

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env_id", nargs="?", default="obsgym/MismatchGain-v0")
    parser.add_argument("--episodes", type=int, default=1000, help="report episodes (theta)")
    parser.add_argument("--seed", type=int, default=REPORT_SEED)
    parser.add_argument("--objective", choices=("report", "reward"), default="report")
    parser.add_argument(
        "--mc-episodes", type=int, default=1000, help="env episodes of the const_oracle check"
    )
    parser.add_argument(
        "--tv-maxiter", type=int, default=3000, help="L-BFGS-B iterations of tv_oracle (0: skip)"
    )
    parser.add_argument(
        "--nm-check", type=int, default=20, help="episodes re-optimised by Nelder-Mead (check)"
    )
    parser.add_argument(
        "--no-emulate",
        dest="emulate",
        action="store_false",
        help="skip the mmae emulation by a data-dependent gain",
    )
    args = parser.parse_args(argv)
    sc = uncertain_scenario(args.env_id)
    if sc is None:
        parser.error(f"env_id must be an id with unknowns theta; got {args.env_id!r}")
    if "Gain-" not in args.env_id:
        parser.error(f"env_id must be a Gain id (the agent picks K); got {args.env_id!r}")
    if not 0 <= args.mc_episodes <= args.episodes:
        parser.error(f"--mc-episodes must be in [0, --episodes]; got {args.mc_episodes}")
    ep = training_episodes(sc, args.episodes, args.seed)
    t0 = time.perf_counter()
    ce = gain_ceilings(sc, ep.theta, args.objective, args.tv_maxiter)
    elapsed = time.perf_counter() - t0
    # the report's kalman row: the nominal filter on the sampled episodes
    plant = sc.plant
    x_nom = bank_filter(
        LinearModels(*(np.broadcast_to(a, (len(ep.x), *a.shape)) for a in _nominal_arrays(plant))),
        plant.x0_mean,
        plant.P0,
        ep.y,
        ep.u,
        ep.mask,
    ).x_post
    r_mc = window_ratios(ep.x, x_nom, ce.mse_ref)
    mc_db = 10 * np.log10(r_mc.mean())
    base = ce.db("kalman")
    print(
        f"{args.env_id}: {args.episodes} episodes seeded {args.seed} + i, objective "
        f"{args.objective}, exact second moments ({elapsed:.1f} s)\n"
    )
    print("| gain policy (nominal-model observer) | MSE dB (exact) | gap closed |")
    print("| --- | --- | --- |")
    for name in (
        "kalman",
        "kalman_ss",
        "const_oracle",
        "tv_greedy_oracle",
        "tv_oracle",
        "true_model_greedy",
    ):
        if name not in ce.mse:
            continue
        db = ce.db(name)
        print(f"| {name} | {db:+.3f} | {100 * (base - db) / base:.1f} % |")
    if args.env_id == "obsgym/MismatchGain-v0":
        print(
            f"| 70 % of the gap | {GAP_TARGET_DB:+.3f} | "
            f"{100 * (base - GAP_TARGET_DB) / base:.1f} % |"
        )
    print(f"\nkalman on the sampled episodes (the report's estimator): {mc_db:+.3f} dB")
    starts = np.bincount(ce.info["start"], minlength=2)
    print(
        f"const_oracle: won from the nominal / true steady-state start on {starts[0]} / "
        f"{starts[1]} episodes; largest per-episode gradient norm {ce.info['grad_max']:.2e}; "
        f"L-BFGS-B: {[r.message for r in ce.info['results']]}"
    )
    if ce.info_tv:
        res = ce.info_tv["results"]
        print(
            f"tv_oracle: L-BFGS-B from the greedy / const_oracle sequences: "
            f"{[(r.nit, r.message) for r in res]}; largest per-episode gradient norm "
            f"{ce.info_tv['grad_max']:.2e}"
        )
    if args.nm_check:
        M = min(args.nm_check, args.episodes)
        gain, _ = nelder_mead_check(sc, ce, M, args.objective)
        print(
            f"Nelder-Mead per episode from 7 starts on the first {M} episodes: largest relative "
            f"improvement on const_oracle's objective {gain:.1e}"
        )
    err0 = np.abs(ce.mse["true_model_greedy"] / ce.mse_ref - 1).max()
    print(f"true_model_greedy vs the clairvoyant trace P[k|k]: max relative error {err0:.1e}")
    if args.mc_episodes:
        M = args.mc_episodes
        t0 = time.perf_counter()
        r_env, worst = env_ratios(args.env_id, ce.const_K[:M], args.seed, ep.theta[:M])
        r_exact = ce.ratios("const_oracle")[:M]
        diff = r_env - r_exact
        half = 1.96 * diff.std(ddof=1) / np.sqrt(M)
        mean = r_exact.mean()
        lo, hi = (10 * np.log10((mean + diff.mean() + s) / mean) for s in (-half, half))
        print(
            f"\nMonte Carlo through {args.env_id} ({M} episodes, reset(seed={args.seed} + i), "
            f"const_oracle gain per episode, {time.perf_counter() - t0:.1f} s): "
            f"{10 * np.log10(r_env.mean()):+.3f} dB vs exact {10 * np.log10(mean):+.3f} dB on "
            f"the same episodes; MC minus exact, 95% CI [{lo:+.3f}, {hi:+.3f}] dB "
            f"({'contains' if lo <= 0 <= hi else 'EXCLUDES'} 0); largest relative gain "
            f"error of the action {worst:.1e}"
        )
    if args.emulate and sc.plant.p == 1:
        from obsgym.reference import uncertain_estimators

        t0 = time.perf_counter()
        x_mmae = uncertain_estimators(sc)["mmae"].build().filter(ep.y, ep.u, ep.mask)
        r_em, clipped, r_target = emulation_ratios(args.env_id, x_mmae, args.seed)
        print(
            f"\nmmae emulated by a data-dependent gain K_k = (x_mmae[k] - x_hat[k|k-1]) / "
            f"innovation, clipped to the action box, through the vector env ({args.episodes} "
            f"episodes, {time.perf_counter() - t0:.1f} s): {10 * np.log10(r_em.mean()):+.3f} dB "
            f"(mmae itself {10 * np.log10(r_target.mean()):+.3f} dB); {100 * clipped:.2f} % of "
            "steps clipped"
        )


if __name__ == "__main__":
    main()
