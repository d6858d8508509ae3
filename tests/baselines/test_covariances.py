"""Error covariances of the runners: ``filter(..., return_cov=True)``.

Oracles: an independent Riccati recursion, scipy's DARE and python-control's
``dlqe`` for the Kalman filters; Monte-Carlo error covariances (fixed seeds,
tolerances from the Monte-Carlo standard error) for the fixed-gain observers
and the consistency of the Kalman filter on obsgym data; the registry-wide
contract (a covariance of the right shape, symmetric PSD, with the estimates
of ``return_cov=False`` bit for bit, or the clear error).
"""

from __future__ import annotations

import functools

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.stats

import obsgym
from baselines.adaptive import AdaptiveKalmanFilter
from baselines.errors import CovarianceUnavailableError
from baselines.joint_ekf import JointEKF
from baselines.kalman_filters import KalmanFilter, PeriodicKalmanFilter, SteadyStateKalmanFilter
from baselines.luenberger import GainObserver, LuenbergerObserver, luenberger_gain
from baselines.multirate import PeriodicObserver
from baselines.rls import RLSKalmanFilter
from baselines.robust import RobustKalmanFilter
from baselines.window import fit_window_ls
from obsgym import datasets, reference
from obsgym.uncertain import UncertainScenario

# A lightly damped 2-state plant with two sensors.
A = np.array([[0.95, 0.2], [-0.15, 0.9]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0], [0.3, 1.0]])
G = np.array([[1.0], [0.5]])
Q = np.array([[0.2]])
R = np.diag([0.5, 0.3])
X0 = np.array([1.0, -0.5])
P0 = np.array([[2.0, 0.3], [0.3, 1.0]])


def simulate(masks: np.ndarray, N: int, seed: int) -> tuple[np.ndarray, ...]:
    """``N`` episodes of the plant under Gaussian noise: x, y, u, masks, shapes (N, T, .)."""
    rng = np.random.default_rng(seed)
    T = masks.shape[-2]
    x = X0 + rng.standard_normal((N, 2)) @ np.linalg.cholesky(P0).T
    us = rng.standard_normal((N, T, 1))
    xs, ys = np.empty((N, T, 2)), np.empty((N, T, 2))
    for t in range(T):
        xs[:, t] = x
        ys[:, t] = x @ C.T + rng.standard_normal((N, 2)) @ np.linalg.cholesky(R).T
        x = x @ A.T + us[:, t] @ B.T + rng.standard_normal((N, 1)) @ np.sqrt(Q) @ G.T
    return xs, ys, us, np.broadcast_to(masks, (N, T, 2))


def assert_psd(P: np.ndarray) -> None:
    """Symmetric and positive semidefinite (to rounding), any leading axes."""
    scale = max(1.0, float(np.abs(P).max()))
    assert np.abs(P - np.swapaxes(P, -1, -2)).max() <= 1e-12 * scale
    assert np.linalg.eigvalsh(P).min() >= -1e-12 * scale


def riccati(masks: np.ndarray, P_start: np.ndarray = P0) -> np.ndarray:
    """``P[k|k]`` of the Kalman filter by the textbook recursion ``P - K S K^T``, (T, 2, 2)."""
    out = np.empty((len(masks), 2, 2))
    P = P_start
    for t, mask in enumerate(masks):
        a = np.flatnonzero(mask)
        if a.size:
            S = C[a] @ P @ C[a].T + R[np.ix_(a, a)]
            K = P @ C[a].T @ np.linalg.inv(S)
            P = P - K @ S @ K.T
        out[t] = P
        P = A @ P @ A.T + G @ Q @ G.T
    return out


# ----------------------------------------------------------------------------- fixed gains


def mc_tolerance(P: np.ndarray, N: int, z: float = 4.5) -> np.ndarray:
    """``z`` Monte-Carlo standard errors of a sample covariance of N Gaussian errors.

    ``var(e_i e_j) = P_ii P_jj + P_ij^2`` for a zero-mean Gaussian ``e``.
    """
    d = np.diagonal(P, axis1=-2, axis2=-1)
    return z * np.sqrt((d[..., :, None] * d[..., None, :] + P**2) / N)


def test_fixed_gain_lyapunov_covariance_matches_monte_carlo() -> None:
    # A periodic gain started at phase 1, and a dropout schedule on both channels.
    L = luenberger_gain(A, C[:1], [0.5, 0.6])  # on the first sensor only
    K_seq = np.stack(
        [np.linalg.solve(A, np.hstack([L, np.zeros((2, 1))])), [[0.2, 0.1], [0.0, 0.4]]]
    )
    T, N = 25, 40_000
    masks = np.random.default_rng(1).random((T, 2)) < 0.7
    obs = GainObserver(A, B, C, K_seq, X0, phase=1, Q=Q, R=R, G=G, P0=P0)
    xs, ys, us, m = simulate(masks, N, seed=2)
    x_hat, P = obs.filter(ys, us, m, return_cov=True)
    assert P.shape == (N, T, 2, 2)
    err = xs - x_hat
    emp = np.einsum("nti,ntj->tij", err, err) / N
    sd = np.sqrt(np.diagonal(P[0], axis1=1, axis2=2))  # (T, 2)
    assert np.all(np.abs(err.mean(axis=0)) <= 4.5 * sd / np.sqrt(N))
    # 25 steps x 3 entries, each within 4.5 standard errors of the sample covariance
    # (under the null each comparison fails with probability 7e-6, all 75 with 5e-4;
    # ignoring the masks, a phase off by one or the steady-state solution fail it).
    assert np.all(np.abs(emp - P[0]) <= mc_tolerance(P[0], N))
    # The steady-state (infinite-horizon) Lyapunov solution is not the covariance at step 0.
    assert not np.allclose(P[0, 0], P[0, -1], rtol=0.05)


def test_fixed_gain_covariance_is_the_joseph_recursion_per_episode() -> None:
    obs = LuenbergerObserver(A, B, C, luenberger_gain(A, C, [0.3, 0.4]), X0, Q=Q, R=R, G=G, P0=P0)
    rng = np.random.default_rng(3)
    masks = rng.random((3, 12, 2)) < 0.6  # one mask sequence per episode: the batched path
    ys = rng.standard_normal((3, 12, 2))
    _, P = obs.filter(ys, masks=masks, return_cov=True)
    for i in range(3):
        P_i = P0
        for t in range(12):
            K = obs.K * masks[i, t]
            F = np.eye(2) - K @ C
            P_post = F @ P_i @ F.T + K @ R @ K.T
            np.testing.assert_allclose(P[i, t], P_post, rtol=1e-12, atol=1e-14)
            P_i = A @ P_post @ A.T + G @ Q @ G.T
        np.testing.assert_array_equal(obs.filter(ys[i], masks=masks[i], return_cov=True)[1], P[i])


def test_periodic_observer_uses_its_schedule_for_the_covariance() -> None:
    sched = np.array([[True, False], [False, True], [False, False]])
    K_seq = np.array([[[0.4, 0.0], [0.1, 0.0]], [[0.0, 0.2], [0.0, 0.5]], np.zeros((2, 2))])
    obs = PeriodicObserver(A, B, C, A @ K_seq, masks=sched, phase=2, Q=Q, R=R, G=G, P0=P0)
    ys = np.zeros((7, 2))
    schedule = sched[(2 + np.arange(7)) % 3]
    np.testing.assert_array_equal(
        obs.filter(ys, return_cov=True)[1], obs.filter(ys, masks=schedule, return_cov=True)[1]
    )
    # Phase 2 samples nothing: P[0|0] = P0.
    np.testing.assert_allclose(obs.filter(ys, return_cov=True)[1][0], P0, rtol=1e-14)


def test_noise_model_arguments_are_checked() -> None:
    with pytest.raises(ValueError, match="Q and R must be given together"):
        GainObserver(A, B, C, np.zeros((2, 2)), Q=Q)
    with pytest.raises(ValueError, match="Q and R must be given with G or P0"):
        GainObserver(A, B, C, np.zeros((2, 2)), P0=P0)


# ----------------------------------------------------------------------------- Kalman


def test_kalman_covariance_is_an_independent_riccati_recursion() -> None:
    rng = np.random.default_rng(4)
    masks = rng.random((2, 40, 2)) < 0.5
    kf = KalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0)
    ys = rng.standard_normal((2, 40, 2))
    x_hat, P = kf.filter(ys, masks=masks, return_cov=True)
    for i in range(2):
        np.testing.assert_allclose(P[i], riccati(masks[i]), rtol=1e-10, atol=1e-13)
    res = kf.filter(ys, masks=masks, return_covariances=True)
    np.testing.assert_array_equal(res.P_post, P)
    np.testing.assert_array_equal(res.x_post, x_hat)
    with pytest.raises(ValueError, match="return_cov and return_covariances"):
        kf.filter(ys, masks=masks, return_cov=True, return_covariances=True)


def test_steady_state_kalman_reports_the_dare_and_dlqe_covariance() -> None:
    kf = SteadyStateKalmanFilter(A, B, C, Q, R, G=G)
    _, P = kf.filter(np.zeros((30, 2)), return_cov=True)
    P_prior = scipy.linalg.solve_discrete_are(A.T, C.T, G @ Q @ G.T, R)
    K = P_prior @ C.T @ np.linalg.inv(C @ P_prior @ C.T + R)
    P_post = P_prior - K @ C @ P_prior
    np.testing.assert_allclose(P, np.broadcast_to(P_post, P.shape), rtol=1e-9, atol=1e-12)
    _, P_dlqe, _ = control.dlqe(A, np.eye(2), C, G @ Q @ G.T, R)  # dlqe's P is the prior
    np.testing.assert_allclose(P_prior, P_dlqe, rtol=1e-9)
    # From an episode's prior: exact at step 0, then converging to the Riccati P.
    kf0 = SteadyStateKalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0)
    _, P_ep = kf0.filter(np.zeros((300, 2)), return_cov=True)
    F = np.eye(2) - kf0.K @ C
    np.testing.assert_allclose(P_ep[0], F @ P0 @ F.T + kf0.K @ R @ kf0.K.T, rtol=1e-12)
    np.testing.assert_allclose(P_ep[-1], P_post, rtol=1e-9)


def test_periodic_kalman_reports_the_periodic_riccati_covariance() -> None:
    sched = np.array([[True, True], [False, True], [True, False]])
    kf = PeriodicKalmanFilter(A, B, C, Q, R, sched, G=G, phase=1)
    T = 12
    masks = sched[(1 + np.arange(T)) % 3]
    _, P = kf.filter(np.zeros((T, 2)), masks=masks, return_cov=True)
    # The independent recursion, run to its periodic limit from the phase-1 prior.
    P_lim = riccati(np.tile(masks, (100, 1)))[-T:]
    np.testing.assert_allclose(P, P_lim, rtol=1e-8, atol=1e-12)


# ----------------------------------------------------------------------------- propagated


def test_robust_filters_without_outliers_report_the_kalman_covariance() -> None:
    rng = np.random.default_rng(5)
    masks = rng.random((3, 30, 2)) < 0.8
    _, ys, us, _ = simulate(masks[0], 3, seed=6)
    P_kf = KalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0).filter(ys, us, masks, return_cov=True)[1]
    for method in ("huber", "chi2"):
        rkf = RobustKalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0, method=method, threshold=1e6)
        x_hat, P = rkf.filter(ys, us, masks, return_cov=True)
        np.testing.assert_array_equal(x_hat, rkf.filter(ys, us, masks))
        np.testing.assert_allclose(P, P_kf, rtol=1e-10, atol=1e-13)


def test_gated_outlier_leaves_the_prior_covariance() -> None:
    rkf = RobustKalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0, method="chi2")
    ys = np.zeros((3, 2))
    ys[1, 0] = 1e4  # channel 0 rejected at step 1
    _, P = rkf.filter(ys, return_cov=True)
    one_channel = riccati(np.array([[True, True], [False, True]]))
    np.testing.assert_allclose(P[:2], one_channel, rtol=1e-10)
    assert_psd(P)
    # Huber: the outlier's weight is below 1, so P shrinks less than the Kalman P.
    hub = RobustKalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0, method="huber")
    P_h = hub.filter(ys, return_cov=True)[1]
    assert np.trace(P_h[1]) > np.trace(riccati(np.ones((2, 2), bool))[1])
    assert_psd(P_h)


def test_adaptive_filter_reports_the_covariance_it_propagates() -> None:
    _, ys, us, masks = simulate(np.ones((60, 2), bool), 4, seed=7)
    frozen = AdaptiveKalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0, ratio_rate=0, scale_rate=0)
    _, P_frozen = frozen.filter(ys, us, masks, return_cov=True)
    np.testing.assert_allclose(
        P_frozen, np.broadcast_to(riccati(masks[0]), P_frozen.shape), rtol=1e-10, atol=1e-13
    )
    ada = AdaptiveKalmanFilter(A, B, C, Q, R, G=G, x0=X0, P0=P0, scale_rate=0.5)
    x_hat, P = ada.filter(3.0 * ys, us, masks, return_cov=True)  # innovations too large
    np.testing.assert_array_equal(x_hat, ada.filter(3.0 * ys, us, masks))
    assert P.shape == (4, 60, 2, 2)
    assert_psd(P)
    # The factors grew, and with them the covariance it reports.
    assert np.all(np.trace(P[:, -1], axis1=-2, axis2=-1) > np.trace(P_frozen[0, -1]))
    ada.reset()
    for t in range(60):
        ada.step(3.0 * ys[0, t], us[0, t])
    assert ada.factors.min() >= 1.0 and ada.factors.prod() > 1.0


def test_rls_kalman_covariance() -> None:
    rng = np.random.default_rng(8)
    Qo, Ro = np.diag([0.1, 0.05]), np.array([[0.2]])
    f = RLSKalmanFilter(2, 1, Qo, Ro, P0=P0)
    ys, us = rng.standard_normal((3, 50, 1)), rng.standard_normal((3, 50, 1))
    masks = rng.random((3, 50, 1)) < 0.9
    masks[:, 0] = True
    x_hat, P = f.filter(ys, us, masks, return_cov=True)
    np.testing.assert_array_equal(x_hat, f.filter(ys, us, masks))
    assert P.shape == (3, 50, 2, 2)
    assert_psd(P)
    # Step 0 is the Kalman update of P0 with C = [1, 0], whatever the model.
    c = np.array([[1.0, 0.0]])
    K = P0 @ c.T / (c @ P0 @ c.T + Ro)
    np.testing.assert_allclose(P[:, 0], np.broadcast_to(P0 - K @ c @ P0, (3, 2, 2)), rtol=1e-12)
    np.testing.assert_array_equal(f.filter(ys[1], us[1], masks[1], return_cov=True)[1], P[1])


def test_joint_ekf_with_known_parameters_is_the_kalman_filter() -> None:
    # Observability form: A = [[0, 1], alpha], C = [1, 0]; parameters known exactly.
    alpha, beta = np.array([-0.5, 1.2]), np.array([0.3, 0.7])
    A_c = np.array([[0.0, 1.0], alpha])
    Qo, Ro = np.diag([0.1, 0.05]), np.array([[0.2]])
    ekf = JointEKF(2, 1, Qo, Ro, np.concatenate([alpha, beta]), np.zeros((4, 4)), P0=P0)
    rng = np.random.default_rng(9)
    ys, us = rng.standard_normal((2, 40, 1)), rng.standard_normal((2, 40, 1))
    masks = rng.random((2, 40, 1)) < 0.8
    x_hat, P = ekf.filter(ys, us, masks, return_cov=True)
    kf = KalmanFilter(A_c, beta[:, None], [[1.0, 0.0]], Qo, Ro, P0=P0)
    x_kf, P_kf = kf.filter(ys, us, masks, return_cov=True)
    np.testing.assert_allclose(P, P_kf, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(x_hat, x_kf, rtol=1e-9, atol=1e-9)
    # With parameter uncertainty: PSD; step 0 is still the Kalman update of P0 (the
    # parameters are uncorrelated with x[0]), and at step 1 the uncertainty of the
    # (still exact) parameters adds to the prior, so P_xx[1|1] >= the Kalman P[1|1].
    unsure = JointEKF(2, 1, Qo, Ro, np.concatenate([alpha, beta]), 0.05 * np.eye(4), P0=P0)
    x_u, P_u = unsure.filter(ys, us, masks, return_cov=True)
    np.testing.assert_array_equal(x_u, unsure.filter(ys, us, masks))
    assert_psd(P_u)
    np.testing.assert_allclose(P_u[:, 0], P_kf[:, 0], rtol=1e-12)
    assert np.linalg.eigvalsh(P_u[:, 1] - P_kf[:, 1]).min() >= -1e-12
    assert np.all(np.trace(P_u[:, 1] - P_kf[:, 1], axis1=-2, axis2=-1) > 1e-6)


# ----------------------------------------------------------------------------- none


def _window_runner():
    xs, ys, us, masks = simulate(np.ones((20, 2), bool), 30, seed=10)
    return fit_window_ls(xs, ys, us, masks, window=4)


@pytest.mark.parametrize(
    ("make", "name", "reason"),
    [
        (_window_runner, "WindowLSEstimator", "without a noise model"),
        (
            lambda: LuenbergerObserver(A, B, C, L=luenberger_gain(A, C, [0.3, 0.4])),
            "LuenbergerObserver",
            "pass Q and R",
        ),
    ],
)
def test_runner_without_covariance_raises_naming_itself(make, name, reason) -> None:
    runner = make()
    assert not runner.has_covariance
    ys = np.zeros((3, 20, 2))
    for batch in (ys, ys[0]):
        with pytest.raises(
            CovarianceUnavailableError, match=rf"^{name} reports no error.*{reason}"
        ):
            runner.filter(batch, return_cov=True)
        assert runner.filter(batch).shape == batch.shape  # return_cov=False still works


def test_mcv_reports_no_covariance() -> None:
    from baselines.mcv import MCVObserver, mcv_design

    design = mcv_design([[0.5]], [[1.0]], [[0.1]], [[0.1]], [[1.0]], 3, form="filter")
    obs = MCVObserver([[0.5]], [[1.0]], [[1.0]], design, selection="gated")
    for ys in (np.ones((2, 6, 1)), np.ones((6, 1))):
        with pytest.raises(CovarianceUnavailableError, match=r"^MCVObserver reports no error"):
            obs.filter(ys, return_cov=True)


# ----------------------------------------------------------------------------- obsgym data


def test_kalman_filter_is_consistent_on_lti_estimate() -> None:
    data = datasets.episodes("obsgym/LTIEstimate-v0", seed=777_000, n_episodes=400)
    source = datasets.EpisodeSource("obsgym/LTIEstimate-v0")
    kf = reference.available_estimators(source.scenario)["kalman"].build()
    x_hat, P = kf.filter(data.y, data.u, data.mask, return_cov=True)
    e = np.asarray(data.x) - x_hat
    N, _, n = e.shape
    nees = np.einsum("nti,nti->nt", e, np.linalg.solve(P, e[..., None])[..., 0])
    # ANEES over the N independent episodes at each step: N n ANEES_k ~ chi2(N n).
    anees_k = nees.mean(axis=0) / n
    lo, hi = scipy.stats.chi2.ppf([0.025, 0.975], N * n) / (N * n)
    inside = (anees_k >= lo) & (anees_k <= hi)
    # 95 % of the steps in expectation; the steps are correlated in time, so the
    # fraction is allowed 10 points of slack (a P off by 20 % leaves almost none inside).
    assert inside.mean() >= 0.85, (inside.mean(), lo, hi)
    # The ANEES over episodes and steps, within 3 standard errors of 1: the
    # standard error from the per-episode means (independent across episodes).
    per_episode = nees.mean(axis=1) / n
    se = per_episode.std(ddof=1) / np.sqrt(N)
    assert abs(per_episode.mean() - 1.0) <= 3 * se, (per_episode.mean(), se)
    # Coverage of the 95 % ellipsoids, within 3 Monte-Carlo standard errors of 95 %.
    covered = (nees <= scipy.stats.chi2.ppf(0.95, n)).mean(axis=1)
    se_c = covered.std(ddof=1) / np.sqrt(N)
    assert abs(covered.mean() - 0.95) <= 3 * se_c, (covered.mean(), se_c)
    # The same checks reject a covariance 20 % too small.
    assert (nees.mean(axis=0) / 0.8 / n > hi).mean() > 0.5


@functools.lru_cache(maxsize=4)
def _gaussian_episodes(env_id: str):
    return datasets.episodes(env_id, seed=777_000, n_episodes=1000)


@pytest.mark.parametrize(
    ("env_id", "name"),
    [
        ("obsgym/LTIEstimate-v0", "kalman_ss"),
        ("obsgym/LTIEstimate-v0", "luenberger"),
        ("obsgym/LTIEstimate-v0", "hinf"),
        ("obsgym/MultirateEstimate-v0", "kalman_periodic"),
        ("obsgym/MultirateEstimate-v0", "multirate_lmi"),
        ("obsgym/GPSWheelEstimate-v0", "kalman_periodic"),
        ("obsgym/GPSWheelEstimate-v0", "multirate_lmi"),
    ],
)
def test_fixed_gain_rows_are_consistent_on_gaussian_ids(env_id: str, name: str) -> None:
    # The rows' covariances use the noise model and prior that available_estimators
    # passes: on the Gaussian ids their ANEES and 95 % coverage over 1000 episodes are
    # within 3.5 standard errors (from the independent per-episode means) of 1 and 95 %.
    data = _gaussian_episodes(env_id)
    runner = reference.available_estimators(datasets.EpisodeSource(env_id).scenario)[name].build()
    x_hat, P = runner.filter(data.y, data.u, data.mask, return_cov=True)
    e = np.asarray(data.x) - x_hat
    N, _, n = e.shape
    nees = np.einsum("nti,nti->nt", e, np.linalg.solve(P, e[..., None])[..., 0])
    per_episode = nees.mean(axis=1) / n
    se = per_episode.std(ddof=1) / np.sqrt(N)
    assert abs(per_episode.mean() - 1.0) <= 3.5 * se, (per_episode.mean(), se)
    covered = (nees <= scipy.stats.chi2.ppf(0.95, n)).mean(axis=1)
    se_c = covered.std(ddof=1) / np.sqrt(N)
    assert abs(covered.mean() - 0.95) <= 3.5 * se_c, (covered.mean(), se_c)


# ----------------------------------------------------------------------------- registry


def _runners():
    """(id, name, runner, data) for every row of every registered id.

    Ids that share one scenario object (an Estimate id and its Gain id) share its
    runners: the rows are the same designs.
    """
    built: dict[int, dict] = {}
    for env_id in obsgym.env_ids():
        source = datasets.EpisodeSource(env_id)
        data = source.episodes(np.arange(3))
        cache = built.setdefault(id(source.scenario), {})
        for name, spec in reference.available_estimators(source.scenario).items():
            if name not in cache:
                if name == "kalman_oracle":
                    assert isinstance(source.scenario, UncertainScenario)
                    cache[name] = spec.build(theta=np.asarray(data.theta)[0])
                else:
                    cache[name] = spec.build()
            yield env_id, name, cache[name], data


def test_every_registered_row_reports_a_covariance_or_the_clear_error() -> None:
    seen, with_cov = set(), 0
    for env_id, name, runner, data in _runners():
        seen.add(env_id)
        rows = (data.y, data.u, data.mask)
        if name == "kalman_oracle":  # built for episode 0's theta
            rows = (data.y[:1], data.u[:1], data.mask[:1])
        x_plain = runner.filter(*rows)
        if not getattr(runner, "has_covariance", False):
            for sl in (slice(None), 0):
                with pytest.raises(CovarianceUnavailableError, match=type(runner).__name__):
                    runner.filter(*(r[sl] for r in rows), return_cov=True)
            continue
        with_cov += 1
        x_hat, P = runner.filter(*rows, return_cov=True)
        N, T, n = x_plain.shape
        assert P.shape == (N, T, n, n), (env_id, name)
        np.testing.assert_array_equal(x_hat, x_plain, err_msg=f"{env_id} {name}")
        assert_psd(P)
        x_1, P_1 = runner.filter(*(r[0] for r in rows), return_cov=True)
        assert P_1.shape == (T, n, n), (env_id, name)
        np.testing.assert_array_equal(x_1, runner.filter(*(r[0] for r in rows)))
        assert_psd(P_1)
    assert seen == set(obsgym.env_ids())
    assert with_cov > 0
