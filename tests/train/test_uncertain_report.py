"""Report sections of ids with unknowns: dB vs the clairvoyant bound, gap closed, plot."""

from __future__ import annotations

import numpy as np

from train.evaluation.uncertain_report import evaluate_uncertain, is_uncertain, uncertain_section


def test_uncertain_section_ranks_against_the_clairvoyant_bound(tmp_path) -> None:
    assert is_uncertain("obsgym/NoiseShiftGain-v0")
    assert not is_uncertain("obsgym/LTIEstimate-v0")
    agent = np.full(40, 1.5)
    table = evaluate_uncertain(
        "obsgym/NoiseShiftEstimate-v0",
        40,
        seed=10_000,
        agents=[("ppo (run)", agent)],
        names=["kalman", "kalman_oracle", "mmae"],
    )
    rows = {r.name: r for r in table.rows}
    assert [r.kind for r in table.rows] == ["baseline", "bound", "baseline", "agent"]
    k, o, m = (rows[n].summary.mean_db for n in ("kalman", "kalman_oracle", "mmae"))
    assert rows["mmae"].gap_closed == (k - m) / (k - o)
    assert rows["ppo (run)"].summary.mean_db == 10 * np.log10(1.5)
    lines = uncertain_section(table, tmp_path)
    text = "\n".join(lines)
    assert "bound (not implementable, not ranked)" in text
    assert (tmp_path / "theta_NoiseShiftEstimate-v0.png").is_file()
    assert sum(line.startswith("| ") for line in lines) == 2 + 4


def test_gps_wheel_mismatch_through_env_kwargs() -> None:
    table = evaluate_uncertain(
        "obsgym/GPSWheelEstimate-v0",
        8,
        seed=10_000,
        names=["kalman_oracle"],
        env_kwargs={"scenario": "gps_wheel_mismatch"},
    )
    assert table.theta.shape == (8, 1)
