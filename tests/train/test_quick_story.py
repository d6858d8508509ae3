"""The main job tells its story: its plan and duration first, a line per validation, and
a last line with the headline numbers (those of ``results.json``) and the report's path."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest

from train import cli
from train.evaluation.engine import DEFAULT_EPISODES
from train.evaluation.report import (
    QUICK_IDS,
    QUICK_TYPICAL_STEPS_PER_S,
    _quick_plan,
    _recorded_rate,
)
from train.runs.config import resolve_run_config


@pytest.mark.slow
def test_the_main_job_says_what_it_does_and_ends_with_its_headline(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "quick"
    argv = ["report", "--quick", "--timesteps", "256", "--episodes", "3", "--out", str(out)]
    assert cli.main([*argv, "--no-progress"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert re.fullmatch(
        r"obsgym report --quick: the main job, about [\d.]+ (s|min) in all:", lines[0]
    )
    assert "for 256 steps" in lines[1] and "a typical rate on one core" in lines[2]
    assert "0 dB = optimal; lower is better" in lines[3]
    assert any(re.match(r"  validation at \d+/256 steps \(\d+ %\): PPO [+-]", ln) for ln in lines)
    results = json.loads((out / "results.json").read_text(encoding="utf-8"))["results"]
    rows = [r for r in results if r["env_id"] == QUICK_IDS[0]]
    agent = next(r for r in rows if r["kind"] == "agent")
    kalman = next(r for r in rows if r["estimator"] == "kalman")
    assert lines[-1] == (
        f"PPO {agent['mse_db']:+.3f} dB vs the Kalman filter's {kalman['mse_db']:+.3f} dB "
        f"(paired Δ {agent['delta_kalman_db']:+.3f} [{agent['delta_kalman_low_db']:+.3f}, "
        f"{agent['delta_kalman_high_db']:+.3f}]) on {QUICK_IDS[0]} "
        f"(0 dB = optimal; lower is better); report: {out / 'report.md'}"
    )


def _result(root: Path, name: str, text: str, mtime: float) -> None:
    path = root / "obsgym_LTIGain-v0" / name / "result.json"
    path.parent.mkdir(parents=True)
    path.write_text(text, encoding="utf-8")
    os.utime(path, (mtime, mtime))


def test_the_estimate_uses_the_rate_the_newest_run_recorded(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    assert _recorded_rate(runs, QUICK_IDS[0], "ppo") is None
    _result(runs, "ppo_0_a", json.dumps({"steps_per_s": 1000.0}), 1_000)
    _result(runs, "ppo_0_b", json.dumps({"steps_per_s": 3000.0}), 2_000)
    _result(runs, "sac_0_c", json.dumps({"steps_per_s": 9000.0}), 3_000)  # another algorithm
    for i, junk in enumerate(
        ['{"steps_per_s": NaN}', '{"steps_per_s": -5}', "[1]", "{", '{"steps_per_s": 1e400}',
         '{"steps_per_s": ' + "9" * 5000 + "}", '{"steps_per_s": "fast"}']
    ):  # fmt: skip
        _result(runs, f"ppo_0_junk{i}", junk, 5_000 + i)  # newer, but not a measurement
    assert _recorded_rate(runs, QUICK_IDS[0], "ppo") == 3000.0
    config = resolve_run_config("ppo", QUICK_IDS[0], timesteps=600_000, seed=0)
    plan, rate = _quick_plan(config, 300, tmp_path)
    assert rate == 3000.0 and "3,000 steps/s (as the last run here measured)" in plan
    assert "about 3.3 min at" in plan  # 600000 steps / 3000 steps/s = 200 s
    plan, rate = _quick_plan(config, 300, tmp_path / "elsewhere")
    assert rate == QUICK_TYPICAL_STEPS_PER_S and "a typical rate on one core" in plan


def test_the_getting_started_page_shows_the_plan_the_job_prints(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    page = Path(__file__).resolve().parents[2] / "docs" / "getting-started.md"
    block = next(
        b
        for b in re.findall(r"```text\n(.*?)```", page.read_text(encoding="utf-8"), re.S)
        if b.startswith("obsgym report --quick: the main job")
    )
    monkeypatch.chdir(tmp_path)  # a first run: no earlier run recorded a rate
    config = resolve_run_config("ppo", QUICK_IDS[0], seed=0)
    plan, _ = _quick_plan(config, DEFAULT_EPISODES, Path("reports/quick"))
    assert block.splitlines()[: len(plan.splitlines())] == plan.splitlines()
