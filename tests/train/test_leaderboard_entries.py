"""Learned rows of the leaderboard against their closed forms, on a synthetic table.

One id with unknowns (the nominal ``kalman`` 3 dB above the clairvoyant ``kalman_oracle``, so
its gap closed is defined), a Bayes bound, and the runs of one configuration over four and five
seeds: the value is the interquartile mean (for four seeds the mean of the middle two, which a
plain mean would miss), and the gap closed and gap to Bayes are their formulas of that value.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from baselines.metrics import db_summary
from train.evaluation.aggregate import config_key
from train.evaluation.engine import Row, Scores
from train.evaluation.leaderboard import LEARNED, learned_entries

N = 400


def _row(name: str, kind: str, ratios: np.ndarray, bound_of: str | None = None) -> Row:
    s = db_summary(ratios, 1.0)
    summary = {"n_episodes": len(ratios), "mse_db": s.mean_db, "ci_low_db": s.ci_low_db,
               "ci_high_db": s.ci_high_db, "mean_ratio": s.mean_ratio, "diverged": 0}  # fmt: skip
    return Row(name, kind, "", ratios, ratios, summary, bound_of=bound_of, scored_on="obsgym/X")


def _table(n_seeds: int) -> tuple[Scores, dict[str, SimpleNamespace], list[float]]:
    rng = np.random.default_rng(0)
    base = rng.gamma(50.0, 1 / 50.0, N)  # per-episode ratios near 1
    oracle = _row("kalman_oracle", "bound", base)
    kalman = _row("kalman", "baseline", base * 2.0)  # +3.01 dB, gap closed defined
    bayes = _row("bayes", "bound", base * 1.1, bound_of="mse")
    # seed s scales the oracle's ratios: distinct dB values, deliberately skewed
    scales = [1.2, 1.25, 1.5, 1.9, 1.3][:n_seeds]
    agents, runs = [], {}
    for seed, scale in enumerate(scales):
        name = f"/runs/gru_{seed}"
        agents.append(_row(name, "agent", base * scale))
        config = SimpleNamespace(algo="gru", env_id="obsgym/X", hyperparams={"h": 1},
                                 seed=seed, n_timesteps=100,
                                 command=f"obsgym train --seed {seed}")  # fmt: skip
        runs[name] = SimpleNamespace(algo="gru", config=config, result={"timesteps": 100},
                                     path=Path(name))  # fmt: skip
    scores = Scores("obsgym/X", N, 0, True, (*agents, kalman, oracle, bayes), scenario=None)
    return scores, runs, [a.mse_db for a in agents]


@pytest.mark.parametrize("n_seeds", [4, 5])
def test_a_learned_entry_is_the_iqm_of_its_seeds_with_its_gap_closed(n_seeds: int) -> None:
    scores, runs, dbs = _table(n_seeds)
    times = {name: 10.0 * (i + 1) for i, name in enumerate(runs)}
    entries, ratios = learned_entries(scores, runs, times)
    (entry,) = [e for e in entries if e.kind == LEARNED]
    v = sorted(dbs)
    iqm = float(np.mean(v[1:-1])) if n_seeds == 4 else float(np.mean(v[1:4]))
    assert entry.mse_db == pytest.approx(iqm, abs=1e-12)
    assert abs(entry.mse_db - float(np.mean(dbs))) > 0.05  # the skewed seed: IQM is not the mean
    assert entry.ci_low_db <= entry.mse_db <= entry.ci_high_db
    k, o = scores.row("kalman").mse_db, scores.row("kalman_oracle").mse_db
    assert entry.gap_closed == pytest.approx((k - iqm) / (k - o), abs=1e-12)
    assert 0 < entry.gap_closed < 1
    assert entry.to_bayes_db == pytest.approx(iqm - scores.row("bayes").mse_db, abs=1e-12)
    assert entry.seeds == tuple(range(n_seeds)) and entry.seed_mse_db == tuple(dbs)
    assert entry.train_time_s == pytest.approx(np.mean(list(times.values())))
    assert entry.entry == f"gru [{config_key(runs['/runs/gru_0'].config)}]"
    assert entry.commands == tuple(f"obsgym train --seed {s}" for s in range(n_seeds))
    assert ratios[entry.entry].shape == (n_seeds, N)
    # the baseline and bound rows come through with their own numbers
    kal = next(e for e in entries if e.entry == "kalman")
    assert kal.mse_db == k and kal.gap_closed == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(next(e for e in entries if e.entry == "kalman_oracle").train_time_s)
