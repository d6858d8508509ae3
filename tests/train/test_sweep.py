"""``obsgym sweep`` without Ray running: the grid, its validation, the one-line errors.

Every bad input fails before any trial starts (and before Ray is
imported); the Ray-backed behaviour is in ``test_sweep_ray.py``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from train.assignments import parse_assignments
from train.cli import build_parser, main
from train.errors import ConfigError
from train.sweep.grid import (
    SweepSpec,
    config_id,
    expand,
    grid_overrides,
    parse_seeds,
    spec_from_flags,
    spec_from_yaml,
)
from train.sweep.records import SweepRecords
from train.sweep.trial import trial_of


def _sweep(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(["sweep", *argv])
    err = capsys.readouterr().err.strip()
    return code, err


# ---------------------------------------------------------------------------- grid
def test_parse_seeds_ranges_and_errors() -> None:
    assert parse_seeds(["0-3"]) == (0, 1, 2, 3)
    assert parse_seeds(["0-2", "7", 1]) == (0, 1, 2, 7)
    assert parse_seeds("5") == (5,)
    for bad in (["3-1"], ["-1"], ["x"], [1.5]):
        with pytest.raises(ConfigError, match=r"--seeds must be non-negative integers or ranges"):
            parse_seeds(bad)


def test_hyperparams_alternatives_are_a_product() -> None:
    sets = grid_overrides(["gamma=0.5|0.9", "policy_kwargs.log_std_init=-1|-2", "n_epochs=5"])
    assert len(sets) == 4
    assert {(s["gamma"], s["policy_kwargs"]["log_std_init"]) for s in sets} == {
        (0.5, -1),
        (0.5, -2),
        (0.9, -1),
        (0.9, -2),
    }
    assert all(s["n_epochs"] == 5 for s in sets)
    # a list value is one alternative, not a grid
    assert grid_overrides(["policy_kwargs.net_arch=[64, 64]"]) == (
        {"policy_kwargs": {"net_arch": [64, 64]}},
    )


def test_expand_is_the_full_product_with_stable_ids(tmp_path: Path) -> None:
    spec = spec_from_flags(
        ["LTIGain-v0", "obsgym/LTIEstimate-v0"],
        ["ppo", "sac"],
        ["0-2"],
        ["gamma=0.5|0.9"],
        runs_dir=str(tmp_path),
        name="x",
    )
    trials = expand(spec)
    assert len(trials) == 2 * 2 * 2 * 3
    assert len({t.trial_id for t in trials}) == len(trials)
    assert spec.env_ids == ("obsgym/LTIGain-v0", "obsgym/LTIEstimate-v0")
    assert Path(spec.runs_dir).is_absolute()
    t = trials[0]
    assert t.trial_id == f"obsgym_LTIGain-v0.ppo.{config_id({'gamma': 0.5})}.s0"
    # the spec survives its JSON record (what --resume reads)
    again = SweepSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    assert [x.trial_id for x in expand(again)] == [x.trial_id for x in trials]


def test_trial_command_is_the_obsgym_train_run(tmp_path: Path) -> None:
    """The recorded command parses back (``obsgym train``) to the trial's own config."""
    from train.runs.config import resolve_run_config

    spec = spec_from_flags(
        ["LTIGain-v0"],
        ["ppo"],
        ["3"],
        ["policy_kwargs.net_arch=[32, 32]", "gamma=0.9"],
        timesteps=4096,
        env_kwargs={"history": 2},
        runs_dir=str(tmp_path),
        name="x",
    )
    (trial,) = expand(spec)
    args = build_parser().parse_args(trial.train_argv())
    from_cli = resolve_run_config(
        args.algo,
        args.env,
        timesteps=args.timesteps,
        seed=args.seed,
        hyperparams=parse_assignments(args.hyperparams),
        env_kwargs=parse_assignments(args.env_kwargs),
        threads=args.threads,
    )
    from_trial = resolve_run_config(
        trial.algo,
        trial.env_id,
        timesteps=trial.timesteps,
        seed=trial.seed,
        hyperparams=trial.hyperparams,
        env_kwargs=trial.env_kwargs,
        threads=trial.threads,
    )
    assert from_cli == from_trial
    assert args.runs_dir == str(tmp_path)
    assert from_trial.hyperparams["policy_kwargs"]["net_arch"] == [32, 32]
    assert trial.command().startswith("obsgym train --algo ppo --env obsgym/LTIGain-v0")


def test_search_trials_are_named_by_their_sampled_set(tmp_path: Path) -> None:
    spec = spec_from_flags(
        ["LTIGain-v0"], ["ppo"], ["0"], runs_dir=str(tmp_path), search="optuna", trials=3
    )
    (base,) = expand(spec)
    from dataclasses import asdict

    a = trial_of({"trial": asdict(base), "sampled": {"gamma": 0.9}})
    b = trial_of({"trial": asdict(base), "sampled": {"gamma": 0.5}})
    assert a.hyperparams == {"gamma": 0.9}
    assert a.trial_id != b.trial_id != base.trial_id


# ---------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env", "LTIGian-v0", "--algo", "ppo"], r"unknown env id 'LTIGian-v0'; closest"),
        (["--env", "LTIGain-v0", "--algo", "ppx"], r"algo must be one of ppo, .*; got 'ppx'"),
        (["--algo", "ppo"], r"the grid is empty: env must name at least one id; got none"),
        (["--env", "LTIGain-v0"], r"the grid is empty: algo must name at least one algorithm"),
        (["--env", "LTIGain-v0", "--algo", "ppo", "--seeds", "4-2"], r"--seeds must be"),
        (
            ["--env", "LTIGain-v0", "--algo", "ppo", "--trials", "3"],
            r"trials needs search \(--search optuna\); got trials=3",
        ),
        (
            ["--env", "LTIGain-v0", "LTIEstimate-v0", "--algo", "ppo", "--search", "optuna"],
            r"search needs exactly one env id and one algorithm; got 2 id\(s\)",
        ),
        (
            ["--env", "LTIGain-v0", "--algo", "ppo", "--max-failures", "-1"],
            r"max_failures must be a non-negative integer; got -1",
        ),
        (
            ["--env", "LTIGain-v0", "--algo", "ppo", "--address", "127.0.0.1:1"],
            r"--address must be a reachable Ray cluster .*got '127.0.0.1:1'",
        ),
        (
            ["--env", "LTIGain-v0", "--algo", "ppo", "--address", "nohostport"],
            r"--address must be HOST:PORT or auto; got 'nohostport'",
        ),
    ],
)
def test_bad_grid_or_address_is_one_line_before_any_trial(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _sweep(capsys, *argv, "--runs-dir", str(tmp_path))
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert err.startswith("obsgym sweep: error: ")
    assert __import__("re").search(message, err), err
    assert not (tmp_path / "sweeps").exists()  # nothing started, nothing written


def test_sweep_yaml_unknown_keys_and_overrides(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yml"
    bad.write_text("env: LTIGain-v0\nalgo: ppo\nseed: [0, 1]\nlearning_rate: 1e-3\n")
    code, err = _sweep(capsys, str(bad))
    assert code == 2 and len(err.splitlines()) == 1
    assert "has unknown key(s) 'learning_rate', 'seed'; expected keys among env, algo" in err
    empty = tmp_path / "empty.yml"
    empty.write_text("env: []\nalgo: [ppo]\n")
    code, err = _sweep(capsys, str(empty))
    assert code == 2 and "the grid is empty: env must name" in err
    good = tmp_path / "good.yml"
    good.write_text(
        "env: [LTIGain-v0]\nalgo: ppo\nseeds: 0-1\n"
        "hyperparams:\n  - {}\n  - {gamma: 0.9}\ntimesteps: 2048\nname: mine\n"
    )
    spec = spec_from_yaml(good)
    assert len(expand(spec)) == 4 and spec.timesteps == 2048 and spec.name == "mine"
    spec = spec_from_yaml(good, seeds=(5,), timesteps=1024)
    assert spec.seeds == (5,) and spec.timesteps == 1024


def test_resume_of_a_folder_that_is_not_a_sweep(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _sweep(capsys, "--resume", str(tmp_path))
    assert code == 2 and len(err.splitlines()) == 1
    assert "--resume must name a sweep folder (one holding sweep.json" in err
    assert repr(str(tmp_path)) in err
    spec = spec_from_flags(["LTIGain-v0"], ["ppo"], ["0"], runs_dir=str(tmp_path), name="s")
    rec = SweepRecords.create(tmp_path / "s", spec.to_dict())
    code, err = _sweep(capsys, "--resume", str(rec.sweep_dir), "--env", "LTIGain-v0")
    assert code == 2 and "--resume continues a sweep as recorded, so it takes no grid" in err


def test_without_ray_one_line_names_the_extra(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['ray'] = None; sys.modules['ray.tune'] = None\n"
        "from train.cli import main\n"
        f"sys.exit(main(['sweep', '--env', 'LTIGain-v0', '--algo', 'ppo', "
        f"'--runs-dir', {str(tmp_path)!r}]))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.strip() == (
        "obsgym sweep needs the sweep extra: pip install 'obsgym[sweep]' (no module named 'ray')"
    )


def test_sweep_help_lists_every_option() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    text = sub.choices["sweep"].format_help()
    for flag in (
        "--env",
        "--algo",
        "--seeds",
        "--hyperparams",
        "--timesteps",
        "--runs-dir",
        "--address",
        "--max-failures",
        "--resume",
        "--cpus-per-trial",
        "--gpus-per-trial",
        "--threads",
        "--search",
        "--trials",
    ):
        assert flag in text


def test_supervised_algorithms_are_trials_too(tmp_path: Path) -> None:
    spec = spec_from_flags(
        ["LTIEstimate-v0"], ["gru", "kalmannet", "ppo"], ["0-1"], runs_dir=str(tmp_path), name="x"
    )
    trials = expand(spec)
    assert [t.algo for t in trials[::2]] == ["gru", "kalmannet", "ppo"]
    args = build_parser().parse_args(trials[0].train_argv())
    assert (args.algo, args.env, args.seed) == ("gru", "obsgym/LTIEstimate-v0", 0)
    with pytest.raises(ConfigError, match=r"algo must be one of ppo, sac, td3, recurrent-ppo, kal"):
        spec_from_flags(["LTIEstimate-v0"], ["lstm"], ["0"], runs_dir=str(tmp_path))


def test_search_space_uses_the_obsgym_ppo_sampler_when_installed(monkeypatch) -> None:
    """PPO searches go through train.sb3.optuna_space.sample_ppo_params(trial, env_id)."""
    import types

    import optuna

    from train.sweep.search import SearchSpace, sample_ppo_params

    seen: list[str | None] = []

    def fake(trial, env_id=None):
        seen.append(env_id)
        return {"gamma": trial.suggest_float("gamma", 0.0, 0.99)}

    constants = {"trial": {"env_id": "obsgym/LTIGain-v0"}, "sweep_dir": "/x"}
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    monkeypatch.setitem(sys.modules, "train.sb3.optuna_space", None)  # not installed
    ours = SearchSpace("ppo", constants)(study.ask())
    assert set(ours["sampled"]) == set(sample_ppo_params(study.ask())) and not seen
    module = types.ModuleType("train.sb3.optuna_space")
    module.sample_ppo_params = fake  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "train.sb3.optuna_space", module)
    other = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    out = SearchSpace("ppo", constants)(other.ask())
    assert seen == ["obsgym/LTIGain-v0"] and set(out["sampled"]) == {"gamma"}
    assert out["trial"] == constants["trial"] and out["sweep_dir"] == "/x"
    third = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=2))
    sac = SearchSpace("sac", constants)(third.ask())  # other algorithms: train.sweep.search's
    assert "tau" in sac["sampled"] and seen == ["obsgym/LTIGain-v0"]


def test_monitor_records_events_and_draws_the_table(tmp_path: Path) -> None:
    """The driver-side callback on fake Tune trials: records, reasons, live and line modes."""
    import io
    from dataclasses import asdict
    from types import SimpleNamespace

    from train.sweep.engine import SweepMonitor

    spec = spec_from_flags(["LTIGain-v0"], ["ppo"], ["0"], runs_dir=str(tmp_path), name="m")
    (trial,) = expand(spec)
    error_file = tmp_path / "error.txt"
    error_file.write_text(
        "Failure # 1 (occurred at 2026-12-15_17-00-00)\n"
        "ray::ImplicitFunc.train() (pid=1, ip=127.0.0.1)\n  File x, line 1\n"
        "ValueError: gamma must be in [0, 1]; got 2.0\n"
    )
    fake = SimpleNamespace(
        config={"trial": asdict(trial), "sweep_dir": str(tmp_path)},
        trial_id="abc_00000",
        error_file=str(error_file),
    )
    for live in (True, False):
        rec = SweepRecords.create(tmp_path / f"s{live}", spec.to_dict())
        out = io.StringIO()
        mon = SweepMonitor(rec, out=out, live=live)
        mon.start()
        mon.on_trial_start(0, [], fake)
        mon.on_trial_result(0, [], fake, {"mse_db": 1.5, "timesteps": 100, "final": False})
        mon.on_trial_recover(0, [], fake)
        mon.on_trial_start(0, [], fake)
        final = {"mse_db": -0.25, "timesteps": 200, "final": True, "run_dir": "/r",
                 "ci_low_db": -0.5, "ci_high_db": 0.0, "train_time_s": 3.0}  # fmt: skip
        mon.on_trial_result(0, [], fake, final)
        mon.on_trial_complete(0, [], fake)
        mon.stop()
        t = json.loads((rec.sweep_dir / "trials.json").read_text())[trial.trial_id]
        assert t["state"] == "done" and t["attempts"] == 2 and t["mse_db"] == -0.25
        assert t["failures"][0]["reason"] == "ValueError: gamma must be in [0, 1]; got 2.0"
        text = out.getvalue()
        assert trial.trial_id in text and "-0.250" in text and "done" in text
    assert "failed (ValueError: gamma must be in [0, 1]; got 2.0); retrying" in text
