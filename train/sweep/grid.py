"""The sweep specification: env ids x algorithms x hyperparameter overrides x seeds.

A :class:`SweepSpec` comes from the command line (:func:`spec_from_flags`) or from a sweep YAML
(:func:`spec_from_yaml`); both are validated completely before Ray starts, so a typo costs one line,
not a cluster job. A sweep YAML
holds the same keys as the flags::

    env: [LTIGain-v0, LTIEstimate-v0]      # one id or a list
    algo: [ppo, sac]                       # one name or a list
    seeds: [0, 1, 2, 3]                    # or "0-3"
    hyperparams:                           # a list of override sets (one per configuration)
      - {}                                 #   the shipped entry itself
      - {gamma: 0.9, policy_kwargs: {log_std_init: -1.5}}
    timesteps: 100000                      # optional: every trial's budget
    env_kwargs: {history: 8}               # optional: for every trial
    runs_dir: runs

On the command line, ``--hyperparams KEY=V1|V2 ...`` gives alternatives per key and the
configurations are their product (``gamma=0.5|0.9 n_epochs=5|10``: four).

:func:`validate` resolves every trial of the grid as its worker will (:func:`check_trials`: the
trainer's own checks of hyperparameters and env keywords, and every class the entry names through
the allowlist of :func:`train.names.check_name`), so no bad trial reaches Ray.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import re
import shlex
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from train.assignments import numbers, parse_assignments, set_dotted
from train.config import ALGOS, resolve_env_id
from train.entries import load_hyperparams
from train.errors import ConfigError, RunFolderError
from train.io import slug
from train.names import import_class, zoo_entries
from train.runs.config import RunConfig, resolve_run_config
from train.runs.hyperparams import SUPERVISED_ALGOS

__all__ = [
    "SEARCHERS", "YAML_KEYS", "SweepSpec", "Trial", "check_trials", "config_id", "expand",
    "grid_overrides", "parse_seeds", "spec_from_flags", "spec_from_yaml", "trial_config",
    "trial_id",
]  # fmt: skip

#: Keys a sweep YAML may hold.
YAML_KEYS = (
    "env", "algo", "seeds", "hyperparams", "timesteps", "env_kwargs", "runs_dir", "threads",
    "cpus_per_trial", "gpus_per_trial", "max_failures", "search", "trials", "name",
)  # fmt: skip

_SEED = re.compile(r"^(\d+)(?:-(\d+))?$")

#: Values of ``--search``.
SEARCHERS = ("optuna",)


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (see the module docstring).

    Attributes
    ----------
    env_ids : tuple of str
        Registered ids (namespace included).
    algos : tuple of str
        Names from :data:`train.config.ALGOS` (SB3) or
        :data:`train.runs.hyperparams.SUPERVISED_ALGOS` (``kalmannet``, ``gru``).
    seeds : tuple of int
    hyperparams : tuple of dict
        Override sets; each is merged into the shipped entry like ``--hyperparams``.
    timesteps : int or None
        Every trial's budget (None: each entry's ``n_timesteps``).
    env_kwargs : dict
    runs_dir : str
        Absolute path of the runs folder (Ray workers change their working directory).
    threads, cpus_per_trial, gpus_per_trial, max_failures
        Per-trial torch threads, Ray CPU and GPU reservations, and retries.
    search : str or None
        ``"optuna"`` for a hyperparameter search instead of a grid.
    trials : int
        Number of search trials (``search`` only).
    name : str
        The sweep's folder name under ``<runs_dir>/sweeps/``.
    """

    env_ids: tuple[str, ...]
    algos: tuple[str, ...]
    seeds: tuple[int, ...]
    hyperparams: tuple[dict[str, Any], ...] = ({},)
    timesteps: int | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    runs_dir: str = "runs"
    threads: int = 1
    cpus_per_trial: float = 1.0
    gpus_per_trial: float = 0.0
    max_failures: int = 2
    search: str | None = None
    trials: int = 0
    name: str = "sweep"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (:meth:`from_dict` inverts it)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any, *, trust: bool = False) -> SweepSpec:
        """The validated spec of a recorded dict (``sweep.json``); :class:`ConfigError` if not.

        ``trust`` is passed on to :func:`validate` (names of callables in the records resolve from
        the allowlist of :func:`train.names.import_class` unless it is set).
        """
        if not isinstance(d, dict):
            raise ConfigError(f"the sweep spec must be a mapping; got {type(d).__name__}")
        names = set(_SPEC_FIELDS)
        unknown = sorted(map(str, set(d) - names))
        missing = sorted(set(_REQUIRED) - set(d))
        if unknown or missing:
            raise ConfigError(
                f"the sweep spec must hold the keys {', '.join(_SPEC_FIELDS)}; got "
                + (f"unknown {', '.join(map(repr, unknown))}" if unknown else "")
                + (" and " if unknown and missing else "")
                + (f"missing {', '.join(map(repr, missing))}" if missing else "")
            )
        runs_dir = d.get("runs_dir", "")
        if not isinstance(runs_dir, str) or not Path(runs_dir).is_absolute():
            raise ConfigError(
                "runs_dir of a recorded spec must be absolute (SweepRecords.spec_dict resolves "
                f"the records' relative one); got {runs_dir!r}"
            )
        d = dict(d)
        for key in ("env_ids", "algos", "seeds", "hyperparams"):
            if key in d:
                if not isinstance(d[key], (list, tuple)):
                    raise ConfigError(f"{key} must be a list; got {d[key]!r}")
                d[key] = tuple(d[key])
        return validate(cls(**d), trust=trust)


#: Fields of a spec, in order, and the ones without a default.
_SPEC_FIELDS = tuple(SweepSpec.__dataclass_fields__)
_REQUIRED = ("env_ids", "algos", "seeds")


@dataclass(frozen=True)
class Trial:
    """One ``obsgym train`` run of a sweep; ``trial_id`` is :func:`trial_id`'s."""

    trial_id: str
    env_id: str
    algo: str
    seed: int
    hyperparams: dict[str, Any]
    timesteps: int | None
    env_kwargs: dict[str, Any]
    threads: int
    runs_dir: str

    def train_argv(self) -> list[str]:
        """The ``obsgym train`` arguments that reproduce this trial."""
        argv = ["train", "--algo", self.algo, "--env", self.env_id, "--seed", str(self.seed)]
        if self.timesteps is not None:
            argv += ["--timesteps", str(self.timesteps)]
        if self.hyperparams:
            argv += ["--hyperparams", *_assignments(self.hyperparams)]
        if self.env_kwargs:
            argv += ["--env-kwargs", *_assignments(self.env_kwargs)]
        argv += ["--runs-dir", self.runs_dir, "--threads", str(self.threads)]
        return argv

    def command(self) -> str:
        """``obsgym train ...`` as a shell command line."""
        return "obsgym " + shlex.join(self.train_argv())


def trial_id(env_id: str, algo: str, hyperparams: dict[str, Any], seed: int) -> str:
    """``<env>.<algo>.<config id>.s<seed>``: a trial's id, stable across resumes."""
    return f"{slug(env_id)}.{algo}.{config_id(hyperparams)}.s{seed}"


def _assignments(d: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key, val in d.items():
        name = f"{prefix}{key}"
        if isinstance(val, dict) and val:
            out += _assignments(val, name + ".")
        else:
            out.append(f"{name}={json.dumps(val)}")
    return out


def config_id(hyperparams: dict[str, Any]) -> str:
    """Eight hex digits naming an override set (``"default"`` for none)."""
    if not hyperparams:
        return "default"
    text = json.dumps(hyperparams, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:8]


def parse_seeds(items: Any, what: str = "--seeds") -> tuple[int, ...]:
    """Seeds from ints and ranges: ``[0, "2-4"]`` -> ``(0, 2, 3, 4)``; ``"0-3"`` -> ``(0, .., 3)``.

    Examples
    --------
    >>> parse_seeds(["0-2", "7"])
    (0, 1, 2, 7)
    """
    if isinstance(items, (int, str)):
        items = [items]
    if not isinstance(items, (list, tuple)):
        raise ConfigError(f"{what} must be a list of seeds or ranges like 0-3; got {items!r}")
    seeds: list[int] = []
    for item in items:
        m = _SEED.match(str(item).strip())
        if isinstance(item, bool) or m is None or (m[2] is not None and int(m[2]) < int(m[1])):
            raise ConfigError(
                f"{what} must be non-negative integers or ranges like 0-3; got {item!r}"
            )
        seeds += range(int(m[1]), int(m[2] or m[1]) + 1)
    return tuple(dict.fromkeys(seeds))


def grid_overrides(items: list[str] | None) -> tuple[dict[str, Any], ...]:
    """``["gamma=0.5|0.9", "n_epochs=5"]`` -> the product of the alternatives, as override sets."""
    if not items:
        return ({},)
    keys, choices = [], []
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--hyperparams items must look like key=value; got {item!r}")
        if any(not alt.strip() for alt in text.split("|")):
            raise ConfigError(
                f"--hyperparams alternatives must be non-empty values separated by '|'; "
                f"got {item!r}"
            )
        keys.append(key.strip())
        choices.append([parse_assignments([f"k={alt}"])["k"] for alt in text.split("|")])
    out: list[dict[str, Any]] = []
    for combo in itertools.product(*choices):
        out.append({})
        for key, val in zip(keys, combo):
            set_dotted(out[-1], key, val)
    return tuple(out)


def spec_from_flags(
    env: list[str] | None, algo: list[str] | None, seeds: list[str] | None,
    hyperparams: list[str] | None = None, *, trust: bool = False, **options: Any,
) -> SweepSpec:  # fmt: skip
    """The spec of ``obsgym sweep --env .. --algo .. --seeds .. --hyperparams ..``.

    ``trust``: names of callables may resolve outside the allowlist (:func:`trial_config`).
    """
    return validate(
        SweepSpec(
            env_ids=tuple(env or ()),
            algos=tuple(algo or ()),
            seeds=parse_seeds(seeds if seeds is not None else [0]),
            hyperparams=grid_overrides(hyperparams),
            **{k: v for k, v in options.items() if v is not None},
        ),
        trust=trust,
    )


def spec_from_yaml(path: Path, *, trust: bool = False, **overrides: Any) -> SweepSpec:
    """The spec of a sweep YAML; ``overrides`` (flags given explicitly) win over its keys.

    ``trust``: names of callables may resolve outside the allowlist (:func:`trial_config`).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sweep YAML must be an existing file; got {str(path)!r}")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"sweep YAML {path} must be UTF-8 text; got byte {err.object[err.start]:#04x} "
            f"at offset {err.start}"
        ) from None
    except OSError as err:
        reason = err.strerror or err
        raise ConfigError(f"sweep YAML {path} must be readable; got {reason}") from None
    try:
        raw = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        where = getattr(err, "problem_mark", None)
        at = f" at line {where.line + 1}, column {where.column + 1}" if where is not None else ""
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ConfigError(f"sweep YAML {path} must be valid YAML; got {problem}{at}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"sweep YAML {path} must hold a mapping; got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(YAML_KEYS))
    if unknown:
        raise ConfigError(
            f"sweep YAML {path} has unknown key(s) {', '.join(map(repr, unknown))}; "
            f"expected keys among {', '.join(YAML_KEYS)}"
        )
    raw = numbers(raw)
    hp = raw.get("hyperparams", [{}])
    if isinstance(hp, dict):
        hp = [hp]
    if not isinstance(hp, list) or not all(isinstance(h, dict) for h in hp):
        raise ConfigError(f"sweep YAML {path}: hyperparams must be a list of mappings; got {hp!r}")

    def as_tuple(value: Any) -> tuple[Any, ...]:
        if isinstance(value, (list, tuple)):
            return tuple(value)
        return () if value is None else (value,)

    fields: dict[str, Any] = {
        "env_ids": as_tuple(raw.get("env")),
        "algos": as_tuple(raw.get("algo")),
        "seeds": parse_seeds(raw.get("seeds", [0]), f"sweep YAML {path}: seeds"),
        "hyperparams": tuple(hp) or ({},),
    }
    fields.update({key: raw[key] for key in YAML_KEYS[4:] if key in raw})
    fields.update({key: val for key, val in overrides.items() if val is not None})
    try:
        spec = SweepSpec(**fields)
    except TypeError as err:
        raise ConfigError(f"sweep YAML {path}: {err}") from None
    return validate(spec, trust=trust)


def _positive_int(name: str, value: Any, low: int = 1) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        adjective = "positive" if low == 1 else "non-negative"
        raise ConfigError(f"{name} must be a {adjective} integer; got {value!r}")


def _number_at_least(name: str, value: Any, low: float, strict: bool) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not (value > low if strict else value >= low):  # NaN compares False
        raise ConfigError(
            f"{name} must be a number {'>' if strict else '>='} {low:g}; got {value!r}"
        )


def check_name(name: Any) -> str:
    """``name`` if it is a plain folder name (not ``.``, ``..``, no separator); else ConfigError."""
    text = name if isinstance(name, str) else None
    if (
        text is None
        or text.strip() in ("", ".", "..")
        or any(c in text for c in "/\\\0")
        or any(ord(c) < 32 for c in text)
    ):
        raise ConfigError(
            f"name must be a folder name (not '.' or '..', no '/', '\\' or control "
            f"characters); got {name!r}"
        )
    return text


def validate(spec: SweepSpec, *, trust: bool = False) -> SweepSpec:
    """The spec with ids resolved and paths absolute; :class:`ConfigError` on any bad field.

    Every trial of the grid is resolved as its worker will resolve it (:func:`check_trials`), so a
    bad value costs one line before Ray starts.
    """
    for empty, what in (
        (spec.env_ids, "env must name at least one id; got none"),
        (spec.algos, "algo must name at least one algorithm; got none"),
        (spec.seeds, "seeds must hold at least one seed; got none"),
        (spec.hyperparams, "hyperparams must hold at least one override set"),
    ):
        if not empty:
            raise ConfigError(f"the grid is empty: {what}")
    for env_id in spec.env_ids:
        if not isinstance(env_id, str):
            raise ConfigError(f"env must name registered ids; got {env_id!r}")
    env_ids = tuple(dict.fromkeys(resolve_env_id(e) for e in spec.env_ids))
    known = ALGOS + SUPERVISED_ALGOS
    for algo in spec.algos:
        if not isinstance(algo, str) or algo not in known:
            raise ConfigError(f"algo must be one of {', '.join(known)}; got {algo!r}")
    for seed in spec.seeds:
        _positive_int("seeds", seed, low=0)
    for hp in spec.hyperparams:
        if not isinstance(hp, dict):
            raise ConfigError(f"hyperparams must be a list of mappings; got {hp!r}")
    for algo in spec.algos:
        for env_id in env_ids:
            if algo in SUPERVISED_ALGOS:
                resolve_run_config(algo, env_id, device="cpu")
            else:
                load_hyperparams(algo, env_id)
    if spec.timesteps is not None:
        _positive_int("timesteps", spec.timesteps)
    if not isinstance(spec.env_kwargs, dict):
        raise ConfigError(f"env_kwargs must be a mapping; got {spec.env_kwargs!r}")
    _positive_int("threads", spec.threads)
    _number_at_least("cpus_per_trial", spec.cpus_per_trial, 0.0, strict=True)
    _number_at_least("gpus_per_trial", spec.gpus_per_trial, 0.0, strict=False)
    _positive_int("max_failures", spec.max_failures, low=0)
    if not isinstance(spec.runs_dir, str) or not spec.runs_dir.strip():
        raise ConfigError(f"runs_dir must be a folder path; got {spec.runs_dir!r}")
    if spec.search is not None:
        from train.sweep.search import SEARCH_SPACES

        if spec.search not in SEARCHERS:
            raise ConfigError(f"search must be one of {', '.join(SEARCHERS)}; got {spec.search!r}")
        if len(env_ids) != 1 or len(spec.algos) != 1:
            raise ConfigError(
                f"search needs exactly one env id and one algorithm; got {len(env_ids)} id(s) "
                f"and {len(spec.algos)} algorithm(s)"
            )
        if spec.algos[0] not in SEARCH_SPACES:
            raise ConfigError(
                f"search algo must be one of {', '.join(SEARCH_SPACES)}; got {spec.algos[0]!r}"
            )
        if len(spec.hyperparams) != 1:
            raise ConfigError(
                f"search takes one fixed override set (the searcher adds the rest); "
                f"got {len(spec.hyperparams)}"
            )
        _positive_int("trials (with search)", spec.trials)
    elif spec.trials:
        raise ConfigError(f"trials needs search (--search optuna); got trials={spec.trials!r}")
    check_name(spec.name)
    out = dataclasses.replace(
        spec,
        env_ids=env_ids,
        algos=tuple(dict.fromkeys(spec.algos)),
        runs_dir=str(Path(spec.runs_dir).expanduser().resolve()),
        cpus_per_trial=float(spec.cpus_per_trial),
        gpus_per_trial=float(spec.gpus_per_trial),
    )
    check_trials(out, trust=trust)
    return out


def trial_config(trial: Trial, *, trust: bool = False) -> RunConfig:
    """The config ``obsgym train`` resolves for ``trial``'s flags (what its worker trains).

    ``trust`` admits names of wrappers and callbacks outside the allowlist
    (:func:`train.runs.config.resolve_run_config`); they are then imported here, so a name that does
    not resolve fails now, not in the worker.
    """
    cfg = resolve_run_config(
        trial.algo, trial.env_id, timesteps=trial.timesteps, seed=trial.seed,
        hyperparams=trial.hyperparams, env_kwargs=trial.env_kwargs, threads=trial.threads,
        trust=trust,
    )  # fmt: skip
    if trust:  # the allowlist's names exist; a trusted one is imported to see that it does
        for key in ("env_wrapper", "vec_env_wrapper", "callback"):
            for name, _ in zoo_entries(cfg.hyperparams.get(key), key):
                import_class(name, key, trust=True)
    return cfg


def check_trials(spec: SweepSpec, *, trust: bool = False) -> None:
    """Resolve every trial of ``spec`` as its worker will (:class:`ConfigError` naming the trial).

    The checks are the trainer's own (:func:`train.runs.config.resolve_run_config`: hyperparameter
    ranges, env keywords, evaluation settings, and every wrapper and callback name through the
    allowlist of :func:`train.names.check_name`).
    """
    for trial in expand(spec):
        try:
            trial_config(trial, trust=trust)
        except (ConfigError, RunFolderError) as err:
            flags = " ".join(_assignments(trial.hyperparams)) or "the shipped entry"
            raise ConfigError(f"trial {trial.trial_id} ({flags}): {err}") from None


def expand(spec: SweepSpec) -> list[Trial]:
    """The trials of a grid, in order env id, algorithm, override set, seed.

    With ``spec.search`` the grid is the search's fixed part (one id, one algorithm, the first
    seed); the searcher adds the hyperparameters.
    """
    seeds = spec.seeds[:1] if spec.search else spec.seeds
    return [
        Trial(
            trial_id=trial_id(env_id, algo, hp, seed), env_id=env_id, algo=algo, seed=int(seed),
            hyperparams=hp, timesteps=spec.timesteps, env_kwargs=dict(spec.env_kwargs),
            threads=spec.threads, runs_dir=spec.runs_dir,
        )
        for env_id, algo, hp, seed in itertools.product(
            spec.env_ids, spec.algos, spec.hyperparams, seeds
        )
    ]
