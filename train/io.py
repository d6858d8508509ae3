"""File helpers shared by the trainer and the reports: atomic writes, strict JSON, plain YAML.

Every file of a run folder is written through :func:`atomic_write`: the bytes go to a temporary file
in the same folder, which is then renamed over the target (``os.replace``, atomic on POSIX and
Windows). A process killed during a save leaves the previous file intact, never a truncated one.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from train.errors import ConfigError

__all__ = [
    "atomic_write", "check_writable_dir", "check_writable_file", "jsonable", "slug", "write_json",
    "write_text", "write_yaml",
]  # fmt: skip


@contextlib.contextmanager
def atomic_write(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it to ``path`` if the block succeeds.

    The temporary file is removed if the block raises (``KeyboardInterrupt`` included), so ``path``
    holds either its old content or the complete new one.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> target = pathlib.Path(tempfile.mkdtemp()) / "a.txt"
    >>> with atomic_write(target) as tmp:
    ...     _ = tmp.write_text("done")
    >>> target.read_text()
    'done'
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars/arrays as Python values and non-finite floats as strings.

    ``nan`` becomes ``None``, ``inf`` / ``-inf`` the strings ``"inf"`` / ``"-inf"`` (strict JSON).
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return None if math.isnan(v) else v
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) atomically."""
    with atomic_write(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: str | Path, obj: Any) -> None:
    """Write ``jsonable(obj)`` as indented strict JSON, atomically."""
    write_text(path, json.dumps(jsonable(obj), indent=1, allow_nan=False) + "\n")


class _PlainDumper(yaml.SafeDumper):
    """A safe dumper that writes repeated objects out in full (no ``&id001`` anchors)."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_yaml(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as plain YAML (safe types, keys in order, no anchors), atomically."""
    write_text(path, yaml.dump(jsonable(obj), Dumper=_PlainDumper, sort_keys=False))


def _check_creatable(p: Path, shown: str, name: str, what: str) -> None:
    """``p``'s nearest existing ancestor must be a folder in which a file can be made."""
    ancestor = p
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise ConfigError(f"{name} must be {what}; got {shown!r} ({ancestor} is a file)")
    try:
        with tempfile.TemporaryFile(dir=ancestor):
            pass
    except OSError as err:
        raise ConfigError(
            f"{name} must be {what}; got {shown!r} ({ancestor}: {err.strerror or err})"
        ) from None


def check_writable_dir(path: str | Path, name: str) -> None:
    """Raise ``ConfigError`` unless ``path`` is, or can be created as, a writable folder.

    Nothing is created: the nearest existing ancestor must be a folder in which a file can be made
    (probed with a temporary file, removed at once).
    """
    p = Path(path).absolute()
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{name} must be a writable folder; got {str(path)!r}, which is a file")
    _check_creatable(p, str(path), name, "a writable folder")


def check_writable_file(path: str | Path, name: str) -> None:
    """Raise ``ConfigError`` unless a file can be written at ``path`` (nothing is created)."""
    p = Path(path).absolute()
    if p.is_dir():
        raise ConfigError(f"{name} must be a writable file path; got {str(path)!r}, a folder")
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"{name} must be a writable file path; got {str(path)!r} (read-only)")
    _check_creatable(p.parent, str(path), name, "a writable file path")


def slug(env_id: str) -> str:
    """A file-name form of an env id: ``obsgym/LTIGain-v0`` -> ``obsgym_LTIGain-v0``."""
    return env_id.replace("/", "_")
