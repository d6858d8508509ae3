"""The README's promises: its code runs as written and CI runs its test command."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


@pytest.mark.parametrize("code", _blocks("python"), ids=lambda c: c.splitlines()[0][:40])
def test_python_examples_run(code: str, capsys: pytest.CaptureFixture[str]) -> None:
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    assert capsys.readouterr().out.strip(), "every README example prints its result"


def test_exactly_two_setup_commands_and_ci_runs_the_test_command() -> None:
    commands = [b.strip() for b in _blocks("bash")]
    assert len(commands) == 2, commands
    main_job, tests = commands
    assert main_job.startswith("python3 -m venv") and "torch==2.13.0" in main_job
    assert tests.endswith("python -m pytest -q") and "torch==2.13.0" in tests
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert tests in ci, ".ci/run must run the README's test command verbatim"


# ------------------------------------------------ the values the README promises
def _block_containing(text: str) -> str:
    return next(code for code in _blocks("python") if text in code)


def test_quick_start_earns_about_minus_one(capsys: pytest.CaptureFixture[str]) -> None:
    """The printed mean is -1 within 4 episode-to-episode standard deviations.

    The spread is measured by running the README's own loop on 40 other seeds.
    """
    import gymnasium as gym
    import numpy as np

    code = _block_containing('gain_to_action(info["K_ref"])')
    assert "# about -1" in code
    exec(compile(code, "README.md", "exec"), {"__name__": "readme"})
    printed = float(re.search(r"mean reward (-?[\d.]+)", capsys.readouterr().out).group(1))
    env = gym.make("obsgym/LTIGain-v0")
    means = []
    for seed in range(1, 41):
        _, info = env.reset(seed=seed)
        rewards, done = [], False
        while not done:
            _, reward, terminated, truncated, info = env.step(
                env.unwrapped.gain_to_action(info["K_ref"])
            )
            rewards.append(reward)
            done = terminated or truncated
        means.append(np.mean(rewards))
    sd = float(np.std(means, ddof=1))
    assert abs(float(np.mean(means)) + 1.0) <= 4 * sd / np.sqrt(len(means))
    assert abs(printed + 1.0) <= 4 * sd, (printed, sd)


def test_luenberger_example_gives_the_commented_gain() -> None:
    import numpy as np

    code = _block_containing("luenberger_gain")
    assert "# [[0.9], [0.6]]" in code
    scope: dict[str, object] = {"__name__": "readme"}
    exec(compile(code, "README.md", "exec"), scope)
    np.testing.assert_allclose(scope["L"], [[0.9], [0.6]], rtol=0, atol=1e-12)
    # The scalar Kalman design of the same block, in closed form: the prior variance P
    # solves P = a^2 P r / (P + r) + q; the filter gain is K = P / (P + r), the
    # predictor gain L = a K and the MMSE P r / (P + r).
    a, q, r = 0.9, 0.1, 1.0
    b = r * (1 - a**2) - q
    P = (-b + np.sqrt(b**2 + 4 * q * r)) / 2
    design = scope["design"]
    np.testing.assert_allclose(np.ravel(design.K), [P / (P + r)], rtol=1e-9)
    np.testing.assert_allclose(np.ravel(design.L), [a * P / (P + r)], rtol=1e-9)
    np.testing.assert_allclose(np.ravel(design.mse), [P * r / (P + r)], rtol=1e-9)


@pytest.mark.slow
def test_report_kalman_row_is_0_db_within_its_interval(tmp_path: Path) -> None:
    """The README: the report's tables give MSE in dB against the Kalman reference (0 dB).

    Run as ``obsgym report --quick`` evaluates (its 1000 episodes from the report
    seed), on one of its two ids and without an agent: about 10 s of CPU.
    """
    import json

    from train.evaluation.report import run_report

    assert "Kalman reference (0 dB) with 95% confidence intervals" in " ".join(README.split())
    runs = tmp_path / "runs"
    runs.mkdir()
    report = run_report(
        env_ids=["obsgym/LTIEstimate-v0"],
        runs_dir=runs,
        out_dir=tmp_path / "report",
        n_episodes=1000,
        progress=False,
    )
    results = json.loads((report.parent / "results.json").read_text(encoding="utf-8"))
    kalman = next(r for r in results["results"] if r["estimator"] == "kalman")
    assert kalman["n_episodes"] == 1000
    assert kalman["ci_low_db"] <= 0.0 <= kalman["ci_high_db"], kalman
    assert (
        kalman["ci_high_db"] - kalman["ci_low_db"] < 1.0
    )  # an interval with some width, not [-inf, inf]
    row = next(
        line
        for line in report.read_text(encoding="utf-8").splitlines()
        if line.startswith("| kalman |")
    )
    assert f"{kalman['mse_db']:+.3f}" in row and "reference row" in row


def test_front_page_links_picture_docs_and_extras() -> None:
    """One generated picture, the docs with the command that serves them, every extra."""
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert pictures == ["docs/assets/episode.png"]
    assert (ROOT / pictures[0]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "python docs/gen_figures.py --readme" in README  # the command that draws it
    assert 'pip install -e ".[docs]" && mkdocs serve' in README
    assert (ROOT / "docs" / "index.md").is_file() and "(docs/index.md)" in README
    for extra in ("train", "sweep", "zoo", "docs", "test"):
        assert f'pip install -e ".[{extra}]"' in README, extra
    assert "rl_zoo3" in README.split('".[zoo]"')[1].splitlines()[0]
    assert len(README.splitlines()) < 120, "the README stays a short front page"
