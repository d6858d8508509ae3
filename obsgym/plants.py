"""The linear plant every obsgym scenario is built on.

A :class:`Plant` is the discrete-time stochastic LTI system every obsgym scenario
is built on::

    x[k+1] = A x[k] + B u[k] + G w[k],     w[k] ~ (0, Q)
    y[k]   = C x[k] + D v[k],              v[k] ~ (0, R)
    x[0]   ~ (x0_mean, P0)

with ``w``, ``v`` and ``x[0]`` mutually independent. An unstable plant carries a
fixed stabilising state feedback ``F``: the applied input is ``u = r - F x`` for an
excitation ``r``, so trajectories stay bounded. The estimator is given ``r`` and
the closed-loop model (:meth:`Plant.closed_loop`), not the applied ``u``: the
feedback acts on the true state, so ``u[k]`` would hand the estimator ``F x[k]``
without noise, information no output-feedback estimator has (and with which the
Kalman reference, treating ``u`` as exogenous, would no longer be the MMSE
estimator).

The named presets (``second_order``, ``cartpole``, ...) are in
:mod:`obsgym.presets`.

Examples
--------
>>> from obsgym.plants import Plant
>>> plant = Plant.from_arrays([[0.0, 1.0], [-0.5, 1.2]], [[0.0], [1.0]], [[1.0, 0.0]], Q=0.1, R=0.5)
>>> plant.n, plant.m, plant.p
(2, 1, 1)
>>> bool(plant.is_observable())
True
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from baselines import KalmanFilter, is_observable
from baselines.arrays import readonly
from baselines.errors import DimensionError
from baselines.validation import (
    as_covariance,
    as_matrix,
    as_positive_float,
    as_square,
    as_vector,
    check_no_extra_kwargs,
    describe,
)

__all__ = [
    "Plant",
    "matrix_spectral_radius",
    "pbh_margin",
    "zoh",
]

FloatArray = NDArray[np.float64]

#: Spectral radius below which a matrix counts as Schur (strictly stable).
SCHUR_TOL = 1e-9

#: Keyword arguments of the ``from_*`` constructors that go straight to the fields.
_META_FIELDS = (
    "F",
    "name",
    "source",
    "description",
    "state_names",
    "input_names",
    "output_names",
)


def _names(field: str, value: Any, count: int, prefix: str) -> tuple[str, ...]:
    if value is None or (isinstance(value, (tuple, list)) and len(value) == 0):
        return tuple(f"{prefix}{i + 1}" for i in range(count))
    if isinstance(value, str) or not isinstance(value, (tuple, list)):
        raise TypeError(f"{field} must be a tuple of {count} str; got {value!r}")
    if len(value) != count or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{field} must be a tuple of {count} str; got {value!r}")
    return tuple(value)


def matrix_spectral_radius(A: FloatArray) -> float:
    """The largest eigenvalue modulus of ``A`` (n, n); 0 for an empty matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def pbh_margin(A: FloatArray, C: FloatArray) -> float:
    """Smallest relative singular value of ``[lambda I - A; C]`` over the eigenvalues of A.

    Zero (to rounding) iff (A, C) is unobservable (Popov-Belevitch-Hautus test).
    """
    n = A.shape[0]
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(C, 2)))
    margin = np.inf
    for lam in np.linalg.eigvals(A):
        M = np.vstack([lam * np.eye(n) - A, C.astype(complex)])
        sv = np.linalg.svd(M, compute_uv=False)
        margin = min(margin, float(sv[n - 1]) / scale)
    return float(margin)


def zoh(Ac: ArrayLike, Bc: ArrayLike, dt: float) -> tuple[FloatArray, FloatArray]:
    """Zero-order-hold discretisation of ``dx/dt = Ac x + Bc u``.

    ``A_d = expm(Ac dt)`` and ``B_d = int_0^dt expm(Ac s) ds Bc``, both read off the
    exponential of the augmented matrix ``[[Ac, Bc], [0, 0]] dt``.

    Parameters
    ----------
    Ac : array_like, shape (n, n)
    Bc : array_like, shape (n, m)
    dt : float
        Sampling time, > 0.

    Returns
    -------
    A_d : ndarray, shape (n, n)
    B_d : ndarray, shape (n, m)

    Examples
    --------
    >>> Ad, Bd = zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 0.5)
    >>> Ad.tolist(), Bd.round(6).tolist()
    ([[1.0, 0.5], [0.0, 1.0]], [[0.125], [0.5]])
    """
    Ac_ = as_square("Ac", Ac)
    n = Ac_.shape[0]
    Bc_ = as_matrix("Bc", Bc, (n, None))
    dt_ = as_positive_float("dt", dt)
    m = Bc_.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = Ac_
    aug[:n, n:] = Bc_
    E = scipy.linalg.expm(aug * dt_)
    return E[:n, :n].copy(), E[:n, n:].copy()


@dataclass(frozen=True, eq=False)
class Plant:
    """x[k+1] = A x + B u + G w,  y = C x + D v;  w ~ (0, Q), v ~ (0, R) independent.

    The initial state is ``x0 ~ (x0_mean, P0)``, independent of ``w`` and ``v``.

    Every field is validated on construction and stored as a read-only float64
    array. Use the constructors (:meth:`from_arrays`, :meth:`from_continuous`,
    :meth:`from_scipy`, :meth:`from_control`) for defaults, and :meth:`replace` to
    change fields of an existing plant.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    B : array_like, shape (n, m)
        Input matrix (known input ``u``), ``m >= 1``.
    C : array_like, shape (p, n)
        Output matrix.
    G : array_like, shape (n, q)
        Process-noise input matrix.
    Q : array_like, shape (q, q)
        Covariance of ``w``, symmetric positive semidefinite.
    D : array_like, shape (p, r)
        Measurement-noise input matrix (not a feedthrough from ``u``).
    R : array_like, shape (r, r)
        Covariance of ``v``, symmetric positive semidefinite; ``D R D^T`` must be
        positive definite (every output is noisy, as a Kalman reference needs).
    x0_mean : array_like, shape (n,)
        Mean of the initial state.
    P0 : array_like, shape (n, n)
        Covariance of the initial state, symmetric positive semidefinite.
    F : array_like, shape (m, n), optional
        Fixed state feedback, the applied input being ``u = r - F x``; ``None`` for
        an open-loop plant. Scenarios estimate the closed loop
        (:meth:`closed_loop`), with ``r`` as the known input.
    dt : float, optional
        Sampling time in seconds, ``None`` when unspecified.
    name, source, description : str
        Identifier, citation of the data and a free description.
    state_names, input_names, output_names : tuple of str
        Labels; empty tuples become ``x1..xn``, ``u1..um``, ``y1..yp``.

    Raises
    ------
    DimensionError
        On inconsistent shapes.
    ValueError
        On non-finite entries, a non-symmetric or indefinite covariance, or a
        singular measurement covariance ``D R D^T``.

    Examples
    --------
    >>> plant = Plant.from_arrays([[0.9]], None, [[1.0]], Q=0.1, R=1.0)
    >>> plant
    Plant(name='plant', n=1, m=1, p=1, q=1, r=1, dt=None, feedback=None)
    >>> round(float(plant.P0[0, 0]), 6)  # stationary variance 0.1 / (1 - 0.81)
    0.526316
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    G: FloatArray
    Q: FloatArray
    D: FloatArray
    R: FloatArray
    x0_mean: FloatArray
    P0: FloatArray
    F: FloatArray | None = None
    dt: float | None = None
    name: str = "plant"
    source: str = ""
    description: str = ""
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        A = as_square("A", self.A)
        n = A.shape[0]
        if n < 1:
            raise DimensionError(f"A must have at least one state; got shape {A.shape}")
        B = as_matrix("B", self.B, (n, None))
        C = as_matrix("C", self.C, (None, n))
        G = as_matrix("G", self.G, (n, None))
        D = as_matrix("D", self.D, (C.shape[0], None))
        for label, mat in (("B", B), ("C", C), ("G", G), ("D", D)):
            if 0 in mat.shape:
                raise DimensionError(f"{label} must not be empty; got shape {mat.shape}")
        Q = as_covariance("Q", self.Q, G.shape[1])
        R = as_covariance("R", self.R, D.shape[1])
        x0_mean = as_vector("x0_mean", self.x0_mean, n)
        P0 = as_covariance("P0", self.P0, n)
        F = None if self.F is None else as_matrix("F", self.F, (B.shape[1], n))
        dt = None if self.dt is None else as_positive_float("dt", self.dt)
        for label in ("name", "source", "description"):
            if not isinstance(getattr(self, label), str):
                raise TypeError(f"{label} must be a str; got {getattr(self, label)!r}")
        if not self.name:
            raise ValueError("name must be a non-empty str; got ''")

        meas = D @ R @ D.T
        meas = 0.5 * (meas + meas.T)
        eig = np.linalg.eigvalsh(meas)
        if eig[0] <= 1e-12 * max(1.0, float(eig[-1])):
            raise ValueError(
                "measurement covariance D R D^T must be positive definite (every output "
                "needs its own noise: check R and D); "
                f"got smallest eigenvalue {eig[0]:.3g} with D of shape {D.shape} and R of "
                f"shape {R.shape}"
            )

        for label, value in (
            ("A", A),
            ("B", B),
            ("C", C),
            ("G", G),
            ("Q", Q),
            ("D", D),
            ("R", R),
            ("x0_mean", x0_mean),
            ("P0", P0),
        ):
            set_(self, label, readonly(value))
        set_(self, "F", None if F is None else readonly(F))
        set_(self, "dt", dt)
        set_(self, "state_names", _names("state_names", self.state_names, n, "x"))
        set_(self, "input_names", _names("input_names", self.input_names, B.shape[1], "u"))
        set_(self, "output_names", _names("output_names", self.output_names, C.shape[0], "y"))
        process = G @ Q @ G.T
        set_(self, "_process_cov", readonly(0.5 * (process + process.T)))
        set_(self, "_measurement_cov", readonly(meas))
        A_cl = A if F is None else A - B @ F
        set_(self, "_A_cl", readonly(A_cl))

    # -- pickling: rebuild through __init__ so that validation and read-only flags survive
    def __reduce__(self) -> tuple[Any, ...]:
        return (self.__class__, tuple(getattr(self, f.name) for f in dataclasses.fields(self)))

    def __repr__(self) -> str:
        feedback = None if self.F is None else "u = r - F x"
        return (
            f"Plant(name={self.name!r}, n={self.n}, m={self.m}, p={self.p}, q={self.q}, "
            f"r={self.r}, dt={self.dt!r}, feedback={feedback!r})"
        )

    # -- dimensions
    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        """Number of inputs."""
        return int(self.B.shape[1])

    @property
    def p(self) -> int:
        """Number of outputs."""
        return int(self.C.shape[0])

    @property
    def q(self) -> int:
        """Dimension of the process noise ``w``."""
        return int(self.G.shape[1])

    @property
    def r(self) -> int:
        """Dimension of the measurement noise ``v``."""
        return int(self.D.shape[1])

    # -- derived matrices
    @property
    def process_cov(self) -> FloatArray:
        """``G Q G^T``, shape (n, n): covariance of the state disturbance ``G w``."""
        out: FloatArray = self._process_cov  # type: ignore[attr-defined]
        return out

    @property
    def measurement_cov(self) -> FloatArray:
        """``D R D^T``, shape (p, p), positive definite: covariance of ``D v``."""
        out: FloatArray = self._measurement_cov  # type: ignore[attr-defined]
        return out

    @property
    def A_cl(self) -> FloatArray:
        """Closed-loop state matrix ``A - B F`` (``A`` when ``F`` is None), shape (n, n)."""
        out: FloatArray = self._A_cl  # type: ignore[attr-defined]
        return out

    def spectral_radius(self, closed_loop: bool = True) -> float:
        """Largest eigenvalue modulus of ``A_cl`` (or of ``A`` with ``closed_loop=False``)."""
        return matrix_spectral_radius(self.A_cl if closed_loop else self.A)

    def stationary_cov(self) -> FloatArray | None:
        """Stationary state covariance of the closed loop driven by ``G w``.

        Solves ``X = A_cl X A_cl^T + G Q G^T`` (``scipy.linalg.solve_discrete_lyapunov``);
        the excitation ``r`` is not included.

        Returns
        -------
        ndarray, shape (n, n), or None
            ``None`` when ``A_cl`` is not Schur (spectral radius >= 1 - 1e-9).
        """
        if self.spectral_radius() >= 1.0 - SCHUR_TOL:
            return None
        X = scipy.linalg.solve_discrete_lyapunov(self.A_cl, self.process_cov)
        return np.asarray(0.5 * (X + X.T), dtype=np.float64)

    def is_observable(self, tol: float | None = None) -> bool:
        """Whether (A, C) is observable.

        :func:`baselines.observability.is_observable` of ``(A, C)`` (with ``tol``).
        """
        return bool(is_observable(self.A, self.C, tol=tol))

    def describe(self) -> str:
        """One line for tables, e.g. ``"n=2 m=1 p=1, stable"``."""
        open_loop = "stable" if self.spectral_radius(False) < 1.0 - SCHUR_TOL else "not Schur"
        if self.F is None:
            stability = open_loop
        else:
            closed = "stable" if self.spectral_radius() < 1.0 - SCHUR_TOL else "not Schur"
            stability = f"open loop {open_loop}, closed loop (F) {closed}"
        timing = "" if self.dt is None else f", dt={self.dt:g}"
        return f"n={self.n} m={self.m} p={self.p}, {stability}{timing}"

    def replace(self, **changes: Any) -> Plant:
        """A copy with some fields changed, validated again (``dataclasses.replace``).

        Default labels (``x1..xn`` etc.) are regenerated when a dimension changes.

        Raises
        ------
        TypeError
            For a keyword that is not a field of :class:`Plant`.
        """
        check_no_extra_kwargs("Plant.replace", changes, [f.name for f in dataclasses.fields(self)])
        defaults = (
            ("state_names", self.n, "x"),
            ("input_names", self.m, "u"),
            ("output_names", self.p, "y"),
        )
        for label, count, prefix in defaults:
            # Default labels follow the new dimensions; custom labels must be given again.
            if label not in changes and getattr(self, label) == _names(label, (), count, prefix):
                changes[label] = ()
        return dataclasses.replace(self, **changes)

    def kalman_filter(self) -> KalmanFilter:
        """The time-varying Kalman filter of this plant from its initial-state prior.

        ``KalmanFilter(A, B, C, Q, measurement_cov, G=G, x0=x0_mean, P0=P0)``
        (:class:`baselines.kalman_filters.KalmanFilter`): the covariance-matched filter
        that obsgym's references and the ``kalman`` baseline run.

        Examples
        --------
        >>> kf = Plant.from_arrays([[0.9]], [[1.0]], [[1.0]], Q=0.1, R=1.0).kalman_filter()
        >>> kf.n, kf.p
        (1, 1)
        """
        return KalmanFilter(
            self.A,
            self.B,
            self.C,
            self.Q,
            self.measurement_cov,
            G=self.G,
            x0=self.x0_mean,
            P0=self.P0,
        )

    def closed_loop(self) -> Plant:
        """The plant an estimator of the closed loop sees: ``A - B F`` driven by ``r``.

        Under the state feedback ``u = r - F x`` the state obeys ``x[k+1] = (A - B F)
        x[k] + B r[k] + G w[k]``. The returned plant has ``A_cl`` as its state matrix,
        the same ``B`` (its input is now the reference ``r``), the same noise model
        and initial-state prior, and no feedback. Scenarios use it for every plant
        with a feedback (:class:`obsgym.scenarios.Scenario`): the estimator is given
        ``r[k]`` and the closed-loop model, never the applied ``u[k] = r[k] - F x[k]``,
        which contains ``F x[k]`` without noise.

        Returns
        -------
        Plant
            ``self`` when ``F`` is None; otherwise the closed loop, named
            ``"<name>_closed_loop"``, its inputs named ``"<input>_reference"``.

        Examples
        --------
        >>> plant = Plant.from_arrays([[1.2]], [[1.0]], [[1.0]], Q=0.1, R=1.0, F=[[0.7]])
        >>> closed = plant.closed_loop()
        >>> closed.A.round(6).tolist(), closed.F, closed.name, closed.input_names
        ([[0.5]], None, 'plant_closed_loop', ('u1_reference',))
        """
        if self.F is None:
            return self
        gain = ", ".join(f"{v:.6g}" for v in self.F.ravel())
        return Plant(
            A=self.A_cl,
            B=self.B,
            C=self.C,
            G=self.G,
            Q=self.Q,
            D=self.D,
            R=self.R,
            x0_mean=self.x0_mean,
            P0=self.P0,
            F=None,
            dt=self.dt,
            name=f"{self.name}_closed_loop",
            source=self.source,
            description=(
                f"closed loop A - B F of {self.name} under u = r - F x (F = [{gain}]); "
                f"input: the reference r. {self.description}"
            ).strip(),
            state_names=self.state_names,
            input_names=tuple(f"{name}_reference" for name in self.input_names),
            output_names=self.output_names,
        )

    # -- constructors
    @classmethod
    def from_arrays(
        cls,
        A: ArrayLike,
        B: ArrayLike | None = None,
        C: ArrayLike | None = None,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        *,
        G: ArrayLike | None = None,
        D: ArrayLike | None = None,
        x0_mean: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        **meta: Any,
    ) -> Plant:
        """Build a plant with sensible defaults.

        Parameters
        ----------
        A : array_like, shape (n, n)
        B : array_like, shape (n, m) or (n,), optional
            A 1-D array is one input column. Default: zeros, shape (n, 1) (no input).
        C : array_like, shape (p, n) or (n,)
            Required. A 1-D array is one output row.
        Q : array_like, shape (q, q), or float
            Required. A scalar means ``Q * I_q``; a 1-D array is a diagonal.
        R : array_like, shape (r, r), or float
            Required. A scalar means ``R * I_r``; a 1-D array is a diagonal.
        G : array_like, shape (n, q) or (n,), optional
            Default ``I_n``. A 1-D array is one noise column.
        D : array_like, shape (p, r) or (p,), optional
            Default ``I_p``. A 1-D array is one noise column.
        x0_mean : array_like, shape (n,), optional
            Default zeros.
        P0 : array_like, shape (n, n), optional
            Default: the stationary covariance of the closed loop when ``A_cl`` is
            Schur, else ``I_n``.
        **meta
            ``F``, ``dt``, ``name``, ``source``, ``description``, ``state_names``,
            ``input_names``, ``output_names``.

        Raises
        ------
        TypeError
            When ``C``, ``Q`` or ``R`` is missing, or for an unknown keyword.
        """
        check_no_extra_kwargs("Plant.from_arrays", meta, (*_META_FIELDS, "dt"))
        if C is None or Q is None or R is None:
            missing = [k for k, v in (("C", C), ("Q", Q), ("R", R)) if v is None]
            raise TypeError(f"Plant.from_arrays() missing required argument(s): {missing}")
        A_ = as_square("A", A)
        n = A_.shape[0]
        B_ = np.zeros((n, 1)) if B is None else _column_or_matrix("B", B)
        C_ = _row_or_matrix("C", C)
        G_ = np.eye(n) if G is None else _column_or_matrix("G", G)
        D_ = np.eye(C_.shape[0]) if D is None else _column_or_matrix("D", D)
        Q_ = _scalar_times_identity("Q", Q, G_.shape[1])
        R_ = _scalar_times_identity("R", R, D_.shape[1])
        x0 = np.zeros(n) if x0_mean is None else as_vector("x0_mean", x0_mean, n)
        P0_ = np.eye(n) if P0 is None else as_covariance("P0", P0, n)
        plant = cls(A=A_, B=B_, C=C_, G=G_, Q=Q_, D=D_, R=R_, x0_mean=x0, P0=P0_, **meta)
        if P0 is None:
            stationary = plant.stationary_cov()
            if stationary is not None:
                plant = plant.replace(P0=stationary)
        return plant

    @classmethod
    def from_continuous(
        cls,
        Ac: ArrayLike,
        Bc: ArrayLike | None = None,
        C: ArrayLike | None = None,
        dt: float | None = None,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        *,
        G: ArrayLike | None = None,
        D: ArrayLike | None = None,
        x0_mean: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        **meta: Any,
    ) -> Plant:
        """Discretise ``dx/dt = Ac x + Bc u`` with a zero-order hold of period ``dt``.

        ``A = expm(Ac dt)``; ``B`` from the exponential of ``[[Ac, Bc], [0, 0]] dt``
        (see :func:`zoh`). The noise is **not** discretised: ``G`` and ``Q`` describe
        the discrete-time process noise ``G w[k]``, ``w[k] ~ (0, Q)``, added once per
        sample (convert a continuous noise intensity yourself, e.g. by Van Loan's
        method, before passing it). ``F`` (in ``meta``) is a discrete-time feedback.

        Parameters
        ----------
        Ac : array_like, shape (n, n)
        Bc : array_like, shape (n, m) or (n,), optional
            Default zeros, shape (n, 1).
        C : array_like, shape (p, n) or (n,)
        dt : float
            Sampling time, > 0 (stored in the plant).
        Q, R, G, D, x0_mean, P0, **meta
            As in :meth:`from_arrays`.

        Examples
        --------
        >>> plant = Plant.from_continuous([[0.0, 1.0], [-2.0, -0.5]], [0.0, 1.0], [1.0, 0.0],
        ...                               dt=0.1, Q=0.01, R=0.09)
        >>> plant.A.round(4).tolist()
        [[0.9902, 0.0972], [-0.1944, 0.9416]]
        """
        if dt is None:
            raise TypeError("Plant.from_continuous() missing required argument 'dt'")
        Ac_ = as_square("Ac", Ac)
        Bc_ = np.zeros((Ac_.shape[0], 1)) if Bc is None else _column_or_matrix("Bc", Bc)
        A_d, B_d = zoh(Ac_, Bc_, dt)
        check_no_extra_kwargs("Plant.from_continuous", meta, _META_FIELDS)
        return cls.from_arrays(
            A_d, B_d, C, Q, R, G=G, D=D, x0_mean=x0_mean, P0=P0, dt=float(dt), **meta
        )

    @classmethod
    def from_scipy(
        cls,
        sys: Any,
        Q: ArrayLike,
        R: ArrayLike,
        *,
        dt: float | None = None,
        G: ArrayLike | None = None,
        D: ArrayLike | None = None,
        x0_mean: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        **meta: Any,
    ) -> Plant:
        """Build a plant from a ``scipy.signal`` LTI system.

        Parameters
        ----------
        sys : scipy.signal.dlti or scipy.signal.lti
            A discrete system (``StateSpace`` with ``dt``, or a transfer function,
            converted with ``to_ss``), or a continuous one, discretised with a
            zero-order hold of period ``dt``. Its feedthrough ``sys.D`` must be zero.
        Q, R : array_like
            Noise covariances, as in :meth:`from_arrays`.
        dt : float, optional
            Required for a continuous system; for a discrete one it must agree with
            ``sys.dt`` when both are given.
        G, D, x0_mean, P0, **meta
            As in :meth:`from_arrays` (``D`` is the measurement-noise matrix, not
            ``sys.D``).

        Examples
        --------
        >>> import scipy.signal
        >>> sys = scipy.signal.StateSpace([[0.9]], [[1.0]], [[1.0]], [[0.0]], dt=0.5)
        >>> Plant.from_scipy(sys, Q=0.1, R=1.0).dt
        0.5
        """
        import scipy.signal  # on first use: it is the slowest scipy module to import

        if isinstance(sys, (scipy.signal.lti, scipy.signal.dlti)):
            ss = sys.to_ss()
        else:
            raise TypeError(
                f"sys must be a scipy.signal.lti or scipy.signal.dlti system; got {describe(sys)}"
            )
        continuous = isinstance(sys, scipy.signal.lti)
        sys_dt = None if continuous else ss.dt
        return _from_state_space(
            cls,
            "Plant.from_scipy",
            ss.A,
            ss.B,
            ss.C,
            ss.D,
            continuous,
            sys_dt,
            dt,
            Q,
            R,
            G,
            D,
            x0_mean,
            P0,
            meta,
        )

    @classmethod
    def from_control(
        cls,
        sys: Any,
        Q: ArrayLike,
        R: ArrayLike,
        *,
        dt: float | None = None,
        G: ArrayLike | None = None,
        D: ArrayLike | None = None,
        x0_mean: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        **meta: Any,
    ) -> Plant:
        """Build a plant from a python-control system.

        Parameters
        ----------
        sys : control.StateSpace or control.TransferFunction
            ``sys.dt == 0``: continuous, discretised with a zero-order hold of period
            ``dt``; ``sys.dt`` a positive number or ``True``: discrete. A transfer
            function is converted with ``control.ss``. The feedthrough ``sys.D`` must
            be zero.
        Q, R : array_like
            Noise covariances, as in :meth:`from_arrays`.
        dt : float, optional
            Required for a continuous system; for a discrete one it must agree with
            a numeric ``sys.dt`` when both are given.
        G, D, x0_mean, P0, **meta
            As in :meth:`from_arrays` (``D`` is the measurement-noise matrix, not
            ``sys.D``).
        """
        try:
            import control
        except ImportError as exc:  # control is an optional (test) dependency
            raise ImportError("Plant.from_control needs the 'control' package") from exc
        if not isinstance(sys, control.LTI):
            raise TypeError(f"sys must be a control.StateSpace system; got {describe(sys)}")
        ss = sys if isinstance(sys, control.StateSpace) else control.ss(sys)
        if ss.dt is None:
            raise ValueError(
                "sys.dt must be 0 (continuous), True or a sampling time > 0 (discrete); "
                "got None (unspecified timebase)"
            )
        continuous = ss.dt is not True and float(ss.dt) == 0.0
        sys_dt = None if continuous else ss.dt
        return _from_state_space(
            cls,
            "Plant.from_control",
            ss.A,
            ss.B,
            ss.C,
            ss.D,
            continuous,
            sys_dt,
            dt,
            Q,
            R,
            G,
            D,
            x0_mean,
            P0,
            meta,
        )


def _column_or_matrix(name: str, value: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return as_matrix(name, value)  # reports the error in the house format
    if arr.ndim == 1:
        return as_matrix(name, arr.reshape(-1, 1))
    return as_matrix(name, value)


def _row_or_matrix(name: str, value: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return as_matrix(name, value)  # reports the error in the house format
    if arr.ndim == 1:
        return as_matrix(name, arr.reshape(1, -1))
    return as_matrix(name, value)


def _scalar_times_identity(name: str, value: ArrayLike, size: int) -> FloatArray:
    if np.ndim(value) == 0 and size > 1:
        scalar = as_covariance(name, value)  # validates the sign and finiteness
        return float(scalar[0, 0]) * np.eye(size)
    return as_covariance(name, value, size)


def _from_state_space(
    cls: type[Plant],
    func: str,
    A: Any,
    B: Any,
    C: Any,
    Dsys: Any,
    continuous: bool,
    sys_dt: Any,
    dt: float | None,
    Q: ArrayLike,
    R: ArrayLike,
    G: ArrayLike | None,
    D: ArrayLike | None,
    x0_mean: ArrayLike | None,
    P0: ArrayLike | None,
    meta: dict[str, Any],
) -> Plant:
    check_no_extra_kwargs(func, meta, _META_FIELDS)
    feedthrough = np.asarray(Dsys, dtype=np.float64)
    if feedthrough.size and np.max(np.abs(feedthrough)) > 0.0:
        raise ValueError(
            "sys.D (direct feedthrough u -> y) must be zero, since a Plant has none; "
            f"got max |sys.D| = {np.max(np.abs(feedthrough)):.3g}"
        )
    A_ = np.asarray(A, dtype=np.float64)
    B_ = np.asarray(B, dtype=np.float64)
    if B_.size == 0:
        B_ = np.zeros((A_.shape[0], 1))
    if continuous:
        if dt is None:
            raise ValueError("dt must be given to discretise a continuous system; got None")
        return cls.from_continuous(A_, B_, C, dt, Q, R, G=G, D=D, x0_mean=x0_mean, P0=P0, **meta)
    numeric_dt = None if sys_dt is True or sys_dt is None else float(sys_dt)
    if dt is not None and numeric_dt is not None and not np.isclose(float(dt), numeric_dt):
        raise ValueError(f"dt must agree with sys.dt = {numeric_dt!r}; got {dt!r}")
    use_dt = numeric_dt if numeric_dt is not None else dt
    return cls.from_arrays(A_, B_, C, Q, R, G=G, D=D, x0_mean=x0_mean, P0=P0, dt=use_dt, **meta)
