"""``train/bench.py`` runs and prints its ratio lines (never timed here: figures are the
benchmark's business, see docs/performance.md); the Kalman benchmark's estimates must
equal filterpy's."""

from __future__ import annotations

import re

import numpy as np
import pytest

from train import bench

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
    kalman = next(line for line in lines if line.startswith("[kalman]"))
    assert RATIO.search(kalman) and "filterpy" in kalman and "allclose True" in kalman
    ppo = next(line for line in lines if line.startswith("[ppo]"))
    assert RATIO.search(ppo) and "NativeVecEnv" in ppo and "DummyVecEnv" in ppo
    memory = next(line for line in lines if line.startswith("[memory]"))
    assert memory.count("2,000-step") == 1 and "growth" in memory
    assert len(re.findall(r"\d[\d,]*: \d+\.\d", memory)) == 10  # ten checkpoints
    assert lines[-1].startswith("done in")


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


def test_kalman_benchmark_agrees_with_filterpy() -> None:
    ours, theirs, agree = bench.kalman_times(episodes=4, steps=50, filterpy_episodes=2, seed=1)
    assert agree and ours > 0 and theirs > 0


def test_memory_checkpoints_are_ten_increasing_step_counts() -> None:
    points = bench.memory_checkpoints("obsgym/LTIEstimate-v0", steps=500)
    assert [t for t, _ in points] == list(range(50, 501, 50))
    assert all(np.isfinite(mb) and mb > 0 for _, mb in points)


def test_obsgym_bench_command_delegates_to_main(capsys) -> None:
    from train import cli

    assert cli.main(["bench", *TINY, "--only", "kalman"]) == 0
    assert "[kalman]" in capsys.readouterr().out
