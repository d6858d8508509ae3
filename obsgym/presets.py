"""The named catalogue: plant presets, scenario presets, and the one name lookup.

Everything obsgym names (``plant="cartpole"``, ``scenario="multirate"``, the
registered ids' scenarios) is built here from the classes of
:mod:`obsgym.plants`, :mod:`obsgym.scenarios` and :mod:`obsgym.uncertain`.
Each factory's docstring cites where its data comes from.

Plants (:func:`plant`, :func:`plant_names`, :func:`register_plant`):
``second_order``, ``mass_spring_damper``, ``okajima_multirate``, ``gps_wheel``,
``mcv_outlier``, ``constant_velocity``, ``cartpole`` and ``random_observable``.

Scenarios (:func:`scenario`, :func:`scenario_names`):

===========================  ======================  ===============  ===========================
name                         plant                   sensing          noise / outliers / unknowns
===========================  ======================  ===============  ===========================
``lti``                      ``second_order``        every step       Gaussian
``multirate``                ``okajima_multirate``   y1 /2, y2 /6     Gaussian
``outlier``                  ``mcv_outlier``         every step       uniform; scheduled + random
``robust``                   ``mass_spring_damper``  every step       uniform, sinusoid, steps
``gps_wheel``                ``gps_wheel``           GPS /10, wheel   Gaussian
``constant_velocity``        ``constant_velocity``   every step       Gaussian
``cartpole``                 ``cartpole``            every step       Gaussian; LQR loop, input r
``mismatch``                 ``mass_spring_damper``  every step       unknown k, c
``gps_wheel_mismatch``       ``gps_wheel``           GPS /10, wheel   unknown wheel scale
``noise_shift``              ``second_order``        every step       unknown Q, R factors
``random_plant_observable``  a random plant          every step       the whole plant
``canonical``                ``canonical_plant``     every step       Gaussian (rotation 0)
``canonical_rotated``        ``canonical_plant``     every step       H rotated by 10 degrees
===========================  ======================  ===============  ===========================

The last six are :class:`~obsgym.uncertain.UncertainScenario` presets, whose
episodes draw unknowns ``theta``.

Examples
--------
>>> import numpy as np
>>> from obsgym import presets
>>> p = presets.plant("second_order")
>>> p.n, p.m, p.p
(2, 1, 1)
>>> presets.plant("random_observable", n=4, seed=3).n
4
>>> sc = presets.scenario("multirate")
>>> ep = sc.generate(np.random.default_rng(0), n_episodes=2)
>>> ep.x.shape, ep.y.shape, ep.mask.shape
((2, 240, 3), (2, 240, 2), (2, 240, 2))
>>> ep.mask[0, :6].astype(int).T.tolist()
[[1, 0, 1, 0, 1, 0], [1, 0, 0, 0, 0, 0]]
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import scipy.linalg

import baselines
from baselines.errors import UnknownNameError
from baselines.validation import as_positive_float, as_positive_int, describe
from obsgym.excitation import GaussianInput, SinusoidInput
from obsgym.noise import MixedNoise, SinusoidNoise, StepNoise, UniformNoise, noise_covariance_sqrt
from obsgym.outliers import BernoulliOutliers, CompositeOutliers, ScheduledOutliers
from obsgym.plants import Plant, matrix_spectral_radius, pbh_margin, zoh
from obsgym.scenarios import Scenario
from obsgym.sensing import SensingSchedule
from obsgym.uncertain import (
    NoiseScalePrior,
    RandomPlantPrior,
    RotationPrior,
    SpringDamperPrior,
    UncertainScenario,
    WheelScalePrior,
)

__all__ = [
    "canonical_plant",
    "cartpole",
    "constant_velocity",
    "gps_wheel",
    "lookup",
    "mass_spring_damper",
    "mcv_outlier",
    "okajima_multirate",
    "plant",
    "plant_names",
    "random_observable",
    "random_plant_scenario",
    "register_plant",
    "scenario",
    "scenario_names",
    "second_order",
]


def lookup(what: str, name: Any, choices: Iterable[str]) -> str:
    """``name`` if it is one of ``choices``; else one clear error with the closest names.

    Parameters
    ----------
    what : str
        What is named (``"plant"``, ``"scenario"``), for the message.
    name : str
        The name asked for.
    choices : iterable of str
        The valid names.

    Raises
    ------
    TypeError
        If ``name`` is not a str.
    UnknownNameError
        If ``name`` is not among ``choices``; the message lists the closest (difflib).

    Examples
    --------
    >>> lookup("plant", "cartpole", plant_names())
    'cartpole'
    """
    options = list(choices)
    if not isinstance(name, str):
        raise TypeError(f"name must be a str; got {name!r}")
    if name in options:
        return name
    close = difflib.get_close_matches(name, options, n=3, cutoff=0.5)
    hint = f" (closest: {', '.join(close)})" if close else ""
    raise UnknownNameError(
        f"{what} must be one of the presets {', '.join(options)}; got {name!r}{hint}"
    )


# --------------------------------------------------------------------------- plants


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
    ``Ts = 0.1`` (H. Okajima's MATLAB_state_observer examples). Their noise,
    ``Bd = diag(0.1, 0.1)`` and ``D = 0.3``, becomes ``G = I_2``, ``Q = diag(0.01,
    0.01)``, ``D = [[1]]``, ``R = [[0.09]]``. ``P0`` is the stationary covariance.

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
    Kalman example after H. Okajima's multirate-kalman-filter material. The scenario
    samples GPS every 10 steps and the wheel speed every step. ``A`` has a double
    eigenvalue at 1 (not Schur), so ``P0 = I_3``.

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
        radius = matrix_spectral_radius(M)
        if radius < 1e-6:
            continue
        A = M * (rho / radius)
        if pbh_margin(A, C) > 1e-6:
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


_PLANTS: dict[str, Callable[..., Plant]] = {
    "second_order": second_order,
    "mass_spring_damper": mass_spring_damper,
    "okajima_multirate": okajima_multirate,
    "gps_wheel": gps_wheel,
    "mcv_outlier": mcv_outlier,
    "constant_velocity": constant_velocity,
    "cartpole": cartpole,
    "random_observable": random_observable,
}


def plant_names() -> tuple[str, ...]:
    """Names of the plant presets, in catalogue order.

    Examples
    --------
    >>> plant_names()[:3]
    ('second_order', 'mass_spring_damper', 'okajima_multirate')
    """
    return tuple(_PLANTS)


def register_plant(name: str, factory: Callable[..., Plant], *, overwrite: bool = False) -> None:
    """Add a plant preset: ``factory(**params)`` must return a :class:`~obsgym.plants.Plant`.

    Raises
    ------
    ValueError
        If ``name`` is taken and ``overwrite`` is False.
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty str; got {name!r}")
    if not callable(factory):
        raise TypeError(f"factory must be callable; got {describe(factory)}")
    if name in _PLANTS and not overwrite:
        raise ValueError(f"name must not be an existing preset (pass overwrite=True); got {name!r}")
    _PLANTS[name] = factory


def plant(name: str, /, **overrides: Any) -> Plant:
    """A preset plant by name.

    Keywords that the preset's factory takes (e.g. ``n`` and ``seed`` of
    ``random_observable``, ``dt`` of ``mass_spring_damper``) go to the factory; any
    other keyword must be a :class:`~obsgym.plants.Plant` field and is applied with
    :meth:`~obsgym.plants.Plant.replace` (``name`` is positional-only, so ``name=``
    renames the plant).

    Raises
    ------
    UnknownNameError
        For an unknown name; the message lists the closest names.
    TypeError
        For a keyword that is neither a factory parameter nor a Plant field.

    Examples
    --------
    >>> plant("second_order", R=[[2.0]]).R.tolist()
    [[2.0]]
    >>> plant("mass_spring_damper", dt=0.05).dt
    0.05
    """
    factory = _PLANTS[lookup("plant", name, _PLANTS)]
    params = inspect.signature(factory).parameters
    factory_kwargs = {k: v for k, v in overrides.items() if k in params}
    field_names = [f.name for f in dataclasses.fields(Plant)]
    changes = {k: v for k, v in overrides.items() if k not in params}
    unknown = sorted(set(changes) - set(field_names))
    if unknown:
        accepted = ", ".join([*params, "or a Plant field"])
        raise TypeError(
            f"plant({name!r}) got unexpected keyword argument(s): {', '.join(unknown)}; "
            f"accepted: {accepted}"
        )
    made = factory(**factory_kwargs)
    return made.replace(**changes) if changes else made


# --------------------------------------------------------------------------- scenarios


def _lti() -> Scenario:
    return Scenario(
        plant=plant("second_order"),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        name="lti",
        description="Seed 000's second-order plant, Gaussian noise, every sensor every step.",
    )


def _multirate() -> Scenario:
    return Scenario(
        plant=plant("okajima_multirate"),
        schedule=SensingSchedule(periods=(2, 6)),
        excitation=GaussianInput(std=1.0),
        horizon=240,
        name="multirate",
        description=(
            "Okajima, Hosoe, Hagiwara (IEEE Access 2023) 3-state plant; y1 every 2 steps, "
            "y2 every 6 steps (frame period M = 6); Gaussian noise."
        ),
    )


def _outlier() -> Scenario:
    return Scenario(
        plant=plant("mcv_outlier"),
        process_noise=UniformNoise(),
        measurement_noise=UniformNoise(),
        outliers=CompositeOutliers(
            ScheduledOutliers(periods=(200, 30), magnitudes=(100.0, 80.0), alternate_sign=True),
            BernoulliOutliers(probability=0.01, magnitude=50.0, mode="replace"),
        ),
        excitation=SinusoidInput(amplitude=1.0, frequency=0.01),
        horizon=300,
        random_start=600,
        name="outlier",
        description=(
            "MCV paper plant (Okajima, SICE JCMSI 2021): uniform disturbances, input sin(0.01 k), "
            "scheduled outliers (+-100 every 200 steps on y1, +-80 every 30 steps on y2, "
            "alternating signs) plus 1% random replacement outliers of magnitude up to 50."
        ),
    )


def _robust() -> Scenario:
    msd = plant("mass_spring_damper")
    return Scenario(
        plant=msd,
        process_noise=MixedNoise(
            models=(
                UniformNoise(),
                SinusoidNoise(frequency=_kalman_peak_frequency(msd)),
                StepNoise(),
            )
        ),
        measurement_noise=MixedNoise(
            models=(
                UniformNoise(),
                SinusoidNoise(frequency=_kalman_peak_frequency(msd)),
                StepNoise(),
            )
        ),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        reference="hinf",
        name="robust",
        description=(
            "Mass-spring-damper (m=1, c=0.5, k=2, ZOH Ts=0.1) under bounded-energy, non-Gaussian "
            "disturbances: per channel uniform, a sinusoid at the peak-gain frequency of the "
            "Kalman error system, or random steps; reference: H-infinity filter."
        ),
    )


def _kalman_peak_frequency(plant: Plant) -> float:
    """Frequency (rad/sample) where the steady-state Kalman error system peaks.

    The error system is the one the disturbances actually drive: with unit-power
    ``w`` and ``v`` (the noise models' scaling), ``e[k+1|k] = (A - L C) e[k|k-1] +
    G sqrt(Q) w[k] - L D sqrt(R) v[k]``, the model the baselines use
    (:func:`obsgym.reference._disturbance_model`). Its largest singular value over
    frequency peaks at ``peak_frequency``; the result is clipped to
    ``[1e-3, pi]`` because :class:`~obsgym.noise.SinusoidNoise` needs a positive
    frequency (on ``mass_spring_damper`` the peak is at DC, so the sinusoid is the
    slowest one allowed: a random bias over an episode).
    """
    design = baselines.kalman_steady_state(
        plant.A, plant.C, plant.Q, plant.measurement_cov, G=plant.G
    )
    L = design.L
    sqrt_Q = noise_covariance_sqrt(plant.Q)
    sqrt_R = noise_covariance_sqrt(plant.R)
    A_e = plant.A - L @ plant.C
    B_e = np.hstack([plant.G @ sqrt_Q, -L @ plant.D @ sqrt_R])
    return float(np.clip(baselines.peak_frequency(A_e, B_e, np.eye(plant.n)), 1e-3, np.pi))


def _gps_wheel() -> Scenario:
    return Scenario(
        plant=plant("gps_wheel"),
        schedule=SensingSchedule(periods=(10, 1)),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        name="gps_wheel",
        description="GPS position every 10 steps + wheel speed every step (dt = 0.1 s).",
    )


def _constant_velocity() -> Scenario:
    return Scenario(
        plant=plant("constant_velocity"),
        horizon=100,
        name="constant_velocity",
        description="KalmanNet's constant-velocity plant F = [[1, 1], [0, 1]], H = I.",
    )


def _cartpole() -> Scenario:
    return Scenario(
        plant=plant("cartpole"),
        excitation=GaussianInput(std=1.0),
        horizon=250,
        name="cartpole",
        description=(
            "Linearised cart-pole (unstable) under a fixed LQR state feedback u = r - F x; "
            "the estimator knows the closed loop A - B F and the Gaussian reference r (not "
            "u, which would reveal F x); position and angle measured."
        ),
    )


def _mismatch() -> UncertainScenario:
    msd = plant("mass_spring_damper").replace(R=np.array([[0.01]]))
    return UncertainScenario(
        plant=msd.replace(name="mass_spring_damper_mismatch"),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        prior=SpringDamperPrior(),
        name="mismatch",
        description=(
            "Mass-spring-damper (m=1, ZOH Ts=0.1, position noise std 0.1) whose stiffness "
            "k ~ U[0.5, 4.5] N/m and damping c ~ U[0.1, 0.9] N s/m are drawn per episode; "
            "nominal model k=2, c=0.5."
        ),
    )


def _gps_wheel_mismatch() -> UncertainScenario:
    return UncertainScenario(
        plant=plant("gps_wheel"),
        schedule=SensingSchedule(periods=(10, 1)),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        prior=WheelScalePrior(),
        name="gps_wheel_mismatch",
        description=(
            "GPS /10 + wheel speed every step; the wheel-speed scale factor s ~ U[0.9, 1.1] is "
            "drawn per episode (nominal 1)."
        ),
    )


def _noise_shift() -> UncertainScenario:
    return UncertainScenario(
        plant=plant("second_order"),
        excitation=GaussianInput(std=1.0),
        horizon=200,
        prior=NoiseScalePrior(),
        name="noise_shift",
        description=(
            "Seed 000's second-order plant whose Q and R are scaled per episode by independent "
            "factors, log-uniform over [-10, +10] dB (nominal Q = 0.1 I, R = 0.5)."
        ),
    )


def _random_plant_observable() -> UncertainScenario:
    prior = RandomPlantPrior(basis="observable")
    n, m, p = prior.n, prior.m, prior.p
    nominal = Plant.from_arrays(
        np.zeros((n, n)),
        np.ones((n, m)) / np.sqrt(n),
        np.eye(p, n),
        Q=0.1 * np.eye(n),
        R=0.1 * np.eye(p),
        P0=np.eye(n),
        name="random_plant_placeholder",
        source="obsgym: dimensions and noise of the random-plant family (not a model)",
        description="placeholder nominal plant of the random-plant family: A = 0",
    )
    return UncertainScenario(
        plant=nominal,
        excitation=GaussianInput(std=1.0),
        horizon=200,
        prior=prior,
        name="random_plant_observable",
        description=(
            "A fresh random stable observable plant per episode in observability canonical "
            "form (n=3, m=1, p=1; spectral radius ~ U[0.5, 0.95]; the state is the "
            "noise-free output and its next two predictions; Q = 0.1 I, R = 0.1, "
            "x0 ~ N(0, I)); the in-context estimation problem of Balim et al. (IEEE L-CSS "
            "2023), with the state's coordinates fixed by the data."
        ),
    )


def canonical_plant(q2: float = 0.01, r2: float = 1.0) -> Plant:
    """The 2-state "linear canonical" model of the KalmanNet papers (Revach et al. 2022).

    ``A = F = [[1, 1], [0, 1]]``, ``C = H = I``, ``G = D = I``, ``Q = q2 I``,
    ``R = r2 I``, no input. The papers start from a known ``x_0 = 0`` (``P_0 =
    0``) and measure ``x_1 .. x_T``; obsgym's first state is their ``x_1 ~ N(F
    x_0, Q)``, so ``x0_mean = 0`` and ``P0 = Q`` reproduce them exactly (and
    keep ``mse_ref > 0`` at step 0). The papers' noise grid is ``1/r2`` in dB
    with ``nu = q2 / r2 = -20 dB``; the default ``r2 = 1`` is their ``1/r2 = 0
    dB``.

    Parameters
    ----------
    q2, r2 : float
        Process- and measurement-noise variances, > 0.
    """
    q = as_positive_float("q2", q2)
    r = as_positive_float("r2", r2)
    return Plant.from_arrays(
        [[1.0, 1.0], [0.0, 1.0]],
        None,
        np.eye(2),
        Q=q * np.eye(2),
        R=r * np.eye(2),
        P0=q * np.eye(2),
        name="linear_canonical",
        source="G. Revach, N. Shlezinger, X. Ni, A. L. Escoriza, R. J. G. van Sloun and "
        "Y. C. Eldar, KalmanNet: Neural Network Aided Kalman Filtering for Partially Known "
        "Dynamics, IEEE Trans. Signal Processing 70, 2022 (linear canonical model, 2x2)",
        description="F = [[1, 1], [0, 1]], H = I, Q = q2 I, R = r2 I",
    )


def _canonical() -> UncertainScenario:
    return UncertainScenario(
        plant=canonical_plant(),
        horizon=100,
        prior=RotationPrior(angle_deg=(0.0, 0.0)),
        name="canonical",
        description=(
            "The KalmanNet papers' 2-state linear canonical model F = [[1, 1], [0, 1]], H = I, "
            "Q = 0.01 I, R = I (1/r^2 = 0 dB, q^2/r^2 = -20 dB), x_0 = 0 known one step "
            "before the first measurement, T = 100; the model is known (rotation 0)."
        ),
    )


def _canonical_rotated() -> UncertainScenario:
    return dataclasses.replace(
        _canonical(),
        prior=RotationPrior(angle_deg=(10.0, 10.0), matrix="C"),
        name="canonical_rotated",
        description=(
            "The linear canonical model whose true H is the nominal one rotated by 10 degrees "
            "(H R(10 deg), the papers' observation-model mismatch); the nominal filter keeps "
            "H = I. Q = 0.01 I, R = I, T = 100."
        ),
    )


def random_plant_scenario(
    n: int = 3, m: int = 1, p: int = 1, spectral_radius: Any = (0.5, 0.95)
) -> UncertainScenario:
    """The ``random_plant_observable`` family with other dimensions or spectral radii.

    ``random_plant_scenario()`` is the preset itself (the same object); other
    arguments give the same construction (``Q = 0.1 I_n``, ``R = 0.1 I_p``,
    ``x0 ~ N(0, I_n)``, unit Gaussian input, 200 steps) with ``n`` states,
    ``m`` inputs, ``p`` outputs (``p <= n``, Popov-order observability form
    for ``p > 1``: :class:`RandomPlantPrior`). The setting of Du, Balim,
    Oymak and Ozay (IEEE L-CSS 2023) is ``n=10, p=5,
    spectral_radius=(0.95, 0.95)`` with a horizon (context) of 50.

    Parameters
    ----------
    n, m, p : int
        States, inputs, outputs (>= 1, ``p <= n``).
    spectral_radius : float or (float, float)
        The spectral radius of A, or the bounds of its uniform law, in (0, 1).

    Raises
    ------
    ValueError
        On a non-positive dimension, ``p > n`` or a radius outside (0, 1).
    """
    for name, value in (("n", n), ("m", m), ("p", p)):
        as_positive_int(name, value)
    if p > n:
        raise ValueError(f"p must be at most n={n} (observability form); got p={p!r}")
    if isinstance(spectral_radius, (int, float, np.integer, np.floating)):
        spectral_radius = (float(spectral_radius), float(spectral_radius))
    try:
        radius = tuple(float(v) for v in spectral_radius)
    except (TypeError, ValueError):
        raise ValueError(
            f"spectral_radius must be a number or a pair (low, high); got {spectral_radius!r}"
        ) from None
    if len(radius) != 2 or not all(np.isfinite(radius)):
        raise ValueError(
            f"spectral_radius must be a pair of finite numbers; got {spectral_radius!r}"
        )
    if radius[0] > radius[1]:
        raise ValueError(
            f"spectral_radius must satisfy low <= high; got {spectral_radius!r} (reversed)"
        )
    if radius[0] <= 0.0 or radius[1] >= 1.0:
        raise ValueError(
            f"spectral_radius must lie in (0, 1) (stable plants); got {spectral_radius!r}"
        )
    if (n, m, p, radius) == (3, 1, 1, (0.5, 0.95)):
        return _random_plant_preset()
    prior = RandomPlantPrior(n=n, m=m, p=p, radius=(radius[0], radius[1]), basis="observable")
    nominal = Plant.from_arrays(
        np.zeros((n, n)),
        np.ones((n, m)) / np.sqrt(n),
        np.eye(p, n),
        Q=0.1 * np.eye(n),
        R=0.1 * np.eye(p),
        P0=np.eye(n),
        name="random_plant_placeholder",
        source="obsgym: dimensions and noise of the random-plant family (not a model)",
        description="placeholder nominal plant of the random-plant family: A = 0",
    )
    lo, hi = radius
    rho = f"{lo:g}" if lo == hi else f"~ U[{lo:g}, {hi:g}]"
    return dataclasses.replace(
        _random_plant_preset(),
        plant=nominal,
        schedule=SensingSchedule.every_step(p),
        prior=prior,
        name="random_plant_observable",
        description=(
            f"A fresh random stable observable plant per episode in observability canonical "
            f"form (n={n}, m={m}, p={p}; spectral radius {rho}; Q = 0.1 I, R = 0.1 I, "
            "x0 ~ N(0, I)); the in-context estimation problem of Du, Balim, Oymak and Ozay "
            "(IEEE L-CSS 2023)."
        ),
    )


_SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "lti": _lti,
    "multirate": _multirate,
    "outlier": _outlier,
    "robust": _robust,
    "gps_wheel": _gps_wheel,
    "constant_velocity": _constant_velocity,
    "cartpole": _cartpole,
    "mismatch": _mismatch,
    "gps_wheel_mismatch": _gps_wheel_mismatch,
    "noise_shift": _noise_shift,
    "random_plant_observable": _random_plant_observable,
    "canonical": _canonical,
    "canonical_rotated": _canonical_rotated,
}
_SCENARIO_CACHE: dict[str, Scenario] = {}


def scenario_names() -> tuple[str, ...]:
    """Names of the scenario presets (those with unknowns last)."""
    return tuple(_SCENARIOS)


def scenario(name: str, **changes: Any) -> Scenario:
    """A scenario preset (one object per name), optionally with fields changed.

    Parameters
    ----------
    name : str
        One of :func:`scenario_names`.
    **changes
        Fields of :class:`~obsgym.scenarios.Scenario` to replace (``horizon=500``,
        ``plant=...``).

    Raises
    ------
    UnknownNameError
        For an unknown name; the message lists the closest names.
    """
    key = lookup("scenario", name, _SCENARIOS)
    made = _SCENARIO_CACHE.get(key)
    if made is None:
        # Scenarios are immutable: one object per preset lets envs share their
        # precomputed problem (scales, reference covariances).
        made = _SCENARIO_CACHE[key] = _SCENARIOS[key]()
    return made.replace(**changes) if changes else made


def _random_plant_preset() -> UncertainScenario:
    """The ``random_plant_observable`` preset (the one object :func:`scenario` returns)."""
    sc = scenario("random_plant_observable")
    assert isinstance(sc, UncertainScenario)
    return sc
