"""The Bayes bound: a grid bank with exact weights is the posterior mean (obsgym.bayes_bound)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from baselines.bank import LinearModels
from baselines.bayes import PosteriorMeanFilter
from obsgym import bayes_bound, presets
from obsgym.plants import Plant
from obsgym.reference import uncertain_estimators
from obsgym.uncertain import Prior, SpringDamperPrior
from train.evaluation.engine import score_id
from train.evaluation.rollout import paired_db


@dataclass(frozen=True)
class PointsPrior(Prior):
    """Spring-damper unknowns uniform on a finite set of points (a finite-support prior)."""

    points: tuple[tuple[float, float], ...] = ((0.8, 0.2), (2.0, 0.5), (3.6, 0.8))
    theta_names: tuple[str, ...] = ("stiffness [N/m]", "damping [N s/m]")

    def n_draws(self) -> tuple[int, int]:
        return 0, 1

    def from_draws(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        idx = np.minimum((u[:, 0] * len(self.points)).astype(int), len(self.points) - 1)
        return np.asarray(self.points, dtype=np.float64)[idx]

    def models(self, nominal: Plant, theta: np.ndarray) -> LinearModels:
        return SpringDamperPrior().models(nominal, theta)

    def check(self, nominal: Plant) -> None:
        SpringDamperPrior().check(nominal)

    def bounds(self) -> tuple[tuple[float, float], ...]:
        """The box around the points (its corners bound the information, as for a box)."""
        pts = np.asarray(self.points)
        return tuple((float(lo), float(hi)) for lo, hi in zip(pts.min(0), pts.max(0)))


def _error_and_variance(bank_points: tuple[tuple[float, float], ...]) -> tuple[float, float, float]:
    """Mean per-step squared error, mean claimed variance and the SE of their difference."""
    sc = dataclasses.replace(presets.scenario("mismatch"), prior=PointsPrior())
    ep = sc.generate(np.random.default_rng(123), n_episodes=3000)
    bank = PosteriorMeanFilter(sc.models(np.asarray(bank_points)), sc.plant.x0_mean, sc.plant.P0)
    x_hat, var = bank.filter(ep.y, ep.u, ep.mask, return_variance=True)
    err = ((ep.x - x_hat) ** 2).sum(axis=-1).mean(axis=1)  # (N,)
    claimed = var.mean(axis=1)
    d = err - claimed
    return float(err.mean()), float(claimed.mean()), float(d.std(ddof=1) / np.sqrt(len(d)))


def test_on_a_finite_support_prior_the_bank_is_the_bayes_estimator() -> None:
    """E||x - x_hat||^2 = E trace Cov[k|k] for the exact posterior mean (Monte Carlo, 3000 eps).

    Tolerance: the difference of the per-episode means within 4 standard errors and
    within 2 % of the MSE. A bank on the wrong points claims a variance its errors
    exceed (the test has power).
    """
    support = PointsPrior().points
    err, claimed, se = _error_and_variance(support)
    assert abs(err - claimed) < 4 * se
    assert abs(err - claimed) < 0.02 * err
    wrong = tuple((k * 1.3, c) for k, c in support)
    err_w, claimed_w, se_w = _error_and_variance(wrong)
    assert err_w - claimed_w > 4 * se_w and err_w > 1.05 * err


def test_the_bank_weights_follow_bayes_rule_on_one_step() -> None:
    """After one sample the weights are prior x N(y; C x0, C P0 C^T + V), normalised."""
    models = LinearModels(
        *(
            np.array([[[a]], [[b]]])
            for a, b in [(0.9, 0.5), (0.0, 0.0), (1.0, 2.0), (0.1, 0.1), (1.0, 0.5)]
        )
    )
    f = PosteriorMeanFilter(models, x0=np.zeros(1), P0=np.eye(1), prior_weights=[0.3, 0.7])
    y = 0.8
    f.step(np.array([y]))
    S = np.array([1.0 + 1.0, 4.0 + 0.5])
    post = np.array([0.3, 0.7]) * np.exp(-0.5 * y**2 / S) / np.sqrt(S)
    np.testing.assert_allclose(f.weights, post / post.sum(), rtol=1e-12)


def test_the_bayes_row_is_below_mmae_and_above_the_clairvoyant_filter() -> None:
    """On 500 report episodes of NoiseShift, paired 95 % intervals on either side exclude 0."""
    table = score_id(
        "obsgym/NoiseShiftEstimate-v0", 500, 10_000, names=["kalman_oracle", "mmae", "bayes"]
    )
    bayes, mmae, oracle = (table.row(n) for n in ("bayes", "mmae", "kalman_oracle"))
    above_bayes = paired_db(mmae.ratios, bayes.ratios)
    below_bayes = paired_db(oracle.ratios, bayes.ratios)
    assert above_bayes["ci_low_db"] > 0.0
    assert below_bayes["ci_high_db"] < 0.0
    assert table.stats(mmae).vs_best is None  # mmae is the best baseline; bayes is a bound
    assert paired_db(mmae.abs_mse, bayes.abs_mse)["delta_db"] == (
        table.stats(mmae).to_bound_abs.delta_db  # type: ignore[union-attr]
    )


def test_the_cached_grids_are_what_a_refinement_starts_like() -> None:
    """The refinement's first grid reproduces the cached dB (cheap part of the refinement)."""
    sc = presets.scenario("gps_wheel_mismatch")
    ref = bayes_bound.refine_grid(sc, start=4, max_size=8)
    cached = bayes_bound.CONVERGED["gps_wheel_mismatch"]
    assert ref.sizes == (4, 8) and ref.db == cached.db[:2]
    assert bayes_bound.converged_grid(sc) is cached


def test_bayes_applies_to_box_priors_of_at_most_three_coordinates() -> None:
    for name in ("mismatch", "noise_shift", "gps_wheel_mismatch"):
        spec = uncertain_estimators(presets.scenario(name))["bayes"]
        assert spec.implementable and "converged" in spec.description
    assert "bayes" not in uncertain_estimators(presets.scenario("random_plant_observable"))
    with pytest.raises(ValueError, match="scenario must have a box prior"):
        bayes_bound.refine_grid(presets.scenario("random_plant_observable"))
