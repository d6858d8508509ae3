"""Saving and loading SB3 agents without pickle: tensors and arrays only, rebuilt from config.

SB3's ``model.zip`` holds cloudpickled objects (schedules, spaces, ...) and
``VecNormalize.save`` pickles the wrapper, so loading either runs whatever code the
file names. An obsgym run folder holds no pickle:

``model.pt`` / ``best_model.pt``
    ``torch.save`` of plain values and tensors, read with ``torch.load(weights_only=True)``:
    the policy's state dict (:meth:`BaseAlgorithm.get_parameters` without the optimisers,
    which only ``train_state.pt`` holds), SB3's extra torch variables (SAC's
    ``log_ent_coef``), the spaces as bounds, the step and update counters.
``vecnormalize.npz``
    ``VecNormalize``'s running mean, variance, count and settings, read with
    ``numpy.load(allow_pickle=False)``.

The algorithm is rebuilt from the run's ``config.yml``
(:func:`train.sb3.algorithms.build_algo_kwargs`) and then receives the tensors, so nothing
in the folder decides which code runs. Files are written through :func:`train.io.atomic_write`.
Pickle-based files (``model.zip``, ``vecnormalize.pkl``: older runs, rl-zoo, plain SB3)
are refused with :class:`RunFolderError` unless the caller opts in (``--trust-pickle``,
:func:`load_legacy_model`, :func:`load_legacy_normalizer`), with a warning.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.save_util import recursive_getattr, recursive_setattr
from stable_baselines3.common.utils import check_for_correct_spaces
from stable_baselines3.common.vec_env import VecNormalize

from train.errors import RunFolderError, UntrustedRunError
from train.io import atomic_write
from train.runs.config import RunConfig
from train.runs.files import load_state, save_torch, writing
from train.sb3.algorithms import algo_class, build_algo_kwargs

__all__ = [
    "BEST_FILE",
    "BEST_NORMALIZER_FILE",
    "FORMAT",
    "LEGACY_FILES",
    "MODEL_FILE",
    "NORMALIZER_FILE",
    "load_arrays",
    "load_legacy_model",
    "load_legacy_normalizer",
    "load_model",
    "load_model_state",
    "load_normalizer",
    "load_normalizer_stats",
    "load_replay_state",
    "model_from_state",
    "model_state",
    "normalizer_settings",
    "replay_bytes",
    "replay_state",
    "save_model",
    "save_normalizer",
]

#: Version tag stored in every model file.
FORMAT = "obsgym-sb3/1"
MODEL_FILE = "model.pt"
BEST_FILE = "best_model.pt"
NORMALIZER_FILE = "vecnormalize.npz"
#: The normaliser statistics saved with ``best_model.pt`` (the ones it was evaluated with).
BEST_NORMALIZER_FILE = "best_vecnormalize.npz"
#: The pickle-based files of older runs (and of rl-zoo / plain SB3).
LEGACY_FILES = ("model.zip", "best_model.zip", "vecnormalize.pkl")


# ------------------------------------------------------------------------- low level
def load_arrays(path: str | Path) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` file, read with ``allow_pickle=False``.

    Raises
    ------
    RunFolderError
        Naming the file, if it is missing, unreadable or holds object arrays.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"{path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except Exception as err:
        raise RunFolderError(
            f"{path} is not a readable array file ({type(err).__name__}: {err})"
        ) from None


def _space_to_state(space: Any, what: str) -> dict[str, Any]:
    if not isinstance(space, spaces.Box):
        raise TypeError(f"{what} must be a Box to be saved without pickle; got {space}")
    return {
        "type": "Box",
        "low": torch.from_numpy(np.asarray(space.low).copy()),
        "high": torch.from_numpy(np.asarray(space.high).copy()),
        "dtype": np.dtype(space.dtype).name,
    }


def _space_from_state(state: Any, path: Path, what: str) -> Any:
    if not isinstance(state, dict) or state.get("type") != "Box":
        raise RunFolderError(f"{path}: {what} must be a saved Box; got {state!r}")
    dtype = np.dtype(str(state["dtype"]))
    return spaces.Box(low=state["low"].numpy(), high=state["high"].numpy(), dtype=dtype)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- model
def _is_optimizer(name: str) -> bool:
    return name.endswith("optimizer")


def model_state(model: Any, *, optimizers: bool = False) -> dict[str, Any]:
    """The tensors, spaces and counters of an SB3 model, as :func:`save_model` writes them.

    ``optimizers``: with the optimisers' state dicts (the training state, not the agent).
    """
    _, variable_names = model._get_torch_save_params()
    params = model.get_parameters()
    return {
        "format": FORMAT,
        "algo_class": type(model).__name__,
        "params": {k: v for k, v in params.items() if optimizers or not _is_optimizer(k)},
        "variables": {
            name: recursive_getattr(model, name).detach().cpu() for name in variable_names
        },
        "observation_space": _space_to_state(model.observation_space, "observation_space"),
        "action_space": _space_to_state(model.action_space, "action_space"),
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
        "episode_num": int(getattr(model, "_episode_num", 0)),
    }


def save_model(model: Any, path: str | Path) -> None:
    """Save an SB3 model's tensors, spaces and counters to ``path`` (atomic, no pickle).

    Parameters
    ----------
    model : BaseAlgorithm
        PPO, SAC, TD3 or RecurrentPPO.
    path : str or Path
        Usually ``<run>/model.pt`` or ``<run>/best_model.pt``.

    Raises
    ------
    RunWriteError
        If the file cannot be written (naming it and the cause); the old file is kept.
    """
    save_torch(model_state(model), path)


def load_model(path: str | Path, config: RunConfig, *, env: Any = None, device: str = "cpu") -> Any:
    """Rebuild the SB3 model of ``config`` and load the tensors of ``path`` into it.

    Parameters
    ----------
    path : str or Path
        A file written by :func:`save_model`.
    config : RunConfig
        The run's ``config.yml`` (``algo``, ``seed``, ``hyperparams``): the
        algorithm, policy and constructor arguments come from here, never
        from the model file.
    env : VecEnv, optional
        To continue training (its spaces must equal the saved ones); without
        it the model can ``predict`` only.
    device : str

    Raises
    ------
    RunFolderError
        If the file is unreadable, holds anything but tensors and plain
        values, was saved by another algorithm, or does not fit the config.
    """
    path = Path(path)
    return model_from_state(load_state(path), config, path, env=env, device=device)


def _check_state(state: dict[str, Any], config: RunConfig, path: Path) -> tuple[Any, Any]:
    """The saved spaces of a model state of ``config``'s algorithm (``RunFolderError`` if not)."""
    if state.get("format") != FORMAT:
        raise RunFolderError(f"{path}: format must be {FORMAT!r}; got {state.get('format')!r}")
    cls = algo_class(config.algo)
    if state.get("algo_class") != cls.__name__:
        raise RunFolderError(
            f"{path}: the model must be a {cls.__name__} (config.yml says algo {config.algo!r}); "
            f"got a {state.get('algo_class')!r}"
        )
    obs_space = _space_from_state(state.get("observation_space"), path, "observation_space")
    act_space = _space_from_state(state.get("action_space"), path, "action_space")
    return obs_space, act_space


def model_from_state(
    state: dict[str, Any], config: RunConfig, path: Path, *, env: Any = None, device: str = "cpu"
) -> Any:
    """The SB3 model of ``config`` with the tensors of ``state`` (read from ``path``)."""
    obs_space, act_space = _check_state(state, config, path)
    cls, hp = algo_class(config.algo), config.hyperparams
    kwargs = build_algo_kwargs(config.algo, hp, int(np.prod(act_space.shape)))
    if env is not None:
        check_for_correct_spaces(env, obs_space, act_space)
        model = cls(hp["policy"], env, seed=config.seed, device=device, **kwargs)
    else:
        if kwargs.get("target_entropy", "auto") == "auto" and config.algo == "sac":
            # SAC reads it off the env it has not got here: -dim(action), SB3's "auto".
            kwargs["target_entropy"] = float(-np.prod(act_space.shape))
        model = cls(
            hp["policy"], None, seed=config.seed, device=device, _init_setup_model=False, **kwargs
        )
        model.observation_space, model.action_space, model.n_envs = obs_space, act_space, 1
        model._setup_model()
    load_model_state(model, state, config, path, device=device)
    return model


def load_model_state(
    model: Any, state: dict[str, Any], config: RunConfig, path: Path, *, device: str = "cpu"
) -> None:
    """Put the tensors and counters of ``state`` (read from ``path``) into ``model``.

    The optimisers keep their state where ``state`` holds none (a saved agent).

    Raises
    ------
    RunFolderError
        If ``state`` is not a model of ``config``'s algorithm and spaces.
    """
    obs_space, act_space = _check_state(state, config, path)
    try:
        check_for_correct_spaces(model, obs_space, act_space)
        params = dict(state["params"])
        for name in model.get_parameters():
            if _is_optimizer(name) and name not in params:
                params[name] = recursive_getattr(model, name).state_dict()
        model.set_parameters(params, exact_match=True, device=device)
        for name, value in dict(state.get("variables") or {}).items():
            recursive_setattr(model, f"{name}.data", value.to(device))
    except (KeyError, ValueError, RuntimeError, AttributeError, TypeError) as err:
        reason = str(err).strip().splitlines()[0]
        raise RunFolderError(
            f"{path} does not fit the config's {type(model).__name__}: {reason}"
        ) from None
    model.num_timesteps = int(state.get("num_timesteps", 0))
    model._n_updates = int(state.get("n_updates", 0))
    model._episode_num = int(state.get("episode_num", 0))


# ------------------------------------------------------------------------ normaliser
#: The float settings of ``VecNormalize`` saved with its statistics.
_SETTINGS = ("clip_obs", "clip_reward", "gamma", "epsilon")


def save_normalizer(normalizer: Any, path: str | Path) -> None:
    """Save ``VecNormalize`` statistics and settings as an ``.npz`` (atomic, no pickle)."""
    arrays: dict[str, Any] = {
        **{key: np.bool_(getattr(normalizer, key)) for key in ("norm_obs", "norm_reward")},
        **{key: np.float64(getattr(normalizer, key)) for key in _SETTINGS},
    }
    stats = {"ret": normalizer.ret_rms}
    if normalizer.norm_obs:
        if not isinstance(normalizer.obs_rms, RunningMeanStd):
            raise TypeError("only Box observations can be normalised and saved without pickle")
        stats["obs"] = normalizer.obs_rms
    for prefix, rms in stats.items():
        arrays[f"{prefix}_mean"] = np.asarray(rms.mean, dtype=np.float64)
        arrays[f"{prefix}_var"] = np.asarray(rms.var, dtype=np.float64)
        arrays[f"{prefix}_count"] = np.float64(rms.count)
    with writing(path), atomic_write(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def _scalar(path: Path, value: np.ndarray, key: str, what: str, ok: Any) -> float:
    """``value`` as a float if it is a finite number scalar and ``ok(value)``, else one line."""
    if value.ndim != 0 or value.dtype.kind not in "fiu":
        raise RunFolderError(
            f"{path}: {key} must be {what}; got an array of shape {value.shape} ({value.dtype})"
        )
    v = float(value)
    if not (math.isfinite(v) and ok(v)):
        raise RunFolderError(f"{path}: {key} must be {what}; got {v}")
    return v


def normalizer_settings(path: str | Path, a: dict[str, np.ndarray]) -> dict[str, Any]:
    """The ``VecNormalize`` settings of the arrays ``a`` of ``path``, checked.

    ``clip_obs``, ``clip_reward`` and ``epsilon`` must be positive finite scalars,
    ``gamma`` a scalar in [0, 1], ``norm_obs`` and ``norm_reward`` scalars.

    Raises
    ------
    RunFolderError
        Naming the file and the setting (a missing one included).
    """
    path = Path(path)
    try:
        out: dict[str, Any] = {
            key: _scalar(path, a[key], key, "a positive finite scalar", lambda v: v > 0)
            for key in ("clip_obs", "clip_reward", "epsilon")
        }
        in_01 = "a scalar in [0, 1]"
        out["gamma"] = _scalar(path, a["gamma"], "gamma", in_01, lambda v: 0 <= v <= 1)
        for key in ("norm_obs", "norm_reward"):
            if a[key].ndim != 0:
                raise RunFolderError(f"{path}: {key} must be a scalar; got shape {a[key].shape}")
            out[key] = bool(a[key])
    except KeyError as err:
        raise RunFolderError(f"{path}: not VecNormalize statistics (no {err})") from None
    return out


def load_normalizer_stats(normalizer: Any, path: str | Path) -> None:
    """Put the statistics of ``path`` (from :func:`save_normalizer`) into ``normalizer``."""
    path = Path(path)
    a = load_arrays(path)
    try:
        if bool(a["norm_obs"]) != bool(normalizer.norm_obs):
            raise ValueError(f"norm_obs must be {normalizer.norm_obs}; got {bool(a['norm_obs'])}")
        if normalizer.norm_obs:
            if normalizer.obs_rms.mean.shape != a["obs_mean"].shape:
                raise ValueError(
                    f"observation statistics must have shape {normalizer.obs_rms.mean.shape}; "
                    f"got {a['obs_mean'].shape}"
                )
        stats = [("obs", normalizer.obs_rms)] if normalizer.norm_obs else []
        for prefix, rms in [*stats, ("ret", normalizer.ret_rms)]:
            rms.mean = a[f"{prefix}_mean"].astype(np.float64)
            rms.var = a[f"{prefix}_var"].astype(np.float64)
            rms.count = float(a[f"{prefix}_count"])
    except (KeyError, ValueError) as err:
        raise RunFolderError(f"{path}: not VecNormalize statistics of this env ({err})") from None


def load_normalizer(path: str | Path, venv: Any, *, training: bool = False) -> Any:
    """``VecNormalize`` over ``venv`` with the settings and statistics of ``path``.

    ``training=False`` (evaluation): statistics frozen, rewards untouched.
    ``training=True``: statistics keep updating, rewards normalised as saved.
    """
    path = Path(path)
    a = load_arrays(path)
    settings = normalizer_settings(path, a)
    try:
        normalizer = VecNormalize(
            venv,
            training=training,
            norm_obs=settings["norm_obs"],
            norm_reward=settings["norm_reward"] and training,
            **{key: settings[key] for key in _SETTINGS},
        )
    except (KeyError, ValueError) as err:
        raise RunFolderError(f"{path}: not VecNormalize statistics ({err})") from None
    load_normalizer_stats(normalizer, path)
    return normalizer


# ---------------------------------------------------------------------- replay buffer
_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def replay_state(model: Any) -> dict[str, Any]:
    """The filled part of an off-policy model's replay buffer, as tensors (the training state)."""
    buf = model.replay_buffer
    size = buf.buffer_size if buf.full else buf.pos
    state: dict[str, Any] = {"pos": int(buf.pos), "full": bool(buf.full)}
    for name in _BUFFER_ARRAYS:
        value = getattr(buf, name, None)
        if value is not None:
            state[name] = torch.from_numpy(np.ascontiguousarray(value[:size]))
    return state


def replay_bytes(model: Any) -> int:
    """Bytes of the replay buffer once full (what :func:`replay_state` holds at most)."""
    buf = model.replay_buffer
    return sum(
        int(getattr(buf, n).nbytes) for n in _BUFFER_ARRAYS if getattr(buf, n, None) is not None
    )


def load_replay_state(model: Any, state: dict[str, Any], path: Path) -> None:
    """Fill an off-policy model's replay buffer from :func:`replay_state` (read from ``path``)."""
    buf = model.replay_buffer
    try:
        pos, full = int(state["pos"]), bool(state["full"])
        size = buf.buffer_size if full else pos
        for name in _BUFFER_ARRAYS:
            target = getattr(buf, name, None)
            if target is None:
                continue
            value = state[name].numpy()
            if value.shape != (size, *target.shape[1:]) or size > target.shape[0]:
                raise ValueError(
                    f"{name} must have shape {(size, *target.shape[1:])}; got {value.shape}"
                )
            target[:size] = value
    except (KeyError, ValueError, TypeError, AttributeError) as err:
        raise RunFolderError(f"{path}: not a replay buffer of this model ({err})") from None
    buf.pos, buf.full = pos % buf.buffer_size, full or pos == buf.buffer_size


# ---------------------------------------------------------------------- legacy runs
def _trust(path: Path, what: str, trust_pickle: bool) -> None:
    """Refuse the pickle ``path`` (``what`` it is) unless ``trust_pickle``; else warn."""
    if not trust_pickle:
        raise UntrustedRunError(
            f"{path} is {what}: loading it could run code from the folder; "
            "retrain the run, or pass --trust-pickle if you trust its source"
        )
    warnings.warn(
        f"unpickling {path} (--trust-pickle): this runs any code the file names; "
        "do it only for run folders from a source you trust",
        stacklevel=3,
    )


def load_legacy_model(path: str | Path, algo: str, *, trust_pickle: bool = False) -> Any:
    """An SB3 ``.zip`` model through SB3's own ``load`` (unpickles), only if ``trust_pickle``."""
    path = Path(path)
    _trust(path, "a pickle-based SB3 file", trust_pickle)
    return algo_class(algo).load(str(path), device="cpu")


def load_legacy_normalizer(path: str | Path, venv: Any, *, trust_pickle: bool = False) -> Any:
    """A pickled ``VecNormalize`` (``vecnormalize.pkl``), frozen, only if ``trust_pickle``."""
    path = Path(path)
    _trust(path, "a pickled VecNormalize", trust_pickle)
    normalizer = VecNormalize.load(str(path), venv)
    normalizer.training, normalizer.norm_reward = False, False
    return normalizer
