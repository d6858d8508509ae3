"""``obsgym sweep`` against the same runs in sequence (run by hand).

Runs, back to back on this machine and in this order:

1. ``obsgym train --algo ppo --env <id> --seed s`` for every seed, one after the
   other (each a fresh process, as a user would type them);
2. ``obsgym sweep --env <id> --algo ppo --seeds <seeds>`` on the embedded local Ray
   (one CPU and one torch thread per trial, as shipped), Ray's start-up included;

then prints both wall times, their ratio (target: at most 0.6 for 4 seeds on 2
cores), whether every seed's final validation dB and evaluation history are
equal between the two, and ``uptime`` before, between and after (the machine
may be shared: the load average says by how much).

Usage, from the repository root::

    python benchmarks/sweep_speedup.py [--id LTIGain-v0] [--seeds 0-3] [--timesteps N]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "uptime unavailable"


def _obsgym(*args: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "train.cli", *args], check=True)
    return time.perf_counter() - t0


def _finals(runs: Path) -> dict[int, tuple[float, list[float]]]:
    out = {}
    for result in sorted(runs.glob("*/*/result.json")):
        cfg = (result.parent / "config.yml").read_text()
        seed = next(int(ln.split(":")[1]) for ln in cfg.splitlines() if ln.startswith("seed:"))
        final = json.loads(result.read_text())["final_validation"]["mse_db"]
        hist = json.loads((result.parent / "eval_history.json").read_text())
        out[seed] = (final, [r["mse_db"] for r in hist])
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--id", default="LTIGain-v0")
    p.add_argument("--seeds", default="0-3")
    p.add_argument("--timesteps", type=int, default=None, help="default: the shipped budget")
    p.add_argument("--keep", default=None, help="keep the runs in this folder")
    args = p.parse_args(argv)
    from train.sweep.grid import parse_seeds

    seeds = parse_seeds([args.seeds])
    budget = ["--timesteps", str(args.timesteps)] if args.timesteps else []
    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="sweep_bench_"))
    seq_dir, sweep_dir = root / "sequential", root / "sweep"
    print(f"before:     {_uptime()}", flush=True)
    t_seq = 0.0
    for s in seeds:
        t_seq += _obsgym(
            "train", "--algo", "ppo", "--env", args.id, "--seed", str(s), *budget,
            "--runs-dir", str(seq_dir), "--no-progress",
        )  # fmt: skip
    print(f"sequential: {_uptime()}", flush=True)
    t_sweep = _obsgym(
        "sweep", "--env", args.id, "--algo", "ppo", "--seeds", args.seeds, *budget,
        "--runs-dir", str(sweep_dir), "--name", "bench", "--no-live",
    )  # fmt: skip
    print(f"after:      {_uptime()}", flush=True)
    a, b = _finals(seq_dir), _finals(sweep_dir)
    equal = sorted(a) == sorted(b) == list(seeds) and all(a[s] == b[s] for s in seeds)
    print(
        f"\n{len(seeds)} runs of ppo on {args.id} "
        f"({'shipped budget' if not budget else f'{args.timesteps} steps'}):\n"
        f"  sequential `obsgym train` x{len(seeds)}: {t_seq:8.1f} s\n"
        f"  `obsgym sweep` (embedded Ray):   {t_sweep:8.1f} s\n"
        f"  ratio sweep / sequential:        {t_sweep / t_seq:8.3f}  (target <= 0.6)\n"
        f"  final validation dB and histories equal for every seed: {equal}"
    )
    for s in seeds:
        print(f"    seed {s}: sequential {a[s][0]:+.4f} dB, sweep {b[s][0]:+.4f} dB")
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
