"""The sweep specification: env ids x algorithms x hyperparameter overrides x seeds.

A :class:`SweepSpec` comes from the command line (:func:`spec_from_flags`) or
from a sweep YAML (:func:`spec_from_yaml`); both are validated completely
before Ray starts, so a typo costs one line, not a cluster job. A sweep YAML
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

On the command line, ``--hyperparams KEY=V1|V2 ...`` gives alternatives per key and
the configurations are their product (``gamma=0.5|0.9 n_epochs=5|10``: four).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import shlex
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from train.config import (
    ALGOS,
    CLIError,
    load_hyperparams,
    numbers,
    parse_assignments,
    resolve_env_id,
    set_dotted,
)
from train.io import slug

__all__ = [
    "SEARCHERS",
    "YAML_KEYS",
    "SweepSpec",
    "Trial",
    "config_id",
    "expand",
    "grid_overrides",
    "parse_seeds",
    "spec_from_flags",
    "spec_from_yaml",
]

#: Keys a sweep YAML may hold.
YAML_KEYS = (
    "env",
    "algo",
    "seeds",
    "hyperparams",
    "timesteps",
    "env_kwargs",
    "runs_dir",
    "threads",
    "cpus_per_trial",
    "gpus_per_trial",
    "max_failures",
    "search",
    "trials",
    "name",
)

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
        :data:`train.supervised.config.SUPERVISED_ALGOS` (``kalmannet``, ``gru``).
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
    def from_dict(cls, d: dict[str, Any]) -> SweepSpec:
        d = dict(d)
        for key in ("env_ids", "algos", "seeds", "hyperparams"):
            d[key] = tuple(d[key])
        return validate(cls(**d))


@dataclass(frozen=True)
class Trial:
    """One ``obsgym train`` run of a sweep.

    ``trial_id`` is stable across resumes: ``<env>.<algo>.<config id>.s<seed>``.
    """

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
        raise CLIError(f"{what} must be a list of seeds or ranges like 0-3; got {items!r}")
    seeds: list[int] = []
    for item in items:
        m = _SEED.match(str(item).strip())
        if isinstance(item, bool) or m is None or (m[2] is not None and int(m[2]) < int(m[1])):
            raise CLIError(f"{what} must be non-negative integers or ranges like 0-3; got {item!r}")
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
            raise CLIError(f"--hyperparams items must look like key=value; got {item!r}")
        keys.append(key.strip())
        choices.append([parse_assignments([f"k={alt}"])["k"] for alt in text.split("|")])
    out = []
    for combo in itertools.product(*choices):
        d: dict[str, Any] = {}
        for key, val in zip(keys, combo):
            set_dotted(d, key, val)
        out.append(d)
    return tuple(out)


def spec_from_flags(
    env: list[str] | None,
    algo: list[str] | None,
    seeds: list[str] | None,
    hyperparams: list[str] | None = None,
    **options: Any,
) -> SweepSpec:
    """The spec of ``obsgym sweep --env .. --algo .. --seeds .. --hyperparams ..``."""
    return validate(
        SweepSpec(
            env_ids=tuple(env or ()),
            algos=tuple(algo or ()),
            seeds=parse_seeds(seeds if seeds is not None else [0]),
            hyperparams=grid_overrides(hyperparams),
            **{k: v for k, v in options.items() if v is not None},
        )
    )


def spec_from_yaml(path: Path, **overrides: Any) -> SweepSpec:
    """The spec of a sweep YAML; ``overrides`` (flags given explicitly) win over its keys."""
    path = Path(path)
    if not path.is_file():
        raise CLIError(f"sweep YAML must be an existing file; got {str(path)!r}")
    with open(path, encoding="utf-8") as fh:
        try:
            raw = yaml.safe_load(fh) or {}
        except yaml.YAMLError as err:
            raise CLIError(f"sweep YAML {path} must be valid YAML; got {err}") from err
    if not isinstance(raw, dict):
        raise CLIError(f"sweep YAML {path} must hold a mapping; got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(YAML_KEYS))
    if unknown:
        raise CLIError(
            f"sweep YAML {path} has unknown key(s) {', '.join(map(repr, unknown))}; "
            f"expected keys among {', '.join(YAML_KEYS)}"
        )
    raw = numbers(raw)
    hp = raw.get("hyperparams", [{}])
    if isinstance(hp, dict):
        hp = [hp]
    if not isinstance(hp, list) or not all(isinstance(h, dict) for h in hp):
        raise CLIError(f"sweep YAML {path}: hyperparams must be a list of mappings; got {hp!r}")
    fields: dict[str, Any] = {
        "env_ids": _as_tuple(raw.get("env")),
        "algos": _as_tuple(raw.get("algo")),
        "seeds": parse_seeds(raw.get("seeds", [0]), f"sweep YAML {path}: seeds"),
        "hyperparams": tuple(hp) or ({},),
    }
    for key in YAML_KEYS[4:]:
        if key in raw:
            fields[key] = raw[key]
    for key, val in overrides.items():
        if val is not None:
            fields[key] = val
    return validate(SweepSpec(**fields))


def _as_tuple(value: Any) -> tuple[Any, ...]:
    if value is None:
        return ()
    if isinstance(value, (list, tuple)):
        return tuple(value)
    return (value,)


def validate(spec: SweepSpec) -> SweepSpec:
    """The spec with ids resolved and paths absolute; :class:`CLIError` on any bad field."""
    if not spec.env_ids:
        raise CLIError("the grid is empty: env must name at least one id; got none")
    if not spec.algos:
        raise CLIError("the grid is empty: algo must name at least one algorithm; got none")
    if not spec.seeds:
        raise CLIError("the grid is empty: seeds must hold at least one seed; got none")
    if not spec.hyperparams:
        raise CLIError("the grid is empty: hyperparams must hold at least one override set")
    env_ids = tuple(dict.fromkeys(resolve_env_id(str(e)) for e in spec.env_ids))
    from train.run_config import resolve_run_config
    from train.supervised.config import SUPERVISED_ALGOS

    known = ALGOS + SUPERVISED_ALGOS
    for algo in spec.algos:
        if algo not in known:
            raise CLIError(f"algo must be one of {', '.join(known)}; got {algo!r}")
    for algo in spec.algos:
        for env_id in env_ids:
            if algo in SUPERVISED_ALGOS:
                resolve_run_config(algo, env_id, device="cpu")
            else:
                load_hyperparams(algo, env_id)
    if spec.timesteps is not None and (not isinstance(spec.timesteps, int) or spec.timesteps < 1):
        raise CLIError(f"timesteps must be a positive integer; got {spec.timesteps!r}")
    if not isinstance(spec.env_kwargs, dict):
        raise CLIError(f"env_kwargs must be a mapping; got {spec.env_kwargs!r}")
    if not isinstance(spec.threads, int) or spec.threads < 1:
        raise CLIError(f"threads must be a positive integer; got {spec.threads!r}")
    if not spec.cpus_per_trial > 0:
        raise CLIError(f"cpus_per_trial must be > 0; got {spec.cpus_per_trial!r}")
    if not spec.gpus_per_trial >= 0:
        raise CLIError(f"gpus_per_trial must be >= 0; got {spec.gpus_per_trial!r}")
    if not isinstance(spec.max_failures, int) or spec.max_failures < 0:
        raise CLIError(f"max_failures must be a non-negative integer; got {spec.max_failures!r}")
    if spec.search is not None:
        from train.sweep.search import SEARCH_SPACES

        if spec.search not in SEARCHERS:
            raise CLIError(f"search must be one of {', '.join(SEARCHERS)}; got {spec.search!r}")
        if len(env_ids) != 1 or len(spec.algos) != 1:
            raise CLIError(
                f"search needs exactly one env id and one algorithm; got {len(env_ids)} id(s) "
                f"and {len(spec.algos)} algorithm(s)"
            )
        if spec.algos[0] not in SEARCH_SPACES:
            raise CLIError(
                f"search algo must be one of {', '.join(SEARCH_SPACES)}; got {spec.algos[0]!r}"
            )
        if len(spec.hyperparams) != 1:
            raise CLIError(
                f"search takes one fixed override set (the searcher adds the rest); "
                f"got {len(spec.hyperparams)}"
            )
        if not isinstance(spec.trials, int) or spec.trials < 1:
            raise CLIError(f"trials must be a positive integer with search; got {spec.trials!r}")
    elif spec.trials:
        raise CLIError(f"trials needs search (--search optuna); got trials={spec.trials}")
    if not str(spec.name) or "/" in str(spec.name):
        raise CLIError(f"name must be a folder name without '/'; got {spec.name!r}")
    return SweepSpec(
        **{
            **spec.to_dict(),
            "env_ids": env_ids,
            "algos": tuple(dict.fromkeys(spec.algos)),
            "runs_dir": str(Path(spec.runs_dir).expanduser().resolve()),
            "cpus_per_trial": float(spec.cpus_per_trial),
            "gpus_per_trial": float(spec.gpus_per_trial),
        }
    )


def expand(spec: SweepSpec) -> list[Trial]:
    """The trials of a grid, in order env id, algorithm, override set, seed.

    With ``spec.search`` the grid is the search's fixed part (one id, one
    algorithm, the first seed); the searcher adds the hyperparameters.
    """
    seeds = spec.seeds[:1] if spec.search else spec.seeds
    trials = []
    for env_id, algo, hp, seed in itertools.product(
        spec.env_ids, spec.algos, spec.hyperparams, seeds
    ):
        trials.append(
            Trial(
                trial_id=f"{slug(env_id)}.{algo}.{config_id(hp)}.s{seed}",
                env_id=env_id,
                algo=algo,
                seed=int(seed),
                hyperparams=hp,
                timesteps=spec.timesteps,
                env_kwargs=dict(spec.env_kwargs),
                threads=spec.threads,
                runs_dir=spec.runs_dir,
            )
        )
    return trials
