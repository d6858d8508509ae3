"""Every shipped hyperparameter entry is valid for rl-zoo3 as is.

Each entry goes through rl-zoo3's own parsing (``ExperimentManager.setup_experiment``:
``read_hyperparameters`` and ``_preprocess_hyperparams``: schedules, ``normalize``,
``env_kwargs``, ``n_envs``, ``env_wrapper``, ``callback``), which builds the envs and
the model; the model must match the one ``obsgym train`` builds from the same entry.
"""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import yaml

import obsgym
from train.config import ALGOS, ZOO_ALGOS, hyperparams_path
from train.entries import eval_settings
from train.errors import ConfigError
from train.names import zoo_entries
from train.runs.config import resolve_run_config
from train.sb3.train import algo_class, build_algo_kwargs, make_training_env
from train.sb3.zoo_callback import ZooMSEEvalCallback

#: Attributes of the built models that the hyperparameters set.
COMPARED = (
    "gamma",
    "gae_lambda",
    "n_steps",
    "batch_size",
    "n_epochs",
    "ent_coef",
    "buffer_size",
    "learning_starts",
    "n_envs",
)


def _cases() -> list[tuple[str, str]]:
    out = [("ppo", env_id) for env_id in obsgym.env_ids()]
    for algo in ALGOS:
        if algo != "ppo":
            out += [(algo, "obsgym/LTIGain-v0"), (algo, "obsgym/OutlierEstimate-v0")]
    return out


def zoo_setup(algo: str, env_id: str, tmp_path, **kwargs):
    """rl-zoo3's ExperimentManager on a shipped file: (manager, model, saved hyperparams)."""
    from rl_zoo3.exp_manager import ExperimentManager

    manager = ExperimentManager(
        argparse.Namespace(),
        ZOO_ALGOS.get(algo, algo),
        env_id,
        str(tmp_path),
        eval_freq=-1,  # zoo's own EvalCallback is not part of an entry
        config=str(hyperparams_path(algo)),
        device="cpu",
        verbose=0,
        **kwargs,
    )
    model, saved = manager.setup_experiment()
    return manager, model, saved


@pytest.mark.parametrize(("algo", "env_id"), _cases())
def test_every_entry_builds_under_rl_zoo3_and_matches_obsgym_train(algo, env_id, tmp_path, capsys):
    manager, model, saved = zoo_setup(algo, env_id, tmp_path)
    capsys.readouterr()  # zoo prints the hyperparameters
    config = resolve_run_config(algo, env_id)
    hp = config.hyperparams
    venv, normalizer = make_training_env(config)
    try:
        # Same entry: what zoo saved is the file's entry (zoo adds gamma to `normalize`, SAC
        # use_sde to `policy_kwargs`, in place; both are compared on the models below).
        assert set(saved) <= set(hp)
        for key in set(saved) - {"normalize", "policy_kwargs"}:
            assert saved[key] == hp[key], key
        kwargs = build_algo_kwargs(algo, hp, int(np.prod(venv.action_space.shape)))
        ours = algo_class(algo)(hp["policy"], venv, device="cpu", **kwargs)
        # Same spaces (the wrappers), same algorithm arguments, same networks.
        assert model.observation_space == ours.observation_space
        assert model.action_space == ours.action_space
        assert type(model.policy) is type(ours.policy)
        assert model.policy_kwargs == ours.policy_kwargs
        for name in COMPARED:
            assert getattr(model, name, None) == getattr(ours, name, None), name
        lr_zoo, lr_ours = model.lr_schedule(1.0), ours.lr_schedule(1.0)
        assert lr_zoo == pytest.approx(lr_ours) and model.lr_schedule(0.5) == pytest.approx(
            ours.lr_schedule(0.5)
        )
        assert model.env.num_envs == hp["n_envs"]
        assert manager.env_kwargs == config.env_kwargs
        assert (model.get_vec_normalize_env() is not None) == (normalizer is not None)
        if normalizer is not None:
            zoo_norm = model.get_vec_normalize_env()
            for name in ("norm_obs", "norm_reward", "gamma", "clip_obs", "clip_reward"):
                assert getattr(zoo_norm, name) == getattr(normalizer, name), name
        # The MSE callback of the entry, built by zoo from its dotted name, with its settings.
        mse = [cb for cb in manager.callbacks if isinstance(cb, ZooMSEEvalCallback)]
        assert len(mse) == 1
        freq, episodes = eval_settings(hp)
        assert mse[0].n_episodes == episodes and mse[0].total_eval_freq == freq
    finally:
        venv.close()
        model.env.close()


def test_the_recurrent_file_has_zoo_name_and_obsgym_name():
    assert hyperparams_path("recurrent-ppo").name == "ppo_lstm.yml"
    assert hyperparams_path("recurrent-ppo").is_file()
    config = resolve_run_config("recurrent-ppo", "obsgym/LTIGain-v0")
    assert config.hyperparams["policy"] == "MlpLstmPolicy"


def test_shipped_files_use_only_keys_zoo_reads():
    """No obsgym-only key is left in a shipped entry (zoo passes unknown keys to the algorithm)."""
    obsgym_only = {
        "reward_transform",
        "obs_transform",
        "action_transform",
        "eval_freq",
        "n_eval_episodes",
    }
    for algo in ALGOS:
        table = yaml.safe_load(hyperparams_path(algo).read_text())
        for key, entry in table.items():
            assert not obsgym_only & set(entry), (algo, key)
            for name, _ in zoo_entries(entry.get("env_wrapper"), "env_wrapper"):
                assert name.startswith("train.sb3.gym_wrappers."), name


def _stack(venv) -> list[type]:
    out = []
    while hasattr(venv, "venv"):
        out.append(type(venv))
        venv = venv.venv
    return [*out, type(venv)]


def test_bad_zoo_entries_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="env_wrapper must be a dotted class name"):
        zoo_entries([3], "env_wrapper")
    with pytest.raises(ConfigError, match="callback entries must map a dotted class name"):
        zoo_entries([{"a.B": [1]}], "callback")
    file = tmp_path / "ppo.yml"
    file.write_text(yaml.safe_dump({"default": {"n_timesteps": 10, "env_wrapper": "my.Wrapper"}}))
    with pytest.raises(ConfigError, match=r"env_wrapper must name one of obsgym's.*'my\.Wrapper'"):
        resolve_run_config("ppo", "obsgym/LTIGain-v0", hyperparams_file=file)
    allowed = {"default": {"n_timesteps": 10, "env_wrapper": "gymnasium.wrappers.TimeLimit"}}
    file.write_text(yaml.safe_dump(allowed))
    config = resolve_run_config("ppo", "obsgym/LTIGain-v0", hyperparams_file=file)
    with pytest.raises(ConfigError, match="env_wrapper must name obsgym's wrappers"):
        make_training_env(config)
    file.write_text(
        yaml.safe_dump(
            {
                "default": {
                    "n_timesteps": 10,
                    "env_wrapper": [
                        {"train.sb3.gym_wrappers.RewardTransformWrapper": {"type": "log"}}
                    ],
                }
            }
        )
    )
    config = resolve_run_config("ppo", "obsgym/LTIGain-v0", hyperparams_file=file)
    with pytest.raises(ConfigError, match="RewardTransformWrapper takes kind, value; got"):
        make_training_env(config)
    hp = {"callback": [{"train.sb3.zoo_callback.ZooMSEEvalCallback": {"episodes": 3}}]}
    with pytest.raises(ConfigError, match="takes eval_freq, n_eval_episodes"):
        eval_settings(hp)
    mse = "train.sb3.zoo_callback.ZooMSEEvalCallback"
    with pytest.raises(ConfigError, match="n_eval_episodes must be >= 2; got 0"):
        eval_settings({"callback": {mse: {"n_eval_episodes": 0}}})
    assert eval_settings({"callback": {mse: {"eval_freq": 0}}}) == (0, 64)  # final one only
