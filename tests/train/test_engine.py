"""The scoring engine: row kinds, gap closed, gaps to the Bayes bounds, windows, seeds.

Oracles: an estimator returning zeros scores ``sum ||x||^2 / sum mse_ref`` per episode
(computed here from the episodes); a baseline's own runner scores that baseline's row
exactly (array level on ids with unknowns); the gap closed and the paired gaps are checked
against their formulas on the rows' own per-episode numbers.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from obsgym import datasets
from obsgym.reference import available_estimators
from obsgym.uncertain import RandomPlantPrior
from train.evaluation.engine import (
    GAP_MIN_DB,
    Candidate,
    Row,
    Scores,
    score_id,
    uncertain_scenario,
    window_ratios,
)
from train.evaluation.render import score_table
from train.evaluation.score import score
from train.sb3.rollout import paired_db

NOISE = "obsgym/NoiseShiftEstimate-v0"


def _zeros(eps):  # type: ignore[no-untyped-def]
    return np.zeros_like(eps.data.x)


def test_an_id_with_unknowns_ranks_against_the_clairvoyant_bound(tmp_path) -> None:
    assert uncertain_scenario("obsgym/NoiseShiftGain-v0") is not None
    assert uncertain_scenario("obsgym/LTIEstimate-v0") is None
    zero = Candidate("zero", "agent", "zeros", _zeros)
    table = score_id(NOISE, 40, 10_000, candidates=[zero],
                     names=["kalman", "kalman_oracle", "mmae", "bayes"])  # fmt: skip
    assert [(r.name, r.kind) for r in table.rows] == [
        ("zero", "agent"), ("kalman", "baseline"), ("mmae", "baseline"),
        ("kalman_oracle", "bound"), ("bayes", "bound")]  # fmt: skip
    assert table.row("bayes").bound_of == "abs_mse" and table.best().name == "mmae"
    data = datasets.episodes(NOISE, seed=10_000, n_episodes=40)
    expected = (data.x**2).sum(axis=(1, 2)) / data.mse_ref.sum(axis=1)
    np.testing.assert_allclose(table.row("zero").ratios, expected, rtol=1e-12)
    k, o, m = (table.row(n).mse_db for n in ("kalman", "kalman_oracle", "mmae"))
    assert table.gap_defined
    assert table.stats("mmae").gap_closed == pytest.approx((k - m) / (k - o), rel=1e-12)
    assert table.stats("kalman").gap_closed == 0.0
    assert table.stats("kalman_oracle").gap_closed == pytest.approx(1.0, rel=1e-12)
    # beside abs MSE dB, the gap to the bound of the absolute MSE, paired on abs errors
    st = table.stats("mmae")
    want = paired_db(table.row("mmae").abs_mse, table.row("bayes").abs_mse)
    assert st.to_bound_abs is not None and st.to_bound_abs.delta_db == want["delta_db"]
    assert st.to_bound_mse is None  # no row bounds the normalised MSE in this table
    text = score_table(table)
    assert "Lower is better; 0 dB = the clairvoyant Kalman filter" in text
    assert "| bayes | bound (Bayes, of abs MSE dB) |" in text
    assert "gap to Bayes (abs MSE) dB" in text and "gap to Bayes (MSE)" not in text


def test_gap_closed_is_not_defined_where_the_nominal_filter_is_the_clairvoyant_one() -> None:
    """CanonicalEstimate-v0: kalman and kalman_oracle are one filter, the gap is rounding."""
    table = score_id("obsgym/CanonicalEstimate-v0", 20, 10_000)
    k, o = table.row("kalman"), table.row("kalman_oracle")
    assert abs(k.mse_db - o.mse_db) < 1e-9  # a ratio over this would be ~1e14 %
    assert not table.gap_defined
    assert all(math.isnan(table.stats(r).gap_closed) for r in table.rows)
    assert "gap closed" not in score_table(table)
    assert GAP_MIN_DB > 0


def _row(name: str, kind: str, ratios, abs_mse, bound_of=None) -> Row:  # type: ignore[no-untyped-def]
    r, a = np.asarray(ratios, float), np.asarray(abs_mse, float)
    s = {"mse_db": 10 * np.log10(r.mean()), "ci_low_db": 0.0, "ci_high_db": 0.0,
         "diverged": 0, "mean_ratio": r.mean(), "n_episodes": len(r)}  # fmt: skip
    return Row(name, kind, "", r, a, s, bound_of=bound_of)


def test_gap_to_bayes_uses_the_bound_of_its_own_column() -> None:
    """Two Bayes rows: the normalised column against bound_of == "mse", abs against "abs_mse"."""
    rng = np.random.default_rng(3)
    rows = (
        _row("mine", "yours", 1.0 + rng.random(30), 2.0 + rng.random(30)),
        _row("kalman", "baseline", 1.5 + rng.random(30), 2.5 + rng.random(30)),
        _row("b_mse", "bound", 1.0 + 0.5 * rng.random(30), 3.0 + rng.random(30), "mse"),
        _row("b_abs", "bound", 1.2 + rng.random(30), 1.0 + 0.5 * rng.random(30), "abs_mse"),
    )
    table = Scores(NOISE, 30, 0, True, rows, None)
    st = table.stats("mine")
    mine, b_mse, b_abs = rows[0], rows[2], rows[3]
    assert st.to_bound_mse is not None and st.to_bound_abs is not None
    assert (st.to_bound_mse.against, st.to_bound_abs.against) == ("b_mse", "b_abs")
    assert st.to_bound_mse.delta_db == paired_db(mine.ratios, b_mse.ratios)["delta_db"]
    assert st.to_bound_abs.delta_db == paired_db(mine.abs_mse, b_abs.abs_mse)["delta_db"]
    assert table.best() is rows[1]  # bounds are never ranked


def test_every_row_is_scored_at_the_seed_the_caller_passes() -> None:
    """score(..., seed=S) on an id with unknowns pairs your row with baselines scored at S.

    The estimator is the kalman row's own runner, so its per-episode ratios must equal that
    row's exactly: baselines scored at any other seed (the report's) would not.
    """
    sc = gym.make(NOISE).unwrapped.scenario  # type: ignore[attr-defined]
    runner = available_estimators(sc)["kalman"].build()
    for seed in (10_000, 123_456):
        table = score(runner, NOISE, n_episodes=12, seed=seed, name="mine")
        np.testing.assert_allclose(table.row("mine").ratios, table.row("kalman").ratios,
                                   rtol=1e-12)  # fmt: skip
        assert table.stats("mine").vs_kalman.delta_db == pytest.approx(0.0, abs=1e-9)
        assert table.seed == seed


def test_window_ratios_sum_errors_and_references_over_the_window() -> None:
    import pytest


    x = np.zeros((2, 4, 2))
    x_hat = np.zeros((2, 4, 2))
    x_hat[0, :, 0] = [1.0, 2.0, 3.0, 4.0]  # squared errors 1, 4, 9, 16
    x_hat[1, 3] = [1.0, 1.0]  # squared error 2 at the last step only
    mse_ref = np.array([[1.0, 1.0, 2.0, 3.0], [4.0, 4.0, 4.0, 4.0]])
    np.testing.assert_allclose(window_ratios(x, x_hat, mse_ref), [30 / 7, 2 / 16])
    np.testing.assert_allclose(window_ratios(x, x_hat, mse_ref, (2, 4)), [25 / 5, 2 / 8])
    np.testing.assert_allclose(window_ratios(x, x_hat, mse_ref, (0, 1)), [1.0, 0.0])
    for bad in [(2, 2), (-1, 3), (0, 5), (1.0, 3)]:
        with pytest.raises(ValueError, match=r"steps must be \(start, stop\) with 0 <= start"):
            window_ratios(x, x_hat, mse_ref, bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="x, x_hat must have one shape"):
        window_ratios(x, x_hat[:, :3], mse_ref)


def test_a_window_scores_every_row_over_its_steps_only(tmp_path) -> None:
    from obsgym.envs._core import make_problem
    from obsgym.reference import oracle_estimates, training_episodes
    from train.evaluation.render import theta_plot

    env_id, n = "obsgym/RandomPlantEstimate-v1", 12
    full = score_id(env_id, n, 10_000, names=["kalman_oracle"])
    also = score_id(env_id, n, 10_000, names=["kalman_oracle"], steps=(0, 200))
    np.testing.assert_array_equal(full.rows[0].ratios, also.rows[0].ratios)
    late = score_id(env_id, n, 10_000, names=["kalman_oracle"], steps=(100, 200))
    sc = uncertain_scenario(env_id)
    ep = training_episodes(sc, n, 10_000)
    mse = make_problem(sc).references(ep).mse
    e2 = ((ep.x - oracle_estimates(sc, ep)) ** 2).sum(axis=2)
    np.testing.assert_allclose(
        late.rows[0].ratios, e2[:, 100:].sum(axis=1) / mse[:, 100:].sum(axis=1), rtol=1e-12
    )
    assert not np.allclose(late.rows[0].ratios, full.rows[0].ratios)
    assert "scored over steps 100..199 only" in score_table(late)
    assert theta_plot(late, tmp_path) == "theta_RandomPlantEstimate-v1_steps100-199.png"


@pytest.mark.slow
def test_window_scores_benchmark_scores_a_model_over_the_second_half(tmp_path, capsys) -> None:
    import importlib.util
    from pathlib import Path

    from train.runs.config import resolve_run_config
    from train.supervised.train import train_run

    hp = {"n_train_episodes": 8, "batch_size": 8, "eval_freq": 1600, "n_eval_episodes": 4}
    cfg = resolve_run_config(
        "gru",
        "RandomPlantEstimate-v1",
        timesteps=1600,
        hyperparams={**hp, "hidden_size": 4},
        device="cpu",
    )
    run = train_run(cfg, tmp_path / "runs", progress=False, command="test")
    path = Path(__file__).parents[2] / "research" / "window_scores.py"
    spec = importlib.util.spec_from_file_location("window_scores", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    argv = ["obsgym/RandomPlantEstimate-v1", "--episodes", "24", "--out", str(tmp_path / "out")]
    module.main([*argv, "--model", str(run.run_dir)])
    out = capsys.readouterr().out
    assert "scored over steps 100..199 only" in out
    label = f"gru ({run.run_dir.name})"
    rows = [line for line in out.splitlines() if line.startswith(f"| {label} |")]
    # two tables, then paired against the bound, rls_kalman, joint_ekf, window_ls, prior_mean
    assert len(rows) == 2 + 5
    assert any("| prior_mean | yours |" in line for line in out.splitlines())


def test_random_plant_draws_are_symmetric_under_the_sign_of_the_state() -> None:
    """The basis of the prior_mean row: (A, B, C) and (A, -B, -C) are equally likely.

    The prior's raw draws are standard normals; negating the B and C blocks of every
    candidate (a map that preserves their law) yields the plant (A, -B, -C), the same
    candidate picked. With x0 ~ N(0, I) and zero-mean noise, an episode and its mirror
    (x -> -x) have the same y, u and mse_ref: E[x | data] = 0.
    """
    from obsgym.draws import draw

    prior = RandomPlantPrior()  # plants in random coordinates
    n, m, p, K = prior.n, prior.m, prior.p, prior.candidates
    z, u = draw(np.random.default_rng(7), 64, *prior.n_draws())
    flip = z.reshape(64, K, -1).copy()
    flip[:, :, n * n :] *= -1  # the B and C blocks of every candidate
    A, B, C = prior.split(prior.from_draws(z, u))
    A2, B2, C2 = prior.split(prior.from_draws(flip.reshape(64, -1), u))
    np.testing.assert_array_equal(A2, A)
    np.testing.assert_allclose(B2, -B, rtol=1e-12)
    np.testing.assert_allclose(C2, -C, rtol=1e-12)
    assert B.shape == (64, n, m) and C.shape == (64, p, n)


def test_gps_wheel_mismatch_through_env_kwargs() -> None:
    table = score_id("obsgym/GPSWheelEstimate-v0", 8, 10_000, names=["kalman_oracle"],
                     env_kwargs={"scenario": "gps_wheel_mismatch"})  # fmt: skip
    assert table.theta is not None and table.theta.shape == (8, 1)
