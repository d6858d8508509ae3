"""The records of a run folder read back: its YAML and JSON files, checked, and its history.

Every file of a run folder may come from elsewhere (a download, a copy): it is read with a size
limit and safe types only, and checked against its schema before anything is built from it.
:func:`write_history` writes the evaluation history both trainers keep (``eval_history.csv`` and
``.json``).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from train.errors import ConfigError
from train.io import write_json, write_text
from train.runs.files import writing

__all__ = [
    "MAX_ALIASES", "MAX_CONFIG_BYTES", "read_history", "read_json", "read_result", "run_algo",
    "safe_yaml", "write_history",
]  # fmt: skip

#: Largest ``config.yml`` read back (bytes), and most YAML aliases in it: 16 aliases expand
#: a document at most a few hundred times, an alias bomb needs dozens (obsgym writes none).
MAX_CONFIG_BYTES = 1 << 20
MAX_ALIASES = 16


# ------------------------------------------------------------------ reading YAML back
class _CountingLoader(yaml.SafeLoader):
    """``SafeLoader`` that refuses more than :data:`MAX_ALIASES` aliases (before expanding)."""

    aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self.aliases += 1
            if self.aliases > MAX_ALIASES:
                raise yaml.YAMLError(
                    f"more than {MAX_ALIASES} YAML aliases (refused: an alias bomb expands "
                    "exponentially)"
                )
        return super().compose_node(parent, index)


def safe_yaml(path: Path, loader: type[yaml.SafeLoader] = yaml.SafeLoader) -> Any:
    """The YAML of a file read back from a run folder: at most :data:`MAX_CONFIG_BYTES`
    bytes and :data:`MAX_ALIASES` aliases, safe types only (``loader`` a ``SafeLoader``).

    Raises
    ------
    ConfigError
        Too large, not UTF-8, not YAML, or too many aliases.
    """
    size = path.stat().st_size
    if size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path} must be at most {MAX_CONFIG_BYTES} bytes; got {size}")

    class Loader(_CountingLoader, loader):  # type: ignore[valid-type,misc]
        pass

    try:
        return yaml.load(path.read_bytes().decode("utf-8"), Loader=Loader)
    except (UnicodeDecodeError, yaml.YAMLError) as err:
        reason = str(err).strip().splitlines()[0]
        raise ConfigError(f"{path} must be plain YAML (UTF-8, safe types); {reason}") from None


def read_json(path: Path, expect: type, what: str) -> Any:
    """A JSON file of a run folder, which must hold an ``expect`` (dict or list).

    Raises
    ------
    ConfigError
        Naming the file: too large, not UTF-8 JSON, or not an ``expect``.
    """
    size = path.stat().st_size
    if size > 16 * MAX_CONFIG_BYTES:
        raise ConfigError(f"{path} must be at most {16 * MAX_CONFIG_BYTES} bytes; got {size}")
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (ValueError, RecursionError) as err:  # not UTF-8, not JSON, too many digits or levels
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"{path} must be UTF-8 JSON; {reason}") from None
    if not isinstance(data, expect):
        raise ConfigError(f"{path} must hold {what}; got {type(data).__name__}")
    return data


def _count(path: Path, key: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ConfigError(f"{path}: {key} must be an integer >= 0; got {value!r:.80}")


def _number(path: Path, key: str, value: Any) -> None:
    """``None``, ``"inf"``, ``"-inf"`` or a number (not a bool)."""
    if value not in (None, "inf", "-inf") and (
        isinstance(value, bool) or not isinstance(value, int | float)
    ):
        raise ConfigError(f"{path}: {key} must be a number; got {value!r:.80}")


def read_result(run_dir: str | Path) -> dict[str, Any]:
    """``result.json`` of a run folder (``{}`` if there is none), checked.

    It must be a mapping with ``timesteps`` (an integer >= 0), ``status`` ``complete`` or
    ``interrupted`` if given, and numbers where numbers are written.
    """
    path = Path(run_dir) / "result.json"
    if not path.is_file():
        return {}
    result: dict[str, Any] = read_json(path, dict, "a mapping (status, timesteps, ...)")
    if "timesteps" not in result:
        raise ConfigError(f"{path} must hold timesteps (the steps trained); got none")
    _count(path, "timesteps", result["timesteps"])
    for key in ("n_timesteps", "resumes"):
        if key in result:
            _count(path, key, result[key])
    status = result.get("status", "complete")
    if status not in ("complete", "interrupted", "failed"):
        raise ConfigError(
            f"{path}: status must be complete, interrupted or failed; got {status!r:.80}"
        )
    for key in ("train_time_s", "steps_per_s", "best_validation_db", "data_time_s"):
        _number(path, key, result.get(key))
    final = result.get("final_validation")
    if final is not None and not isinstance(final, dict):
        raise ConfigError(f"{path}: final_validation must be a mapping; got {final!r:.80}")
    return result


def read_history(run_dir: str | Path) -> list[dict[str, Any]]:
    """``eval_history.json`` of a run folder (``[]`` if there is none), checked.

    A list of mappings, each with ``timesteps`` (an integer >= 0) and ``mse_db`` (a number,
    ``null`` or ``"inf"``).
    """
    path = Path(run_dir) / "eval_history.json"
    if not path.is_file():
        return []
    rows: list[Any] = read_json(path, list, "a list of evaluations")
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise ConfigError(f"{path}: row {i} must be a mapping; got {row!r:.80}")
        if "timesteps" not in row:
            raise ConfigError(f"{path}: row {i} must hold timesteps; got none")
        _count(path, f"row {i} timesteps", row["timesteps"])
        _number(path, f"row {i} mse_db", row.get("mse_db"))
    return rows


def write_history(run_dir: Path, history: Sequence[dict[str, Any]], fields: Sequence[str]) -> None:
    """``eval_history.csv`` (the columns ``fields``) and ``eval_history.json``, atomically."""
    buf = io.StringIO(newline="")
    out = csv.DictWriter(buf, fieldnames=list(fields), extrasaction="ignore")
    out.writeheader()
    out.writerows(history)
    with writing(run_dir / "eval_history.csv"):
        write_text(run_dir / "eval_history.csv", buf.getvalue())
    with writing(run_dir / "eval_history.json"):
        write_json(run_dir / "eval_history.json", list(history))


def run_algo(run_dir: str | Path) -> str | None:
    """The ``algo`` a run folder's ``config.yml`` names (None if it cannot be read)."""
    try:
        config = safe_yaml(Path(run_dir) / "config.yml")
    except (OSError, ConfigError):
        return None
    algo = config.get("algo") if isinstance(config, dict) else None
    return algo if isinstance(algo, str) else None
