"""Run folders read back: names resolve from an allowlist only, and every folder outside the
schema is refused in one line (``evaluate``) or skipped with one line (``report``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from train import cli
from train.errors import ConfigError, RunFolderError
from train.evaluation.evaluate import evaluate_run
from train.evaluation.runs import load_run, scan_runs
from train.names import ALLOWED_NAMES, MSE_CALLBACK, import_class
from train.runs.config import RunConfig, read_run_config, resolve_run_config
from train.sb3.rollout import summarize
from train.sb3.train import train_run
from train.supervised.train import train_run as train_supervised

MSE = {MSE_CALLBACK: {"eval_freq": 64, "n_eval_episodes": 2}}
TINY = {
    "n_envs": 2,
    "n_steps": 32,
    "batch_size": 32,
    "n_epochs": 1,
    "callback": [MSE],
    "normalize": {"norm_obs": True, "norm_reward": False},
}
GRU_TINY = {
    "n_train_episodes": 8,
    "batch_size": 4,
    "eval_freq": 800,
    "n_eval_episodes": 4,
    "hidden_size": 4,
}


@pytest.fixture(scope="module")
def good_run(tmp_path_factory) -> Path:
    config = resolve_run_config(
        "ppo",
        "LTIGain-v0",
        timesteps=64,
        seed=1,
        hyperparams=TINY,
        env_kwargs={"history": 2},
    )
    return train_run(config, tmp_path_factory.mktemp("ppo"), progress=False).run_dir


@pytest.fixture(scope="module")
def gru_run(tmp_path_factory) -> Path:
    config = resolve_run_config(
        "gru",
        "LTIEstimate-v0",
        timesteps=1600,
        hyperparams=GRU_TINY,
        env_kwargs={"horizon": 100},
        device="cpu",
    )
    return train_supervised(config, tmp_path_factory.mktemp("gru"), progress=False).run_dir


def _copy(run: Path, root: Path, name: str) -> Path:
    dst = root / name
    shutil.copytree(run, dst)
    return dst


def _edit_config(run: Path, change) -> None:
    path = run / "config.yml"
    config = yaml.safe_load(path.read_text())
    change(config)
    path.write_text(yaml.safe_dump(config, sort_keys=False))


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# ------------------------------------------------------------------------ security
PIPEPAGER = [{"pydoc.pipepager": {"cmd": "touch MARKER"}}]


def test_a_name_outside_the_allowlist_is_refused_before_any_import(monkeypatch):
    imported = []
    monkeypatch.setattr("importlib.import_module", lambda name: imported.append(name))
    with pytest.raises(
        ConfigError, match=r"vec_env_wrapper .*--trust-code.*'pydoc.pipepager'"
    ):
        import_class("pydoc.pipepager", "vec_env_wrapper")
    assert imported == []
    assert import_class.__module__ == "train.names"
    assert "gymnasium.wrappers.TimeLimit" in ALLOWED_NAMES
    # No wrapper that writes files or takes a callable.
    for name in ("RecordVideo", "TransformObservation", "VecMonitor", "VecVideoRecorder"):
        assert not [n for n in ALLOWED_NAMES if n.endswith(f".{name}")]


def test_every_allowed_name_imports():
    for name in sorted(ALLOWED_NAMES):
        assert isinstance(import_class(name, "env_wrapper"), type), name


@pytest.mark.parametrize("command", ["evaluate", "report"])
def test_a_wrapper_named_in_config_yml_never_runs(good_run, tmp_path, monkeypatch, capsys, command):
    monkeypatch.chdir(tmp_path)
    runs = tmp_path / "runs"
    bad = _copy(good_run, runs, "ppo_payload")
    _edit_config(bad, lambda c: c["hyperparams"].update(vec_env_wrapper=PIPEPAGER))
    if command == "evaluate":
        code = cli.main(["evaluate", "--model", str(bad), "--episodes", "2"])
        assert code == 1
        line = _one_line(capsys)
    else:
        _copy(good_run, runs, "ppo_good")
        out = tmp_path / "report"
        argv = ["report", "--runs-dir", str(runs), "--episodes", "2", "--no-progress"]
        assert cli.main([*argv, "--out", str(out), "--env", "LTIGain-v0"]) == 0
        err = capsys.readouterr().err
        (line,) = [x for x in err.splitlines() if "ppo_payload" in x]
        assert "ppo_good" in (out / "report.md").read_text()
    assert "vec_env_wrapper" in line and "pydoc.pipepager" in line and str(bad) in line
    assert not (tmp_path / "MARKER").exists()


def test_resume_never_builds_a_callback_named_in_config_yml(
    good_run, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    bad = _copy(good_run, tmp_path, "ppo_resume")
    popen = {"subprocess.Popen": {"args": "touch MARKER", "shell": True}}
    _edit_config(bad, lambda c: c["hyperparams"].update(callback=[MSE, popen]))
    result = json.loads((bad / "result.json").read_text())
    (bad / "result.json").write_text(json.dumps({**result, "status": "interrupted"}))
    assert cli.main(["train", "--resume", str(bad), "--no-progress"]) != 0
    line = _one_line(capsys)
    assert "callback" in line and "subprocess.Popen" in line
    assert not (tmp_path / "MARKER").exists()


def test_a_zoo_run_folder_never_imports_its_wrappers(good_run, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "logs" / "ppo" / "obsgym-LTIGain-v0_1"
    (run / "obsgym-LTIGain-v0").mkdir(parents=True)
    hp = {"policy": "MlpPolicy", "n_timesteps": 64, "vec_env_wrapper": PIPEPAGER}
    (run / "obsgym-LTIGain-v0" / "config.yml").write_text(yaml.safe_dump(hp))
    (run / "obsgym-LTIGain-v0.zip").write_bytes(b"")
    assert cli.main(["evaluate", "--model", str(run), "--episodes", "2"]) == 1
    line = _one_line(capsys)
    assert "vec_env_wrapper" in line and "pydoc.pipepager" in line
    out = tmp_path / "report"
    _copy(good_run, tmp_path / "logs", "ppo_good")
    argv = ["report", "--runs-dir", str(tmp_path / "logs"), "--episodes", "2", "--no-progress"]
    assert cli.main([*argv, "--out", str(out), "--env", "LTIGain-v0"]) == 0
    assert "pydoc.pipepager" in capsys.readouterr().err
    assert not (tmp_path / "MARKER").exists()


def test_trust_code_admits_a_name_the_user_vouches_for(good_run, tmp_path):
    # A class of the test suite itself: importable, and in no allowlist.
    name = f"{__name__}.CountingWrapper"
    run = _copy(good_run, tmp_path, "ppo_trusted")
    _edit_config(run, lambda c: c["hyperparams"].update(vec_env_wrapper=[name]))
    with pytest.raises(RunFolderError, match="CountingWrapper"):
        load_run(run)
    trusted = load_run(run, trust=True)
    trusted.check()
    assert summarize(evaluate_run(trusted, 2))["n_episodes"] == 2


class CountingWrapper:
    """A VecEnvWrapper-like pass-through for the trust test (never imported without trust)."""

    def __new__(cls, venv):
        return venv


def test_a_hyperparameter_file_naming_other_code_needs_trust(tmp_path):
    file = tmp_path / "ppo.yml"
    file.write_text(
        yaml.safe_dump({"default": {"n_timesteps": 64, "callback": ["subprocess.Popen"]}})
    )
    with pytest.raises(ConfigError, match=r"callback .*'subprocess.Popen'"):
        resolve_run_config("ppo", "LTIGain-v0", hyperparams_file=file)
    resolve_run_config("ppo", "LTIGain-v0", hyperparams_file=file, trust=True)


# -------------------------------------------------------------------------- faults
def _set(key, value):
    def change(config):
        node = config
        *parents, last = key.split(".")
        for part in parents:
            node = node[part]
        if value is _DELETE:
            del node[last]
        else:
            node[last] = value

    return change


_DELETE = object()
BILLION_LAUGHS = (
    "a: &a [x, x, x, x, x, x, x, x, x, x]\n"
    + "".join(
        f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 10)}]\n" for i in range(9)
    )
    + "algo: ppo\n"
)

CONFIG_FAULTS = {
    "unknown-env": _set("env_id", "obsgym/NoSuchId-v0"),
    "malformed-env": _set("env_id", "obsgym/LTIGain-v0 x"),
    "integer-env": _set("env_id", 3),
    "path-env": _set("env_id", "../../x"),
    "string-seed": _set("seed", "abc"),
    "list-env-kwargs": _set("env_kwargs", [1, 2]),
    "env-kwargs-of-other-spaces": _set("env_kwargs", {"history": 3}),
    "env-kwarg-value": _set("env_kwargs", {"history": "abc"}),
    "unknown-policy": _set("hyperparams.policy", "CnnPolicy"),
    "integer-policy": _set("hyperparams.policy", 3),
    "string-policy-kwargs": _set("hyperparams.policy_kwargs", "dict(net_arch=[64])"),
    "huge-net-arch": _set("hyperparams.policy_kwargs", {"net_arch": [10**9]}),
    "negative-net-arch": _set("hyperparams.policy_kwargs", {"net_arch": [-4]}),
    "bogus-normalize": _set("hyperparams.normalize", {"bogus": 1}),
    "legacy-key": _set("hyperparams.obs_transform", "innovation_log"),
}


def _weights(run: Path, change) -> None:
    state = torch.load(run / "model.pt", weights_only=True)
    change(state)
    torch.save(state, run / "model.pt")


def _nan_weights(state):
    params = state["params"]["policy"]
    key = next(iter(params))
    params[key] = torch.full_like(params[key], float("nan"))


def _bogus_dtype(state):
    state["observation_space"]["dtype"] = "bogus"


WEIGHT_FAULTS = {
    "params-not-a-dict": lambda s: s.update(params=[1, 2]),
    "bogus-dtype": _bogus_dtype,
    "string-num-timesteps": lambda s: s.update(num_timesteps="64"),
    "nan-weights": _nan_weights,
}

FILE_FAULTS = {
    "result-list": ("result.json", "[1, 2]"),
    "result-not-json": ("result.json", "{not json"),
    "result-no-timesteps": ("result.json", '{"status": "complete"}'),
    "history-dict": ("eval_history.json", '{"timesteps": 1}'),
    "history-not-json": ("eval_history.json", "[{"),
    "history-no-timesteps": ("eval_history.json", '[{"mse_db": 1.0}]'),
    "history-list-of-lists": ("eval_history.json", "[[1, 2]]"),
    "result-5000-digits": ("result.json", '{"timesteps": ' + "9" * 5000 + "}"),
    "history-deep": ("eval_history.json", "[" * 100_000 + "]" * 100_000),
    "config-anchor-bomb": ("config.yml", BILLION_LAUGHS),
}


def _normalizer(run: Path, **change) -> None:
    with np.load(run / "vecnormalize.npz") as data:
        arrays = dict(data)
    for key, value in change.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value(arrays) if callable(value) else value
    np.savez(run / "vecnormalize.npz", **arrays)


NORMALIZER_FAULTS = {
    "nan-normalizer": {"obs_mean": lambda a: np.full_like(a["obs_mean"], np.nan)},
    "clip-obs-2d": {"clip_obs": np.ones((2, 2))},
    "clip-obs-negative": {"clip_obs": np.float64(-1.0)},
    "clip-reward-inf": {"clip_reward": np.float64(np.inf)},
    "zero-epsilon": {"epsilon": np.float64(0.0), "obs_var": lambda a: np.zeros_like(a["obs_var"])},
    "gamma-2": {"gamma": np.float64(2.0)},
    "no-clip-obs": {"clip_obs": None},
}


def _plant_sb3(good_run: Path, root: Path) -> dict[str, Path]:
    planted = {}
    for name, change in CONFIG_FAULTS.items():
        planted[name] = _copy(good_run, root, f"bad_{name}")
        _edit_config(planted[name], change)
    for name, change in WEIGHT_FAULTS.items():
        planted[name] = _copy(good_run, root, f"bad_{name}")
        _weights(planted[name], change)
    for name, (file, text) in FILE_FAULTS.items():
        planted[name] = _copy(good_run, root, f"bad_{name}")
        (planted[name] / file).write_text(text)
    for name, change in NORMALIZER_FAULTS.items():
        planted[name] = _copy(good_run, root, f"bad_{name}")
        _normalizer(planted[name], **change)
    return planted


GRU_FAULTS = {
    "gru-no-hyperparams": _set("hyperparams", _DELETE),
    "gru-string-hidden-size": _set("hyperparams.hidden_size", "64"),
    "gru-huge-hidden-size": _set("hyperparams.hidden_size", 10**7),
    "gru-unknown-env-kwarg": _set("env_kwargs", {"horizon": 100, "histroy": 2}),
}


def _plant_gru(gru_run: Path, root: Path) -> dict[str, Path]:
    planted = {}
    for name, change in GRU_FAULTS.items():
        planted[name] = _copy(gru_run, root, f"bad_{name}")
        _edit_config(planted[name], change)
    planted["gru-nan-weights"] = _copy(gru_run, root, "bad_gru-nan-weights")
    state = torch.load(gru_run / "model.pt", weights_only=True)
    state = {k: torch.full_like(v, float("nan")) for k, v in state.items()}
    torch.save(state, planted["gru-nan-weights"] / "model.pt")
    return planted


def test_evaluate_refuses_each_bad_run_in_one_line(good_run, gru_run, tmp_path, capsys):
    planted = {**_plant_sb3(good_run, tmp_path), **_plant_gru(gru_run, tmp_path)}
    for name, run in planted.items():
        code = cli.main(["evaluate", "--model", str(run), "--episodes", "2"])
        line = _one_line(capsys)
        assert code == 1, (name, line)
        assert str(run) in line, (name, line)


def test_evaluate_refuses_a_normaliser_setting_outside_its_range(good_run, tmp_path, capsys):
    expected = {
        "clip-obs-2d": "clip_obs must be a positive finite scalar; got an array of shape (2, 2)",
        "clip-obs-negative": "clip_obs must be a positive finite scalar; got -1.0",
        "clip-reward-inf": "clip_reward must be a positive finite scalar; got inf",
        "zero-epsilon": "epsilon must be a positive finite scalar; got 0.0",
        "gamma-2": "gamma must be a scalar in [0, 1]; got 2.0",
        "no-clip-obs": "not VecNormalize statistics (no 'clip_obs')",
    }
    for name, message in expected.items():
        run = _copy(good_run, tmp_path, name)
        _normalizer(run, **NORMALIZER_FAULTS[name])
        assert cli.main(["evaluate", "--model", str(run), "--episodes", "2"]) == 1
        line = _one_line(capsys)
        assert f"{run / 'vecnormalize.npz'}: {message}" in line, (name, line)


def _huge_weights(state):
    for params in state["params"]["policy"].values():
        params.fill_(1e38)


@pytest.mark.parametrize("json_out", [False, True])
def test_evaluate_refuses_a_model_whose_actions_overflow(good_run, tmp_path, capsys, json_out):
    """Weights of 1e38 are finite, the actions they give are not: one line, no file."""
    run = _copy(good_run, tmp_path, "huge")
    _weights(run, _huge_weights)
    out = tmp_path / "eval.json"
    argv = ["evaluate", "--model", str(run), "--episodes", "2"]
    assert cli.main([*argv, *(["--json", str(out)] if json_out else [])]) == 1
    line = _one_line(capsys)
    assert f"{run}: the model's actions must be finite; got" in line, line
    assert not out.exists()


def test_report_skips_a_model_whose_actions_overflow_with_one_line(good_run, tmp_path, capsys):
    runs = tmp_path / "runs"
    _weights(_copy(good_run, runs, "huge"), _huge_weights)
    out = tmp_path / "report"
    argv = ["report", "--runs-dir", str(runs), "--env", "LTIGain-v0", "--episodes", "2"]
    assert cli.main([*argv, "--no-progress", "--out", str(out)]) == 1  # every run skipped
    err = capsys.readouterr().err
    assert "Traceback" not in err
    (line,) = [x for x in err.splitlines() if "must be finite" in x]
    assert f"{runs / 'huge'}: the model's actions must be finite; got" in line, line
    assert "ppo (huge)" not in (out / "report.md").read_text()  # the baselines only


def test_report_skips_each_bad_run_and_reports_the_good_ones(good_run, gru_run, tmp_path, capsys):
    root = tmp_path / "runs"
    planted = {**_plant_sb3(good_run, root), **_plant_gru(gru_run, root)}
    _copy(good_run, root, "good_ppo")
    _copy(gru_run, root, "good_gru")
    runs, skipped = scan_runs(root)
    assert sorted(r.path.name for r in runs) == ["good_gru", "good_ppo"]
    assert sorted(s.path for s in skipped) == sorted(planted.values())
    assert all("\n" not in s.reason for s in skipped)
    out = tmp_path / "report"
    argv = ["report", "--runs-dir", str(root), "--episodes", "2", "--no-progress", "--out"]
    assert cli.main([*argv, str(out)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err
    skipped_lines = [x for x in err.splitlines() if "skipped run" in x]
    assert len(skipped_lines) == len(planted)
    for run in planted.values():
        assert any(str(run) in x for x in skipped_lines), run
    text = (out / "report.md").read_text()
    assert "good_ppo" in text and "good_gru" in text


def _deep(root: Path, depth: int) -> Path:
    """``root/d/d/.../d``, ``depth`` levels, made one level at a time (no recursion)."""
    folder = root
    for _ in range(depth):
        folder = folder / "d"
        folder.mkdir()
    return folder


@pytest.fixture
def deep_root(good_run, tmp_path):
    """A runs folder with a run on top and one 1500 folders down; removed bottom-up after."""
    root = tmp_path / "runs"
    _copy(good_run, root, "top")
    deepest = _deep(root, 1500)
    _copy(good_run, deepest, "bottom")
    yield root, deepest / "bottom"
    shutil.rmtree(deepest / "bottom")
    while deepest != root:  # shutil.rmtree recurses: the levels go one at a time
        deepest.rmdir()
        deepest = deepest.parent


@pytest.mark.parametrize("command", ["scan", "report", "leaderboard"])
def test_a_1500_deep_runs_tree_is_scanned(deep_root, tmp_path, capsys, command):
    """Deeper than Python's recursion limit: the run at its bottom is found, no traceback."""
    root, bottom = deep_root
    link = root / "loop"
    link.symlink_to(root, target_is_directory=True)  # a symlinked folder is not followed
    if command == "scan":
        runs, skipped = scan_runs(root)
        assert sorted(r.path for r in runs) == [bottom, root / "top"] and skipped == []
        return
    out = tmp_path / "out"
    argv = [command, "--runs-dir", str(root), "--env", "LTIGain-v0", "--episodes", "2"]
    assert cli.main([*argv, "--no-progress", "--out", str(out)]) == 0
    assert "Traceback" not in capsys.readouterr().err
    if command == "report":
        assert "ppo (bottom)" in (out / "report.md").read_text()
    else:
        assert str(bottom) in (out / "leaderboard" / "leaderboard.json").read_text()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (_set("env_id", "../../x"), r"env_id must be a registered obsgym id; got '\.\./\.\./x'"),
        (_set("seed", "abc"), r"seed must be an integer >= 0; got 'abc'"),
        (
            _set("hyperparams.normalize", {"bogus": 1}),
            r"normalize keys must be among VecNormalize.s .*'bogus'",
        ),
        (
            _set("hyperparams.policy_kwargs", {"net_arch": [10**9]}),
            r"net_arch widths must be integers in \[1, 4096\]",
        ),
    ],
)
def test_each_fault_names_its_key(good_run, tmp_path, change, match):
    run = _copy(good_run, tmp_path, "bad")
    _edit_config(run, change)
    with pytest.raises(ConfigError, match=match):
        read_run_config(run)


def test_an_anchor_bomb_is_refused_before_it_expands(good_run, tmp_path):
    run = _copy(good_run, tmp_path, "bomb")
    (run / "config.yml").write_text(BILLION_LAUGHS)
    with pytest.raises(ConfigError, match="YAML aliases"):
        read_run_config(run)


def test_the_config_round_trips_and_is_frozen(good_run):
    config = read_run_config(good_run)
    assert isinstance(config, RunConfig)
    assert yaml.safe_load((good_run / "config.yml").read_text()) == config.as_dict()
    assert config.as_dict()["env_id"] == config.env_id == "obsgym/LTIGain-v0"
    with pytest.raises(AttributeError):
        config.seed = 2  # type: ignore[misc]


def test_normalize_with_a_bogus_key_is_one_line(capsys, tmp_path):
    argv = ["train", "--env", "LTIGain-v0", "--timesteps", "64", "--runs-dir", str(tmp_path)]
    assert cli.main([*argv, "--hyperparams", "normalize={bogus: 1}"]) != 0
    assert "normalize keys must be among" in _one_line(capsys)


def test_supervised_and_sb3_runs_share_one_resolver():
    sb3 = resolve_run_config("ppo", "LTIGain-v0")
    gru = resolve_run_config("gru", "LTIEstimate-v0", device="cpu")
    assert type(sb3) is type(gru) is RunConfig
    assert gru.supervised and not sb3.supervised
    assert gru.device == "cpu" and "device" not in sb3.as_dict()
    with pytest.raises(ConfigError, match="env_kwargs of obsgym/LTIEstimate-v0 must be"):
        resolve_run_config("gru", "LTIEstimate-v0", env_kwargs={"histroy": 2}, device="cpu")
