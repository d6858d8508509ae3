"""The runner base class: one ``filter`` contract that every baseline runner inherits."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.adaptive import AdaptiveKalmanFilter
from baselines.errors import DimensionError
from baselines.hinf import HinfFilter
from baselines.kalman_filters import KalmanFilter, PeriodicKalmanFilter, SteadyStateKalmanFilter
from baselines.luenberger import GainObserver, LuenbergerObserver
from baselines.mcv import MCVObserver
from baselines.mmae import MultipleModelFilter
from baselines.multirate import PeriodicObserver
from baselines.protocol import Estimator, Runner
from baselines.robust import RobustKalmanFilter
from baselines.window import WindowLSEstimator

RUNNERS = [
    AdaptiveKalmanFilter,
    GainObserver,
    HinfFilter,
    KalmanFilter,
    LuenbergerObserver,
    MCVObserver,
    MultipleModelFilter,
    PeriodicKalmanFilter,
    PeriodicObserver,
    RobustKalmanFilter,
    SteadyStateKalmanFilter,
    WindowLSEstimator,
]


class _Gain(Runner):
    """A scalar constant-gain observer x+ = a x + k (y - x), written only as the recursion."""

    form = "filter"
    n = p = m = 1

    def __init__(self, a: float, k: float) -> None:
        self.a, self.k = a, k
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(1)

    def step(self, y, u=None, mask=None):
        x_post = self.x + self.k * (np.asarray(y, float) - self.x) * (1.0 if mask is None else mask)
        self.x = self.a * x_post + (0.0 if u is None else np.asarray(u, float))
        return x_post

    def _filter_batch(self, ys, us, masks):
        N, T, _ = ys.shape
        out, x = np.empty((N, T, 1)), np.zeros((N, 1))
        for t in range(T):
            x = x + self.k * (ys[:, t] - x) * masks[:, t]
            out[:, t] = x
            x = self.a * x + us[:, t]
        return out


@pytest.mark.parametrize("cls", RUNNERS, ids=lambda c: c.__name__)
def test_every_runner_inherits_the_contract(cls):
    assert issubclass(cls, Runner)
    doc = cls.filter.__doc__ or ""
    # Either the base's filter, or an override that refers to it instead of restating it.
    assert cls.filter is Runner.filter or doc.startswith("As :meth:`Runner.filter`"), doc
    assert "ys : array_like" not in doc or cls.filter is Runner.filter


def test_runner_is_abstract_and_an_estimator():
    with pytest.raises(TypeError, match="abstract"):
        Runner()  # type: ignore[abstract]
    runner = _Gain(0.9, 0.5)
    assert isinstance(runner, Estimator)


def test_filter_batches_unbatches_and_validates():
    runner = _Gain(0.9, 0.5)
    rng = np.random.default_rng(0)
    ys, us = rng.normal(size=(3, 6, 1)), rng.normal(size=(3, 6, 1))
    masks = rng.random((3, 6, 1)) < 0.7
    batch = runner.filter(ys, us, masks)
    assert batch.shape == (3, 6, 1)
    for i in range(3):
        np.testing.assert_array_equal(runner.filter(ys[i], us[i], masks[i]), batch[i])
        runner.reset()
        steps = [runner.step(ys[i, k], us[i, k], masks[i, k]) for k in range(6)]
        np.testing.assert_allclose(np.array(steps), batch[i], rtol=1e-15, atol=1e-15)
    # Unsampled channels may hold NaN; defaults are zero inputs and all sampled.
    np.testing.assert_array_equal(runner.filter(np.where(masks, ys, np.nan), us, masks), batch)
    np.testing.assert_array_equal(runner.filter(ys), runner.filter(ys, np.zeros_like(us)))
    with pytest.raises(DimensionError, match=r"ys must have shape \(T, 1\) or \(N, T, 1\)"):
        runner.filter(np.zeros((6, 2)))
    with pytest.raises(ValueError, match="ys must be finite on sampled channels"):
        runner.filter(np.full((6, 1), np.nan))
