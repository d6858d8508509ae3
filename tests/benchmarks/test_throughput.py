"""``benchmarks/throughput.py`` runs and prints its ratio lines (never timed here: figures
are the benchmark's business); the Kalman benchmark's estimates must equal filterpy's."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).parents[2] / "benchmarks" / "throughput.py"
_SPEC = importlib.util.spec_from_file_location("throughput", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
bench = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = bench  # its dataclasses look their module up
_SPEC.loader.exec_module(bench)

TINY = ["--quick", "--steps", "300", "--vector-steps", "5", "--ppo-steps", "256"]
RATIO = re.compile(r"ratio (\d+\.\d+)x? \(target >= [\d.]+x?: (met|NOT met)\)")


def test_quick_run_prints_every_ratio_line(capsys) -> None:
    ids = ["obsgym/LTIGain-v0", "obsgym/MultirateEstimate-v0"]
    assert bench.main([*TINY, "--memory-steps", "2000", "--ids", *ids]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("obsgym bench:") and "load average" in lines[0]
    for tag in ("[single]", "[vector]"):
        found = [line for line in lines if line.startswith(tag)]
        assert [env_id for env_id in ids if any(env_id in line for line in found)] == ids
        assert all(RATIO.search(line) for line in found), found
        assert all("CartPole-v1" in line for line in found)
    kalman = [line for line in lines if line.startswith("[kalman]")]
    assert [bool(re.search(r"target >= (1\.5|1|20)x", line)) for line in kalman] == [True] * 3
    for line in kalman:
        assert RATIO.search(line) and "filterpy" in line and "allclose True" in line
    design = next(line for line in lines if line.startswith("[design]"))
    assert RATIO.search(design) and "control.dlqe" in design and "allclose True" in design
    for line in lines:
        if line.startswith(("[single]", "[vector]")):
            _check_analysis(line)
    ppo = next(line for line in lines if line.startswith("[ppo]"))
    assert RATIO.search(ppo) and "NativeVecEnv" in ppo and "DummyVecEnv" in ppo
    _check_ppo_split(ppo)
    memory = next(line for line in lines if line.startswith("[memory]"))
    assert memory.count("2,000-step") == 1 and "growth" in memory
    assert len(re.findall(r"\d[\d,]*: \d+\.\d", memory)) == 10  # ten checkpoints
    assert lines[-1].startswith("done in")


ANALYSIS = re.compile(
    r"(mean episode (\d+) steps|no episode ended); resets (\d+)% of the time, "
    r"steps alone ratio (\d+\.\d+)"
)
FLOOR = re.compile(
    r"draws alone ([\d.]+) us per episode = ([\d.]+) us per step vs CartPole's whole step "
    r"([\d.]+) us: ratio <= ([\d.]+)"
)
SPLIT = re.compile(
    r"learn ([\d.]+) / ([\d.]+), PPO.train ([\d.]+) / ([\d.]+), env ([\d.]+) / ([\d.]+); "
    r"a free native env would give ([\d.]+)x"
)


def _check_analysis(line: str) -> None:
    """The reset share and the draw floor of a single/vector line, and their arithmetic."""
    ratio = float(RATIO.search(line).group(1))
    found = ANALYSIS.search(line)
    assert found, line
    share, alone = int(found.group(3)) / 100, float(found.group(4))
    assert 0 <= share <= 1
    assert alone >= ratio - 0.01  # the steps alone are never slower than steps plus resets
    floor = FLOOR.search(line)
    if found.group(2) is None:  # no episode ended: no floor
        assert floor is None, line
        return
    assert floor, line
    per_episode, per_step, yardstick, bound = map(float, floor.groups())
    length = int(found.group(2))
    assert per_step == pytest.approx(per_episode / length, rel=0.02, abs=2e-3)
    assert bound == pytest.approx(yardstick / per_step, rel=0.02, abs=0.02)


def _check_ppo_split(line: str) -> None:
    """learn includes PPO.train and the env time, on both sides; the free-env ceiling follows."""
    found = SPLIT.search(line)
    assert found, line
    learn_n, learn_d, train_n, train_d, env_n, env_d, free = map(float, found.groups())
    assert 0 < train_n + env_n <= learn_n + 0.2 and 0 < train_d + env_d <= learn_d + 0.2
    assert free == pytest.approx(learn_d / (learn_n - env_n), rel=0.02)  # one repeat: no medians


def test_ppo_rate_properties() -> None:
    rate = bench.PPORate(seconds=4.0, timesteps=1000, train_seconds=3.0, env_seconds=0.5)
    assert rate.steps_per_s == 250.0 and rate.rollout_steps_per_s == 1000.0


def test_only_selects_benchmarks(capsys) -> None:
    assert bench.main([*TINY, "--only", "kalman"]) == 0
    out = capsys.readouterr().out
    assert "[kalman]" in out and "[single]" not in out and "[ppo]" not in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--only", "nonsense"], "--only must name benchmarks"),
        (["--ids", "CartPole-v9"], "--ids must be registered ids"),
        (["--repeats", "0"], "must be >= 1"),
    ],
)
def test_bad_arguments_exit_with_a_message(argv, message) -> None:
    with pytest.raises(SystemExit, match=message):
        bench.main(argv)


@pytest.mark.parametrize("loop", [False, True])
def test_kalman_episode_benchmark_agrees_with_filterpy(loop) -> None:
    times = bench.kalman_episode_times(steps=300, seed=1, loop=loop)
    assert times.agree and times.samples_ours == times.samples_filterpy == 300
    assert times.ratio == pytest.approx(times.filterpy / times.ours)


def test_kalman_batch_benchmark_agrees_with_filterpy_under_masks() -> None:
    times = bench.kalman_batch_times(episodes=4, steps=60, filterpy_episodes=2, seed=2)
    assert times.agree and (times.samples_ours, times.samples_filterpy) == (240, 120)


def test_design_benchmark_agrees_with_control_dlqe() -> None:
    ours, theirs, agree = bench.design_times(plants=3, seed=4)
    assert agree and ours > 0 and theirs > 0


def test_comparisons_are_skipped_with_a_note_without_filterpy_or_control(
    monkeypatch, capsys
) -> None:
    monkeypatch.setitem(sys.modules, "filterpy", None)  # import filterpy -> ImportError
    monkeypatch.setitem(sys.modules, "control", None)
    assert bench.main([*TINY, "--only", "kalman,design"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(
        line.startswith("[kalman]") and "skipped: filterpy is not installed" in line
        for line in lines
    )
    assert any(
        line.startswith("[design]") and "skipped: control is not installed" in line
        for line in lines
    )
    assert lines[-1].startswith("done in")


def test_memory_checkpoints_are_ten_increasing_step_counts() -> None:
    points = bench.memory_checkpoints("obsgym/LTIEstimate-v0", steps=500)
    assert [t for t, _ in points] == list(range(50, 501, 50))
    assert all(np.isfinite(mb) and mb > 0 for _, mb in points)
