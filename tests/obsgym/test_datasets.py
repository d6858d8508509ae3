"""``obsgym.datasets``: episode ``i`` for seed ``s`` is what ``reset(seed=s)`` gives, on every id.

The env's episode is read through its public interface: ``info`` at reset and
at every step (true state, reference estimate, ``mse_ref``, mask, outlier
flags) and, for the measurements, the env's core (observations are float32
and normalised). Floats are compared to ``RTOL``: the dataset simulates its
batch with other matmul shapes than the env's reset batch (the last bits
differ); masks and flags must be equal.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from baselines.errors import UnknownNameError
from obsgym import datasets, presets

SEEDS = (3, 10_000, 123_457)
RTOL, ATOL = 1e-9, 1e-12


def _env_episode(env_id: str, seed: int) -> dict[str, np.ndarray]:
    env = gym.make(env_id)
    try:
        _, info = env.reset(seed=seed)
        infos = [info]
        zero = np.zeros(env.action_space.shape, dtype=np.float32)
        while True:
            _, _, terminated, truncated, info = env.step(zero)
            infos.append(info)
            if terminated or truncated:
                break
        core = env.unwrapped.core  # type: ignore[attr-defined]
        return {
            "x": np.stack([i["state"] for i in infos[1:]]),
            "x_hat_ref": np.stack([i["x_hat_ref"] for i in infos[1:]]),
            "mse_ref": np.array([i["mse_ref"] for i in infos[1:]]),
            "mask": np.stack([i["mask"] for i in infos[1:]]),
            "outliers": np.stack([i["outlier"] for i in infos[1:]]),
            "y": core.ep.y[0].copy(),
            "u": core.ep.u[0].copy(),
            "x0": infos[0]["state"],
            "theta": infos[0].get("theta"),
        }
    finally:
        env.close()


def test_dataset_equals_env_episodes(env_id: str) -> None:
    data = datasets.episodes(env_id, SEEDS)
    assert data.seeds.tolist() == list(SEEDS)
    for i, seed in enumerate(SEEDS):
        ref = _env_episode(env_id, seed)
        T = len(ref["x"])
        assert T == data.horizon  # zero actions never diverge in the first episode's steps
        for key in ("x", "x_hat_ref", "mse_ref", "y", "u"):
            np.testing.assert_allclose(
                getattr(data, key)[i], ref[key], rtol=RTOL, atol=ATOL, err_msg=key
            )
        np.testing.assert_array_equal(data.mask[i], ref["mask"])
        np.testing.assert_array_equal(data.outliers[i], ref["outliers"])
        np.testing.assert_allclose(data.x[i, 0], ref["x0"], rtol=RTOL, atol=ATOL)
        if ref["theta"] is None:
            assert data.theta is None
        else:  # scenarios with per-episode unknowns
            assert data.theta is not None
            np.testing.assert_allclose(data.theta[i], ref["theta"], rtol=RTOL, atol=ATOL)


def test_seed_and_count_follow_the_report_convention() -> None:
    a = datasets.episodes("LTIEstimate-v0", seed=10_000, n_episodes=3)
    b = datasets.episodes("obsgym/LTIEstimate-v0", [10_000, 10_001, 10_002])
    np.testing.assert_array_equal(a.x, b.x)
    assert a.theta is None and len(a) == 3


def test_stream_equals_consecutive_resets() -> None:
    source = datasets.EpisodeSource("obsgym/OutlierEstimate-v0")
    data = source.stream(datasets.seed_generators([7])[0], 3)
    env = gym.make("obsgym/OutlierEstimate-v0")
    for j in range(3):
        _, info = env.reset(seed=7 if j == 0 else None)
        np.testing.assert_allclose(data.x[j, 0], info["state"], rtol=RTOL, atol=ATOL)
        np.testing.assert_allclose(data.mse_ref[j, 0], info["mse_ref"], rtol=RTOL)
    env.close()


def test_scenario_source_and_take() -> None:
    sc = presets.scenario("multirate", horizon=30)
    data = datasets.episodes(sc, [1, 2, 3])
    assert data.x.shape == (3, 30, 3) and data.mask.dtype == bool
    env = gym.make("obsgym/MultirateEstimate-v0", horizon=30)
    _, info = env.reset(seed=2)
    np.testing.assert_allclose(data.x[1, 0], info["state"], rtol=RTOL)
    env.close()
    sub = data.take([2, 0])
    np.testing.assert_array_equal(sub.x, data.x[[2, 0]])
    assert sub.seeds.tolist() == [3, 1]


def test_bad_input() -> None:
    with pytest.raises(UnknownNameError, match="env must be a registered obsgym id"):
        datasets.episodes("NoSuchEstimate-v0", [0])
    with pytest.raises(ValueError, match="seeds must be non-negative integers; got minimum -1"):
        datasets.episodes("LTIEstimate-v0", [-1, 2])
    with pytest.raises(ValueError, match="seeds must be a 1-D sequence of integers"):
        datasets.episodes("LTIEstimate-v0", [0.5])
    with pytest.raises(TypeError, match="seeds or \\(seed, n_episodes\\), not both"):
        datasets.episodes("LTIEstimate-v0", [0], seed=0, n_episodes=1)
    with pytest.raises(ValueError, match="n_episodes"):
        datasets.episodes("LTIEstimate-v0", seed=0, n_episodes=0)
    with pytest.raises(TypeError, match="env_kwargs only apply to an env id"):
        datasets.EpisodeSource(presets.scenario("lti"), horizon=3)


def test_generation_limits_blas_threads_unless_the_user_lifts_it(monkeypatch) -> None:
    from threadpoolctl import threadpool_info, threadpool_limits

    seen: list[int] = []
    source = datasets.EpisodeSource("obsgym/MismatchEstimate-v0")
    generate = source.scenario.generate_each

    def spy(rngs, horizon=None):  # type: ignore[no-untyped-def]
        seen.append(max(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"))
        return generate(rngs, horizon)

    monkeypatch.setattr(type(source.scenario), "generate_each", lambda self, r, h=None: spy(r, h))
    with threadpool_limits(limits=2, user_api="blas"):  # a pool of more than one thread
        monkeypatch.delenv("OBSGYM_BLAS_THREADS", raising=False)
        source.episodes([0, 1])
        monkeypatch.setenv("OBSGYM_BLAS_THREADS", "0")
        source.episodes([0, 1])
        outside = max(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas")
    assert seen == [1, outside]
