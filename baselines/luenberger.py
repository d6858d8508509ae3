"""Luenberger observers by pole placement, and the shared fixed-gain runner.

Design: :func:`luenberger_gain` places the
eigenvalues of ``A - L C`` by duality, ``L = place(A^T, C^T, poles)^T``, and
returns the **predictor-form** gain ``L`` of

    x_hat[k+1|k] = A x_hat[k|k-1] + B u[k] + L (y[k] - C x_hat[k|k-1]).

Runner. Every runner of :mod:`baselines` returns ``x_hat[k|k]``. The predictor
above is realised exactly as a measurement update followed by a time update,

    x_hat[k|k]   = x_hat[k|k-1] + K (y[k] - C x_hat[k|k-1]),
    x_hat[k+1|k] = A x_hat[k|k] + B u[k],

with the **filter-form** gain ``K`` solving ``A K = L`` (least squares): then the
sequence ``x_hat[k+1|k]`` is the one of the predictor, and ``x_hat[k|k]`` is its
consistent measurement update. When ``A`` is singular and ``L`` is not in
``range(A)`` no such ``K`` exists and :func:`predictor_to_filter_gain` raises;
give ``K`` directly instead. When ``A`` is singular and ``L`` is in ``range(A)``,
``K`` is not unique: the minimum-norm one is used (the predictions are the same
for every choice). :class:`GainObserver` is the runner for any constant or
periodic filter-form gain (Luenberger, steady-state and periodic Kalman, the
multirate observer); an unsampled channel contributes no correction (its column
of ``K`` is zeroed for that step).
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError
from baselines.observability import observability_matrix, require_observable
from baselines.protocol import Runner
from baselines.validation import (
    as_choice,
    as_covariance,
    as_finite_array,
    as_matrix,
    as_sample,
    as_square,
    as_vector,
)

__all__ = [
    "GainObserver",
    "LuenbergerObserver",
    "filter_gain_or_none",
    "luenberger_gain",
    "predictor_to_filter_gain",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Relative tolerance of the conjugate-pair matching of the requested poles.
POLE_CONJ_RTOL = 1e-9
#: Relative residual above which ``A K = L`` is declared unsolvable.
RANGE_RTOL = 1e-9
#: Relative mismatch of the characteristic polynomial that triggers a warning.
PLACEMENT_RTOL = 1e-6


def _format_pole(z: complex) -> str:
    z = complex(z)
    return f"{z.real:.6g}" if z.imag == 0 else f"{z.real:.6g}{z.imag:+.6g}j"


def _as_poles(poles: ArrayLike, n: int) -> NDArray[np.complex128]:
    """Validate ``n`` poles closed under conjugation; return them exactly conjugate-paired."""
    try:
        arr = np.array(poles, dtype=np.complex128).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"poles must be a 1-D array of numbers; got {poles!r}") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"poles must be finite; got {arr.tolist()!r}")
    if arr.size != n:
        raise DimensionError(
            f"poles must have length n = {n} (one per state); got {arr.size} pole(s)"
        )
    out: list[complex] = []
    rest = [complex(z) for z in arr]
    while rest:
        z = rest.pop(0)
        tol = POLE_CONJ_RTOL * max(1.0, abs(z))
        if abs(z.imag) <= tol:
            out.append(complex(z.real, 0.0))
            continue
        dist = [abs(w - z.conjugate()) for w in rest]
        j = int(np.argmin(dist)) if dist else -1
        if j < 0 or dist[j] > tol:
            raise ValueError(
                "poles must be closed under complex conjugation; "
                f"got {_format_pole(z)} without its conjugate"
            )
        rest.pop(j)
        pair = complex(z.real, abs(z.imag))
        out.extend([pair, pair.conjugate()])
    return np.array(out, dtype=np.complex128)


def _ackermann(A: FloatArray, c: FloatArray, poles: NDArray[np.complex128]) -> FloatArray:
    """Single-output Ackermann formula ``L = phi(A) O^-1 e_n`` (``c`` of shape (1, n))."""
    n = A.shape[0]
    coeffs = np.real(np.poly(poles))
    phi = coeffs[0] * np.eye(n)
    for a in coeffs[1:]:
        phi = phi @ A + a * np.eye(n)
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    z = np.linalg.solve(observability_matrix(A, c), e_n)
    return (phi @ z).reshape(n, 1)


def luenberger_gain(A: ArrayLike, C: ArrayLike, poles: ArrayLike) -> FloatArray:
    """Predictor-form observer gain placing the eigenvalues of ``A - L C``.

    Works for discrete- and continuous-time ``A`` alike (no stability is
    assumed). Single output (or ``rank C = 1``): Ackermann's formula, unique,
    repeated poles and deadbeat (all poles 0) allowed. Several independent
    outputs: :func:`scipy.signal.place_poles` on ``(A^T, C^T)``, which needs
    each pole to repeat at most ``rank C`` times. Redundant outputs
    (``rank C < p``) are compressed to ``rank C`` orthonormal combinations first.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    C : array_like, shape (p, n)
        Output matrix.
    poles : array_like, shape (n,)
        Desired eigenvalues of ``A - L C``; complex poles must come in
        conjugate pairs.

    Returns
    -------
    L : ndarray, shape (n, p)
        Predictor-form gain (see the module docstring for the filter form).

    Raises
    ------
    NotObservableError
        ``(A, C)`` is not observable (the message names the modes).
    DimensionError
        Wrong shapes, or not exactly ``n`` poles.
    ValueError
        Poles not closed under conjugation, or a pole repeated more than
        ``rank C`` times with several independent outputs.

    Warns
    -----
    RuntimeWarning
        If the achieved characteristic polynomial misses the requested one by
        more than ``PLACEMENT_RTOL`` (ill-conditioned placement).

    Examples
    --------
    >>> A = [[0.0, 1.0], [-0.5, 1.2]]
    >>> L = luenberger_gain(A, [[1.0, 0.0]], [0.1, 0.2])
    >>> L.round(10)
    array([[0.9],
           [0.6]])
    >>> luenberger_gain(A, [[1.0, 0.0]], [0.0, 0.0]).round(10)  # deadbeat
    array([[1.2 ],
           [0.94]])
    """
    A_arr = as_square("A", A)
    n = A_arr.shape[0]
    C_arr = as_matrix("C", C, (None, n))
    p = C_arr.shape[0]
    poles_arr = _as_poles(poles, n)
    require_observable(A_arr, C_arr, "for pole placement")

    U, sigma, _ = np.linalg.svd(C_arr)
    rank = int(np.sum(sigma > max(C_arr.shape) * np.finfo(np.float64).eps * sigma[0]))
    if rank == p:
        T = np.eye(p)
    else:
        T = U[:, :rank].T  # (rank, p): orthonormal combinations spanning the row space of C
    C_red = T @ C_arr
    if rank == 1:
        L_red = _ackermann(A_arr, C_red, poles_arr)
    else:
        values, counts = np.unique(poles_arr, return_counts=True)
        worst = int(np.argmax(counts))
        if counts[worst] > rank:
            raise ValueError(
                f"poles must repeat at most rank(C) = {rank} times for multi-output placement; "
                f"got pole {_format_pole(values[worst])} repeated {counts[worst]} times "
                f"(use distinct poles, or a single-output design)"
            )
        import scipy.signal  # on first use: it is the slowest scipy module to import

        result = scipy.signal.place_poles(A_arr.T, C_red.T, poles_arr)
        L_red = np.asarray(result.gain_matrix, dtype=np.float64).T
    L = L_red @ T

    want = np.real(np.poly(poles_arr))
    got = np.real(np.poly(A_arr - L @ C_arr))
    miss = float(np.max(np.abs(got - want)) / max(1.0, float(np.max(np.abs(want)))))
    if miss > PLACEMENT_RTOL:
        warnings.warn(
            f"pole placement is ill-conditioned: the characteristic polynomial of A - L C "
            f"misses the requested one by {miss:.3g} (relative); poles of A - L C are "
            f"{np.linalg.eigvals(A_arr - L @ C_arr)}",
            RuntimeWarning,
            stacklevel=2,
        )
    return L


def _as_gains(name: str, value: ArrayLike, n: int, p: int) -> FloatArray:
    """Validate a gain ``(n, p)`` or a periodic sequence ``(M, n, p)``; return ``(M, n, p)``."""
    arr = as_finite_array(name, value)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1, 1)
    elif arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (n, p) or arr.shape[0] < 1:
        raise DimensionError(
            f"{name} must have shape ({n}, {p}) or (M, {n}, {p}); got shape {np.shape(value)}"
        )
    return arr


def predictor_to_filter_gain(A: ArrayLike, L: ArrayLike) -> FloatArray:
    """Filter-form gain ``K`` with ``A K = L`` (least squares, minimum norm).

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    L : array_like, shape (n, p) or (M, n, p)
        Predictor-form gain, or a periodic sequence of them.

    Returns
    -------
    K : ndarray, same shape as ``L``

    Raises
    ------
    ValueError
        If ``A`` is singular and ``L`` is not in ``range(A)``: the predictor
        then cannot be written in filter form (pass ``K`` to the runner instead).

    Examples
    --------
    >>> predictor_to_filter_gain([[2.0, 0.0], [0.0, 4.0]], [[1.0], [1.0]])
    array([[0.5 ],
           [0.25]])
    """
    A_arr = as_square("A", A)
    n = A_arr.shape[0]
    L_arr = as_finite_array("L", L)
    if L_arr.ndim not in (2, 3) or L_arr.shape[-2] != n:
        raise DimensionError(f"L must have shape ({n}, p) or (M, {n}, p); got shape {L_arr.shape}")
    flat = np.moveaxis(L_arr.reshape(-1, n, L_arr.shape[-1]), 0, 1).reshape(n, -1)
    K_flat = np.linalg.lstsq(A_arr, flat, rcond=None)[0]
    residual = float(np.max(np.abs(A_arr @ K_flat - flat))) if flat.size else 0.0
    scale = max(
        float(np.max(np.abs(flat))) if flat.size else 0.0,
        float(np.linalg.norm(A_arr, 2)) * (float(np.max(np.abs(K_flat))) if K_flat.size else 0.0),
        float(np.finfo(np.float64).tiny),
    )
    if residual > RANGE_RTOL * scale:
        raise ValueError(
            "L must lie in range(A) so that the predictor can be written in filter form "
            f"(A K = L); got residual max|A K - L| = {residual:.3g} with A singular "
            f"(rank {np.linalg.matrix_rank(A_arr)} < {n}); pass the filter gain K= instead"
        )
    K = np.moveaxis(K_flat.reshape(n, -1, L_arr.shape[-1]), 1, 0)
    return np.asarray(K.reshape(L_arr.shape), dtype=np.float64)


def filter_gain_or_none(A: ArrayLike, L: ArrayLike) -> FloatArray | None:
    """``K`` with ``A K = L`` (:func:`predictor_to_filter_gain`), or None when none exists.

    Parameters
    ----------
    A : array_like, shape (n, n)
    L : array_like, shape (n, p) or (M, n, p)
        Predictor-form gain(s).
    """
    try:
        return predictor_to_filter_gain(A, L)
    except ValueError:
        return None


class GainObserver(Runner):
    """Observer with a constant or periodic filter-form gain.

    At step ``k`` with phase ``j = (phase + k) mod M``:

        x_hat[k|k]   = x_hat[k|k-1] + K_j S_k (y[k] - C x_hat[k|k-1]),
        x_hat[k+1|k] = A x_hat[k|k] + B u[k],

    with ``S_k = diag(mask[k])``: an unsampled channel contributes no correction.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    K : array_like, shape (n, p) or (M, n, p)
        Filter-form gain, or an ``M``-periodic sequence of them.
    x0 : array_like, shape (n,), optional
        Initial prediction ``x_hat[0|-1]`` (zeros by default).
    phase : int
        Phase ``j`` of step 0 in the gain sequence (default 0).
    form : {"filter", "predictor"}
        Form in which the gain was designed (reported by :attr:`form`; the
        runner always applies ``K`` as above).
    Q, R, G, P0 : array_like, optional
        The nominal noise model, as in :class:`~baselines.kalman_filters.KalmanFilter`:
        process noise ``G w``, ``w ~ N(0, Q)`` (``G`` identity by default),
        measurement noise ``v ~ N(0, R)`` and ``x[0] - x0 ~ N(0, P0)`` (``P0``
        identity by default). Given ``Q`` and ``R``, ``filter(..., return_cov=True)``
        reports the exact error covariance of the recursion (below); without them
        the runner has no covariance.

    Attributes
    ----------
    gains : ndarray, shape (M, n, p)
        Filter-form gains ``K_j``.
    predictor_gains : ndarray, shape (M, n, p)
        Equivalent predictor-form gains ``L_j = A K_j``.
    n, m, p, period : int
    form : str
    x_prior : ndarray, shape (n,)
        Current ``x_hat[k|k-1]``.
    has_covariance : bool
        Whether the noise model was given.
    W, R, P0 : ndarray or None
        ``G Q G^T`` (n, n), ``R`` (p, p) and ``P0`` (n, n) of the noise model.

    Notes
    -----
    Error covariance. Under the noise model the errors ``e[k|k-1] = x[k] -
    x_hat[k|k-1]`` and ``e[k|k] = x[k] - x_hat[k|k]`` obey, with the masked gain
    ``K_k = K_j S_k``,
    ``e[k|k] = (I - K_k C) e[k|k-1] - K_k v[k]`` and
    ``e[k+1|k] = A e[k|k] + G w[k]``, so their covariances follow the discrete
    Lyapunov-type recursion (the Joseph form, valid for any gain)::

        P[0|-1]  = P0
        P[k|k]   = (I - K_k C) P[k|k-1] (I - K_k C)^T + K_k R K_k^T
        P[k+1|k] = A P[k|k] A^T + G Q G^T

    exact at every step of a finite episode (time-varying through the phase of a
    periodic gain and through the masks), not only in steady state.

    Examples
    --------
    >>> obs = GainObserver([[1.0]], [[1.0]], [[1.0]], [[0.5]], x0=[0.0])
    >>> obs.step([2.0], [1.0])
    array([1.])
    >>> obs.step([0.0], mask=[False])  # prediction 1 + 1, no correction
    array([2.])
    """

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        K: ArrayLike,
        x0: ArrayLike | None = None,
        *,
        phase: int = 0,
        form: str = "filter",
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        G: ArrayLike | None = None,
        P0: ArrayLike | None = None,
    ) -> None:
        self.A = as_square("A", A)
        self.n = self.A.shape[0]
        self.B = as_matrix("B", B, (self.n, None))
        self.m = self.B.shape[1]
        self.C = as_matrix("C", C, (None, self.n))
        self.p = self.C.shape[0]
        self.gains = _as_gains("K", K, self.n, self.p)
        self.predictor_gains = np.einsum("ij,kjl->kil", self.A, self.gains)
        self.period = self.gains.shape[0]
        if isinstance(phase, bool) or not isinstance(phase, (int, np.integer)):
            raise TypeError(f"phase must be an integer; got {phase!r}")
        self.phase = int(phase) % self.period
        self.form = as_choice("form", form, ("filter", "predictor"))
        self.x0 = np.zeros(self.n) if x0 is None else as_vector("x0", x0, self.n)
        for arr in (self.A, self.B, self.C, self.gains, self.predictor_gains, self.x0):
            arr.setflags(write=False)
        self.W, self.R, self.P0 = _gain_noise_model(self.A, self.C, Q, R, G, P0)
        self.has_covariance = self.W is not None
        if not self.has_covariance:
            self.no_covariance_reason = "built without a noise model: pass Q and R"
        self.reset()

    @classmethod
    def from_predictor(
        cls,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        L: ArrayLike,
        x0: ArrayLike | None = None,
        *,
        phase: int = 0,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        G: ArrayLike | None = None,
        P0: ArrayLike | None = None,
    ) -> GainObserver:
        """Runner for a predictor-form gain ``L`` (or ``(M, n, p)`` sequence) via ``A K = L``.

        ``Q``, ``R``, ``G`` and ``P0`` are the optional noise model (as in the
        constructor). Raises ``ValueError`` when ``L`` is not in ``range(A)`` (see
        :func:`predictor_to_filter_gain`).
        """
        return cls(
            A,
            B,
            C,
            predictor_to_filter_gain(A, L),
            x0,
            phase=phase,
            form="predictor",
            Q=Q,
            R=R,
            G=G,
            P0=P0,
        )

    def reset(self) -> None:
        """Return to ``x_hat[0|-1] = x0`` and step 0."""
        self.x_prior = self.x0.copy()
        self.k = 0

    def gain(self, k: int) -> FloatArray:
        """Filter-form gain ``K_j``, shape (n, p), used at step ``k`` (before masking)."""
        return self.gains[(self.phase + k) % self.period]

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> FloatArray:
        """Process ``y[k]`` (and store ``u[k]``); return ``x_hat[k|k]``, shape (n,)."""
        y_arr, u_arr, mask_arr = as_sample(y, u, mask, self.p, self.m)
        innovation = (y_arr - self.C @ self.x_prior) * mask_arr
        x_post = self.x_prior + self.gain(self.k) @ innovation
        self.x_prior = self.A @ x_post + self.B @ u_arr
        self.k += 1
        return x_post

    def _filter_batch(self, ys: FloatArray, us: FloatArray, masks: BoolArray) -> FloatArray:
        """The gain recursion from ``x0``, vectorised over the batch."""
        N, T, _ = ys.shape
        out = np.empty((N, T, self.n))
        x = np.broadcast_to(self.x0, (N, self.n)).copy()
        for t in range(T):
            innovation = (ys[:, t] - x @ self.C.T) * masks[:, t]
            x = x + innovation @ self.gain(t).T
            out[:, t] = x
            x = x @ self.A.T + us[:, t] @ self.B.T
        return out

    def _filter_batch_cov(
        self, ys: FloatArray, us: FloatArray, masks: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """``x_hat[k|k]`` and the exact ``P[k|k]`` of the gain recursion (class Notes)."""
        x_hats = self._filter_batch(ys, us, masks)
        N, T, _ = masks.shape
        if bool(np.all(masks == masks[:1])):
            # The covariance depends on the masks only: one recursion for a shared schedule.
            P = np.broadcast_to(self._covariances(masks[:1]), (N, T, self.n, self.n))
        else:
            P = self._covariances(masks)
        return x_hats, P

    def _covariances(self, masks: BoolArray) -> FloatArray:
        """``P[k|k]``, (N, T, n, n), of the recursion from ``P0`` for masks (N, T, p)."""
        assert self.W is not None and self.R is not None and self.P0 is not None
        N, T, _ = masks.shape
        out = np.empty((N, T, self.n, self.n))
        P = np.broadcast_to(self.P0, (N, self.n, self.n))
        eye = np.eye(self.n)
        for t in range(T):
            K = self.gain(t) * masks[:, t, None, :]  # (N, n, p), unsampled columns zero
            F = eye - K @ self.C
            P_post = F @ P @ np.swapaxes(F, 1, 2) + K @ self.R @ np.swapaxes(K, 1, 2)
            P_post = 0.5 * (P_post + np.swapaxes(P_post, 1, 2))
            out[:, t] = P_post
            P = self.A @ P_post @ self.A.T + self.W
            P = 0.5 * (P + np.swapaxes(P, 1, 2))
        return out


def _gain_noise_model(
    A: FloatArray,
    C: FloatArray,
    Q: ArrayLike | None,
    R: ArrayLike | None,
    G: ArrayLike | None,
    P0: ArrayLike | None,
) -> tuple[FloatArray | None, FloatArray | None, FloatArray | None]:
    """``(G Q G^T, R, P0)`` of a fixed-gain observer's noise model, or Nones without one."""
    if Q is None and R is None:
        if G is not None or P0 is not None:
            raise ValueError(
                "Q and R must be given with G or P0 (the noise model of the covariance); "
                "got neither"
            )
        return None, None, None
    if Q is None or R is None:
        raise ValueError(
            "Q and R must be given together (the noise model of the covariance); "
            f"got only {'Q' if R is None else 'R'}"
        )
    n, p = A.shape[0], C.shape[0]
    G_arr = np.eye(n) if G is None else as_matrix("G", G, (n, None))
    Q_arr = as_covariance("Q", Q, G_arr.shape[1])
    W = G_arr @ Q_arr @ G_arr.T
    W = 0.5 * (W + W.T)
    R_arr = as_covariance("R", R, p)
    P0_arr = np.eye(n) if P0 is None else as_covariance("P0", P0, n)
    for arr in (W, R_arr, P0_arr):
        arr.setflags(write=False)
    return W, R_arr, P0_arr


class LuenbergerObserver(GainObserver):
    """Luenberger observer: a predictor-form gain run as a filter (returns ``x_hat[k|k]``).

    Give exactly one of ``L`` (predictor form, e.g. from :func:`luenberger_gain`;
    ``K`` is then solved from ``A K = L``) or ``K`` (filter form; ``L = A K``).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n)
    L : array_like, shape (n, p), optional
        Predictor-form gain.
    x0 : array_like, shape (n,), optional
        Initial prediction ``x_hat[0|-1]`` (zeros by default).
    K : array_like, shape (n, p), optional
        Filter-form gain, alternative to ``L`` (needed when ``A`` is singular
        and the desired ``L`` is not in ``range(A)``).
    Q, R, G, P0 : array_like, optional
        The nominal noise model of the error covariance (see :class:`GainObserver`).

    Attributes
    ----------
    L, K : ndarray, shape (n, p)
        Predictor-form and filter-form gains (``A K = L``).

    Raises
    ------
    ValueError
        Neither or both of ``L`` and ``K``; or ``L`` not in ``range(A)``.

    Examples
    --------
    >>> import numpy as np
    >>> A, B, C = [[0.0, 1.0], [-0.5, 1.2]], [[0.0], [1.0]], [[1.0, 0.0]]
    >>> obs = LuenbergerObserver(A, B, C, luenberger_gain(A, C, [0.0, 0.0]))
    >>> obs.form
    'predictor'
    """

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        L: ArrayLike | None = None,
        x0: ArrayLike | None = None,
        *,
        K: ArrayLike | None = None,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        G: ArrayLike | None = None,
        P0: ArrayLike | None = None,
    ) -> None:
        if (L is None) == (K is None):
            raise ValueError(
                "exactly one of L (predictor form) and K (filter form) must be given; "
                f"got {'neither' if L is None else 'both'}"
            )
        A_arr = as_square("A", A)
        n = A_arr.shape[0]
        p = as_matrix("C", C, (None, n)).shape[0]
        if L is not None:
            K_arr = predictor_to_filter_gain(A_arr, as_matrix("L", L, (n, p)))
        else:
            assert K is not None
            K_arr = as_matrix("K", K, (n, p))
        super().__init__(A_arr, B, C, K_arr, x0, form="predictor", Q=Q, R=R, G=G, P0=P0)
        self.K = self.gains[0]
        self.L = self.predictor_gains[0]
