"""The commands as a user meets them: flags every command shares, one-line errors, escaped
report text, baselines of ids with unknowns, a run named twice, BLAS threads, extras."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import threadpoolctl

from train import cli
from train.commands import evaluating, reporting

ROOT = Path(__file__).resolve().parents[2]
UNCERTAIN_IDS = (
    "obsgym/MismatchEstimate-v0",
    "obsgym/MismatchGain-v0",
    "obsgym/NoiseShiftEstimate-v0",
    "obsgym/RandomPlantEstimate-v1",
)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny PPO run on LTIGain-v0 (one rollout, four validation episodes)."""
    from train.runs.config import resolve_run_config
    from train.sb3.train import train_run

    root = tmp_path_factory.mktemp("runs")
    evaluation = [{"train.sb3.zoo_callback.ZooMSEEvalCallback": {"n_eval_episodes": 4}}]
    hp = {"callback": evaluation, "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    cfg = resolve_run_config("ppo", "LTIGain-v0", timesteps=256, seed=0, hyperparams=hp)
    return Path(train_run(cfg, root, progress=False).run_dir)


# ------------------------------------------------------------------- flag parity
@pytest.mark.parametrize(
    "argv",
    [
        ["train"],
        ["evaluate", "--baseline", "kalman"],
        ["report"],
        ["sweep", "--env", "LTIGain-v0"],
    ],
)
def test_every_command_that_draws_progress_takes_no_progress(argv: list[str]) -> None:
    parser = cli.build_parser()
    dest = "no_live" if argv[0] == "sweep" else "no_progress"  # sweep's own name for it
    assert getattr(parser.parse_args([*argv, "--no-progress"]), dest) is True
    assert getattr(parser.parse_args(argv), dest) is False


def test_sweep_keeps_no_live_as_an_alias() -> None:
    parser = cli.build_parser()
    assert parser.parse_args(["sweep", "--no-live"]).no_live is True
    assert parser.parse_args(["sweep", "--no-progress"]).no_live is True
    assert parser.parse_args(["sweep"]).no_live is False


def test_evaluate_and_report_share_their_option_groups() -> None:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices  # type: ignore[union-attr]
    shared = ("--seed", "--checkpoint", "--trust-pickle", "--no-progress", "--episodes")
    for name in shared:
        helps = {
            cmd: next(a.help for a in sub[cmd]._actions if name in a.option_strings)
            for cmd in ("evaluate", "report")
        }
        if name != "--episodes":  # the defaults differ (200, 500)
            assert helps["evaluate"] == helps["report"], name


# ------------------------------------------------------------------ one-line errors
def _no_work(*args: object, **kwargs: object) -> None:
    raise AssertionError("work started before the request was checked")


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--baseline", "kalman", "--episodes", "1e9"],
        ["evaluate", "--baseline", "all", "--env", "MismatchEstimate-v0", "--episodes", "1e9"],
        ["report", "--env", "LTIGain-v0", "--episodes", "1e9"],
        ["score", "--env", "LTIGain-v0", "--episodes", "1e9"],
        ["leaderboard", "--env", "LTIGain-v0", "--episodes", "1e9"],
    ],
)
def test_episodes_beyond_memory_say_how_much_is_needed_before_allocating(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    import train.evaluation.engine as engine

    for name in ("rollout", "_uncertain_baselines", "_plain_baselines"):
        monkeypatch.setattr(engine, name, _no_work)
    argv = [*argv, "--out", str(tmp_path / "out")] if argv[0] in ("report", "leaderboard") else argv
    assert cli.main(argv) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "--episodes must fit in memory: 1000000000 episodes of obsgym/" in err
    assert " need at least " in err and " each); " in err and "available" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "report.md").exists()


def test_a_run_named_twice_is_reported_once(
    ppo_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rep"
    argv = ["report", "--model", str(ppo_run), str(ppo_run / "model.pt"), "--env", "LTIGain-v0"]
    assert cli.main([*argv, "--episodes", "3", "--no-progress", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "names" in err and "more than once; it is reported once" in err
    rows = json.loads((out / "results.json").read_text())["results"]
    assert sum(r["kind"] == "agent" for r in rows) == 1


def test_a_run_folder_name_cannot_write_lines_into_the_report(
    ppo_run: Path, tmp_path: Path
) -> None:
    from train.evaluation.report import run_report

    evil = tmp_path / "runs" / "ppo_0\n## injected heading\n| a | b |\n![x](x.png)"
    shutil.copytree(ppo_run, evil)
    path = run_report(
        env_ids=["LTIGain-v0"], models=[str(evil)], out_dir=tmp_path / "rep", n_episodes=3,
        progress=False,
    )  # fmt: skip
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    assert not any(line.startswith("## injected") for line in lines)
    assert not any(line.startswith("| a | b |") for line in lines)
    assert "![x](x.png)" not in text
    # the name is still there, escaped into one line of one cell
    row = next(line for line in lines if "injected heading" in line and line.startswith("| "))
    assert "ppo_0\\n\\#\\# injected heading\\n\\| a \\| b \\|" in row
    head = next(line for line in lines if line.startswith("| estimator |"))
    cells = re.compile(r"(?<!\\)\|")  # a pipe not escaped by a backslash
    assert len(cells.findall(row)) == len(cells.findall(head))  # the same number of cells


# ----------------------------------------------------- baselines of uncertain ids
@pytest.mark.slow
def test_evaluate_scores_every_baseline_of_an_uncertain_id_as_report_does(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from train.evaluation.report import run_report

    n = 3
    run_report(
        env_ids=list(UNCERTAIN_IDS), runs_dir=tmp_path / "none", out_dir=tmp_path / "rep",
        n_episodes=n, progress=False,
    )  # fmt: skip
    reported = json.loads((tmp_path / "rep" / "results.json").read_text())["results"]
    capsys.readouterr()
    for env_id in UNCERTAIN_IDS:
        out = tmp_path / f"{env_id.split('/')[-1]}.json"
        argv = ["evaluate", "--baseline", "all", "--env", env_id, "--episodes", str(n)]
        assert cli.main([*argv, "--json", str(out)]) == 0, capsys.readouterr().err
        printed = capsys.readouterr().out
        scored = {r["estimator"]: r for r in json.loads(out.read_text())}
        expected = {r["estimator"]: r for r in reported if r["env_id"] == env_id}
        assert set(scored) == set(expected) and "kalman_oracle" in scored, env_id
        for name, r in scored.items():
            assert r["mse_db"] == expected[name]["mse_db"], (env_id, name)
            assert r["ci_low_db"] == expected[name]["ci_low_db"], (env_id, name)
            assert r["kind"] == expected[name]["kind"]
        assert scored["kalman_oracle"]["kind"] == "bound"
        oracle = next(line for line in printed.splitlines() if line.startswith("kalman_oracle"))
        assert "; a bound" in oracle
    one = tmp_path / "one.json"
    argv = ["evaluate", "--baseline", "kalman_oracle", "--env", UNCERTAIN_IDS[0]]
    assert cli.main([*argv, "--episodes", str(n), "--json", str(one)]) == 0
    (row,) = json.loads(one.read_text())
    (first,) = [
        r
        for r in reported
        if r["env_id"] == UNCERTAIN_IDS[0] and r["estimator"] == "kalman_oracle"
    ]
    assert row["mse_db"] == first["mse_db"]


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["obsgym/LTIGain-v0", "obsgym/NoiseShiftEstimate-v0"])
def test_one_number_everywhere(
    env_id: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """evaluate, score, report and leaderboard print one number for one baseline, id, count."""
    n = ["--env", env_id, "--episodes", "3"]
    evaluate = ["evaluate", "--baseline", "kalman", *n, "--json", str(tmp_path / "e.json")]
    assert cli.main(evaluate) == 0
    assert cli.main(["score", *n, "--out", str(tmp_path / "s")]) == 0
    assert cli.main(["report", *n, "--out", str(tmp_path / "r"), "--runs-dir", str(tmp_path)]) == 0
    assert cli.main(["leaderboard", *n, "--out", str(tmp_path / "l"), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    (evaluated,) = json.loads((tmp_path / "e.json").read_text())
    scored = json.loads((tmp_path / "s" / "score.json").read_text())["rows"]
    reported = json.loads((tmp_path / "r" / "results.json").read_text())["results"]
    board = json.loads((tmp_path / "l" / "leaderboard" / "leaderboard.json").read_text())["rows"]
    values = {
        evaluated["mse_db"],
        next(r["mse_db"] for r in scored if r["estimator"] == "kalman"),
        next(r["mse_db"] for r in reported if r["estimator"] == "kalman"),
        next(r["mse_db"] for r in board if r["entry"] == "kalman"),
    }
    assert len(values) == 1, values
    shown = f"{values.pop():+.3f}"
    assert f"kalman{' ' * 22} {env_id}: MSE {shown} dB" in printed
    for page in (tmp_path / "s" / "score.md", tmp_path / "r" / "report.md",
                 tmp_path / "l" / "leaderboard.md"):  # fmt: skip
        assert f"| kalman | baseline | {shown} |" in page.read_text(encoding="utf-8"), page
    assert printed.count("lower is better") >= 3 and "Lower is better; 0 dB = " in printed


# ------------------------------------------------------------------- BLAS threads
def _blas_threads() -> list[int]:
    return [
        p["num_threads"] for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"
    ]


@pytest.mark.parametrize(("setting", "limited"), [(None, True), ("0", False)])
def test_evaluate_and_report_limit_blas_threads_unless_asked_otherwise(
    setting: str | None, limited: bool, monkeypatch
) -> None:
    seen: dict[str, list[int]] = {}
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        before = _blas_threads()
        for name, module in (("evaluate", evaluating), ("report", reporting)):

            def record(args: object, name: str = name) -> int:
                seen[name] = _blas_threads()
                return 0

            monkeypatch.setattr(module, "run", record)
            if setting is None:
                monkeypatch.delenv("OBSGYM_BLAS_THREADS", raising=False)
            else:
                monkeypatch.setenv("OBSGYM_BLAS_THREADS", setting)
            argv = ["evaluate", "--baseline", "kalman"] if name == "evaluate" else ["report"]
            assert cli.main(argv) == 0
    assert max(before) == 2
    for name in ("evaluate", "report"):
        assert seen[name] == ([1] * len(before) if limited else before), name


# ---------------------------------------------------------------------- extras
_BLOCKER = textwrap.dedent(
    """
    import sys

    class _Missing:
        BLOCKED = {"torch", "stable_baselines3", "sb3_contrib", "matplotlib", "ray"}

        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in self.BLOCKED:
                raise ImportError(f"No module named {name!r} (blocked)", name=name)
            return None

    sys.meta_path.insert(0, _Missing())
    """
)


def _light(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "sitecustomize.py").write_text(_BLOCKER)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    code = "import sys; from train.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *argv],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300,
    )  # fmt: skip


@pytest.mark.parametrize(
    "argv",
    [["train", "--timesteps", "64"], ["evaluate", "--baseline", "kalman"], ["report"]],
)
def test_a_command_without_its_extra_names_the_extra_in_one_line(
    argv: list[str], tmp_path: Path
) -> None:
    proc = _light(tmp_path, *argv)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(
        f"obsgym {argv[0]} needs the train extra: pip install 'obsgym[train]'"
    )
    assert not (tmp_path / "runs").exists() and not (tmp_path / "reports").exists()


def test_sweep_without_ray_names_its_extra_in_one_line(tmp_path: Path) -> None:
    argv = ["--env", "LTIGain-v0", "--algo", "ppo", "--runs-dir", str(tmp_path / "r")]
    proc = _light(tmp_path, "sweep", *argv)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'obsgym[sweep]'" in lines[0], proc.stderr


def test_list_and_bench_work_with_the_light_core(tmp_path: Path) -> None:
    proc = _light(tmp_path, "list")
    assert proc.returncode == 0, proc.stderr
    assert "obsgym/LTIGain-v0" in proc.stdout
    argv = ["--quick", "--only", "single", "--ids", "obsgym/LTIEstimate-v0", "--steps", "100"]
    proc = _light(tmp_path, "bench", *argv)
    assert proc.returncode == 0, proc.stderr
    assert "[single] obsgym/LTIEstimate-v0" in proc.stdout
