"""What ``obsgym sweep`` checks before Ray starts, and what its records hold.

Every trial's configuration is resolved as its worker resolves it (the
trainer's own checks, every named class through the allowlist); the records
of ``--resume`` are read as untrusted files (shape checked, paths relative to
the sweep folder, names resolved from the allowlist unless ``--trust-code``).
None of these tests starts Ray: each bad input is one line before it.
"""

from __future__ import annotations

import json
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from train.cli import main
from train.errors import ConfigError
from train.sweep.grid import SweepSpec, expand, spec_from_flags
from train.sweep.records import DONE, SweepRecords

ROOT = Path(__file__).resolve().parents[2]
POPEN = "{subprocess.Popen: {args: 'touch MARKER', shell: true}}"


@pytest.fixture(autouse=True)
def _no_admitted_names(monkeypatch: pytest.MonkeyPatch) -> None:
    """A trusted name is admitted for the rest of its process: each test starts without any."""
    monkeypatch.setattr("train.names._ADMITTED", set())


def _sweep(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(["sweep", *argv])
    return code, capsys.readouterr().err.strip()


def _one_line(code: int, err: str) -> None:
    """A CLI error: non-zero status, one line, no traceback."""
    assert code in (1, 2), (code, err)
    assert len(err.splitlines()) == 1, err
    assert err.startswith("obsgym sweep: error: ") and "Traceback" not in err, err


# ------------------------------------------------------- trial settings before Ray
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--hyperparams", "gamma=7"],
            r"trial obsgym_LTIGain-v0\.ppo\.\w+\.s0 \(gamma=7\): gamma must be in \[0, 1\]; got 7",
        ),
        (["--hyperparams", "gamma=0.5|2"], r"\(gamma=2\): gamma must be in \[0, 1\]; got 2"),
        (
            ["--hyperparams", "callback=train.sb3.callbacks.NoSuchCallback"],
            r"callback must name one of obsgym's.*got 'train.sb3.callbacks.NoSuchCallback'",
        ),
        (
            ["--hyperparams", "callback=train.sb3.callbacks.NoSuchCallback", "--trust-code"],
            r"callback 'train.sb3.callbacks.NoSuchCallback' must name an importable class",
        ),
        (
            ["--env-kwargs", "histroy=8"],
            r"env_kwargs of obsgym/LTIGain-v0 must be among .*got 'histroy' \(closest: history",
        ),
        (["--hyperparams", "gamma=0.5|"], r"alternatives must be non-empty .*got 'gamma=0.5\|'"),
        (["--hyperparams", "gamma=|0.5"], r"alternatives must be non-empty"),
        (["--hyperparams", "n_steps=1e9|0"], r"n_steps must be >= 1; got 0"),
        (["--algo", "gru", "--hyperparams", "hidden_size=-3"], r"hidden_size"),
    ],
)
def test_every_trial_is_checked_before_ray_starts(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--env", "LTIGain-v0", "--algo", "ppo", "--timesteps", "2048", *extra]
    if "gru" in extra:
        argv = ["--env", "LTIEstimate-v0", *argv[2:4], *extra[2:]]
        argv[argv.index("ppo")] = "gru"
    code, err = _sweep(capsys, *argv, "--runs-dir", str(tmp_path))
    _one_line(code, err)
    assert re.search(message, err), err
    assert not (tmp_path / "sweeps").exists()


def test_the_grid_checks_are_the_trainers_own(tmp_path: Path) -> None:
    """A value the trainer refuses is refused by the spec, whichever alternative holds it."""
    good = spec_from_flags(
        ["LTIGain-v0"], ["ppo"], ["0"], ["gamma=0.5|0.9"], runs_dir=str(tmp_path)
    )
    assert len(expand(good)) == 2
    with pytest.raises(ConfigError, match=r"gae_lambda must be in \[0, 1\]"):
        spec_from_flags(
            ["LTIGain-v0"], ["ppo"], ["0"], ["gae_lambda=0.9|1.5"], runs_dir=str(tmp_path)
        )
    with pytest.raises(ConfigError, match=r"env_kwargs of obsgym/LTIGain-v0 must be among"):
        spec_from_flags(
            ["LTIGain-v0"], ["ppo"], ["0"], runs_dir=str(tmp_path), env_kwargs={"histroy": 8}
        )


# ------------------------------------------------------------ names need trust
def test_a_name_outside_the_allowlist_needs_trust_code(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--env", "LTIGain-v0", "--algo", "ppo", "--hyperparams", f"callback={POPEN}"]
    code, err = _sweep(capsys, *argv, "--runs-dir", str(tmp_path))
    _one_line(code, err)
    assert "callback must name one of obsgym's, Gymnasium's or SB3's own" in err
    assert "got 'subprocess.Popen'" in err
    assert "--trust-code" in err and not (tmp_path / "sweeps").exists()
    trusted = spec_from_flags(
        ["LTIGain-v0"], ["ppo"], ["0"], [f"callback={POPEN}"], runs_dir=str(tmp_path), trust=True
    )
    assert trusted.hyperparams == ({"callback": {"subprocess.Popen": {"args": "touch MARKER",
                                                                     "shell": True}}},)  # fmt: skip


def _recorded_sweep(root: Path, name: str = "s", **kw: object) -> SweepRecords:
    spec = spec_from_flags(
        ["LTIGain-v0"], ["ppo"], ["0"], ["gamma=0.9"], timesteps=2048,
        runs_dir=str(root / "runs"), name=name, **kw,
    )  # fmt: skip
    return SweepRecords.create(Path(spec.runs_dir) / "sweeps" / spec.name, spec.to_dict())


def test_resume_never_runs_a_callable_planted_in_the_records(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = _recorded_sweep(tmp_path)
    record = json.loads((rec.sweep_dir / "sweep.json").read_text())
    record["spec"]["hyperparams"] = [
        {"callback": [{"subprocess.Popen": {"args": "touch MARKER", "shell": True}}]}
    ]
    (rec.sweep_dir / "sweep.json").write_text(json.dumps(record))
    monkeypatch.chdir(tmp_path)
    reached: list[str] = []
    monkeypatch.setattr("train.sweep.engine.connect", lambda *a, **k: reached.append("ray"))
    code, err = _sweep(capsys, "--resume", str(rec.sweep_dir))
    _one_line(code, err)
    assert "callback must name one of obsgym's" in err and "got 'subprocess.Popen'" in err
    assert str(rec.sweep_dir) in err
    assert reached == [] and not (tmp_path / "MARKER").exists()
    assert not list(tmp_path.rglob("MARKER"))
    # naming a module is not enough to import it
    record["spec"]["hyperparams"] = [{"vec_env_wrapper": ["antigravity.Fly"]}]
    (rec.sweep_dir / "sweep.json").write_text(json.dumps(record))
    code, err = _sweep(capsys, "--resume", str(rec.sweep_dir))
    _one_line(code, err)
    assert "vec_env_wrapper must name one of obsgym's" in err and "'antigravity.Fly'" in err
    assert "antigravity" not in sys.modules
    # a function of the project's own modules is no callback either
    target = tmp_path / "written"
    record["spec"]["hyperparams"] = [
        {"callback": [{"train.io.write_text": {"path": str(target), "text": "x"}}]}
    ]
    (rec.sweep_dir / "sweep.json").write_text(json.dumps(record))
    code, err = _sweep(capsys, "--resume", str(rec.sweep_dir))
    _one_line(code, err)
    assert "callback must name one of obsgym's" in err and "'train.io.write_text'" in err
    assert not target.exists() and reached == []
    allowed = {"vec_env_wrapper": ["stable_baselines3.common.vec_env.VecCheckNan"]}
    spec = SweepSpec.from_dict(rec.spec_dict() | {"hyperparams": [allowed]})
    assert spec.hyperparams == (allowed,)  # an allowlisted name needs no trust
    # with --trust-code the records' names resolve (the user vouches for the folder)
    record["spec"]["hyperparams"] = [{"callback": [{"subprocess.Popen": {"args": "x"}}]}]
    (rec.sweep_dir / "sweep.json").write_text(json.dumps(record))
    spec = SweepSpec.from_dict(SweepRecords.load(rec.sweep_dir).spec_dict(), trust=True)
    assert spec.hyperparams == ({"callback": [{"subprocess.Popen": {"args": "x"}}]},)


def test_records_hold_paths_relative_to_the_sweep_folder(tmp_path: Path) -> None:
    """A copied runs folder resumes into itself, never into the original."""
    rec = _recorded_sweep(tmp_path / "a")
    (trial,) = expand(SweepSpec.from_dict(rec.spec_dict()))
    run_dir = tmp_path / "a" / "runs" / "obsgym_LTIGain-v0" / "ppo_0_x"
    run_dir.mkdir(parents=True)
    (run_dir / "result.json").write_text("{}")
    rec.update(
        trial.trial_id, state=DONE, run_dir=str(run_dir), config={"runs_dir": trial.runs_dir}
    )
    raw = json.loads((rec.sweep_dir / "sweep.json").read_text())["spec"]["runs_dir"]
    assert raw == "../.."
    t = json.loads((rec.sweep_dir / "trials.json").read_text())[trial.trial_id]
    assert t["run_dir"] == "../../obsgym_LTIGain-v0/ppo_0_x" and t["config"]["runs_dir"] == "../.."
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    shutil.rmtree(tmp_path / "a")
    copy = SweepRecords.load(tmp_path / "b" / "runs" / "sweeps" / "s")
    spec = SweepSpec.from_dict(copy.spec_dict())
    assert spec.runs_dir == str((tmp_path / "b" / "runs").resolve())
    assert all(t.runs_dir == spec.runs_dir for t in expand(spec))
    assert (
        copy.run_dir(trial.trial_id)
        == (tmp_path / "b" / "runs" / "obsgym_LTIGain-v0" / "ppo_0_x").resolve()
    )
    assert copy.done_ids() == {trial.trial_id}
    with pytest.raises(ConfigError, match=r"runs_dir of a recorded spec must be absolute"):
        SweepSpec.from_dict(copy.spec["spec"])  # the raw record: relative to its folder


# ----------------------------------------------------------- one line, exit != 0
def test_binary_sweep_yaml_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sweep.yml"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    code, err = _sweep(capsys, str(path))
    _one_line(code, err)
    assert f"sweep YAML {path} must be UTF-8 text; got byte 0x89 at offset 0" in err
    path.write_bytes(b"env: LTIGain-v0\nalgo: [ppo\n")
    code, err = _sweep(capsys, str(path))
    _one_line(code, err)
    assert f"sweep YAML {path} must be valid YAML" in err


@pytest.mark.parametrize("name", ["..", ".", "a/b", "", "x\ny", 7])
def test_sweep_name_must_be_a_folder_name(
    name: object, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "sweep.yml"
    path.write_text(json.dumps({"env": "LTIGain-v0", "algo": "ppo", "name": name}))
    code, err = _sweep(capsys, str(path), "--runs-dir", str(tmp_path / "runs"))
    _one_line(code, err)
    assert "name must be a folder name" in err and not (tmp_path / "runs").exists()


@pytest.mark.parametrize(("value", "message"), [("-2", "got -2"), ("0", "got 0")])
def test_num_cpus_must_be_positive(
    value: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--env", "LTIGain-v0", "--algo", "ppo", "--num-cpus", value]
    code, err = _sweep(capsys, *argv, "--runs-dir", str(tmp_path))
    _one_line(code, err)
    assert f"--num-cpus must be a positive integer; {message}" in err


def _corrupt(sweep_dir: Path, which: str) -> None:
    spec_path, trials_path = sweep_dir / "sweep.json", sweep_dir / "trials.json"
    record = json.loads(spec_path.read_text())
    if which == "not json":
        spec_path.write_text('{"spec": ')
    elif which == "binary":
        spec_path.write_bytes(b"\xff\xfe\x00garbage")
    elif which == "a list":
        spec_path.write_text("[1, 2]")
    elif which == "no spec":
        spec_path.write_text(json.dumps({"created": 1.0}))
    elif which == "absolute runs_dir":
        record["spec"]["runs_dir"] = "/elsewhere/runs"
        spec_path.write_text(json.dumps(record))
    elif which == "unknown key":
        record["spec"]["bogus"] = 1
        spec_path.write_text(json.dumps(record))
    elif which == "string seeds":
        record["spec"]["seeds"] = "abc"
        spec_path.write_text(json.dumps(record))
    elif which == "threads string":
        record["spec"]["threads"] = "many"
        spec_path.write_text(json.dumps(record))
    elif which == "bad env":
        record["spec"]["env_ids"] = [3]
        spec_path.write_text(json.dumps(record))
    elif which == "name escapes":
        record["spec"]["name"] = ".."
        spec_path.write_text(json.dumps(record))
    elif which == "huge number":
        spec_path.write_text('{"spec": {}, "created": ' + "9" * 5000 + "}")
    elif which == "deep nesting":
        spec_path.write_text("[" * 100_000 + "]" * 100_000)
    elif which == "huge number in trials":
        trials_path.write_text('{"t": {"state": "done", "attempts": ' + "9" * 5000 + "}}")
    elif which == "trials a list":
        trials_path.write_text("[]")
    elif which == "trial state":
        trials_path.write_text(
            json.dumps({"t": {"state": "exploded", "attempts": 0, "failures": []}})
        )
    elif which == "trial absolute run_dir":
        t = {"state": "done", "attempts": 1, "failures": [], "run_dir": "/etc"}
        trials_path.write_text(json.dumps({"t": t}))
    else:
        raise AssertionError(which)


CORRUPTIONS = ["not json", "binary", "a list", "no spec", "absolute runs_dir", "unknown key",
               "string seeds", "threads string", "bad env", "name escapes", "huge number",
               "deep nesting", "huge number in trials", "trials a list", "trial state",
               "trial absolute run_dir"]  # fmt: skip


@pytest.mark.parametrize("which", CORRUPTIONS)
def test_corrupt_records_given_to_resume_are_one_line(
    which: str, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = _recorded_sweep(tmp_path)
    _corrupt(rec.sweep_dir, which)
    reached: list[str] = []
    monkeypatch.setattr("train.sweep.engine.connect", lambda *a, **k: reached.append("ray"))
    code, err = _sweep(capsys, "--resume", str(rec.sweep_dir))
    _one_line(code, err)
    assert "--resume" in err and reached == []


@pytest.mark.parametrize("which", ["huge number", "deep nesting", "huge number in trials"])
def test_oversized_records_given_to_leaderboard_are_one_line(
    which: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A 5000-digit number or 100000 nested lists: the reader's one line, no traceback."""
    rec = _recorded_sweep(tmp_path)
    _corrupt(rec.sweep_dir, which)
    code = main(["leaderboard", "--sweep", str(rec.sweep_dir), "--out", str(tmp_path / "lb")])
    err = capsys.readouterr().err.strip()
    assert code in (1, 2) and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("obsgym leaderboard: error: --sweep: ") and "must hold" in err, err
    assert not (tmp_path / "lb").exists()


# ------------------------------------------------------------------ no hangs
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_address_auto_without_a_cluster_fails_in_seconds(tmp_path: Path) -> None:
    """``auto`` pointing at a cluster that is gone (here through RAY_ADDRESS) is one line."""
    port = _free_port()
    env = {"PYTHONPATH": str(ROOT), "RAY_ADDRESS": f"127.0.0.1:{port}", "PATH": "/usr/bin:/bin"}
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "train.cli", "sweep", "--env", "LTIGain-v0", "--algo", "ppo",
         "--runs-dir", str(tmp_path), "--address", "auto"],
        env=env, capture_output=True, text=True, timeout=90, check=False, cwd=tmp_path,
    )  # fmt: skip
    wall = time.monotonic() - t0
    err = proc.stderr.strip()
    _one_line(proc.returncode, err)
    assert re.search(
        rf"--address auto must find a running Ray cluster; the recorded one, [\w.:]+:{port}, "
        r"does not answer",
        err,
    ), err
    assert not (tmp_path / "sweeps").exists(), wall


def test_every_shipped_entry_is_a_valid_trial_without_trust(tmp_path: Path) -> None:
    """The allowlist admits every wrapper and callback the shipped hyperparameters name."""
    import obsgym
    from train.config import ALGOS
    from train.runs.hyperparams import SUPERVISED_ALGOS

    ids = list(obsgym.env_ids())
    spec = spec_from_flags(ids, list(ALGOS + SUPERVISED_ALGOS), ["0"], runs_dir=str(tmp_path))
    assert len(expand(spec)) == len(ids) * len(ALGOS + SUPERVISED_ALGOS)


def test_trust_code_reaches_the_worker_through_its_config(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The worker admits a trusted name only when the driver's Tune config says so."""
    from dataclasses import asdict

    pytest.importorskip("ray.tune")
    import ray.tune

    from train.names import ALLOWED_NAMES
    from train.sweep.trial import run_trial

    stop = "stable_baselines3.common.callbacks.StopTrainingOnMaxEpisodes"
    assert stop not in ALLOWED_NAMES
    mse = "{train.sb3.zoo_callback.ZooMSEEvalCallback: {eval_freq: 0, n_eval_episodes: 2}}"
    hp = [f"callback=[{mse}, {{{stop}: {{max_episodes: 1000000}}}}]", "n_steps=64",
          "batch_size=64", "n_epochs=1"]  # fmt: skip
    spec = spec_from_flags(["LTIGain-v0"], ["ppo"], ["0"], hp, timesteps=256,
                           runs_dir=str(tmp_path), name="t", trust=True)  # fmt: skip
    monkeypatch.setattr("train.names._ADMITTED", set())  # a new worker process admits nothing
    (trial,) = expand(spec)
    reports: list[dict] = []
    monkeypatch.setattr(ray.tune, "report", reports.append)
    config = {"trial": asdict(trial), "sweep_dir": str(tmp_path / "sweeps" / "t")}
    with pytest.raises(ConfigError, match=rf"callback must name one of obsgym's.*got '{stop}'"):
        run_trial(config)
    assert reports == []
    run_trial({**config, "trust": True})
    assert reports[-1]["final"] and Path(reports[-1]["run_dir"]).joinpath("result.json").is_file()
