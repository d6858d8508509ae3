"""rl-zoo3 run folders read by obsgym without executing their contents."""

from __future__ import annotations

import argparse
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from train.errors import RunFolderError
from train.evaluation.runs import load_zoo_run
from train.evaluation.zoo_runs import is_zoo_run, read_zoo_yaml
from train.sb3.rollout import rollout, summarize

# Each module run trains three tiny zoo runs in-process (zoo's ExperimentManager).
pytestmark = pytest.mark.slow


def _zoo_train(root: Path, algo: str, env_id: str, **hyperparams) -> Path:
    """A real rl-zoo3 run folder: zoo's ExperimentManager, a tiny budget, zoo's save."""
    from rl_zoo3.exp_manager import ExperimentManager

    from train.config import hyperparams_path
    from train.evaluation.zoo_runs import ZOO_TO_OBSGYM

    manager = ExperimentManager(
        argparse.Namespace(algo=algo, env=env_id, seed=3, env_kwargs=None),
        algo,
        env_id,
        str(root),
        n_timesteps=64,
        eval_freq=-1,
        config=str(hyperparams_path(ZOO_TO_OBSGYM[algo])),
        hyperparams=hyperparams or None,
        device="cpu",
        verbose=0,
        seed=3,
        log_interval=-1,  # zoo's command-line default (SB3's own)
    )
    model, _ = manager.setup_experiment()
    manager.learn(model)
    manager.save_trained_model(model)
    model.env.close()
    return Path(manager.save_path)


@pytest.fixture(scope="module")
def zoo_runs(tmp_path_factory):
    import contextlib
    import io

    root = tmp_path_factory.mktemp("zoo")
    with contextlib.redirect_stdout(io.StringIO()):  # zoo prints its hyperparameters
        return {
            # Tiny rollouts (n_steps x n_envs = 128 steps): the layout, not the learning.
            "outlier": _zoo_train(root, "ppo", "obsgym/OutlierGain-v0", n_steps=16, batch_size=16),
            "normalized": _zoo_train(
                root,
                "ppo",
                "obsgym/LTIGain-v0",
                normalize={"norm_obs": True, "norm_reward": False},
                n_steps=32,
                batch_size=32,
            ),
            "lstm": _zoo_train(
                root, "ppo_lstm", "obsgym/LTIEstimate-v0", n_steps=32, batch_size=32
            ),
        }


def test_layout_and_config_are_read_as_zoo_wrote_them(zoo_runs):
    run_dir = zoo_runs["outlier"]
    assert run_dir.name == "obsgym-OutlierGain-v0_1" and run_dir.parent.name == "ppo"
    assert is_zoo_run(run_dir) and is_zoo_run(run_dir / "obsgym-OutlierGain-v0.zip")
    text = (run_dir / "obsgym-OutlierGain-v0" / "config.yml").read_text()
    assert text.startswith("!!python/object/apply:collections.OrderedDict")
    run = load_zoo_run(run_dir)
    assert run.algo == "ppo" and run.env_id == "obsgym/OutlierGain-v0"
    assert run.env_kwargs == {"history": 2, "gain_scale": 10.0}
    assert run.config.hyperparams["env_wrapper"][1] == "train.sb3.gym_wrappers.InnovationLogWrapper"
    assert run.normalizer() is None  # rewards only: the actions need no statistics


def test_model_from_weights_acts_as_zoo_saved_it(zoo_runs):
    """Predictions and the scored MSE equal those of SB3's own (unpickling) load of the zip."""
    from stable_baselines3 import PPO

    run = load_zoo_run(zoo_runs["outlier"])
    model = run.load_model()
    reference = PPO.load(run.model_path, device="cpu")  # trusted here: the test wrote it
    obs = np.random.default_rng(0).normal(size=(16, *model.observation_space.shape))
    np.testing.assert_array_equal(
        model.predict(obs.astype(np.float32), deterministic=True)[0],
        reference.predict(obs.astype(np.float32), deterministic=True)[0],
    )
    hp = run.config.hyperparams
    ours = summarize(rollout(model, run.env_id, 4, 10_000, run.env_kwargs, policy_io=hp))
    theirs = summarize(rollout(reference, run.env_id, 4, 10_000, run.env_kwargs, policy_io=hp))
    assert ours["mse_db"] == theirs["mse_db"]


def test_recurrent_run_under_zoo_name_ppo_lstm(zoo_runs):
    run = load_zoo_run(zoo_runs["lstm"])
    assert zoo_runs["lstm"].parent.name == "ppo_lstm"
    assert run.algo == "recurrent-ppo"
    model = run.load_model()
    s = summarize(rollout(model, run.env_id, 2, 10_000, run.env_kwargs))
    assert np.isfinite(s["mse_db"])


def test_normalised_observations_need_trust_pickle(zoo_runs):
    from stable_baselines3.common.vec_env import VecNormalize

    from train.errors import UntrustedRunError
    from train.sb3.vec_env import NativeVecEnv

    run = load_zoo_run(zoo_runs["normalized"])
    assert run.normalizer_path is not None and run.normalizer_path.name == "vecnormalize.pkl"
    with pytest.raises(UntrustedRunError, match="pickled VecNormalize the model needs"):
        run.normalizer()
    trusted = load_zoo_run(zoo_runs["normalized"], trust_pickle=True)
    env = NativeVecEnv(run.env_id, 1)
    with pytest.warns(UserWarning, match="unpickling .*vecnormalize.pkl"):
        norm = trusted.normalizer()(env)
    saved = VecNormalize.load(str(run.normalizer_path), NativeVecEnv(run.env_id, 1))
    np.testing.assert_array_equal(norm.obs_rms.mean, saved.obs_rms.mean)
    assert not norm.training and not norm.norm_reward


def test_malicious_yaml_is_refused_not_run(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "config.yml"
    bad.write_text(f'!!python/object/apply:os.system ["touch {marker}"]\n')
    with pytest.raises(RunFolderError, match="must be plain YAML"):
        read_zoo_yaml(bad)
    assert not marker.exists()
    bad.write_text("!!python/object/apply:collections.OrderedDict\n- 3\n")
    with pytest.raises(RunFolderError, match="list of \\[key, value\\] pairs"):
        read_zoo_yaml(bad)


class _Exploit:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def test_malicious_weights_are_refused_not_run(zoo_runs, tmp_path):
    run_dir = tmp_path / "ppo" / "obsgym-OutlierGain-v0_1"
    shutil.copytree(zoo_runs["outlier"], run_dir)
    zip_path = run_dir / "obsgym-OutlierGain-v0.zip"
    marker = tmp_path / "pwned"
    with zipfile.ZipFile(zoo_runs["outlier"] / zip_path.name) as src:
        entries = {name: src.read(name) for name in src.namelist() if name != "policy.pth"}
    with zipfile.ZipFile(zip_path, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)
        archive.writestr("policy.pth", pickle.dumps({"weight": _Exploit(marker)}))
    run = load_zoo_run(run_dir)
    with pytest.raises(RunFolderError, match="not a weights-only state dict"):
        run.load_model()
    assert not marker.exists()


def test_bad_zoo_folders_are_clear_errors(zoo_runs, tmp_path):
    with pytest.raises(RunFolderError, match="not an rl-zoo3 run folder"):
        load_zoo_run(tmp_path)
    other = tmp_path / "ppo" / "CartPole-v1_1"
    (other / "CartPole-v1").mkdir(parents=True)
    (other / "CartPole-v1" / "config.yml").write_text("n_envs: 1\n")
    (other / "CartPole-v1.zip").write_bytes(b"")
    with pytest.raises(RunFolderError, match="not of an obsgym id"):
        load_zoo_run(other)
    code = tmp_path / "ppo" / "obsgym-OutlierGain-v0_5"
    shutil.copytree(zoo_runs["outlier"], code)
    (code / "obsgym-OutlierGain-v0" / "config.yml").write_text(
        "policy_kwargs: dict(net_arch=[64])\n"
    )
    with pytest.raises(RunFolderError, match="policy_kwargs is Python code"):
        load_zoo_run(code)
    with pytest.raises(RunFolderError, match=r"best_model\.zip does not exist"):
        load_zoo_run(zoo_runs["outlier"], "best")


# --------------------------------------------------- obsgym evaluate / report on zoo runs
def test_obsgym_evaluate_reads_a_zoo_run(zoo_runs, capsys):
    from stable_baselines3 import PPO

    from train import cli

    run_dir = zoo_runs["outlier"]
    assert cli.main(["evaluate", "--model", str(run_dir), "--episodes", "3"]) == 0
    out = capsys.readouterr().out
    assert "ppo (zoo obsgym-OutlierGain-v0_1) obsgym/OutlierGain-v0: MSE" in out
    reference = PPO.load(run_dir / "obsgym-OutlierGain-v0.zip", device="cpu")  # trusted here
    run = load_zoo_run(run_dir)
    expected = summarize(
        rollout(reference, run.env_id, 3, 10_000, run.env_kwargs, policy_io=run.config.hyperparams)
    )
    assert f"MSE {expected['mse_db']:+.3f} dB" in out
    # The zip inside the folder works as well, and zoo's normalised run needs --trust-pickle.
    assert (
        cli.main(
            ["evaluate", "--model", str(run_dir / "obsgym-OutlierGain-v0.zip"), "--episodes", "2"]
        )
        == 0
    )
    capsys.readouterr()
    assert cli.main(["evaluate", "--model", str(zoo_runs["normalized"]), "--episodes", "2"]) == 2
    assert "pickled VecNormalize the model needs" in capsys.readouterr().err


def test_scan_and_report_find_zoo_runs(zoo_runs, tmp_path):
    from train.evaluation.evaluate import load_run, scan_runs
    from train.evaluation.report import run_report
    from train.evaluation.runs import ZooRun

    root = zoo_runs["outlier"].parent.parent
    assert isinstance(load_run(zoo_runs["outlier"] / "obsgym-OutlierGain-v0"), ZooRun)
    runs, skipped = scan_runs(root)
    assert sorted(r.path.name for r in runs) == [
        "obsgym-LTIEstimate-v0_1",
        "obsgym-OutlierGain-v0_1",
    ]
    assert [s.path.parent.name for s in skipped] == ["obsgym-LTIGain-v0_1"]
    assert "--trust-pickle" in skipped[0].reason
    # Trusted, the normalised run is usable (its pickle is read when it is evaluated).
    trusted, none_skipped = scan_runs(root, trust_pickle=True)
    assert len(trusted) == 3 and not none_skipped
    path = run_report(
        env_ids=["obsgym/OutlierGain-v0"],
        models=[str(zoo_runs["outlier"])],
        out_dir=tmp_path / "report",
        n_episodes=2,
        progress=False,
    )
    assert "ppo (zoo obsgym-OutlierGain-v0_1)" in path.read_text()


def test_a_hand_made_config_without_hyperparams_is_a_clear_error(tmp_path):
    import yaml

    from train.evaluation.evaluate import load_run
    from train.evaluation.runs import RunFolderError

    (tmp_path / "config.yml").write_text(
        yaml.safe_dump({"algo": "ppo", "env_id": "obsgym/LTIGain-v0"})
    )
    (tmp_path / "model.pt").write_bytes(b"")
    with pytest.raises(
        RunFolderError, match=r"hyperparams must be the mapping the run trains with; got none"
    ):
        load_run(tmp_path)
