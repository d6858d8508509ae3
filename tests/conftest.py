"""Shared fixtures: the registry of obsgym ids."""

from __future__ import annotations

import gymnasium as gym
import pytest

import obsgym

ENV_IDS = obsgym.env_ids()
ESTIMATE_IDS = tuple(spec.id for spec in obsgym.ENV_SPECS if spec.kind == "estimate")
GAIN_IDS = tuple(spec.id for spec in obsgym.ENV_SPECS if spec.kind == "gain")


@pytest.fixture(params=ENV_IDS)
def env_id(request: pytest.FixtureRequest) -> str:
    """Every registered obsgym id."""
    return request.param


@pytest.fixture
def make_env():
    """``gym.make`` that closes what it made."""
    made: list[gym.Env] = []

    def _make(env_id: str, **kwargs):
        env = gym.make(env_id, **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()
