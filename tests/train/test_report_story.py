"""Reports of ids with unknowns tell the same story as the others: the same plots (error,
error norm, bar chart) plus the theta plot, a "Δ vs best baseline" column, a learned row's
training time, and their rows in results.csv."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from train.evaluation.render import fmt_time

pytestmark = pytest.mark.slow  # trains a (tiny) GRU

ENV_ID = "obsgym/MismatchEstimate-v0"


@pytest.fixture(scope="module")
def gru_report(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    from train.evaluation.report import run_report
    from train.runs.config import resolve_run_config
    from train.supervised.train import train_run

    root = tmp_path_factory.mktemp("story")
    hp = {"n_train_episodes": 8, "batch_size": 8, "eval_freq": 1600, "n_eval_episodes": 4,
          "hidden_size": 4}  # fmt: skip
    cfg = resolve_run_config("gru", ENV_ID, timesteps=1600, hyperparams=hp, device="cpu")
    run = train_run(cfg, root / "runs", progress=False, command="test")
    path = run_report(
        env_ids=[ENV_ID], models=[str(run.run_dir)], out_dir=root / "rep", n_episodes=40,
        progress=False,
    )  # fmt: skip
    return path, Path(run.run_dir)


def test_an_uncertain_id_draws_the_plots_of_every_id_and_its_theta_plot(gru_report) -> None:
    path, _ = gru_report
    text = path.read_text(encoding="utf-8")
    for name in (
        "obsgym_MismatchEstimate-v0_episode.png",
        "obsgym_MismatchEstimate-v0_error.png",
        "obsgym_MismatchEstimate-v0_mse_db.png",
        "theta_MismatchEstimate-v0.png",
        "obsgym_MismatchEstimate-v0_nees.png",
    ):
        assert f"![{name}]({name})" in text
        assert (path.parent / name).stat().st_size > 1000
    # the rows with a covariance have their consistency line (the nominal filter: overconfident)
    assert re.search(r"^\| kalman \| [0-9.]+ \[[0-9.]+, [0-9.]+\] \| .* \| overconfident \|",
                     text, re.M)  # fmt: skip
    assert re.search(r"^\| kalman_oracle \| [0-9.]+ \[", text, re.M)


def _table(text: str) -> list[dict[str, str]]:
    """The rows of the id's first table (the one whose header starts with ``estimator``)."""
    all_lines = text.splitlines()
    start = next(i for i, line in enumerate(all_lines) if line.startswith("| estimator |"))
    lines = []
    for line in all_lines[start:]:
        if not line.startswith("|"):
            break
        lines.append([c.strip() for c in line.strip("|").split(" | ")])
    return [dict(zip(lines[0], cells)) for cells in lines[2:]]


def test_every_row_has_its_delta_vs_the_best_baseline(gru_report) -> None:
    path, run_dir = gru_report
    rows = {r["estimator"]: r for r in _table(path.read_text(encoding="utf-8"))}
    col = "Δ vs best baseline dB (95% CI)"
    data = json.loads((path.parent / "results.json").read_text())["results"]
    ranked = [r for r in data if r["kind"] == "baseline"]
    best = min(ranked, key=lambda r: r["mse_db"])["estimator"]
    assert rows[best][col] == "best baseline"
    label = f"gru ({run_dir.name})"
    for name, row in rows.items():
        if name != best:
            assert row[col].endswith(f"vs {best}"), (name, row[col])
    # the agent's Δ is the paired difference of its ratios against the best baseline's
    agent = next(r for r in data if r["estimator"] == label)
    assert agent["best_baseline"] == best
    shown = float(rows[label][col].split()[0])
    assert shown == pytest.approx(agent["delta_best_db"], abs=0.0005)


def test_a_learned_row_shows_its_training_time(gru_report) -> None:
    path, run_dir = gru_report
    rows = {r["estimator"]: r for r in _table(path.read_text(encoding="utf-8"))}
    result = json.loads((run_dir / "result.json").read_text())
    row = rows[f"gru ({run_dir.name})"]
    assert result["train_time_s"] > 0
    assert row["design / training time"] == fmt_time(result["train_time_s"])


def test_uncertain_baselines_and_the_bound_are_rows_of_results_csv(gru_report) -> None:
    path, run_dir = gru_report
    with open(path.parent / "results.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    kinds = {r["estimator"]: r["kind"] for r in rows if r["env_id"] == ENV_ID}
    assert kinds["kalman"] == "baseline" and kinds["kalman_oracle"] == "bound"
    assert kinds[f"gru ({run_dir.name})"] == "agent"
    oracle = next(r for r in rows if r["estimator"] == "kalman_oracle")
    assert float(oracle["gap_closed"]) == pytest.approx(1.0)
    agent = next(r for r in rows if r["estimator"] == f"gru ({run_dir.name})")
    assert np.isfinite(float(agent["delta_kalman_db"])) and agent["gap_closed"] != "nan"
