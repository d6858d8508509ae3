"""KalmanNet driving a Gain env (train.supervised.policy.LearnedGainPolicy).

Oracles:

- with its learned gain replaced by the Kalman gains ``K_ref`` (the env's
  reference filter's time-varying gains), the policy makes the env's own
  observer the reference filter: every reward equals the env's reference
  reward ``-||x - x_hat_ref||^2 / mse_ref`` (up to the float32 action: 1e-5
  relative, 1e-6 absolute), on a one-rate and a multirate id;
- with its learned gain (random weights), the env's estimates are KalmanNet's
  own ``forward`` on the same episodes: on an uncertain id the env's nominal
  observer and KalmanNet's predict are the same model;
- a gru (no gain), an Estimate env and an observer with another model are refused.

A model-free estimator drives a Gain env through the gain that moves the env's
prior onto its estimate (``EstimateGainPolicy``): with an "estimator" that
returns the clairvoyant estimate ``x_hat_ref`` and an action box wide enough
not to clip, the env's nominal observer reproduces the clairvoyant filter on
MismatchGain (rewards equal the reference reward).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.errors import DimensionError
from obsgym import datasets
from train.sb3.rollout import rollout
from train.supervised.models import GRUFilter, KalmanNet, PlantModel
from train.supervised.policy import (
    EstimateGainPolicy,
    LearnedGainPolicy,
    LearnedPolicy,
    learned_policy,
)
from train.supervised.runner import LearnedEstimator

SEED = 10_000


class _KalmanGainNet(KalmanNet):
    """KalmanNet whose learned gain is the reference Kalman gain ``K[:, k]`` of step ``k``."""

    def __init__(self, model: PlantModel, K: np.ndarray) -> None:
        super().__init__(model, out_mult=2, dtype=torch.float64)
        self.K_ref = torch.tensor(K)  # (N, T, n, p)
        self.k = 0

    def gain(self, F1, F2, F3, F4, h):  # type: ignore[no-untyped-def]
        G = self.K_ref[:, self.k] / self.gain_unit
        self.k += 1
        return G, h


def _source(env_id: str) -> datasets.EpisodeSource:
    return datasets.EpisodeSource(env_id)


@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("obsgym/LTIGain-v0", {}),
        ("obsgym/LTIGain-v0", {"residual": True, "history": 3}),  # action = K - K_ref
        ("obsgym/MultirateGain-v0", {}),
    ],
)
def test_the_kalman_gain_reproduces_the_envs_reference_reward(env_id: str, kwargs: dict) -> None:
    n_ep = 5
    source = _source(env_id)
    data = source.episodes(SEED + np.arange(n_ep))
    K = np.stack([source.problem.covariances(m)[1] for m in data.mask])
    net = _KalmanGainNet(PlantModel.from_problem(source.problem), K)
    est = LearnedEstimator(net)
    r = rollout(lambda env: learned_policy(est, env), env_id, n_ep, SEED, kwargs)
    assert net.k == source.horizon  # one gain per step, all rows at once
    np.testing.assert_allclose(r.x, data.x, rtol=1e-12)
    reference = -np.sum((data.x - data.x_hat_ref) ** 2, axis=-1) / data.mse_ref
    # the float32 action moves x_post by ~6e-8 |K innov|: ~1e-7 on a reward of order 1
    np.testing.assert_allclose(r.reward, reference, rtol=1e-5, atol=1e-6)
    scale = np.abs(data.x_hat_ref).max()
    np.testing.assert_allclose(r.x_hat, data.x_hat_ref, rtol=0, atol=1e-6 * scale)


def test_the_learned_gain_through_the_env_is_kalmannets_own_filter() -> None:
    env_id, n_ep = "obsgym/MismatchGain-v0", 4
    source = _source(env_id)
    torch.manual_seed(3)
    net = KalmanNet(PlantModel.from_problem(source.problem), out_mult=4, dtype=torch.float64)
    with torch.no_grad():  # smaller random gains: a stable (not diverging) random filter
        net.FC2[-1].weight *= 0.2
        net.FC2[-1].bias *= 0.2
    est = LearnedEstimator(net)
    r = rollout(lambda env: learned_policy(est, env), env_id, n_ep, SEED)
    data = source.episodes(SEED + np.arange(n_ep))
    own = est.filter(data.y, data.u, data.mask)
    scale = np.abs(own).max()
    np.testing.assert_allclose(r.x_hat, own, rtol=0, atol=1e-5 * scale)
    # the learned gain is not the nominal Kalman filter (the check can fail)
    nominal = source.problem.kalman.filter(data.y, data.u, data.mask)
    assert np.abs(own - nominal).max() > 1e-2 * scale


def test_what_cannot_drive_a_gain_env_is_refused() -> None:
    import gymnasium as gym

    import obsgym  # noqa: F401  (registers the ids)

    gain = gym.make("obsgym/MismatchGain-v0")
    estimate = gym.make("obsgym/MismatchEstimate-v0")
    model = PlantModel.from_problem(_source("obsgym/MismatchGain-v0").problem)
    gru = LearnedEstimator(GRUFilter(model, hidden_size=4), name="gru")
    with pytest.raises(TypeError, match=r"a gain \(kalmannet\) to drive a Gain env; got gru"):
        LearnedGainPolicy(gru, gain)
    kalmannet = LearnedEstimator(KalmanNet(model, out_mult=2))
    with pytest.raises(TypeError, match="env must be a Gain env for LearnedGainPolicy"):
        LearnedGainPolicy(kalmannet, estimate)
    assert isinstance(learned_policy(kalmannet, estimate), LearnedPolicy)
    assert isinstance(learned_policy(kalmannet, gain), LearnedGainPolicy)
    # same dimensions (n=2, m=1, p=1), other model: the LTI plant's KalmanNet
    lti = PlantModel.from_problem(_source("obsgym/LTIGain-v0").problem)
    with pytest.raises(ValueError, match="the env's observer model must be the model KalmanNet"):
        LearnedGainPolicy(LearnedEstimator(KalmanNet(lti, out_mult=2)), gain)
    gain.close()
    estimate.close()


@pytest.mark.slow
def test_a_kalmannet_run_is_scored_through_a_gain_env(tmp_path: Path) -> None:
    from train.evaluation.evaluate import evaluate_run, load_run
    from train.runs.config import resolve_run_config
    from train.supervised.runner import load_estimator
    from train.supervised.train import train_run

    hp = {"n_train_episodes": 16, "batch_size": 8, "eval_freq": 1600, "n_eval_episodes": 4}
    cfg = resolve_run_config(
        "kalmannet",
        "obsgym/LTIEstimate-v0",
        timesteps=1600,
        hyperparams={**hp, "out_mult": 4},
        device="cpu",
    )
    run = train_run(cfg, tmp_path, progress=False, command="test")
    r = evaluate_run(load_run(run.run_dir), 3, SEED, "obsgym/LTIGain-v0")
    assert r.env_id == "obsgym/LTIGain-v0"  # the Gain env itself, not its paired Estimate id
    data = datasets.episodes("obsgym/LTIEstimate-v0", seed=SEED, n_episodes=3)
    x_hat = load_estimator(run.run_dir).filter(data.y, data.u, data.mask)
    np.testing.assert_allclose(r.x_hat, x_hat, rtol=0, atol=1e-4 * np.abs(x_hat).max())


def test_the_single_env_path_gives_the_same_rewards() -> None:
    import gymnasium as gym

    import obsgym  # noqa: F401  (registers the ids)

    env_id = "obsgym/LTIGain-v0"
    source = _source(env_id)
    data = source.episodes([SEED])
    K = np.stack([source.problem.covariances(m)[1] for m in data.mask])
    policy = learned_policy(
        LearnedEstimator(_KalmanGainNet(PlantModel.from_problem(source.problem), K)),
        env := gym.make(env_id),
    )
    obs, _ = env.reset(seed=SEED)
    rewards, done, start = [], False, True
    while not done:
        action, _ = policy.predict(obs, episode_start=start)
        assert action.shape == env.action_space.shape
        obs, reward, terminated, truncated, _ = env.step(action)
        rewards.append(reward)
        done, start = terminated or truncated, False
    env.close()
    reference = -np.sum((data.x[0] - data.x_hat_ref[0]) ** 2, axis=-1) / data.mse_ref[0]
    np.testing.assert_allclose(rewards, reference, rtol=1e-5, atol=1e-6)


class _ReplayFilter(GRUFilter):
    """A "model-free estimator" that outputs given estimates ``X[:, k]`` at step ``k``."""

    def __init__(self, model: PlantModel, X: np.ndarray) -> None:
        super().__init__(model, hidden_size=2, dtype=torch.float64)
        self.X = torch.tensor(X)  # (N, T, n)
        self.k = 0

    def forward(self, y, u, mask, state=None):  # type: ignore[no-untyped-def]
        x_hat = self.X[:, self.k : self.k + 1]
        self.k += 1
        return x_hat, self.initial_state(y.shape[0]) if state is None else state


def test_an_estimate_through_the_gain_env_is_reproduced_where_the_gain_is_not_clipped() -> None:
    env_id, n_ep = "obsgym/MismatchGain-v0", 6
    source = _source(env_id)
    data = source.episodes(SEED + np.arange(n_ep))
    model = PlantModel.from_problem(source.problem)
    scale = np.abs(data.x_hat_ref).max()
    reference = -np.sum((data.x - data.x_hat_ref) ** 2, axis=-1) / data.mse_ref
    wide = _ReplayFilter(model, data.x_hat_ref)
    est = LearnedEstimator(wide, name="gru")
    r = rollout(lambda env: learned_policy(est, env), env_id, n_ep, SEED, {"gain_scale": 1e4})
    assert wide.k == source.horizon
    np.testing.assert_allclose(r.x, data.x, rtol=1e-12)
    np.testing.assert_allclose(r.x_hat, data.x_hat_ref, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(r.reward, reference, rtol=1e-4, atol=1e-5)
    # The id's own box clips the gain where |e| is small: there the estimate is missed
    # (the check can fail), elsewhere it is met.
    boxed = _ReplayFilter(model, data.x_hat_ref)
    r2 = rollout(lambda env: learned_policy(LearnedEstimator(boxed), env), env_id, n_ep, SEED)
    met = np.abs(r2.x_hat - data.x_hat_ref).max(axis=-1) <= 1e-5 * scale
    assert 0.5 < met.mean() < 1.0


def test_the_gain_onto_an_estimate_is_the_minimum_norm_solution() -> None:
    rng = np.random.default_rng(0)
    x_hat, x_prior, e = rng.normal(size=(5, 3)), rng.normal(size=(5, 3)), rng.normal(size=(5, 2))
    e[3] = 0.0  # no sampled channel
    K = EstimateGainPolicy.gain(x_hat, x_prior, e)
    assert K.shape == (5, 3, 2)
    for i in (0, 1, 2, 4):
        np.testing.assert_allclose(K[i] @ e[i], x_hat[i] - x_prior[i], rtol=1e-12)
        # least-norm: the pseudo-inverse solution of K e = d
        pinv = np.linalg.pinv(e[i][:, None])  # (1, 2)
        np.testing.assert_allclose(K[i], (x_hat[i] - x_prior[i])[:, None] @ pinv, rtol=1e-10)
    np.testing.assert_array_equal(K[3], 0.0)


def test_what_cannot_drive_a_gain_env_through_an_estimate_is_refused() -> None:
    import gymnasium as gym

    import obsgym  # noqa: F401  (registers the ids)

    gain = gym.make("obsgym/MismatchGain-v0")
    estimate = gym.make("obsgym/MismatchEstimate-v0")
    model = PlantModel.from_problem(_source("obsgym/MismatchGain-v0").problem)
    gru = LearnedEstimator(GRUFilter(model, hidden_size=4), name="gru")
    assert isinstance(learned_policy(gru, gain), EstimateGainPolicy)
    assert isinstance(learned_policy(gru, estimate), LearnedPolicy)
    with pytest.raises(TypeError, match="env must be a Gain env for EstimateGainPolicy"):
        EstimateGainPolicy(gru, estimate)
    with pytest.raises(TypeError, match="estimator must be model-free for EstimateGainPolicy"):
        EstimateGainPolicy(LearnedEstimator(KalmanNet(model, out_mult=2)), gain)
    lti3 = PlantModel.from_problem(_source("obsgym/MultirateGain-v0").problem)
    with pytest.raises(DimensionError, match="the env"):
        EstimateGainPolicy(LearnedEstimator(GRUFilter(lti3, hidden_size=4)), gain)
    gain.close()
    estimate.close()
