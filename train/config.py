"""Configuration of training runs: env ids, algorithms, rl-zoo-style hyperparameter files.

Hyperparameters live in ``train/hyperparams/<algo>.yml`` (``ppo_lstm.yml`` for
``recurrent-ppo``, rl-zoo3's name), one entry per env id plus a ``default``
entry used for ids without their own (rl-zoo semantics: an entry is complete,
entries are not merged). An entry holds the algorithm's constructor arguments
plus these keys, which the trainer consumes itself:

``n_envs``         parallel episodes of the training env (native vector env)
``n_timesteps``    training budget (``--timesteps`` overrides it)
``policy``         SB3 policy name (``MlpPolicy``, ``MlpLstmPolicy``)
``env_kwargs``     keyword arguments of the env (``--env-kwargs`` overrides them)
``normalize``      ``VecNormalize`` keyword arguments (or ``true``)
``env_wrapper``    rl-zoo3's key: Gymnasium wrappers, innermost first, each a dotted class
                   name or a one-key mapping ``{name: kwargs}``. ``obsgym train`` accepts
                   obsgym's own (:data:`train.sb3.gym_wrappers.GYM_WRAPPERS`) and runs
                   their native counterparts on its vector env
``vec_env_wrapper``  rl-zoo3's key: ``VecEnvWrapper`` classes (same forms), applied over
                   the env's wrappers in training and evaluation
``callback``       rl-zoo3's key: callbacks (same forms). The MSE evaluation callback,
                   ``train.sb3.zoo_callback.ZooMSEEvalCallback: {eval_freq, n_eval_episodes}``,
                   holds the evaluation settings (``eval_freq`` in total env steps; default
                   a tenth of the budget, at least 10k; 64 episodes); ``obsgym train``
                   builds its own MSE callback from them and instantiates the others

Every key above is one rl-zoo3 reads. Older keys of obsgym's own (``action_transform``,
``obs_transform``, ``reward_transform``, and ``eval_freq`` / ``n_eval_episodes`` at entry
level) are refused with their replacement (:data:`LEGACY_KEYS`).

Names of classes (``env_wrapper``, ``vec_env_wrapper``, ``callback``) resolve only from
:data:`ALLOWED_NAMES` (obsgym's own wrappers and callbacks, Gymnasium's and SB3's own
wrappers), in the shipped files, the user's ``--hyperparams-file`` and every file read
back from a run folder alike: importing any other module runs its code, so another name
is refused, before anything is imported, unless the user passes ``--trust-code``
(``trust=True``; :func:`import_class` is the one place where a name becomes code).

``policy_kwargs.activation_fn`` is a name (``tanh``, ``relu``, ...);
``learning_rate: lin_3e-4`` is a linear schedule from 3e-4 to 0 (rl-zoo);
``action_noise: {type: normal, std: 0.1}`` gives SAC/TD3 Gaussian action noise.
"""

from __future__ import annotations

import copy
import difflib
import importlib
import inspect
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml

import obsgym
from obsgym.envs import SCENARIO_KWARGS
from obsgym.registration import ENV_SPECS, EnvInfo
from train.errors import ConfigError, UnknownEnvError

__all__ = [
    "ALGOS",
    "ALLOWED_NAMES",
    "DEFAULT_POLICY",
    "HYPERPARAMS_DIR",
    "LEGACY_KEYS",
    "MSE_CALLBACK",
    "N_EVAL_EPISODES",
    "REPORT_SEED",
    "TRAINER_KEYS",
    "TRUST_CODE_FLAG",
    "VALIDATION_SEED",
    "ZOO_ALGOS",
    "as_integer",
    "check_env_kwargs",
    "check_name",
    "check_names",
    "closest",
    "env_info",
    "env_kwarg_names",
    "eval_settings",
    "hyperparams_path",
    "import_class",
    "load_hyperparams",
    "merge",
    "numbers",
    "paired_estimate_id",
    "parse_assignments",
    "resolve_env_id",
    "set_dotted",
    "validate_hyperparams",
    "zoo_entries",
]

#: First seed of evaluation and report episodes (episode ``i`` is seeded ``REPORT_SEED + i``).
REPORT_SEED = 10_000

#: Algorithm names of the command line.
ALGOS = ("ppo", "sac", "td3", "recurrent-ppo")

HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"

#: rl-zoo3's algorithm names where they differ from obsgym's (its run folders and files).
ZOO_ALGOS = {"recurrent-ppo": "ppo_lstm"}


def hyperparams_path(algo: str) -> Path:
    """The shipped hyperparameter file of ``algo``, named as rl-zoo3 names it (``ppo_lstm.yml``)."""
    return HYPERPARAMS_DIR / f"{ZOO_ALGOS.get(algo, algo)}.yml"


#: Keys of a hyperparameter entry that the trainer consumes (not passed to the algorithm).
TRAINER_KEYS = (
    "n_envs",
    "n_timesteps",
    "policy",
    "env_kwargs",
    "normalize",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
)

#: The dotted name of the MSE evaluation callback of rl-zoo3 entries.
MSE_CALLBACK = "train.sb3.zoo_callback.ZooMSEEvalCallback"

#: Keys of SB3 entries that are no longer read, and what replaces each.
LEGACY_KEYS = {
    "action_transform": "a wrapper under vec_env_wrapper (train.sb3.wrappers.SensorGate, "
    "BaselineGain or Chi2Gate) or env_wrapper (train.sb3.gym_wrappers.Chi2GateWrapper)",
    "obs_transform": "env_wrapper: [train.sb3.gym_wrappers.InnovationLogWrapper]",
    "reward_transform": "env_wrapper: [{train.sb3.gym_wrappers.RewardTransformWrapper: "
    "{kind: ..., value: ...}}]",
    "eval_freq": f"callback: [{{{MSE_CALLBACK}: {{eval_freq: ...}}}}]",
    "n_eval_episodes": f"callback: [{{{MSE_CALLBACK}: {{n_eval_episodes: ...}}}}]",
}

#: First seed of the evaluation callback's episodes (training uses ``seed .. seed + n_envs - 1``,
#: reports start at :data:`REPORT_SEED`).
VALIDATION_SEED = 5_000

#: The SB3 policy of each algorithm when the entry names none.
DEFAULT_POLICY = {
    "ppo": "MlpPolicy",
    "sac": "MlpPolicy",
    "td3": "MlpPolicy",
    "recurrent-ppo": "MlpLstmPolicy",
}

#: Default number of evaluation episodes of the MSE callback.
N_EVAL_EPISODES = 64




def resolve_env_id(name: str) -> str:
    """The registered obsgym id for ``name`` (the ``obsgym/`` namespace may be left out).

    Raises
    ------
    UnknownEnvError
        With the closest registered ids (difflib) in the message.

    Examples
    --------
    >>> resolve_env_id("LTIGain-v0")
    'obsgym/LTIGain-v0'
    >>> resolve_env_id("obsgym/LTIGian-v0")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    train.config.UnknownEnvError: unknown env id 'obsgym/LTIGian-v0'; closest matches: ...
    """
    ids = obsgym.env_ids()
    if name in ids:
        return name
    if f"obsgym/{name}" in ids:
        return f"obsgym/{name}"
    folded = {i.lower(): i for i in ids}
    folded.update({i.split("/", 1)[1].lower(): i for i in ids})
    if name.lower() in folded:  # names are matched case-insensitively
        return folded[name.lower()]
    matches = closest(name, ids, strip="obsgym/") or closest(name, ids, strip="obsgym/", cutoff=0.0)
    raise UnknownEnvError(
        f"unknown env id {name!r}; closest matches: {', '.join(matches)} "
        f"(`obsgym list` shows every id)"
    )


def closest(
    name: str,
    choices: list[str] | tuple[str, ...],
    *,
    n: int = 3,
    cutoff: float = 0.6,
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
    hits = difflib.get_close_matches(key(name), list(keyed), n=n, cutoff=cutoff)
    return [keyed[h] for h in hits]


def env_info(env_id: str) -> EnvInfo:
    """The :class:`~obsgym.registration.EnvInfo` of a registered id."""
    env_id = resolve_env_id(env_id)
    return next(spec for spec in ENV_SPECS if spec.id == env_id)


def paired_estimate_id(env_id: str) -> str:
    """The Estimate id with the scenario and defaults of ``env_id`` (itself for an Estimate id).

    Its episodes are the Gain id's episodes for the same seeds: the scenario
    draws them at reset and the estimator's outputs never change the plant.
    """
    info = env_info(env_id)
    if info.kind == "estimate":
        return info.id
    for spec in ENV_SPECS:
        if spec.kind == "estimate" and spec.scenario == info.scenario:
            return spec.id
    raise ConfigError(f"{env_id} has no Estimate id with scenario {info.scenario!r}")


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


def _parse_value(text: str) -> Any:
    try:
        return numbers(yaml.safe_load(text))
    except yaml.YAMLError as err:
        raise ConfigError(
            f"value must be YAML (a number, a string, a list, a mapping); got {text!r}: {err}"
        ) from err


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
        set_dotted(out, key.strip(), _parse_value(text.strip()))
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


def zoo_entries(value: Any, key: str) -> list[tuple[str, dict[str, Any]]]:
    """rl-zoo3's forms of a wrapper or callback key as ``[(dotted name, kwargs), ...]``.

    ``value`` is None, a dotted name, a one-key mapping ``{name: kwargs}`` (kwargs a
    mapping or None) or a list of those (``rl_zoo3.utils.get_wrapper_class``).

    Examples
    --------
    >>> zoo_entries(["a.B", {"a.C": {"x": 1}}], "env_wrapper")
    [('a.B', {}), ('a.C', {'x': 1})]
    """
    if value is None:
        return []
    items = value if isinstance(value, list) else [value]
    out: list[tuple[str, dict[str, Any]]] = []
    for item in items:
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


# ------------------------------------------------------------------- named callables
#: The classes a name in a hyperparameter entry or a run folder may resolve to without
#: ``trust``: obsgym's own wrappers and callbacks, and Gymnasium's, SB3's and
#: sb3-contrib's own wrappers that write no files and take no callables.
ALLOWED_NAMES: frozenset[str] = frozenset(
    [
        MSE_CALLBACK,
        "train.sb3.callbacks.MSEEvalCallback",
        "train.sb3.gym_wrappers.RewardTransformWrapper",
        "train.sb3.gym_wrappers.InnovationLogWrapper",
        "train.sb3.gym_wrappers.Chi2GateWrapper",
        "train.sb3.wrappers.RewardTransform",
        "train.sb3.wrappers.InnovationLogTransform",
        "train.sb3.wrappers.SensorGate",
        "train.sb3.wrappers.BaselineGain",
        "train.sb3.wrappers.Chi2Gate",
        *(
            f"gymnasium.wrappers.{name}"
            for name in (
                "ClipAction",
                "ClipReward",
                "DelayObservation",
                "DtypeObservation",
                "FilterObservation",
                "FlattenObservation",
                "FrameStackObservation",
                "MaxAndSkipObservation",
                "NormalizeObservation",
                "NormalizeReward",
                "RecordEpisodeStatistics",
                "RepeatAction",
                "RescaleAction",
                "RescaleObservation",
                "ReshapeObservation",
                "StickyAction",
                "TimeAwareObservation",
                "TimeLimit",
            )
        ),
        *(
            f"stable_baselines3.common.vec_env.{name}"
            for name in (
                "VecCheckNan",
                "VecExtractDictObs",
                "VecFrameStack",
                "VecNormalize",
                "VecTransposeImage",
            )
        ),
        "sb3_contrib.common.wrappers.TimeFeatureWrapper",
    ]
)

#: Names outside :data:`ALLOWED_NAMES` admitted in this process by a call with ``trust``.
_ADMITTED: set[str] = set()

#: The command-line flag that passes ``trust`` (named in refusals).
TRUST_CODE_FLAG = "--trust-code"



def check_name(name: Any, key: str, *, trust: bool = False) -> str:
    """``name`` if it may be imported; refused otherwise, before anything is imported.

    A name is allowed if it is in :data:`ALLOWED_NAMES`, or if ``trust`` is given
    (the user's ``--trust-code``), which admits it for the rest of the process
    (so the wrappers and callbacks built later from the same entry resolve).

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
        f"(importing any other module runs its code; pass {TRUST_CODE_FLAG} if you trust "
        f"the file); got {name!r}"
    )


def check_names(hyperparams: dict[str, Any], *, trust: bool = False) -> None:
    """:func:`check_name` on every wrapper and callback an entry names (nothing imported)."""
    for key in ("env_wrapper", "vec_env_wrapper", "callback"):
        for name, _ in zoo_entries(hyperparams.get(key), key):
            check_name(name, key, trust=trust)


def import_class(name: str, key: str, *, trust: bool = False) -> Any:
    """The class a dotted name of a hyperparameter entry names (rl-zoo3's convention).

    The name is checked against :data:`ALLOWED_NAMES` (:func:`check_name`) before
    its module is imported; this is the one place where a name read from a file
    becomes code.
    """
    check_name(name, key, trust=trust)
    module, _, attr = name.rpartition(".")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as err:
        raise ConfigError(f"{key} {name!r} must name an importable class; {err}") from err


def eval_settings(hyperparams: dict[str, Any]) -> tuple[int | None, int]:
    """``(eval_freq, n_eval_episodes)`` of an entry: its MSE callback's (or the defaults).

    ``eval_freq`` is in total env steps (None: the trainer's default; <= 0: no periodic
    evaluation, the final one only).
    """
    freq: Any = None
    episodes: Any = N_EVAL_EPISODES
    for name, kwargs in zoo_entries(hyperparams.get("callback"), "callback"):
        if name == MSE_CALLBACK:
            # log_path is zoo's (obsgym train writes into its run folder).
            allowed = {"eval_freq", "n_eval_episodes", "seed", "log_path", "verbose"}
            unknown = set(kwargs) - allowed
            if unknown:
                raise ConfigError(
                    f"{MSE_CALLBACK} takes eval_freq, n_eval_episodes, seed, log_path and "
                    f"verbose; got {sorted(unknown)}"
                )
            freq = kwargs.get("eval_freq", freq)
            episodes = kwargs.get("n_eval_episodes", episodes)
    if isinstance(freq, bool) or isinstance(episodes, bool):
        raise ConfigError(
            f"eval_freq and n_eval_episodes must be integers; got {freq!r} and {episodes!r}"
        )
    try:
        freq_out = None if freq is None else int(freq)
        episodes_out = int(episodes)
    except (TypeError, ValueError) as err:
        raise ConfigError(
            f"eval_freq and n_eval_episodes must be integers; got {freq!r} and {episodes!r}"
        ) from err
    if episodes_out < 2:  # a confidence interval needs two
        raise ConfigError(f"n_eval_episodes must be >= 2; got {episodes!r}")
    return freq_out, episodes_out  # eval_freq <= 0: no periodic evaluation


def load_hyperparams(
    algo: str, env_id: str, path: Path | None = None
) -> tuple[dict[str, Any], str]:
    """The hyperparameter entry of ``env_id`` (or ``default``) and the key it came from.

    Raises
    ------
    ConfigError
        Unknown algorithm, missing file, or a file without the id and without ``default``.
    """
    if algo not in ALGOS:
        raise ConfigError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    file = path or hyperparams_path(algo)
    if not file.is_file():
        raise ConfigError(f"hyperparameter file {file} does not exist")
    try:
        table = yaml.safe_load(file.read_bytes().decode("utf-8")) or {}
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"hyperparameter file {file} must be UTF-8 text; byte {err.start} is not ({err.reason})"
        ) from None
    except yaml.YAMLError as err:
        where = getattr(err, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ConfigError(f"hyperparameter file {file} must be valid YAML; {problem}{at}") from None
    if not isinstance(table, dict):
        raise ConfigError(f"{file} must hold a mapping of env id -> hyperparameters")
    key = env_id if env_id in table else "default"
    if key not in table:
        raise ConfigError(f"{file} has neither an entry {env_id!r} nor a 'default' entry")
    entry = table[key] or {}
    if not isinstance(entry, dict):
        raise ConfigError(f"{file}: entry {key!r} must be a mapping; got {entry!r}")
    return numbers(copy.deepcopy(entry)), key


# ------------------------------------------------------------------------ validation
#: Integer hyperparameters and their smallest valid value (SB3 asserts or misbehaves below).
_MIN_INT = {
    "n_envs": 1,
    "n_steps": 1,
    "n_epochs": 1,
    "buffer_size": 1,
    "learning_starts": 0,
}
#: Positive numbers (a float or ``lin_<float>`` schedule where SB3 takes one).
_POSITIVE = ("learning_rate", "clip_range", "clip_range_vf", "max_grad_norm", "vf_coef")
#: Numbers in [0, 1].
_UNIT = ("gamma", "gae_lambda", "tau")


def _number(name: str, value: Any) -> float:
    text = value[4:] if isinstance(value, str) and value.startswith("lin_") else value
    if isinstance(text, bool):
        raise ConfigError(f"{name} must be a number; got {value!r}")
    try:
        return float(text)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a number or lin_<number>; got {value!r}") from None


def as_integer(name: str, value: Any) -> int:
    """``value`` as an int; integral floats such as ``1e4`` are accepted."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ConfigError(f"{name} must be an integer; got {value!r}")
    try:
        f = float(value)
    except ValueError:
        raise ConfigError(f"{name} must be an integer; got {value!r}") from None
    if not f.is_integer():
        raise ConfigError(f"{name} must be an integer; got {value!r}")
    return int(f)


def validate_hyperparams(algo: str, hp: dict[str, Any]) -> None:
    """Refuse out-of-range hyperparameters before anything is built (``ConfigError``).

    Checks the counts (``n_envs``, ``n_steps``, ``batch_size``, ``n_epochs``,
    ``buffer_size``, ``learning_starts``), positive rates and clip ranges,
    discount factors in [0, 1], and refuses the keys no longer read
    (:data:`LEGACY_KEYS`, naming the replacement). SB3 checks the rest when
    the model is built, still before any run folder exists.
    """
    for name, low in _MIN_INT.items():
        if name in hp and as_integer(name, hp[name]) < low:
            raise ConfigError(f"{name} must be >= {low}; got {hp[name]!r}")
    if "batch_size" in hp:
        low = 2 if algo in ("ppo", "recurrent-ppo") else 1  # PPO normalises advantages per batch
        if as_integer("batch_size", hp["batch_size"]) < low:
            raise ConfigError(f"batch_size must be >= {low} for {algo}; got {hp['batch_size']!r}")
    for key, replacement in LEGACY_KEYS.items():
        if key in hp:
            raise ConfigError(
                f"{key} is no longer read in {algo} hyperparameters; got {key}: {hp[key]!r} "
                f"(write {replacement})"
            )
    for name in _POSITIVE:
        if name in hp and hp[name] is not None and _number(name, hp[name]) <= 0:
            raise ConfigError(f"{name} must be > 0; got {hp[name]!r}")
    for name in _UNIT:
        if name in hp and not 0.0 <= _number(name, hp[name]) <= 1.0:
            raise ConfigError(f"{name} must be in [0, 1]; got {hp[name]!r}")
    ent = hp.get("ent_coef")
    if isinstance(ent, (int, float)) and not isinstance(ent, bool) and ent < 0:
        raise ConfigError(f"ent_coef must be >= 0; got {ent!r}")
    if algo in ("ppo", "recurrent-ppo") and "n_steps" in hp:
        n = as_integer("n_steps", hp["n_steps"]) * as_integer("n_envs", hp.get("n_envs", 1))
        if n < 2:
            raise ConfigError(f"n_steps * n_envs must be >= 2 for {algo}; got {n}")


def env_kwarg_names(env_id: str) -> list[str]:
    """The keyword arguments the env of ``env_id`` accepts (from its class signatures)."""
    spec = gym.spec(resolve_env_id(env_id))
    cls = spec.entry_point
    if isinstance(cls, str):
        module, _, attr = cls.partition(":")
        cls = getattr(importlib.import_module(module), attr)
    names: set[str] = set(spec.kwargs) | set(SCENARIO_KWARGS)
    for klass in getattr(cls, "__mro__", ()):
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.name != "self" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                names.add(p.name)
        if klass.__module__.startswith("gymnasium"):
            break
    core = getattr(cls, "core_class", None)
    for klass in getattr(core, "__mro__", ()):
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.kind == p.KEYWORD_ONLY:
                names.add(p.name)
    return sorted(names - {"num_envs", "render_mode"})


def check_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> None:
    """``ConfigError`` naming the env and its valid keywords for an unknown one (``histroy=8``)."""
    valid = env_kwarg_names(env_id)
    for key in env_kwargs:
        if key not in valid:
            near = closest(key, valid)
            hint = f" (closest: {', '.join(near)})" if near else ""
            raise ConfigError(
                f"env_kwargs of {resolve_env_id(env_id)} must be among {', '.join(valid)}; "
                f"got {key!r}{hint}"
            )
