"""Native vectorised estimate and gain environments (``vector_entry_point``).

``gym.make_vec("obsgym/LTIGain-v0", num_envs=256, vectorization_mode="vector_entry_point")``
builds one of these: all ``num_envs`` episodes live in one batched core, so a
step is a handful of numpy operations on ``(num_envs, ...)`` arrays. Sub-env
``i`` draws only from its own generator, seeded like the ``i``-th sub-env of
Gymnasium's ``SyncVectorEnv`` (``seed + i``), so for the same seed both produce
the same trajectories.

What a step, a reset and ``info`` return is what ``SyncVectorEnv`` over
``gym.make`` of the same id returns, in each of Gymnasium's autoreset modes
(``metadata["autoreset_mode"]``, chosen with the ``autoreset_mode`` argument):

- ``NEXT_STEP`` (default): a sub-env that ended resets on the next ``step``
  (its action is ignored, reward 0) and reports its reset info there.
- ``SAME_STEP`` (what Stable-Baselines3 expects): a sub-env that ends resets at
  once; the observation and top-level ``info`` of that row are the new
  episode's, the finished episode's last observation is in
  ``info["final_obs"]`` (an object array, ``None`` on rows that did not end)
  and its last info in ``info["final_info"]`` (a batched info of its own),
  with the masks ``info["_final_obs"]`` and ``info["_final_info"]``.
- ``DISABLED``: nothing resets by itself; reset the ended sub-envs with
  ``reset(options={"reset_mask": mask})`` before the next ``step`` (stepping
  an ended sub-env raises ``RuntimeError``).

``reset(options={"reset_mask": mask})`` (a bool array, shape ``(num_envs,)``)
resets only the rows of ``mask`` in every mode; its info has only those rows.
Unlike ``SyncVectorEnv``, the env leaves the caller's ``options`` as they were
(``SyncVectorEnv`` pops ``reset_mask``, so a ``RecordEpisodeStatistics`` above
it clears every row's statistics on a partial reset: Gymnasium pull request
#1696); above this env it resets the masked rows' statistics only.

``info`` is batched as ``SyncVectorEnv`` builds it: one array per key and a
``_key`` mask saying which sub-envs have it; keys only a step has (``x_hat``,
``error_sq``, ...) are zero and masked out on rows that report a reset, and
absent when every row does. Rows without a key are zero. Every returned array
is new: nothing is shared between calls, keys or masks, and all are writable.

``max_episode_steps=N`` (what ``gym.make_vec`` passes, from the spec or the
caller) caps the episode length as ``TimeLimit`` does in ``sync`` mode: the
horizon becomes ``min(horizon, N)``. A shorter horizon draws shorter episodes,
whose data differ from the first ``N`` steps of a longer episode of the same
seed (the draws of an episode are laid out for its length).

Per-sub-env attributes and methods, as ``SyncVectorEnv.get_attr`` /
``call`` give them: ``get_attr(name)`` and ``call(name, ...)`` return one
value per sub-env, what ``gym.make`` of the same id and kwargs has: the
attributes every sub-env shares (``n``, ``m``, ``p``, ``horizon``,
``scenario``, ``problem``, ``render_mode``, ``core_class``, the single
spaces, ``metadata``, ``spec``: the single env's, without the vector
arguments), the per-row ``np_random`` / ``np_random_seed``, ``baselines()``,
the action encoders (``gain_to_action`` / ``estimate_to_action`` at each row's
current step), the Gain envs' ``observer_step()`` (the row's, batch axis 1)
and ``gain_layout``, and ``render()`` (the row's frame, or None without a
render mode); ``set_attr`` stores other attributes per sub-env. What only a
single env object has (its ``core``, its wrappers) is not there.

``render_mode="rgb_array"`` makes :meth:`render` return one frame per sub-env
(:mod:`obsgym.envs.render`), as ``SyncVectorEnv`` does; the env then keeps
every row's estimates of its current episode.

Version History

The native envs of every id (the episodes and rewards are unchanged, so no id
changes version for these):

- initial release: ``SAME_STEP`` follows ``SyncVectorEnv`` (the top-level info
  of an ended row is its reset info, ``final_obs`` an object array, separate
  ``_final_obs`` / ``_final_info`` masks); ``DISABLED`` and ``reset_mask``
  supported; ``max_episode_steps`` accepted; fresh writable info masks per
  call; ``np_random_seed`` is each sub-env's seed; per-sub-env ``get_attr`` /
  ``call`` / ``set_attr``; ``render_mode="rgb_array"``; the sub-envs' ``spec``,
  ``metadata``, ``core_class``, ``observer_step`` and ``gain_layout``.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Iterable, Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from baselines.errors import UnsupportedRenderModeError
from baselines.validation import as_positive_int
from obsgym.envs._base import SingleEnvBase, episode_trace
from obsgym.envs._core import OBS_BOUND, EstimateCore, GainCore, check_action
from obsgym.envs._covariance_core import make_estimate_core
from obsgym.envs._problem import ScenarioFields
from obsgym.envs.observer import GainLayout, ObserverStep, gain_layout, observer_step
from obsgym.envs.render import blank_frame, draw_frame
from obsgym.reference import available_estimators
from obsgym.scenarios import Scenario

__all__ = ["EstimateVectorEnv", "GainVectorEnv"]

StepReturn = tuple[
    NDArray[np.float32],
    NDArray[np.float64],
    NDArray[np.bool_],
    NDArray[np.bool_],
    dict[str, Any],
]

#: Attributes every sub-env shares (one value, returned once per sub-env).
SHARED_ATTRS = ("n", "m", "p", "horizon", "scenario", "problem", "render_mode", "core_class")
#: The render modes of the native envs (the single envs' also have ``"ansi"``).
RENDER_MODES = ("rgb_array",)
#: Keyword arguments of ``gym.make_vec`` and of the vector env that a single env does not take.
VECTOR_KWARGS = ("num_envs", "vectorization_mode", "vector_kwargs", "wrappers", "autoreset_mode")


def _autoreset_mode(value: Any) -> AutoresetMode:
    try:
        return AutoresetMode(value)
    except ValueError:
        modes = [mode.value for mode in AutoresetMode]
        raise ValueError(f"autoreset_mode must be one of {modes}; got {value!r}") from None


def _episode_cap(max_episode_steps: Any) -> int | None:
    """``max_episode_steps`` as ``gym.make`` reads it: ``None`` or ``-1`` for no cap."""
    if max_episode_steps is None or (
        isinstance(max_episode_steps, (int, np.integer))
        and not isinstance(max_episode_steps, bool)
        and max_episode_steps == -1
    ):
        return None
    return as_positive_int("max_episode_steps", max_episode_steps)


def _sub_spec(spec: EnvSpec | None) -> EnvSpec | None:
    """The spec ``gym.make`` gives a single env of the vector env's id and kwargs.

    ``gym.make_vec`` records ``num_envs``, the vectorization mode and
    ``max_episode_steps`` in the kwargs; ``gym.make`` keeps ``max_episode_steps``
    in the spec's field (None without ``TimeLimit``, for -1) and wraps the env in
    the checker and ``OrderEnforcing``.
    """
    if spec is None:
        return None
    kwargs = {key: val for key, val in spec.kwargs.items() if key not in VECTOR_KWARGS}
    cap = kwargs.pop("max_episode_steps", spec.max_episode_steps)
    return dataclasses.replace(
        spec,
        kwargs=copy.deepcopy(kwargs),
        max_episode_steps=None if cap == -1 else cap,
        order_enforce=True,
        disable_env_checker=False,
    )


class _VectorEnvBase(VectorEnv[NDArray[np.float32], NDArray[np.float32], NDArray[Any]]):
    core_class: ClassVar[type[EstimateCore] | type[GainCore]]

    @classmethod
    def _make_core(cls, scenario: Scenario, num_envs: int, **kwargs: Any) -> Any:
        """The core of this kind for these keyword arguments (a kind may pick a variant)."""
        return cls.core_class.make(scenario, num_envs, **kwargs)

    #: The per-row action encoder of the single env (``gain_to_action`` / ``estimate_to_action``).
    encoder_name: ClassVar[str]

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Any = None,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        require_unknowns: bool = False,
        **kwargs: Any,
    ) -> None:
        if render_mode not in (None, *RENDER_MODES):
            raise UnsupportedRenderModeError(
                f"render_mode must be None or one of {list(RENDER_MODES)} for a native vector "
                f"env; got {render_mode!r}"
            )
        mode = _autoreset_mode(autoreset_mode)
        self.autoreset_mode = mode
        self.metadata = {
            "autoreset_mode": mode,
            "render_modes": list(RENDER_MODES),
            "render_fps": SingleEnvBase.metadata["render_fps"],
        }
        self.render_mode = render_mode
        cap = _episode_cap(max_episode_steps)
        fields = ScenarioFields.pop(kwargs)
        sc = fields.apply(scenario, require_unknowns=require_unknowns)
        if cap is not None and cap < sc.horizon:
            sc = sc.replace(horizon=cap)
        self.scenario = sc
        self.core = self._make_core(sc, num_envs, **kwargs)
        self.num_envs = self.core.num_envs
        self.n, self.m, self.p = self.core.n, self.core.m, self.core.p
        self.horizon = self.core.horizon
        self.single_observation_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, shape=(self.core.obs_dim,), dtype=np.float32
        )
        self.single_action_space = spaces.Box(
            -1.0, 1.0, shape=(self.core.act_dim,), dtype=np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        # Sub-env i's generator and its seed (what ``np_random_seed`` reports), as
        # ``gym.Env`` keeps them: a random seed until ``reset(seed=...)`` sets one.
        self._rngs: list[np.random.Generator] = []
        self._seeds: list[int] = []
        for _ in range(self.num_envs):
            rng, seed = seeding.np_random()
            self._rngs.append(rng)
            self._seeds.append(seed)
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        self._reset_called = False
        self._sub_attrs: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        # rgb_array: the agents' estimates of the current episodes (row, step, state).
        self._x_hats = (
            np.zeros((self.num_envs, self.horizon, self.n)) if render_mode == "rgb_array" else None
        )

    @property
    def problem(self) -> Any:
        """The shared :class:`~obsgym.envs._problem.EstimationProblem`."""
        return self.core.problem

    @property
    def np_random_seed(self) -> tuple[int, ...]:  # type: ignore[override]
        """The seed of each sub-env's generator (-1 where a generator was set directly)."""
        return tuple(self._seeds)

    @property  # type: ignore[misc]
    def np_random(self) -> tuple[np.random.Generator, ...]:  # type: ignore[override]
        """Each sub-env's generator (sub-env ``i`` draws its episodes only from ``[i]``)."""
        return tuple(self._rngs)

    def baselines(self) -> dict[str, Any]:
        """The analytic estimators of this env's scenario (name -> runner factory).

        See :func:`obsgym.reference.available_estimators`.
        """
        return available_estimators(self.scenario)

    # ------------------------------------------------------------------ reset
    def _seed_list(self, seed: int | Sequence[int | None] | None) -> list[int | None]:
        N = self.num_envs
        if seed is None:
            return [None] * N
        if isinstance(seed, (int, np.integer)):
            return [int(seed) + i for i in range(N)]
        if not isinstance(seed, Sequence):
            raise TypeError(f"seed must be an int, None or a list of {N} seeds; got {seed!r}")
        if len(seed) != N:
            raise ValueError(
                f"seed must be an int, None or a list of {N} seeds; got {len(seed)} seeds"
            )
        return list(seed)

    def _reset_mask(self, options: dict[str, Any] | None) -> NDArray[np.bool_] | None:
        """``options["reset_mask"]`` validated as ``SyncVectorEnv`` does (None if absent)."""
        if options is None or "reset_mask" not in options:
            return None
        mask = options["reset_mask"]
        N = self.num_envs
        if not isinstance(mask, np.ndarray):
            raise TypeError(
                f"options['reset_mask'] must be a numpy array; got {type(mask).__name__}"
            )
        if mask.shape != (N,):
            raise ValueError(f"options['reset_mask'] must have shape ({N},); got {mask.shape}")
        if mask.dtype != np.bool_:
            raise TypeError(f"options['reset_mask'] must have dtype bool; got {mask.dtype}")
        if not mask.any():
            raise ValueError(f"options['reset_mask'] must have at least one True value; got {mask}")
        return mask.copy()

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every sub-env, or the rows of ``options["reset_mask"]`` only.

        ``seed`` is an int (sub-env ``i`` gets ``seed + i``), a list of one seed
        (or None) per sub-env, or None (the generators go on).
        """
        seeds = self._seed_list(seed)
        mask = self._reset_mask(options)
        rows = self.core.rows if mask is None else np.flatnonzero(mask)
        for i in rows:
            s = seeds[i]
            if s is not None:
                self._rngs[i], self._seeds[i] = seeding.np_random(s)
        if mask is None:
            self.core.reset_rows(rows, self._rngs)
            self._needs_reset[:] = False
            self._reset_called = True
            return self.core.observe(), self._masked(self.core.info())
        if not self._reset_called:
            # The first reset, with a mask (as SyncVectorEnv allows): every row at once, the
            # info in the format of a masked reset.
            if not mask.all():
                raise ValueError(
                    "options['reset_mask'] must be all True on the first reset (every sub-env "
                    f"starts an episode once); got {mask}"
                )
            self.core.reset_rows(rows, self._rngs)
            self._needs_reset[:] = False
            self._reset_called = True
            return self.core.observe(), self._rows_only(self.core.info_rows(rows), rows, mask)
        self.core.reset_rows(rows, [self._rngs[i] for i in rows])
        self._needs_reset[rows] = False
        return self.core.observe(), self._rows_only(self.core.info_rows(rows), rows, mask)

    # ------------------------------------------------------------------- step
    def step(self, actions: Any) -> StepReturn:
        if not self._reset_called:
            raise RuntimeError("reset() must be called before step()")
        a = self._check(actions)
        mode = self.autoreset_mode
        if self._needs_reset.any():
            if mode == AutoresetMode.NEXT_STEP:
                return self._next_step_reset(a)
            if mode == AutoresetMode.DISABLED:
                ended = np.flatnonzero(self._needs_reset).tolist()
                raise RuntimeError(
                    f"sub-envs {ended} have ended: with autoreset_mode DISABLED, reset them "
                    "with reset(options={'reset_mask': mask}) before step()"
                )
        rewards, terminated, truncated, info = self._core_step(a)
        done = terminated | truncated
        if mode != AutoresetMode.SAME_STEP:
            self._needs_reset = done
            return self.core.observe(), rewards, terminated, truncated, self._masked(info)
        if not done.any():
            return self.core.observe(), rewards, terminated, truncated, self._masked(info)
        # SAME_STEP: the ended rows' last observation and info go to final_obs /
        # final_info; they start over at once and report their reset info.
        rows = np.flatnonzero(done)
        last_obs = self.core.observe()
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in rows:
            final_obs[i] = last_obs[i]
        final_info = self._rows_only({key: val[rows] for key, val in info.items()}, rows, done)
        self.core.reset_rows(rows, [self._rngs[i] for i in rows])
        info = self._with_reset_info(info, rows)
        info["final_obs"], info["_final_obs"] = final_obs, done.copy()
        info["final_info"], info["_final_info"] = final_info, done.copy()
        return self.core.observe(), rewards, terminated, truncated, info

    def _core_step(
        self, a: NDArray[np.floating[Any]]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """The core's step, with ``terminated`` not shared with ``info["diverged"]``."""
        rewards, terminated, truncated, info = self.core.step(a)
        if self._x_hats is not None:
            self._x_hats[self.core.rows, info["k"]] = info["x_hat"]
        if info.get("diverged") is terminated:
            terminated = terminated.copy()
        return rewards, terminated, truncated, info

    def _check(self, actions: Any) -> NDArray[np.floating[Any]]:
        """:func:`check_action` without a copy for finite float32/float64 arrays."""
        shape = (self.num_envs, self.core.act_dim)
        if (
            type(actions) is np.ndarray
            and actions.shape == shape
            and actions.dtype.char in "fd"
            and np.isfinite(actions).all()
        ):
            return actions
        return check_action(actions, shape)

    # ------------------------------------------------------------------- info
    def _masked(
        self, info: dict[str, Any], mask: NDArray[np.bool_] | None = None
    ) -> dict[str, Any]:
        """Add Gymnasium's ``_key`` masks (which sub-envs have ``key``) to a batched info.

        ``mask`` (default: every row) is the same for every key; each key gets
        its own writable array (rows of one fresh block).
        """
        keys = list(info)
        masks = np.empty((len(keys), self.num_envs), dtype=bool)
        masks[...] = True if mask is None else mask
        for key, row in zip(keys, masks, strict=True):
            info["_" + key] = row
        return info

    def _rows_only(
        self, info: dict[str, Any], rows: NDArray[np.int64], mask: NDArray[np.bool_]
    ) -> dict[str, Any]:
        """A batched info with ``info`` (one entry per row of ``rows``) on ``rows``, 0 elsewhere."""
        out: dict[str, Any] = {}
        for key, val in info.items():
            full = np.zeros((self.num_envs, *val.shape[1:]), dtype=val.dtype)
            full[rows] = val
            out[key] = full
        return self._masked(out, mask)

    def _with_reset_info(self, info: dict[str, Any], rows: NDArray[np.int64]) -> dict[str, Any]:
        """``info`` (changed in place) with ``rows`` replaced by their reset info.

        As ``SyncVectorEnv`` builds it: keys that only a step has (``x_hat``,
        ``error_sq``, ...) are zero on ``rows`` and masked out there, and
        absent when ``rows`` is every row.
        """
        reset = self.core.info_rows(rows)
        N = self.num_envs
        if len(rows) == N:
            return self._masked(reset)
        stepped = np.ones(N, dtype=bool)
        stepped[rows] = False
        out: dict[str, Any] = {}
        for key, val in info.items():
            val[rows] = reset[key] if key in reset else 0
            out[key] = val
        masks = np.empty((len(info), N), dtype=bool)
        for key, row in zip(info, masks, strict=True):
            row[...] = True if key in reset else stepped
            out["_" + key] = row
        return out

    def _next_step_reset(self, a: NDArray[np.floating[Any]]) -> StepReturn:
        """NEXT_STEP: rows that ended last step reset (action ignored), the others step."""
        reset_rows = np.flatnonzero(self._needs_reset)
        N = self.num_envs
        if len(reset_rows) == N:
            self.core.reset_rows(reset_rows, self._rngs)
            self._needs_reset[:] = False
            no = np.zeros(N, dtype=bool)
            return self.core.observe(), np.zeros(N), no, no.copy(), self._masked(self.core.info())
        # Mixed: step everyone (rows that ended step on valid indices of their old
        # episode, and the result is discarded), then reset the rows that ended.
        self.core.k[reset_rows] = 0
        rewards, terminated, truncated, info = self._core_step(a)
        self.core.reset_rows(reset_rows, [self._rngs[i] for i in reset_rows])
        info = self._with_reset_info(info, reset_rows)
        rewards[reset_rows] = 0.0
        terminated[reset_rows] = False
        truncated[reset_rows] = False
        self._needs_reset = terminated | truncated
        return self.core.observe(), rewards, terminated, truncated, info

    # ------------------------------------------------- per-sub-env attributes
    def _encode(self, values: Any) -> NDArray[np.float32]:
        """Actions (N, act_dim) that apply ``values`` (one for all rows, or one per row)."""
        raise NotImplementedError

    # ----------------------------------------------------------------- render
    def render(self) -> tuple[NDArray[np.uint8], ...] | None:
        """One frame per sub-env (``render_mode="rgb_array"``), as ``SyncVectorEnv.render``.

        Sub-env ``i``'s frame is what its single env draws (:mod:`obsgym.envs.render`);
        None without a render mode.
        """
        if self._x_hats is None:
            return None
        return tuple(self._rgb_frame(i) for i in range(self.num_envs))

    def _rgb_frame(self, i: int) -> NDArray[np.uint8]:
        """Sub-env ``i``'s frame (``render_mode="rgb_array"``)."""
        assert self._x_hats is not None
        if not self._reset_called:
            return blank_frame()
        return draw_frame(episode_trace(self.core, i, int(self.core.k[i]), self._x_hats[i]))

    def _frame(self, i: int) -> NDArray[np.uint8] | None:
        """Sub-env ``i``'s ``render()``: its frame (blank before the first reset), or None."""
        return None if self._x_hats is None else self._rgb_frame(i)

    # ------------------------------------------------- per-sub-env attributes
    def _sub_attr(self, i: int, name: str) -> Any:
        """Attribute ``name`` of sub-env ``i``, as its single env has it."""
        if name in self._sub_attrs[i]:
            return self._sub_attrs[i][name]
        if name in SHARED_ATTRS:
            return getattr(self, name)
        attrs = self._row_attrs(i)
        if name in attrs:
            return attrs[name]()
        known = sorted({*SHARED_ATTRS, *attrs, *self._sub_attrs[i]})
        raise AttributeError(
            f"the sub-envs of {type(self).__name__} have no attribute {name!r}; they have {known}"
        )

    def _row_attrs(self, i: int) -> dict[str, Any]:
        """Sub-env ``i``'s attributes other than :data:`SHARED_ATTRS`: name -> getter."""
        return {
            "spec": lambda: _sub_spec(self.spec),
            "metadata": lambda: copy.deepcopy(SingleEnvBase.metadata),
            "observation_space": lambda: self.single_observation_space,
            "action_space": lambda: self.single_action_space,
            "np_random": lambda: self._rngs[i],
            "np_random_seed": lambda: self._seeds[i],
            "baselines": lambda: self.baselines,
            self.encoder_name: lambda: lambda *args, **kw: self._encode(*args, **kw)[i],
            "render": lambda: lambda: self._frame(i),
            **self._kind_attrs(i),
        }

    def _kind_attrs(self, i: int) -> dict[str, Any]:
        """The kind's own per-sub-env attributes (name -> getter)."""
        return {}

    def get_attr(self, name: str, *, rows: Iterable[int] | None = None) -> tuple[Any, ...]:
        """Attribute ``name`` of every sub-env (or of ``rows``), as ``SyncVectorEnv.get_attr``.

        A method is returned as a callable per sub-env, not called.
        """
        targets = range(self.num_envs) if rows is None else rows
        return tuple(self._sub_attr(int(i), name) for i in targets)

    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Call method ``name`` of every sub-env (or read the attribute), as ``SyncVectorEnv``."""
        return tuple(self.call_rows(name, range(self.num_envs), *args, **kwargs))

    def call_rows(self, name: str, rows: Iterable[int], *args: Any, **kwargs: Any) -> list[Any]:
        """:meth:`call` for the sub-envs ``rows`` only (the encoder runs once, batched)."""
        targets = [int(i) for i in rows]
        if name == self.encoder_name:
            actions = self._encode(*args, **kwargs)
            return [actions[i] for i in targets]
        out = []
        for i in targets:
            attr = self._sub_attr(i, name)
            out.append(attr(*args, **kwargs) if callable(attr) else attr)
        return out

    def set_attr(self, name: str, values: Any, *, rows: Sequence[int] | None = None) -> None:
        """Set attribute ``name`` of the sub-envs (``rows``, default all), as ``SyncVectorEnv``.

        ``values`` is a list or tuple with one value per sub-env set, or one
        value for all. ``np_random`` replaces sub-env generators (their seed
        becomes -1, as ``gym.Env`` does); other new names are stored per
        sub-env and read back by :meth:`get_attr`. What the batched core
        shares (``horizon``, ``scenario``, the spaces, ...) cannot be set per
        sub-env: build the env with the value instead.

        Raises
        ------
        AttributeError
            For a shared attribute, ``np_random_seed`` or a method.
        ValueError
            If ``values`` is a list or tuple of the wrong length.
        """
        targets = list(range(self.num_envs)) if rows is None else [int(i) for i in rows]
        if not isinstance(values, (list, tuple)):
            values = [values] * len(targets)
        if len(values) != len(targets):
            raise ValueError(
                f"values must be one value or a list of {len(targets)} values (one per "
                f"sub-env); got {len(values)} values"
            )
        fixed = {*SHARED_ATTRS, *self._row_attrs(0)} - {"np_random"}
        if name in fixed:
            raise AttributeError(
                f"cannot set {name!r} per sub-env of {type(self).__name__}: the batched "
                "core shares it (build the env with the value instead)"
            )
        for i, value in zip(targets, values, strict=True):
            if name == "np_random":
                if not isinstance(value, np.random.Generator):
                    raise TypeError(f"np_random must be a numpy Generator; got {value!r}")
                self._rngs[i], self._seeds[i] = value, -1
            else:
                self._sub_attrs[i][name] = value


class EstimateVectorEnv(_VectorEnvBase):
    """Native vectorised :class:`~obsgym.envs.estimate.EstimateEnv` (its kwargs + ``num_envs``)."""

    core_class = EstimateCore
    encoder_name = "estimate_to_action"

    @classmethod
    def _make_core(cls, scenario: Scenario, num_envs: int, **kwargs: Any) -> Any:
        """:func:`~obsgym.envs._covariance_core.make_estimate_core` (``covariance=`` picks)."""
        return make_estimate_core(scenario, num_envs, **kwargs)

    def _kind_attrs(self, i: int) -> dict[str, Any]:
        """``covariance``: whether the actions carry the covariance, as the single env says."""
        return {"covariance": lambda: hasattr(self.core, "cov_action")}

    def estimate_to_action(self, x_hat: Any, P: Any = None) -> NDArray[np.float32]:
        """Actions (num_envs, act_dim) that make each sub-env score ``x_hat`` at its current step.

        ``x_hat`` is one estimate (n,) for every sub-env or one per sub-env (num_envs, n);
        with ``covariance=True`` the covariance ``P`` (n, n) or (num_envs, n, n) too
        (required there and refused otherwise).
        """
        return self._encode(x_hat, P)

    def _encode(self, values: Any, P: Any = None) -> NDArray[np.float32]:
        x = np.broadcast_to(np.asarray(values, dtype=np.float64), (self.num_envs, self.n))
        covariance = hasattr(self.core, "cov_action")
        if P is None and not covariance:
            return self.core.encode(x)
        if not covariance:
            raise TypeError("P is only taken by an env made with covariance=True")
        if P is not None:
            P = np.broadcast_to(np.asarray(P, dtype=np.float64), (self.num_envs, self.n, self.n))
        return self.core.encode(x, P)


class GainVectorEnv(_VectorEnvBase):
    """Native vectorised :class:`~obsgym.envs.gain.GainEnv` (same kwargs, plus ``num_envs``)."""

    core_class = GainCore
    encoder_name = "gain_to_action"

    def gain_to_action(self, K: Any) -> NDArray[np.float32]:
        """Actions (num_envs, n * p) that apply the filter-form gain ``K`` at each current step.

        ``K`` is one gain (n, p) for every sub-env or one per sub-env
        (num_envs, n, p), such as ``info["K_ref"]``.
        """
        return self._encode(K)

    def _encode(self, values: Any) -> NDArray[np.float32]:
        shape = (self.num_envs, self.n, self.p)
        return self.core.encode(np.broadcast_to(np.asarray(values, dtype=np.float64), shape))

    def _kind_attrs(self, i: int) -> dict[str, Any]:
        return {
            "observer_step": lambda: lambda: _row_of(self.observer_step(), i),
            "gain_layout": lambda: self.gain_layout,
        }

    # -- the public view of the observer (obsgym.envs.observer), as on GainEnv
    def observer_step(self) -> ObserverStep:
        """The observer of every sub-env at its current step, before the actions."""
        core = self.core
        assert isinstance(core, GainCore)
        if not self._reset_called:
            raise RuntimeError("reset() must be called before observer_step()")
        return observer_step(core, core.x_prior, core.innov)

    @property
    def gain_layout(self) -> GainLayout:
        """Plant, scales, observation slots and penalty of the sub-envs."""
        if not hasattr(self, "_gain_layout"):
            self._gain_layout = gain_layout(self.core)
        return self._gain_layout


def _row_of(step: ObserverStep, i: int) -> ObserverStep:
    """Row ``i`` of a batched :class:`ObserverStep` (batch axis of length 1, as a single env's)."""
    return ObserverStep(
        **{f.name: getattr(step, f.name)[i : i + 1].copy() for f in dataclasses.fields(step)}
    )
