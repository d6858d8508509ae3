"""The Bayes bounds (obsgym.bayes_bound): grid banks with exact weights are the Bayes
estimators of the two scores, the posterior mean of the absolute MSE and its
metric-weighted form of the normalised MSE."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import pytest

from baselines.bank import LinearModels, bank_filter
from baselines.bayes import PosteriorMeanFilter
from obsgym import bayes_bound, presets
from obsgym.envs._core import make_problem
from obsgym.plants import Plant
from obsgym.reference import uncertain_estimators
from obsgym.uncertain import NoiseScalePrior, Prior, SpringDamperPrior
from train.evaluation.engine import Scores, score_id
from train.sb3.rollout import paired_db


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


@dataclass(frozen=True)
class NoisePointsPrior(NoiseScalePrior):
    """Noise levels ``(q_db, r_db)`` uniform on three points: ``M(theta)`` spans about 16x."""

    points: tuple[tuple[float, float], ...] = field(
        default=((-10.0, 10.0), (0.0, 0.0), (10.0, -10.0))
    )

    def n_draws(self) -> tuple[int, int]:
        return 0, 1

    def from_draws(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        idx = np.minimum((u[:, 0] * len(self.points)).astype(int), len(self.points) - 1)
        return np.asarray(self.points, dtype=np.float64)[idx]


def _error_and_variance(bank_points: tuple[tuple[float, float], ...]) -> tuple[float, float, float]:
    """Mean per-step squared error, mean claimed trace P[k|k] and the SE of their difference."""
    sc = dataclasses.replace(presets.scenario("mismatch"), prior=PointsPrior())
    ep = sc.generate(np.random.default_rng(123), n_episodes=3000)
    bank = PosteriorMeanFilter(sc.models(np.asarray(bank_points)), sc.plant.x0_mean, sc.plant.P0)
    x_hat, P = bank.filter(ep.y, ep.u, ep.mask, return_cov=True)
    err = ((ep.x - x_hat) ** 2).sum(axis=-1).mean(axis=1)  # (N,)
    claimed = np.trace(P, axis1=-2, axis2=-1).mean(axis=1)
    d = err - claimed
    return float(err.mean()), float(claimed.mean()), float(d.std(ddof=1) / np.sqrt(len(d)))


def test_on_a_finite_support_prior_the_mixture_covariance_is_the_error_covariance() -> None:
    """E||x - x_hat||^2 = E trace P[k|k] for the exact posterior mean (Monte Carlo, 3000 eps).

    Tolerance: the difference of the per-episode means within 4 standard errors and
    within 2 % of the MSE. A bank on the wrong points claims a covariance its errors
    exceed (the test has power).
    """
    support = PointsPrior().points
    err, claimed, se = _error_and_variance(support)
    assert abs(err - claimed) < 4 * se
    assert abs(err - claimed) < 0.02 * err
    wrong = tuple((k * 1.3, c) for k, c in support)
    err_w, claimed_w, se_w = _error_and_variance(wrong)
    assert err_w - claimed_w > 4 * se_w and err_w > 1.05 * err


def test_the_mixture_covariance_is_symmetric_positive_definite_and_leaves_x_hat_unchanged() -> None:
    sc = dataclasses.replace(presets.scenario("mismatch"), prior=PointsPrior(), horizon=40)
    ep = sc.generate(np.random.default_rng(5), n_episodes=6)
    bank = PosteriorMeanFilter(
        sc.models(np.asarray(PointsPrior().points)), sc.plant.x0_mean, sc.plant.P0
    )
    x_hat, P, w = bank.filter(ep.y, ep.u, ep.mask, return_cov=True, return_weights=True)
    assert np.array_equal(x_hat, bank.filter(ep.y, ep.u, ep.mask))  # bit for bit
    np.testing.assert_array_equal(P, np.swapaxes(P, -1, -2))
    assert np.linalg.eigvalsh(P).min() > 0
    np.testing.assert_allclose(w.sum(axis=-1), 1.0, rtol=1e-12)
    one, P_one = bank.filter(ep.y[2], ep.u[2], ep.mask[2], return_cov=True)
    np.testing.assert_allclose(one, x_hat[2], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(P_one, P[2], rtol=1e-12, atol=1e-14)


def test_the_bank_weights_follow_bayes_rule_on_one_step() -> None:
    """After one sample the weights are prior x N(y; C x0, C P0 C^T + R), normalised."""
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
    # With loss weights c the estimate is sum_j w_j c_j x_j / sum_j w_j c_j.
    c = np.array([2.0, 0.5])
    g = PosteriorMeanFilter(
        models, x0=np.zeros(1), P0=np.eye(1), prior_weights=[0.3, 0.7], loss_weights=c
    )
    x_j = np.array([1.0 / S[0], 2.0 / S[1]]) * y  # P0 C^T S^-1 y of each model
    v = f.weights * c
    assert g.step(np.array([y]))[0] == pytest.approx(float(v @ x_j / v.sum()), rel=1e-12)
    np.testing.assert_allclose(g.weights, f.weights, rtol=1e-12)


def test_loss_weights_bad_input() -> None:
    one = LinearModels(*(np.ones((2, 1, 1)) for _ in range(5)))
    with pytest.raises(ValueError, match=r"loss_weights must be positive"):
        PosteriorMeanFilter(one, loss_weights=[1.0, 0.0])
    with pytest.raises(ValueError, match=r"loss_weights must have length 2; got length 3"):
        PosteriorMeanFilter(one, loss_weights=[1.0, 1.0, 1.0])


# --------------------------------------------------------------------------- the weighted bound
def _normalised_risks(
    sc, ep, bank_points: np.ndarray
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Per-episode ratios of estimators on ``ep``, and the weighted bank's closed form.

    Returns the ratios ``sum_k ||x - x_hat||^2 / M_i`` (``M_i`` the env's clairvoyant
    ``sum_k mse_ref[k]``) of the weighted bank, the posterior mean and each point's Kalman
    filter; the weighted bank's conditional risk ``sum_k sum_j w_j c_j (tr P_j +
    ||x_j - x_hat||^2)`` per episode (its closed-form expected ratio given the data), and
    every estimator's conditional risk per step (which the weighted bank minimises).
    """
    pl = sc.plant
    M_true = make_problem(sc).references(ep).mse.sum(axis=1)
    c = 1.0 / bayes_bound.reference_mse(sc, bank_points)
    models = sc.models(bank_points)
    weighted = PosteriorMeanFilter(models, pl.x0_mean, pl.P0, loss_weights=c)
    x_w, w = weighted.filter(ep.y, ep.u, ep.mask, return_weights=True)
    x_mean = PosteriorMeanFilter(models, pl.x0_mean, pl.P0).filter(ep.y, ep.u, ep.mask)
    N, L = len(ep.x), len(bank_points)
    comps = [
        bank_filter(models.take(np.full(N, j)), pl.x0_mean, pl.P0, ep.y, ep.u, ep.mask)
        for j in range(L)
    ]
    estimates = {
        "weighted": x_w,
        "mean": x_mean,
        **{f"point{j}": comps[j].x_post for j in range(L)},
    }
    ratios = {k: ((ep.x - v) ** 2).sum(axis=(1, 2)) / M_true for k, v in estimates.items()}

    def risk(x_hat: np.ndarray) -> np.ndarray:  # (N, T): E[||x - x_hat||^2 / M | data]
        return sum(
            w[..., j] * c[j] * (comps[j].mse + ((comps[j].x_post - x_hat) ** 2).sum(axis=-1))
            for j in range(L)
        )

    risks = np.stack([risk(v) for v in estimates.values()])  # (estimators, N, T)
    return ratios, risk(x_w).sum(axis=1), risks


def test_on_a_finite_support_prior_the_weighted_bank_is_the_bayes_estimator_of_the_ratio() -> None:
    """The metric-weighted bank on NoiseShift's plant with three noise points (3000 episodes).

    - ``M(theta_j)`` is the env's clairvoyant ``sum_k mse_ref[k]`` exactly;
    - its empirical mean ratio matches its closed form within 4 standard errors and 2 %;
    - per step its conditional risk is below every other estimator's (the quadratic's
      minimiser), and on the episodes neither the posterior mean nor any point's Kalman
      filter beats it by more than 3 standard errors of the paired difference (each is
      in fact above it by more);
    - a bank on the wrong points misses its closed form (the test has power).
    """
    prior = NoisePointsPrior()
    sc = dataclasses.replace(presets.scenario("noise_shift"), prior=prior, horizon=100)
    ep = sc.generate(np.random.default_rng(321), n_episodes=3000)
    points = np.asarray(prior.points)
    M_true = make_problem(sc).references(ep).mse.sum(axis=1)
    for j, pt in enumerate(points):
        rows = np.all(ep.theta == pt, axis=1)
        assert rows.sum() > 800
        np.testing.assert_array_equal(M_true[rows], bayes_bound.reference_mse(sc, points)[j])

    ratios, closed, risks = _normalised_risks(sc, ep, points)
    r_w = ratios["weighted"]
    d = r_w - closed
    se = d.std(ddof=1) / np.sqrt(len(d))
    assert abs(d.mean()) < 4 * se and abs(d.mean()) < 0.02 * r_w.mean()
    assert (risks[0] <= risks[1:] * (1 + 1e-12)).all()
    for name, r in ratios.items():
        if name == "weighted":
            continue
        diff = r - r_w
        assert diff.mean() > 3 * diff.std(ddof=1) / np.sqrt(len(diff)), name

    wrong_ratios, wrong_closed, _ = _normalised_risks(sc, ep, points + np.array([3.0, 3.0]))
    dw = wrong_ratios["weighted"] - wrong_closed
    assert abs(dw.mean()) > 4 * dw.std(ddof=1) / np.sqrt(len(dw))


def test_the_weighted_covariance_is_its_error_covariance() -> None:
    """E||x - x_hat_w||^2 = E trace P[k|k] for the weighted bank too (its own estimate's)."""
    prior = NoisePointsPrior()
    sc = dataclasses.replace(presets.scenario("noise_shift"), prior=prior, horizon=100)
    ep = sc.generate(np.random.default_rng(99), n_episodes=3000)
    points = np.asarray(prior.points)
    c = 1.0 / bayes_bound.reference_mse(sc, points)
    bank = PosteriorMeanFilter(sc.models(points), sc.plant.x0_mean, sc.plant.P0, loss_weights=c)
    x_hat, P = bank.filter(ep.y, ep.u, ep.mask, return_cov=True)
    err = ((ep.x - x_hat) ** 2).sum(axis=-1).mean(axis=1)
    d = err - np.trace(P, axis1=-2, axis2=-1).mean(axis=1)
    assert abs(d.mean()) < 4 * d.std(ddof=1) / np.sqrt(len(d))
    assert abs(d.mean()) < 0.02 * err.mean()


# --------------------------------------------------------------------------- on the report ids
@pytest.fixture(scope="module")
def noise_shift_table() -> Scores:
    return score_id(
        "obsgym/NoiseShiftEstimate-v0",
        500,
        10_000,
        names=["kalman_oracle", "mmae", "bayes", "bayes_weighted"],
    )


def test_the_bayes_rows_are_below_mmae_and_above_the_clairvoyant_filter(
    noise_shift_table: Scores,
) -> None:
    """On 500 report episodes of NoiseShift, paired 95 % intervals on either side exclude 0."""
    table = noise_shift_table
    bayes, weighted, mmae, oracle = (
        table.row(n) for n in ("bayes", "bayes_weighted", "mmae", "kalman_oracle")
    )
    for bound in (bayes, weighted):
        assert bound.kind == "bound"
        assert paired_db(mmae.ratios, bound.ratios)["ci_low_db"] > 0.0
        assert paired_db(oracle.ratios, bound.ratios)["ci_high_db"] < 0.0
    # Each gap to Bayes is to the bound of its own column.
    stats = table.stats(mmae)
    assert stats.vs_best is None  # mmae is the best baseline; the Bayes rows are bounds
    assert stats.to_bound_mse is not None and stats.to_bound_abs is not None
    assert stats.to_bound_mse.delta_db == paired_db(mmae.ratios, weighted.ratios)["delta_db"]
    assert stats.to_bound_abs.delta_db == paired_db(mmae.abs_mse, bayes.abs_mse)["delta_db"]


def test_each_bayes_row_wins_the_score_it_bounds_on_noise_shift(
    noise_shift_table: Scores,
) -> None:
    """The weighted row below the posterior mean in MSE dB, and above it in abs MSE dB.

    Paired 95 % intervals of the dB differences on 500 report episodes exclude 0.
    """
    bayes, weighted = noise_shift_table.row("bayes"), noise_shift_table.row("bayes_weighted")
    assert paired_db(weighted.ratios, bayes.ratios)["ci_high_db"] < 0.0
    assert paired_db(bayes.abs_mse, weighted.abs_mse)["ci_high_db"] < 0.0


# --------------------------------------------------------------------------- the refinement
def _table(values: dict[int, tuple[float, ...]]):
    calls: list[int] = []

    def measure(size: int) -> tuple[float, ...]:
        calls.append(size)
        return values[size]

    return measure, calls


def test_the_refinement_stops_at_the_first_doubling_that_moves_every_bound_less() -> None:
    """Past several doublings, falling and rising, one bound lagging, NaN ignored, capped."""
    tol = bayes_bound.TOLERANCE_DB
    falling = {4: (0.40, 0.60), 8: (0.36, 0.55), 16: (0.359, 0.54), 32: (0.3589, 0.5399)}
    measure, calls = _table(falling)
    sizes, values, size, change = bayes_bound.refine_sizes(measure, 4, tol, 128)
    # 4 -> 8 moves both; 8 -> 16 moves the second bound by 0.01; 16 -> 32 moves neither.
    assert sizes == calls == [4, 8, 16, 32] and values == [falling[s] for s in sizes]
    assert size == 16 and change == pytest.approx(1e-4)
    rising = {s: (-a, -b) for s, (a, b) in falling.items()}
    assert bayes_bound.refine_sizes(_table(rising)[0], 4, tol, 128)[2] == 16
    one_bound = {4: (1.0, np.nan), 8: (0.9, np.nan), 16: (0.899, np.nan)}
    assert bayes_bound.refine_sizes(_table(one_bound)[0], 4, tol, 128)[2:] == (
        8,
        pytest.approx(0.001),
    )
    never = {4: (1.0, 1.0), 8: (0.5, 1.0), 16: (0.25, 1.0)}
    sizes, _, size, change = bayes_bound.refine_sizes(_table(never)[0], 4, tol, 16)
    assert sizes == [4, 8, 16] and size == 8 and change == pytest.approx(0.25)


def test_the_cached_grid_of_gps_wheel_mismatch_is_what_a_refinement_gives() -> None:
    """The whole refinement on the report episodes reproduces the cache (past one doubling)."""
    sc = presets.scenario("gps_wheel_mismatch")
    ref = bayes_bound.refine_grid(sc)
    cached = bayes_bound.CONVERGED["gps_wheel_mismatch"]
    assert len(ref.sizes) >= 3 and ref.converged
    assert (ref.sizes, ref.abs_db, ref.mse_db, ref.size, ref.change_db) == (
        cached.sizes,
        cached.abs_db,
        cached.mse_db,
        cached.size,
        cached.change_db,
    )
    assert bayes_bound.converged_grid(sc) is cached


def test_bayes_applies_to_box_priors_of_at_most_three_coordinates() -> None:
    for name in ("mismatch", "noise_shift", "gps_wheel_mismatch"):
        specs = uncertain_estimators(presets.scenario(name))
        assert specs["bayes"].bound_of == "abs_mse" and specs["bayes_weighted"].bound_of == "mse"
        for spec in (specs["bayes"], specs["bayes_weighted"]):
            assert spec.implementable and "converged" in spec.description
            assert spec.description.startswith("Bayes bound of ")
    assert "bayes" not in uncertain_estimators(presets.scenario("random_plant_observable"))
    with pytest.raises(ValueError, match="scenario must have a box prior"):
        bayes_bound.refine_grid(presets.scenario("random_plant_observable"))


def test_the_weighted_bound_needs_masks_known_before_the_episode() -> None:
    sc = presets.scenario("noise_shift")
    dropout = dataclasses.replace(sc, schedule=dataclasses.replace(sc.sensing, dropout=0.1))
    specs = uncertain_estimators(dropout)
    assert "bayes" in specs and "bayes_weighted" not in specs
    with pytest.raises(ValueError, match="scenario must have the same masks in every episode"):
        bayes_bound.reference_mse(dropout, np.zeros((1, 2)))


def test_a_changed_preset_is_refined_once_for_both_rows(monkeypatch) -> None:
    """Off the cache, the two rows share one refinement of the scenario object."""
    sc = dataclasses.replace(presets.scenario("gps_wheel_mismatch"), horizon=20)
    calls: list[str] = []
    refine = bayes_bound.refine_grid

    def counted(scenario, *args, **kwargs):
        calls.append(scenario.name)
        return refine(scenario, *args, **kwargs)

    monkeypatch.setattr(bayes_bound, "refine_grid", counted)
    specs = uncertain_estimators(sc)
    plain, weighted = specs["bayes"].build(), specs["bayes_weighted"].build()
    assert len(calls) == 1
    assert plain.M == weighted.M and weighted.loss_weights is not None
    np.testing.assert_array_equal(
        1.0 / weighted.loss_weights, bayes_bound.reference_mse(sc, sc.prior.grid(plain.M))
    )
