"""rl-zoo3 run folders, read without executing anything they contain.

rl-zoo3 saves a run as::

    <log folder>/<algo>/<env>_<N>/
        <env>.zip                the final model (SB3's zip: cloudpickled entries + weights)
        best_model.zip           its EvalCallback's best model (if it evaluated)
        <env>/config.yml         the hyperparameters, a YAML-dumped OrderedDict
        <env>/args.yml           the command line, the same way
        <env>/vecnormalize.pkl   a pickled VecNormalize (if the entry normalises)

with ``<env>`` the id with ``/`` replaced by ``-`` (``obsgym-LTIGain-v0``) and
``<algo>`` zoo's name (``ppo_lstm`` for obsgym's ``recurrent-ppo``).

Nothing here unpickles or evaluates: the YAML files are read by a ``SafeLoader`` that knows one
Python tag, ``collections.OrderedDict``, built as a plain dict from its list of pairs (any other
Python tag is an error); the model is rebuilt from ``config.yml``
(:func:`train.sb3.train.build_algo_kwargs`, the spaces of obsgym's env with the entry's wrappers)
and receives the tensors of the zip's ``policy.pth``, read with ``torch.load(weights_only=True)``;
``vecnormalize.pkl`` is needed only when the entry normalises observations, and is then read only
with ``trust_pickle`` (it is a pickle).
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

import obsgym
from train.config import DEFAULT_POLICY, ZOO_ALGOS
from train.errors import ConfigError, RunFolderError
from train.runs.config import RunConfig, validate_config
from train.runs.records import safe_yaml
from train.sb3.algorithms import algo_class, build_algo_kwargs
from train.sb3.vec_env import NativeVecEnv
from train.sb3.wrappers import make_policy_io

__all__ = [
    "ZOO_TO_OBSGYM", "is_zoo_run", "load_zoo_model", "policy_spaces", "read_zoo_yaml",
    "trained_steps", "zoo_config", "zoo_layout",
]  # fmt: skip

#: rl-zoo3's algorithm folder names -> obsgym's algorithm names.
ZOO_TO_OBSGYM = {"ppo": "ppo", "sac": "sac", "td3": "td3"} | {v: k for k, v in ZOO_ALGOS.items()}

_ORDERED_DICT = "tag:yaml.org,2002:python/object/apply:collections.OrderedDict"
_RUN_NAME = re.compile(r"^(?P<env>.+)_(?P<n>\d+)$")


class _ZooLoader(yaml.SafeLoader):
    """``SafeLoader`` plus ``!!python/object/apply:collections.OrderedDict`` (as a dict)."""


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict[Any, Any]:
    def error(must: str) -> yaml.constructor.ConstructorError:
        return yaml.constructor.ConstructorError(None, None, must, node.start_mark)

    if not isinstance(node, yaml.SequenceNode):
        raise error("an OrderedDict must be given as a list of pairs")
    args = loader.construct_sequence(node, deep=True)
    pairs = args[0] if len(args) == 1 else args
    if not (isinstance(pairs, list)
            and all(isinstance(p, list | tuple) and len(p) == 2 for p in pairs)):  # fmt: skip
        raise error("an OrderedDict must be given as a list of [key, value] pairs")
    return {k: v for k, v in pairs}


_ZooLoader.add_constructor(_ORDERED_DICT, _ordered_dict)


def read_zoo_yaml(path: str | Path) -> dict[str, Any]:
    """A zoo ``config.yml`` / ``args.yml`` as a dict (safe: no object but OrderedDict is built).

    Raises
    ------
    RunFolderError
        If the file is missing, not YAML, holds another Python tag, or is not a mapping.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"{path} does not exist")
    try:
        data = safe_yaml(path, _ZooLoader)
    except ConfigError as err:
        raise RunFolderError(f"{err} (OrderedDict is the one Python tag read)") from None
    if not isinstance(data, dict):
        raise RunFolderError(f"{path} must hold a mapping; got {type(data).__name__}")
    return data


def zoo_layout(path: Path) -> tuple[Path, str] | None:
    """``(run folder, <env>)`` if ``path`` is a zoo run folder or a model zip in one."""
    run_dir = path.parent if path.suffix == ".zip" else path
    match = _RUN_NAME.match(run_dir.name)
    if match is None:
        # The folder of zoo's config.yml itself (<run>/<env>), as a scan of config.yml finds it.
        parent = _RUN_NAME.match(path.parent.name)
        if parent is not None and parent["env"] == path.name and (path / "config.yml").is_file():
            return path.parent, path.name
        return None
    env_name = match["env"]
    if (run_dir / env_name / "config.yml").is_file():
        return run_dir, env_name
    return None


def is_zoo_run(path: str | Path) -> bool:
    """Whether ``path`` is a zoo run folder (``<env>_N``, ``<env>/config.yml``) or a zip in one."""
    return zoo_layout(Path(path)) is not None


def _env_id(env_name: str, args: dict[str, Any]) -> str:
    env = args.get("env")
    if isinstance(env, str) and env in obsgym.env_ids():
        return env
    for env_id in obsgym.env_ids():
        if env_id.replace("/", "-") == env_name:
            return env_id
    raise RunFolderError(
        f"the zoo run of {env_name!r} is not of an obsgym id (its folder names obsgym/<Id> "
        "as obsgym-<Id>)"
    )


def zoo_config(run_dir: Path, env_name: str, *, trust: bool = False) -> RunConfig:
    """The obsgym config of a zoo run (``source: rl-zoo3``), validated as obsgym's own.

    ``algo`` is obsgym's name (``recurrent-ppo`` for ``ppo_lstm``); ``env_kwargs``
    are the command line's (``--env-kwargs``) if given, else the entry's. The
    names of wrappers and callbacks resolve from :data:`train.names.ALLOWED_NAMES`
    only, unless ``trust``.

    Raises
    ------
    RunFolderError
        Naming the file and the key outside the schema.
    """
    params = run_dir / env_name
    hp = read_zoo_yaml(params / "config.yml")
    args = read_zoo_yaml(params / "args.yml") if (params / "args.yml").is_file() else {}
    zoo_algo = str(args.get("algo") or run_dir.parent.name)
    if zoo_algo not in ZOO_TO_OBSGYM:
        raise RunFolderError(f"{run_dir}: algo must be one of {', '.join(ZOO_TO_OBSGYM)} "
                             f"(zoo's names); got {zoo_algo!r}")  # fmt: skip
    algo = ZOO_TO_OBSGYM[zoo_algo]
    for key in ("policy_kwargs", "normalize"):
        if isinstance(hp.get(key), str):
            raise RunFolderError(
                f"{params / 'config.yml'}: {key} is Python code ({hp[key]!r}); obsgym does not "
                "evaluate code from run folders: write it as a YAML mapping"
            )
    # zoo: --env-kwargs on the command line replace the entry's env_kwargs.
    env_kwargs = args.get("env_kwargs") or hp.get("env_kwargs") or {}
    hp["env_kwargs"] = env_kwargs
    hp.setdefault("policy", DEFAULT_POLICY[algo])
    data = {"algo": algo, "env_id": _env_id(env_name, args), "seed": args.get("seed") or 0,
            "hyperparams": hp, "env_kwargs": env_kwargs, "source": "rl-zoo3",
            "zoo_algo": zoo_algo}  # fmt: skip
    try:
        return validate_config(data, trust=trust, need_budget=False)
    except ConfigError as err:
        raise RunFolderError(f"{params / 'config.yml'}: {err}") from None


def policy_spaces(config: RunConfig) -> tuple[Any, Any]:
    """The observation and action spaces of the run's env with its policy's wrappers."""
    env = make_policy_io(NativeVecEnv(config.env_id, 1, env_kwargs=config.env_kwargs),
                         config.hyperparams)  # fmt: skip
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def load_zoo_model(zip_path: str | Path, config: RunConfig, device: str = "cpu") -> Any:
    """The SB3 model of a zoo zip, rebuilt from ``config`` with the zip's ``policy.pth`` weights.

    Only ``policy.pth`` is read from the zip, with ``torch.load(weights_only=True)``
    (tensors only); its cloudpickled ``data`` entry is never loaded.

    Raises
    ------
    RunFolderError
        If the zip or its weights cannot be read, or do not fit the config's model.
    """
    zip_path = Path(zip_path)
    try:
        with zipfile.ZipFile(zip_path) as archive:
            raw = archive.read("policy.pth")
        state = torch.load(io.BytesIO(raw), map_location=device, weights_only=True)
    except (OSError, KeyError, zipfile.BadZipFile) as err:
        raise RunFolderError(f"{zip_path} is not an SB3 model zip with policy.pth "
                             f"({err})") from None  # fmt: skip
    except Exception as err:  # torch: UnpicklingError for anything but tensors
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RunFolderError(f"{zip_path}: policy.pth is not a weights-only state dict "
                             f"({reason})") from None  # fmt: skip
    if not isinstance(state, dict):
        raise RunFolderError(f"{zip_path}: policy.pth must hold a state dict")
    algo = config.algo
    obs_space, act_space = policy_spaces(config)
    hp = config.hyperparams
    kwargs = build_algo_kwargs(algo, hp, int(np.prod(act_space.shape)))
    if algo == "sac" and kwargs.get("target_entropy", "auto") == "auto":
        kwargs["target_entropy"] = float(-np.prod(act_space.shape))  # SB3's "auto", no env here
    cls = algo_class(algo)
    model = cls(hp["policy"], None, device=device, _init_setup_model=False, **kwargs)
    model.observation_space, model.action_space, model.n_envs = obs_space, act_space, 1
    model._setup_model()
    try:
        model.policy.load_state_dict(state)
    except (RuntimeError, KeyError) as err:
        reason = str(err).strip().splitlines()[0]
        raise RunFolderError(f"{zip_path} does not fit the {cls.__name__} of its config.yml: "
                             f"{reason}") from None  # fmt: skip
    return model


def trained_steps(zip_path: Path) -> int | None:
    """``num_timesteps`` from the zip's ``data`` entry, parsed as JSON (no entry is unpickled)."""
    try:
        with zipfile.ZipFile(zip_path) as archive:
            data = json.loads(archive.read("data"))
        return int(data["num_timesteps"])
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return None
