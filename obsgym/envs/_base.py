"""What the single estimate and gain envs share: kwargs, reset/step on a core, info."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from baselines.errors import UnsupportedRenderModeError
from obsgym.envs._core import OBS_BOUND, EstimateCore, GainCore
from obsgym.envs._problem import SCENARIO_KWARGS, ScenarioFields
from obsgym.envs.render import EpisodeTrace, blank_frame, draw_frame
from obsgym.reference import available_estimators
from obsgym.scenarios import Scenario

__all__ = ["SCENARIO_KWARGS", "SingleEnvBase", "unbatch_info"]


def unbatch_info(info: dict[str, Any], i: int = 0) -> dict[str, Any]:
    """Row ``i`` of a batched info dict; scalars become Python scalars."""
    out: dict[str, Any] = {}
    for key, val in info.items():
        item = val[i]
        if np.ndim(item) == 0:
            item = item.item()
        elif isinstance(item, np.ndarray):
            item = item.copy()
        out[key] = item
    return out


class SingleEnvBase(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Runs a batched core with one row; subclasses pick the core and document the env.

    Keyword arguments: those of :class:`~obsgym.envs._problem.ScenarioFields`
    (they replace fields of the scenario) and those of the core class (``history``,
    ``reference_in_obs``, ``residual`` and the kind's own), declared there once and
    taken alike by the native vector envs.

    ``render_mode="rgb_array"`` makes :meth:`render` return a frame of the episode
    so far (:mod:`obsgym.envs.render`); the env then keeps the agent's estimates of
    the episode. ``"ansi"`` returns a line of text about the last step.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 10}  # noqa: RUF012
    core_class: ClassVar[type[EstimateCore] | type[GainCore]]

    @classmethod
    def _make_core(cls, scenario: Scenario, num_envs: int, **kwargs: Any) -> Any:
        """The core of this kind for these keyword arguments (a kind may pick a variant)."""
        return cls.core_class.make(scenario, num_envs, **kwargs)

    def __init__(
        self,
        scenario: Scenario | str | None = None,
        *,
        render_mode: str | None = None,
        require_unknowns: bool = False,
        **kwargs: Any,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            # A TypeError as well as a ValueError: on a TypeError, SB3's make_vec_env builds
            # the env again without a render mode.
            modes = self.metadata["render_modes"]
            raise UnsupportedRenderModeError(
                f"render_mode must be one of {modes} or None; got {render_mode!r}"
            )
        self.render_mode = render_mode
        fields = ScenarioFields.pop(kwargs)
        self.scenario = fields.apply(scenario, require_unknowns=require_unknowns)
        self.core = self._make_core(self.scenario, 1, **kwargs)
        self.n, self.m, self.p = self.core.n, self.core.m, self.core.p
        self.horizon = self.core.horizon
        self.observation_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, shape=(self.core.obs_dim,), dtype=np.float32
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.core.act_dim,), dtype=np.float32)
        self._needs_reset = True
        self._last_info: dict[str, Any] = {}
        # rgb_array: the agent's estimates of the current episode, and how many are scored.
        self._x_hats = np.zeros((self.horizon, self.n)) if render_mode == "rgb_array" else None
        self._scored = 0

    @property
    def problem(self) -> Any:
        """The :class:`~obsgym.envs._problem.EstimationProblem` (scales, references)."""
        return self.core.problem

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        self.core.reset_single(self.np_random)
        self._needs_reset = False
        self._last_info = self.core.info_single()
        self._scored = 0
        return self.core.observe_single(), dict(self._last_info)

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("reset() must be called before step() (and after an episode ends)")
        # The core's one-row path: validation, scoring and info with Python scalars.
        obs, reward, terminated, truncated, info = self.core.step_single(action)
        self._needs_reset = terminated or truncated
        self._last_info = info
        if self._x_hats is not None:
            self._x_hats[info["k"]] = info["x_hat"]
            self._scored = info["k"] + 1
        return obs, reward, terminated, truncated, info

    def baselines(self) -> dict[str, Any]:
        """The analytic estimators that apply to this env's scenario (name -> runner factory).

        See :func:`obsgym.reference.available_estimators`.
        """
        return available_estimators(self.scenario)

    def render(self) -> str | NDArray[np.uint8] | None:  # type: ignore[override]
        """The frame (``rgb_array``), the text line (``ansi``) or None (no render mode)."""
        if self.render_mode == "rgb_array":
            return self._frame()
        if self.render_mode != "ansi":
            return None
        info = self._last_info
        if not info:
            return "obsgym: reset() has not been called"
        x_hat = info.get("x_hat", info["x_hat_ref"])
        return (
            f"k={info['k']:4d}  x={np.array2string(info['state'], precision=3)}  "
            f"x_hat={np.array2string(x_hat, precision=3)}  mse_ref={info['mse_ref']:.4g}"
        )

    def _frame(self) -> NDArray[np.uint8]:
        """The ``rgb_array`` frame of the episode so far (blank before the first reset)."""
        if not self._last_info or self._x_hats is None:
            return blank_frame()
        return draw_frame(episode_trace(self.core, 0, self._scored, self._x_hats))


def episode_trace(core: Any, row: int, scored: int, x_hats: NDArray[np.float64]) -> EpisodeTrace:
    """The :class:`~obsgym.envs.render.EpisodeTrace` of row ``row`` of a core.

    ``scored`` steps have an estimate (``x_hats[:scored]``, shape (scored, n)); the
    steps shown are those, or step 0 alone right after a reset.
    """
    ep, refs = core.ep, core.refs
    S = min(max(scored, 1), core.horizon)
    plant = core.scenario.plant
    return EpisodeTrace(
        horizon=core.horizon,
        x=ep.x[row, :S],
        x_hat_ref=refs.x_hat[row, :S],
        x_hat=x_hats[:scored],
        y=ep.y[row, :S],
        mask=ep.mask[row, :S],
        outliers=ep.outliers[row, :S],
        C=plant.C,
        x_scale=core.x_scale,
        y_scale=core.y_scale,
    )
