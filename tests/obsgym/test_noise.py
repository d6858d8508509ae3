"""Tests of obsgym.noise: unit noise, outlier models and excitation inputs.

Monte-Carlo checks use fixed seeds and tolerances of about five standard errors of
the estimated statistic (stated per model below).
"""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from baselines.errors import DimensionError
from obsgym.excitation import Excitation, GaussianInput, PRBSInput, SinusoidInput, ZeroInput
from obsgym.noise import (
    GaussianNoise,
    MixtureNoise,
    NoiseModel,
    SinusoidNoise,
    StepNoise,
    UniformNoise,
    noise_covariance_sqrt,
)
from obsgym.outliers import (
    BernoulliOutliers,
    CompositeOutliers,
    NoOutliers,
    OutlierModel,
    ScheduledOutliers,
    mcv_paper_outliers,
)
from obsgym.sensing import SensingSchedule

SHAPE = (200, 500, 2)  # n = 200 000 entries
N_ENTRIES = math.prod(SHAPE)
SE = 1.0 / math.sqrt(N_ENTRIES)  # standard error of a mean of iid unit-variance entries


# model, tolerance on the mean, on the variance, on the cross-channel correlation.
# iid models: 5 SE (variance: 5 sqrt((kurtosis - 1) / n)). Step noise: the flip
# probability 0.05 gives an integrated autocorrelation time of 19 samples, so its
# standard error is sqrt(19) SE; its entries are +-1, so its variance is 1 - mean^2.
# Sinusoid: time averages over 500 samples are within 1 / (500 sin 0.42) of the
# ensemble values; its channels correlate by cos(phase difference) per episode, so
# the correlation averages only over the 200 episodes (SE 1 / sqrt(400)).
STAT_CASES = [
    (GaussianNoise(), 5 * SE, 5 * math.sqrt(2) * SE, 5 * SE),
    (UniformNoise(), 5 * SE, 5 * math.sqrt(0.8) * SE, 5 * SE),
    (MixtureNoise(probability=0.05, scale=10.0), 5 * SE, 5 * math.sqrt(42) * SE, 5 * SE),
    (SinusoidNoise(frequency=0.42), 5 * SE, 0.01, 5 / math.sqrt(400)),
    (StepNoise(switch_probability=0.05), 5 * math.sqrt(19) * SE, 0.01, 5 * math.sqrt(19) * SE),
]


@pytest.mark.parametrize(("model", "mean_tol", "var_tol", "corr_tol"), STAT_CASES)
def test_unit_noise_moments(model, mean_tol, var_tol, corr_tol):
    x = model.sample(np.random.default_rng(2024), SHAPE)
    assert x.shape == SHAPE and x.dtype == np.float64
    assert abs(x.mean()) < mean_tol
    assert abs(x.var() - 1.0) < var_tol
    corr = np.corrcoef(x[..., 0].ravel(), x[..., 1].ravel())[0, 1]
    assert abs(corr) < corr_tol
    assert model.gaussian is isinstance(model, GaussianNoise)
    assert isinstance(model, NoiseModel)


@pytest.mark.parametrize(("model", "mean_tol", "var_tol", "corr_tol"), STAT_CASES)
def test_unit_noise_is_deterministic_for_a_seed(model, mean_tol, var_tol, corr_tol):
    a = model.sample(np.random.default_rng(5), (3, 40, 2))
    b = model.sample(np.random.default_rng(5), (3, 40, 2))
    np.testing.assert_array_equal(a, b)
    assert model.sample(np.random.default_rng(5), (0, 4, 2)).shape == (0, 4, 2)
    assert model.sample(np.random.default_rng(5), (2, 0, 1)).shape == (2, 0, 1)


def test_gaussian_has_gaussian_mass_within_one_sigma():
    x = GaussianNoise().sample(np.random.default_rng(1), SHAPE)
    frac = np.mean(np.abs(x) < 1.0)
    # Binomial standard error sqrt(0.68 * 0.32 / n) ~ 0.001.
    assert abs(frac - 0.682689) < 0.006
    u = UniformNoise().sample(np.random.default_rng(1), SHAPE)
    assert abs(np.mean(np.abs(u) < 1.0) - 1.0 / math.sqrt(3.0)) < 0.006


def test_bounded_noises_are_bounded_and_reach_their_bounds():
    rng = np.random.default_rng(3)
    u = UniformNoise().sample(rng, SHAPE)
    assert np.abs(u).max() <= math.sqrt(3.0)
    assert np.abs(u).max() > 0.999 * math.sqrt(3.0)
    s = SinusoidNoise(frequency=0.42).sample(rng, SHAPE)
    assert np.abs(s).max() <= math.sqrt(2.0) + 1e-12
    assert np.abs(s).max() > 0.999 * math.sqrt(2.0)
    step = StepNoise().sample(rng, SHAPE)
    assert set(np.unique(step).tolist()) == {-1.0, 1.0}


def test_sinusoid_frequency_phase_and_ensemble_moments():
    model = SinusoidNoise(frequency=0.42)
    x = model.sample(np.random.default_rng(0), (4000, 20, 1))
    # Each entry: zero mean (SE 1/sqrt(4000)), unit variance (SE sqrt(0.5/4000)), per step.
    assert np.all(np.abs(x.mean(axis=0)) < 5 / math.sqrt(4000))
    assert np.all(np.abs(x.var(axis=0) - 1.0) < 5 * math.sqrt(0.5 / 4000))
    # One trajectory is a pure sinusoid at the given frequency.
    traj = model.sample(np.random.default_rng(1), (1, 1024, 1))[0, :, 0]
    peak = np.argmax(np.abs(np.fft.rfft(traj))) * 2 * np.pi / 1024
    assert abs(peak - 0.42) <= 2 * np.pi / 1024
    phase = np.arcsin(np.clip(traj[0] / math.sqrt(2.0), -1, 1))
    candidates = [phase, np.pi - phase]
    assert (
        min(
            np.max(np.abs(math.sqrt(2.0) * np.sin(0.42 * np.arange(1024) + c) - traj))
            for c in candidates
        )
        < 1e-9
    )
    # Fixed phase: exactly sqrt(2) sin(f k), the same in every entry.
    fixed = SinusoidNoise(frequency=0.3, random_phase=False).sample(None, (2, 50, 3))
    np.testing.assert_allclose(fixed[1, :, 2], math.sqrt(2.0) * np.sin(0.3 * np.arange(50)))
    np.testing.assert_array_equal(fixed[0], fixed[1])


def test_step_noise_switching_statistics():
    p = 0.05
    x = StepNoise(switch_probability=p).sample(np.random.default_rng(9), SHAPE)
    switched = np.mean(x[:, 1:] != x[:, :-1])
    n = SHAPE[0] * (SHAPE[1] - 1) * SHAPE[2]
    assert abs(switched - p) < 5 * math.sqrt(p * (1 - p) / n)
    lag1 = np.mean(x[:, 1:] * x[:, :-1])
    assert abs(lag1 - (1 - 2 * p)) < 5 * 2 * math.sqrt(p * (1 - p) / n)
    assert np.all(StepNoise(0.0).sample(np.random.default_rng(0), (3, 30, 2)).std(axis=1) == 0)
    alt = StepNoise(1.0).sample(np.random.default_rng(0), (1, 6, 1))[0, :, 0]
    np.testing.assert_array_equal(alt[1:], -alt[:-1])


@pytest.mark.parametrize(
    ("factory", "exc", "match"),
    [
        (lambda: SinusoidNoise(frequency=0.0), ValueError, r"frequency must be a finite real"),
        (lambda: SinusoidNoise(frequency=4.0), ValueError, r"frequency must be in \(0, pi\]"),
        (
            lambda: SinusoidNoise(frequency=np.pi, random_phase=False),
            ValueError,
            r"frequency must be < pi when random_phase is False",
        ),
        (lambda: SinusoidNoise(frequency=0.1, random_phase=1), TypeError, r"random_phase must"),
        (
            lambda: StepNoise(1.5),
            ValueError,
            r"switch_probability must be a probability in \[0, 1\]",
        ),
        (lambda: MixtureNoise(scale=0.0), ValueError, r"scale must be a finite real number > 0"),
        (lambda: MixtureNoise(probability=-0.1), ValueError, r"probability must be a probability"),
    ],
)
def test_noise_models_reject_bad_parameters(factory, exc, match):
    with pytest.raises(exc, match=match):
        factory()


def test_noise_sample_rejects_bad_shape_and_rng():
    with pytest.raises(DimensionError, match=r"shape must be a tuple of 3 integers >= 0"):
        GaussianNoise().sample(np.random.default_rng(0), (2, 3))
    with pytest.raises(DimensionError, match=r"shape must be a tuple of 3 integers >= 0"):
        UniformNoise().sample(np.random.default_rng(0), (2, -3, 1))
    with pytest.raises(TypeError, match=r"rng must be a numpy\.random\.Generator"):
        GaussianNoise().sample(np.random.RandomState(0), (1, 2, 1))
    with pytest.raises(TypeError, match=r"rng must be a numpy\.random\.Generator"):
        SinusoidNoise(0.2).sample(None, (1, 2, 1))  # random phase needs an rng


def test_noise_covariance_sqrt():
    rng = np.random.default_rng(0)
    M = rng.standard_normal((4, 2))
    Q = M @ M.T  # rank 2, singular
    S = noise_covariance_sqrt(Q)
    np.testing.assert_allclose(S, S.T, atol=1e-14)
    np.testing.assert_allclose(S @ S, Q, atol=1e-12)
    assert np.linalg.eigvalsh(S)[0] > -1e-12
    np.testing.assert_allclose(noise_covariance_sqrt(4.0), [[2.0]])
    # Scaling unit noise by S.T gives covariance Q (SE of a covariance entry ~ |Q| / sqrt(n)).
    e = GaussianNoise().sample(rng, (100, 1000, 4))
    w = (e @ S.T).reshape(-1, 4)
    np.testing.assert_allclose(np.cov(w.T), Q, atol=5 * np.abs(Q).max() * math.sqrt(2 / 1e5))
    with pytest.raises(ValueError, match="R must be positive semidefinite"):
        noise_covariance_sqrt([[1.0, 0.0], [0.0, -1.0]], name="R")
    with pytest.raises(ValueError, match="Q must be symmetric"):
        noise_covariance_sqrt([[1.0, 0.5], [0.0, 1.0]])


# ---------------------------------------------------------------------------
# Outliers
# ---------------------------------------------------------------------------


def _measurements(N=50, T=400, periods=(1, 3), seed=0):
    rng = np.random.default_rng(seed)
    mask = SensingSchedule(periods=periods).masks(T, n_episodes=N)
    y = np.where(mask, rng.standard_normal((N, T, len(periods))), 0.0)
    return y, mask


def test_no_outliers_returns_a_copy():
    y, mask = _measurements()
    out, flags = NoOutliers().apply(np.random.default_rng(0), y, mask)
    np.testing.assert_array_equal(out, y)
    assert out is not y and not np.shares_memory(out, y)
    assert flags.dtype == np.bool_ and not flags.any()


@pytest.mark.parametrize("mode", ["additive", "replace"])
@pytest.mark.parametrize("distribution", ["uniform", "gaussian", "fixed"])
def test_bernoulli_outliers_only_on_sampled_channels(mode, distribution):
    y, mask = _measurements()
    y_before = y.copy()
    prob, mag = 0.1, 20.0
    model = BernoulliOutliers(prob, mag, mode=mode, distribution=distribution)
    out, flags = model.apply(np.random.default_rng(1), y, mask)
    np.testing.assert_array_equal(y, y_before)  # input untouched
    assert not np.any(flags & ~mask)  # only sampled entries
    np.testing.assert_array_equal(out[~flags], y[~flags])  # nothing else changed
    n_sampled = mask.sum()
    rate = flags.sum() / n_sampled
    assert abs(rate - prob) < 5 * math.sqrt(prob * (1 - prob) / n_sampled)
    value = out[flags] if mode == "replace" else out[flags] - y[flags]
    if distribution == "fixed":
        np.testing.assert_allclose(np.abs(value), mag)
    elif distribution == "uniform":
        assert np.abs(value).max() <= mag
        assert abs(np.abs(value).mean() - mag / 2) < 5 * mag / math.sqrt(12 * value.size)
    else:
        assert abs(value.std() - mag) < 5 * mag / math.sqrt(2 * value.size)
    # Random sign: both signs, roughly half each.
    assert abs(np.mean(value > 0) - 0.5) < 5 * 0.5 / math.sqrt(value.size)


def test_bernoulli_outliers_per_channel_magnitude_and_errors():
    y, mask = _measurements(periods=(1, 1))
    model = BernoulliOutliers(0.2, (100.0, 1.0), mode="replace", distribution="fixed")
    out, flags = model.apply(np.random.default_rng(0), y, mask)
    np.testing.assert_allclose(np.abs(out[..., 0][flags[..., 0]]), 100.0)
    np.testing.assert_allclose(np.abs(out[..., 1][flags[..., 1]]), 1.0)
    with pytest.raises(DimensionError, match=r"magnitude must have one entry per output channel"):
        BernoulliOutliers(0.2, (1.0, 2.0, 3.0)).apply(np.random.default_rng(0), y, mask)
    with pytest.raises(ValueError, match=r"probability must be a probability in \[0, 1\]"):
        BernoulliOutliers(1.5, 1.0)
    with pytest.raises(ValueError, match=r"magnitude must be a finite real number > 0"):
        BernoulliOutliers(0.1, -1.0)
    with pytest.raises(ValueError, match=r"mode must be one of 'additive', 'replace'; got 'add'"):
        BernoulliOutliers(0.1, 1.0, mode="add")
    with pytest.raises(ValueError, match=r"distribution must be one of"):
        BernoulliOutliers(0.1, 1.0, distribution="cauchy")
    with pytest.raises(TypeError, match=r"rng must be a numpy\.random\.Generator"):
        BernoulliOutliers(0.1, 1.0).apply(None, y, mask)


def test_scheduled_outliers_times_and_alternating_signs():
    T = 700
    y = np.zeros((2, T, 2))
    mask = np.ones_like(y, dtype=bool)
    model = ScheduledOutliers(periods=(200, 30), magnitudes=(100.0, 80.0))
    out, flags = model.apply(None, y, mask)
    times0 = np.flatnonzero(flags[0, :, 0])
    times1 = np.flatnonzero(flags[0, :, 1])
    assert times0.tolist() == [0, 200, 400, 600]
    assert times1.tolist() == list(range(0, T, 30))
    assert out[0, times0, 0].tolist() == [100.0, -100.0, 100.0, -100.0]
    np.testing.assert_array_equal(out[0, times1, 1], 80.0 * (-1.0) ** np.arange(times1.size))
    np.testing.assert_array_equal(out[1], out[0])  # deterministic: same in every episode
    assert np.count_nonzero(out) == 2 * (times0.size + times1.size)


def test_scheduled_outliers_start_offsets_mask_and_additive():
    model = ScheduledOutliers(
        periods=(10, None), magnitudes=(5.0, 1.0), offsets=(3, 0), mode="additive"
    )
    y = np.ones((1, 40, 2))
    mask = np.ones_like(y, dtype=bool)
    mask[0, 13, 0] = False  # the second outlier (k = 13) falls on an unsampled step
    out, flags = model.apply(None, y, mask, start=0)
    assert np.flatnonzero(flags[0, :, 0]).tolist() == [3, 23, 33]
    assert out[0, [3, 23, 33], 0].tolist() == [6.0, 6.0, -4.0]  # signs +, (-), +, -
    assert out[0, 13, 0] == 1.0 and not flags[0, :, 1].any()
    # Time index k = start + t: the same pattern, shifted.
    shifted, sflags = model.apply(None, np.ones((1, 20, 2)), np.ones((1, 20, 2), bool), start=20)
    assert np.flatnonzero(sflags[0, :, 0]).tolist() == [3, 13]
    assert shifted[0, [3, 13], 0].tolist() == [6.0, -4.0]  # k = 23, 33
    values, due = model.schedule(40)
    assert np.flatnonzero(due[:, 0]).tolist() == [3, 13, 23, 33]
    assert values[[3, 13, 23, 33], 0].tolist() == [5.0, -5.0, 5.0, -5.0]
    steady = ScheduledOutliers(periods=(5,), magnitudes=(2.0,), alternate_sign=False)
    assert set(steady.schedule(30)[0][:, 0].tolist()) == {0.0, 2.0}


def test_scheduled_outliers_only_on_sampled_channels_of_a_multirate_schedule():
    y, mask = _measurements(N=3, T=120, periods=(2, 6))
    model = ScheduledOutliers(periods=(7, 5), magnitudes=(50.0, 40.0))
    out, flags = model.apply(None, y, mask)
    assert not np.any(flags & ~mask)
    values, due = model.schedule(120)
    np.testing.assert_array_equal(flags, due[None] & mask)
    np.testing.assert_array_equal(out[flags], np.broadcast_to(values, out.shape)[flags])


def test_scheduled_outliers_errors():
    with pytest.raises(ValueError, match=r"periods must be a tuple of \(int >= 1 or None\)"):
        ScheduledOutliers(periods=(0,), magnitudes=(1.0,))
    with pytest.raises(TypeError, match=r"periods must be a tuple"):
        ScheduledOutliers(periods=(2.5,), magnitudes=(1.0,))
    with pytest.raises(ValueError, match=r"magnitudes must have one entry per channel \(2\)"):
        ScheduledOutliers(periods=(2, 3), magnitudes=(1.0,))
    with pytest.raises(ValueError, match=r"offsets must be an integer >= 0"):
        ScheduledOutliers(periods=(2,), magnitudes=(1.0,), offsets=(-1,))
    with pytest.raises(ValueError, match=r"offsets must have one entry per channel"):
        ScheduledOutliers(periods=(2,), magnitudes=(1.0,), offsets=(0, 1))
    with pytest.raises(ValueError, match=r"magnitudes must be a finite real number"):
        ScheduledOutliers(periods=(2,), magnitudes=(np.inf,))
    model = ScheduledOutliers(periods=(2, 3), magnitudes=(1.0, 1.0))
    with pytest.raises(DimensionError, match=r"y must have 2 channels"):
        model.apply(None, np.zeros((1, 5, 3)), np.ones((1, 5, 3), bool))
    with pytest.raises(DimensionError, match=r"mask must have the shape of y"):
        model.apply(None, np.zeros((1, 5, 2)), np.ones((1, 4, 2), bool))
    with pytest.raises(DimensionError, match=r"y must have shape \(N, T, p\)"):
        model.apply(None, np.zeros((5, 2)), np.ones((5, 2), bool))
    with pytest.raises(ValueError, match=r"mask must be boolean"):
        model.apply(None, np.zeros((1, 5, 2)), np.full((1, 5, 2), 2))
    with pytest.raises(ValueError, match=r"start must be an integer >= 0"):
        model.apply(None, np.zeros((1, 5, 2)), np.ones((1, 5, 2), bool), start=-1)


def test_mcv_paper_outliers_match_the_authors_script():
    model = mcv_paper_outliers()
    values, due = model.schedule(601)
    # MATLAB k = 200, 400, 600 -> our 199, 399, 599 with -100, +100, -100.
    assert np.flatnonzero(due[:, 0]).tolist() == [199, 399, 599]
    assert values[[199, 399, 599], 0].tolist() == [-100.0, 100.0, -100.0]
    # MATLAB k = 5, 35, 65 ... -> our 4, 34, 64 ... with +80, -80, ...
    times = np.flatnonzero(due[:, 1])
    assert times[:3].tolist() == [4, 34, 64] and times[-1] == 574
    np.testing.assert_array_equal(values[times, 1], 80.0 * (-1.0) ** np.arange(times.size))
    with_zeros = mcv_paper_outliers(include_zero_samples=True)
    y = np.ones((1, 601, 2))
    out, flags = with_zeros.apply(None, y, np.ones_like(y, dtype=bool))
    assert np.flatnonzero(flags[0, :, 0]).tolist() == [99, 199, 299, 399, 499, 599]
    assert out[0, [99, 299, 499], 0].tolist() == [0.0, 0.0, 0.0]


def test_composite_outliers_union_and_order():
    y = np.zeros((1, 60, 1))
    mask = np.ones_like(y, dtype=bool)
    first = ScheduledOutliers(periods=(10,), magnitudes=(1.0,), alternate_sign=False)
    second = ScheduledOutliers(periods=(15,), magnitudes=(2.0,), alternate_sign=False)
    out, flags = CompositeOutliers(first, second).apply(None, y, mask)
    assert np.flatnonzero(flags[0, :, 0]).tolist() == [0, 10, 15, 20, 30, 40, 45, 50]
    assert out[0, 30, 0] == 2.0 and out[0, 10, 0] == 1.0  # the later replace wins
    rand = BernoulliOutliers(0.5, 3.0, mode="additive")
    out2, flags2 = CompositeOutliers(first, rand).apply(np.random.default_rng(0), y, mask)
    assert flags2[0, ::10, 0].all() and flags2.sum() > 6
    random_only = flags2.copy()
    random_only[0, ::10, 0] = False
    assert random_only.any() and np.abs(out2[random_only]).max() <= 3.0
    assert CompositeOutliers().apply(None, y, mask)[1].sum() == 0
    with pytest.raises(TypeError, match="models must be OutlierModel instances"):
        CompositeOutliers(first, "bernoulli")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------
# Excitation
# ---------------------------------------------------------------------------


def test_zero_and_sinusoid_inputs():
    assert not ZeroInput().sample(None, (2, 5, 3)).any()
    u = SinusoidInput(amplitude=2.0, frequency=0.01, phase=0.3).sample(None, (2, 50, 1), start=7)
    k = 7 + np.arange(50)
    np.testing.assert_allclose(u[0, :, 0], 2.0 * np.sin(0.01 * k + 0.3), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(u[0], u[1])
    rnd = SinusoidInput(random_phase=True).sample(np.random.default_rng(0), (3, 100, 2))
    assert np.abs(rnd).max() <= 1.0
    assert not np.allclose(rnd[0], rnd[1])
    # MCV paper input u = sin(0.01 k).
    np.testing.assert_allclose(
        SinusoidInput().sample(None, (1, 4, 1))[0, :, 0], np.sin(0.01 * np.arange(4))
    )


def test_gaussian_and_prbs_inputs():
    rng = np.random.default_rng(4)
    u = GaussianInput(std=0.5).sample(rng, (100, 1000, 1))
    assert abs(u.std() - 0.5) < 5 * 0.5 / math.sqrt(2 * u.size)
    assert abs(u.mean()) < 5 * 0.5 / math.sqrt(u.size)
    prbs = PRBSInput(amplitude=2.0, hold=5).sample(rng, (200, 23, 2), start=3)
    assert set(np.unique(prbs).tolist()) == {-2.0, 2.0}
    # Blocks aligned to absolute time: k = 3, 4 | 5..9 | 10..14 | 15..19 | 20..24.
    for lo, hi in ((0, 2), (2, 7), (7, 12), (12, 17), (17, 22)):
        assert np.all(prbs[:, lo:hi] == prbs[:, lo : lo + 1])
    assert abs(np.mean(prbs > 0) - 0.5) < 0.05
    assert PRBSInput().sample(rng, (2, 0, 1)).shape == (2, 0, 1)


@pytest.mark.parametrize(
    ("factory", "exc", "match"),
    [
        (lambda: PRBSInput(hold=0), ValueError, r"hold must be an integer >= 1"),
        (lambda: PRBSInput(amplitude=-1.0), ValueError, r"amplitude must be a finite real"),
        (lambda: SinusoidInput(frequency=4.0), ValueError, r"frequency must be in \[0, pi\]"),
        (lambda: SinusoidInput(phase=np.nan), ValueError, r"phase must be a finite real"),
        (lambda: GaussianInput(std=-1.0), ValueError, r"std must be a finite real number >= 0"),
    ],
)
def test_excitations_reject_bad_parameters(factory, exc, match):
    with pytest.raises(exc, match=match):
        factory()


def test_excitation_sample_errors():
    with pytest.raises(ValueError, match=r"start must be an integer >= 0"):
        SinusoidInput().sample(None, (1, 3, 1), start=-1)
    with pytest.raises(TypeError, match=r"rng must be a numpy\.random\.Generator"):
        GaussianInput().sample(None, (1, 3, 1))
    with pytest.raises(DimensionError, match=r"shape must be a tuple of 3 integers"):
        ZeroInput().sample(None, (3, 1))


# ---------------------------------------------------------------------------
# Shared behaviour: frozen, picklable, readable repr, describe()
# ---------------------------------------------------------------------------

ALL_MODELS = [
    (GaussianNoise(), "Gaussian"),
    (UniformNoise(), "uniform"),
    (SinusoidNoise(frequency=0.42), "sinusoid 0.42 rad/sample"),
    (StepNoise(), "steps +-1, switch 5%/step"),
    (MixtureNoise(0.1, 5.0), "Gaussian mixture 10% x5"),
    (NoOutliers(), "none"),
    (BernoulliOutliers(0.05, 20.0, mode="replace"), "Bernoulli 5% replace +-20"),
    (
        BernoulliOutliers(0.01, (100.0, 80.0), distribution="fixed"),
        "Bernoulli 1% additive fixed +-(100, 80)",
    ),
    (BernoulliOutliers(0.5, 2.0, distribution="gaussian"), "Bernoulli 50% additive gaussian std 2"),
    (
        ScheduledOutliers(periods=(200, 30), magnitudes=(100.0, 80.0)),
        "scheduled replace: y1 +-100 every 200, y2 +-80 every 30",
    ),
    (
        CompositeOutliers(
            ScheduledOutliers(periods=(None, 30), magnitudes=(0.0, 80.0), offsets=(0, 4)),
            BernoulliOutliers(0.02, 50.0, mode="replace"),
        ),
        "scheduled replace: y2 +-80 every 30 from 4 + Bernoulli 2% replace +-50",
    ),
    (ZeroInput(), "zero"),
    (SinusoidInput(), "sinusoid amplitude 1, 0.01 rad/sample"),
    (GaussianInput(std=1.0), "Gaussian std 1"),
    (PRBSInput(amplitude=0.5, hold=10), "PRBS +-0.5, hold 10"),
]


@pytest.mark.parametrize(("model", "text"), ALL_MODELS)
def test_models_describe_pickle_repr_frozen(model, text):
    assert model.describe() == text
    assert isinstance(model, (NoiseModel, OutlierModel, Excitation))
    clone = pickle.loads(pickle.dumps(model))
    assert clone == model and type(clone) is type(model)
    assert repr(model).startswith(type(model).__name__ + "(")
    assert repr(clone) == repr(model)
    fields = dataclasses.fields(model)
    if fields:
        with pytest.raises(dataclasses.FrozenInstanceError):
            setattr(model, fields[0].name, None)


def test_repr_is_readable():
    assert repr(SinusoidNoise(0.42)) == "SinusoidNoise(frequency=0.42, random_phase=True)"
    assert repr(BernoulliOutliers(0.05, 20.0)) == (
        "BernoulliOutliers(probability=0.05, magnitude=20.0, mode='additive', "
        "distribution='uniform')"
    )
