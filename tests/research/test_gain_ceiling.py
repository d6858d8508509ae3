"""``research/gain_ceiling.py``: the exact second moments of a nominal-model observer.

Closed form first (the greedy gain of the true model is the clairvoyant Kalman
filter), then the env (the exact MSE of the nominal Kalman gains against a
Monte-Carlo estimate through ``gym.make``), then the optimiser (a local minimum,
no worse than its starts) and the errors.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from pathlib import Path

import numpy as np
import pytest

from baselines.bank import LinearModels, bank_filter
from baselines.errors import DimensionError
from obsgym import presets
from obsgym.envs._core import make_problem

_PATH = Path(__file__).parents[2] / "research" / "gain_ceiling.py"
_SPEC = importlib.util.spec_from_file_location("gain_ceiling", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
gc = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(gc)

ENV_ID = "obsgym/MismatchGain-v0"
SC = presets.scenario("mismatch")
P = SC.plant
T = SC.horizon
THETA = np.array([[0.5, 0.1], [2.0, 0.5], [4.5, 0.9], [3.7, 0.2]])  # corners, nominal, inside
U_COV = np.eye(1)  # GaussianInput(std=1.0)


def _nominal_gains(N: int) -> np.ndarray:
    one = LinearModels(*(a[None] for a in (P.A, P.B, P.C, P.process_cov, P.measurement_cov)))
    z = np.zeros((1, T, 1))
    K = bank_filter(one, P.x0_mean, P.P0, z, z, np.ones((1, T, 1), bool)).K
    return np.broadcast_to(K, (N, *K.shape[1:]))


def test_greedy_gain_of_the_true_model_is_the_clairvoyant_kalman_filter() -> None:
    true = SC.models(THETA)
    mse, K = gc.observer_mse(
        true, true.A, true.B, true.C, P.x0_mean, P.P0, U_COV, K=None, horizon=T
    )
    ep = SC.generate(np.random.default_rng(0), n_episodes=len(THETA))
    ep = dataclasses.replace(ep, theta=THETA)
    refs = make_problem(SC).references(ep)  # the env's mse_ref: bank_filter of the true model
    np.testing.assert_allclose(mse, refs.mse, rtol=1e-10, atol=0)
    z = np.zeros((len(THETA), T, 1))
    K_kf = bank_filter(true, P.x0_mean, P.P0, z, z, np.ones((len(THETA), T, 1), bool)).K
    np.testing.assert_allclose(K, K_kf, rtol=1e-9, atol=1e-12)
    # and the nominal plant's greedy gains are its own Kalman filter's (the env's K_ref)
    _, K_nom = gc.observer_mse(true, P.A, P.B, P.C, P.x0_mean, P.P0, U_COV, horizon=T)
    np.testing.assert_allclose(K_nom[1], _nominal_gains(1)[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(refs.K[0], _nominal_gains(1)[0], rtol=1e-12, atol=1e-14)
    assert not np.allclose(K_nom[0], K_nom[1], rtol=1e-3)  # off-nominal: a different greedy gain


def test_exact_mse_of_the_nominal_kalman_gains_matches_the_env() -> None:
    """1000 env episodes (``reset(seed=777 + i)``) played with the nominal Kalman gains.

    ``d_i = r_i - E[r_i | theta_i]`` (``r_i`` the episode's sum of squared errors over
    its sum of ``mse_ref``) has mean 0: the test asks ``|mean d| < 4`` standard errors
    (fixed seeds: deterministic). It has the power to fail: the exact ratios of
    another gain policy (the greedy one, about 1 dB away) are rejected by the same
    test. The episodes run in the id's native vector env; the first three also one by
    one through ``gym.make``, which must give the same ratios.
    """
    N, seed = 1000, 777
    import gymnasium as gym

    env = gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")
    theta = env.reset(seed=seed)[1]["theta"]
    env.close()
    true = SC.models(theta)
    K = _nominal_gains(N)
    obs = (P.A, P.B, P.C, P.x0_mean, P.P0, U_COV)
    mse, _ = gc.observer_mse(true, *obs, K=K)
    greedy, _ = gc.observer_mse(true, *obs, horizon=T)
    z = np.zeros((N, T, 1))
    mse_ref = bank_filter(true, P.x0_mean, P.P0, z, z, np.ones((N, T, 1), bool)).mse
    r_exact = mse.sum(axis=1) / mse_ref.sum(axis=1)
    r_env, worst = gc.env_ratios(ENV_ID, K, seed, theta, vector=True)
    assert worst < 1e-6  # the actions carry the gains (float32 rounding only, no clipping)
    d = r_env - r_exact
    se = d.std(ddof=1) / np.sqrt(N)
    assert abs(d.mean()) < 4 * se, (d.mean(), se)
    d_wrong = r_env - greedy.sum(axis=1) / mse_ref.sum(axis=1)
    assert abs(d_wrong.mean()) > 4 * d_wrong.std(ddof=1) / np.sqrt(N)
    r_one, _ = gc.env_ratios(ENV_ID, K[:3], seed, theta[:3])
    np.testing.assert_allclose(r_one, r_env[:3], rtol=1e-6)


def test_oracles_are_local_minima_no_worse_than_their_starts() -> None:
    sc = presets.scenario("mismatch", horizon=60)  # shorter episodes: a faster test
    theta = THETA[[0, 3]]
    ce = gc.gain_ceilings(sc, theta)
    r = {name: ce.ratios(name) for name in ce.mse}
    assert np.all(r["const_oracle"] <= r["kalman_ss"] + 1e-12)
    np.testing.assert_allclose(r["true_model_greedy"], 1.0, rtol=1e-12)
    assert np.all(r["tv_oracle"] <= np.minimum(r["const_oracle"], r["tv_greedy_oracle"]))
    assert np.all(r["tv_oracle"] < r["const_oracle"] - 1e-3)  # time-varying gains do help
    true = sc.models(theta)
    obs = (true, P.A, P.B, P.C, P.x0_mean, P.P0, U_COV)
    for delta in ([[0.01], [0.0]], [[0.0], [0.05]], [[-0.01], [-0.05]]):
        mse, _ = gc.observer_mse(*obs, K=ce.const_K + np.array(delta), horizon=60)
        assert np.all(mse.sum(axis=1) / ce.mse_ref.sum(axis=1) > r["const_oracle"])
        K_tv = ce.gains["tv_oracle"].copy()
        K_tv[:, 20:40] += np.array(delta) / 4
        mse, _ = gc.observer_mse(*obs, K=K_tv)
        assert np.all(mse.sum(axis=1) / ce.mse_ref.sum(axis=1) > r["tv_oracle"])
    # at the nominal theta the greedy gains are the nominal Kalman filter's
    nom = gc.gain_ceilings(sc, THETA[[1]], tv_maxiter=0)
    np.testing.assert_allclose(nom.ratios("tv_greedy_oracle"), nom.ratios("kalman"), rtol=1e-10)
    np.testing.assert_allclose(nom.ratios("kalman"), 1.0, rtol=1e-10)


def test_adjoint_gradient_matches_central_differences() -> None:
    true = SC.models(THETA)
    obs = (true, P.A, P.B, P.C, P.x0_mean, P.P0, U_COV)
    _, K = gc.observer_mse(*obs, horizon=30)
    rng = np.random.default_rng(1)
    K = K + 0.05 * rng.standard_normal(K.shape)
    w = rng.random((len(THETA), 30))
    cost, grad = gc.observer_cost_grad(*obs, K=K, weight=w)
    mse, _ = gc.observer_mse(*obs, K=K)
    np.testing.assert_allclose(cost, (w * mse).sum(axis=1), rtol=1e-12)
    h = 1e-6
    for k, i in ((0, 0), (0, 1), (13, 0), (29, 1)):
        Kp, Km = K.copy(), K.copy()
        Kp[:, k, i] += h
        Km[:, k, i] -= h
        fd = (
            gc.observer_cost_grad(*obs, K=Kp, weight=w)[0]
            - gc.observer_cost_grad(*obs, K=Km, weight=w)[0]
        ) / (2 * h)
        np.testing.assert_allclose(grad[:, k, i, 0], fd, rtol=1e-6, atol=1e-9)


def test_emulated_nominal_filter_is_the_nominal_filter() -> None:
    """The data-dependent gain (x_target - x_prior) / innovation reproduces a target that
    the nominal observer can reach: the nominal Kalman filter's own estimates."""
    from obsgym.reference import training_episodes
    from train.evaluation.engine import window_ratios

    N, seed = 20, 31
    ep = training_episodes(SC, N, seed)
    nominal = LinearModels(
        *(
            np.broadcast_to(a, (N, *a.shape))
            for a in (P.A, P.B, P.C, P.process_cov, P.measurement_cov)
        )
    )
    x_nom = bank_filter(nominal, P.x0_mean, P.P0, ep.y, ep.u, ep.mask).x_post
    r, clipped, r_target = gc.emulation_ratios(ENV_ID, x_nom, seed)
    mse_ref = make_problem(SC).references(ep).mse
    np.testing.assert_allclose(r_target, window_ratios(ep.x, x_nom, mse_ref), rtol=1e-10)
    assert clipped == 0.0
    np.testing.assert_allclose(r, r_target, rtol=1e-5)
    with pytest.raises(DimensionError, match=r"x_target must have shape \(N, 200, 2\); got"):
        gc.emulation_ratios(ENV_ID, x_nom[:, :10], seed)


def test_bad_input_names_the_argument() -> None:
    true = SC.models(THETA)
    args = [true, P.A, P.B, P.C, P.x0_mean, P.P0, U_COV]
    with pytest.raises(DimensionError, match=r"A_obs must have shape \(2, 2\) or \(4, 2, 2\); got"):
        gc.observer_mse(true, np.eye(3), *args[2:], horizon=T)
    with pytest.raises(DimensionError, match=r"K must have shape \(N, T, n, p\) or \(N, n, p\)"):
        gc.observer_mse(*args, K=np.zeros((4, 1, 2)), horizon=T)
    with pytest.raises(DimensionError, match=r"u_cov must have shape \(1, 1\); got \(2, 2\)"):
        gc.observer_mse(*args[:-1], np.eye(2), horizon=T)
    with pytest.raises(ValueError, match="horizon must be given when K is None"):
        gc.observer_mse(*args)
    with pytest.raises(ValueError, match="horizon must be given with a constant K"):
        gc.observer_mse(*args, K=np.zeros((4, 2, 1)))
    with pytest.raises(DimensionError, match=r"theta must have shape \(N, 2\) with N >= 1; got"):
        gc.gain_ceilings(SC, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="objective must be 'report' or 'reward'; got 'mean'"):
        gc.gain_ceilings(SC, THETA, objective="mean")
    with pytest.raises(DimensionError, match=r"starts must be a non-empty list of gains"):
        gc.minimize_separable(lambda K: (K.sum(axis=(1, 2)), K), [np.zeros((2, 2, 1)), np.zeros(3)])
    with pytest.raises(DimensionError, match=r"weight must have shape \(4, 200\) or \(4, 1\)"):
        gc.observer_cost_grad(*args, K=np.zeros((4, T, 2, 1)), weight=np.ones(4))
    with pytest.raises(DimensionError, match=r"K must have shape \(N, 2, 1\) or \(N, T, 2, 1\)"):
        gc.env_ratios(ENV_ID, np.zeros((1, 1, 2)), 0)
    with pytest.raises(SystemExit):
        gc.main(["obsgym/MismatchEstimate-v0"])  # not a Gain id
