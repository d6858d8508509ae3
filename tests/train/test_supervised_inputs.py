"""What the supervised estimators are given: KalmanNet's four features, and the training batches.

- KalmanNet's features ``F1 .. F4`` (:mod:`train.supervised.models`) are checked
  entry by entry against their definitions, recomputed here in float64 numpy
  from a hand-written plant and measurements over three steps, one of which
  leaves a channel unsampled (so ``F1`` must use that channel's last sampled
  value, and ``F1``, ``F2`` are zero there);
- the batches the trainer feeds the model are the env's own episodes: for
  every episode of every batch, the mask is the env's ``info["mask"]``, the
  measurement is the env's observed one on sampled channels and exactly 0 on
  the others, and the state is ``info["state"]``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import obsgym  # noqa: F401  (registers the ids)
import train.supervised.train as tr
from obsgym.datasets import EpisodeSource
from train.runs.config import resolve_run_config
from train.supervised.models import KalmanNet, PlantModel

# ------------------------------------------------------------------------ KalmanNet features
A = np.array([[1.0, 0.5], [0.0, 0.9]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0, 0.0], [1.0, 2.0]])
X0 = np.array([0.5, -1.0])
X_SCALE, Y_SCALE = np.array([2.0, 4.0]), np.array([0.5, 8.0])
#: Normalised gain G the spy returns at every step (K = G * x_scale / y_scale^T).
G = np.array([[0.25, -0.5], [1.0, 0.125]])
Y = np.array([[1.0, 3.0], [2.0, -7.0], [-1.5, 4.0]])  # (T, p)
U = np.array([[0.5], [-1.0], [2.0]])  # (T, m)
MASK = np.array([[True, True], [True, False], [True, True]])


def _expected_features(squash: bool) -> list[dict[str, np.ndarray]]:
    """F1..F4 of each step from their definitions (module docstring), in plain numpy."""
    K = G * np.outer(X_SCALE, 1 / Y_SCALE)
    x_prior = X0
    post1 = post2 = prior1 = X0  # x_post[k-1], x_post[k-2], x_prior[k-1] before step 0: x0
    y_last = C @ X0  # the "last sampled" measurement before step 0
    out = []
    for k in range(len(Y)):
        m = MASK[k]
        F1 = np.where(m, Y[k] - y_last, 0.0) / Y_SCALE  # observation difference
        F2 = np.where(m, Y[k] - C @ x_prior, 0.0) / Y_SCALE  # innovation
        F3 = (post1 - post2) / X_SCALE  # forward evolution difference
        F4 = (post1 - prior1) / X_SCALE  # forward update difference
        feats = {"F1": F1, "F2": F2, "F3": F3, "F4": F4}
        out.append({k_: np.arcsinh(v) for k_, v in feats.items()} if squash else feats)
        x_post = x_prior + K @ np.where(m, Y[k] - C @ x_prior, 0.0)
        y_last = np.where(m, Y[k], y_last)
        post2, post1, prior1 = post1, x_post, x_prior
        x_prior = A @ x_post + B @ U[k]
    return out


@pytest.mark.parametrize("squash", [False, True])
def test_kalmannet_features_match_their_definitions_step_by_step(squash: bool) -> None:
    model = PlantModel(A=A, B=B, C=C, x0=X0, x_scale=X_SCALE, y_scale=Y_SCALE, u_scale=np.ones(1))
    net = KalmanNet(model, in_mult=1, out_mult=1, squash=squash, dtype=torch.float64)
    seen: list[dict[str, np.ndarray]] = []

    def spy(F1, F2, F3, F4, h):  # records the features, returns the fixed gain
        seen.append({"F1": F1, "F2": F2, "F3": F3, "F4": F4})
        seen[-1] = {k: v[0].detach().numpy().copy() for k, v in seen[-1].items()}
        return torch.tensor(G)[None], h

    net.gain = spy  # type: ignore[method-assign]
    t = lambda a: torch.tensor(a)[None]  # noqa: E731  (a batch of one episode)
    with torch.no_grad():
        net(t(Y), t(U), t(MASK))
    expected = _expected_features(squash)
    assert len(seen) == len(expected) == 3
    for k, (got, want) in enumerate(zip(seen, expected)):
        for name in ("F1", "F2", "F3", "F4"):
            np.testing.assert_allclose(got[name], want[name], rtol=1e-13, atol=1e-15,
                                       err_msg=f"{name} at step {k}")  # fmt: skip
    # by hand, step 0: F3 = F4 = 0; F1 = (y - C x0) / y_scale = F2 (y_last = C x0 = [0.5, -1.5])
    raw = _expected_features(False)
    np.testing.assert_allclose(raw[0]["F1"], [(1.0 - 0.5) / 0.5, (3.0 + 1.5) / 8.0])
    assert not raw[0]["F3"].any() and not raw[0]["F4"].any()
    # step 1: channel 2 unsampled -> F1, F2 zero there; step 2: its F1 uses y[0] (3.0)
    assert raw[1]["F1"][1] == 0.0 and raw[1]["F2"][1] == 0.0
    np.testing.assert_allclose(raw[2]["F1"][1], (4.0 - 3.0) / 8.0)
    assert raw[1]["F3"].any() and raw[2]["F4"].any()  # the memory features are exercised


# --------------------------------------------------------------------- the training batches
ENV = "obsgym/MultirateEstimate-v0"
HORIZON = 30


def _env_episode(seed: int) -> dict[str, np.ndarray]:
    """Mask, observed measurement and state of each step, from the env itself."""
    env = gym.make(ENV, horizon=HORIZON)
    try:
        obs, info = env.reset(seed=int(seed))
        p = len(info["mask"])
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        ys, masks, states = [], [], []
        for _ in range(HORIZON):
            ys.append(np.asarray(obs[:p], dtype=np.float64))  # newest frame: y / y_scale
            obs, _, terminated, truncated, info = env.step(zero)
            masks.append(info["mask"])
            states.append(info["state"])
            if terminated or truncated:
                break
        return {"y_obs": np.array(ys), "mask": np.array(masks), "x": np.array(states)}
    finally:
        env.close()


@pytest.mark.slow
def test_the_trainer_is_fed_the_env_episodes_with_their_masks(tmp_path, monkeypatch) -> None:
    batches: list[dict[str, np.ndarray]] = []
    real = tr._batch_step

    def spy(job, b, *args, **kwargs):
        batches.append({k: v.numpy().copy() for k, v in b.items()})
        batches[-1]["epoch"] = job.progress.epoch
        batches[-1]["rows"] = np.array(
            job.progress.order[job.progress.batch :][: len(b["y"])]
        )
        return real(job, b, *args, **kwargs)

    monkeypatch.setattr(tr, "_batch_step", spy)
    n_train, seed = 6, 2
    config = resolve_run_config(
        "gru",
        ENV,
        timesteps=2 * n_train * HORIZON,  # two epochs (fresh episodes in the second)
        seed=seed,
        hyperparams={"n_train_episodes": n_train, "batch_size": 3, "n_eval_episodes": 2,
                     "hidden_size": 2, "fresh_data": True},
        env_kwargs={"horizon": HORIZON},
        device="cpu",
    )  # fmt: skip
    tr.train_run(config, tmp_path, progress=False)
    y_scale = EpisodeSource(ENV, horizon=HORIZON).problem.scales.y
    assert len(batches) == 4 and {b["epoch"] for b in batches} == {0, 1}
    masks_seen = []
    for b in batches:
        seeds = tr._training_seeds(seed, b["epoch"], n_train)[b["rows"]]
        for i, s in enumerate(seeds):
            ref = _env_episode(s)
            np.testing.assert_array_equal(b["mask"][i], ref["mask"])
            masks_seen.append(ref["mask"])
            y = b["y"][i]
            assert (y[~ref["mask"]] == 0.0).all()  # unsampled outputs are zero, exactly
            np.testing.assert_allclose(y / y_scale, ref["y_obs"], rtol=2e-6, atol=1e-6)
            np.testing.assert_allclose(b["x"][i], ref["x"], rtol=2e-6, atol=1e-6)
    every = np.concatenate(masks_seen)
    # every channel has sampled and unsampled steps: the masks are not all True
    assert (every.any(axis=0) & ~every.all(axis=0)).all()
