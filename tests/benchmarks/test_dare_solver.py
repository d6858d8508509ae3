"""``benchmarks/dare_solver.py``: both solvers give the stabilising solution; it runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_PATH = Path(__file__).parents[2] / "benchmarks" / "dare_solver.py"
_SPEC = importlib.util.spec_from_file_location("dare_solver", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
ds = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(ds)


def test_solvers_agree_on_both_plant_classes():
    rng = np.random.default_rng(1)
    for radii in ((0.5, 0.95), (1.05, 1.5)):
        for A, C, W, R in ds.random_plants(rng, 2, radii):
            P_scipy, P_sda = ds.scipy_dare(A, C, W, R), ds.sda_dare(A, C, W, R)
            assert ds.residual(A, C, W, R, P_sda) < 1e-11
            np.testing.assert_allclose(P_sda, P_scipy, rtol=1e-8, atol=1e-10)
            # The stabilising solution: A - L C is Schur.
            PCt = P_sda @ C.T
            L = A @ np.linalg.solve(C @ PCt + R, PCt.T).T
            assert np.max(np.abs(np.linalg.eigvals(A - L @ C))) < 1.0


def test_script_prints_both_classes_and_ratios(capsys):
    ds.main(["--plants", "1", "--repeats", "1"])
    out = capsys.readouterr().out
    for word in ("stable", "unstable", "sda/scipy", "design/dlqe"):
        assert word in out
