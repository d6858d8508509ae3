"""Throughput benchmarks (run by hand, not a test): a thin entry point to ``train.bench``.

Usage, from the repository root (with the package installed, ``pip install -e .``,
or with ``PYTHONPATH=.``)::

    python benchmarks/throughput.py [--quick] [--only single,vector,kalman,ppo,memory]

is the same as ``obsgym bench ...``; see ``train/bench.py`` for the options and
``docs/performance.md`` for the figures.
"""

from __future__ import annotations

import sys

from train.bench import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
