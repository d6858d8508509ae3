"""Tests of the raw-draw protocol of obsgym.noise and obsgym.sensing.

Every random model is a deterministic map of standard normals and uniforms:
``n_draws`` says how many one episode consumes and ``from_draws`` maps those of a
batch of episodes, each row on its own, with a time origin per row. These tests
pin that contract exactly (no tolerances): what ``sample`` / ``apply`` / ``masks``
consume, row independence, and per-row start times.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.errors import DimensionError
from obsgym import presets
from obsgym.draws import draw
from obsgym.excitation import GaussianInput, PRBSInput, SinusoidInput, ZeroInput
from obsgym.noise import (
    GaussianNoise,
    MixedNoise,
    MixtureNoise,
    SinusoidNoise,
    StepNoise,
    UniformNoise,
)
from obsgym.outliers import BernoulliOutliers, CompositeOutliers, NoOutliers, ScheduledOutliers
from obsgym.presets import second_order
from obsgym.scenarios import Scenario
from obsgym.sensing import SensingSchedule

NOISES = [
    GaussianNoise(),
    UniformNoise(),
    MixtureNoise(probability=0.1, scale=5.0),
    SinusoidNoise(frequency=0.3),
    SinusoidNoise(frequency=0.3, random_phase=False),
    StepNoise(switch_probability=0.2),
    MixedNoise(models=(UniformNoise(), SinusoidNoise(frequency=0.5), StepNoise())),
]
INPUTS = [
    ZeroInput(),
    GaussianInput(std=2.0),
    SinusoidInput(amplitude=1.5, frequency=0.2, random_phase=True),
    SinusoidInput(frequency=0.01),
    PRBSInput(amplitude=2.0, hold=3),
    PRBSInput(hold=1),
]
OUTLIERS = [
    NoOutliers(),
    BernoulliOutliers(0.2, 10.0),
    BernoulliOutliers(0.3, (5.0, 50.0), mode="replace", distribution="gaussian"),
    BernoulliOutliers(0.5, 3.0, distribution="fixed"),
    ScheduledOutliers(periods=(7, None), magnitudes=(-100.0, 0.0), offsets=(3, 0)),
    CompositeOutliers(ScheduledOutliers((5, 4), (8.0, -2.0)), BernoulliOutliers(0.1, 1.0)),
]


def _next_draws(gen: np.random.Generator) -> tuple[float, float]:
    return float(gen.standard_normal()), float(gen.random())


def _consumed(n_normal: int, n_uniform: int, N: int, seed: int) -> np.random.Generator:
    """A generator advanced by exactly the draws of ``N`` episodes."""
    gen = np.random.default_rng(seed)
    draw(gen, N, n_normal, n_uniform)
    return gen


@pytest.mark.parametrize("model", NOISES, ids=lambda m: m.describe())
def test_noise_sample_is_from_draws_of_exactly_n_draws(model):
    N, T, d = 3, 17, 2
    gen = np.random.default_rng(4)
    x = model.sample(gen, (N, T, d))
    kz, ku = model.n_draws(T, d)
    z, u = draw(np.random.default_rng(4), N, kz, ku)
    np.testing.assert_array_equal(x, model.from_draws(z, u, T, d))
    assert _next_draws(gen) == _next_draws(_consumed(kz, ku, N, 4))
    # Row i of a batch only depends on row i of the draws.
    for i in range(N):
        row = model.from_draws(z[i : i + 1], u[i : i + 1], T, d)
        np.testing.assert_array_equal(row[0], x[i])


@pytest.mark.parametrize("model", INPUTS, ids=lambda m: m.describe())
def test_excitation_rows_follow_their_own_start(model):
    N, T, m = 4, 11, 2
    starts = np.array([0, 1, 5, 13])
    kz, ku = model.n_draws(T, m)
    z, u = draw(np.random.default_rng(8), N, kz, ku)
    batch = model.from_draws(z, u, T, m, starts)
    assert batch.shape == (N, T, m)
    for i, s in enumerate(starts):
        gen = np.random.default_rng(100 + i)
        zi, ui = draw(gen, 1, kz, ku)
        np.testing.assert_array_equal(
            model.from_draws(z[i : i + 1], u[i : i + 1], T, m, starts[i : i + 1])[0], batch[i]
        )
        # sample() with a scalar start is from_draws of its own draws.
        seeded = model.sample(np.random.default_rng(100 + i), (1, T, m), start=int(s))
        np.testing.assert_array_equal(seeded, model.from_draws(zi, ui, T, m, starts[i : i + 1]))


def test_prbs_blocks_are_aligned_to_absolute_time_for_every_start():
    model = PRBSInput(amplitude=1.0, hold=4)
    T, starts = 10, np.arange(8)
    kz, ku = model.n_draws(T, 1)
    z, u = draw(np.random.default_rng(0), len(starts), kz, ku)
    out = model.from_draws(z, u, T, 1, starts)[..., 0]
    for i, s in enumerate(starts):
        k = s + np.arange(T)
        for t in range(1, T):  # a level changes only where a block begins
            if k[t] % 4 != 0:
                assert out[i, t] == out[i, t - 1]


@pytest.mark.parametrize("model", OUTLIERS, ids=lambda m: m.describe())
def test_outlier_rows_follow_their_own_start(model):
    N, T, p = 4, 30, 2
    rng = np.random.default_rng(3)
    y = rng.standard_normal((N, T, p))
    mask = rng.random((N, T, p)) < 0.8
    starts = np.array([0, 2, 9, 40])
    kz, ku = model.n_draws(T, p)
    z, u = draw(np.random.default_rng(5), N, kz, ku)
    y_out, flags = model.from_draws(z, u, y, mask, starts)
    assert not (flags & ~mask).any()
    np.testing.assert_array_equal(y_out[~flags], y[~flags])
    for i, s in enumerate(starts):
        gen = np.random.default_rng(50 + i)
        ref = model.apply(gen, y[i : i + 1], mask[i : i + 1], start=int(s))
        zi, ui = draw(np.random.default_rng(50 + i), 1, kz, ku)
        got = model.from_draws(zi, ui, y[i : i + 1], mask[i : i + 1], starts[i : i + 1])
        np.testing.assert_array_equal(ref[0], got[0])
        np.testing.assert_array_equal(ref[1], got[1])
        assert _next_draws(gen) == _next_draws(_consumed(kz, ku, 1, 50 + i))
        row = model.from_draws(
            z[i : i + 1], u[i : i + 1], y[i : i + 1], mask[i : i + 1], starts[i : i + 1]
        )
        np.testing.assert_array_equal(row[0][0], y_out[i])


def test_scheduled_outliers_fall_at_absolute_times():
    model = ScheduledOutliers(periods=(10,), magnitudes=(5.0,), offsets=(3,))
    y = np.zeros((3, 12, 1))
    mask = np.ones_like(y, dtype=bool)
    starts = np.array([0, 3, 95])
    y_out, flags = model.from_draws(np.zeros((3, 0)), np.zeros((3, 0)), y, mask, starts)
    times = [(starts[i] + np.flatnonzero(flags[i, :, 0])).tolist() for i in range(3)]
    assert times == [[3], [3, 13], [103]]
    # Signs alternate with the index of the outlier: k = 3 is the first (+), 103 the 11th (+).
    assert y_out[2, 8, 0] == 5.0 and y_out[1, 10, 0] == -5.0


def test_outlier_channel_count_is_checked_when_the_scenario_is_built():
    bad = ScheduledOutliers(periods=(5, 5, 5), magnitudes=(1.0, 1.0, 1.0))
    with pytest.raises(DimensionError, match="3 channels"):
        Scenario(plant=second_order(), outliers=bad)
    with pytest.raises(DimensionError, match="magnitude must have one entry per output"):
        Scenario(plant=second_order(), outliers=BernoulliOutliers(0.1, (1.0, 2.0)))


@pytest.mark.parametrize("dropout", [0.0, 0.3])
def test_masks_from_draws_per_row_start(dropout):
    sched = SensingSchedule((2, 3), offsets=(1, 0), dropout=dropout)
    plain = SensingSchedule((2, 3), offsets=(1, 0))
    T, starts = 13, np.array([0, 1, 4, 7, 100])
    ku = sched.n_draws(T)
    assert ku == (T * 2 if dropout else 0)
    u = np.random.default_rng(1).random((len(starts), ku))
    batch = sched.masks_from_draws(u, T, starts)
    for i, s in enumerate(starts):
        schedule = plain.masks(T, start=int(s))
        assert not (batch[i] & ~schedule).any()  # dropout only removes samples
        row = sched.masks_from_draws(u[i : i + 1], T, starts[i : i + 1])[0]
        np.testing.assert_array_equal(row, batch[i])
        gen = np.random.default_rng(9)
        seeded = sched.masks(T, rng=gen if dropout else None, start=int(s))
        ui = np.random.default_rng(9).random((1, ku))
        np.testing.assert_array_equal(seeded, sched.masks_from_draws(ui, T, starts[i : i + 1])[0])
    if not dropout:
        assert all((batch[i] == plain.masks(T, start=int(s))).all() for i, s in enumerate(starts))
    else:
        rate = 1.0 - batch.sum() / sum(plain.masks(T, start=int(s)).sum() for s in starts)
        assert 0.1 < rate < 0.5  # about 0.3 of 45 scheduled samples


@pytest.mark.parametrize("name", presets.scenario_names())
def test_generate_each_row_is_generate_of_its_generator(name):
    sc = presets.scenario(name).replace(horizon=40)
    seeds = (11, 12, 13)
    batch = sc.generate_each([np.random.default_rng(s) for s in seeds])
    for i, s in enumerate(seeds):
        one = sc.generate(np.random.default_rng(s), 1)
        for field in ("mask", "outliers", "w", "v", "start"):
            np.testing.assert_array_equal(getattr(batch, field)[i], getattr(one, field)[0])
        for field in (
            "x",
            "u",
            "y",
            "y_clean",
        ):  # recursions in blocks of another size (u: feedback)
            np.testing.assert_allclose(
                getattr(batch, field)[i], getattr(one, field)[0], rtol=1e-12, atol=1e-12
            )


def test_random_starts_cover_their_range():
    sc = presets.scenario("outlier")
    assert sc.random_start > 1
    ep = sc.generate(np.random.default_rng(0), 400, horizon=5)
    assert ep.start.min() >= 0 and ep.start.max() <= sc.random_start - 1
    assert len(np.unique(ep.start)) > min(100, sc.random_start // 2)


@pytest.mark.parametrize("name", presets.scenario_names())
@pytest.mark.parametrize("horizon", [None, 17])
def test_scenario_n_draws_is_what_an_episode_consumes(name, horizon):
    sc = presets.scenario(name)
    n_normal, n_uniform = sc.n_draws(horizon)
    assert n_normal + n_uniform > 0
    rng, ref = np.random.default_rng(5), np.random.default_rng(5)
    sc.generate(rng, 1, horizon=horizon)
    draw(ref, 1, n_normal, n_uniform)
    assert rng.bit_generator.state == ref.bit_generator.state


def test_scenario_n_draws_rejects_a_bad_horizon():
    with pytest.raises(ValueError, match="horizon"):
        presets.scenario("lti").n_draws(0)
