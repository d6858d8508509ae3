"""``obsgym sweep`` on Ray: equality with ``obsgym train``, retries, resume, a real cluster.

Budgets are tiny (2048 steps, 8 evaluation episodes); a trial costs a few
seconds, most of it the worker's imports. The module starts one embedded Ray
in the test process (shared by the in-process sweeps) and, in subprocesses,
one driver that is killed and one Ray head (``ray start --head --block``)
stopped by its own process group: never ``ray stop``, which would end every
Ray process of the machine. A driver killed with SIGKILL is checked to leave
none of its descendants (tracked by pid and start time from ``/proc``). About
three minutes on an idle 2-core machine.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("ray.tune", reason="the sweep tests need the obsgym[sweep] extra")

from train.runs.config import resolve_run_config
from train.sb3.train import train_run
from train.sweep.engine import connect, run_sweep
from train.sweep.grid import expand, spec_from_flags
from train.sweep.records import DONE, SweepRecords
from train.sweep.trial import WORKERS_DIR

pytestmark = pytest.mark.slow

TINY = [
    "callback={train.sb3.zoo_callback.ZooMSEEvalCallback: {eval_freq: 1024, n_eval_episodes: 8}}"
]
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def local_ray():
    import ray

    started = connect(None, num_cpus=2)
    yield
    if started:
        ray.shutdown()


def _spec(runs: Path, seeds: list[str], name: str, **kw):
    return spec_from_flags(
        ["LTIGain-v0"], ["ppo"], seeds, TINY, timesteps=2048, runs_dir=str(runs), name=name, **kw
    )


def _complete_runs(runs: Path) -> list[Path]:
    return sorted(p.parent for p in runs.glob("obsgym_LTIGain-v0/*/result.json"))


def _all_runs(runs: Path) -> list[Path]:
    return sorted(p.parent for p in runs.glob("obsgym_LTIGain-v0/*/config.yml"))


def _history(run_dir: Path) -> list[float]:
    rows = json.loads((run_dir / "eval_history.json").read_text())
    return [r["mse_db"] for r in rows]


def _params(run_dir: Path) -> dict[str, np.ndarray]:
    from train.evaluation.evaluate import load_run

    model = load_run(run_dir).load_model()  # weights only (train.sb3.checkpoint)
    return {k: v.numpy() for k, v in model.policy.state_dict().items()}


def _env() -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0"}
    env["PATH"] = "/usr/bin:/bin"  # the venv's bin is not needed on PATH
    return env


def test_two_trial_sweep_equals_sequential_train_runs(local_ray, tmp_path: Path) -> None:
    """Each trial's run folder holds what `obsgym train` with the same flags writes."""
    spec = _spec(tmp_path / "runs", ["0-1"], "eq")
    rec = SweepRecords.create(Path(spec.runs_dir) / "sweeps" / spec.name, spec.to_dict())
    out = run_sweep(spec, rec, live=False)
    assert out.failed == {} and len(out.done) == 2
    runs = _complete_runs(tmp_path / "runs")
    assert len(runs) == 2
    for trial in expand(spec):
        t = rec.trials[trial.trial_id]
        assert t["state"] == DONE and t["attempts"] == 1
        swept = rec.run_dir(trial.trial_id)
        assert swept in runs
        assert sorted(p.name for p in swept.iterdir()) == [
            ".lock",  # the run folder's lock (train.runs.lock)
            "best_model.pt",
            "config.yml",
            "eval_history.csv",
            "eval_history.json",
            "model.pt",
            "result.json",
            "tb",
        ]
        config = resolve_run_config(
            "ppo",
            "LTIGain-v0",
            timesteps=2048,
            seed=trial.seed,
            hyperparams=trial.hyperparams,
            threads=1,
        )
        seq = train_run(config, tmp_path / "sequential", progress=False).run_dir
        a = json.loads((swept / "result.json").read_text())["final_validation"]
        b = json.loads((seq / "result.json").read_text())["final_validation"]
        assert a == {**b, "wall_time_s": a["wall_time_s"]}
        assert t["mse_db"] == a["mse_db"]
        assert _history(swept) == _history(seq) and len(_history(seq)) >= 1
        pa, pb = _params(swept), _params(seq)
        assert pa.keys() == pb.keys()
        for k in pa:
            np.testing.assert_array_equal(pa[k], pb[k], err_msg=k)


def test_supervised_trial_equals_obsgym_train(local_ray, tmp_path: Path) -> None:
    """A gru trial goes through train.supervised like `obsgym train --algo gru`."""
    from train.runs.config import resolve_run_config
    from train.supervised.train import train_run as train_supervised

    hp = ["n_train_episodes=8", "batch_size=4", "n_eval_episodes=8", "eval_freq=1000"]
    spec = spec_from_flags(
        ["LTIEstimate-v0"], ["gru"], ["1"], hp, timesteps=2000, runs_dir=str(tmp_path), name="g"
    )
    rec = SweepRecords.create(Path(spec.runs_dir) / "sweeps" / spec.name, spec.to_dict())
    out = run_sweep(spec, rec, live=False)
    assert out.failed == {} and len(out.done) == 1
    (trial,) = expand(spec)
    swept = rec.run_dir(trial.trial_id)
    config = resolve_run_config(
        "gru", "LTIEstimate-v0", timesteps=2000, seed=1, hyperparams=trial.hyperparams
    )
    seq = train_supervised(config, tmp_path / "sequential", progress=False).run_dir
    a = json.loads((swept / "result.json").read_text())["final_validation"]
    b = json.loads((seq / "result.json").read_text())["final_validation"]
    assert a["mse_db"] == b["mse_db"] == rec.trials[trial.trial_id]["mse_db"]
    assert _history(swept) == _history(seq) and len(_history(seq)) >= 2


def test_killed_worker_is_retried_and_the_sweep_completes(local_ray, tmp_path: Path) -> None:
    spec = _spec(tmp_path / "runs", ["0-1"], "kill", max_failures=1)
    rec = SweepRecords.create(Path(spec.runs_dir) / "sweeps" / spec.name, spec.to_dict())
    killed: list[str] = []

    def kill_first_worker() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            for f in sorted((rec.sweep_dir / WORKERS_DIR).glob("*.json")):
                try:
                    pid = json.loads(f.read_text())["pid"]
                except (json.JSONDecodeError, KeyError, FileNotFoundError):
                    continue
                os.kill(pid, signal.SIGKILL)
                killed.append(f.stem)
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_first_worker)
    killer.start()
    out = run_sweep(spec, rec, live=False)
    killer.join()
    assert len(killed) == 1
    assert out.failed == {} and len(out.done) == 2
    t = rec.trials[killed[0]]
    assert t["state"] == DONE and t["attempts"] == 2
    assert len(t["failures"]) == 1 and "worker process died" in t["failures"][0]["reason"]
    # one complete run per trial, the killed attempt's leftovers removed
    assert len(_complete_runs(tmp_path / "runs")) == 2 == len(_all_runs(tmp_path / "runs"))


def test_interrupted_driver_resumes_without_rerunning_finished_trials(
    local_ray, tmp_path: Path
) -> None:
    runs = tmp_path / "runs"
    argv = [
        sys.executable,
        "-m",
        "train.cli",
        "sweep",
        "--env",
        "LTIGain-v0",
        "--algo",
        "ppo",
        "--seeds",
        "0-1",
        "--timesteps",
        "2048",
        "--hyperparams",
        *TINY,
        "--runs-dir",
        str(runs),
        "--name",
        "res",
        "--num-cpus",
        "1",
        "--no-live",
    ]
    log = tmp_path / "driver.log"
    with open(log, "wb") as fh:
        driver = subprocess.Popen(
            argv, env=_env(), start_new_session=True, stdout=fh, stderr=subprocess.STDOUT
        )
    trials_json = runs / "sweeps" / "res" / "trials.json"
    first: dict = {}
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and driver.poll() is None:
            try:
                trials = json.loads(trials_json.read_text())
            except (FileNotFoundError, json.JSONDecodeError):
                trials = {}
            first = {k: v for k, v in trials.items() if v["state"] == DONE}
            if first:
                break
            time.sleep(0.05)
    finally:
        os.killpg(driver.pid, signal.SIGKILL)  # the driver and the Ray it started
        driver.wait(timeout=30)
    assert len(first) == 1, log.read_text()
    (done_id, done) = next(iter(first.items()))
    done_dir = (runs / "sweeps" / "res" / done["run_dir"]).resolve()  # relative to the sweep
    done_result = (done_dir / "result.json").read_text()

    rec = SweepRecords.load(runs / "sweeps" / "res")
    from train.sweep.grid import SweepSpec

    spec = SweepSpec.from_dict(rec.spec_dict())
    out = run_sweep(spec, rec, live=False)
    assert out.skipped == (done_id,)
    assert out.failed == {} and len(out.done) == 2
    assert rec.trials[done_id]["attempts"] == 1  # not run again
    assert (done_dir / "result.json").read_text() == done_result
    assert len(_complete_runs(runs)) == 2 == len(_all_runs(runs))
    other = next(k for k in rec.trials if k != done_id)
    assert rec.trials[other]["state"] == DONE


def test_optuna_search_objective_is_the_validation_db(local_ray, tmp_path: Path) -> None:
    import optuna

    spec = _spec(tmp_path / "runs", ["0"], "opt", search="optuna", trials=2)
    rec = SweepRecords.create(Path(spec.runs_dir) / "sweeps" / spec.name, spec.to_dict())
    out = run_sweep(spec, rec, live=False)
    assert out.failed == {} and len(out.done) == 2
    study = optuna.load_study(study_name="opt", storage=f"sqlite:///{rec.sweep_dir / 'optuna.db'}")
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 2
    recorded = {rec.trials[tid]["mse_db"] for tid in out.done}
    assert {t.value for t in complete} == recorded
    for tid in out.done:
        t = rec.trials[tid]
        cfg = yaml.safe_load((rec.run_dir(tid) / "config.yml").read_text())
        match = next(s for s in complete if s.value == t["mse_db"])
        assert cfg["hyperparams"]["gamma"] == match.params["gamma"]
        assert cfg["hyperparams"]["policy_kwargs"]["log_std_init"] == match.params["log_std_init"]
        (mse,) = cfg["hyperparams"]["callback"].values()
        assert mse["n_eval_episodes"] == 8  # the fixed part of the grid


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_one_trial_through_address_of_a_real_ray_head(tmp_path: Path) -> None:
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="rayh", dir="/tmp")
    head = subprocess.Popen(
        [
            str(Path(sys.executable).parent / "ray"),  # the venv's, whatever PATH holds
            "start",
            "--head",
            "--block",
            "--port",
            str(port),
            "--node-ip-address",
            "127.0.0.1",
            "--num-cpus",
            "1",
            "--include-dashboard=false",
            "--disable-usage-stats",
            "--temp-dir",
            temp,
        ],
        env=_env(),
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.2)
        runs = tmp_path / "runs"
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "train.cli",
                "sweep",
                "--env",
                "LTIGain-v0",
                "--algo",
                "ppo",
                "--seeds",
                "2",
                "--timesteps",
                "2048",
                "--hyperparams",
                *TINY,
                "--runs-dir",
                str(runs),
                "--name",
                "cluster",
                "--address",
                f"127.0.0.1:{port}",
                "--no-live",
            ],
            env=_env(),
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert f"on Ray at 127.0.0.1:{port}" in proc.stdout
        trials = json.loads((runs / "sweeps" / "cluster" / "trials.json").read_text())
        (t,) = trials.values()
        assert t["state"] == DONE and t["attempts"] == 1
        assert len(_complete_runs(runs)) == 1
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait(timeout=15)
        with contextlib.suppress(ProcessLookupError):  # what outlived `ray start` in its group
            os.killpg(head.pid, signal.SIGKILL)
        time.sleep(1)
        shutil.rmtree(temp, ignore_errors=True)


def _alive(procs: set[tuple[int, int]]) -> list[str]:
    """The processes of ``procs`` (pid, start time) still running, as ``pid cmdline``."""
    from train.sweep.reaper import process_table

    table = process_table()
    out = []
    for pid, start in sorted(procs):
        if table.get(pid, (0, -1))[1] != start:
            continue
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if state != "Z":  # a zombie has ended; only its parent's wait is missing
            out.append(f"{pid} {cmd[:80]}")
    return out


def test_killed_driver_leaves_no_process_and_workers_limit_blas(tmp_path: Path) -> None:
    """kill -9 of a sweep driver: none of its descendants (Ray's included) outlives it.

    The trial worker also shows the BLAS thread limit of ``OBSGYM_BLAS_THREADS``
    in its environment, although the driver's own environment sets none.
    """
    from train.sweep.reaper import descendants, process_table

    runs = tmp_path / "runs"
    argv = [sys.executable, "-m", "train.cli", "sweep", "--env", "LTIGain-v0", "--algo", "ppo",
            "--seeds", "0", "--timesteps", "100000", "--hyperparams", *TINY,
            "--runs-dir", str(runs), "--name", "k", "--num-cpus", "1", "--no-live"]  # fmt: skip
    env = {k: v for k, v in _env().items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                        "MKL_NUM_THREADS")}  # fmt: skip
    env["OBSGYM_BLAS_THREADS"] = "2"
    log = tmp_path / "driver.log"
    seen: set[tuple[int, int]] = set()
    with open(log, "wb") as fh:
        driver = subprocess.Popen(
            argv, env=env, start_new_session=True, stdout=fh, stderr=subprocess.STDOUT
        )
    workers = runs / "sweeps" / "k" / WORKERS_DIR
    worker: dict = {}
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and driver.poll() is None and not worker:
            seen |= descendants(driver.pid, process_table())
            for f in workers.glob("*.json"):
                with contextlib.suppress(json.JSONDecodeError, OSError):
                    worker = json.loads(f.read_text())
            time.sleep(0.1)
        seen |= descendants(driver.pid, process_table())
        assert worker, log.read_text()
        assert driver.poll() is None, log.read_text()
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(timeout=30)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and _alive(seen):
            time.sleep(0.2)
        left = _alive(seen)
    finally:
        for pid, start in seen:  # whatever is left, by its own pid (never `ray stop`)
            if process_table().get(pid, (0, -1))[1] == start:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(driver.pid, signal.SIGKILL)
    assert worker["blas_env"] == {"OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2",
                                  "MKL_NUM_THREADS": "2"}  # fmt: skip
    assert len(seen) >= 3, seen  # at least the watchdog, Ray's GCS server and raylet
    assert left == [], left


def test_trial_resources_no_node_holds_fail_in_seconds(tmp_path: Path) -> None:
    """``--gpus-per-trial 1`` on a machine without a GPU (and too many CPUs): one line."""
    for flag, value, message in (
        ("--gpus-per-trial", "1", "gpus_per_trial must be at most the GPUs of one Ray node (0"),
        ("--cpus-per-trial", "2", "cpus_per_trial must be at most the CPUs of one Ray node (1"),
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "train.cli", "sweep", "--env", "LTIGain-v0", "--algo", "ppo",
             "--timesteps", "2048", "--runs-dir", str(tmp_path), "--num-cpus", "1", flag, value,
             "--no-live"],
            env=_env(), capture_output=True, text=True, timeout=150, check=False,
        )  # fmt: skip
        err = proc.stderr.strip().splitlines()
        assert proc.returncode in (1, 2) and len(err) == 1, proc.stdout + proc.stderr
        assert message in err[0], err
        assert not list(tmp_path.glob("sweeps/*/trials.json"))  # no trial was scheduled
