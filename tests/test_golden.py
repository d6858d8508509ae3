"""Golden episodes: the same seed gives the same episode, and every baseline the same
estimates, as when ``tests/golden/episodes.npz`` was recorded.

The recording (``tests/golden/record.py``) covers every registered id: one whole episode
of ``gym.make`` under a fixed action sequence (observations, rewards, flags, every
numeric ``info`` entry), twelve steps of the native vector env, and every implementable
baseline's estimates on four dataset episodes. On the platform the data were recorded on
(same CPU kernel of the BLAS, same numpy and scipy) the comparison is bitwise. Elsewhere a
different BLAS kernel may round differently, so floats are compared to 1e-9 relative;
integers, booleans, shapes, dtypes and the set of entries stay exact everywhere.
Regenerate with ``python tests/golden/make_golden.py`` only for an intended change.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from tests.golden.record import platform_fingerprint, record_all

GOLDEN = Path(__file__).parent / "golden" / "episodes.npz"


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(GOLDEN, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with threadpool_limits(limits=1, user_api="blas"):
        return record_all()


def _ids(arrays: dict[str, np.ndarray]) -> list[str]:
    return sorted({k.split("|")[0] for k in arrays if "|" in k})


def test_the_same_entries_are_recorded(
    golden: dict[str, np.ndarray], recorded: dict[str, np.ndarray]
) -> None:
    expected = {k for k in golden if "|" in k}
    missing, new = sorted(expected - set(recorded)), sorted(set(recorded) - expected)
    assert not missing and not new, f"missing {missing[:5]}, new {new[:5]}"


def test_every_registered_id_is_covered(golden: dict[str, np.ndarray]) -> None:
    from obsgym.registration import env_ids

    assert _ids(golden) == sorted(env_ids())


def test_episodes_and_estimates_are_unchanged(
    golden: dict[str, np.ndarray], recorded: dict[str, np.ndarray]
) -> None:
    bitwise = str(golden["__platform__"]) == platform_fingerprint()
    changed = []
    for key in sorted(k for k in golden if "|" in k and k in recorded):
        a, b = golden[key], recorded[key]
        if a.shape != b.shape or a.dtype != b.dtype:
            changed.append(f"{key}: {a.dtype}{a.shape} -> {b.dtype}{b.shape}")
        elif bitwise or a.dtype.kind != "f":
            if not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
                diff = np.nanmax(np.abs(a.astype(float) - b.astype(float)))
                changed.append(f"{key}: max |diff| {diff:.3g}")
        elif not np.allclose(a, b, rtol=1e-9, atol=1e-12, equal_nan=True):
            changed.append(f"{key}: max |diff| {np.nanmax(np.abs(a - b)):.3g}")
    assert not changed, f"{len(changed)} entries changed:\n" + "\n".join(changed[:20])
