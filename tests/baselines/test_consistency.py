"""Consistency scores (:mod:`baselines.consistency`).

Closed-form oracles on tiny arrays; the Kalman filter on ``obsgym/LTIEstimate-v0``
and ``obsgym/MultirateEstimate-v0`` episodes (fixed seeds) is consistent, and the
same filter reporting ``P / 10`` or ``10 P`` is flagged; the argument checks.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import scipy.stats

from baselines import consistency as cs
from baselines.errors import DimensionError
from obsgym import datasets, reference

# ----------------------------------------------------------------------------- oracles


def test_nees_and_anees_closed_form() -> None:
    e = np.array([[1.0, 0.0], [0.0, 2.0]])
    P = np.array([np.eye(2), np.diag([1.0, 4.0])])
    np.testing.assert_allclose(cs.nees(e, P), [1.0, 1.0])
    score = cs.anees(e, P)
    assert score.value == pytest.approx(2.0 / 4)
    assert score.dof == 4
    lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], 4) / 4
    assert (score.lower, score.upper) == pytest.approx((lo, hi))
    assert score.verdict == "consistent"
    assert math.isnan(score.standard_error)
    np.testing.assert_allclose(score.per_step, [0.5, 0.5])
    lo2, hi2 = scipy.stats.chi2.ppf([0.025, 0.975], 2) / 2
    np.testing.assert_allclose(score.per_step_lower, [lo2, lo2])
    np.testing.assert_allclose(score.per_step_upper, [hi2, hi2])
    # A correlated covariance: e^T P^-1 e by hand.
    P_c = np.array([[2.0, 1.0], [1.0, 2.0]])
    assert cs.nees(np.array([[1.0, 1.0]]), P_c[None])[0] == pytest.approx(2.0 / 3.0)


def test_anees_verdicts_at_the_band_edges() -> None:
    # One episode, T = 50, n = 1, every error 1 with P = 1 / s: ANEES = s.
    e = np.ones((50, 1))
    lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], 50) / 50
    for s, verdict in [
        (hi * 1.01, "overconfident"),
        (lo * 0.99, "underconfident"),
        (1.0, "consistent"),
    ]:
        score = cs.anees(e, np.full((50, 1, 1), 1.0 / s))
        assert score.value == pytest.approx(s)
        assert score.verdict == verdict
    wide = cs.anees(e, np.full((50, 1, 1), 1.0 / (hi * 1.01)), level=0.999)
    assert wide.verdict == "consistent"


def test_coverage_closed_form() -> None:
    n = 2
    threshold = scipy.stats.chi2.ppf(0.95, n)
    # Quadratic forms 1, just inside the threshold and twice the threshold.
    inside, outside = math.sqrt(threshold * (1 - 1e-9)), math.sqrt(2 * threshold)
    e = np.array([[1.0, 0.0], [inside, 0.0], [outside, 0.0]])
    P = np.broadcast_to(np.eye(n), (3, n, n))
    score = cs.coverage(e, P)
    assert score.fraction == pytest.approx(2 / 3)
    assert score.threshold == pytest.approx(threshold)
    assert score.count == 3
    assert score.standard_error == pytest.approx(math.sqrt(0.95 * 0.05 / 3))
    # Two episodes: the standard error of the per-episode fractions.
    two = cs.coverage(np.stack([e, e[::-1] * 0]), np.broadcast_to(np.eye(n), (2, 3, n, n)))
    assert two.fraction == pytest.approx(5 / 6)
    assert two.standard_error == pytest.approx(np.std([2 / 3, 1.0], ddof=1) / math.sqrt(2))


def test_gaussian_nll_and_db_closed_form() -> None:
    e = np.array([[1.0], [2.0]])
    P = np.array([[[4.0]], [[1.0]]])
    nll = cs.gaussian_nll(e, P)
    expect = [0.5 * (1 / 4 + math.log(2 * math.pi * 4)), 0.5 * (4 + math.log(2 * math.pi))]
    np.testing.assert_allclose(nll.per_step, expect)
    assert nll.mean == pytest.approx(np.mean(expect))
    assert nll.dim == 1
    # Two consistent estimators (e^T P^-1 e = n), variances s and 1 per dimension:
    # the NLL difference is n ln(s) / 2, i.e. 10 log10(s) dB.
    n, s = 3, 2.0
    e_ref = np.ones((5, n))
    comp = cs.nll_db(
        e_ref * math.sqrt(s),
        np.broadcast_to(s * np.eye(n), (5, n, n)),
        e_ref,
        np.broadcast_to(np.eye(n), (5, n, n)),
    )
    assert comp.db == pytest.approx(10 * math.log10(s))
    assert comp.nll - comp.nll_ref == pytest.approx(0.5 * n * math.log(s))


def test_nis_with_masks_uses_the_sampled_block() -> None:
    S = np.broadcast_to(np.array([[1.0, 0.5], [0.5, 4.0]]), (4, 2, 2))
    nu = np.array([[1.0, np.nan], [np.nan, 2.0], [1.0, 2.0], [np.nan, np.nan]])
    mask = np.array([[True, False], [False, True], [True, True], [False, False]])
    q = cs.nis(nu, S, mask)
    full = np.array([1.0, 2.0]) @ np.linalg.solve(S[0], [1.0, 2.0])
    np.testing.assert_allclose(q[:3], [1.0, 1.0, full])
    assert np.isnan(q[3])
    score = cs.anis(nu, S, mask)
    assert score.dof == 4
    assert score.value == pytest.approx((2.0 + full) / 4)
    assert np.isnan(score.per_step[3]) and np.isnan(score.per_step_lower[3])
    assert score.steps_inside == pytest.approx(
        np.mean(
            [
                (lo <= v <= hi)
                for v, lo, hi in zip(
                    score.per_step[:3], score.per_step_lower[:3], score.per_step_upper[:3]
                )
            ]
        )
    )
    # An unsampled block may be anything finite or not; a sampled one must be PD.
    S_bad = np.array(S)
    S_bad[1, 0, 0] = -1.0
    assert np.isfinite(cs.nis(nu[1:2], S_bad[1:2], mask[1:2])).all()
    with pytest.raises(ValueError, match=r"S must be positive definite.*sampled channels \[0, 1\]"):
        cs.nis(nu[2:3], np.array([[[1.0, 2.0], [2.0, 1.0]]]), mask[2:3])
    with pytest.raises(ValueError, match="nothing to score"):
        cs.anis(nu[3:], S[3:], mask[3:])


# ----------------------------------------------------------------------------- errors


def test_shape_and_value_errors_name_the_argument() -> None:
    e = np.zeros((2, 5, 2))
    P = np.broadcast_to(np.eye(2), (2, 5, 2, 2))
    with pytest.raises(DimensionError, match=r"errors must have shape \(T, n\) or \(N, T, n\)"):
        cs.anees(np.zeros(5), P)
    with pytest.raises(
        DimensionError,
        match=r"P must have shape \(2, 5, 2, 2\) or \(5, 2, 2\); "
        r"got shape \(5, 3, 3\)",
    ):
        cs.anees(e, np.broadcast_to(np.eye(3), (5, 3, 3)))
    bad = np.array(P)
    bad[1, 3] = [[1.0, 0.0], [0.0, -1.0]]
    with pytest.raises(
        ValueError,
        match=r"P must be positive definite; got smallest eigenvalue "
        r"-1 at index \(1, 3\)",
    ):
        cs.coverage(e, bad)
    asym = np.array(P)
    asym[0, 2, 0, 1] = 0.5
    with pytest.raises(ValueError, match=r"P must be symmetric.*at index \(0, 2\)"):
        cs.gaussian_nll(e, asym)
    nan = np.array(e)
    nan[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="errors must contain only finite values"):
        cs.nees(nan, P)
    with pytest.raises(ValueError, match="level must be a probability"):
        cs.anees(e, P, level=1.0)
    with pytest.raises(ValueError, match=r"level must be a probability in \(0, 1\)"):
        cs.coverage(e, P, level=0.0)
    with pytest.raises(DimensionError, match="reference_errors must have state dimension 2"):
        cs.nll_db(e, P, np.zeros((2, 5, 1)), np.ones((5, 1, 1)))
    with pytest.raises(DimensionError, match=r"S must have shape"):
        cs.nis(np.zeros((5, 2)), np.ones((5, 3, 3)))
    with pytest.raises(DimensionError, match=r"mask must have shape"):
        cs.nis(np.zeros((5, 2)), np.broadcast_to(np.eye(2), (5, 2, 2)), np.ones((5, 1), bool))
    with pytest.raises(ValueError, match="innovations must be finite on the sampled channels"):
        cs.nis(np.full((5, 2), np.nan), np.broadcast_to(np.eye(2), (5, 2, 2)))


# ----------------------------------------------------------------------------- obsgym data


@functools.lru_cache(maxsize=2)
def _kalman_on(env_id: str, n_episodes: int) -> tuple[np.ndarray, ...]:
    """Errors, ``P[k|k]``, innovations, ``S`` and masks of the nominal Kalman filter."""
    data = datasets.episodes(env_id, seed=777_000, n_episodes=n_episodes)
    kf = reference.available_estimators(datasets.EpisodeSource(env_id).scenario)["kalman"].build()
    res = kf.filter(data.y, data.u, data.mask, return_covariances=True)
    e = np.asarray(data.x) - res.x_post
    nu = np.asarray(data.y) - res.x_prior @ kf.C.T
    S = kf.C @ res.P_prior @ kf.C.T + kf.R
    return e, res.P_post, nu, S, np.asarray(data.mask)


def test_kalman_filter_is_consistent_on_lti_estimate() -> None:
    # 400 episodes of 200 steps: ANEES in its 95 % band (160 000 dof), the 95 % ellipsoids
    # cover 95 % within 3 standard errors (per-episode, about 0.1 %), and the ANIS (white
    # innovations: the band is exact) in its band.
    e, P, nu, S, mask = _kalman_on("obsgym/LTIEstimate-v0", 400)
    score = cs.anees(e, P)
    assert score.lower <= score.value <= score.upper, score
    assert score.verdict == "consistent"
    assert score.dof == e.size
    assert abs(score.value - 1.0) <= 3 * score.standard_error
    # Per step, over the 400 independent episodes: 95 % of the steps in their band,
    # with 8 points of slack for 200 correlated steps.
    assert score.steps_inside >= 0.87
    cover = cs.coverage(e, P)
    assert abs(cover.fraction - 0.95) <= 3 * cover.standard_error, cover
    assert cover.standard_error < 0.002
    innov = cs.anis(nu, S, mask)
    assert innov.verdict == "consistent", innov
    # The NLL of a consistent filter: (n + log det(2 pi P)) / 2 on average, within 3 se.
    nll = cs.gaussian_nll(e, P)
    expect = 0.5 * (e.shape[-1] + np.linalg.slogdet(2 * np.pi * P)[1]).mean()
    per_episode = nll.per_step.mean(axis=1)
    assert abs(nll.mean - expect) <= 3 * per_episode.std(ddof=1) / np.sqrt(len(per_episode))


def test_scaled_covariances_are_flagged() -> None:
    e, P, nu, S, mask = _kalman_on("obsgym/LTIEstimate-v0", 400)
    over, under = cs.anees(e, P / 10), cs.anees(e, 10 * P)
    assert over.verdict == "overconfident" and over.value == pytest.approx(
        10 * cs.anees(e, P).value
    )
    assert under.verdict == "underconfident"
    assert cs.coverage(e, P / 10).fraction < 0.5
    assert cs.coverage(e, 10 * P).fraction > 0.999
    assert cs.anis(nu, S / 10, mask).verdict == "overconfident"
    assert cs.anis(nu, 10 * S, mask).verdict == "underconfident"
    # Either way the NLL is worse than the consistent filter's, by more than 3 dB.
    assert cs.nll_db(e, P / 10, e, P).db > 3.0
    assert cs.nll_db(e, 10 * P, e, P).db > 3.0


def test_masked_innovations_of_a_multirate_id_are_consistent() -> None:
    # Channels sampled at different rates: the NIS of each step uses its sampled block.
    e, P, nu, S, mask = _kalman_on("obsgym/MultirateEstimate-v0", 200)
    assert not mask.all()
    nu = np.where(mask, nu, np.nan)
    innov = cs.anis(nu, S, mask)
    assert innov.dof == int(mask.sum())
    assert innov.verdict == "consistent", innov
    # The errors of the rarely sampled states are slow: the ANEES spreads beyond its
    # N T n band (which assumes independent steps), and within 3 of its standard errors
    # (from the independent episodes) of 1, which are wider than the band.
    score = cs.anees(e, P)
    assert abs(score.value - 1.0) <= 3 * score.standard_error, score
    assert score.standard_error > (score.upper - score.lower) / 2
    assert score.steps_inside >= 0.87


def test_standard_error_is_the_ratio_estimators() -> None:
    # Two episodes, n = 1: sums 1 + 4 = 5 and 0 + 1 = 1 over d = 2 each; value 6 / 4.
    e = np.array([[[1.0], [2.0]], [[0.0], [1.0]]])
    score = cs.anees(e, np.ones((2, 1, 1)))
    assert score.value == pytest.approx(1.5)
    expect = math.sqrt(((5 - 1.5 * 2) ** 2 + (1 - 1.5 * 2) ** 2) / 2) / 2
    assert score.standard_error == pytest.approx(expect)
