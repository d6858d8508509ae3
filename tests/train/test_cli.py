"""The command line: list, help, errors, bench, key=value parsing, shipped YAML."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import obsgym
from obsgym.registration import ENV_SPECS
from train import cli
from train.assignments import parse_assignments
from train.config import ALGOS, hyperparams_path, resolve_env_id
from train.errors import ConfigError, UnknownEnvError

ROOT = Path(__file__).resolve().parents[2]


def test_list_prints_every_registered_id_with_its_description(capsys):
    assert cli.main(["list", "--wide"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    for spec in ENV_SPECS:
        line = next(ln for ln in lines if ln.startswith(spec.id + " "))
        for text in (spec.plant, spec.sensing, spec.noise, spec.kind, spec.reference):
            assert text in line
    assert len(lines) == 2 + len(obsgym.env_ids())


def test_list_markdown(capsys):
    assert cli.main(["list", "--markdown"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("| id | plant |")
    assert sum(ln.startswith("| `obsgym/") for ln in lines) == len(ENV_SPECS)


@pytest.mark.parametrize("command", ["list", "train", "evaluate", "report", "sweep", "bench"])
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    assert f"usage: obsgym {command}" in capsys.readouterr().out


def test_unknown_env_id_lists_the_closest_matches():
    with pytest.raises(UnknownEnvError, match=r"closest matches: obsgym/LTIGain-v0"):
        resolve_env_id("obsgym/LTIGian-v0")
    with pytest.raises(UnknownEnvError, match=r"closest matches: obsgym/MultirateGain-v0"):
        resolve_env_id("MultiRateGian-v0")
    assert resolve_env_id("OutlierGain-v0") == "obsgym/OutlierGain-v0"
    # Names match case-insensitively.
    assert resolve_env_id("MultiRateGain-v0") == "obsgym/MultirateGain-v0"
    assert resolve_env_id("OBSGYM/ltiestimate-v0") == "obsgym/LTIEstimate-v0"


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--env", "obsgym/LTIGian-v0"],
        ["evaluate", "--baseline", "kalman", "--env", "LTIGian-v0"],
        ["report", "--env", "LTIGian-v0", "--episodes", "2"],
    ],
)
def test_unknown_env_id_is_a_one_line_error(argv, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"obsgym {argv[0]}: error: unknown env id")
    assert "closest matches: obsgym/LTIGain-v0" in err
    assert "Traceback" not in err


def test_console_entry_point_reports_errors_without_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "train.cli",
            "evaluate",
            "--baseline",
            "kalmann",
            "--env",
            "LTIGain-v0",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "unknown baseline 'kalmann'" in proc.stderr and "kalman_ss" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_evaluate_a_baseline(capsys):
    assert (
        cli.main(["evaluate", "--baseline", "kalman_ss", "--env", "LTIGain-v0", "--episodes", "3"])
        == 0
    )
    out = capsys.readouterr().out
    assert (
        "kalman_ss" in out
        and "obsgym/LTIGain-v0: MSE" in out
        and "scored on obsgym/LTIEstimate-v0" in out
    )


def test_missing_run_folder_is_a_clear_error(tmp_path, capsys):
    assert cli.main(["evaluate", "--model", str(tmp_path)]) == 1
    assert "is not a run folder" in capsys.readouterr().err


def test_bench_has_its_own_builder_and_measures_env_throughput(capsys):
    argv = ["bench", "--quick", "--only", "single", "--ids", "obsgym/LTIEstimate-v0"]
    assert cli.main([*argv, "--steps", "200"]) == 0
    out = capsys.readouterr().out
    assert "[single] obsgym/LTIEstimate-v0" in out and "vs CartPole-v1" in out
    assert cli.main(["bench", "--only", "kalman"]) == 2
    assert "--only must name benchmarks among single, vector" in capsys.readouterr().err


def test_parse_assignments():
    got = parse_assignments(
        [
            "gamma=0.5",
            "policy_kwargs.log_std_init=-2",
            "policy_kwargs.net_arch=[8, 8]",
            "normalize={norm_obs: false}",
            "policy=MlpPolicy",
            "divergence_penalty=1e10",
            "learning_rate=lin_3e-4",
        ]
    )
    assert got == {
        "gamma": 0.5,
        "policy_kwargs": {"log_std_init": -2, "net_arch": [8, 8]},
        "normalize": {"norm_obs": False},
        "policy": "MlpPolicy",
        "divergence_penalty": 1e10,
        "learning_rate": "lin_3e-4",
    }
    with pytest.raises(ConfigError, match="key=value"):
        parse_assignments(["gamma"])
    with pytest.raises(ConfigError, match="must be YAML"):
        parse_assignments(["net_arch=[1, 2"])
    with pytest.raises(ConfigError, match="inside a mapping"):
        parse_assignments(["gamma=1", "gamma.x=2"])


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--hyperparams", "no_such_argument=1"], "no_such_argument"),
        (["--env-kwargs", "history=0"], "env_kwargs of obsgym/LTIGain-v0: history must"),
        (
            ["--env-kwargs", "no_such_kwarg=1"],
            r"env_kwargs of obsgym/LTIGain-v0 must be among .*history.*; got 'no_such_kwarg'",
        ),
    ],
)
def test_bad_hyperparameter_is_a_clear_error(tmp_path, capsys, extra, message):
    argv = [
        "train",
        "--env",
        "LTIGain-v0",
        "--timesteps",
        "64",
        "--runs-dir",
        str(tmp_path),
        "--no-progress",
        *extra,
    ]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(message, err), err
    assert not list(tmp_path.iterdir()), "a failed start must not leave a run folder"


@pytest.mark.parametrize("algo", ALGOS)
def test_shipped_hyperparameters_build(algo):
    """Every entry of every shipped YAML names an id, builds its env and its algorithm."""
    from train.runs.config import resolve_run_config
    from train.sb3.train import algo_class, build_algo_kwargs, make_training_env

    table = yaml.safe_load(hyperparams_path(algo).read_text())
    assert "default" in table
    ids_without_entry = [i for i in obsgym.env_ids() if i not in table]
    for key in table:
        env_id = ids_without_entry[0] if key == "default" else key
        assert env_id in obsgym.env_ids(), key
        config = resolve_run_config(algo, env_id)
        assert config.hyperparams_key == key
        venv, _ = make_training_env(config)
        kwargs = build_algo_kwargs(algo, config.hyperparams, venv.action_space.shape[0])
        model = algo_class(algo)(config.hyperparams["policy"], venv, device="cpu", **kwargs)
        assert model.n_envs == config.hyperparams["n_envs"]
        venv.close()


def test_zoo_noise_keys_give_gaussian_action_noise():
    """rl-zoo3's ``noise_type``/``noise_std`` become SB3's noise, as ``action_noise`` does."""
    import numpy as np
    from stable_baselines3.common.noise import NormalActionNoise

    from train.runs.config import resolve_run_config
    from train.sb3.train import build_algo_kwargs

    over = {"noise_type": "normal", "noise_std": 0.1}
    config = resolve_run_config("td3", "obsgym/LTIGain-v0", hyperparams=over)
    assert config.hyperparams["noise_type"] == "normal"
    kwargs = build_algo_kwargs("td3", config.hyperparams, 3)
    noise = kwargs["action_noise"]
    assert isinstance(noise, NormalActionNoise) and "noise_type" not in kwargs
    np.testing.assert_array_equal(noise._sigma, np.full(3, 0.1))
    with pytest.raises(ConfigError, match="not both"):
        build_algo_kwargs("td3", {"noise_std": 0.2, "action_noise": {"std": 0.1}}, 3)
    with pytest.raises(ConfigError, match="must be 'normal'"):
        build_algo_kwargs("td3", {"noise_type": "ornstein-uhlenbeck"}, 3)


# ---------------------------------------------------------------- user mistakes: one line each
def _bad_file(tmp_path: Path, content: bytes) -> str:
    path = tmp_path / "hp.yml"
    path.write_bytes(content)
    return str(path)


USER_ERRORS = {
    "malformed-hyperparams-file": (
        lambda t: ["train", "--hyperparams-file", _bad_file(t, b"obsgym/LTIGain-v0: [1, 2\n")],
        r"hyperparameter file .*hp\.yml must be valid YAML; .* at line 2",
    ),
    "non-utf8-hyperparams-file": (
        lambda t: ["train", "--hyperparams-file", _bad_file(t, b"default:\n  gamma: 0.9\xff\n")],
        r"hyperparameter file .*hp\.yml must be UTF-8 text; byte 21 is not",
    ),
    "threads-0": (lambda t: ["train", "--threads", "0"], r"--threads: must be an integer >= 1"),
    "seed-negative": (lambda t: ["train", "--seed", "-1"], r"--seed: must be an integer >= 0"),
    "evaluate-seed-negative": (
        lambda t: ["evaluate", "--baseline", "kalman", "--seed", "-3"],
        r"--seed: must be an integer >= 0; got '-3'",
    ),
    "batch-size-0": (
        lambda t: ["train", "--hyperparams", "batch_size=0"],
        r"batch_size must be >= 2 for ppo; got 0",
    ),
    "negative-learning-rate": (
        lambda t: ["train", "--hyperparams", "learning_rate=-3e-4"],
        r"learning_rate must be > 0; got -0.0003",
    ),
    "negative-linear-schedule": (
        lambda t: ["train", "--algo", "sac", "--hyperparams", "learning_rate=lin_-1e-3"],
        r"learning_rate must be > 0; got 'lin_-1e-3'",
    ),
    "unwritable-runs-dir": (
        lambda t: ["train", "--runs-dir", _bad_file(t, b"x") + "/runs"],
        r"--runs-dir must be a writable folder; got .*hp\.yml is a file",
    ),
    "unwritable-out": (
        lambda t: ["report", "--out", _bad_file(t, b"x") + "/out", "--episodes", "2"],
        r"--out must be a writable folder; got .*hp\.yml is a file",
    ),
    "unwritable-json": (
        lambda t: ["evaluate", "--baseline", "kalman", "--json", _bad_file(t, b"x") + "/e.json"],
        r"--json must be a writable file path; got .*hp\.yml is a file",
    ),
    "env-kwarg-typo": (
        lambda t: ["train", "--env-kwargs", "histroy=8"],
        r"env_kwargs of obsgym/LTIGain-v0 must be among .*; got 'histroy' \(closest: history\)",
    ),
    "fractional-timesteps": (
        lambda t: ["train", "--timesteps", "1.5e2"],  # 150: fine; the one below is not
        None,
    ),
}


@pytest.mark.parametrize("case", [c for c, (_, m) in USER_ERRORS.items() if m is not None])
def test_user_errors_are_one_line_exit_2_before_any_work(case, tmp_path, capsys, monkeypatch):
    make_argv, message = USER_ERRORS[case]
    argv = make_argv(tmp_path)
    if argv[0] == "train" and "--runs-dir" not in argv:
        argv += ["--runs-dir", str(tmp_path / "runs")]

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the arguments were checked")

    import train.evaluation.engine as engine
    import train.evaluation.evaluate as evaluate
    import train.sb3.train as trainer

    monkeypatch.setattr(trainer, "make_training_env", no_work)
    monkeypatch.setattr(evaluate, "rollout", no_work)
    monkeypatch.setattr(engine, "rollout", no_work)
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    assert len(err.strip().splitlines()) == 1, err
    assert re.search(message, err), err
    assert "Traceback" not in err and not out  # nothing announced either
    assert not (tmp_path / "runs").exists(), "no run folder may be left behind"


def test_a_folder_that_cannot_be_written_is_refused(tmp_path, monkeypatch, capsys):
    import tempfile

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "TemporaryFile", refuse)  # a read-only folder (we run as root)
    assert cli.main(["train", "--runs-dir", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert f"--runs-dir must be a writable folder; got '{tmp_path / 'runs'}'" in err
    assert "Permission denied" in err


def test_integral_floats_are_accepted_for_counts():
    from train.runs.config import resolve_run_config

    parser = cli.build_parser()
    assert parser.parse_args(["train", "--timesteps", "1e4"]).timesteps == 10_000
    assert parser.parse_args(["report", "--episodes", "2.0"]).episodes == 2
    with pytest.raises(SystemExit):
        parser.parse_args(["train", "--timesteps", "1.5"])
    assert resolve_run_config("ppo", "LTIGain-v0", timesteps=1e4).n_timesteps == 10_000
    config = resolve_run_config("ppo", "LTIGain-v0", hyperparams={"n_timesteps": "1e6"})
    assert config.n_timesteps == 10**6


def test_evaluate_help_prints_a_plain_percent(capsys):
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "95% confidence" in out and "%%" not in out


def test_baseline_names_are_case_insensitive_and_suggestions_are_close(capsys):
    from train.evaluation.evaluate import baseline_by_name

    assert baseline_by_name("LTIGain-v0", "KALMAN_SS").name == "kalman_ss"
    with pytest.raises(
        ConfigError, match=r"unknown baseline 'kalmann'.*\(closest: kalman, kalman_ss\)$"
    ):
        baseline_by_name("LTIGain-v0", "kalmann")
    with pytest.raises(
        ConfigError,
        match=r"baseline 'mcv' does not apply to obsgym/LTIGain-v0; "
        r"it applies to obsgym/OutlierEstimate-v0",
    ):
        baseline_by_name("LTIGain-v0", "mcv")


def test_unknown_plant_says_plant():
    import gymnasium as gym

    from baselines.errors import UnknownNameError

    with pytest.raises(UnknownNameError, match=r"^plant must be one of .*closest: cartpole"):
        gym.make("obsgym/LTIGain-v0", plant="cartpol")
