"""Batched cores of the estimate and gain environments.

A core holds ``N`` episodes side by side and implements observations, action
decoding, rewards and ``info`` in batched numpy. The native vector envs
(:mod:`obsgym.envs.vector`) run one with ``N = num_envs`` through :meth:`step`;
the single envs (:mod:`obsgym.envs.estimate`, :mod:`obsgym.envs.gain`) run one
with ``N = 1`` through its one-row path (:class:`OneRowPath`): the
same per-episode tables and formulas, with basic indexing and Python scalars
instead of batched gathers. So the single and vector envs produce the same
trajectories for the same seeds (up to the order of floating-point sums).
Everything an episode needs is built at reset, vectorised over the rows being
reset; a step only gathers table rows and scores the action. A single env
draws its episodes in batches and builds each one's tables only as far as its
episodes are likely to last (a prefix; the rest, from the same draws, when an
episode outlives it), which is what a gain env whose policy diverges early
needs.

Episode ``i`` only ever draws from generator ``rngs[i]`` (see
:meth:`obsgym.scenarios.Scenario.generate_each`).
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.errors import DimensionError
from baselines.validation import as_positive_int
from obsgym.envs._memory import require_memory
from obsgym.envs._problem import EstimationProblem, References, require_horizon
from obsgym.envs._uncertain import UncertainProblem
from obsgym.scenarios import Episode, Scenario
from obsgym.uncertain import UncertainScenario

__all__ = [
    "ACTION_SCALE_MAX",
    "OBS_BOUND",
    "PREFIX_MIN",
    "RESET_BATCH",
    "RESET_BATCH_MAX",
    "RESET_BATCH_STEPS",
    "EstimateCore",
    "GainCore",
    "OneRowPath",
    "check_action",
    "check_positive",
    "make_problem",
]

FloatArray = NDArray[np.float64]

#: Observations are clipped to [-OBS_BOUND, OBS_BOUND] (normalised units): far
#: beyond anything but a diverged observer or a gross outlier.
OBS_BOUND = 1000.0

#: The largest ``action_scale`` of an estimate env: a box a million state scales wide
#: already holds any estimate worth scoring, and keeps every reward finite.
ACTION_SCALE_MAX = 1e6

#: Episodes a one-row core (a single env) draws at once after (re)seeding; see
#: :meth:`OneRowPath.reset_single`. Each batch used up doubles the next, up to RESET_BATCH_MAX.
RESET_BATCH = 16
RESET_BATCH_MAX = 64
#: ... but no more than this many steps in all (long horizons draw fewer episodes at once).
RESET_BATCH_STEPS = 2**16
#: The shortest prefix a single env builds of each episode (see :meth:`OneRowPath.reset_single`).
PREFIX_MIN = 16
#: Building the rest of one episode alone costs about this many times its horizon in
#: batched steps: alone, the episode pays the per-call overhead of every numpy call
#: that a batch shares among its rows (figures on the performance page).
EXTEND_COST = 3.5


def check_action(action: Any, shape: tuple[int, ...]) -> FloatArray:
    """Validate a (batch of) action(s): exactly ``shape`` and finite.

    Raises
    ------
    DimensionError
        If the action does not have shape ``shape``.
    ValueError
        If the action is not real (complex, strings, objects) or contains NaN
        or infinity.
    """
    raw = np.asarray(action)
    if raw.dtype.kind not in "biuf":
        raise ValueError(f"action must hold real numbers; got dtype {raw.dtype}")
    a = raw.astype(np.float64, copy=False)
    if a.shape != shape:
        raise DimensionError(f"action must have shape {shape}; got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"action must be finite; got {np.array2string(a, threshold=20)}")
    return a


def check_positive(name: str, value: Any) -> float:
    """A positive finite number, or ``ValueError`` naming the argument."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    return float(value)


def _check_flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool; got {value!r}")
    return bool(value)


_PROBLEMS: dict[int, tuple[Scenario, EstimationProblem]] = {}


def make_problem(scenario: Scenario) -> EstimationProblem:
    """The (cached) :class:`EstimationProblem` of a scenario object.

    Scenarios are immutable, so envs built from the same scenario object (the
    sub-envs of a sync vector env, repeated ``gym.make`` calls of one preset)
    share one problem and its caches.
    """
    hit = _PROBLEMS.get(id(scenario))
    if hit is not None and hit[0] is scenario:
        return hit[1]
    problem = _problem_class(scenario)(scenario)
    if len(_PROBLEMS) > 64:
        _PROBLEMS.clear()
    _PROBLEMS[id(scenario)] = (scenario, problem)
    return problem


def _problem_class(scenario: Scenario) -> type[EstimationProblem]:
    """:class:`EstimationProblem`, or its per-episode variant for a scenario with unknowns."""
    if isinstance(scenario, UncertainScenario):
        return UncertainProblem
    return EstimationProblem


class _CoreBase:
    """What both cores share: the problem, scales, episode storage and info.

    Per-row tables are built once per episode at reset (vectorised over the
    rows being reset), so a step only gathers rows of them: ``_info_f`` (N, T,
    F) packs the float ``info`` entries (state, reference estimate, ``mse_ref``,
    disturbance, reference gain) and ``_info_b`` (N, T, 2 p) the masks and
    outlier flags. :meth:`step` serves a batch (the vector envs);
    :class:`OneRowPath` serves a core with one row (the single envs) with basic
    indexing into the same tables and Python scalars, which is what makes
    ``gym.make`` envs fast. Both evaluate the same formulas.
    """

    act_dim: int
    obs_dim: int

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int,
        *,
        history: int = 1,
        reference_in_obs: bool = False,
        residual: bool = False,
    ) -> None:
        self.scenario = scenario
        # Every size check before the problem's O(horizon) work.
        require_horizon(scenario.horizon)
        self.num_envs = as_positive_int("num_envs", num_envs)
        self.history = as_positive_int("history", history)
        require_memory(scenario, self.num_envs, self.history)
        self.problem = make_problem(scenario)
        self.reference_in_obs = _check_flag("reference_in_obs", reference_in_obs)
        self.residual = _check_flag("residual", residual)
        # Unknowns theta (scenarios with per-episode plants): info["theta"], never observed.
        self._theta_names: tuple[str, ...] = getattr(scenario, "theta_names", ())
        if self._theta_names and self.reference_in_obs:
            raise ValueError(
                "reference_in_obs must be False on a scenario with unknowns (the clairvoyant "
                "reference estimate would reveal them); got True"
            )
        plant = scenario.plant
        self.n, self.m, self.p = plant.n, plant.m, plant.p
        self.A, self.B, self.C = plant.A, plant.B, plant.C
        self.horizon = scenario.horizon
        self.period = self.problem.period
        scales = self.problem.scales
        self.x_scale, self.y_scale, self.u_scale = scales.x, scales.y, scales.u
        self.rows = np.arange(self.num_envs)
        self._k = np.zeros(self.num_envs, dtype=np.int64)
        # A one-row core stepped by step_single keeps its step in _single_k (a Python int) and
        # writes it into k only when k is read.
        self._single_path = False
        self._ep: Episode | None = None
        self._refs: References | None = None
        # One-row cores: steps built of the current episode (a prefix when < horizon), the
        # batch row it was adopted from (its Episode views are made on first access) and
        # its raw draws (to build the rest).
        self._built = self.horizon
        self._extend_at = self.horizon
        self._pending: tuple[Any, int] | None = None
        self._row_draws: tuple[FloatArray, FloatArray] | None = None
        # Batch cores: the raw draws of a prefix batch; one-row tables of every row.
        self._draws: tuple[FloatArray, FloatArray] | None = None
        self._row_tables: tuple[Any, ...] | None = None
        n, p = self.n, self.p
        # Column offsets in _info_f: state, x_hat_ref, mse_ref, disturbance, K_ref.
        self._col_mse_ref = 2 * n
        self._col_disturbance = 2 * n + 1
        self._col_K_ref = 2 * n + 1 + plant.q + plant.r
        self._col_theta = self._col_K_ref + n * p
        self._info_f = np.zeros(
            (self.num_envs, self.horizon, self._col_theta + len(self._theta_names))
        )
        self._info_b = np.zeros((self.num_envs, self.horizon, 2 * p), dtype=bool)
        self._single_k = 0
        # reset_single's batch of episodes drawn ahead (one-row cores only).
        self._init_kwargs: dict[str, Any] = {}
        self._batch: Any = None  # a OneRowPath core of several rows
        self._batches: dict[int, Any] = {}  # by number of rows
        self._batch_rng: np.random.Generator | None = None
        self._batch_next = 0
        self._played: list[int] = []  # steps played of each episode served from this batch
        self._asked_whole = False  # the current episode's whole was asked for

    @classmethod
    def make(cls, scenario: Scenario, num_envs: int, **kwargs: Any) -> Any:
        """The core of these keyword arguments (what the envs build; a kind may pick a variant)."""
        return cls(scenario, num_envs, **kwargs)

    @property
    def extra_size(self) -> int:
        """Length of the phase one-hot plus the optional reference estimate."""
        return (self.period if self.period > 1 else 0) + (self.n if self.reference_in_obs else 0)

    def phase_onehot(self, phase: NDArray[np.int64]) -> NDArray[np.float32]:
        """One-hot of ``phase mod M``, shape ``phase.shape + (M,)``; empty when ``M = 1``."""
        if self.period == 1:
            return np.zeros((*phase.shape, 0), dtype=np.float32)
        return np.eye(self.period, dtype=np.float32)[phase % self.period]

    def _extras(self, ep: Episode, refs: References) -> FloatArray:
        """Phase one-hot and (optionally) normalised reference estimate, (G, T, extra_size)."""
        T = ep.x.shape[1]
        parts = [self.phase_onehot(ep.start[:, None] + np.arange(T)).astype(np.float64)]
        if self.reference_in_obs:
            parts.append(refs.x_hat / self.x_scale)
        return np.concatenate(parts, axis=-1)

    @property
    def k(self) -> NDArray[np.int64]:
        """The current step of every row, shape (N,)."""
        if self._single_path:
            self._k[0] = self._single_k
        return self._k

    @k.setter
    def k(self, value: NDArray[np.int64]) -> None:
        self._k = value

    @property
    def ep(self) -> Episode | None:
        """The current episodes (whole: a one-row core builds the rest of a prefix first)."""
        if self._pending is not None:
            self._materialise()
        return self._ep

    @ep.setter
    def ep(self, value: Episode | None) -> None:
        self._ep = value

    @property
    def refs(self) -> References | None:
        """The references of :attr:`ep` (whole episodes, as :attr:`ep`)."""
        if self._pending is not None:
            self._materialise()
        return self._refs

    @refs.setter
    def refs(self, value: References | None) -> None:
        self._refs = value

    def _load(
        self, rows: NDArray[np.int64], rngs: list[np.random.Generator], steps: int | None = None
    ) -> tuple[Episode, References]:
        """Draw new episodes for ``rows`` (one generator each) and store them.

        ``steps < horizon`` (every row at once) builds the first ``steps`` steps
        only and keeps the raw draws, from which a one-row core that adopts a
        row builds the rest (:meth:`_extend`).
        """
        if len(rngs) != len(rows):
            raise ValueError(f"rngs must have one generator per row ({len(rows)}); got {len(rngs)}")
        if steps is None or steps >= self.horizon:
            new = self.scenario.generate_each(rngs)
            self._draws = self._row_draws = None
        else:
            if len(rows) != self.num_envs:
                raise RuntimeError("a prefix load must reset every row")
            z, u = self.scenario.draw_each(rngs)
            new = self.scenario.episodes_from_draws(z, u, steps=steps)
            self._draws = (z, u)
        refs = self.problem.references(new)
        self._store(rows, new, refs)
        self._single_path = False
        self._k[rows] = 0
        return new, refs

    def _store(self, rows: NDArray[np.int64], new: Episode, refs: References) -> None:
        """Make ``new`` (and its references) the episodes of ``rows``, with their info tables."""
        G, S = new.x.shape[:2]
        parts = [new.x, refs.x_hat, refs.mse[..., None], new.w, new.v, refs.K.reshape(G, S, -1)]
        if self._theta_names:
            theta = new.theta  # type: ignore[attr-defined]
            parts.append(np.broadcast_to(theta[:, None, :], (G, S, theta.shape[1])))
        info_f = np.concatenate(parts, axis=-1)
        info_b = np.concatenate([new.mask, new.outliers], axis=-1)
        self._row_tables = None
        if self._ep is None or self._refs is None or len(rows) == self.num_envs:
            if len(rows) != self.num_envs:
                raise RuntimeError("the first load must reset every row")
            self._pending = None
            self._ep, self._refs = new, refs
            self._info_f, self._info_b = info_f, info_b
        else:
            ep, all_refs = self._ep, self._refs
            for name in ("x", "u", "y", "y_clean", "mask", "outliers", "w", "v", "start"):
                getattr(ep, name)[rows] = getattr(new, name)
            if self._theta_names:
                ep.theta[rows] = new.theta  # type: ignore[attr-defined]
            for name in ("x_hat", "mse", "K"):
                getattr(all_refs, name)[rows] = getattr(refs, name)
            self._info_f[rows] = info_f
            self._info_b[rows] = info_b

    # ------------------------------------------------------------------ info
    def _info_at(
        self,
        flat: NDArray[np.int64],
        k: NDArray[np.int64],
        F: FloatArray | None = None,
        flat_next: NDArray[np.int64] | None = None,
    ) -> dict[str, Any]:
        """Info of the table rows ``flat`` (= row * T + k); ``F`` if already gathered.

        The reference-action keys (``K_ref``, ``x_hat_ref_next``) come from the
        rows ``flat_next`` (the step whose observation is returned; ``flat`` at
        reset, when the returned observation is that of step ``k`` itself).
        """
        n, p = self.n, self.p
        table = self._info_f.reshape(-1, self._info_f.shape[-1])
        if F is None:
            F = table.take(flat, axis=0)
        # At reset the reference-action keys are step k's own: a copy, so no two keys share memory.
        Fn = F.copy() if flat_next is None else table.take(flat_next, axis=0)
        Bm = self._info_b.reshape(-1, 2 * p).take(flat, axis=0)
        info = {
            "k": k.copy(),
            "state": F[:, :n],
            "x_hat_ref": F[:, n : 2 * n],
            "mse_ref": F[:, self._col_mse_ref],
            "mask": Bm[:, :p],
            "outlier": Bm[:, p:],
            "disturbance": F[:, self._col_disturbance : self._col_K_ref],
            "K_ref": Fn[:, self._col_K_ref : self._col_theta].reshape(len(flat), n, p),
            # At reset (no next rows) the same columns as x_hat_ref: a copy, so no two
            # returned arrays share memory.
            "x_hat_ref_next": Fn[:, n : 2 * n] if flat_next is not None else F[:, n : 2 * n].copy(),
        }
        if self._theta_names:
            info["theta"] = F[:, self._col_theta :]
        return info

    def _flat_next(self, flat: NDArray[np.int64], k: NDArray[np.int64]) -> NDArray[np.int64]:
        """Table rows of the step after ``k`` (of ``k`` itself at the last step)."""
        out: NDArray[np.int64] = flat + (k + 1 < self.horizon)
        return out

    def info(self, x_hat: FloatArray | None = None) -> dict[str, Any]:
        """Batched info of the current step of every row (physical units)."""
        self._whole()
        info = self._info_at(self.rows * self.horizon + self.k, self.k)
        if x_hat is not None:
            err = info["state"] - x_hat
            info["x_hat"] = x_hat
            info["error_sq"] = np.einsum("ij,ij->i", err, err)
        return info

    def info_rows(self, rows: NDArray[np.int64]) -> dict[str, Any]:
        """Batched info (without estimate) of the current step of ``rows`` only."""
        self._whole()
        k = self.k[rows]
        return self._info_at(rows * self.horizon + k, k)

    # ------------------------------------------------ hooks of the one-row path
    def _materialise(self) -> None:
        """The whole episode behind :attr:`ep` of a one-row core (:class:`OneRowPath`)."""
        raise NotImplementedError

    def _whole(self) -> None:
        """Build the rest of a one-row core's prefix episode (:class:`OneRowPath`)."""

    def reset_rows(
        self, rows: NDArray[np.int64], rngs: list[np.random.Generator], steps: int | None = None
    ) -> None:
        raise NotImplementedError


class OneRowPath(_CoreBase):
    """The single envs' fast path: a core with one row, stepped with Python scalars.

    A single env (``gym.make``) runs its core through :meth:`reset_single` and the
    kind's ``step_single`` / ``observe_single`` instead of the batched :meth:`reset_rows` /
    ``step``: episodes are drawn :data:`RESET_BATCH` at a time into a batch core
    and adopted one per reset (views, no copies), a batch builds only a prefix of
    each episode when episodes end early, and a step uses basic indexing into the
    per-episode tables and Python scalars. The formulas are the batched core's, so
    single and vector envs give the same trajectories (up to the order of
    floating-point sums). ``python benchmarks/one_row_path.py`` measures it against
    the batched core with one row.
    """

    def _action_checks(self) -> None:
        """Shape of the fast path of :meth:`_single_action`; the action box as arrays per dtype.

        Array bounds (rather than Python floats) spare ``np.maximum`` its scalar
        conversions; the clipped values are the same.
        """
        self._act_shape = (self.act_dim,)
        d = self.act_dim
        self._box = {
            char: (np.full(d, -1.0, dtype=char), np.full(d, 1.0, dtype=char)) for char in "fd"
        }

    def _single_action(self, action: Any) -> NDArray[np.floating[Any]]:
        """One action validated by :func:`check_action` and clipped to the box.

        Fast path for float32/float64 arrays, without copies: a sum of floats is
        finite only if every term is (a finite sum can still overflow: then the
        general check decides), so no NaN or infinity gets through, and an
        action inside the box (what SB3 sends) needs no clipping. Clipping and
        scaling a float32 action give the same float64 values as converting it
        first. Anything else takes the general path (which raises).
        """
        if (
            type(action) is np.ndarray
            and action.shape == self._act_shape
            and action.dtype.char in "fd"
        ):
            values = action.tolist()
            if math.isfinite(sum(values)):
                if -1.0 <= min(values) and max(values) <= 1.0:
                    return action
                lo, hi = self._box[action.dtype.char]
                return np.minimum(np.maximum(action, lo), hi)
        lo, hi = self._box["d"]
        return np.minimum(np.maximum(check_action(action, self._act_shape), lo), hi)

    def _one_row_tables(self) -> tuple[Any, ...]:
        """The one-row path's tables of every row (built once per batch, see :meth:`_bind_single`).

        ``K_next`` and ``ref_next`` are the reference gains and estimates
        shifted by one step (row ``k`` holds step ``min(k + 1, S - 1)``), new
        arrays; ``mse`` is ``mse_ref`` as lists of floats.
        """
        if self._row_tables is None:
            assert self._refs is not None
            S = self._info_f.shape[1]
            shift = np.minimum(np.arange(1, S + 1), S - 1)
            self._row_tables = (
                self._refs.K[:, shift],
                self._refs.x_hat[:, shift],
                self._refs.mse.tolist(),
            )
        return self._row_tables

    def _bind_single(self, src: OneRowPath | None = None, j: int = 0) -> None:
        """Views of row ``j`` of ``src``'s tables (by default this core's) for :meth:`step_single`.

        Step ``k``'s info arrays are row ``k`` of views of the info tables
        (``_info_f``, ``_info_b``: copies made at reset), which the one-row path
        never reads (it reads the references' own arrays), so no copy per step,
        and no two steps share a row (the reset info is a copy). The
        reference-action keys come from tables shifted by one step (row ``k``
        holds step ``k + 1``), so they too are never shared. The step counter is
        left alone (a reset sets it).
        """
        n, p = self.n, self.p
        src = self if src is None else src
        K_next, ref_next, mse_all = src._one_row_tables()
        assert src._refs is not None
        F, Bm = src._info_f[j], src._info_b[j]
        S = F.shape[0]
        self._row_x_hat_ref = src._refs.x_hat[j]
        self._row_mse_ref = mse_all[j]
        self._row_K_ref = src._refs.K[j]
        self._row_info = (
            F[:, :n],
            F[:, n : 2 * n],
            Bm[:, :p],
            Bm[:, p:],
            F[:, self._col_disturbance : self._col_K_ref],
            K_next[j],
            ref_next[j],
        )
        self._row_theta = F[:, self._col_theta :]
        self._built = S
        # step_single builds the rest of a prefix before the step whose next step is not built.
        self._extend_at = S - 1 if S < self.horizon else self.horizon

    def _single_info(self, k: int, copy: bool = False) -> dict[str, Any]:
        """Info of step ``k`` of a one-row core (Python scalars; arrays owned by this info).

        ``copy=True`` is the reset info: its reference-action keys are those of
        step ``k`` itself (the returned observation is step ``k``'s). Otherwise
        it is the info of step ``k`` just scored, whose reference-action keys
        (``K_ref``, ``x_hat_ref_next``) are those of step ``k + 1`` (of step
        ``T - 1`` after the last step, whose observation is returned again).
        """
        state, ref, mask, outlier, dist, K_next, ref_next = self._row_info
        if copy:
            info = {
                "k": k,
                "state": state[k].copy(),
                "x_hat_ref": ref[k].copy(),
                "mse_ref": self._row_mse_ref[k],
                "mask": mask[k].copy(),
                "outlier": outlier[k].copy(),
                "disturbance": dist[k].copy(),
                "K_ref": self._row_K_ref[k].copy(),
                "x_hat_ref_next": self._row_x_hat_ref[k].copy(),
            }
        else:
            info = {
                "k": k,
                "state": state[k],
                "x_hat_ref": ref[k],
                "mse_ref": self._row_mse_ref[k],
                "mask": mask[k],
                "outlier": outlier[k],
                "disturbance": dist[k],
                "K_ref": K_next[k],
                "x_hat_ref_next": ref_next[k],
            }
        if self._theta_names:
            info["theta"] = self._row_theta[k].copy() if copy else self._row_theta[k]
        return info

    def reset_single(self, rng: np.random.Generator) -> None:
        """Reset a one-row core from ``rng`` (the single envs).

        Episodes are drawn :data:`RESET_BATCH` at a time after (re)seeding, twice
        as many each time a batch is used up (at most :data:`RESET_BATCH_MAX`, and
        fewer when that would exceed :data:`RESET_BATCH_STEPS` steps), and served
        one per reset: a batch is built in one batched pass.
        The draws of consecutive episodes are consecutive in ``rng`` (each takes
        its row of normals, then its row of uniforms), so episode ``j`` of a
        batch is exactly what the ``j``-th reset would draw alone, and the
        trajectories are those of :meth:`reset_rows` (up to the order of
        floating-point sums). Another generator object (``reset(seed=...)``)
        discards what is left of the batch.

        A batch builds every episode's whole draws but, when the scenario allows
        it (:attr:`~obsgym.scenarios.Scenario.cheap_prefix`), only a prefix of
        its steps, chosen from the lengths of the previous batch's episodes
        (:meth:`_prefix_steps`). An episode that outlives its prefix builds the
        rest from its own draws (:meth:`_extend`), so episodes are the same
        whatever was built ahead: gain envs whose episodes end early (a
        diverging gain) stop paying for steps never played.
        """
        if self._batch is not None:
            # An episode whose whole was asked for (ep, refs, batched info) counts as
            # a whole one.
            self._played.append(self.horizon if self._asked_whole else self._single_k)
        self._asked_whole = False
        batch = self._batch
        if batch is None or self._batch_rng is not rng or self._batch_next >= batch.num_envs:
            grow = batch is not None and self._batch_rng is rng
            size = min(2 * batch.num_envs, RESET_BATCH_MAX) if grow and batch else RESET_BATCH
            size = max(1, min(size, RESET_BATCH_STEPS // self.horizon))
            batch = self._batches.get(size)
            if batch is None:
                batch = self._batches[size] = type(self)(self.scenario, size, **self._init_kwargs)
            self._batch = batch
            steps = self._prefix_steps()
            batch.reset_rows(batch.rows, [rng] * batch.num_envs, steps=steps)
            self._batch_rng, self._batch_next, self._played = rng, 0, []
        j = self._batch_next
        self._batch_next = j + 1
        self._adopt(batch, j)
        self._single_k = 0
        self._single_path = True

    def _prefix_steps(self) -> int:
        """Steps a new batch builds of each episode (see :meth:`reset_single`).

        The prefix ``S`` (16, 24, 32, 48, 64, ... below the horizon ``T``, or
        ``T``) that minimises the expected cost per episode, ``S`` batched steps
        plus, for the share of episodes that play ``S`` steps or more (as the
        previous batch's did), one rebuild of a whole episode alone, which costs
        about :data:`EXTEND_COST` ``T`` batched steps. The first batch after
        seeding builds whole episodes.
        """
        T = self.horizon
        played = sorted(self._played)
        if not self.scenario.cheap_prefix or not played:
            return T
        best, best_cost = T, float(T)
        steps = PREFIX_MIN
        while steps < T:  # 16, 24, 32, 48, 64, 96, ...
            share = (len(played) - bisect.bisect_left(played, steps)) / len(played)
            cost = steps + share * EXTEND_COST * T
            if cost < best_cost:
                best, best_cost = steps, cost
            steps = steps * 3 // 2 if steps & (steps - 1) == 0 else steps * 4 // 3
        return best

    def _adopt_tables(self, src: OneRowPath, j: int) -> slice:
        """Make row ``j`` of ``src``'s tables this one-row core's (views, no copies).

        The :class:`~obsgym.scenarios.Episode` views are made when first asked
        for (:attr:`ep`), since a step never reads them.
        """
        assert src._ep is not None and src._refs is not None and self.num_envs == 1
        sl = slice(j, j + 1)
        self._ep = self._refs = None
        self._pending = (src, j)
        self._row_draws = None if src._draws is None else (src._draws[0][sl], src._draws[1][sl])
        self._info_f, self._info_b = src._info_f[sl], src._info_b[sl]
        self._row_tables = None
        self._k[0] = 0
        return sl

    def _materialise(self) -> None:
        """The whole episode behind :attr:`ep` / :attr:`refs` of a one-row core."""
        assert self._pending is not None
        src, j = self._pending
        if self._built < self.horizon:
            self._asked_whole = True
            self._extend()
            return
        self._pending = None
        sl = slice(j, j + 1)
        ep, refs = src._ep, src._refs
        assert ep is not None and refs is not None
        fields = {
            name: getattr(ep, name)[sl]
            for name in ("x", "u", "y", "y_clean", "mask", "outliers", "w", "v", "start")
        }
        if self._theta_names:
            fields["theta"] = ep.theta[sl]  # type: ignore[attr-defined]
        self._ep = type(ep)(**fields)
        self._refs = References(x_hat=refs.x_hat[sl], mse=refs.mse[sl], K=refs.K[sl])

    def _extend(self) -> None:
        """Build the whole of a one-row core's prefix episode from its draws, then rebind.

        The steps already played are unchanged (rebuilt from the same draws);
        the step counter and the one-row path's state are kept.
        """
        assert self._row_draws is not None and self.num_envs == 1
        z, u = self._row_draws
        new = self.scenario.episodes_from_draws(z, u)
        refs = self.problem.references(new)
        self._ep = None
        self._store(self.rows, new, refs)
        self._rebind_whole(new, refs)
        self._bind_single()

    def _whole(self) -> None:
        """Build the rest of a one-row core's prefix episode (before batched table lookups)."""
        if self._built < self.horizon:
            self._asked_whole = True
            self._extend()

    def _rebind_whole(self, new: Episode, refs: References) -> None:
        """Subclasses: rebuild the per-step tables of a one-row core's whole episode."""
        raise NotImplementedError

    def _adopt(self, src: Any, j: int) -> None:
        raise NotImplementedError

    def info_single(self) -> dict[str, Any]:
        """Info of the current step of a one-row core (as after reset; a copy)."""
        return self._single_info(self._single_k, copy=True)


class EstimateCore(OneRowPath):
    """Batched estimate env: actions are normalised state estimates."""

    def __init__(
        self, scenario: Scenario, num_envs: int, *, action_scale: float = 6.0, **kwargs: Any
    ) -> None:
        super().__init__(scenario, num_envs, **kwargs)
        self._init_kwargs = {"action_scale": action_scale, **kwargs}
        self.action_scale = check_positive("action_scale", action_scale)
        if self.action_scale > ACTION_SCALE_MAX:
            raise ValueError(
                f"action_scale must be at most {ACTION_SCALE_MAX:g}; got {action_scale!r}"
            )
        if self._theta_names and self.residual:
            raise ValueError(
                "residual must be False in an Estimate env on a scenario with unknowns (the "
                "reference it would add is the clairvoyant estimate); got True"
            )
        self.action_unit = self.action_scale * self.x_scale
        self.frame_size = 2 * self.p + self.m
        self.obs_dim = self.history * self.frame_size + self.extra_size
        self.act_dim = self.n
        self.obs_all: NDArray[np.float32] | None = None
        self._action_checks()

    def _observations(self, ep: Episode, refs: References) -> NDArray[np.float32]:
        """Every observation of a batch of episodes, shape (N, T, obs_dim)."""
        frames = np.concatenate(
            [ep.y / self.y_scale, ep.mask.astype(np.float64), ep.u / self.u_scale], axis=-1
        ).astype(np.float32)
        N, T, f = frames.shape
        H = self.history
        if H == 1:
            parts = [frames]
        else:
            padded = np.concatenate([np.zeros((N, H - 1, f), np.float32), frames], axis=1)
            windows = np.lib.stride_tricks.sliding_window_view(padded, H, axis=1)  # (N, T, f, H)
            parts = [windows[..., ::-1].transpose(0, 1, 3, 2).reshape(N, T, H * f)]
        if self.extra_size:
            parts.append(self._extras(ep, refs).astype(np.float32))
        obs = np.concatenate(parts, axis=-1)
        return np.ascontiguousarray(np.clip(obs, -OBS_BOUND, OBS_BOUND), dtype=np.float32)

    def reset_rows(
        self, rows: NDArray[np.int64], rngs: list[np.random.Generator], steps: int | None = None
    ) -> None:
        new, refs = self._load(rows, rngs, steps)
        obs = self._observations(new, refs)
        if self.obs_all is None or len(rows) == self.num_envs:
            self.obs_all = obs
        else:
            self.obs_all[rows] = obs
        if self.num_envs == 1:
            self._bind_single()
            self._single_k = 0
            self._row_observations = self.obs_all[0]

    def _adopt(self, src: EstimateCore, j: int) -> None:
        sl = self._adopt_tables(src, j)
        assert src.obs_all is not None
        self.obs_all = src.obs_all[sl]
        self._bind_single(src, j)
        self._row_observations = src.obs_all[j]

    def _rebind_whole(self, new: Episode, refs: References) -> None:
        self.obs_all = self._observations(new, refs)
        self._row_observations = self.obs_all[0]

    def observe(self) -> NDArray[np.float32]:
        """Current observations, shape (N, obs_dim) (a copy)."""
        self._whole()
        assert self.obs_all is not None
        T = self.horizon
        flat = self.rows * T + np.minimum(self.k, T - 1)
        return self.obs_all.reshape(-1, self.obs_dim).take(flat, axis=0)

    def observe_single(self) -> NDArray[np.float32]:
        """Current observation of a one-row core, shape (obs_dim,) (a copy)."""
        return self._row_observations[min(self._single_k, self.horizon - 1)].copy()

    def decode(self, actions: FloatArray) -> FloatArray:
        """Physical estimates from (N, n) actions in [-1, 1]."""
        x_hat = np.clip(actions, -1.0, 1.0) * self.action_unit
        if self.residual:
            assert self.refs is not None
            x_hat = x_hat + self.refs.x_hat[self.rows, self.k]
        return x_hat

    def encode(self, x_hat: Any) -> NDArray[np.float32]:
        """Actions (N, n) that make the env score ``x_hat`` (N, n), clipped to the box."""
        x = np.asarray(x_hat, dtype=np.float64)
        if self.residual:
            assert self.refs is not None
            x = x - self.refs.x_hat[self.rows, self.k]
        return np.clip(x / self.action_unit, -1.0, 1.0).astype(np.float32)

    def step(
        self, actions: NDArray[np.floating[Any]]
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Score (N, n) actions; returns rewards, terminated, truncated, info; advances k."""
        n, T, k = self.n, self.horizon, self.k
        flat = self.rows * T + k
        F = self._info_f.reshape(-1, self._info_f.shape[-1]).take(flat, axis=0)
        x_hat = np.minimum(np.maximum(actions, -1.0), 1.0) * self.action_unit
        if self.residual:
            x_hat = x_hat + F[:, n : 2 * n]
        info = self._info_at(flat, k, F, self._flat_next(flat, k))
        err = info["state"] - x_hat
        error_sq = np.einsum("ij,ij->i", err, err)
        info["x_hat"] = x_hat
        info["error_sq"] = error_sq
        rewards = -error_sq / info["mse_ref"]
        self.k = k + 1
        return rewards, np.zeros(self.num_envs, dtype=bool), self.k >= T, info

    def step_single(
        self, action: Any
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """:meth:`step` of a one-row core: one action (n,), Python scalars, info of the step."""
        k = self._single_k
        if k >= self._extend_at:
            self._extend()
        x_hat = self._single_action(action) * self.action_unit
        if self.residual:
            x_hat = x_hat + self._row_x_hat_ref[k]
        info = self._single_info(k)
        err = info["state"] - x_hat
        error_sq = float(err.dot(err))
        info["x_hat"] = x_hat
        info["error_sq"] = error_sq
        k_next = self._single_k = k + 1
        T = self.horizon
        obs = self._row_observations[k_next if k_next < T else T - 1].copy()
        return obs, -error_sq / info["mse_ref"], False, k_next >= T, info


class GainCore(OneRowPath):
    """Batched gain env: actions are normalised filter-form observer gains.

    The state of row ``i`` is the prior ``x_prior`` (n), its innovation
    ``innov`` (p) and the observation. After the update ``x_post = x_prior +
    K innov``, everything the next step needs is one affine map of ``x_post``:
    ``r = c[k+1] + S_{k+1} L x_post`` with ``r = [x_prior; innov; frame;
    extras]`` of step ``k + 1``, ``c`` built per episode at reset (inputs,
    measurements, masks, phase, reference) and ``S`` zeroing the innovation
    rows of unsampled channels.
    """

    def __init__(
        self,
        scenario: Scenario,
        num_envs: int,
        *,
        gain_scale: float = 2.0,
        divergence_threshold: float = 1e6,
        divergence_penalty: float | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(scenario, num_envs, **kwargs)
        self._init_kwargs = {
            "gain_scale": gain_scale,
            "divergence_threshold": divergence_threshold,
            "divergence_penalty": divergence_penalty,
            **kwargs,
        }
        self.gain_scale = check_positive("gain_scale", gain_scale)
        limit = self.problem.gain_scale_max
        if self.gain_scale > limit:
            raise ValueError(
                f"gain_scale must be at most {limit:.3g} (beyond it the float32 action of the "
                f"reference Kalman gain underflows); got {self.gain_scale!r}"
            )
        self.divergence_threshold = check_positive("divergence_threshold", divergence_threshold)
        #: The largest per-step cost of a step that does not diverge:
        #: ``||e||^2 <= divergence_threshold * max(x_scale)^2`` over ``mse_ref >= mse_floor``.
        self.max_step_cost = (
            self.divergence_threshold * float(np.max(self.x_scale)) ** 2 / self.problem.mse_floor
        )
        # Rewards stay finite: a step costs at most max_step_cost, a divergence at most
        # divergence_penalty * horizon, with a factor 2 to spare for rounding.
        penalty_max = float(np.finfo(np.float64).max) / (2 * self.horizon)
        if not self.max_step_cost <= 0.5 * penalty_max:
            limit = 0.5 * penalty_max * self.problem.mse_floor / float(np.max(self.x_scale)) ** 2
            raise ValueError(
                f"divergence_threshold must be at most {limit:.3g} on this env (rewards stay "
                f"finite over its horizon); got {divergence_threshold!r}"
            )
        if divergence_penalty is None:
            self.divergence_penalty = check_positive(
                "divergence_penalty (derived: 2 * max_step_cost)", 2.0 * self.max_step_cost
            )
        else:
            self.divergence_penalty = check_positive("divergence_penalty", divergence_penalty)
            if self.divergence_penalty > penalty_max:
                raise ValueError(
                    f"divergence_penalty must be at most {penalty_max:.3g} (so that "
                    f"divergence_penalty * horizon stays finite); got {divergence_penalty!r}"
                )
        #: K = gain_unit * action (elementwise), shape (n, p).
        self.gain_unit = self.gain_scale * np.outer(self.x_scale, 1.0 / self.y_scale)
        n, p, m = self.n, self.p, self.m
        self.frame_size = f = 2 * p + n + m
        self.obs_dim = self.history * f + self.extra_size
        self.act_dim = n * p
        self._action_checks()
        # A squared error below this bound cannot be a divergence (||e / x_scale||^2 <= threshold).
        self._error_sq_safe = (
            self.divergence_threshold * float(np.min(self.x_scale)) ** 2 * (1 - 1e-9)
        )
        # Below this bound the normalised error (exact test) cannot overflow; above it, or
        # when it is not finite, the general test decides (a divergence, once per episode).
        self._error_sq_exact = self.divergence_threshold * float(np.max(self.x_scale)) ** 2 * 2.0
        R = n + p + f + self.extra_size
        CA = self.C @ self.A
        L = np.zeros((R, n))
        L[:n] = self.A
        L[n : n + p] = -CA
        L[n + p : n + 2 * p] = -CA / self.y_scale[:, None]
        L[n + 3 * p : 2 * n + 3 * p] = self.A / self.x_scale[:, None]
        self._L_T = np.ascontiguousarray(L.T)
        self._obs_box = (np.full(R - n - p, -OBS_BOUND), np.full(R - n - p, OBS_BOUND))
        # Per mask pattern (bit j = channel j sampled) for the one-row path.
        if p <= 8:
            bits = (np.arange(2**p)[:, None] >> np.arange(p)) & 1
            rowmask = np.ones((2**p, R))
            rowmask[:, n : n + p] = bits
            rowmask[:, n + p : n + 2 * p] = bits
            self._L_masked: FloatArray | None = rowmask[:, :, None] * L
            # max_i sum_j |L_ij| over the observation rows of every pattern: the
            # observation moves by at most this times ||x_post||_inf.
            self._L_obs = float(np.abs(self._L_masked[:, n + p :]).sum(axis=2).max())
            # Per pattern, picked by a list index in step_single.
            self._L_masked_list = list(self._L_masked)
        else:
            self._L_masked = None
        self._L = L
        self._c = np.zeros((self.num_envs, self.horizon, R))
        self._mask_patterns = np.zeros((self.num_envs, self.horizon), dtype=np.int64)
        self._mask_pattern_lists: list[list[int]] | None = None
        self._obs_safe_lists: list[float] | None = None
        self.x_prior = np.zeros((self.num_envs, n))
        self.innov = np.zeros((self.num_envs, p))
        self._obs = np.zeros((self.num_envs, self.obs_dim), dtype=np.float32)

    def _constants(self, ep: Episode, refs: References) -> FloatArray:
        """``c`` (G, T, R): the part of ``r`` that does not depend on ``x_post``.

        ``c[:, 0]`` is ``r`` of step 0 itself (prior ``x0_mean``). Every column
        block is written in place (no temporaries: this table is most of a wide
        reset).
        """
        n, p, m, M = self.n, self.p, self.m, self.period
        G, T = ep.x.shape[:2]
        c = np.empty((G, T, self._L.shape[0]))
        prev = c[..., :n]
        prev[:, 0] = self.scenario.plant.x0_mean
        np.matmul(ep.u[:, :-1], self.B.T, out=prev[:, 1:])
        mf = c[..., n + 2 * p : n + 3 * p]
        mf[...] = ep.mask
        innov = c[..., n : n + p]
        np.matmul(prev, self.C.T, out=innov)
        np.multiply(innov, mf, out=innov)
        np.subtract(ep.y, innov, out=innov)
        np.divide(innov, self.y_scale, out=c[..., n + p : n + 2 * p])
        np.divide(prev, self.x_scale, out=c[..., n + 3 * p : 2 * n + 3 * p])
        np.divide(ep.u, self.u_scale, out=c[..., 2 * n + 3 * p : 2 * n + 3 * p + m])
        j = n + p + self.frame_size
        if M > 1:
            c[..., j : j + M] = self.phase_onehot(ep.start[:, None] + np.arange(T))
            j += M
        if self.reference_in_obs:
            np.divide(refs.x_hat, self.x_scale, out=c[..., j : j + n])
        return c

    def _frames_to_obs(
        self, r: FloatArray, prev_obs: NDArray[np.float32] | None
    ) -> NDArray[np.float32]:
        """Observation(s) from ``r`` (..., R) and the previous observation(s) (history > 1)."""
        n, p, f, H = self.n, self.p, self.frame_size, self.history
        if H == 1:
            obs = r[..., n + p :].astype(np.float32)
        else:
            obs = np.zeros((*r.shape[:-1], self.obs_dim), dtype=np.float32)
            obs[..., :f] = r[..., n + p : n + p + f]
            if prev_obs is not None:
                obs[..., f : H * f] = prev_obs[..., : (H - 1) * f]
            obs[..., H * f :] = r[..., n + p + f :]
        np.maximum(obs, -OBS_BOUND, out=obs)
        np.minimum(obs, OBS_BOUND, out=obs)
        return obs

    def _patterns(self, ep: Episode) -> NDArray[np.int64] | None:
        """Mask pattern per step (bit ``j`` = channel ``j`` sampled), (G, S); None if p > 8."""
        if self._L_masked is None:
            return None
        out: NDArray[np.int64] = ep.mask.astype(np.int64) @ (1 << np.arange(self.p))
        return out

    def reset_rows(
        self, rows: NDArray[np.int64], rngs: list[np.random.Generator], steps: int | None = None
    ) -> None:
        new, refs = self._load(rows, rngs, steps)
        n, p = self.n, self.p
        c = self._constants(new, refs)
        pat = self._patterns(new)
        r0 = c[:, 0]
        obs0 = self._frames_to_obs(r0, None)
        if len(rows) == self.num_envs:
            self._c = c
            if pat is not None:
                self._mask_patterns = pat
            self.x_prior = r0[:, :n].copy()
            self.innov = r0[:, n : n + p].copy()
            self._obs = obs0
        else:
            self._c[rows] = c
            if pat is not None:
                self._mask_patterns[rows] = pat
            self.x_prior[rows] = r0[:, :n]
            self.innov[rows] = r0[:, n : n + p]
            self._obs[rows] = obs0
        self._mask_pattern_lists = None
        self._obs_safe_lists = None
        if self.num_envs == 1:
            self._bind_single_gain(self, 0)
            self._single_k = 0

    def _adopt(self, src: GainCore, j: int) -> None:
        sl = self._adopt_tables(src, j)
        self._c, self._mask_patterns = src._c[sl], src._mask_patterns[sl]
        self._bind_single_gain(src, j)

    def _bind_single_gain(self, src: GainCore, j: int) -> None:
        """:meth:`_bind_single` plus the one-row path's observer state, from ``src``'s row ``j``."""
        self._bind_single(src, j)
        self._row_c = src._c[j]
        if src._mask_pattern_lists is None:
            src._mask_pattern_lists = src._mask_patterns.tolist()
            src._obs_safe_lists = src._obs_safe()
        assert src._obs_safe_lists is not None
        self._row_patterns = src._mask_pattern_lists[j]
        self._row_obs_safe = src._obs_safe_lists[j]
        self._row_x_prior = src.x_prior[j].copy()
        self._row_innov = src.innov[j].copy()
        self._row_obs = src._obs[j].copy()

    def _obs_safe(self) -> list[float]:
        """Per row, a bound on ``||x_post - x[k]||_2`` below which no observation needs clipping.

        With ``r = c[k+1] + L x_post``, every observation entry is at most
        ``max |c| + L_obs ||x_post||_inf`` and ``||x_post||_inf <= max_k ||x[k]||_2
        + ||x_post - x[k]||_2``; the bound keeps that below ``OBS_BOUND`` (with a
        margin for rounding), so :meth:`step_single` skips the clip, which would
        change nothing. Minus infinity (never skip) without mask patterns or
        with a history.
        """
        G = self._c.shape[0]
        if self._L_masked is None or self.history > 1 or self._L_obs == 0.0:
            return [-math.inf] * G
        assert self._ep is not None
        n, p = self.n, self.p
        c_max = np.abs(self._c[:, :, n + p :]).max(axis=(1, 2))
        x_max = np.sqrt(np.einsum("gti,gti->gt", self._ep.x, self._ep.x).max(axis=1))
        safe: list[float] = ((OBS_BOUND * (1 - 1e-9) - c_max) / self._L_obs - x_max).tolist()
        return safe

    def _rebind_whole(self, new: Episode, refs: References) -> None:
        # The observer state (_row_x_prior, _row_innov, _row_obs) and the step counter carry on.
        self._c = self._constants(new, refs)
        self._row_c = self._c[0]
        self._row_obs_safe = self._obs_safe()[0]
        pat = self._patterns(new)
        if pat is not None:
            self._mask_patterns = pat
            self._row_patterns = pat[0].tolist()

    def observe(self) -> NDArray[np.float32]:
        """Current observations, shape (N, obs_dim) (a copy)."""
        return self._obs.copy()

    def observe_single(self) -> NDArray[np.float32]:
        """Current observation of a one-row core, shape (obs_dim,) (a copy)."""
        return self._row_obs.copy()

    def decode(self, actions: FloatArray) -> FloatArray:
        """Physical gains (N, n, p) from (N, n * p) actions in [-1, 1]."""
        K = self.gain_unit * np.clip(actions, -1.0, 1.0).reshape(-1, self.n, self.p)
        if self.residual:
            assert self.refs is not None
            K = K + self.refs.K[self.rows, self.k]
        return K

    def encode(self, K: Any) -> NDArray[np.float32]:
        """Actions (N, n * p) that apply the gains ``K`` (N, n, p), clipped to the box."""
        K = np.asarray(K, dtype=np.float64).reshape(self.num_envs, self.n, self.p)
        if self.residual:
            assert self.refs is not None
            K = K - self.refs.K[self.rows, self.k]
        return np.clip(K / self.gain_unit, -1.0, 1.0).astype(np.float32).reshape(self.num_envs, -1)

    def _divergence(
        self, err: FloatArray, x_post: FloatArray, state: FloatArray
    ) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
        """Rows whose normalised squared error is non-finite or above the threshold.

        Returns the flags, ``x_post`` with non-finite entries zeroed (when any
        row diverged) and the squared errors of that ``x_post``.
        """
        with np.errstate(over="ignore", invalid="ignore"):
            err_n = err / self.x_scale
            size = np.einsum("ij,ij->i", err_n, err_n)
            diverged = ~(np.isfinite(size) & (size <= self.divergence_threshold))
            if diverged.any():
                x_post = np.where(np.isfinite(x_post), x_post, 0.0)
                err = state - x_post
            error_sq = np.einsum("ij,ij->i", err, err)
        return diverged, x_post, error_sq

    @staticmethod
    def _finite_post(x_post: FloatArray, state: FloatArray) -> tuple[FloatArray, float]:
        """A diverged one-row ``x_post`` with non-finite entries zeroed, and its squared error."""
        with np.errstate(over="ignore", invalid="ignore"):
            if not np.isfinite(x_post).all():
                x_post = np.where(np.isfinite(x_post), x_post, 0.0)
            err = state - x_post
            return x_post, float(np.einsum("i,i->", err, err))

    def _advance(self, flat_next: NDArray[np.int64], x_post: FloatArray) -> tuple[Any, ...]:
        """``x_prior``, ``innov`` and observation of the next step of rows at ``flat_next``."""
        n, p = self.n, self.p
        r = self._c.reshape(-1, self._c.shape[-1]).take(flat_next, axis=0)
        lin = x_post @ self._L_T
        mf = r[:, n + 2 * p : n + 3 * p]
        lin[:, n : n + p] *= mf
        lin[:, n + p : n + 2 * p] *= mf
        r += lin
        return r[:, :n], r[:, n : n + p], r

    def step(
        self, actions: NDArray[np.floating[Any]]
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Apply (N, n * p) gains; returns rewards, terminated, truncated, info; advances k."""
        n, p, T, N = self.n, self.p, self.horizon, self.num_envs
        k = self.k
        flat = self.rows * T + k
        F = self._info_f.reshape(-1, self._info_f.shape[-1]).take(flat, axis=0)
        K = self.gain_unit * np.minimum(np.maximum(actions, -1.0), 1.0).reshape(N, n, p)
        if self.residual:
            K = K + F[:, self._col_K_ref : self._col_theta].reshape(N, n, p)
        x_post = self.x_prior + np.einsum("ijk,ik->ij", K, self.innov)
        state = F[:, :n]
        err = state - x_post
        error_sq = np.einsum("ij,ij->i", err, err)
        if (error_sq <= self._error_sq_safe).all():
            diverged = np.zeros(N, dtype=bool)
            any_diverged = False
        else:
            diverged, x_post, error_sq = self._divergence(err, x_post, state)
            any_diverged = bool(diverged.any())
        info = self._info_at(flat, k, F, self._flat_next(flat, k))
        info["x_hat"] = x_post
        info["error_sq"] = error_sq
        info["K"] = K
        info["diverged"] = diverged
        rewards = -error_sq / info["mse_ref"]
        if any_diverged:
            rewards = np.where(diverged, -self.divergence_penalty * (T - k), rewards)
        self.k = k_next = k + 1
        truncated = k_next >= T
        if any_diverged:
            truncated &= ~diverged
        done = diverged | truncated
        if not done.any():
            self.x_prior, self.innov, r = self._advance(flat + 1, x_post)
            self._obs = self._frames_to_obs(r, self._obs)
        else:
            live = np.flatnonzero(~done)
            if len(live):
                nxt = self._advance(flat[live] + 1, x_post[live])
                self.x_prior[live], self.innov[live], r = nxt
                self._obs[live] = self._frames_to_obs(r, self._obs[live])
        return rewards, diverged, truncated, info

    def step_single(
        self, action: Any
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """:meth:`step` of a one-row core: one action (n * p,), Python scalars, info of the step."""
        k = self._single_k
        if k >= self._extend_at:
            self._extend()
        n, p = self.n, self.p
        K = self.gain_unit * self._single_action(action).astype(np.float64).reshape(n, p)
        if self.residual:
            K = K + self._row_K_ref[k]
        x_post = self._row_x_prior + K.dot(self._row_innov)
        state_, ref, mask, outlier, dist, K_next, ref_next = self._row_info
        state = state_[k]
        mse_ref = self._row_mse_ref[k]
        info = {
            "k": k,
            "state": state,
            "x_hat_ref": ref[k],
            "mse_ref": mse_ref,
            "mask": mask[k],
            "outlier": outlier[k],
            "disturbance": dist[k],
            "K_ref": K_next[k],
            "x_hat_ref_next": ref_next[k],
        }
        if self._theta_names:
            info["theta"] = self._row_theta[k]
        # ||state - x_post||^2 in Python floats (a third of numpy's cost for a few states;
        # d * d overflows to inf where d ** 2 would raise).
        d = math.dist(state.tolist(), x_post.tolist())
        error_sq = d * d
        diverged = False
        if not error_sq <= self._error_sq_safe:
            if error_sq <= self._error_sq_exact and error_sq != math.inf:
                # finite, and err / x_scale cannot overflow
                err_n = (state - x_post) / self.x_scale
                diverged = not err_n.dot(err_n) <= self.divergence_threshold
            else:  # ||e / x_scale||^2 >= error_sq / max(x_scale)^2 > 2 threshold, or inf/NaN
                diverged = True
                if not math.isfinite(error_sq):
                    x_post, error_sq = self._finite_post(x_post, state)
        info["x_hat"] = x_post
        info["error_sq"] = error_sq
        info["K"] = K
        info["diverged"] = diverged
        k_next = self._single_k = k + 1
        if diverged:
            penalty = -self.divergence_penalty * (self.horizon - k)
            return self._row_obs.copy(), penalty, True, False, info
        if k_next >= self.horizon:
            return self._row_obs.copy(), -error_sq / mse_ref, False, True, info
        if self._L_masked is not None:
            r = self._row_c[k_next] + self._L_masked_list[self._row_patterns[k_next]].dot(x_post)
        else:
            r = self._advance(np.array([k_next]), x_post[None])[2][0]
        self._row_x_prior = r[:n]
        self._row_innov = r[n : n + p]
        if self.history > 1:
            obs = self._frames_to_obs(r, self._row_obs)
        elif math.sqrt(error_sq) <= self._row_obs_safe:  # no entry beyond OBS_BOUND: no clip
            obs = r[n + p :].astype(np.float32)
        else:
            lo, hi = self._obs_box
            obs = np.minimum(np.maximum(r[n + p :], lo), hi).astype(np.float32)
        self._row_obs = obs
        return obs.copy(), -error_sq / mse_ref, False, False, info
