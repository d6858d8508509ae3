"""Entry points of ``obsgym/RandomPlantEstimate-v1``: its family's dimensions as arguments.

``gym.make("obsgym/RandomPlantEstimate-v1")`` is the registered family (n = 3,
m = 1, p = 1, spectral radius ~ U[0.5, 0.95]); the keyword arguments ``n``,
``m``, ``p`` and ``spectral_radius`` rebuild it with other dimensions
(:func:`obsgym.presets.random_plant_scenario`), for example the in-context
setting of Du, Balim, Oymak and Ozay (IEEE L-CSS 2023)::

    gym.make("obsgym/RandomPlantEstimate-v1", n=10, p=5, spectral_radius=0.95, horizon=50)

(``horizon`` longer than the registered 200 also needs ``max_episode_steps``).
Every other keyword argument is the :class:`~obsgym.envs.estimate.EstimateEnv`'s.
"""

from __future__ import annotations

from typing import Any

from obsgym.envs.estimate import EstimateEnv
from obsgym.envs.vector import EstimateVectorEnv
from obsgym.presets import random_plant_scenario

__all__ = ["RandomPlantEstimateEnv", "make_estimate_env", "make_estimate_vector_env"]

#: The family's arguments and their registered values.
FAMILY_DEFAULTS: dict[str, Any] = {"n": 3, "m": 1, "p": 1, "spectral_radius": (0.5, 0.95)}


def _scenario(scenario: Any, family: dict[str, Any]) -> Any:
    given = {k: v for k, v in family.items() if v is not None}
    if not given:
        return scenario
    if scenario != "random_plant_observable":
        raise ValueError(
            f"scenario must be 'random_plant_observable' with {', '.join(sorted(given))}; "
            f"got {scenario!r}"
        )
    return random_plant_scenario(**{**FAMILY_DEFAULTS, **given})


class RandomPlantEstimateEnv(EstimateEnv):
    """An :class:`~obsgym.envs.estimate.EstimateEnv` on the random-plant family of these sizes.

    ``n``, ``m``, ``p`` and ``spectral_radius`` choose the family (defaults:
    :data:`FAMILY_DEFAULTS`); every other keyword is the env's own.
    """

    def __init__(
        self,
        scenario: Any = "random_plant_observable",
        *,
        n: int | None = None,
        m: int | None = None,
        p: int | None = None,
        spectral_radius: Any = None,
        **kwargs: Any,
    ) -> None:
        family = {"n": n, "m": m, "p": p, "spectral_radius": spectral_radius}
        super().__init__(scenario=_scenario(scenario, family), **kwargs)


#: ``gym.make`` entry point: the class itself, so that Gymnasium reads its ``metadata``.
make_estimate_env = RandomPlantEstimateEnv


def make_estimate_vector_env(
    num_envs: int = 1,
    scenario: Any = "random_plant_observable",
    *,
    n: int | None = None,
    m: int | None = None,
    p: int | None = None,
    spectral_radius: Any = None,
    **kwargs: Any,
) -> EstimateVectorEnv:
    """The native vector env of :func:`make_estimate_env`."""
    family = {"n": n, "m": m, "p": p, "spectral_radius": spectral_radius}
    return EstimateVectorEnv(num_envs, _scenario(scenario, family), **kwargs)
