"""An uncertain id's baselines and trained models scored over a window of steps (default: 2nd half).

Usage::

    python research/window_scores.py obsgym/RandomPlantEstimate-v1 \\
        --model runs/obsgym_RandomPlantEstimate-v1/gru_0_<time> --episodes 1000

On RandomPlant an in-context estimator starts each episode knowing nothing of
its plant; this scores it over the **second half** of each episode, where
it has had the first half to learn. This prints, for the report episodes
(``reset(seed=10000 + i)``, the ones ``obsgym report`` uses), the table of
:func:`train.evaluation.render.score_table` twice: over every
step, then over steps ``from_step..T-1`` only (``--from-step``, default
``T // 2``), per-episode ratios from
:func:`train.evaluation.engine.window_ratios`. Baselines run at array
level, the models through the env (:func:`train.evaluation.evaluate.evaluate_run`,
the rollout code of the report), on the same episodes (checked by the engine); the row
``prior_mean`` is the estimate ``x_hat[k] = x0_mean`` that uses no data. Then, for each
model, paired 95% CIs (ratio estimator, :func:`train.sb3.rollout.paired_db`)
against every other row over the window. Plots go to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from train.config import REPORT_SEED
from train.evaluation.engine import Candidate, score_id, uncertain_scenario
from train.evaluation.evaluate import agent_candidate, load_run
from train.evaluation.render import score_table, theta_plot
from train.sb3.rollout import paired_db

PRIOR_MEAN = "prior_mean"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env_id")
    parser.add_argument("--model", nargs="*", default=[], help="trained run folders")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=REPORT_SEED)
    parser.add_argument("--from-step", type=int, default=None, help="first scored step (T // 2)")
    parser.add_argument("--checkpoint", choices=("final", "best"), default="final")
    parser.add_argument("--out", default="reports/window_scores")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = uncertain_scenario(args.env_id)
    if sc is None:
        parser.error(f"env_id must be an id with unknowns theta; got {args.env_id!r}")
    T = int(sc.horizon)
    window = (T // 2 if args.from_step is None else args.from_step, T)
    # The prior mean as the estimate (x_hat[k] = x0_mean, no data used): the score of an
    # estimator that learned nothing. On RandomPlantEstimate-v0 the plant's law is symmetric
    # under x -> -x, so it is also the Bayes-optimal estimate there; on v1
    # (observability form) the data identify the state and a good estimator beats it.
    prior = Candidate(PRIOR_MEAN, "yours", "x_hat[k] = x0_mean, the prior mean (no data)",
                      lambda eps: np.broadcast_to(sc.plant.x0_mean, eps.data.x.shape))  # fmt: skip
    models = [agent_candidate(load_run(Path(p), args.checkpoint)) for p in args.model]
    tables = [score_id(args.env_id, args.episodes, args.seed, candidates=[prior, *models],
                       steps=steps) for steps in (None, window)]  # fmt: skip
    for table in tables:
        print(score_table(table))
        theta_plot(table, out)
    table = tables[1]
    print(f"Paired over steps {window[0]}..{window[1] - 1} (Δ dB = model vs row, 95% CI):\n")
    print("| model | vs | Δ dB | 95% CI |")
    print("| --- | --- | --- | --- |")
    for model in (r for r in table.rows if r.kind == "agent"):
        label = model.name
        for row in table.rows:
            if row is model:
                continue
            d = paired_db(model.ratios, row.ratios)
            print(
                f"| {label} | {row.name} | {d['delta_db']:+.3f} | "
                f"[{d['ci_low_db']:+.3f}, {d['ci_high_db']:+.3f}] |"
            )


if __name__ == "__main__":
    main()
