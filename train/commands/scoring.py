"""``obsgym score``: your estimator on an id's report episodes, next to every baseline.

``--estimator module:attr`` (or ``path/to/file.py:attr``) names the estimator in one of the four
forms of :func:`train.evaluation.score.score`; without it only the baselines and bounds are scored.
The table is printed as Markdown; ``--out DIR`` also writes ``score.md``, ``score.csv`` and
``score.json``. Every check (the episodes fit in memory, the name is not a baseline's, the estimator
loads) runs before any episode is scored.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Any

from train.commands.extras import require_extra
from train.commands.options import CLIError, integer_arg
from train.config import REPORT_SEED, resolve_env_id

__all__ = ["NAME", "add_parser", "load_estimator", "run"]

NAME = "score"

#: The default of ``--episodes`` (:data:`train.evaluation.engine.DEFAULT_EPISODES`, which
#: needs the train extra to import).
EPISODES = 1000


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        NAME,
        help="score your own estimator next to every applicable baseline",
        description="Score an estimator (module:attr: an object with filter(ys, us, masks), a "
        "callable on one episode's arrays, a torch module or an SB3 policy) and every "
        "applicable baseline and bound on the same seeded episodes of an id. MSE dB against "
        "mse_ref: lower is better.",
    )
    p.add_argument(
        "--estimator",
        metavar="MODULE:ATTR",
        help="your estimator: an object with filter(ys, us, masks), a callable on one "
        "episode's (y, u, mask), a torch.nn.Module or an SB3 model or policy "
        "(module:attr or file.py:attr); default: the baselines only",
    )
    p.add_argument("--env", default="obsgym/LTIEstimate-v0", help="the id to score on")
    p.add_argument("--episodes", type=integer_arg(2), default=EPISODES,
                   help=f"number of episodes (default {EPISODES})")  # fmt: skip
    p.add_argument(
        "--seed", type=integer_arg(0), default=REPORT_SEED,
        help=f"episode i is reset(seed=SEED + i) (default {REPORT_SEED}, the report's)",
    )  # fmt: skip
    p.add_argument("--name", default="yours", help="the estimator's row name")
    p.add_argument("--out", type=Path, help="also write score.md, score.csv, score.json here")
    return p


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
        If ``target`` is not of that form (a relative module such as ``.mod`` included), the
        module or file cannot be found or imported, or has no ``attr``.
    """
    module_name, sep, attr = target.rpartition(":")
    form = "--estimator must be module:attr or path/to/file.py:attr"
    if not sep or not module_name or not attr:
        raise CLIError(f"{form}; got {target!r}")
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
        if not all(part.isidentifier() for part in module_name.split(".")):
            raise CLIError(f"{form} with an absolute, dotted module name; got {target!r}")
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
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
    """Score, print the Markdown table, write the files of ``--out``; returns 0."""
    require_extra(NAME, "train")
    from train.evaluation.engine import baseline_specs, check_episodes  # the train extra
    from train.evaluation.score import score

    env_id = resolve_env_id(args.env)
    check_episodes(args.episodes, env_id)
    taken = baseline_specs(env_id)[1]
    if args.estimator and args.name in taken:
        raise CLIError(f"--name must differ from the baselines' names ({', '.join(taken)}); "
                       f"got {args.name!r}")  # fmt: skip
    estimator = load_estimator(args.estimator) if args.estimator else None
    table = score(estimator, env_id, n_episodes=args.episodes, seed=args.seed, name=args.name)
    text = table.to_markdown()
    print(text, end="")
    if args.out is not None:
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "score.md").write_text(text, encoding="utf-8")
            table.to_csv(out / "score.csv")
            table.to_json(out / "score.json")
        except OSError as err:
            raise CLIError(f"cannot write the score files to {out} ({err.strerror})") from None
        print(f"wrote {out / 'score.md'}, score.csv, score.json")
    return 0
