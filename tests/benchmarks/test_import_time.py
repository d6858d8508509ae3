"""``benchmarks/import_time.py`` runs and prints its two target lines (never timed here:
figures are the benchmark's business), and reports what each import loaded."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

_PATH = Path(__file__).parents[2] / "benchmarks" / "import_time.py"
_SPEC = importlib.util.spec_from_file_location("import_time", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
bench = importlib.util.module_from_spec(_SPEC)
sys.modules[_SPEC.name] = bench
_SPEC.loader.exec_module(bench)


def test_one_round_prints_both_targets_and_what_was_loaded(capsys) -> None:
    assert bench.main(["--rounds", "1"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"import obsgym - import gymnasium: [+-]\d+\.\d+ s \(target <= 0\.3 s: ", out)
    assert re.search(r"import baselines: \d+\.\d+ s, ratio to import gymnasium \d+\.\d+ ", out)
    assert "loaded by import obsgym: none " in out
    assert "loaded by import baselines: none " in out


def test_a_heavy_import_is_reported() -> None:
    """The child's report names a heavy module when the import loads it."""
    seconds, loaded = bench.time_import("baselines.hinf", dict(bench.os.environ))
    assert seconds > 0 and "cvxpy" in loaded
