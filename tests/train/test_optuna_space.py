"""The Optuna search space for PPO on obsgym."""

from __future__ import annotations

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from train.sb3.optuna_space import (  # noqa: E402
    NET_ARCHS,
    convert_ppo_params,
    register_with_zoo,
    sample_ppo_params,
    zoo_sample_ppo_params,
)


def _trials(n: int, seed: int = 0):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
    return [study.ask() for _ in range(n)]


def test_samples_cover_obsgym_ranges():
    samples = [sample_ppo_params(t, "obsgym/OutlierGain-v0") for t in _trials(200)]
    gammas = np.array([s["gamma"] for s in samples])
    log_std = np.array([s["policy_kwargs"]["log_std_init"] for s in samples])
    scales = np.array([s["env_kwargs"]["gain_scale"] for s in samples])
    assert gammas.min() >= 0.0 and gammas.max() <= 0.99
    # Uniform on [0, 0.99]: 200 draws reach below 0.05 and above 0.9 (each misses w.p. < 1e-4).
    assert gammas.min() < 0.05 and gammas.max() > 0.9
    assert log_std.min() >= -4.0 and log_std.max() <= 0.0 and log_std.min() < -3.5
    assert scales.min() >= 1.0 and scales.max() <= 16.0
    for s in samples:
        assert s["batch_size"] <= s["n_steps"]
        for key in ("n_steps", "batch_size"):
            assert s[key] & (s[key] - 1) == 0  # a power of two
        assert s["policy_kwargs"]["net_arch"] in NET_ARCHS.values()


def test_estimate_ids_and_zoo_samples_have_no_gain_scale():
    (trial,) = _trials(1)
    assert "env_kwargs" not in sample_ppo_params(trial, "obsgym/LTIEstimate-v0")
    (trial,) = _trials(1, seed=1)
    sample = zoo_sample_ppo_params(trial, 4, 8, {})
    assert "env_kwargs" not in sample and "gamma" in sample


def test_fixed_parameters_convert_exactly():
    params = {
        "gamma": 0.25,
        "gae_lambda": 0.5,
        "log_std_init": -3.0,
        "learning_rate": 1e-4,
        "n_steps_pow": 6,
        "batch_size_pow": 9,
        "n_epochs": 5,
        "clip_range": 0.1,
        "ent_coef": 1e-6,
        "max_grad_norm": 1.0,
        "net_arch": "tiny",
        "gain_scale": 8.0,
    }
    hp = sample_ppo_params(optuna.trial.FixedTrial(params), "obsgym/LTIGain-v0")
    assert hp == convert_ppo_params(params)
    assert hp["n_steps"] == 64 and hp["batch_size"] == 64  # clamped to n_steps
    assert hp["policy_kwargs"] == {"log_std_init": -3.0, "net_arch": {"pi": [64], "vf": [64]}}
    assert hp["env_kwargs"] == {"gain_scale": 8.0}


def test_a_sample_merged_into_the_shipped_entry_builds_the_model():
    """What obsgym sweep does with a sample: merge it into the entry and build the model."""
    from train.runs.config import resolve_run_config
    from train.sb3.train import algo_class, build_algo_kwargs, make_training_env

    for trial in _trials(3, seed=4):
        sample = sample_ppo_params(trial, "obsgym/MultirateGain-v0")
        config = resolve_run_config("ppo", "obsgym/MultirateGain-v0", hyperparams=sample)
        hp = config.hyperparams
        assert config.env_kwargs["gain_scale"] == sample["env_kwargs"]["gain_scale"]
        assert config.env_kwargs["history"] == 4  # the entry's own env kwargs are kept
        venv, _ = make_training_env(config)
        try:
            kwargs = build_algo_kwargs("ppo", hp, int(np.prod(venv.action_space.shape)))
            model = algo_class("ppo")(hp["policy"], venv, device="cpu", **kwargs)
            assert model.gamma == pytest.approx(sample["gamma"])
            assert model.policy_kwargs["log_std_init"] == sample["policy_kwargs"]["log_std_init"]
            core = venv.unwrapped.venv.unwrapped.core
            assert core.gain_scale == sample["env_kwargs"]["gain_scale"]
        finally:
            venv.close()


def test_register_with_zoo_replaces_zoo_ppo_sampler(monkeypatch):
    from rl_zoo3 import hyperparams_opt

    monkeypatch.setitem(hyperparams_opt.HYPERPARAMS_SAMPLER, "ppo", None)
    monkeypatch.setitem(hyperparams_opt.HYPERPARAMS_CONVERTER, "ppo", None)
    register_with_zoo()
    assert hyperparams_opt.HYPERPARAMS_SAMPLER["ppo"] is zoo_sample_ppo_params
    (trial,) = _trials(1, seed=2)
    sample = hyperparams_opt.HYPERPARAMS_SAMPLER["ppo"](trial, 4, 8, {})
    assert hyperparams_opt.HYPERPARAMS_CONVERTER["ppo"](trial.params) == sample
