"""Results across seeds: IQM, the stratified bootstrap (against closed forms and brute
force), learning curves, groups, and their rows in ``obsgym report``'s files."""

from __future__ import annotations

import csv
import itertools
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from train.evaluation.aggregate import (
    config_key,
    group_records,
    iqm,
    learning_curve,
    seed_groups,
    stratified_bootstrap_ci,
)
from train.runs.config import RunConfig


# ------------------------------------------------------------------------- IQM
def test_iqm_closed_form_and_scipy() -> None:
    assert iqm([1.0, 2.0, 3.0, 4.0]) == 2.5  # middle two of four
    assert iqm([100, 0, 7, 1, 100, 5, 0, 100]) == pytest.approx((1 + 5 + 7 + 100) / 4)
    assert iqm([3.0]) == 3.0 and iqm([1.0, 5.0, 9.0]) == 5.0  # n < 4: nothing cut
    rng = np.random.default_rng(0)
    for n in range(1, 13):
        x = rng.standard_normal(n)
        assert iqm(x) == pytest.approx(stats.trim_mean(x, 0.25))
    m = rng.standard_normal((50, 7))
    np.testing.assert_allclose(iqm(m, axis=1), stats.trim_mean(m, 0.25, axis=1))
    with pytest.raises(ValueError, match="scores must hold at least one value; got none"):
        iqm([])


# ------------------------------------------------------------------- bootstrap
def _var_tolerance(boot: np.ndarray) -> float:
    """4 standard errors of the bootstrap variance estimate (from the draws themselves)."""
    d = (boot - boot.mean()) ** 2
    return 4 * d.std() / np.sqrt(boot.size)


def test_bootstrap_variance_of_the_mean_matches_the_closed_form() -> None:
    """One task: Var*(mean) = s^2 / n with s^2 the plug-in variance of the runs."""
    x = np.array([-3.1, -2.4, -2.9, -1.0, -2.2])
    _, _, boot = stratified_bootstrap_ci(x, np.mean, reps=40_000, seed=1)
    exact = np.var(x) / x.size
    assert abs(boot.var() - exact) < _var_tolerance(boot)
    assert abs(boot.mean() - x.mean()) < 4 * np.sqrt(exact / boot.size)


def test_stratified_bootstrap_resamples_within_each_task() -> None:
    """Two tasks: Var* = (s_1^2 / n + s_2^2 / n) / 4; constant tasks give no spread at all."""
    x = np.array([[0.0, 10.0], [1.0, 14.0], [5.0, 11.0]])  # (runs, tasks)
    _, _, boot = stratified_bootstrap_ci(x, np.mean, reps=40_000, seed=2)
    exact = (np.var(x[:, 0]) / 3 + np.var(x[:, 1]) / 3) / 4
    assert abs(boot.var() - exact) < _var_tolerance(boot)
    # pooling the tasks would mix 0s and 100s; stratified resampling never does
    lo, hi, boot = stratified_bootstrap_ci(np.array([[0.0, 100.0]] * 4), np.mean, reps=500)
    assert lo == hi == 50.0 and np.all(boot == 50.0)


def _exact_quantiles(x: np.ndarray, statistic, q: tuple[float, float]):
    """The bootstrap distribution enumerated: all n^n resamples, equally likely."""
    n = x.size
    values = np.array([statistic(x[list(idx)]) for idx in itertools.product(range(n), repeat=n)])
    return values, np.quantile(values, q, method="inverted_cdf")


@pytest.mark.parametrize(
    ("x", "statistic"),
    [(np.array([0.0, 1.0, 3.0, 10.0]), iqm), (np.array([-2.0, 0.5, 4.0]), np.mean)],
)
def test_percentile_interval_equals_brute_force_enumeration(x, statistic) -> None:
    reps = 40_000
    values, (lo_exact, hi_exact) = _exact_quantiles(x, statistic, (0.025, 0.975))
    # the exact CDF is far (> 6 SE of a Monte Carlo frequency) from 2.5 % and 97.5 % at
    # every support point, so the Monte Carlo quantiles must land on the exact ones
    support = np.unique(values)
    cdf = np.array([(values <= v).mean() for v in support])
    se = np.sqrt(0.025 * 0.975 / reps)
    assert np.all(np.abs(cdf - 0.025) > 6 * se) and np.all(np.abs(cdf - 0.975) > 6 * se)
    lo, hi, boot = stratified_bootstrap_ci(x, statistic, reps=reps, seed=3)
    assert (lo, hi) == (lo_exact, hi_exact)
    # and the whole Monte Carlo distribution matches the enumeration
    for v, f in zip(support, cdf):
        assert abs((boot <= v).mean() - f) < 4 * np.sqrt(f * (1 - f) / reps) + 1e-12


def test_bootstrap_errors() -> None:
    with pytest.raises(ValueError, match=r"confidence must be in \(0, 1\); got 1.5"):
        stratified_bootstrap_ci([1.0, 2.0], confidence=1.5)
    with pytest.raises(ValueError, match=r"scores must have shape \(n_runs,\) or"):
        stratified_bootstrap_ci(np.zeros((2, 2, 2)))
    # a diverged run (inf) needs no interpolation
    lo, hi, _ = stratified_bootstrap_ci([1.0, 2.0, np.inf], np.mean, reps=2000)
    assert lo == pytest.approx(1.0) and hi == np.inf


# ----------------------------------------------------------- groups and curves
def _run_dir(tmp_path: Path, name: str, history: list[tuple[int, float]]) -> Path:
    d = tmp_path / name
    d.mkdir()
    rows = [{"timesteps": t, "mse_db": v} for t, v in history]
    (d / "eval_history.json").write_text(json.dumps(rows))
    return d


def test_learning_curve_keeps_common_steps_and_the_last_row_of_a_step(tmp_path: Path) -> None:
    a = _run_dir(tmp_path, "a", [(100, 3.0), (200, 2.0), (200, 1.0)])  # final eval at 200
    b = _run_dir(tmp_path, "b", [(100, 5.0), (200, 3.0), (300, 0.0)])
    steps, mean, lo, hi = learning_curve([a, b])
    np.testing.assert_array_equal(steps, [100, 200])
    np.testing.assert_array_equal(mean, [4.0, 2.0])
    # two runs: the bootstrap of the mean takes a run twice or both, so the band is
    # [min, max] of the two runs (each case has probability 1/4 > 2.5 %)
    np.testing.assert_array_equal(lo, [3.0, 1.0])
    np.testing.assert_array_equal(hi, [5.0, 3.0])
    steps, mean, lo, hi = learning_curve([a])
    np.testing.assert_array_equal(mean, [3.0, 1.0])
    # one run whose history records no interval: no band (none is drawn or promised)
    assert np.isnan(lo).all() and np.isnan(hi).all()


def test_one_seed_curve_draws_each_evaluation_interval(tmp_path: Path) -> None:
    d = tmp_path / "one"
    d.mkdir()
    rows = [
        {"timesteps": t, "mse_db": v, "ci_low_db": v - 0.1, "ci_high_db": v + 0.2}
        for t, v in ((60_000, 1.0), (120_000, 0.5), (600_000, 0.2), (600_064, 0.1))
    ]
    (d / "eval_history.json").write_text(json.dumps(rows))
    steps, mean, lo, hi = learning_curve([d])
    # the final evaluation one rollout after the last periodic one replaces it: the
    # curve ends in one point at the end of training, not in a vertical segment
    np.testing.assert_array_equal(steps, [60_000, 120_000, 600_064])
    np.testing.assert_array_equal(mean, [1.0, 0.5, 0.1])
    np.testing.assert_allclose(lo, mean - 0.1)
    np.testing.assert_allclose(hi, mean + 0.2)


def test_curve_title_promises_only_the_band_it_draws(tmp_path: Path) -> None:
    from train.evaluation.aggregate import _curve_title

    one = SimpleNamespace(n_seeds=1)
    three = SimpleNamespace(n_seeds=3)
    finite = (np.ones(2), np.ones(2), np.ones(2), np.ones(2))
    missing = (np.ones(2), np.ones(2), np.full(2, np.nan), np.full(2, np.nan))
    assert "bootstrap" not in _curve_title("x", [(one, finite)])
    assert "95% CI of each evaluation" in _curve_title("x", [(one, finite)])
    assert "no interval" in _curve_title("x", [(one, missing)])
    assert "bootstrap band" in _curve_title("x", [(three, finite)])


def _fake(tmp_path: Path, label: str, seed: int, gamma: float, db: float):
    config = RunConfig(algo="ppo", env_id="obsgym/LTIGain-v0", seed=seed, n_timesteps=10,
                       hyperparams={"gamma": gamma, "n_timesteps": 10}, env_kwargs={},
                       overrides={"hyperparams": {"gamma": gamma}})  # fmt: skip
    run = SimpleNamespace(label=label, algo="ppo", config=config, path=tmp_path / label)
    row = SimpleNamespace(name=label, kind="agent", summary={"mse_db": db})
    return run, row


def test_seed_groups_by_configuration(tmp_path: Path) -> None:
    made = [
        _fake(tmp_path, "ppo (a)", 0, 0.5, 1.0),
        _fake(tmp_path, "ppo (b)", 1, 0.5, 2.0),
        _fake(tmp_path, "ppo (c)", 2, 0.5, 6.0),
        _fake(tmp_path, "ppo (d)", 0, 0.9, -1.0),
    ]
    runs, rows = [m[0] for m in made], [m[1] for m in made]
    kalman = SimpleNamespace(name="kalman", kind="baseline", summary={"mse_db": 0.0})
    groups = seed_groups("obsgym/LTIGain-v0", [kalman, *rows], runs)
    assert len(groups) == 2
    g = next(g for g in groups if g.n_seeds == 3)
    assert g.key == config_key(runs[0].config) != config_key(runs[3].config)
    assert g.seeds == [0, 1, 2] and g.stats["mean_db"] == 3.0 and g.stats["iqm_db"] == 3.0
    assert g.stats["mean_ci_low_db"] <= 3.0 <= g.stats["mean_ci_high_db"]
    assert g.stats["mean_ci_low_db"] >= 1.0 and g.stats["mean_ci_high_db"] <= 6.0
    assert "gamma=0.5" in g.description
    one = next(g for g in groups if g.n_seeds == 1)
    assert one.stats["mean_db"] == -1.0 and np.isnan(one.stats["mean_ci_low_db"])

    records = [{"env_id": "obsgym/LTIGain-v0", "estimator": "kalman", "kind": "baseline",
                "mse_db": 0.0}]  # fmt: skip
    records += [{"env_id": "obsgym/LTIGain-v0", "estimator": r.name, "kind": "agent",
                 "mse_db": r.summary["mse_db"]} for r in rows]  # fmt: skip
    table = group_records(records, groups)
    assert [r["kind"] for r in table] == ["baseline", *["agent"] * 4, "group", "group"]
    assert table[1]["group"] == g.name and table[0]["group"] == ""
    grow = next(r for r in table if r["kind"] == "group" and r["n_seeds"] == 3)
    assert grow["mse_db"] == 3.0 and grow["seeds"] == "0 1 2"
    assert {r["n_seeds"] for r in table if r["kind"] == "group"} == {1, 3}


@pytest.mark.slow
def test_report_groups_real_runs(tmp_path: Path) -> None:
    """Two seeds of one configuration and one of another: two groups in every report file."""
    from train.evaluation.report import run_report
    from train.runs.config import resolve_run_config
    from train.sb3.train import train_run

    hp = {
        "callback": [
            {"train.sb3.zoo_callback.ZooMSEEvalCallback": {"n_eval_episodes": 4, "eval_freq": 1024}}
        ]
    }
    for seed, extra in ((0, {}), (1, {}), (0, {"gamma": 0.9})):
        cfg = resolve_run_config(
            "ppo", "LTIGain-v0", timesteps=2048, seed=seed, hyperparams={**hp, **extra}
        )
        train_run(cfg, tmp_path / "runs", progress=False)
    path = run_report(
        env_ids=["LTIGain-v0"],
        runs_dir=tmp_path / "runs",
        out_dir=tmp_path / "rep",
        n_episodes=4,
        progress=False,
    )
    text = path.read_text()
    assert "### obsgym/LTIGain-v0: results across seeds" in text
    with open(tmp_path / "rep" / "results.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    agents = [r for r in table if r["kind"] == "agent"]
    groups = [r for r in table if r["kind"] == "group"]
    assert len(agents) == 3 and sorted(r["n_seeds"] for r in groups) == ["1", "2"]
    two = next(r for r in groups if r["n_seeds"] == "2")
    members = [float(r["mse_db"]) for r in agents if r["group"] == two["estimator"]]
    assert float(two["mse_db"]) == pytest.approx(np.mean(members))
    for name in ("obsgym_LTIGain-v0_seeds.png", "obsgym_LTIGain-v0_learning_curves.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 1000
