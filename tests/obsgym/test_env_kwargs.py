"""The single envs and the native vector envs take the same keywords the same way."""

from __future__ import annotations

import gymnasium as gym
import pytest

import obsgym  # noqa: F401  (registers the ids)
from obsgym import presets
from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.envs._problem import ScenarioFields
from obsgym.excitation import SinusoidInput
from obsgym.noise import UniformNoise
from obsgym.outliers import BernoulliOutliers
from obsgym.sensing import SensingSchedule

VALUES = {
    "plant": "constant_velocity",
    "schedule": SensingSchedule(periods=(1,)),
    "horizon": 37,
    "process_noise": UniformNoise(),
    "measurement_noise": UniformNoise(),
    "outliers": BernoulliOutliers(probability=0.1, magnitude=5.0),
    "excitation": SinusoidInput(amplitude=0.5, frequency=0.1),
}


def test_the_scenario_keywords_are_the_fields_of_one_declaration() -> None:
    assert set(SCENARIO_KWARGS) == set(VALUES)
    assert tuple(SCENARIO_KWARGS) == tuple(ScenarioFields.__dataclass_fields__)


@pytest.mark.parametrize("kind", ["Estimate", "Gain"])
@pytest.mark.parametrize("name", sorted(VALUES))
def test_single_and_vector_envs_build_the_same_scenario(kind: str, name: str) -> None:
    env_id = f"obsgym/LTI{kind}-v0"
    kwargs = {name: VALUES[name]}
    if name == "horizon":
        kwargs["max_episode_steps"] = VALUES["horizon"]
    single = gym.make(env_id, **kwargs).unwrapped.scenario
    vector = gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", **kwargs)
    scenario = vector.unwrapped.scenario
    for field in ("plant", "schedule", "horizon", "process_noise", "measurement_noise"):
        assert repr(getattr(single, field)) == repr(getattr(scenario, field)), field
    assert single.outliers == scenario.outliers and single.excitation == scenario.excitation
    expected = presets.plant("constant_velocity") if name == "plant" else VALUES[name]
    got = getattr(single, name)
    assert (got.name == expected.name) if name == "plant" else (got == expected)


@pytest.mark.parametrize("kind", ["Estimate", "Gain"])
def test_core_keywords_and_unknown_keywords_alike(kind: str) -> None:
    env_id = f"obsgym/LTI{kind}-v0"
    single = gym.make(env_id, history=3).unwrapped
    vector = gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", history=3)
    assert single.core.history == vector.unwrapped.core.history == 3
    assert single.observation_space.shape == vector.single_observation_space.shape
    with pytest.raises(TypeError, match="histroy"):
        gym.make(env_id, histroy=3)
    with pytest.raises(TypeError, match="histroy"):
        gym.make_vec(env_id, 2, vectorization_mode="vector_entry_point", histroy=3)
