"""Record the golden episodes that ``tests/test_golden.py`` compares against.

Run from the repository root (one BLAS thread, as the test runs)::

    OPENBLAS_NUM_THREADS=1 python tests/golden/make_golden.py

It writes ``tests/golden/episodes.npz``: for every registered id, one whole episode of
``gym.make(id)`` seeded 7 under a fixed action sequence (observations, rewards, flags
and every numeric ``info`` entry), a few steps of its native vector env, and the
estimates of every implementable baseline on four dataset episodes. Regenerate it only
when a change of behaviour is intended, and say so in the commit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parent.parent))

from tests.golden.record import platform_fingerprint, record_all  # noqa: E402

if __name__ == "__main__":
    arrays = record_all()
    arrays["__platform__"] = np.array(platform_fingerprint())
    np.savez_compressed(HERE / "episodes.npz", **arrays)
    print(f"{len(arrays)} arrays -> {HERE / 'episodes.npz'}")
