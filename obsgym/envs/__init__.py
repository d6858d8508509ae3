"""The environment classes: :class:`EstimateEnv` and :class:`GainEnv`."""

from obsgym.envs.estimate import EstimateEnv
from obsgym.envs.gain import GainEnv

__all__ = ["EstimateEnv", "GainEnv"]
