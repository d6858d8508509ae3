"""Run folders: no pickle is ever loaded, bad runs are skipped, saves are atomic, interrupts keep
the work and resume, run folders are created atomically."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from train import cli
from train.errors import RunFolderError
from train.evaluation.evaluate import evaluate_run, load_run, scan_runs
from train.evaluation.report import run_report
from train.io import atomic_write, write_json
from train.names import MSE_CALLBACK
from train.runs.config import resolve_run_config, validate_config
from train.runs.lifecycle import new_run_dir
from train.sb3 import checkpoint
from train.sb3.train import make_training_env, train_run

ROOT = Path(__file__).resolve().parents[2]

TINY = {
    "n_envs": 2,
    "n_steps": 32,
    "batch_size": 32,
    "n_epochs": 1,
    "normalize": {"norm_obs": True, "norm_reward": False},
}


def _callback(eval_freq: int, n_eval_episodes: int = 2) -> str:
    """The ``--hyperparams`` item of the MSE callback's settings."""
    settings = f"eval_freq: {eval_freq}, n_eval_episodes: {n_eval_episodes}"
    return f"callback={{{MSE_CALLBACK}: {{{settings}}}}}"


def _train(root: Path, algo: str = "ppo", env_id: str = "obsgym/LTIGain-v0", **hp):
    mse = {MSE_CALLBACK: {"eval_freq": hp.pop("eval_freq", 64), "n_eval_episodes": 2}}
    config = resolve_run_config(
        algo,
        env_id,
        timesteps=hp.pop("timesteps", 128),
        seed=1,
        hyperparams={**(TINY if algo == "ppo" else {}), "callback": [mse], **hp},
        env_kwargs={"history": 2},
    )
    return train_run(config, root, progress=False)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return _train(tmp_path_factory.mktemp("runs"))


@pytest.fixture
def run_copy(tiny_run, tmp_path):
    """A copy of the tiny run under ``tmp_path/runs`` (so tests can corrupt it)."""
    dst = tmp_path / "runs" / "obsgym_LTIGain-v0" / tiny_run.run_dir.name
    shutil.copytree(tiny_run.run_dir, dst)
    return dst


# ----------------------------------------------------------------------------- item 1
class Payload:
    """Unpickling this creates the folder ``marker`` (any code could run instead)."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def _payload_bytes(marker: Path) -> bytes:
    data = pickle.dumps(Payload(marker))
    pickle.loads(data)  # the payload is live: plain unpickling runs it
    assert marker.is_dir()
    marker.rmdir()
    return data


def test_a_run_folder_holds_tensors_and_arrays_only(tiny_run):
    run_dir = tiny_run.run_dir
    names = {p.name for p in run_dir.iterdir()}
    assert {"model.pt", "best_model.pt", "vecnormalize.npz", "config.yml", "result.json"} <= names
    assert not [n for n in names if n.endswith((".zip", ".pkl", ".tmp"))]
    state = torch.load(run_dir / "model.pt", weights_only=True)  # refuses any pickled object
    assert state["format"] == checkpoint.FORMAT and state["num_timesteps"] == 128
    with np.load(run_dir / "vecnormalize.npz", allow_pickle=False) as data:
        assert data["obs_mean"].shape == tiny_run.model.observation_space.shape


def test_the_rebuilt_model_acts_exactly_like_the_trained_one(tiny_run):
    run = load_run(tiny_run.run_dir)
    model = run.load_model()
    obs = np.random.default_rng(0).normal(size=(5, *model.observation_space.shape))
    a, _ = model.predict(obs.astype(np.float32), deterministic=True)
    b, _ = tiny_run.model.predict(obs.astype(np.float32), deterministic=True)
    np.testing.assert_array_equal(a, b)
    assert model.num_timesteps == tiny_run.model.num_timesteps
    for key, value in tiny_run.model.policy.state_dict().items():
        torch.testing.assert_close(model.policy.state_dict()[key], value, rtol=0, atol=0)


@pytest.mark.parametrize(
    "files",
    [
        {"model.pt": "torch"},  # a torch file whose pickle holds the payload
        {"model.pt": "pickle"},  # a bare pickle named like the model
        {"vecnormalize.npz": "object-array"},
        {"model.pt": None, "model.zip": "pickle", "vecnormalize.pkl": "pickle"},  # legacy
    ],
    ids=["torch-file", "bare-pickle", "npz-object-array", "legacy-zip-and-pkl"],
)
def test_a_malicious_run_folder_never_runs_code(run_copy, tmp_path, capsys, files):
    marker = tmp_path / "pwned"
    data = _payload_bytes(marker)
    for name, kind in files.items():
        target = run_copy / name
        if kind is None:
            target.unlink()
        elif kind == "torch":
            torch.save({"format": checkpoint.FORMAT, "params": Payload(marker)}, target)
        elif kind == "pickle":
            target.write_bytes(data)
        else:
            with open(target, "wb") as fh:
                np.save(fh, np.array([Payload(marker)], dtype=object), allow_pickle=True)
    if "model.zip" in files:
        (run_copy / "vecnormalize.npz").unlink()

    assert cli.main(["evaluate", "--model", str(run_copy), "--episodes", "2"]) in (1, 2)
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert str(run_copy) in err
    out = tmp_path / "report"
    argv = ["report", "--runs-dir", str(tmp_path / "runs"), "--episodes", "2"]
    code = cli.main([*argv, "--out", str(out), "--no-progress"])
    assert code == 1  # its only run was skipped; the baselines were still reported
    err = capsys.readouterr().err
    assert f"skipped run {run_copy}" in err
    assert "## Skipped runs" in (out / "report.md").read_text()
    assert not marker.exists(), "code from the run folder was executed"


def test_trust_pickle_reads_a_legacy_run_with_a_warning(tiny_run, run_copy):
    model = load_run(run_copy).load_model()
    model.save(run_copy / "model.zip")  # SB3's own format (cloudpickled data)
    venv, normalizer = make_training_env(tiny_run.config)
    checkpoint.load_normalizer_stats(normalizer, run_copy / "vecnormalize.npz")
    normalizer.save(str(run_copy / "vecnormalize.pkl"))
    venv.close()
    for name in ("model.pt", "vecnormalize.npz"):
        (run_copy / name).unlink()
    with pytest.raises(RunFolderError, match=r"pickle-based .*--trust-pickle"):
        load_run(run_copy)
    run = load_run(run_copy, trust_pickle=True)
    with pytest.warns(UserWarning, match=r"\(--trust-pickle\)") as record:
        legacy = evaluate_run(run, 3)
    unpickled = sorted(Path(str(w.message).split()[1]).name for w in record)
    assert unpickled == ["model.zip", "vecnormalize.pkl"]
    safe = evaluate_run(load_run(tiny_run.run_dir), 3)
    np.testing.assert_allclose(legacy.x_hat, safe.x_hat, rtol=1e-6, atol=1e-6)


def test_a_corrupted_weights_file_names_the_file(run_copy):
    data = (run_copy / "model.pt").read_bytes()
    (run_copy / "model.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(RunFolderError, match=r"model\.pt is not a readable weights-only"):
        load_run(run_copy).load_model()


def test_a_model_file_of_another_algorithm_is_refused(run_copy):
    data = yaml.safe_load((run_copy / "config.yml").read_text())
    config = validate_config({**data, "algo": "td3", "hyperparams": {"policy": "MlpPolicy"}})
    with pytest.raises(RunFolderError, match=r"must be a TD3 .*got a 'PPO'"):
        checkpoint.load_model(run_copy / "model.pt", config)


# ----------------------------------------------------------------------------- item 2
def test_report_skips_bad_runs_and_keeps_the_good_one(tiny_run, run_copy, tmp_path, capsys):
    runs = run_copy.parent
    truncated, garbled = runs / "ppo_truncated", runs / "ppo_garbled"
    shutil.copytree(run_copy, truncated)
    shutil.copytree(run_copy, garbled)
    data = (truncated / "model.pt").read_bytes()
    (truncated / "model.pt").write_bytes(data[:100])
    (garbled / "config.yml").write_bytes(b"algo: [unclosed\n\xff")
    out = tmp_path / "report"
    path = run_report(
        runs_dir=tmp_path / "runs", out_dir=out, n_episodes=2, progress=False, env_ids=None
    )
    err = capsys.readouterr().err.splitlines()
    warnings = [line for line in err if "skipped run" in line]
    assert len(warnings) == 2
    assert any(str(truncated) in w and "model.pt" in w for w in warnings)
    assert any(str(garbled) in w and "config.yml" in w for w in warnings)
    text = path.read_text()
    assert "## Skipped runs" in text and str(truncated) in text and str(garbled) in text
    assert load_run(run_copy).label in text  # the good run is reported
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert len(meta["skipped_runs"]) == 2


def test_report_exits_non_zero_only_if_every_run_was_skipped(run_copy, tmp_path):
    (run_copy / "model.pt").write_bytes(b"not a model")
    with pytest.raises(RunFolderError, match="every run was skipped"):
        run_report(runs_dir=tmp_path / "runs", out_dir=tmp_path / "r", n_episodes=2, progress=False)
    assert "## Skipped runs" in (tmp_path / "r" / "report.md").read_text()


# ---------------------------------------------------------------------------- item 10
def test_report_without_runs_says_so(tmp_path, capsys):
    path = run_report(
        env_ids=["LTIEstimate-v0"],
        runs_dir=tmp_path / "none",
        out_dir=tmp_path / "r",
        n_episodes=2,
        progress=False,
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"obsgym report: no trained runs found under {tmp_path / 'none'}; "
        "the report covers the baselines only"
    ]
    assert "**No trained runs were found**" in path.read_text()


# ---------------------------------------------------------------------------- item 11
def test_a_table_without_an_agent_says_why(tiny_run, tmp_path):
    path = run_report(
        env_ids=["LTIGain-v0", "LTIEstimate-v0"],
        models=[str(tiny_run.run_dir)],
        out_dir=tmp_path / "r",
        n_episodes=2,
        progress=False,
    )
    text = path.read_text()
    estimate = text.split("## obsgym/LTIEstimate-v0", 1)[1]
    assert estimate.lstrip().split("\n\n")[1].startswith("No agent in this table")
    assert "baselines of `obsgym/LTIGain-v0` are scored on this id's episodes" in estimate
    assert "No agent in this table" not in text.split("## obsgym/LTIEstimate-v0", 1)[0]


# ----------------------------------------------------------------------------- item 9
def test_episode_plot_has_one_panel_per_estimator(tiny_run, tmp_path, monkeypatch):
    import matplotlib.figure

    titles: dict[str, list[str]] = {}
    original = matplotlib.figure.Figure.savefig

    def record(fig, fname, *args, **kwargs):
        target = Path(fname).name.removeprefix(".").rsplit(".", 2)[0]  # atomic_write's temp file
        titles[target] = [ax.get_title(loc="left") for ax in fig.axes]
        return original(fig, fname, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    run_report(
        env_ids=["LTIGain-v0"],
        models=[str(tiny_run.run_dir)],
        out_dir=tmp_path / "r",
        n_episodes=2,
        progress=False,
    )
    panels = titles["obsgym_LTIGain-v0_episode.png"]
    # One panel each, in the table's order: the agent, then kalman, then the best other baseline.
    assert len(panels) == 3
    assert panels[0].startswith(f"{load_run(tiny_run.run_dir).label} (agent)")
    assert panels[1].startswith("kalman (baseline)")
    assert "(baseline)" in panels[2]
    assert all("dB vs mse_ref" in t for t in panels)


# ----------------------------------------------------------------------------- item 3
def test_atomic_write_keeps_the_old_file_when_a_save_is_cut_short(tmp_path):
    target = tmp_path / "result.json"
    write_json(target, {"a": 1})
    with pytest.raises(KeyboardInterrupt), atomic_write(target) as tmp:
        tmp.write_text('{"a": ')  # half written, then killed
        raise KeyboardInterrupt
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_a_model_save_cut_short_leaves_the_best_model_intact(tiny_run, run_copy, monkeypatch):
    best = run_copy / "best_model.pt"
    before = best.read_bytes()

    def dying_save(obj, f, *args, **kwargs):
        f.write(b"PK\x03\x04 half a zip")  # a file object (torch.save's writes keep their errno)
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        checkpoint.save_model(tiny_run.model, best)
    assert best.read_bytes() == before
    assert not list(run_copy.glob("*.tmp"))
    monkeypatch.undo()
    load_run(run_copy, "best").load_model()


def test_the_config_has_no_yaml_anchors(tiny_run):
    text = (tiny_run.run_dir / "config.yml").read_text()
    assert "&id" not in text and "*id" not in text
    config = yaml.safe_load(text)
    assert config["env_kwargs"] == config["hyperparams"]["env_kwargs"] == {"history": 2}


# ----------------------------------------------------------------------------- item 5
def test_new_run_dir_is_unique_under_simultaneous_starts(tmp_path, monkeypatch):
    monkeypatch.setattr(time, "strftime", lambda fmt: "20260101-000000")  # force collisions
    barrier = threading.Barrier(40)

    def start(_: int) -> Path:
        barrier.wait()
        return new_run_dir(tmp_path, "obsgym/LTIGain-v0", "ppo", 0)

    with ThreadPoolExecutor(40) as pool:
        paths = list(pool.map(start, range(40)))
    assert len(set(paths)) == 40 and all(p.is_dir() for p in paths)


def _start_in_process(root: str) -> str:
    time.strftime = lambda fmt: "20260101-000000"  # type: ignore[assignment]
    return str(new_run_dir(Path(root), "obsgym/LTIGain-v0", "ppo", 0))


def test_new_run_dir_is_unique_across_processes(tmp_path):
    import multiprocessing

    with ProcessPoolExecutor(8, mp_context=multiprocessing.get_context("fork")) as pool:
        paths = list(pool.map(_start_in_process, [str(tmp_path)] * 40))
    assert len(set(paths)) == 40


# ----------------------------------------------------------------------------- item 7
def test_eval_freq_zero_means_no_periodic_evaluation(tmp_path):
    run = _train(tmp_path, timesteps=256, eval_freq=0)
    history = json.loads((run.run_dir / "eval_history.json").read_text())
    assert [h["timesteps"] for h in history] == [256]  # the final evaluation only


# ----------------------------------------------------------------------------- item 4
def _cli_proc(*args: str, **kwargs) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "train.cli", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_saves_the_run_at_the_current_step(tmp_path, sig):
    proc = _cli_proc(
        "train",
        "--timesteps",
        "1e7",
        "--runs-dir",
        str(tmp_path),
        "--no-progress",
        "--hyperparams",
        "n_envs=2",
        "n_steps=32",
        "batch_size=32",
        "n_epochs=1",
        _callback(64),
    )

    def evaluations() -> int:  # two evaluations: at least one PPO update is done
        try:
            return len(json.loads(next(tmp_path.rglob("eval_history.json")).read_text()))
        except (StopIteration, ValueError):
            return 0

    deadline = time.monotonic() + 120
    while evaluations() < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    (run_dir,) = (p.parent for p in tmp_path.rglob("config.yml"))
    assert f"--resume {run_dir}" in err
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "interrupted" and 0 < result["timesteps"] < 10**7
    assert result["n_timesteps"] == 10**7
    model = load_run(run_dir).load_model()
    assert model.num_timesteps == result["timesteps"]


_SELF_SIGNAL = """
import os, signal, sys
from train.sb3.callbacks import MSEEvalCallback
from train.cli import main
at, sig = int(sys.argv[1]), getattr(signal, sys.argv[2])
step = MSEEvalCallback._on_step
def on_step(self):
    if self.num_timesteps >= at and not getattr(self, "sent", False):
        self.sent = True
        os.kill(os.getpid(), sig)
    return step(self)
MSEEvalCallback._on_step = on_step
sys.exit(main(sys.argv[3:]))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("algo", "env_id", "extra", "sig"),
    [
        (
            "ppo",
            "obsgym/LTIGain-v0",
            ["n_envs=2", "n_steps=32", "batch_size=32", "n_epochs=1", _callback(64)],
            "SIGINT",
        ),
        (
            "sac",
            "obsgym/LTIEstimate-v0",
            ["learning_starts=50", "batch_size=32", _callback(100), "normalize=true"],
            "SIGTERM",
        ),
    ],
)
def test_resume_continues_an_interrupted_run_to_the_uninterrupted_weights(
    tmp_path, algo, env_id, extra, sig
):
    budget = 300
    argv = ["train", "--algo", algo, "--env", env_id, "--timesteps", str(budget)]
    argv += ["--no-progress", "--hyperparams", *extra]
    proc = subprocess.run(
        [sys.executable, "-c", _SELF_SIGNAL, "150", sig, *argv, "--runs-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 130, proc.stderr[-2000:]
    (run_dir,) = (p.parent for p in tmp_path.rglob("config.yml"))
    first = json.loads((run_dir / "result.json").read_text())
    # stopped at the first boundary after the signal: a rollout's start (PPO: 64 steps)
    assert first["status"] == "interrupted" and 150 <= first["timesteps"] < budget
    assert algo == "sac" or first["timesteps"] % 64 == 0
    state = torch.load(run_dir / "train_state.pt", weights_only=True)
    if algo == "sac":
        assert state["replay"]["pos"] == first["timesteps"]
    proc = _cli_proc("train", "--resume", str(run_dir), "--no-progress")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-2000:]
    assert f"resuming the run in {run_dir}" in out
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "complete" and result["resumes"] == 1
    assert result["train_time_s"] >= first["train_time_s"]
    assert not (run_dir / "train_state.pt").exists()
    assert cli.main(["train", "--resume", str(run_dir)]) == 2  # complete: nothing to resume

    assert cli.main([*argv, "--runs-dir", str(tmp_path / "whole")]) == 0
    (whole,) = (p.parent for p in (tmp_path / "whole").rglob("config.yml"))
    expected = json.loads((whole / "result.json").read_text())
    assert result["timesteps"] == expected["timesteps"]  # counted on from the saved step
    final, same = result["final_validation"], expected["final_validation"]
    assert {k: final[k] for k in final if k != "wall_time_s"} == {
        k: same[k] for k in same if k != "wall_time_s"
    }

    def curve(run: Path) -> list[tuple[int, float]]:
        rows = json.loads((run / "eval_history.json").read_text())
        return [(row["timesteps"], row["mse_db"]) for row in rows]

    assert curve(run_dir) == curve(whole)
    a = load_run(run_dir).load_model().policy.state_dict()
    b = load_run(whole).load_model().policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_report_checkpoint_best_finds_runs_without_a_final_model(run_copy, tmp_path):
    (run_copy / "model.pt").unlink()
    runs, skipped = scan_runs(tmp_path / "runs")
    assert not runs and "use --checkpoint best" in skipped[0].reason
    runs, skipped = scan_runs(tmp_path / "runs", checkpoint="best")
    assert [r.path for r in runs] == [run_copy] and not skipped
    assert runs[0].model_path.name == "best_model.pt"
    assert runs[0].normalizer_path is not None
    assert runs[0].normalizer_path.name == "best_vecnormalize.npz"


def test_resume_refuses_what_is_not_an_interrupted_run(tiny_run, tmp_path, capsys):
    assert cli.main(["train", "--resume", str(tiny_run.run_dir)]) == 2
    assert "must name an interrupted run" in capsys.readouterr().err
    assert cli.main(["train", "--resume", str(tmp_path)]) == 2
    assert "has no config.yml" in capsys.readouterr().err
    argv = ["train", "--resume", str(tiny_run.run_dir), "--timesteps", "10"]
    assert cli.main(argv) == 2
    assert "--timesteps cannot be combined" in capsys.readouterr().err


def test_replay_buffer_round_trip(tmp_path):
    run = _train(
        tmp_path, "td3", "obsgym/LTIEstimate-v0", timesteps=120, learning_starts=60, eval_freq=0
    )
    model = run.model
    torch.save(checkpoint.replay_state(model), tmp_path / "rb.pt")
    venv, _ = make_training_env(run.config)
    other = checkpoint.load_model(run.run_dir / "model.pt", run.config, env=venv)
    venv.close()
    saved = torch.load(tmp_path / "rb.pt", weights_only=True)
    checkpoint.load_replay_state(other, saved, tmp_path / "rb.pt")
    a, b = model.replay_buffer, other.replay_buffer
    assert b.pos == a.pos == 120 and not b.full
    for name in ("observations", "next_observations", "actions", "rewards", "dones"):
        np.testing.assert_array_equal(getattr(b, name)[:120], getattr(a, name)[:120])
