"""One mask validator: every runner's ``filter()`` and ``step()`` take and refuse the same masks."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from obsgym import presets
from obsgym.reference import available_estimators

#: Every runner the reports use: one-rate ones (with the outlier baselines) and periodic ones.
RUNNERS = [("outlier", name) for name in available_estimators(presets.scenario("outlier"))] + [
    ("multirate", name) for name in available_estimators(presets.scenario("multirate"))
]
BAD = [0.5, 2.0, -1.0, float("nan")]


@functools.cache
def _built(scenario_name: str, name: str):
    """One design per runner (the LMI designs take a while); tests reset it before use."""
    sc = presets.scenario(scenario_name)
    runner = available_estimators(sc)[name].build()
    ep = sc.generate(np.random.default_rng(0), n_episodes=1)
    return runner, ep.y[0, :8], ep.u[0, :8], sc.plant.p


@pytest.fixture(params=RUNNERS, ids=lambda r: f"{r[0]}-{r[1]}")
def runner_and_data(request):
    runner, y, u, p = _built(*request.param)
    runner.reset()
    return runner, y, u, p


@pytest.mark.parametrize("bad", BAD)
def test_filter_and_step_reject_the_same_masks(runner_and_data, bad: float) -> None:
    runner, y, u, p = runner_and_data
    masks = np.ones((len(y), p))
    masks[3, 0] = bad
    with pytest.raises(ValueError, match=r"masks must hold booleans \(or 0/1\); got"):
        runner.filter(y, u, masks)
    with pytest.raises(ValueError, match=r"masks must hold booleans \(or 0/1\); got"):
        runner.filter(y[None], u[None], masks[None])
    mask = np.ones(p)
    mask[0] = bad
    with pytest.raises(ValueError, match=r"mask must hold booleans \(or 0/1\); got"):
        runner.step(y[0], u[0], mask)


def test_filter_and_step_accept_0_1_numbers_as_booleans(runner_and_data) -> None:
    runner, y, u, p = runner_and_data
    masks = np.ones((len(y), p), dtype=bool)
    masks[1::2, 0] = False
    expected = runner.filter(y, u, masks)
    np.testing.assert_array_equal(runner.filter(y, u, masks.astype(np.float64)), expected)
    np.testing.assert_array_equal(runner.filter(y, u, masks.astype(np.int64)), expected)
    runner.reset()
    stepped = np.array([runner.step(y[k], u[k], masks[k].astype(float)) for k in range(len(y))])
    np.testing.assert_allclose(stepped, expected, rtol=1e-9, atol=1e-12)
