"""Every baseline of an id with unknowns on seeded report episodes: dB vs the clairvoyant bound.

Usage::

    python research/uncertain_table.py obsgym/MismatchEstimate-v0 --episodes 1000
    python research/uncertain_table.py obsgym/GPSWheelEstimate-v0 --scenario gps_wheel_mismatch

Prints the Markdown table of :func:`train.evaluation.render.score_table`
(episodes ``reset(seed=10000 + i)``; design and run times in seconds, measured in this
run) and writes the MSE-against-theta plot to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from train.config import REPORT_SEED
from train.evaluation.engine import score_id
from train.evaluation.render import score_table, theta_plot


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env_id")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=REPORT_SEED)
    parser.add_argument("--scenario", default=None, help="scenario preset replacing the id's")
    parser.add_argument("--out", default="reports/uncertain")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    kwargs = {"scenario": args.scenario} if args.scenario else None
    scores = score_id(args.env_id, args.episodes, args.seed, env_kwargs=kwargs)
    print(score_table(scores))
    print(f"![theta]({theta_plot(scores, out)})")


if __name__ == "__main__":
    main()
