"""``train.evaluation.score``: the four estimator forms, the table, the files and the CLI.

Oracles: an estimator that returns zeros scores ``sum ||x||^2 / sum mse_ref`` per episode,
computed here from the episodes; an estimator that is a baseline's own runner scores that
baseline's row exactly; an SB3 policy's row equals its ratios measured by a plain
``gym.make`` loop on the same seeds.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy import stats

from baselines.errors import DimensionError
from obsgym import datasets
from obsgym.reference import available_estimators
from train.cli import main
from train.evaluation.score import EstimatorFormError, estimator_form, score

ENV = "obsgym/LTIEstimate-v0"
N = 12
SEED = 777


def _zero_ratios(env_id: str = ENV) -> np.ndarray:
    data = datasets.episodes(env_id, seed=SEED, n_episodes=N)
    return (data.x**2).sum(axis=(1, 2)) / data.mse_ref.sum(axis=1)


def _db(r: np.ndarray) -> float:
    return float(10 * np.log10(np.mean(r)))


def test_a_callable_on_one_episode_scores_its_closed_form() -> None:
    table = score(lambda y, u, mask: np.zeros((len(y), 2)), ENV, n_episodes=N, seed=SEED)
    expected = _zero_ratios()
    np.testing.assert_allclose(table.row("yours").ratios, expected, rtol=1e-12)
    row, st = table.row("yours"), table.stats("yours")
    assert row.kind == "yours"
    assert row.mse_db == pytest.approx(_db(expected), abs=1e-9)
    # The Student-t interval on the ratio scale, mapped to dB.
    half = stats.t.ppf(0.975, N - 1) * np.std(expected, ddof=1) / np.sqrt(N)
    assert st.ci_high_db == pytest.approx(10 * np.log10(expected.mean() + half), abs=1e-9)
    # Paired differences: the ratio of means against the kalman row's ratios.
    kalman = table.row("kalman").ratios
    assert st.vs_kalman.delta_db == pytest.approx(_db(expected) - _db(kalman), abs=1e-9)
    best = table.best()
    assert st.vs_best.delta_db == pytest.approx(_db(expected) - _db(best.ratios), abs=1e-9)
    assert best is min((r for r in table.rows if r.kind == "baseline"), key=lambda r: r.mse_db)


def test_an_object_with_filter_scores_as_that_baseline() -> None:
    scenario = gym.make(ENV).unwrapped.scenario  # type: ignore[attr-defined]
    runner = available_estimators(scenario)["kalman_ss"].build()
    table = score(runner, ENV, n_episodes=N, seed=SEED, name="mine")
    assert estimator_form(runner) == "filter"
    # The baseline row acts on the env (float32 observations, relative 1e-7): 1e-5 is 100 x.
    np.testing.assert_allclose(table.row("mine").ratios, table.row("kalman_ss").ratios,
                               rtol=1e-5)  # fmt: skip


def test_a_filter_that_takes_one_episode_only_is_run_per_episode() -> None:
    class OneEpisode:
        def filter(self, ys, us, masks):  # type: ignore[no-untyped-def]
            if np.ndim(ys) != 2:
                raise ValueError("one episode at a time")
            return np.zeros((len(ys), 2))

    table = score(OneEpisode(), ENV, n_episodes=N, seed=SEED)
    np.testing.assert_allclose(table.row("yours").ratios, _zero_ratios(), rtol=1e-12)


def test_a_torch_module_gets_batched_tensors() -> None:
    torch = pytest.importorskip("torch")

    class Zero(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.seen: list[tuple[int, ...]] = []
            self.lin = torch.nn.Linear(1, 2)

        def forward(self, y, u, mask):  # type: ignore[no-untyped-def]
            self.seen += [tuple(y.shape), tuple(u.shape), tuple(mask.shape)]
            assert not self.training
            return torch.zeros(y.shape[0], y.shape[1], 2)

    module = Zero()
    table = score(module, ENV, n_episodes=N, seed=SEED)
    assert estimator_form(module) == "torch"
    assert module.training, "the module's training mode is restored"
    assert module.seen == [(N, 200, 1), (N, 200, 1), (N, 200, 1)]
    np.testing.assert_allclose(table.row("yours").ratios, _zero_ratios(), rtol=1e-6)


def test_an_sb3_policy_acts_on_the_env_and_matches_a_plain_loop() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    env_id = "obsgym/LTIGain-v0"
    model = sb3.PPO("MlpPolicy", gym.make(env_id), seed=0, device="cpu")
    for estimator in (model, model.policy):
        assert estimator_form(estimator) == "sb3"
    table = score(model.policy, env_id, n_episodes=3, seed=SEED)
    expected = []
    env = gym.make(env_id)
    for i in range(3):
        obs, info = env.reset(seed=SEED + i)
        err = ref = 0.0
        done = False
        while not done:
            action, _ = model.policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            err += float(np.sum((info["state"] - info["x_hat"]) ** 2))
            ref += float(info["mse_ref"])
            done = terminated or truncated
        expected.append(err / ref)
    np.testing.assert_allclose(table.row("yours").ratios, expected, rtol=1e-6)
    # The baselines are scored on the paired Estimate id's episodes: the same draws.
    assert table.env_id == env_id and table.row("kalman").scored_on == "obsgym/LTIEstimate-v0"


def test_uncertain_ids_get_bounds_and_gap_closed() -> None:
    table = score(None, "MismatchEstimate-v0", n_episodes=N, seed=SEED)
    kalman, oracle = table.row("kalman"), table.row("kalman_oracle")
    assert oracle.kind == "bound" and table.rows[-1].kind == "bound"
    assert table.stats(kalman).gap_closed == pytest.approx(0.0)
    assert table.stats(oracle).gap_closed == pytest.approx(1.0)
    best = table.best()
    assert best is not None and best.kind == "baseline"
    expected = (kalman.mse_db - best.mse_db) / (kalman.mse_db - oracle.mse_db)
    assert table.stats(best).gap_closed == pytest.approx(expected, abs=1e-12)


def test_markdown_csv_and_json(tmp_path: Path) -> None:
    table = score(lambda y, u, m: np.zeros((len(y), 2)), ENV, n_episodes=N, seed=SEED, name="a|b")
    md = str(table)
    assert md == table.to_markdown()
    assert "| a\\|b | yours |" in md and f"{table.row('a|b').mse_db:+.3f}" in md
    assert "Lower is better; 0 dB = " in md
    with table.to_csv(tmp_path / "s.csv").open(encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["estimator"] for r in rows] == [r.name for r in table.rows]
    assert float(rows[0]["mse_db"]) == pytest.approx(table.rows[0].mse_db)
    doc = json.loads(table.to_json(tmp_path / "s.json").read_text(encoding="utf-8"))
    assert doc["env_id"] == ENV and doc["n_episodes"] == N
    assert doc["rows"][0]["best_baseline"] == table.best().name
    assert "delta_kalman_db" not in doc["rows"][1]  # the kalman row against itself


def test_bad_estimators_fail_in_one_clear_error() -> None:
    with pytest.raises(EstimatorFormError, match="estimator must be an object with filter"):
        score(42, ENV, n_episodes=N)
    with pytest.raises(DimensionError, match=r"must return x_hat of shape \(200, 2\)"):
        score(lambda y, u, m: np.zeros(3), ENV, n_episodes=N)
    with pytest.raises(ValueError, match="n_episodes must be an integer >= 2; got 1"):
        score(None, ENV, n_episodes=1)
    with pytest.raises(ValueError, match="name must differ"):
        score(lambda y, u, m: np.zeros((len(y), 2)), ENV, n_episodes=N, name="kalman")
    for bad in (lambda y, u, m: [["a", "b"]] * len(y), lambda y, u, m: [[0.0], [0.0, 1.0]]):
        with pytest.raises(DimensionError, match="must return x_hat as an array of numbers"):
            score(bad, ENV, n_episodes=N)


def test_a_torch_module_returning_a_tuple_is_one_clear_error() -> None:
    torch = pytest.importorskip("torch")

    class Pair(torch.nn.Module):
        def forward(self, y, u, mask):  # type: ignore[no-untyped-def]
            return torch.zeros(y.shape[0], y.shape[1], 2), None

    with pytest.raises(DimensionError, match=r"must return a tensor x_hat .* or the tuple "
                       r"\(x_hat, P\); got a tuple"):  # fmt: skip
        score(Pair(), ENV, n_episodes=N)


def test_cli_scores_a_file_estimator(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    est = tmp_path / "my_estimator.py"
    est.write_text(
        "import numpy as np\n\ndef zeros(y, u, mask):\n    return np.zeros((len(y), 2))\n",
        encoding="utf-8",
    )
    out = tmp_path / "out"
    argv = ["score", "--estimator", f"{est}:zeros", "--env", "LTIEstimate-v0"]
    argv += ["--episodes", str(N), "--seed", str(SEED), "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"{_db(_zero_ratios()):+.3f}" in printed
    assert {p.name for p in out.iterdir()} == {"score.md", "score.csv", "score.json"}


@pytest.mark.parametrize(
    ("target", "message"),
    [
        ("nocolon", "must be module:attr"),
        ("no_such_module_xyz:f", "cannot be imported"),
        ("numpy:no_such_attr", "has no attribute"),
        ("missing.py:f", "does not exist"),
        ("..:f", "absolute, dotted module name"),
        (".mod:f", "absolute, dotted module name"),
    ],
)
def test_cli_bad_estimator_is_one_line(
    target: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["score", "--estimator", target, "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def _never(*args, **kwargs):  # type: ignore[no-untyped-def]
    raise AssertionError("scored before the arguments were checked")


def test_cli_refuses_before_scoring(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """A baseline's name, an absurd episode count: one line, exit 1, and no episode scored."""
    import train.evaluation.score as score_module

    monkeypatch.setattr(score_module, "score_id", _never)
    est = tmp_path / "my_estimator.py"
    est.write_text("def f(y, u, mask):\n    return None\n", encoding="utf-8")
    for argv, code, message in (
        (["--estimator", f"{est}:f", "--name", "kalman"], 2, "--name must differ from the base"),
        (["--episodes", "1e9"], 1, "--episodes must fit in memory: 1000000000 episodes"),
    ):
        assert main(["score", "--env", "LTIEstimate-v0", *argv]) == code
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err


def test_cli_bad_estimator_output_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    est = tmp_path / "my_estimator.py"
    est.write_text("def f(y, u, mask):\n    return ['x'] * len(y)\n", encoding="utf-8")
    assert main(["score", "--estimator", f"{est}:f", "--episodes", "2"]) == 1
    err = capsys.readouterr().err
    assert "must return x_hat as an array of numbers" in err and len(err.strip().splitlines()) == 1
