"""The typed configuration of a run, for SB3 agents and supervised estimators alike.

:class:`RunConfig` is what a run is trained from and what its folder's ``config.yml`` holds. It
comes out of one validation, :func:`validate_config`, on either path:

- :func:`resolve_run_config`: the hyperparameter entry of an id (the shipped file or
  ``--hyperparams-file``) with the command line's overrides merged in;
- :func:`read_run_config`: a ``config.yml`` read back (``evaluate``, ``report``, ``train
  --resume``), so a run folder is checked against the same schema before anything is built from
  it.

The schema: ``algo`` one of :data:`train.config.ALGOS` or the supervised ones;
``env_id`` a registered id (exactly); ``seed`` and ``n_timesteps`` integers (>= 0,
> 0); ``env_kwargs`` a mapping of the env's keyword arguments; ``hyperparams`` a
mapping: for SB3 with a ``policy`` of the algorithm, ``policy_kwargs`` a mapping with
layer widths in [1, :data:`MAX_UNITS`], ``normalize`` a bool or ``VecNormalize``'s
keyword arguments, the ranges of :func:`train.config.validate_hyperparams` and the
names of wrappers and callbacks from :data:`train.names.ALLOWED_NAMES` (or
``trust``); for kalmannet and gru the keys and ranges of
:func:`train.runs.hyperparams.check_hyperparams`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import obsgym
from train.assignments import merge
from train.config import (
    ALGOS,
    DEFAULT_POLICY,
    VALIDATION_SEED,
    check_env_kwargs,
    hyperparams_path,
    resolve_env_id,
)
from train.entries import as_integer, eval_settings, load_hyperparams, validate_hyperparams
from train.errors import ConfigError
from train.names import check_names, closest
from train.runs.hyperparams import (
    SUPERVISED_ALGOS,
    check_hyperparams,
    load_entry,
    resolve_device,
    supervised_hyperparams_path,
)
from train.runs.records import safe_yaml

__all__ = [
    "CHECKPOINT_EVERY_S", "MAX_UNITS", "POLICIES", "RunConfig", "read_run_config",
    "resolve_run_config", "validate_config",
]  # fmt: skip

#: The SB3 policies each algorithm may name (SB3's own aliases; nothing is imported by name).
POLICIES = {
    "ppo": ("MlpPolicy",),
    "sac": ("MlpPolicy",),
    "td3": ("MlpPolicy",),
    "recurrent-ppo": ("MlpLstmPolicy",),
}

#: Widest layer (and LSTM state) a config may ask for: 4096 units.
MAX_UNITS = 4096
#: Most layers a ``net_arch`` may list.
MAX_LAYERS = 32
#: ``VecNormalize`` keyword arguments an entry's ``normalize`` mapping may set.
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")
#: Wall-clock seconds between two checkpoints of a training (``--checkpoint-every``).
CHECKPOINT_EVERY_S = 300.0

#: SB3 keys an entry may write as floats (``1e6`` in YAML), made integers.
_SB3_INTEGERS = ("n_envs", "n_steps", "batch_size", "n_epochs", "buffer_size", "learning_starts")
_UNIT_SUPERVISED = "training sequence steps (episodes x steps through forward and backward)"


@dataclass(frozen=True)
class RunConfig:
    """The exact configuration of one run (SB3 or supervised); ``config.yml`` holds it.

    ``hyperparams`` and ``env_kwargs`` are owned by the config: change a copy
    (:func:`dataclasses.replace`), not them.

    Attributes
    ----------
    algo : str
        ``ppo``, ``sac``, ``td3``, ``recurrent-ppo``, ``kalmannet`` or ``gru``.
    env_id : str
        The registered id.
    seed : int
    n_timesteps : int
        Budget: env steps (SB3), training sequence steps (supervised).
    hyperparams : dict
        The complete entry the run trains with.
    env_kwargs : dict
        Keyword arguments of the env (also ``hyperparams["env_kwargs"]``).
    hyperparams_file, hyperparams_key : str or None
        Where the entry came from.
    overrides : dict
        The command line's ``hyperparams`` and ``env_kwargs``.
    torch_threads : int
    validation_seed : int
        First seed of the validation episodes.
    validate_distributions : bool
        SB3: torch's argument checks of the action distributions.
    checkpoint_every_s : float
        Wall-clock seconds between two checkpoints (``train_state.pt``); 0: at every boundary
        (an SB3 rollout, a supervised batch).
    device : str or None
        Supervised: ``cpu`` or ``cuda``.
    timesteps_unit : str or None
        Supervised: what ``n_timesteps`` counts.
    source, zoo_algo : str or None
        ``rl-zoo3`` and its algorithm name for a run read from rl-zoo3's folder.
    sweep : dict or None
        ``{dir, trial}`` of a sweep trial.
    command, versions, run_dir
        Recorded when the run starts.
    facts : dict or None
        What the trainer records about the run when it starts (supervised: the dimensions and
        the training seeds).
    """

    algo: str
    env_id: str
    seed: int
    n_timesteps: int
    hyperparams: dict[str, Any]
    env_kwargs: dict[str, Any]
    hyperparams_file: str | None = None
    hyperparams_key: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    torch_threads: int = 1
    validation_seed: int = VALIDATION_SEED
    validate_distributions: bool = False
    checkpoint_every_s: float = CHECKPOINT_EVERY_S
    device: str | None = None
    timesteps_unit: str | None = None
    source: str | None = None
    zoo_algo: str | None = None
    sweep: dict[str, Any] | None = None
    command: str | None = None
    versions: dict[str, str] | None = None
    run_dir: str | None = None
    facts: dict[str, Any] | None = None

    @property
    def supervised(self) -> bool:
        """A kalmannet / gru run, not an SB3 agent."""
        return self.algo in SUPERVISED_ALGOS

    def as_dict(self) -> dict[str, Any]:
        """The fields that apply, in order (what ``config.yml`` holds); unset ones left out."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None or (f.name == "validate_distributions" and self.supervised):
                continue
            if f.name == "facts":
                out.update(value)
                continue
            out[f.name] = value
        return out


# ------------------------------------------------------------------------ the schema
def _integer(name: str, value: Any, minimum: int) -> int:
    n = None
    if not isinstance(value, bool) and isinstance(value, int | float):
        with contextlib.suppress(ConfigError):
            n = as_integer(name, value)
    if n is None or n < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return n


def _mapping(name: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise ConfigError(f"{name} must be a mapping with string keys; got {value!r:.80}")
    return dict(value)


def _env_id(value: Any) -> str:
    ids = obsgym.env_ids()
    if isinstance(value, str) and value in ids:
        return value
    near = closest(str(value), ids, strip="obsgym/") if isinstance(value, str) else []
    hint = f" (closest: {', '.join(near)})" if near else ""
    raise ConfigError(f"env_id must be a registered obsgym id; got {value!r:.80}{hint}")


def _widths(name: str, value: Any) -> None:
    """``net_arch``: a list of widths, or a mapping of such lists (``pi``, ``vf``, ``qf``)."""
    if isinstance(value, dict):
        for key, sub in value.items():
            if key not in ("pi", "vf", "qf"):
                raise ConfigError(f"{name} keys must be among pi, vf, qf; got {key!r}")
            _widths(f"{name}.{key}", sub)
        return
    if not isinstance(value, list) or len(value) > MAX_LAYERS:
        raise ConfigError(
            f"{name} must be a list of at most {MAX_LAYERS} layer widths; got {value!r:.80}"
        )
    for width in value:
        if isinstance(width, dict):  # SB3's older [64, {pi: [..], vf: [..]}] form
            _widths(name, width)
            continue
        if isinstance(width, bool) or not isinstance(width, int) or not 1 <= width <= MAX_UNITS:
            raise ConfigError(
                f"{name} widths must be integers in [1, {MAX_UNITS}]; got {width!r:.80}"
            )


def _check_sb3(algo: str, hp: dict[str, Any], *, trust: bool) -> None:
    policy = hp.get("policy")
    if policy not in POLICIES[algo]:
        raise ConfigError(
            f"policy must be one of {', '.join(POLICIES[algo])} for {algo}; got {policy!r:.80}"
        )
    pk = _mapping("policy_kwargs", hp.get("policy_kwargs"))
    if "net_arch" in pk:
        _widths("policy_kwargs.net_arch", pk["net_arch"])
    for key, top in (("lstm_hidden_size", MAX_UNITS), ("n_lstm_layers", MAX_LAYERS)):
        width = pk.get(key, 1)
        if isinstance(width, bool) or not isinstance(width, int) or not 1 <= width <= top:
            raise ConfigError(
                f"policy_kwargs.{key} must be an integer in [1, {top}]; got {width!r:.80}"
            )
    norm = hp.get("normalize")
    if norm is not None and not isinstance(norm, bool):
        unknown = sorted(set(_mapping("normalize", norm)) - set(NORMALIZE_KEYS))
        if unknown:
            raise ConfigError(
                f"normalize keys must be among VecNormalize's {', '.join(NORMALIZE_KEYS)}; "
                f"got {', '.join(map(repr, unknown))}"
            )
    validate_hyperparams(algo, hp)
    eval_settings(hp)
    check_names(hp, trust=trust)


def validate_config(data: Any, *, trust: bool = False, need_budget: bool = True) -> RunConfig:
    """The :class:`RunConfig` of a mapping (a ``config.yml``, or a resolved entry), validated.

    Parameters
    ----------
    data : Any
        The mapping; keys outside :class:`RunConfig`'s fields are ignored.
    trust : bool
        Admit wrapper and callback names outside :data:`train.names.ALLOWED_NAMES`.
    need_budget : bool
        Require ``n_timesteps`` (rl-zoo3 runs may leave it out: then 0).

    Raises
    ------
    ConfigError
        ``"<key> must <expectation>; got <value>"`` for the first key outside the schema.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"the run config must be a mapping; got {type(data).__name__}")
    algo = data.get("algo")
    if algo not in ALGOS + SUPERVISED_ALGOS:
        raise ConfigError(
            f"algo must be one of {', '.join(ALGOS + SUPERVISED_ALGOS)}; got {algo!r:.80}"
        )
    env_id = _env_id(data.get("env_id"))
    seed = _integer("seed", data.get("seed", 0), 0)
    if "hyperparams" not in data or not isinstance(data["hyperparams"], dict):
        raise ConfigError(
            f"hyperparams must be the mapping the run trains with; got "
            f"{'none' if data.get('hyperparams') is None else repr(data['hyperparams'])[:80]}"
        )
    hp = _mapping("hyperparams", data["hyperparams"])
    env_kwargs = _mapping("env_kwargs", data.get("env_kwargs", hp.get("env_kwargs")))
    hp["env_kwargs"] = _mapping("hyperparams.env_kwargs", hp.get("env_kwargs", env_kwargs))
    try:
        check_env_kwargs(env_id, env_kwargs)
        check_env_kwargs(env_id, hp["env_kwargs"])
    except ConfigError as err:
        raise ConfigError(str(err)) from None
    budget = data.get("n_timesteps", hp.get("n_timesteps"))
    if budget is None and not need_budget:
        budget = 0
    n_timesteps = _integer("n_timesteps", budget, 0 if not need_budget else 1)
    if algo in SUPERVISED_ALGOS:
        try:
            hp = check_hyperparams(algo, hp)
        except ConfigError as err:
            raise ConfigError(str(err)) from None
    else:
        hp.setdefault("policy", DEFAULT_POLICY[algo])
        _check_sb3(algo, hp, trust=trust)
    threads = _integer("torch_threads", data.get("torch_threads", 1), 1)
    validation_seed = _integer("validation_seed", data.get("validation_seed", VALIDATION_SEED), 0)
    every = data.get("checkpoint_every_s", CHECKPOINT_EVERY_S)
    if isinstance(every, bool) or not isinstance(every, int | float) or not 0 <= every < math.inf:
        raise ConfigError(
            f"checkpoint_every_s must be a number of seconds >= 0; got {every!r:.80}"
        )
    device = data.get("device")
    if device is not None and device not in ("cpu", "cuda"):
        raise ConfigError(f"device must be 'cpu' or 'cuda'; got {device!r:.80}")
    texts: dict[str, Any] = {}
    for key in ("hyperparams_file", "hyperparams_key", "timesteps_unit", "source", "zoo_algo"):
        value = data.get(key)
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"{key} must be a string; got {value!r:.80}")
        texts[key] = value
    for key in ("overrides", "sweep", "versions"):
        _mapping(key, data.get(key))
    return RunConfig(
        algo=str(algo),
        env_id=env_id,
        seed=seed,
        n_timesteps=n_timesteps,
        hyperparams=hp,
        env_kwargs=env_kwargs,
        overrides=dict(data.get("overrides") or {}),
        torch_threads=threads,
        validation_seed=validation_seed,
        validate_distributions=bool(data.get("validate_distributions", False)),
        checkpoint_every_s=float(every),
        device=device,
        sweep=data.get("sweep"),
        command=None if data.get("command") is None else str(data["command"]),
        versions=data.get("versions"),
        run_dir=None if data.get("run_dir") is None else str(data["run_dir"]),
        **texts,
    )


def read_run_config(run_dir: str | Path, *, trust: bool = False) -> RunConfig:
    """The validated :class:`RunConfig` of a run folder's ``config.yml``.

    Raises
    ------
    ConfigError
        ``"<folder>/config.yml: <key> must ...; got ..."``, or a missing / unreadable file.
    """
    path = Path(run_dir) / "config.yml"
    if not path.is_file():
        raise ConfigError(
            f"{run_dir} is not a run folder (no config.yml); runs are written by `obsgym train`"
        )
    data = safe_yaml(path)
    try:
        return validate_config(data, trust=trust)
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None


# ----------------------------------------------------------------- the one resolver
def resolve_run_config(
    algo: str,
    env_id: str,
    *,
    timesteps: int | None = None,
    seed: int = 0,
    hyperparams: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    hyperparams_file: Path | None = None,
    threads: int = 1,
    device: str = "auto",
    validate_distributions: bool = False,
    checkpoint_every: float = CHECKPOINT_EVERY_S,
    trust: bool = False,
) -> RunConfig:
    """The exact config of a new run: its hyperparameter entry plus the command line's.

    Parameters
    ----------
    algo : {"ppo", "sac", "td3", "recurrent-ppo", "kalmannet", "gru"}
    env_id : str
        A registered id (``obsgym/`` may be left out, any case).
    timesteps : int, optional
        Replaces the entry's ``n_timesteps``.
    seed : int
    hyperparams : dict, optional
        Merged into the entry (nested mappings key by key).
    env_kwargs : dict, optional
        Merged into the entry's ``env_kwargs``.
    hyperparams_file : Path, optional
        Instead of ``train/hyperparams/<algo>.yml``.
    threads : int
        ``torch.set_num_threads``.
    device : {"auto", "cpu", "cuda"}
        kalmannet and gru (SB3 agents train on the CPU).
    validate_distributions : bool
        SB3: keep torch's argument checks of the policy's action distributions.
    checkpoint_every : float
        Wall-clock seconds between two checkpoints (:data:`CHECKPOINT_EVERY_S`).
    trust : bool
        Admit wrapper and callback names outside :data:`train.names.ALLOWED_NAMES`
        (``--trust-code``).

    Raises
    ------
    ConfigError
        Anything outside the schema, before any run folder exists.
    """
    if algo not in ALGOS + SUPERVISED_ALGOS:
        raise ConfigError(
            f"algo must be one of {', '.join(ALGOS + SUPERVISED_ALGOS)}; got {algo!r}"
        )
    env_id = resolve_env_id(env_id)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be an integer >= 0; got {seed!r}")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ConfigError(f"threads must be an integer >= 1; got {threads!r}")
    supervised = algo in SUPERVISED_ALGOS
    if supervised:
        file = hyperparams_file or supervised_hyperparams_path(algo)
        entry, key = load_entry(algo, env_id, hyperparams_file)
    else:
        file = hyperparams_file or hyperparams_path(algo)
        entry, key = load_hyperparams(algo, env_id, hyperparams_file)
    hp = merge(entry, hyperparams or {})
    merged = merge(hp.get("env_kwargs") or {}, env_kwargs or {})
    if not isinstance(merged, dict):
        raise ConfigError(f"env_kwargs must be a mapping; got {merged!r}")
    hp["env_kwargs"] = merged
    if timesteps is not None:
        hp["n_timesteps"] = timesteps
    if not supervised:
        if "n_timesteps" not in hp:
            raise ConfigError(
                f"the hyperparameters of {env_id} ({key}) set no n_timesteps; pass --timesteps"
            )
        n = as_integer("timesteps", hp["n_timesteps"])
        if n <= 0:
            raise ConfigError(f"timesteps must be positive; got {n}")
        hp["n_timesteps"] = n
        hp.setdefault("n_envs", 1)
        for name in _SB3_INTEGERS:
            if name in hp:
                hp[name] = as_integer(name, hp[name])  # 1e6 in YAML is a float
    else:
        hp = check_hyperparams(algo, hp)
    data: dict[str, Any] = {
        "algo": algo,
        "env_id": env_id,
        "seed": seed,
        "n_timesteps": hp["n_timesteps"],
        "hyperparams": hp,
        "env_kwargs": hp["env_kwargs"],
        "hyperparams_file": str(file),
        "hyperparams_key": key,
        "overrides": {"hyperparams": hyperparams or {}, "env_kwargs": env_kwargs or {}},
        "torch_threads": threads,
        "validation_seed": VALIDATION_SEED,
        "checkpoint_every_s": checkpoint_every,
    }
    if supervised:
        data["timesteps_unit"] = _UNIT_SUPERVISED
        data["device"] = resolve_device(device)
    else:
        if device != "auto":
            raise ConfigError(
                f"device applies to {', '.join(SUPERVISED_ALGOS)}; got {device!r} for {algo}"
            )
        data["validate_distributions"] = bool(validate_distributions)
    return validate_config(data, trust=trust)
