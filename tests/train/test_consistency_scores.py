"""The consistency columns of the scoring engine: ANEES, coverage and NLL dB of covariance rows.

Oracles: a row whose ``P`` is the reference filter's own has ``NLL dB = (20 / ln 10) (ANEES - 1)
/ 2`` exactly (its NLL differs from the reference's expected one by the quadratic term only); an
estimator that reports ``c P`` beside the Kalman filter's estimates has ANEES ``ANEES_kf / c``
and NLL dB ``(20 / ln 10) ((ANEES_kf / c - 1) + ln c) / 2``; the Kalman filter's coverage and
ANEES lie within their Monte-Carlo error of 95 % and 1 (the standard errors from the
independent episodes, whatever the correlation in time).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.consistency import DB_PER_NAT, anees, anis, coverage
from baselines.errors import DimensionError
from obsgym import datasets
from obsgym.reference import available_estimators
from train.evaluation.consistency import consistency, reference_nll
from train.evaluation.engine import Candidate, score_id, uncertain_scenario
from train.evaluation.render import FIELDS, records, score_table
from train.evaluation.score import score

LTI = "obsgym/LTIEstimate-v0"
NOISE = "obsgym/NoiseShiftEstimate-v0"


def _kalman(env_id: str = LTI):  # type: ignore[no-untyped-def]
    from train.evaluation.engine import _scenario

    return available_estimators(_scenario(env_id, {}))["kalman"].build()


@pytest.fixture(scope="module")
def lti():  # type: ignore[no-untyped-def]
    return score_id(LTI, 100)


def test_the_kalman_filter_is_consistent_on_its_own_model(lti) -> None:  # type: ignore[no-untyped-def]
    c = lti.row("kalman").consistency
    assert c is not None
    # within 3 standard errors of the independent episodes (3 sigma: a 0.3 % false alarm)
    assert abs(c.anees.value - 1.0) <= 3 * c.anees.standard_error
    assert abs(c.coverage.fraction - 0.95) <= 3 * c.coverage.standard_error
    # its P is the reference's: the NLL differs from the reference's by the quadratic term only
    assert c.nll_db == pytest.approx(DB_PER_NAT * (c.anees.value - 1.0) / 2, abs=1e-9)
    # the steady-state filter and the fixed-gain observers report a covariance too
    for name in ("kalman_ss", "luenberger", "hinf"):
        other = lti.row(name).consistency
        assert other is not None and abs(other.anees.value - 1.0) <= 4 * other.anees.standard_error
    # its innovations are white with the covariance it computes: ANIS 1 within its error
    a = c.anis
    assert a is not None and abs(a.value - 1.0) <= 3 * a.standard_error
    assert lti.row("luenberger").consistency.anis is None  # no innovation covariance
    # a worse filter has a larger NLL: its error variance is larger, and its P says so
    assert lti.row("hinf").consistency.nll_db > lti.row("luenberger").consistency.nll_db > 0.1


def test_the_columns_are_the_baselines_scores_of_the_rows_own_filter(lti) -> None:  # type: ignore[no-untyped-def]
    data = datasets.episodes(LTI, seed=lti.seed, n_episodes=lti.n_episodes)
    x_hat, P = _kalman().filter(data.y, data.u, data.mask, return_cov=True)
    c = lti.row("kalman").consistency
    want = anees(data.x - x_hat, P)
    assert c.anees.value == pytest.approx(want.value, rel=1e-12)
    assert (c.anees.lower, c.anees.upper) == pytest.approx((want.lower, want.upper), rel=1e-12)
    assert c.coverage.fraction == coverage(data.x - x_hat, P).fraction
    assert c.nll.nll_ref == pytest.approx(reference_nll(P), rel=1e-12)
    # the per-step curve of the NEES plot: over the episodes at each step, N n dof
    np.testing.assert_allclose(c.nees_curve[0], want.per_step, rtol=1e-12)
    assert c.nees_curve.shape == (3, data.x.shape[1])
    # the ANIS is the baselines' anis of nu = y - C x_hat[k|k-1], S = C P[k|k-1] C^T + R
    kf = _kalman()
    res = kf.filter(data.y, data.u, data.mask, return_covariances=True)
    nu = np.where(data.mask, data.y - res.x_prior @ kf.C.T, 0.0)
    want_anis = anis(nu, kf.C @ res.P_prior @ kf.C.T + kf.R, data.mask)
    assert c.anis.value == pytest.approx(want_anis.value, rel=1e-12)
    assert "ANIS [95 % band]" in score_table(lti)


def test_a_scaled_covariance_is_flagged_and_scored_by_its_closed_form() -> None:
    kf = _kalman()

    def scaled(c: float) -> Candidate:
        def estimate(eps):  # type: ignore[no-untyped-def]
            x_hat, P = kf.filter(eps.data.y, eps.data.u, eps.data.mask, return_cov=True)
            return x_hat, c * P

        return Candidate(f"{c:g} P", "yours", "the Kalman filter, its P scaled", estimate)

    table = score_id(LTI, 100, names=["kalman"], candidates=[scaled(0.1), scaled(10.0)])
    base = table.row("kalman").consistency
    for c, verdict in ((0.1, "overconfident"), (10.0, "underconfident")):
        got = table.row(f"{c:g} P").consistency
        assert got.anees.verdict == verdict
        assert got.anees.value == pytest.approx(base.anees.value / c, rel=1e-9)
        want_db = DB_PER_NAT * ((base.anees.value / c - 1.0) + math.log(c)) / 2
        assert got.nll_db == pytest.approx(want_db, rel=1e-9)


def test_score_takes_a_runner_with_a_covariance_and_one_episode_at_a_time() -> None:
    kf = _kalman()
    table = score(kf, LTI, n_episodes=20, name="mine")
    mine, kalman = table.row("mine").consistency, table.row("kalman").consistency
    assert mine is not None and mine.anees.value == pytest.approx(kalman.anees.value, rel=1e-12)

    def one(y, u, mask):  # type: ignore[no-untyped-def]
        return kf.filter(y, u, mask, return_cov=True)

    per_episode = score(one, LTI, n_episodes=20, name="one").row("one").consistency
    assert per_episode.anees.value == pytest.approx(kalman.anees.value, rel=1e-12)
    text = score_table(table)
    assert "ANEES [95 % band]" in text and "| mine | " in text.split("ANEES [95 % band]")[1]
    rec = {r["estimator"]: r for r in records(table)}
    assert {"anees", "anees_lower", "anees_upper", "anees_se", "coverage", "nll_db"} <= set(FIELDS)
    assert rec["mine"]["anees_verdict"] == mine.anees.verdict and "anees" not in rec.get("x", {})


def test_a_torch_module_may_return_its_covariance() -> None:
    torch = pytest.importorskip("torch")
    kf = _kalman()

    class Module(torch.nn.Module):
        def forward(self, y, u, mask):  # type: ignore[no-untyped-def]
            args = (a.double().numpy() for a in (y, u, mask))
            x_hat, P = kf.filter(*args, return_cov=True)
            return torch.tensor(np.array(x_hat)), torch.tensor(np.array(P))

    table = score(Module(), LTI, n_episodes=5, name="torch")
    got, want = table.row("torch").consistency, table.row("kalman").consistency
    assert got.anees.value == pytest.approx(want.anees.value, rel=1e-9)


def test_rows_without_a_covariance_have_none_and_a_wrong_covariance_is_one_line() -> None:
    plain = score(lambda y, u, m: np.zeros((len(y), 2)), LTI, n_episodes=5, name="zeros")
    assert plain.row("zeros").consistency is None
    assert "anees" not in records(plain)[0]
    T = datasets.episodes(LTI, seed=0, n_episodes=1).x.shape[1]
    for P, error, message in (
        (np.ones((5, T, 2)), DimensionError, rf"P of shape \(5, {T}, 2, 2\); got shape"),
        ("no", DimensionError, "P as an array of numbers"),
        (-np.broadcast_to(np.eye(2), (5, T, 2, 2)), ValueError, "positive definite"),
    ):

        class Batched:
            def filter(self, ys, us, masks, P=P):  # type: ignore[no-untyped-def]
                return np.zeros((*ys.shape[:2], 2)), P

        with pytest.raises(error, match=message) as err:
            score(Batched(), LTI, n_episodes=5, name="bad")
        assert "\n" not in str(err.value)


def test_an_id_with_unknowns_scores_against_the_clairvoyant_filter() -> None:
    table = score_id(NOISE, 60, names=["kalman", "kalman_oracle", "mmae", "bayes", "window_ls"])
    oracle = table.row("kalman_oracle").consistency
    assert oracle is not None
    assert oracle.nll_db == pytest.approx(DB_PER_NAT * (oracle.anees.value - 1.0) / 2, abs=1e-9)
    # the nominal filter's P is that of the nominal noise, not the episode's: overconfident,
    # and its innovations, from the measurements alone, say so too
    assert table.row("kalman").consistency.anees.verdict == "overconfident"
    assert table.row("kalman").consistency.anis.verdict == "overconfident"
    assert table.row("kalman").consistency.nll_db > table.row("mmae").consistency.nll_db
    assert table.row("bayes").consistency is not None
    assert table.row("window_ls").consistency is None  # no model, no covariance
    # a window scores the consistency over its steps too
    sc = uncertain_scenario(NOISE)
    assert sc is not None
    half = score_id(NOISE, 60, names=["kalman_oracle"], steps=(50, 100))
    c = half.row("kalman_oracle").consistency
    assert c.nees_curve.shape == (3, 50)
    np.testing.assert_allclose(c.nees_curve[0], oracle.nees_curve[0][50:100], rtol=1e-12)


def test_a_candidate_with_a_covariance_on_an_id_with_unknowns() -> None:
    def oracle(eps):  # type: ignore[no-untyped-def]
        from baselines.bank import bank_filter

        sc = uncertain_scenario(NOISE)
        d = eps.data
        res = bank_filter(sc.models(d.theta), sc.plant.x0_mean, sc.plant.P0, d.y, d.u, d.mask,
                          covariances=True)  # fmt: skip
        return res.x_post, res.P_post

    mine = Candidate("mine", "yours", "the clairvoyant filter", oracle)
    table = score_id(NOISE, 30, names=["kalman_oracle"], candidates=[mine])
    mine, bound = table.row("mine").consistency, table.row("kalman_oracle").consistency
    assert mine.anees.value == pytest.approx(bound.anees.value, rel=1e-9)
    assert mine.nll_db == pytest.approx(bound.nll_db, abs=1e-9)


def test_a_diverged_row_has_no_consistency() -> None:
    x = np.zeros((2, 3, 1))
    P = np.ones((2, 3, 1, 1))
    assert consistency(x, np.full_like(x, np.nan), P, P) is None
    assert consistency(x, x, np.full_like(P, np.inf), P) is None
    assert consistency(x, x, P, P) is not None
