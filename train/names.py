"""Names: the closest ones to a typo, and the allowlist of names that may become code.

Names of classes in hyperparameter entries (``env_wrapper``, ``vec_env_wrapper``, ``callback``,
rl-zoo3's forms: :func:`zoo_entries`) resolve only from :data:`ALLOWED_NAMES` (obsgym's own wrappers
and callbacks, Gymnasium's and SB3's own wrappers), in the shipped files, the user's
``--hyperparams-file`` and every file read back from a run folder alike: importing any other module
runs its code, so another name is refused, before anything is imported, unless the user passes
``--trust-code`` (``trust=True``; :func:`import_class` is the one place where a name becomes code).
"""

from __future__ import annotations

import difflib
import importlib
from typing import Any

from train.errors import ConfigError

__all__ = [
    "ALLOWED_NAMES", "MSE_CALLBACK", "check_name", "check_names", "closest", "import_class",
    "zoo_entries",
]  # fmt: skip

#: The dotted name of the MSE evaluation callback of rl-zoo3 entries.
MSE_CALLBACK = "train.sb3.zoo_callback.ZooMSEEvalCallback"

_GYM_WRAPPERS = (
    "ClipAction ClipReward DelayObservation DtypeObservation FilterObservation "
    "FlattenObservation FrameStackObservation MaxAndSkipObservation NormalizeObservation "
    "NormalizeReward RecordEpisodeStatistics RepeatAction RescaleAction RescaleObservation "
    "ReshapeObservation StickyAction TimeAwareObservation TimeLimit"
)
_SB3_WRAPPERS = "VecCheckNan VecExtractDictObs VecFrameStack VecNormalize VecTransposeImage"
_OWN = (
    "train.sb3.callbacks.MSEEvalCallback", "train.sb3.gym_wrappers.RewardTransformWrapper",
    "train.sb3.gym_wrappers.InnovationLogWrapper", "train.sb3.gym_wrappers.Chi2GateWrapper",
    "train.sb3.wrappers.RewardTransform", "train.sb3.wrappers.InnovationLogTransform",
    "train.sb3.wrappers.SensorGate", "train.sb3.wrappers.BaselineGain",
    "train.sb3.wrappers.Chi2Gate",
)  # fmt: skip

#: The classes a name in a hyperparameter entry or a run folder may resolve to without
#: ``trust``: obsgym's own wrappers and callbacks, and Gymnasium's, SB3's and
#: sb3-contrib's own wrappers that write no files and take no callables.
ALLOWED_NAMES: frozenset[str] = frozenset(
    [
        MSE_CALLBACK,
        "sb3_contrib.common.wrappers.TimeFeatureWrapper",
        *_OWN,
        *(f"gymnasium.wrappers.{name}" for name in _GYM_WRAPPERS.split()),
        *(f"stable_baselines3.common.vec_env.{name}" for name in _SB3_WRAPPERS.split()),
    ]
)

#: Names outside :data:`ALLOWED_NAMES` admitted in this process by a call with ``trust``.
_ADMITTED: set[str] = set()


def closest(
    name: str, choices: list[str] | tuple[str, ...], *, n: int = 3, cutoff: float = 0.6,
    strip: str = "",
) -> list[str]:
    """The ``choices`` closest to ``name``, compared case-insensitively (difflib ratio >= cutoff).

    ``strip`` is a prefix ignored on both sides (``"obsgym/"`` for env ids).

    Examples
    --------
    >>> closest("kalmann", ["kalman", "kalman_ss", "luenberger", "hinf"])
    ['kalman', 'kalman_ss']
    >>> closest("KALMAN_SS", ["kalman", "kalman_ss"])
    ['kalman_ss', 'kalman']
    """

    def key(text: str) -> str:
        text = text.lower()
        return text[len(strip) :] if strip and text.startswith(strip.lower()) else text

    keyed: dict[str, str] = {}
    for c in choices:
        keyed.setdefault(key(c), c)
    return [keyed[h] for h in difflib.get_close_matches(key(name), list(keyed), n, cutoff)]


def zoo_entries(value: Any, key: str) -> list[tuple[str, dict[str, Any]]]:
    """rl-zoo3's forms of a wrapper or callback key as ``[(dotted name, kwargs), ...]``.

    ``value`` is None, a dotted name, a one-key mapping ``{name: kwargs}`` (kwargs a mapping or
    None) or a list of those (``rl_zoo3.utils.get_wrapper_class``).

    Examples
    --------
    >>> zoo_entries(["a.B", {"a.C": {"x": 1}}], "env_wrapper")
    [('a.B', {}), ('a.C', {'x': 1})]
    """
    if value is None:
        return []
    out: list[tuple[str, dict[str, Any]]] = []
    for item in value if isinstance(value, list) else [value]:
        if isinstance(item, str) and item.strip():
            out.append((item.strip(), {}))
        elif isinstance(item, dict) and len(item) == 1:
            name, kwargs = next(iter(item.items()))
            if not isinstance(name, str) or not isinstance(kwargs, dict | None):
                raise ConfigError(
                    f"{key} entries must map a dotted class name to keyword arguments; got {item!r}"
                )
            out.append((name, dict(kwargs or {})))
        else:
            raise ConfigError(
                f"{key} must be a dotted class name, a one-key mapping {{name: kwargs}} or a "
                f"list of those; got {item!r}"
            )
    return out


def check_name(name: Any, key: str, *, trust: bool = False) -> str:
    """``name`` if it may be imported; refused otherwise, before anything is imported.

    A name is allowed if it is in :data:`ALLOWED_NAMES`, or if ``trust`` is given (the user's
    ``--trust-code``), which admits it for the rest of the process (so the wrappers and callbacks
    built later from the same entry resolve).

    Raises
    ------
    ConfigError
        ``"<key> must name ...; got <name>"``: importing a module runs its code.
    """
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{key} must be a dotted class name; got {name!r}")
    if name in ALLOWED_NAMES or name in _ADMITTED:
        return name
    if trust:
        _ADMITTED.add(name)
        return name
    raise ConfigError(
        f"{key} must name one of obsgym's, Gymnasium's or SB3's own wrappers or callbacks "
        "(importing any other module runs its code; pass --trust-code if you trust "
        f"the file); got {name!r}"
    )


def check_names(hyperparams: dict[str, Any], *, trust: bool = False) -> None:
    """:func:`check_name` on every wrapper and callback an entry names (nothing imported)."""
    for key in ("env_wrapper", "vec_env_wrapper", "callback"):
        for name, _ in zoo_entries(hyperparams.get(key), key):
            check_name(name, key, trust=trust)


def import_class(name: str, key: str, *, trust: bool = False) -> Any:
    """The class a dotted name of a hyperparameter entry names (rl-zoo3's convention).

    The name is checked against :data:`ALLOWED_NAMES` (:func:`check_name`) before its module is
    imported; this is the one place where a name read from a file becomes code.
    """
    check_name(name, key, trust=trust)
    module, _, attr = name.rpartition(".")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise ConfigError(f"{key} {name!r} must name an importable class; {err}") from err
