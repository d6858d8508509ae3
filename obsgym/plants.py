"""Linear plants for state estimation, and the catalogue of named presets.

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

Presets (:func:`names`, :func:`get`): ``second_order``, ``mass_spring_damper``,
``okajima_multirate``, ``gps_wheel``, ``mcv_outlier``, ``constant_velocity``,
``cartpole`` and ``random_observable``; each factory's docstring cites where its
data comes from.

Examples
--------
>>> from obsgym import plants
>>> plant = plants.get("second_order")
>>> plant.n, plant.m, plant.p
(2, 1, 1)
>>> plant.A.tolist()
[[0.0, 1.0], [-0.5, 1.2]]
>>> bool(plant.is_observable())
True
>>> plants.get("random_observable", n=4, seed=3).n
4
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from baselines._validation import (
    as_covariance,
    as_matrix,
    as_positive_float,
    as_positive_int,
    as_square,
    as_vector,
    check_no_extra_kwargs,
    describe,
)
from baselines.errors import DimensionError, UnknownNameError

__all__ = [
    "Plant",
    "cartpole",
    "constant_velocity",
    "get",
    "gps_wheel",
    "mass_spring_damper",
    "mcv_outlier",
    "names",
    "okajima_multirate",
    "random_observable",
    "register",
    "second_order",
    "zoh",
]

FloatArray = NDArray[np.float64]

#: Spectral radius below which a matrix counts as Schur (strictly stable).
SCHUR_TOL = 1e-9
#: Relative singular-value tolerance of the PBH observability test used when
#: :mod:`baselines.observability` is not available.
OBSERVABILITY_RTOL = 1e-9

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


def _readonly(arr: FloatArray) -> FloatArray:
    out = np.array(arr, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def _names(field: str, value: Any, count: int, prefix: str) -> tuple[str, ...]:
    if value is None or (isinstance(value, (tuple, list)) and len(value) == 0):
        return tuple(f"{prefix}{i + 1}" for i in range(count))
    if isinstance(value, str) or not isinstance(value, (tuple, list)):
        raise TypeError(f"{field} must be a tuple of {count} str; got {value!r}")
    if len(value) != count or not all(isinstance(v, str) for v in value):
        raise ValueError(f"{field} must be a tuple of {count} str; got {value!r}")
    return tuple(value)


def _spectral_radius(A: FloatArray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0


def _pbh_margin(A: FloatArray, C: FloatArray) -> float:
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
            set_(self, label, _readonly(value))
        set_(self, "F", None if F is None else _readonly(F))
        set_(self, "dt", dt)
        set_(self, "state_names", _names("state_names", self.state_names, n, "x"))
        set_(self, "input_names", _names("input_names", self.input_names, B.shape[1], "u"))
        set_(self, "output_names", _names("output_names", self.output_names, C.shape[0], "y"))
        process = G @ Q @ G.T
        set_(self, "_process_cov", _readonly(0.5 * (process + process.T)))
        set_(self, "_measurement_cov", _readonly(meas))
        A_cl = A if F is None else A - B @ F
        set_(self, "_A_cl", _readonly(A_cl))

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
        return _spectral_radius(self.A_cl if closed_loop else self.A)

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

        Uses :func:`baselines.observability.is_observable` (with ``tol``) when that
        module exists, else a PBH test: the smallest singular value of
        ``[lambda I - A; C]`` over the eigenvalues of ``A``, relative to
        ``max(1, ||A||, ||C||)``, must exceed ``tol`` (default 1e-9).
        """
        try:
            from baselines.observability import is_observable
        except ModuleNotFoundError as exc:
            if exc.name != "baselines.observability":
                raise
            limit = OBSERVABILITY_RTOL if tol is None else tol
            return _pbh_margin(self.A, self.C) > limit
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

    def kalman_filter(self) -> Any:
        """The time-varying Kalman filter of this plant from its initial-state prior.

        ``KalmanFilter(A, B, C, Q, measurement_cov, G=G, x0=x0_mean, P0=P0)``
        (:class:`baselines.kalman.KalmanFilter`): the covariance-matched filter
        that obsgym's references and the ``kalman`` baseline run.

        Examples
        --------
        >>> kf = get("second_order").kalman_filter()
        >>> kf.n, kf.p
        (2, 1)
        """
        from baselines.kalman import KalmanFilter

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
        import scipy.signal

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


# ---------------------------------------------------------------------------
# Catalogue
# ---------------------------------------------------------------------------


def second_order() -> Plant:
    """The discrete-time second-order example of seed 000.

    ``A = [[0, 1], [-0.5, 1.2]]``, ``B = [0; 1]``, ``C = [1, 0]`` (eigenvalues
    ``0.6 +- 0.374j``, modulus ``sqrt(0.5)``). Source: H. Okajima, "State Observer
    and State Estimation: A Comprehensive Guide" (seed 000), the Luenberger design
    example (poles {0.1, 0.2} give ``L = [0.9; 0.6]``). The paper gives no noise:
    ``G = I_2``, ``Q = 0.1 I_2``, ``R = 0.5`` are obsgym's choice. ``P0`` is the
    stationary covariance.
    """
    return Plant.from_arrays(
        [[0.0, 1.0], [-0.5, 1.2]],
        [[0.0], [1.0]],
        [[1.0, 0.0]],
        Q=0.1 * np.eye(2),
        R=[[0.5]],
        name="second_order",
        source="H. Okajima, State Observer and State Estimation: A Comprehensive Guide "
        "(seed 000), discrete-time Luenberger example; noise levels chosen by obsgym",
        description="2-state discrete-time example of the seed, position measured",
        state_names=("x1", "x2"),
    )


def mass_spring_damper(
    mass: float = 1.0, damping: float = 0.5, stiffness: float = 2.0, dt: float = 0.1
) -> Plant:
    """Mass-spring-damper, position measured, zero-order hold.

    Continuous model ``m x'' + c x' + k x = u``: ``A_c = [[0, 1], [-k/m, -c/m]]``,
    ``B_c = [0; 1/m]``, ``C = [1, 0]``; defaults ``m = 1``, ``c = 0.5``, ``k = 2``,
    ``Ts = 0.1`` (Okajima's MATLAB_state_observer examples; ``docs/baselines.md``,
    Luenberger and H-infinity). Noise of the H-infinity example: ``Bd = diag(0.1, 0.1)`` becomes
    ``G = I_2``, ``Q = diag(0.01, 0.01)``; ``D = 0.3`` becomes ``D = [[1]]``,
    ``R = [[0.09]]``. ``P0`` is the stationary covariance.

    Parameters
    ----------
    mass, damping, stiffness : float
        ``m > 0``, ``c >= 0``, ``k >= 0``.
    dt : float
        Sampling time of the zero-order hold, > 0.
    """
    m_ = as_positive_float("mass", mass)
    c_ = as_positive_float("damping", damping, allow_zero=True)
    k_ = as_positive_float("stiffness", stiffness, allow_zero=True)
    return Plant.from_continuous(
        [[0.0, 1.0], [-k_ / m_, -c_ / m_]],
        [[0.0], [1.0 / m_]],
        [[1.0, 0.0]],
        dt=dt,
        Q=np.diag([0.01, 0.01]),
        R=[[0.09]],
        D=[[1.0]],
        name="mass_spring_damper",
        source="H. Okajima, MATLAB_state_observer (Luenberger and H-infinity examples): "
        "m=1, c=0.5, k=2, ZOH Ts=0.1, Bd=diag(0.1, 0.1), D=0.3",
        description="mass-spring-damper, position measured, zero-order hold",
        state_names=("position", "velocity"),
        input_names=("force",),
        output_names=("position",),
    )


def okajima_multirate() -> Plant:
    """The 3-state plant of the multirate-observer paper.

    ``A = T^-1 A0 T`` with ``T = [[1, 1, -1], [0, 1, 1], [0, 0, 1]]``,
    ``A0 = [[0.92, 0.1, 0.2], [0, 0.90, -0.25], [0, 0, 0.95]]``; ``B = [2; 1; 1]``
    carries both the input and the process noise (``G = B``, std 0.2, ``Q = 0.04``);
    ``C = [[1, -0.5, 0], [0, 1, 1]]``, ``D = I_2``, measurement noise std 0.05
    (``R = 0.0025 I_2``). Source: H. Okajima, Y. Hosoe and T. Hagiwara, "State
    Observer Under Multi-Rate Sensing Environment and Its Design Using l2-Induced
    Norm", IEEE Access 11, 21190-21200, 2023. In the paper ``y1`` is sampled every
    2 steps and ``y2`` every 6 (``M = 6``); that schedule belongs to the scenario
    (:mod:`obsgym.scenarios`), not to the plant. Each output alone leaves (A, C)
    unobservable; both together make it observable.
    """
    T = np.array([[1.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    A0 = np.array([[0.92, 0.1, 0.2], [0.0, 0.90, -0.25], [0.0, 0.0, 0.95]])
    A = np.linalg.solve(T, A0 @ T)
    B = np.array([[2.0], [1.0], [1.0]])
    return Plant.from_arrays(
        A,
        B,
        [[1.0, -0.5, 0.0], [0.0, 1.0, 1.0]],
        Q=[[0.04]],
        R=0.0025 * np.eye(2),
        G=B,
        D=np.eye(2),
        name="okajima_multirate",
        source="H. Okajima, Y. Hosoe, T. Hagiwara, State Observer Under Multi-Rate Sensing "
        "Environment and Its Design Using l2-Induced Norm, IEEE Access 11, 21190-21200, "
        "2023 (numerical example; sensors every 2 and 6 steps)",
        description="3-state multirate example, input and process noise through B",
    )


def gps_wheel(dt: float = 0.1) -> Plant:
    """GPS + wheel-speed navigation plant (position, velocity, acceleration).

    ``A = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 0.8]]``, ``B = [0; 0; 1]``,
    ``C = [[1, 0, 0], [0, 1, 0]]`` (GPS position, wheel speed), ``G = I_3``,
    ``Q = diag(0.01, 0.1, 0.5)``, ``R = diag(1.0, 0.1)``, ``dt = 0.1``: the multirate
    Kalman example of sensor fusion (after H. Okajima's
    multirate-kalman-filter material). The scenario samples GPS every 10 steps and
    the wheel speed every step. ``A`` has a double eigenvalue at 1 (not Schur), so
    ``P0 = I_3``.

    Parameters
    ----------
    dt : float
        Sampling time, > 0.
    """
    h = as_positive_float("dt", dt)
    return Plant.from_arrays(
        [[1.0, h, h * h / 2.0], [0.0, 1.0, h], [0.0, 0.0, 0.8]],
        [[0.0], [0.0], [1.0]],
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
        Q=np.diag([0.01, 0.1, 0.5]),
        R=np.diag([1.0, 0.1]),
        dt=h,
        name="gps_wheel",
        source="GPS + wheel-speed multirate Kalman example "
        "(after H. Okajima, multirate-kalman-filter); GPS every 10 steps, wheel every step",
        description="navigation: position (GPS) and speed (wheel) of a vehicle",
        state_names=("position", "velocity", "acceleration"),
        input_names=("acceleration_command",),
        output_names=("gps_position", "wheel_speed"),
    )


def mcv_outlier() -> Plant:
    """The 3-state plant of the MCV (median of candidate vectors) paper.

    ``A = [[0.7, 0.5, -0.1], [0, 0.7, 0.1], [-0.3, 0, 0.9]]``,
    ``B = Bu = [-1.2; -0.8; 1.4]``, ``G = Bd = [0.1; 0.1; 0.2]`` with ``w`` uniform
    in [-1, 1] (``Q = 1/3``), ``C = [[1, 2, -1], [0, -5, -0.2]]``. Source:
    H. Okajima, Y. Kaneda and N. Matsunaga, "State estimation method using median
    of multiple candidates for observation signals including outliers", SICE JCMSI
    14, 2021 (code: ``main1.m`` of Hiroshi-Okajima/MATLAB_state_estimation). The
    paper's input is ``u = sin(0.01 k)`` and its outliers replace samples (sensor 1:
    +-100 every 200 steps, sensor 2: +-80 every 30 steps); those belong to the
    scenario. The estimated signal ``E = [1, 1, 1]`` is a design parameter, not a
    plant field.

    Deviation from the paper: its ``D = [0.01; 0.02]`` drives both outputs with
    one scalar noise, which makes ``D R D^T`` singular (no Kalman reference
    exists). Here ``D = diag(0.01, 0.02)`` and ``R = I_2 / 3``: two independent
    uniform[-1, 1] channels with the paper's per-channel levels.
    """
    return Plant.from_arrays(
        [[0.7, 0.5, -0.1], [0.0, 0.7, 0.1], [-0.3, 0.0, 0.9]],
        [[-1.2], [-0.8], [1.4]],
        [[1.0, 2.0, -1.0], [0.0, -5.0, -0.2]],
        Q=[[1.0 / 3.0]],
        R=np.eye(2) / 3.0,
        G=[[0.1], [0.1], [0.2]],
        D=np.diag([0.01, 0.02]),
        name="mcv_outlier",
        source="H. Okajima, Y. Kaneda, N. Matsunaga, State estimation method using median "
        "of multiple candidates for observation signals including outliers, SICE JCMSI 14, "
        "2021; D = [0.01; 0.02] split into two independent channels (obsgym deviation)",
        description="3-state outlier example; uniform noise, outliers set by the scenario",
    )


def constant_velocity(q2: float = 0.01, r2: float = 0.1) -> Plant:
    """KalmanNet's constant-velocity model (``dt = 1`` sample).

    ``A = F = [[1, 1], [0, 1]]``, ``C = H = I_2``, ``G = I_2``,
    ``Q = q2 [[1/3, 1/2], [1/2, 1]]`` (white-acceleration noise integrated over one
    sample), ``R = r2 I_2``, ``P0 = I_2``, no input (``B`` zeros, shape (2, 1)).
    Source: G. Revach, N. Shlezinger, X. Ni, A. L. Escoriza, R. J. G. van Sloun and
    Y. C. Eldar, "KalmanNet: Neural Network Aided Kalman Filtering for Partially
    Known Dynamics", IEEE Trans. Signal Processing 70, 1532-1547, 2022, and its
    reference code (constant-velocity model). ``A`` is not Schur: the state is a
    random walk.

    Parameters
    ----------
    q2 : float
        Process-noise intensity, > 0.
    r2 : float
        Measurement-noise variance, > 0.
    """
    q = as_positive_float("q2", q2)
    r = as_positive_float("r2", r2)
    return Plant.from_arrays(
        [[1.0, 1.0], [0.0, 1.0]],
        None,
        np.eye(2),
        Q=q * np.array([[1.0 / 3.0, 0.5], [0.5, 1.0]]),
        R=r * np.eye(2),
        P0=np.eye(2),
        name="constant_velocity",
        source="G. Revach et al., KalmanNet: Neural Network Aided Kalman Filtering for "
        "Partially Known Dynamics, IEEE Trans. Signal Processing 70, 2022 "
        "(constant-velocity model, q2 = 0.01, r2 = 0.1 chosen by obsgym)",
        description="constant velocity, position and velocity measured",
        state_names=("position", "velocity"),
        output_names=("position", "velocity"),
    )


#: Gymnasium CartPole-v1 physical parameters.
_CARTPOLE = {"gravity": 9.8, "masscart": 1.0, "masspole": 0.1, "length": 0.5}


def cartpole(dt: float = 0.02, force_std: float = 0.1) -> Plant:
    """Cart-pole linearised about the upright, under a fixed LQR feedback.

    State ``[cart position, cart velocity, pole angle, pole angular velocity]``,
    input the horizontal force. Parameters and equations of motion are those of
    Gymnasium's ``CartPole-v1`` (gravity 9.8, cart mass 1.0, pole mass 0.1, pole
    half-length 0.5; after Barto, Sutton and Anderson, 1983), linearised at
    ``theta = 0``: with ``M = 1.1``, ``l = 0.5``, ``den = l (4/3 - m_p / M)``::

        theta'' = (g theta - u / M) / den,   x'' = u / M - (m_p l / M) theta''

    discretised by a zero-order hold with ``dt = 0.02`` (Gymnasium itself uses an
    Euler step of the nonlinear model). The open loop is unstable (eigenvalue
    ``exp(sqrt(g / den) dt) > 1``); ``F`` is the discrete LQR gain
    (``scipy.linalg.solve_discrete_are`` with ``Q_lqr = I_4``, ``R_lqr = 1``), so the
    applied force is ``u = r - F x`` and ``A - B F`` is Schur. ``C = [[1, 0, 0, 0],
    [0, 0, 1, 0]]`` (cart position and pole angle), ``R = diag(1e-4, 1e-4)`` (1 cm,
    0.01 rad std). Process noise is a force disturbance, ``G = B``, ``Q = force_std^2``
    (default 0.1 N std, ``Q = 0.01``); (A, B) is controllable, so (A, G Q^1/2) is
    stabilisable and the stationary covariance is positive definite without an
    extra full-rank noise term. ``P0 = (0.05^2 / 3) I_4``, the covariance of
    Gymnasium's uniform(-0.05, 0.05) initial state.

    Parameters
    ----------
    dt : float
        Sampling time, > 0.
    force_std : float
        Standard deviation of the force disturbance per sample, > 0.
    """
    h = as_positive_float("dt", dt)
    sigma = as_positive_float("force_std", force_std)
    g, mc, mp, ell = (_CARTPOLE[k] for k in ("gravity", "masscart", "masspole", "length"))
    total = mc + mp
    den = ell * (4.0 / 3.0 - mp / total)
    a43 = g / den
    b4 = -1.0 / (total * den)
    a23 = -(mp * ell / total) * a43
    b2 = 1.0 / total - (mp * ell / total) * b4
    Ac = np.array(
        [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, a23, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, a43, 0.0]]
    )
    Bc = np.array([[0.0], [b2], [0.0], [b4]])
    A, B = zoh(Ac, Bc, h)
    P = scipy.linalg.solve_discrete_are(A, B, np.eye(4), np.eye(1))
    F = np.linalg.solve(np.eye(1) + B.T @ P @ B, B.T @ P @ A)
    return Plant.from_arrays(
        A,
        B,
        [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]],
        Q=[[sigma**2]],
        R=np.diag([1e-4, 1e-4]),
        G=B,
        P0=(0.05**2 / 3.0) * np.eye(4),
        F=F,
        dt=h,
        name="cartpole",
        source="Gymnasium CartPole-v1 parameters (classic_control/cartpole.py), linearised "
        "about the upright, ZOH; discrete LQR feedback (Q=I, R=1); noise chosen by obsgym",
        description="unstable cart-pole under fixed LQR state feedback u = r - F x",
        state_names=("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity"),
        input_names=("force",),
        output_names=("cart_position", "pole_angle"),
    )


def random_observable(
    n: int = 3, p: int = 1, m: int = 1, seed: int = 0, spectral_radius: float = 0.95
) -> Plant:
    """A random observable plant with a Schur ``A``, deterministic for a seed.

    ``A`` is a standard-normal matrix scaled to the given spectral radius; ``B``
    (n, m) and ``C`` (p, n) are standard normal; draws are repeated (from the same
    generator) until the PBH observability margin of (A, C) exceeds 1e-6.
    ``G = I_n``, ``Q = 0.1 I_n``, ``D = I_p``, ``R = 0.1 I_p``, ``P0`` the stationary
    covariance. For generalisation studies (obsgym's own construction).

    Parameters
    ----------
    n, p, m : int
        Numbers of states, outputs and inputs, each >= 1.
    seed : int
        Seed of ``numpy.random.default_rng``, >= 0.
    spectral_radius : float
        Spectral radius of ``A``, in (0, 1).

    Examples
    --------
    >>> plant = random_observable(n=4, p=2, seed=3)
    >>> round(plant.spectral_radius(), 12), plant.C.shape
    (0.95, (2, 4))
    """
    n_ = as_positive_int("n", n)
    p_ = as_positive_int("p", p)
    m_ = as_positive_int("m", m)
    seed_ = as_positive_int("seed", seed, minimum=0)
    rho = as_positive_float("spectral_radius", spectral_radius)
    if rho >= 1.0:
        raise ValueError(f"spectral_radius must be in (0, 1); got {spectral_radius!r}")
    rng = np.random.default_rng(seed_)
    for _ in range(1000):
        M = rng.standard_normal((n_, n_))
        B = rng.standard_normal((n_, m_))
        C = rng.standard_normal((p_, n_))
        radius = _spectral_radius(M)
        if radius < 1e-6:
            continue
        A = M * (rho / radius)
        if _pbh_margin(A, C) > 1e-6:
            break
    else:  # pragma: no cover - needs a thousand degenerate draws in a row
        raise RuntimeError(f"no observable draw found for n={n_}, p={p_}, seed={seed_}")
    return Plant.from_arrays(
        A,
        B,
        C,
        Q=0.1 * np.eye(n_),
        R=0.1 * np.eye(p_),
        name="random_observable",
        source="obsgym: random Schur plant (standard-normal entries, scaled spectral radius)",
        description=(
            f"random observable plant n={n_} p={p_} m={m_} seed={seed_} spectral_radius={rho:g}"
        ),
    )


_PRESETS: dict[str, Callable[..., Plant]] = {
    "second_order": second_order,
    "mass_spring_damper": mass_spring_damper,
    "okajima_multirate": okajima_multirate,
    "gps_wheel": gps_wheel,
    "mcv_outlier": mcv_outlier,
    "constant_velocity": constant_velocity,
    "cartpole": cartpole,
    "random_observable": random_observable,
}


def names() -> tuple[str, ...]:
    """Names of the plant presets, in catalogue order.

    Examples
    --------
    >>> names()[:3]
    ('second_order', 'mass_spring_damper', 'okajima_multirate')
    """
    return tuple(_PRESETS)


def register(name: str, factory: Callable[..., Plant], *, overwrite: bool = False) -> None:
    """Add a preset: ``factory(**params)`` must return a :class:`Plant`.

    Raises
    ------
    ValueError
        If ``name`` is taken and ``overwrite`` is False.
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty str; got {name!r}")
    if not callable(factory):
        raise TypeError(f"factory must be callable; got {describe(factory)}")
    if name in _PRESETS and not overwrite:
        raise ValueError(f"name must not be an existing preset (pass overwrite=True); got {name!r}")
    _PRESETS[name] = factory


def _lookup(name: Any) -> Callable[..., Plant]:
    if not isinstance(name, str):
        raise TypeError(f"name must be a str; got {name!r}")
    try:
        return _PRESETS[name]
    except KeyError:
        close = difflib.get_close_matches(name, _PRESETS, n=3, cutoff=0.5)
        hint = f" (closest: {', '.join(close)})" if close else ""
        raise UnknownNameError(
            f"plant must be one of the presets {', '.join(_PRESETS)}; got {name!r}{hint}"
        ) from None


def get(name: str, /, **overrides: Any) -> Plant:
    """A preset plant by name.

    Keywords that the preset's factory takes (e.g. ``n`` and ``seed`` of
    ``random_observable``, ``dt`` of ``mass_spring_damper``) go to the factory; any
    other keyword must be a :class:`Plant` field and is applied with
    :meth:`Plant.replace` (``name`` is positional-only, so ``name=`` renames the plant).

    Raises
    ------
    UnknownNameError
        For an unknown name; the message lists the closest names.
    TypeError
        For a keyword that is neither a factory parameter nor a Plant field.

    Examples
    --------
    >>> get("second_order", R=[[2.0]]).R.tolist()
    [[2.0]]
    >>> get("mass_spring_damper", dt=0.05).dt
    0.05
    """
    factory = _lookup(name)
    params = inspect.signature(factory).parameters
    factory_kwargs = {k: v for k, v in overrides.items() if k in params}
    field_names = [f.name for f in dataclasses.fields(Plant)]
    changes = {k: v for k, v in overrides.items() if k not in params}
    unknown = sorted(set(changes) - set(field_names))
    if unknown:
        accepted = ", ".join([*params, "or a Plant field"])
        raise TypeError(
            f"get({name!r}) got unexpected keyword argument(s): {', '.join(unknown)}; "
            f"accepted: {accepted}"
        )
    plant = factory(**factory_kwargs)
    return plant.replace(**changes) if changes else plant
