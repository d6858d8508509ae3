"""``obsgym bench`` (:mod:`train.bench`): env throughput against CartPole-v1, its ratio lines
and where the time went (never timed here: figures are the benchmark's business)."""

from __future__ import annotations

import re

import numpy as np
import pytest

from train import bench, cli

TINY = ["--quick", "--steps", "300", "--vector-steps", "5"]
RATIO = re.compile(r"ratio (\d+\.\d+)x? \(target >= [\d.]+x?: (met|NOT met)\)")
ANALYSIS = re.compile(
    r"(mean episode (\d+) steps|no episode ended); resets (\d+)% of the time, "
    r"steps alone ratio (\d+\.\d+)"
)
FLOOR = re.compile(
    r"draws alone ([\d.]+) us per episode = ([\d.]+) us per step vs CartPole's whole step "
    r"([\d.]+) us: ratio <= ([\d.]+)"
)


def test_obsgym_bench_prints_a_ratio_line_per_id(capsys) -> None:
    ids = ["obsgym/LTIGain-v0", "obsgym/MultirateEstimate-v0"]
    assert cli.main(["bench", *TINY, "--ids", *ids]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("obsgym bench:") and "load average" in lines[0]
    for tag in ("[single]", "[vector]"):
        found = [line for line in lines if line.startswith(tag)]
        assert [env_id for env_id in ids if any(env_id in line for line in found)] == ids
        assert all(RATIO.search(line) for line in found), found
        assert all("CartPole-v1" in line for line in found)
        for line in found:
            _check_analysis(line)
    assert lines[-1].startswith("done in")


def _check_analysis(line: str) -> None:
    """The reset share and the draw floor of a single/vector line, and their arithmetic."""
    ratio = float(RATIO.search(line).group(1))  # type: ignore[union-attr]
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


def test_env_rates_count_episodes_and_resets() -> None:
    # 450 steps of a 200-step horizon that random estimates never end early: two
    # truncations (per sub-env), so 225 steps per finished episode.
    single = bench.single_env_rate("obsgym/LTIEstimate-v0", 450)
    assert single.mean_episode == 225.0 and 0 < single.reset_share < 1
    vector = bench.vector_env_rate("obsgym/LTIEstimate-v0", 4, 450)
    assert vector.mean_episode == 225.0 and 0 < vector.reset_share < 1
    cartpole = bench.vector_env_rate("CartPole-v1", 4, 450)
    assert np.isnan(cartpole.reset_share) and cartpole.mean_episode < 100
    rate = bench.EnvRate(steps_per_s=100.0, mean_episode=10.0, reset_share=0.75)
    assert rate.steps_alone_per_s == 400.0


def test_draw_time_is_a_positive_time_per_episode() -> None:
    # Speed is benchmarked (obsgym bench), never asserted: only the figure's meaning.
    seconds = bench.draw_time("obsgym/LTIGain-v0", episodes=4, repeats=1)
    assert isinstance(seconds, float) and np.isfinite(seconds) and seconds > 0


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--only", "kalman"], "--only must name benchmarks among single, vector; got"),
        (["--ids", "CartPole-v9"], "--ids must be registered ids"),
        (["--repeats", "0"], "must be >= 1"),
    ],
)
def test_bad_arguments_are_one_line_exit_2(argv, message, capsys) -> None:
    assert cli.main(["bench", *argv]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err and "Traceback" not in err
