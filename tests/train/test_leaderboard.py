"""``obsgym leaderboard`` from tiny runs: every registered id, every row of its data on the page.

Two PPO seeds on LTIGain-v0 (one found through a sweep's records, one under
--runs-dir) and one GRU on LTIEstimate-v0, a few hundred steps each; two
report episodes per id. The learned rows are cross-checked against
``obsgym report`` on the same episodes and against the IQM of the seeds.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import obsgym
from train.cli import main
from train.errors import ConfigError
from train.evaluation.aggregate import iqm, stratified_bootstrap_ci
from train.evaluation.engine import score_id
from train.evaluation.evaluate import agent_candidate
from train.evaluation.improvement import verdict
from train.evaluation.leaderboard import episode_ratios, page_markdown, read_leaderboard
from train.evaluation.render import fmt
from train.evaluation.report import run_report
from train.evaluation.runs import load_run
from train.io import slug
from train.runs.config import resolve_run_config
from train.sb3.train import train_run
from train.supervised.train import train_run as train_supervised
from train.sweep.grid import expand, spec_from_flags
from train.sweep.records import DONE, SweepRecords

pytestmark = pytest.mark.slow

MSE = "train.sb3.zoo_callback.ZooMSEEvalCallback"
PPO = {"n_steps": 64, "batch_size": 64, "n_epochs": 1,
       "callback": [{MSE: {"n_eval_episodes": 2, "eval_freq": 0}}]}  # fmt: skip
GRU = {"n_train_episodes": 4, "batch_size": 2, "n_eval_episodes": 2, "eval_freq": 400,
       "hidden_size": 8}  # fmt: skip
EPISODES = 2


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("lb")
    runs, other = root / "runs", root / "other"
    ppo = [
        train_run(
            resolve_run_config("ppo", "LTIGain-v0", timesteps=512, seed=s, hyperparams=PPO),
            runs if s == 0 else other,
            progress=False,
        ).run_dir
        for s in (0, 1)
    ]
    gru = train_supervised(
        resolve_run_config("gru", "LTIEstimate-v0", timesteps=400, seed=0, hyperparams=GRU),
        runs,
        progress=False,
    ).run_dir
    # the seed-1 run is found through the records of a sweep (no Ray needed to read them)
    spec = spec_from_flags(["LTIGain-v0"], ["ppo"], ["1"], runs_dir=str(other), name="s")
    rec = SweepRecords.create(other / "sweeps" / "s", spec.to_dict())
    (trial,) = expand(spec)
    rec.update(trial.trial_id, state=DONE, run_dir=str(ppo[1]))
    return {"root": root, "runs": runs, "sweep": rec.sweep_dir, "ppo0": ppo[0], "ppo1": ppo[1],
            "gru": gru}  # fmt: skip


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _section(page: str, env_id: str) -> str:
    start = page.index(f"## {env_id}\n")
    nxt = page.find("\n## ", start + 1)
    return page[start : nxt if nxt >= 0 else len(page)]


def test_leaderboard_names_every_id_and_every_row(
    tiny: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    out = tiny["root"] / "docs"
    argv = ["leaderboard", "--runs-dir", str(tiny["runs"]), "--sweep", str(tiny["sweep"]),
            "--episodes", str(EPISODES), "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    page = (out / "leaderboard.md").read_text(encoding="utf-8")
    rows = _rows(out / "leaderboard" / "leaderboard.csv")
    data = json.loads((out / "leaderboard" / "leaderboard.json").read_text())
    ids = obsgym.env_ids()
    assert data["ids"] == list(ids) and len(data["rows"]) == len(rows)
    for env_id in ids:
        assert f"## {env_id}\n" in page
        assert (out / "leaderboard" / f"{slug(env_id)}.png").stat().st_size > 1000
        assert any(r["env_id"] == env_id and r["kind"] == "baseline" for r in rows), env_id
    for r in rows:  # every row of the data is a line of its id's table, with its numbers
        section = _section(page, r["env_id"])
        entry = re.escape(r["entry"].replace("[", "\\[").replace("]", "\\]"))
        db = fmt(float(r["mse_db"]))
        assert re.search(rf"^\| {entry} \| {r['kind']} \| {re.escape(db)} \|", section, re.M), r
    # every row with a covariance has its consistency line, and its id its NEES plot
    for r in rows:
        section = _section(page, r["env_id"])
        entry = re.escape(r["entry"].replace("[", "\\[").replace("]", "\\]"))
        line = re.search(rf"^\| {entry} \| [0-9.]+ \[[0-9.]+, [0-9.]+\] \|", section, re.M)
        has = r["anees"] != "nan"
        assert bool(line) == has, r
        if has:
            assert f"{float(r['anees']):.3f}" in line.group(0) and r["anees_verdict"] in section
            chart = out / "leaderboard" / f"{slug(r['env_id'])}_nees.png"
            assert chart.stat().st_size > 1000 and f"]({'leaderboard/' + chart.name})" in section
    assert {r["entry"] for r in rows if r["anees"] != "nan"} >= {"kalman", "kalman_oracle"}
    assert all(r["anees"] == "nan" for r in rows if r["kind"] == "learned" or
               r["entry"] in ("mcv", "window_ls"))  # fmt: skip
    # the machine, the commit, the date and the exact command
    assert "obsgym " + " ".join(argv) in page
    assert re.search(r"- commit: `([0-9a-f]{40}|unknown)", page)
    assert re.search(r"- machine: .*\d+ core\(s\)", page) and re.search(r"- date: \d{4}-", page)
    # on two episodes no nominal filter's gap to the clairvoyant one is significant: no
    # gap closed anywhere (the engine's tests check it where it is); the bounds are bounds
    for env_id in ids:
        mine = {r["entry"]: r for r in rows if r["env_id"] == env_id}
        assert all(r["gap_closed"] == "nan" for r in mine.values())
        assert "| gap closed |" not in _section(page, env_id)
        for bound in ("kalman_oracle", "bayes"):
            assert mine.get(bound, {"kind": "bound"})["kind"] == "bound"
    assert "lower is better" in capsys.readouterr().out


def test_learned_rows_are_report_numbers_aggregated_over_seeds(tiny: dict[str, Path]) -> None:
    out = tiny["root"] / "docs"
    data = json.loads((out / "leaderboard" / "leaderboard.json").read_text())
    learned = [r for r in data["rows"] if r["kind"] == "learned"]
    assert {(r["env_id"], r["entry"].split(" ")[0], r["n_seeds"]) for r in learned} == {
        ("obsgym/LTIGain-v0", "ppo", 2),
        ("obsgym/LTIEstimate-v0", "gru", 1),
    }
    ppo = next(r for r in learned if r["entry"].startswith("ppo"))
    gru = next(r for r in learned if r["entry"].startswith("gru"))
    # each seed's dB is what `obsgym report` gives that run on the same episodes
    rep = run_report(
        ["LTIGain-v0", "LTIEstimate-v0"], models=[str(tiny["ppo0"]), str(tiny["ppo1"]),
        str(tiny["gru"])], out_dir=tiny["root"] / "report", n_episodes=EPISODES, progress=False,
    )  # fmt: skip
    reported = json.loads((rep.parent / "results.json").read_text())
    by_label = {(r["env_id"], r["estimator"]): r["mse_db"] for r in reported["results"]}
    want = [
        by_label[("obsgym/LTIGain-v0", f"ppo ({d.name})")] for d in (tiny["ppo0"], tiny["ppo1"])
    ]
    assert ppo["seeds"] == [0, 1] and ppo["seed_mse_db"] == pytest.approx(want, rel=1e-12)
    assert gru["seed_mse_db"] == pytest.approx(
        [by_label[("obsgym/LTIEstimate-v0", f"gru ({tiny['gru'].name})")]], rel=1e-12
    )
    # the entry is the IQM of its seeds with the stratified-bootstrap interval
    assert ppo["mse_db"] == pytest.approx(float(iqm(np.array(want))), rel=1e-12)
    lo, hi, _ = stratified_bootstrap_ci(np.array(want), iqm)
    assert (ppo["ci_low_db"], ppo["ci_high_db"]) == pytest.approx((lo, hi), rel=1e-12)
    assert gru["ci_low_db"] is None and gru["ci_high_db"] is None  # one seed: no interval
    times = [json.loads((d / "result.json").read_text())["train_time_s"]
             for d in (tiny["ppo0"], tiny["ppo1"])]  # fmt: skip
    assert ppo["train_time_s"] == pytest.approx(float(np.mean(times)))
    assert math.isfinite(gru["train_time_s"])


def test_the_answer_row_is_its_closed_form(tiny: dict[str, Path]) -> None:
    """Bound, best classical, best learned and P(learned better) from the engine's rows."""
    out = tiny["root"] / "docs"
    data = json.loads((out / "leaderboard" / "leaderboard.json").read_text())
    page = (out / "leaderboard.md").read_text(encoding="utf-8")
    answers = {a["env_id"]: a for a in data["answers"]}
    assert list(answers) == data["ids"]
    a = answers["obsgym/LTIGain-v0"]
    rows = [r for r in data["rows"] if r["env_id"] == "obsgym/LTIGain-v0"]
    baselines = [r for r in rows if r["kind"] == "baseline"]
    best = min(baselines, key=lambda r: r["mse_db"])
    (ppo,) = [r for r in rows if r["kind"] == "learned"]
    assert (a["classical"], a["classical_db"]) == (best["entry"], best["mse_db"])
    assert (a["learned"], a["learned_db"], a["n_seeds"]) == (ppo["entry"], ppo["mse_db"], 2)
    # P(learned better): the paired win rate of the two seeds' episodes, ties counted half
    runs = [load_run(tiny["ppo0"]), load_run(tiny["ppo1"])]
    scores = score_id("LTIGain-v0", EPISODES, candidates=[agent_candidate(r) for r in runs],
                      names=[best["entry"]])  # fmt: skip
    learned = np.stack([r.ratios for r in scores.rows if r.kind == "agent"])
    classical = scores.find(best["entry"]).ratios
    wins = (learned < classical) + 0.5 * (learned == classical)
    assert a["p_improvement"] == pytest.approx(float(wins.mean()), abs=1e-12)
    assert a["p_low"] <= a["p_improvement"] <= a["p_high"]
    assert a["verdict"] == verdict(a["p_low"], a["p_high"])
    assert a["bound"] == "mse_ref" or a["bound_db"] <= a["classical_db"]
    assert answers["obsgym/LTIEstimate-v0"]["n_seeds"] == 1
    assert answers["obsgym/OutlierGain-v0"]["verdict"] == "no learned entry"
    # on the page: the summary table (one line per id) above the sections, and the profile
    summary = page[page.index("## Does a learned estimator"):page.index("## obsgym/")]
    assert all(f"| {env_id} |" in summary for env_id in data["ids"])
    assert (out / "leaderboard" / "profile.png").stat().st_size > 1000
    assert "](leaderboard/profile.png)" in summary


def test_the_page_and_its_episodes_read_back_from_its_data(tiny: dict[str, Path]) -> None:
    out = tiny["root"] / "docs"
    data = out / "leaderboard" / "leaderboard.json"
    board = read_leaderboard(data)
    assert page_markdown(board) == (out / "leaderboard.md").read_text(encoding="utf-8")
    ratios = episode_ratios(board)
    assert set(ratios) == set(board.ids)
    # the NEES curves of the rows with a covariance come back with the board
    with_cov = {(r.env_id, r.entry) for r in board.rows if r.has_covariance}
    assert {(e, row) for e, row, _ in board.nees} == with_cov and with_cov
    for env_id, row, curve in board.nees:
        entry = next(r for r in board.rows if (r.env_id, r.entry) == (env_id, row))
        assert curve.shape[0] == 3 and np.all(curve[1] <= curve[2])
        # the ANEES is the mean of the per-step curve (every step has N n dof)
        assert np.mean(curve[0]) == pytest.approx(entry.anees, rel=1e-9)
    for r in board.rows:
        got = [ratios[r.env_id][run] for run in r.runs] if r.runs else [ratios[r.env_id][r.entry]]
        dbs = [10 * np.log10(np.mean(v)) if np.all(np.isfinite(v)) else np.inf for v in got]
        assert all(v.shape == (EPISODES,) for v in got)
        want = r.seed_mse_db if r.runs else (r.mse_db,)
        assert dbs == pytest.approx(list(want), abs=1e-9), (r.env_id, r.entry)
    # a damaged file is one line naming it and what is wrong
    doc = json.loads(data.read_text(encoding="utf-8"))
    for damage, message in (
        (lambda d: d.pop("rows"), "must have the keys rows"),
        (lambda d: d["rows"][0].pop("mse_db"), "must have the key 'mse_db'"),
        (lambda d: d["rows"][0].update(mse_db="high"), "mse_db must be of type float"),
        (lambda d: d["episodes"].update(file="gone.npz"), "per-episode ratios"),
    ):
        bad = json.loads(json.dumps(doc))
        damage(bad)
        copy = tiny["root"] / "damaged" / "leaderboard.json"
        copy.parent.mkdir(exist_ok=True)
        shutil.copy(data.parent / "episodes.npz", copy.parent / "episodes.npz")
        copy.write_text(json.dumps(bad), encoding="utf-8")
        with pytest.raises(ConfigError, match=re.escape(message)) as err:
            read_leaderboard(copy)
        assert "\n" not in str(err.value) and str(copy) in str(err.value)
    (tiny["root"] / "damaged" / "leaderboard.json").write_text("{", encoding="utf-8")
    with pytest.raises(ConfigError, match="readable JSON file"):
        read_leaderboard(tiny["root"] / "damaged" / "leaderboard.json")


def test_bad_inputs_are_one_line(tiny: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    for argv, message in (
        (["--runs-dir", str(tiny["root"] / "nope")], "--runs-dir must be an existing folder"),
        (["--sweep", str(tiny["runs"])], "--sweep must name a sweep folder"),
        (["--env", "LTIGian-v0"], "unknown env id 'LTIGian-v0'"),
        (["--name", ".."], "name must be a folder name"),
        (["--episodes", "1"], "--episodes"),
        (["--episodes", "1e9", "--env", "LTIGain-v0"], "--episodes must fit in memory"),
    ):
        code = main(["leaderboard", *argv, "--out", str(tiny["root"] / "bad")])
        err = capsys.readouterr().err.strip()
        assert code in (1, 2) and len(err.splitlines()) == 1 and message in err, err
    assert not (tiny["root"] / "bad").exists()


def test_the_default_folder_is_not_docs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["leaderboard", "--env", "LTIEstimate-v0", "--episodes", "2", "--no-progress"]
    assert main(argv) == 0
    assert (tmp_path / "leaderboard" / "leaderboard.md").is_file()
    assert not (tmp_path / "docs").exists()


def test_crafted_sweep_trials_and_train_times_are_refused(
    tiny: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """A trial whose run_dir climbs out of the sweep's runs folder is never read; a
    train_time_s of +-1e308 is shown as unknown, with a note, never as a 300-digit time."""
    root = tiny["root"]
    outside = root / "elsewhere" / "run"
    shutil.copytree(tiny["gru"], outside)
    inside = tiny["runs"] / "odd_time"
    shutil.copytree(tiny["ppo0"], inside)
    result = json.loads((inside / "result.json").read_text())
    (inside / "result.json").write_text(json.dumps({**result, "train_time_s": 1e308}))
    spec = spec_from_flags(["LTIGain-v0"], ["ppo"], ["0"], runs_dir=str(tiny["runs"]), name="c")
    rec = SweepRecords.create(tiny["runs"] / "sweeps" / "c", spec.to_dict())
    (trial,) = expand(spec)
    rec.update(trial.trial_id, state=DONE, run_dir=str(outside))  # ../../../elsewhere/run
    assert json.loads((rec.sweep_dir / "trials.json").read_text())[trial.trial_id][
        "run_dir"].startswith("../../../")  # fmt: skip
    out = root / "crafted"
    argv = ["leaderboard", "--env", "LTIGain-v0", "LTIEstimate-v0", "--episodes", "2",
            "--sweep", str(rec.sweep_dir), "--runs-dir", str(inside), "--out", str(out),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    err = capsys.readouterr().err
    assert "its run_dir must lie under" in err and "train_time_s of result.json must be" in err
    data = json.loads((out / "leaderboard" / "leaderboard.json").read_text())
    assert not any(str(outside) in " ".join(r["runs"]) for r in data["rows"])
    (ppo,) = [r for r in data["rows"] if r["kind"] == "learned"]
    assert ppo["train_time_s"] is None and ppo["n_seeds"] == 1
    page = (out / "leaderboard.md").read_text()
    # the training-time column: the last cell of each id table (the tables headed "| entry |")
    tables = re.findall(r"^\| entry \|.*\n(?:\|.*\n)+", page, re.M)
    table = [line for block in tables for line in block.splitlines()[2:]]
    assert table and not any(re.search(r"\d{20}|-\d", line.split(" | ")[-1]) for line in table)
    assert "shown as unknown" in page
