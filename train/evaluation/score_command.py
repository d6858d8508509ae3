"""The work of ``obsgym score`` (its options: :mod:`train.commands.scoring`).

``--estimator module:attr`` (or ``path/to/file.py:attr``) names the estimator in one of
the four forms of :func:`train.evaluation.score.score`; without it only the baselines
and bounds are scored. The table is printed as Markdown; ``--out DIR`` also writes
``score.md``, ``score.csv`` and ``score.json``.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Any

from train.config import CLIError
from train.evaluation.score import score

__all__ = ["load_estimator", "run"]


def load_estimator(target: str) -> Any:
    """The object ``module:attr`` (``attr`` may be dotted) or ``file.py:attr`` names.

    Naming a module imports it, which runs its code: name only your own modules.

    Parameters
    ----------
    target : str
        ``module:attr`` or ``path/to/file.py:attr``.

    Raises
    ------
    CLIError
        If ``target`` has no ``:``, the module or file cannot be found, or has no ``attr``.
    """
    module_name, sep, attr = target.rpartition(":")
    if not sep or not module_name or not attr:
        raise CLIError(f"--estimator must be module:attr or path/to/file.py:attr; got {target!r}")
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise CLIError(f"--estimator names the file {path}, which does not exist")
        name = f"_obsgym_score_{path.stem}"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses and pickling look the module up by name
        spec.loader.exec_module(module)
    else:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as err:
            raise CLIError(
                f"--estimator names the module {module_name!r}, which cannot be imported ({err})"
            ) from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise CLIError(f"--estimator: {module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def run(args: argparse.Namespace) -> int:
    """Score, print the Markdown table, write the files of ``--out``; returns 0.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options of :func:`train.commands.scoring.add_parser`.
    """
    estimator = load_estimator(args.estimator) if args.estimator else None
    table = score(estimator, args.env, n_episodes=args.episodes, seed=args.seed, name=args.name)
    print(table.to_markdown(), end="")
    if args.out is not None:
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "score.md").write_text(table.to_markdown(), encoding="utf-8")
            table.to_csv(out / "score.csv")
            table.to_json(out / "score.json")
        except OSError as err:
            raise CLIError(f"cannot write the score files to {out} ({err.strerror})") from None
        print(f"wrote {out / 'score.md'}, score.csv, score.json")
    return 0
