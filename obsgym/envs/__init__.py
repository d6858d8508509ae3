"""The environment classes: :class:`EstimateEnv` and :class:`GainEnv`.

Also the parts other packages build on: the batched cores (:class:`EstimateCore`,
:class:`GainCore`), the shared :class:`EstimationProblem` of a scenario
(:func:`make_problem`), the scenario keyword arguments every env accepts
(:data:`SCENARIO_KWARGS`) and the episodes a single env draws at once
(:data:`RESET_BATCH`).
"""

from obsgym.envs._core import RESET_BATCH, EstimateCore, GainCore, make_problem
from obsgym.envs._problem import SCENARIO_KWARGS, EstimationProblem
from obsgym.envs.estimate import EstimateEnv
from obsgym.envs.gain import GainEnv

__all__ = [
    "RESET_BATCH",
    "SCENARIO_KWARGS",
    "EstimateCore",
    "EstimateEnv",
    "EstimationProblem",
    "GainCore",
    "GainEnv",
    "make_problem",
]
