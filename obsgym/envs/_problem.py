"""What every estimation env precomputes for its scenario: scales and references.

:class:`EstimationProblem` is shared by the single and the vectorised envs of
both kinds. It holds

- the normalisation scales (state scale from the noise-driven state covariance,
  output scale from ``C`` and ``R``, input scale from the excitation and the
  feedback), so observations and actions are O(1) and default SB3
  hyper-parameters work;
- the reference estimator and the analytic yardstick ``mse_ref[k]`` =
  ``trace(P[k|k])`` of the covariance-matched time-varying Kalman filter
  started from the initial-state prior, together with its gains ``K_ref[k]``.
  Both depend only on the sampling masks, so they are cached per mask pattern.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.luenberger import GainObserver
from baselines.observability import require_detectable
from baselines.validation import as_positive_int
from obsgym import presets
from obsgym.excitation import Excitation
from obsgym.noise import NoiseModel
from obsgym.outliers import OutlierModel
from obsgym.plants import Plant
from obsgym.reference import available_estimators
from obsgym.scan import AffineScan, block_size
from obsgym.scenarios import Episode, Scenario, simulate
from obsgym.sensing import SensingSchedule
from obsgym.uncertain import UncertainScenario

__all__ = [
    "MAX_HORIZON",
    "SCENARIO_KWARGS",
    "EstimationProblem",
    "References",
    "Scales",
    "ScenarioFields",
    "require_horizon",
]

FloatArray = NDArray[np.float64]

#: ``mse_ref`` must stay above this fraction of ``sum(x_scale^2)`` (see :class:`EstimationProblem`).
MSE_FLOOR_RATIO = 1e-10
#: An unstable plant's state may grow at most this many times over the horizon
#: (``rho^T`` for the spectral radius ``rho`` of ``A - B F``).
MAX_GROWTH = 100.0
#: Spectral radii up to ``1 + STABILITY_TOLERANCE`` count as marginally stable (the
#: eigenvalues of a Jordan block at 1, such as a constant-velocity model's, are computed
#: to about the square root of the machine precision).
STABILITY_TOLERANCE = 1e-6
#: The longest episode an env takes (steps). Building an env costs time and memory in
#: proportion to its horizon (the reference Kalman filter's Riccati recursion, the scale
#: probe, the per-episode tables of every reset), about a second and 100 MB per row at
#: this limit.
MAX_HORIZON = 100_000
#: Steps of the noise-free probe on which the excitation's share of the scales is
#: measured: 32 episodes, fewer for horizons beyond ``PROBE_STEPS / 32``.
PROBE_STEPS = 2**17


def require_horizon(horizon: Any) -> int:
    """``horizon`` as an int in ``[1, MAX_HORIZON]``, or the error naming it (before any work).

    Raises
    ------
    TypeError
        If ``horizon`` is not an integer.
    ValueError
        If it is below 1 or above :data:`MAX_HORIZON`.
    """
    T = as_positive_int("horizon", horizon)
    if T > MAX_HORIZON:
        raise ValueError(f"horizon must be an integer in [1, {MAX_HORIZON}]; got {horizon!r}")
    return T


@dataclass(frozen=True)
class Scales:
    """Normalisation scales (physical = scale * normalised).

    Attributes
    ----------
    x : ndarray, shape (n,)
        State scale: square root of the time-averaged noise-driven state variance.
    y : ndarray, shape (p,)
        Output scale: ``sqrt(diag(C Sigma C^T + D R D^T))``.
    u : ndarray, shape (m,)
        Input scale: RMS of the excitation plus the feedback's share.
    """

    x: FloatArray
    y: FloatArray
    u: FloatArray


@dataclass(frozen=True)
class References:
    """Reference quantities of a batch of episodes.

    Attributes
    ----------
    x_hat : ndarray, shape (N, T, n)
        The reference estimator's ``x_hat[k|k]``.
    mse : ndarray, shape (N, T)
        ``mse_ref[k]``: trace of the Kalman filter's ``P[k|k]``.
    K : ndarray, shape (N, T, n, p)
        The time-varying Kalman gains (filter form), zero on unsampled channels.
    """

    x_hat: FloatArray
    mse: FloatArray
    K: FloatArray


@dataclass(frozen=True)
class ScenarioFields:
    """The env keywords that replace fields of the env's scenario (``None``: keep it).

    The one declaration of these keywords: the single envs and the native vector
    envs take them alike (:meth:`pop` from their keyword arguments, then
    :meth:`apply`).

    Attributes
    ----------
    plant : Plant or str, optional
        A :class:`~obsgym.plants.Plant` or a preset name of
        :func:`obsgym.presets.plant`. A plant with a different number of outputs
        gets an every-step schedule unless ``schedule`` is given.
    schedule : SensingSchedule, optional
    horizon : int, optional
    process_noise, measurement_noise : NoiseModel, optional
    outliers : OutlierModel, optional
    excitation : Excitation, optional
    """

    plant: Plant | str | None = None
    schedule: SensingSchedule | None = None
    horizon: int | None = None
    process_noise: NoiseModel | None = None
    measurement_noise: NoiseModel | None = None
    outliers: OutlierModel | None = None
    excitation: Excitation | None = None

    @classmethod
    def pop(cls, kwargs: dict[str, Any]) -> ScenarioFields:
        """The fields named in ``kwargs``, removed from it (the rest go to the core)."""
        return cls(**{f.name: kwargs.pop(f.name) for f in fields(cls) if f.name in kwargs})

    def apply(
        self,
        scenario: Scenario | str | None,
        default: str = "lti",
        *,
        require_unknowns: bool = False,
    ) -> Scenario:
        """The env's scenario: ``scenario`` (a preset name, ``default`` if None) with these fields.

        ``require_unknowns=True`` (what the ids with unknowns register) refuses a
        scenario without per-episode unknowns, so that no keyword turns such an id
        into a problem whose model is known.

        Raises
        ------
        TypeError
            If ``scenario`` or ``plant`` is neither an object of its class nor a name.
        ValueError
            If ``require_unknowns`` and the scenario has no unknowns.
        """
        if scenario is None:
            scenario = default
        sc = presets.scenario(scenario) if isinstance(scenario, str) else scenario
        if not isinstance(sc, Scenario):
            raise TypeError(
                f"scenario must be a Scenario or a preset name; got {type(sc).__name__}"
            )
        if self.horizon is not None:
            require_horizon(self.horizon)
        updates = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name != "plant" and getattr(self, f.name) is not None
        }
        if self.plant is not None:
            new_plant = presets.plant(self.plant) if isinstance(self.plant, str) else self.plant
            if not isinstance(new_plant, Plant):
                raise TypeError(
                    f"plant must be a Plant or a preset name; got {type(new_plant).__name__}"
                )
            updates["plant"] = new_plant
            if "schedule" not in updates and new_plant.p != sc.sensing.p:
                updates["schedule"] = SensingSchedule.every_step(new_plant.p)
        if not isinstance(require_unknowns, (bool, np.bool_)):
            raise TypeError(f"require_unknowns must be a bool; got {require_unknowns!r}")
        if require_unknowns and not isinstance(sc, UncertainScenario):
            raise ValueError(
                "scenario must have per-episode unknowns theta (an UncertainScenario) on an id "
                f"with unknowns; got {sc.name!r}, whose model is known (pass "
                "require_unknowns=False to run it anyway)"
            )
        return sc.replace(**updates) if updates else sc


#: The names of :class:`ScenarioFields`.
SCENARIO_KWARGS: tuple[str, ...] = tuple(f.name for f in fields(ScenarioFields))


class EstimationProblem:
    """Scales, reference estimator and ``mse_ref`` of one scenario.

    Parameters
    ----------
    scenario : Scenario

    Raises
    ------
    ValueError
        If the horizon exceeds :data:`MAX_HORIZON` (checked first).
    NotDetectableError
        If ``(A, C)`` is not detectable: no estimator has a bounded error.
    ValueError
        If the plant (under its feedback ``F``) is unstable enough that its
        state grows more than :data:`MAX_GROWTH` times over the horizon
        (``rho^T``; pass a stabilising ``F`` or shorten the horizon); or if
        ``mse_ref`` falls below :data:`MSE_FLOOR_RATIO` times the squared state
        scale (a deterministic plant, ``Q = 0``, over a horizon long enough for
        the Kalman filter to learn the state exactly, or a known initial state,
        ``P0 = 0``): the rewards ``-||e||^2 / mse_ref`` would be undefined. A
        plant with ``Q = 0`` whose ``mse_ref`` stays above it is supported.
    """

    def __init__(self, scenario: Scenario) -> None:
        require_horizon(scenario.horizon)
        self.scenario = scenario
        plant = scenario.plant
        require_detectable(plant.A, plant.C, what="state estimation (the reference Kalman filter)")
        _require_stable(plant, scenario.horizon)
        self.plant = plant
        self.n, self.m, self.p = plant.n, plant.m, plant.p
        self.horizon = scenario.horizon
        self.period = scenario.sensing.period
        self.kalman = plant.kalman_filter()
        # The caches first: the scales and the mse floor of a subclass may need references.
        self._cache: dict[bytes, tuple[FloatArray, FloatArray]] = {}
        self._plans: dict[bytes, Any] = {}
        self.reference_runner = self._make_reference()
        self.scales = self._scales()
        self._require_positive_mse()

    def _require_positive_mse(self) -> None:
        """``mse_ref`` must stay well above 0 relative to the state scale (see Raises)."""
        floor = self.mse_floor
        size = float(np.sum(self.scales.x**2))
        if not floor >= MSE_FLOOR_RATIO * size:
            plant = self.plant
            raise ValueError(
                "mse_ref (trace P[k|k] of the reference Kalman filter) must stay above "
                f"{MSE_FLOOR_RATIO:g} * sum(x_scale^2) = {MSE_FLOOR_RATIO * size:.3g} over the "
                f"horizon ({self.horizon} steps), or the rewards -||e||^2 / mse_ref are "
                f"undefined; got min mse_ref = {floor:.3g} with trace G Q G^T = "
                f"{np.trace(plant.process_cov):.3g} and trace P0 = {np.trace(plant.P0):.3g} "
                "(give the plant process noise Q or an uncertain initial state P0, or "
                "shorten the horizon)"
            )

    # ---------------------------------------------------------------- scales
    def _scales(self) -> Scales:
        """Scales from the noise-driven covariance plus the excitation's share.

        The noise-driven covariance is propagated analytically from ``P0`` over
        the horizon and the one of largest trace is kept (the stationary
        covariance when ``A - B F`` is Schur and ``P0`` is stationary; the end
        of the horizon for a random walk). The known excitation's share is
        measured on a fixed probe (32 episodes from ``default_rng(0)``, noise
        free), so the scales are deterministic and do not consume the env's
        randomness; beyond :data:`PROBE_STEPS` steps in all, the probe has fewer
        episodes.
        """
        plant, T = self.plant, self.horizon
        Sigma = _largest_covariance(plant.A_cl, plant.process_cov, plant.P0, T)
        N = max(1, min(32, PROBE_STEPS // T))
        r = self.scenario.excitation.sample(np.random.default_rng(0), (N, T, plant.m))
        x_r, u_r = simulate(plant, np.zeros((N, plant.n)), r, np.zeros((N, T, plant.q)))
        x_var = np.diag(Sigma) + np.mean(x_r**2, axis=(0, 1))
        y_var = np.diag(plant.C @ Sigma @ plant.C.T + plant.measurement_cov) + np.mean(
            (x_r @ plant.C.T) ** 2, axis=(0, 1)
        )
        u_var = np.mean(u_r**2, axis=(0, 1))
        if plant.F is not None:
            u_var = u_var + np.diag(plant.F @ Sigma @ plant.F.T)
        return Scales(
            x=np.sqrt(np.maximum(x_var, 1e-12)),
            y=np.sqrt(y_var),
            u=np.where(u_var > 1e-12, np.sqrt(np.maximum(u_var, 1e-12)), 1.0),
        )

    @property
    def mse_floor(self) -> float:
        """A lower bound of ``mse_ref[k]`` over every step of every episode.

        ``min_k trace P[k|k]`` of the Kalman filter that samples every channel
        at every step, from the same prior: adding measurements never increases
        the posterior covariance and the Riccati map is monotone, so this
        sequence is below (in the PSD order) that of any mask sequence
        (schedules, dropout).
        """
        _, P_post = self._every_channel()
        return float(np.trace(P_post, axis1=-2, axis2=-1).min())

    @property
    def gain_scale_max(self) -> float:
        """The largest ``gain_scale`` whose float32 actions keep the reference gain.

        The reference gain's action is ``K_ref / gain_unit`` with ``gain_unit =
        gain_scale * x_scale / y_scale``; it stays a normal float32 number (full
        precision, not flushed to 0) while ``gain_scale * tiny <= |K_ref| *
        y_scale / x_scale`` for its smallest nonzero entry (``tiny`` = the
        smallest normal float32). Entries below ``1e-12`` times the largest are
        taken as zero. Measured on the gains of the filter that samples every
        channel (:attr:`mse_floor`).
        """
        K, _ = self._every_channel()
        K_n = np.abs(K) * self.scales.y / self.scales.x[:, None]
        nonzero = K_n[K_n > 1e-12 * K_n.max()] if K_n.max() > 0 else K_n.ravel()[:0]
        if nonzero.size == 0:
            return float("inf")
        return float(nonzero.min()) / float(np.finfo(np.float32).tiny)

    def _every_channel(self) -> tuple[FloatArray, FloatArray]:
        """Gains (T, n, p) and ``P[k|k]`` of the filter that samples every channel (cached)."""
        hit = getattr(self, "_every", None)
        if hit is None:
            everything = np.ones((self.horizon, self.p), dtype=bool)
            K, _, P_post = self.kalman.covariance_sequence(everything)
            hit = self._every = (K, P_post)
        return hit

    # ------------------------------------------------------------- references
    def _make_reference(self) -> Any:
        if self.scenario.reference == "kalman":
            return self.kalman
        return available_estimators(self.scenario)[self.scenario.reference].build()

    def covariances(self, mask: NDArray[np.bool_]) -> tuple[FloatArray, FloatArray]:
        """``mse_ref`` (T,) and ``K_ref`` (T, n, p) for one episode's masks, cached."""
        key = np.packbits(mask).tobytes() + bytes(str(mask.shape), "ascii")
        hit = self._cache.get(key)
        if hit is None:
            K, _, P_post = self.kalman.covariance_sequence(mask)
            hit = (np.trace(P_post, axis1=-2, axis2=-1), K)
            if len(self._cache) < 256:
                self._cache[key] = hit
        return hit

    def references(self, episode: Episode) -> References:
        """Reference estimate, ``mse_ref`` and Kalman gains of a batch of episodes.

        Episodes are grouped by mask sequence (usually one group: the schedule);
        each group's reference estimate is one affine map of its ``(y, u)``
        (:meth:`reference_estimate`).
        """
        N, T = episode.x.shape[:2]
        groups = _mask_groups(episode.mask)
        if len(groups) == 1:  # one schedule: no per-group copies
            mask = episode.mask[0]
            mse_g, K_g = self.covariances(mask)
            return References(
                x_hat=self.reference_estimate(mask, episode.y, episode.u),
                mse=np.repeat(mse_g[None], N, axis=0),
                K=np.repeat(K_g[None], N, axis=0),
            )
        mse = np.empty((N, T))
        K = np.empty((N, T, self.n, self.p))
        x_hat = np.empty((N, T, self.n))
        for rows in groups:
            mask = episode.mask[rows[0]]
            mse[rows], K[rows] = self.covariances(mask)
            x_hat[rows] = self.reference_estimate(mask, episode.y[rows], episode.u[rows])
        return References(x_hat=x_hat, mse=mse, K=K)

    def posterior_covariances(self, episode: Episode) -> FloatArray:
        """``P[k|k]`` (N, S, n, n) of the Kalman filter of ``mse_ref`` on a batch of episodes.

        ``trace P[k|k] = mse_ref[k]``; like ``mse_ref`` it depends only on the masks.
        """
        N, S = episode.x.shape[:2]
        out = np.empty((N, S, self.n, self.n))
        for rows in _mask_groups(episode.mask):
            out[rows] = self.kalman.covariance_sequence(episode.mask[rows[0]])[2]
        return out

    def reference_estimate(
        self, mask: NDArray[np.bool_], y: FloatArray, u: FloatArray
    ) -> FloatArray:
        """``x_hat[k|k]`` (G, T, n) of the reference runner on episodes sharing ``mask`` (T, p).

        The reference (time-varying Kalman filter, or a fixed- or periodic-gain
        observer such as the H-infinity filter) applies a gain ``K_k`` that
        depends only on the masks, so with ``J_k = I - K_k C``

            x_hat[k+1|k+1] = J_{k+1} A x_hat[k|k] + J_{k+1} B u[k] + K_{k+1} y[k+1]

        is a fixed affine recursion, evaluated by a cached
        :class:`~obsgym.scan.AffineScan`. Equals ``reference_runner.filter``
        up to floating-point rounding; other runners fall back to their ``filter``.
        """
        plan = self._reference_plan(mask, y.shape[0])
        if plan is None:
            out: FloatArray = self.reference_runner.filter(y, u, mask[None])
            return out
        scan, J0, JB_T, K_T, x0 = plan
        x_post0 = x0 @ J0.T + y[:, 0] @ K_T[0]
        e = _apply_per_step(JB_T, u[:, :-1]) + _apply_per_step(K_T[1:], y[:, 1:])
        return scan(x_post0, e)

    def _reference_plan(self, mask: NDArray[np.bool_], G: int) -> Any:
        runner = self.reference_runner
        T, n = mask.shape[0], self.n
        b = block_size(G, n, T)
        key = np.packbits(mask).tobytes() + bytes(f"{mask.shape}/{b}", "ascii")
        hit = self._plans.get(key)
        if hit is not None:
            return hit
        if runner is self.kalman:
            Keff = self.covariances(mask)[1]
        elif isinstance(runner, GainObserver):
            idx = (runner.phase + np.arange(T)) % runner.period
            Keff = runner.gains[idx] * mask[:, None, :]
        else:
            return None
        A, B, C = runner.A, runner.B, runner.C
        J = np.eye(n) - Keff @ C  # (T, n, n)
        scan = AffineScan(J[1:] @ A, T, b)
        swap = lambda M: np.ascontiguousarray(np.swapaxes(M, 1, 2))  # noqa: E731
        x0 = np.asarray(runner.x0, dtype=np.float64)[None]
        plan = (scan, J[0], swap(J[1:] @ B), swap(Keff), x0)
        if len(self._plans) >= 32:
            self._plans.pop(next(iter(self._plans)))
        self._plans[key] = plan
        return plan


def _largest_covariance(A: FloatArray, W: FloatArray, P0: FloatArray, T: int) -> FloatArray:
    """The ``P[k]`` of largest trace, ``k < T``, of ``P[k+1] = A P[k] A^T + W`` from ``P0``.

    The first of the largest (ties keep the earlier). The recursion stops once it
    repeats itself exactly (a fixed point, or a cycle of two, which the rounding of
    a converged recursion can settle into): no later step can then have a larger
    trace, so the result is that of all ``T`` steps, bit for bit.
    """
    P = P0.copy()
    Sigma, best = P, P.trace()
    before = None
    for _ in range(T - 1):
        new = A @ P @ A.T + W
        trace = new.trace()
        if trace > best:
            Sigma, best = new, trace
        if np.array_equal(new, P) or (before is not None and np.array_equal(new, before)):
            break
        before, P = P, new
    return Sigma


def _require_stable(plant: Plant, horizon: int) -> None:
    """The state may grow at most :data:`MAX_GROWTH` times over the horizon (see EstimationProblem).

    With spectral radius ``rho`` of ``A - B F`` (``A`` without feedback) the
    state grows like ``rho^k``; the scales are taken over the finite horizon,
    so a mildly unstable plant over a short horizon is fine, but a growth of
    ``rho^T`` beyond :data:`MAX_GROWTH` makes them meaningless (or infinite).
    """
    radius = float(np.max(np.abs(np.linalg.eigvals(plant.A_cl))))
    if radius <= 1.0 + STABILITY_TOLERANCE:
        return
    with np.errstate(over="ignore"):
        growth = float(np.float64(radius) ** horizon)
    if growth <= MAX_GROWTH:
        return
    # Scenarios replace a feedback plant by its closed loop (Plant.closed_loop, named
    # "<name>_closed_loop"): its A is A - B F, and the advice is about F.
    feedback = plant.F is not None or plant.name.endswith("_closed_loop")
    what = "A - B F" if feedback else "A"
    if not feedback:
        advice = (
            "pass a stabilising feedback F (u = r - F x, e.g. an LQR gain, as the cartpole "
            "preset does: plant.replace(F=...)) or shorten the horizon"
        )
    else:
        advice = "F must stabilise A - B F (or shorten the horizon)"
    raise ValueError(
        f"plant must not grow more than {MAX_GROWTH:g}x over the horizon; got spectral radius "
        f"{radius:.6g} of {what}, {radius:.6g}^{horizon} = {growth:.3g}: {advice}"
    )


def _apply_per_step(M_T: FloatArray, v: FloatArray) -> FloatArray:
    """``out[i, t] = M[t] @ v[i, t]`` for ``M_T = M^T`` (T, k, n) and ``v`` (N, T, k).

    One small matmul per step over the batch (time-major), or for a few
    episodes a sum of ``k`` broadcast products; ``einsum`` is many times slower.
    """
    if v.shape[0] >= 8 or M_T.shape[1] > 4:
        out: FloatArray = np.matmul(v.transpose(1, 0, 2), M_T).transpose(1, 0, 2)
        return out
    out = v[..., 0, None] * M_T[:, 0]
    for j in range(1, M_T.shape[1]):
        out += v[..., j, None] * M_T[:, j]
    return out


def _mask_groups(masks: NDArray[np.bool_]) -> list[NDArray[np.int64]]:
    """Row indices of the episodes (N, T, p) that share a mask sequence, one array per group."""
    N = masks.shape[0]
    if N == 1 or bool((masks == masks[:1]).all()):
        return [np.arange(N)]
    packed = np.packbits(masks.reshape(N, -1), axis=1)
    _, inverse = np.unique(packed, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return [np.flatnonzero(inverse == g) for g in range(int(inverse.max()) + 1)]
