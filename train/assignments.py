"""``KEY=VALUE`` overrides: YAML values, dotted keys that nest, deep merges.

``--hyperparams`` and ``--env-kwargs`` items are parsed here (:func:`parse_assignments`) and merged
into an entry (:func:`merge`); :func:`numbers` reads the numeric strings YAML 1.1 leaves as strings
(``1e10``, ``3e-4``) as floats.
"""

from __future__ import annotations

import copy
import re
from typing import Any

import yaml

from train.errors import ConfigError

__all__ = ["merge", "numbers", "parse_assignments", "set_dotted"]

_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def numbers(value: Any) -> Any:
    """``value`` with numeric strings YAML 1.1 leaves as strings (``1e10``, ``3e-4``) as floats."""
    if isinstance(value, str) and _NUMBER.match(value.strip()):
        return float(value)
    if isinstance(value, dict):
        return {k: numbers(v) for k, v in value.items()}
    if isinstance(value, list):
        return [numbers(v) for v in value]
    return value


def set_dotted(target: dict[str, Any], key: str, value: Any) -> None:
    """``target[a][b] = value`` for ``key = "a.b"`` (intermediate mappings are created)."""
    parts = key.split(".")
    node = target
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        if not isinstance(child, dict):
            raise ConfigError(f"{key} must name a key inside a mapping; {part!r} holds {child!r}")
        node = child
    node[parts[-1]] = value


def parse_assignments(items: list[str] | None, what: str = "--hyperparams") -> dict[str, Any]:
    """``["gamma=0.9", "policy_kwargs.log_std_init=-1"]`` -> a nested dict (values parsed as YAML).

    Examples
    --------
    >>> parse_assignments(["gamma=0.9", "policy_kwargs.net_arch=[64, 64]", "policy=MlpPolicy"])
    {'gamma': 0.9, 'policy_kwargs': {'net_arch': [64, 64]}, 'policy': 'MlpPolicy'}
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{what} items must look like key=value; got {item!r}")
        try:
            value = numbers(yaml.safe_load(text.strip()))
        except yaml.YAMLError as err:
            raise ConfigError(
                "value must be YAML (a number, a string, a list, a mapping); "
                f"got {text.strip()!r}: {err}"
            ) from err
        set_dotted(out, key.strip(), value)
    return out


def merge(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    """A deep copy of ``base`` with ``changes`` merged in (nested mappings merge key by key)."""
    out = copy.deepcopy(base)
    for key, val in changes.items():
        if isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], val)
        else:
            out[key] = copy.deepcopy(val)
    return out
