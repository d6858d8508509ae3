"""The command line: list, help, errors, bench delegation, key=value parsing, shipped YAML."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

import obsgym
from obsgym.registration import ENV_SPECS
from train import cli
from train.config import (
    ALGOS,
    CLIError,
    UnknownEnvError,
    hyperparams_path,
    parse_assignments,
    resolve_env_id,
)

ROOT = Path(__file__).resolve().parents[2]


def test_list_prints_every_registered_id_with_its_description(capsys):
    assert cli.main(["list"]) == 0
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


@pytest.mark.parametrize("command", ["list", "train", "evaluate", "report"])
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([command, "--help"])
    assert exc.value.code == 0
    assert f"usage: obsgym {command}" in capsys.readouterr().out


def test_unknown_env_id_lists_the_closest_matches():
    with pytest.raises(UnknownEnvError, match=r"closest matches: obsgym/LTIGain-v0"):
        resolve_env_id("obsgym/LTIGian-v0")
    with pytest.raises(UnknownEnvError, match=r"closest matches: obsgym/MultirateGain-v0"):
        resolve_env_id("MultiRateGain-v0")
    assert resolve_env_id("OutlierGain-v0") == "obsgym/OutlierGain-v0"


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
    assert cli.main(["evaluate", "--model", str(tmp_path)]) == 2
    assert "is not a run folder" in capsys.readouterr().err


def test_bench_without_its_module_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.setattr(cli, "BENCH_MODULE", "train._no_such_bench_module")
    assert cli.main(["bench", "--help"]) == 2
    err = capsys.readouterr().err
    assert (
        "obsgym bench: error: the benchmark module train._no_such_bench_module is not installed"
        in err
    )


def test_bench_delegates_to_main(monkeypatch, tmp_path, capsys):
    (tmp_path / "fake_bench_main.py").write_text(
        textwrap.dedent("""
        def main(argv):
            print("bench got", argv)
            return 3
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli, "BENCH_MODULE", "fake_bench_main")
    assert cli.main(["bench", "--episodes", "5"]) == 3
    assert "bench got ['--episodes', '5']" in capsys.readouterr().out


def test_bench_delegates_to_add_arguments_and_run(monkeypatch, tmp_path, capsys):
    (tmp_path / "fake_bench_run.py").write_text(
        textwrap.dedent("""
        def add_arguments(parser):
            parser.add_argument("--n", type=int, default=1)

        def run(args):
            print("n =", args.n)
            return 0
    """)
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(cli, "BENCH_MODULE", "fake_bench_run")
    assert cli.main(["bench", "--n", "7"]) == 0
    assert "n = 7" in capsys.readouterr().out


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
    with pytest.raises(CLIError, match="key=value"):
        parse_assignments(["gamma"])
    with pytest.raises(CLIError, match="must be YAML"):
        parse_assignments(["net_arch=[1, 2"])
    with pytest.raises(CLIError, match="inside a mapping"):
        parse_assignments(["gamma=1", "gamma.x=2"])


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--hyperparams", "no_such_argument=1"], "no_such_argument"),
        (["--env-kwargs", "history=0"], "env_kwargs of obsgym/LTIGain-v0: history must"),
        (["--env-kwargs", "no_such_kwarg=1"], "env_kwargs of obsgym/LTIGain-v0: .*no_such_kwarg"),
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
    assert not list(tmp_path.rglob("*.yml")), "a failed start must not leave a run folder"


@pytest.mark.parametrize("algo", ALGOS)
def test_shipped_hyperparameters_build(algo):
    """Every entry of every shipped YAML names an id, builds its env and its algorithm."""
    from train.sb3.train import algo_class, build_algo_kwargs, make_training_env, resolve_config

    table = yaml.safe_load(hyperparams_path(algo).read_text())
    assert "default" in table
    ids_without_entry = [i for i in obsgym.env_ids() if i not in table]
    for key in table:
        env_id = ids_without_entry[0] if key == "default" else key
        assert env_id in obsgym.env_ids(), key
        config = resolve_config(algo, env_id)
        assert config["hyperparams_key"] == key
        venv, _ = make_training_env(config)
        kwargs = build_algo_kwargs(algo, config["hyperparams"], venv.action_space.shape[0])
        model = algo_class(algo)(config["hyperparams"]["policy"], venv, device="cpu", **kwargs)
        assert model.n_envs == config["hyperparams"]["n_envs"]
        venv.close()
