"""Tests of obsgym.sensing.SensingSchedule."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from obsgym.sensing import MAX_FRAME_PERIOD, SensingSchedule


def test_okajima_schedule_base_masks():
    sched = SensingSchedule(periods=(2, 6))
    assert sched.p == 2 and sched.period == 6
    expected = np.array(
        [[1, 1], [0, 0], [1, 0], [0, 0], [1, 0], [0, 0]],
        dtype=bool,
    )
    np.testing.assert_array_equal(sched.base_masks(), expected)
    assert sched.base_masks().dtype == np.bool_


def test_period_is_lcm_and_offsets_shift_phase():
    sched = SensingSchedule(periods=(4, 6, 1), offsets=(1, 5, 0))
    assert sched.period == 12
    base = sched.base_masks()
    assert base.shape == (12, 3)
    assert np.flatnonzero(base[:, 0]).tolist() == [1, 5, 9]
    assert np.flatnonzero(base[:, 1]).tolist() == [5, 11]
    assert base[:, 2].all()


def test_every_step():
    sched = SensingSchedule.every_step(3)
    assert sched.periods == (1, 1, 1) and sched.offsets == (0, 0, 0)
    assert sched.period == 1 and sched.is_single_rate and not sched.has_dropout
    assert sched.masks(5).all()
    assert sched.describe() == "every step"
    with pytest.raises(ValueError, match="p must be an integer >= 1"):
        SensingSchedule.every_step(0)


def test_masks_tile_the_frame_over_time_and_episodes():
    sched = SensingSchedule(periods=(10, 1))  # GPS every 10 steps, wheel every step
    masks = sched.masks(35)
    assert masks.shape == (35, 2)
    assert np.flatnonzero(masks[:, 0]).tolist() == [0, 10, 20, 30]
    assert masks[:, 1].all()
    shifted = sched.masks(12, start=7)
    assert np.flatnonzero(shifted[:, 0]).tolist() == [3]  # k = 10
    batch = sched.masks(20, n_episodes=4, start=3)
    assert batch.shape == (4, 20, 2)
    np.testing.assert_array_equal(batch, np.broadcast_to(sched.masks(20, start=3), (4, 20, 2)))
    batch[0, 0, 0] = not batch[0, 0, 0]  # a writeable copy, not a broadcast view
    assert sched.masks(0).shape == (0, 2)


def test_dropout_rate_within_tolerance_and_only_on_scheduled_samples():
    sched = SensingSchedule(periods=(1, 3), dropout=(0.2, 0.5))
    assert sched.has_dropout and sched.dropout_rates == (0.2, 0.5)
    rng = np.random.default_rng(123)
    N, T = 200, 300
    masks = sched.masks(T, rng=rng, n_episodes=N)
    base = np.broadcast_to(dataclasses.replace(sched, dropout=0.0).masks(T), masks.shape)
    assert not np.any(masks & ~base)  # dropout never adds a sample
    for i, rate in enumerate((0.2, 0.5)):
        scheduled = base[..., i].sum()
        lost = (base[..., i] & ~masks[..., i]).sum() / scheduled
        # Binomial: 5 standard deviations with a fixed seed.
        tol = 5 * math.sqrt(rate * (1 - rate) / scheduled)
        assert abs(lost - rate) < tol, (i, lost, rate, tol)
    # Episodes draw their own dropout.
    assert not np.array_equal(masks[0], masks[1])


def test_dropout_determinism_and_rng_requirement():
    sched = SensingSchedule(periods=(2, 1), dropout=0.3)
    a = sched.masks(50, rng=np.random.default_rng(7))
    b = sched.masks(50, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)
    with pytest.raises(
        ValueError, match=r"rng must be a numpy\.random\.Generator when dropout > 0"
    ):
        sched.masks(10)
    with pytest.raises(TypeError, match=r"rng must be a numpy\.random\.Generator"):
        sched.masks(10, rng=np.random.RandomState(0))
    # Without dropout the rng is not needed, and not consumed.
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    SensingSchedule(periods=(2, 1)).masks(10, rng=rng)
    assert rng.bit_generator.state == state


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"periods": (2, 0)}, ValueError, r"periods must be a non-empty tuple of integers >= 1"),
        ({"periods": (-1,)}, ValueError, r"periods must be a non-empty tuple of integers >= 1"),
        ({"periods": ()}, ValueError, r"periods must be a non-empty tuple"),
        ({"periods": (2.5,)}, TypeError, r"periods must be a non-empty tuple of integers"),
        ({"periods": 3}, TypeError, r"periods must be a non-empty tuple of integers"),
        ({"periods": (True,)}, TypeError, r"periods must be"),
        ({"periods": (2, 6), "offsets": (0, 6)}, ValueError, r"offsets\[1\] = 6 with period 6"),
        ({"periods": (2,), "offsets": (-1,)}, ValueError, r"0 <= offset < period"),
        ({"periods": (2, 6), "offsets": (0,)}, ValueError, r"offsets must have one entry"),
        (
            {"periods": (2,), "dropout": 1.0},
            ValueError,
            r"dropout must be a probability in \[0, 1\); got 1\.0",
        ),
        ({"periods": (2,), "dropout": -0.1}, ValueError, r"dropout must be a probability"),
        ({"periods": (2,), "dropout": "high"}, TypeError, r"dropout must be a probability"),
        ({"periods": (2, 3), "dropout": (0.1,)}, ValueError, r"dropout must be a float or"),
        ({"periods": (2, 3), "dropout": (0.1, 1.5)}, ValueError, r"dropout must be a probability"),
    ],
)
def test_bad_schedules_raise(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        SensingSchedule(**kwargs)


def test_bad_mask_arguments_raise():
    sched = SensingSchedule(periods=(2,))
    with pytest.raises(ValueError, match="T must be an integer >= 0"):
        sched.masks(-1)
    with pytest.raises(ValueError, match="start must be an integer >= 0"):
        sched.masks(5, start=-2)
    with pytest.raises(ValueError, match="n_episodes must be an integer >= 1"):
        sched.masks(5, n_episodes=0)


def test_value_semantics_pickle_and_describe():
    a = SensingSchedule(periods=[2, 6])  # lists are normalised to tuples
    b = SensingSchedule(periods=(2, 6), offsets=(0, 0))
    assert a == b and hash(a) == hash(b)
    assert a.periods == (2, 6)
    assert pickle.loads(pickle.dumps(a)) == a
    assert repr(a) == "SensingSchedule(periods=(2, 6), offsets=(0, 0), dropout=0.0)"
    assert a.describe() == "periods (2, 6)"
    mixed = SensingSchedule(periods=(10, 1), dropout=(0.1, 0.0))
    assert mixed.describe() == "periods (10, 1), dropout (10%, 0%)"


@st.composite
def schedules(draw):
    p = draw(st.integers(1, 4))
    periods = tuple(
        draw(
            st.lists(st.integers(1, 12), min_size=p, max_size=p).filter(
                lambda per: math.lcm(*per) <= MAX_FRAME_PERIOD
            )
        )
    )
    offsets = tuple(draw(st.integers(0, per - 1)) for per in periods)
    return SensingSchedule(periods=periods, offsets=offsets)


@settings(max_examples=150, deadline=None)
@given(sched=schedules(), T=st.integers(0, 80), start=st.integers(0, 500))
def test_masks_property(sched, T, start):
    masks = sched.masks(T, start=start)
    assert masks.shape == (T, sched.p) and masks.dtype == np.bool_
    k = start + np.arange(T)
    for i, (per, off) in enumerate(zip(sched.periods, sched.offsets)):
        np.testing.assert_array_equal(masks[:, i], (k - off) % per == 0)
    base = sched.base_masks()
    assert base.shape == (sched.period, sched.p)
    # Tiling: the masks are the frame indexed by k mod M.
    np.testing.assert_array_equal(masks, base[k % sched.period])
    # Each sensor is sampled exactly once per period within one frame.
    np.testing.assert_array_equal(base.sum(axis=0), [sched.period // per for per in sched.periods])
    # Shifting the start by a whole frame changes nothing.
    np.testing.assert_array_equal(sched.masks(T, start=start + sched.period), masks)
