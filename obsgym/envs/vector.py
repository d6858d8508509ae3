"""Native vectorised estimate and gain environments (``vector_entry_point``).

``gym.make_vec("obsgym/LTIGain-v0", num_envs=256, vectorization_mode="vector_entry_point")``
builds one of these: all ``num_envs`` episodes live in one batched core, so a
step is a handful of numpy operations on ``(num_envs, ...)`` arrays. Sub-env
``i`` draws only from its own generator, seeded like the ``i``-th sub-env of
Gymnasium's ``SyncVectorEnv`` (``seed + i``), so for the same seed both produce
the same trajectories.

Autoreset follows ``metadata["autoreset_mode"]``: ``NEXT_STEP`` (Gymnasium's
default) or ``SAME_STEP`` (what Stable-Baselines3 expects; the final observation
and info then go to ``info["final_obs"]`` / ``info["final_info"]`` with the
masks ``info["_final_obs"]`` / ``info["_final_info"]``), chosen with the
``autoreset_mode`` argument.

``info`` is batched like Gymnasium's ``SyncVectorEnv`` builds it: one array per
key and a ``_key`` mask saying which sub-envs have it. With ``NEXT_STEP`` a
sub-env that resets reports its reset info (the step-only keys ``x_hat``,
``error_sq``, ... are zero there and masked out), exactly as the sync env does.
With ``SAME_STEP`` the top-level ``info`` keeps the step just taken for every
sub-env (the sync env puts the reset info of the new episode there) and
``final_obs`` is one ``(num_envs, obs_dim)`` array (rows valid where
``_final_obs``) instead of an object array.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.envs._core import OBS_BOUND, EstimateCore, GainCore, check_action
from obsgym.envs._problem import resolve_scenario
from obsgym.envs.observer import GainLayout, ObserverStep, gain_layout, observer_step

__all__ = ["EstimateVectorEnv", "GainVectorEnv"]


class _VectorEnvBase(VectorEnv[NDArray[np.float32], NDArray[np.float32], NDArray[Any]]):
    core_class: ClassVar[type[EstimateCore] | type[GainCore]]

    def __init__(
        self,
        num_envs: int = 1,
        scenario: Any = None,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(
                f"render_mode must be None for a native vector env; got {render_mode!r}"
            )
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError(
                f"autoreset_mode must be {AutoresetMode.NEXT_STEP.value!r} or "
                f"{AutoresetMode.SAME_STEP.value!r}; got {mode.value!r}"
            )
        self.autoreset_mode = mode
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        scenario_changes = {key: kwargs.pop(key) for key in SCENARIO_KWARGS if key in kwargs}
        self.scenario = resolve_scenario(scenario, "lti", **scenario_changes)
        self.core = self.core_class(self.scenario, num_envs, **kwargs)
        self.num_envs = self.core.num_envs
        self.single_observation_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, shape=(self.core.obs_dim,), dtype=np.float32
        )
        self.single_action_space = spaces.Box(
            -1.0, 1.0, shape=(self.core.act_dim,), dtype=np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator] = [
            seeding.np_random()[0] for _ in range(self.num_envs)
        ]
        self._needs_reset = np.ones(self.num_envs, dtype=bool)
        self._all = np.ones(self.num_envs, dtype=bool)
        self._all.setflags(write=False)
        self._reset_called = False

    @property
    def problem(self) -> Any:
        """The shared :class:`~obsgym.envs._problem.EstimationProblem`."""
        return self.core.problem

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every sub-env; ``seed`` is an int (sub-env ``i`` gets ``seed + i``) or a list."""
        if seed is not None:
            seeds = (
                [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            )
            if len(seeds) != self.num_envs:
                raise ValueError(
                    f"seed must be an int or a list of {self.num_envs} seeds; "
                    f"got {len(seeds)} seeds"
                )
            for i, s in enumerate(seeds):
                if s is not None:
                    self._rngs[i] = seeding.np_random(s)[0]
            self._np_random_seed = seeds[0] if isinstance(seed, int) else None
        self.core.reset_rows(self.core.rows, self._rngs)
        self._needs_reset[:] = False
        self._reset_called = True
        return self.core.observe(), self._masked(self.core.info())

    def step(
        self, actions: Any
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
        if not self._reset_called:
            raise RuntimeError("reset() must be called before step()")
        a = self._check(actions)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._needs_reset.any():
            return self._next_step_reset(a)
        rewards, terminated, truncated, info = self.core.step(a)
        done = terminated | truncated
        if not done.any() or self.autoreset_mode == AutoresetMode.NEXT_STEP:
            if self.autoreset_mode == AutoresetMode.NEXT_STEP:
                self._needs_reset = done
            return self.core.observe(), rewards, terminated, truncated, self._masked(info)
        # SAME_STEP: the last step of the ended rows also goes to final_obs /
        # final_info, and they start over at once (``info`` keeps describing the
        # step just taken, for every row).
        rows = np.flatnonzero(done)
        final_info = self._masked(dict(info), done)
        info = self._masked(info)
        info["final_obs"] = self.core.observe()
        info["_final_obs"] = done
        info["final_info"] = final_info
        info["_final_info"] = done
        self.core.reset_rows(rows, [self._rngs[i] for i in rows])
        return self.core.observe(), rewards, terminated, truncated, info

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

    def _masked(
        self, info: dict[str, Any], mask: NDArray[np.bool_] | None = None
    ) -> dict[str, Any]:
        """Add Gymnasium's ``_key`` masks (which sub-envs have ``key``) to a batched info."""
        if mask is None:
            mask = self._all
        for key in list(info):
            info["_" + key] = mask
        return info

    def _with_reset_info(self, info: dict[str, Any], rows: NDArray[np.int64]) -> dict[str, Any]:
        """``info`` with ``rows`` replaced by their reset info, as Gymnasium's sync env does.

        Keys that only a step has (``x_hat``, ``error_sq``, ...) are zero on
        ``rows`` and their ``_key`` mask is False there. Arrays are new, so the
        caller's ``info`` (the final info) is left as it was.
        """
        reset = self.core.info_rows(rows)
        stepped = np.ones(self.num_envs, dtype=bool)
        stepped[rows] = False
        out: dict[str, Any] = {}
        for key, val in info.items():
            new = val.copy()
            if key in reset:
                new[rows] = reset[key]
                out[key], out["_" + key] = new, self._all
            else:
                new[rows] = 0
                out[key], out["_" + key] = new, stepped
        return out

    def _next_step_reset(
        self, a: NDArray[np.floating[Any]]
    ) -> tuple[
        NDArray[np.float32],
        NDArray[np.float64],
        NDArray[np.bool_],
        NDArray[np.bool_],
        dict[str, Any],
    ]:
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
        rewards, terminated, truncated, info = self.core.step(a)
        self.core.reset_rows(reset_rows, [self._rngs[i] for i in reset_rows])
        info = self._with_reset_info(info, reset_rows)
        rewards[reset_rows] = 0.0
        terminated[reset_rows] = False
        truncated[reset_rows] = False
        self._needs_reset = terminated | truncated
        return self.core.observe(), rewards, terminated, truncated, info


class EstimateVectorEnv(_VectorEnvBase):
    """Native vectorised :class:`~obsgym.envs.estimate.EstimateEnv` (its kwargs + ``num_envs``)."""

    core_class = EstimateCore


class GainVectorEnv(_VectorEnvBase):
    """Native vectorised :class:`~obsgym.envs.gain.GainEnv` (same kwargs, plus ``num_envs``)."""

    core_class = GainCore

    # -- the public view of the observer (obsgym.envs.observer), as on GainEnv
    def observer_step(self) -> ObserverStep:
        """The observer of every sub-env at its current step, before the actions."""
        core = self.core
        assert isinstance(core, GainCore)
        return observer_step(core, core.x_prior, core.innov)

    @property
    def gain_layout(self) -> GainLayout:
        """Plant, scales, observation slots and penalty of the sub-envs."""
        if not hasattr(self, "_gain_layout"):
            self._gain_layout = gain_layout(self.core)
        return self._gain_layout

    def gain_to_action(self, K: Any) -> NDArray[np.float32]:
        """The actions (N, n p) that apply the filter-form gains ``K`` (N, n, p)."""
        return self.core.encode(np.asarray(K, dtype=np.float64))
