"""A two-seed sweep through Ray (``obsgym sweep``), then the report across seeds.

    python examples/sweep_two_seeds.py [--timesteps N] [--runs-dir DIR]

Runs ``obsgym sweep --env LTIGain-v0 --algo ppo --seeds 0-1`` on an embedded local Ray
(each trial exactly an ``obsgym train`` run), then ``obsgym report --runs-dir`` groups
the two runs and gives their mean and interquartile mean over seeds. Needs the ``sweep``
extra. On a cluster, add ``--address HEAD:6379`` (see the Sweeps page).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from train.cli import main as obsgym


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=100_000)
    parser.add_argument("--runs-dir", type=Path, default=Path("runs_sweep_example"))
    parser.add_argument("--episodes", type=int, default=1000, help="report episodes")
    args = parser.parse_args(argv)
    runs = str(args.runs_dir)
    status = obsgym(
        [
            "sweep",
            "--env",
            "LTIGain-v0",
            "--algo",
            "ppo",
            "--seeds",
            "0-1",
            "--timesteps",
            str(args.timesteps),
            "--runs-dir",
            runs,
            "--name",
            "two_seeds",
            "--no-live",
            "--num-cpus",
            "2",
        ]
    )
    if status != 0:
        raise SystemExit(status)
    out = args.runs_dir / "report"
    status = obsgym(
        [
            "report",
            "--runs-dir",
            runs,
            "--env",
            "LTIGain-v0",
            "--episodes",
            str(args.episodes),
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    if status != 0:
        raise SystemExit(status)
    print(f"report: {out / 'report.md'}")
    return out / "report.md"


if __name__ == "__main__":
    main()
