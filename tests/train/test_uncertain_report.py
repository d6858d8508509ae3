"""Report sections of ids with unknowns: dB vs the clairvoyant bound, gap closed, plot."""

from __future__ import annotations

import numpy as np
import pytest

from obsgym.uncertain import RandomPlantPrior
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


def test_window_ratios_sum_errors_and_references_over_the_window() -> None:
    import pytest

    from train.evaluation.uncertain_report import window_ratios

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
    from train.evaluation.uncertain_report import uncertain_scenario

    env_id, n = "obsgym/RandomPlantEstimate-v1", 12
    full = evaluate_uncertain(env_id, n, seed=10_000, names=["kalman_oracle"])
    also = evaluate_uncertain(env_id, n, 10_000, names=["kalman_oracle"], steps=(0, 200))
    np.testing.assert_array_equal(full.rows[0].ratios, also.rows[0].ratios)
    late = evaluate_uncertain(env_id, n, 10_000, names=["kalman_oracle"], steps=(100, 200))
    sc = uncertain_scenario(env_id)
    ep = training_episodes(sc, n, 10_000)
    mse = make_problem(sc).references(ep).mse
    e2 = ((ep.x - oracle_estimates(sc, ep)) ** 2).sum(axis=2)
    np.testing.assert_allclose(
        late.rows[0].ratios, e2[:, 100:].sum(axis=1) / mse[:, 100:].sum(axis=1), rtol=1e-12
    )
    assert not np.allclose(late.rows[0].ratios, full.rows[0].ratios)
    text = "\n".join(uncertain_section(late, tmp_path))
    assert "Scored over steps 100..199 of each episode only" in text
    assert (tmp_path / "theta_RandomPlantEstimate-v1_steps100-199.png").is_file()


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
    assert "**Scored over steps 100..199 of each episode only**" in out
    label = f"gru ({run.run_dir.name})"
    rows = [line for line in out.splitlines() if line.startswith(f"| {label} |")]
    # two tables, then paired against the bound, rls_kalman, joint_ekf, window_ls, prior_mean
    assert len(rows) == 2 + 5
    assert any("| prior_mean | reference |" in line for line in out.splitlines())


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
