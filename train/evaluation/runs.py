"""Run folders read back, obsgym's own and rl-zoo3's, each checked once before use.

A run folder is validated against one schema before anything is built from it:

- ``config.yml`` through :func:`train.runs.config.read_run_config` (the
  :class:`~train.runs.config.RunConfig` schema: ids, seeds, hyperparameters, the
  names of wrappers and callbacks from :data:`train.names.ALLOWED_NAMES` unless
  ``trust``), read with a size and alias limit;
- ``result.json`` and ``eval_history.json`` (:func:`train.runs.records.read_result`,
  :func:`~train.runs.records.read_history`);
- with :meth:`SavedRun.check`: the weights (tensors only, finite, the saved spaces,
  integer counters), the normaliser statistics (finite, variances >= 0) and the env of
  the config, then the model itself.

Anything outside it is a :class:`RunFolderError` naming the folder and the cause, so
:func:`scan_runs` skips the run with one line and ``obsgym evaluate`` exits with one line. Loading
never unpickles anything unless ``trust_pickle``: the model is rebuilt from ``config.yml`` and
receives the tensors of ``model.pt`` / ``best_model.pt`` (:mod:`train.sb3.checkpoint`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from baselines.errors import ObsGymError
from train.errors import ConfigError, RunFolderError, UntrustedRunError
from train.evaluation.zoo_runs import (
    load_zoo_model,
    policy_spaces,
    trained_steps,
    zoo_config,
    zoo_layout,
)
from train.runs.config import RunConfig, read_run_config
from train.runs.files import load_state
from train.runs.records import read_history, read_result
from train.sb3.checkpoint import (
    BEST_FILE,
    BEST_NORMALIZER_FILE,
    FORMAT,
    MODEL_FILE,
    NORMALIZER_FILE,
    load_arrays,
    load_legacy_model,
    load_legacy_normalizer,
    load_model,
    load_normalizer,
    normalizer_settings,
)
from train.supervised.runner import load_estimator, load_weights

__all__ = [
    "FiniteActions", "SavedRun", "SkippedRun", "ZooRun", "find_runs", "load_run", "load_zoo_run",
    "scan_runs",
]  # fmt: skip

#: dtypes a saved Box space may have.
_BOX_DTYPES = ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8")

#: Errors of building a model or an env from a validated folder, reported as its cause.
_BUILD_ERRORS = (ConfigError, ObsGymError, OSError, TypeError, ValueError, KeyError,
                 AssertionError, RuntimeError, MemoryError, OverflowError)  # fmt: skip


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _in_folder(path: Path, err: BaseException) -> RunFolderError:
    reason = _first_line(err)
    return RunFolderError(reason if str(path) in reason else f"{path}: {reason}", failed=True)


class FiniteActions:
    """An SB3 model whose ``predict`` raises :class:`RunFolderError` on non-finite actions.

    Finite weights can still overflow (weights of 1e38): the policy's NaN mean makes
    SB3's distribution raise, or the actions come back NaN or inf. Either is one
    line naming the run folder ``path``.
    """

    def __init__(self, model: Any, path: Path) -> None:
        self.model = model
        self.path = path

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, Any]:  # fmt: skip
        must = f"{self.path}: the model's actions must be finite; got"
        try:
            actions, state = self.model.predict(observation, state, episode_start, deterministic)
        except ValueError as err:  # torch.distributions: a NaN or inf mean
            raise RunFolderError(f"{must} {_first_line(err)}", failed=True) from None
        if not np.all(np.isfinite(actions)):
            raise RunFolderError(f"{must} NaN or inf", failed=True)
        return actions, state


# ------------------------------------------------------------------- weights schema
def _finite_tensors(path: Path, what: str, value: Any) -> None:
    """Every tensor in ``value`` (nested dicts and lists) is finite; plain values pass."""
    if isinstance(value, dict):
        for key, sub in value.items():
            _finite_tensors(path, f"{what}.{key}", sub)
    elif isinstance(value, list | tuple):
        for i, sub in enumerate(value):
            _finite_tensors(path, f"{what}[{i}]", sub)
    elif isinstance(value, torch.Tensor):
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise RunFolderError(
                f"{path}: {what} must be finite; got NaN or inf weights", failed=True
            )
    elif value is not None and not isinstance(value, int | float | str):
        raise RunFolderError(
            f"{path}: {what} must be a tensor; got {type(value).__name__}", failed=True
        )


def _check_space(path: Path, what: str, state: Any) -> None:
    if not isinstance(state, dict) or state.get("type") != "Box":
        raise RunFolderError(f"{path}: {what} must be a saved Box; got {state!r:.80}", failed=True)
    dtype = state.get("dtype")
    if dtype not in _BOX_DTYPES:
        raise RunFolderError(f"{path}: {what} dtype must be one of {', '.join(_BOX_DTYPES)}; "
                             f"got {dtype!r:.80}", failed=True)  # fmt: skip
    low, high = state.get("low"), state.get("high")
    if not (isinstance(low, torch.Tensor) and isinstance(high, torch.Tensor)) or (
        low.shape != high.shape
    ):
        raise RunFolderError(f"{path}: {what} bounds must be two tensors of one shape", failed=True)


def check_sb3_weights(path: Path) -> None:
    """The schema of an SB3 ``model.pt`` (:func:`train.sb3.checkpoint.save_model`).

    Raises
    ------
    RunFolderError
        Not the format, ``params`` not a mapping of state dicts, NaN or inf weights, a
        bogus space, or counters that are not integers >= 0.
    """
    state = load_state(path)
    if state.get("format") != FORMAT:
        raise RunFolderError(
            f"{path}: format must be {FORMAT!r}; got {state.get('format')!r:.80}", failed=True
        )
    params = state.get("params")
    if not isinstance(params, dict) or not all(isinstance(v, dict) for v in params.values()):
        raise RunFolderError(f"{path}: params must be a mapping of state dicts; "
                             f"got {type(params).__name__}", failed=True)  # fmt: skip
    _finite_tensors(path, "params", params)
    _finite_tensors(path, "variables", state.get("variables") or {})
    for what in ("observation_space", "action_space"):
        _check_space(path, what, state.get(what))
    for key in ("num_timesteps", "n_updates", "episode_num"):
        value = state.get(key, 0)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise RunFolderError(
                f"{path}: {key} must be an integer >= 0; got {value!r:.80}", failed=True
            )


def check_normalizer(path: Path) -> None:
    """``vecnormalize.npz``: valid settings, finite statistics, variances >= 0, counts > 0."""
    arrays = load_arrays(path)
    normalizer_settings(path, arrays)
    for key, value in arrays.items():
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise RunFolderError(
                f"{path}: {key} must be finite; got NaN or inf statistics", failed=True
            )
    for key in ("obs_var", "ret_var"):
        if key in arrays and np.any(arrays[key] < 0):
            raise RunFolderError(f"{path}: {key} must be >= 0", failed=True)
    for key in ("obs_count", "ret_count"):
        if key in arrays and not float(arrays[key]) > 0:
            raise RunFolderError(
                f"{path}: {key} must be > 0; got {float(arrays[key])}", failed=True
            )


def _check_model(path: Path, model: Any, config: RunConfig, normalizer: Path | None) -> None:
    """An SB3 model's spaces and its ``vecnormalize.npz`` fit the run's env (policy wrappers on)."""
    obs_space, act_space = policy_spaces(config)
    for what, saved, env_space in (("observation", model.observation_space, obs_space),
                                   ("action", model.action_space, act_space)):  # fmt: skip
        if saved.shape != env_space.shape:
            raise RunFolderError(
                f"{path}: the model's {what} shape must be {env_space.shape} (its env's with "
                f"config.yml's env_kwargs and wrappers); got {saved.shape}",
                failed=True,
            )
    if normalizer is None or normalizer.suffix != ".npz":
        return
    arrays = load_arrays(normalizer)
    if "obs_mean" in arrays and arrays["obs_mean"].shape != model.observation_space.shape:
        raise RunFolderError(
            f"{normalizer}: the observation statistics must have the model's shape "
            f"{model.observation_space.shape}; got {arrays['obs_mean'].shape}",
            failed=True,
        )


# ------------------------------------------------------------------------ run folders
@dataclass
class SavedRun:
    """A run folder written by ``obsgym train`` (SB3 or supervised), its files checked.

    Loading never unpickles anything unless ``trust_pickle`` is set (see the module docstring).
    """

    path: Path
    config: RunConfig
    model_path: Path
    normalizer_path: Path | None
    result: dict[str, Any]
    trust_pickle: bool = False
    _model: Any = field(default=None, init=False, repr=False)

    @property
    def algo(self) -> str:
        return self.config.algo

    @property
    def env_id(self) -> str:
        return self.config.env_id

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.config.env_kwargs)

    @property
    def label(self) -> str:
        """``<algo> (<run folder name>)``."""
        return f"{self.algo} ({self.path.name})"

    @property
    def supervised(self) -> bool:
        """A kalmannet / gru run (:mod:`train.supervised`), not an SB3 agent."""
        return self.config.supervised

    @property
    def legacy(self) -> bool:
        """Whether the model is a pickle-based SB3 ``.zip`` (read only with ``trust_pickle``)."""
        return self.model_path.suffix == ".zip"

    def load_model(self) -> Any:
        """The SB3 model (CPU), or a supervised run's estimator (runner protocol), loaded once.

        Raises ``RunFolderError`` naming a bad file; nothing is unpickled unless ``trust_pickle``.
        """
        if self._model is None:
            if self.supervised:
                best = self.model_path.name.startswith("best")
                self._model = load_estimator(self.path, "best" if best else "final")
            elif self.legacy:
                self._model = load_legacy_model(self.model_path, self.algo,
                                                trust_pickle=self.trust_pickle)  # fmt: skip
            else:
                self._model = load_model(self.model_path, self.config)
        return self._model

    def _check_files(self) -> None:
        if self.supervised:
            _finite_tensors(self.model_path, "weights", load_weights(self.model_path))
        elif not self.legacy:
            check_sb3_weights(self.model_path)
        if self.normalizer_path is not None and self.normalizer_path.suffix == ".npz":
            check_normalizer(self.normalizer_path)

    def check(self) -> None:
        """Check the weights and normaliser files, the env and the model, now.

        Used to skip a bad run before any evaluation starts.

        Raises
        ------
        RunFolderError
            Naming the folder (or its file) and the cause; or a pickle the run needs, without
            ``trust_pickle``.
        """
        try:
            self._check_files()
            gym.make(self.config.env_id, **self.config.env_kwargs).close()  # the env's checks
            model = self.load_model()
            if not self.supervised:
                _check_model(self.path, model, self.config, self.normalizer_path)
            self.normalizer()
        except UntrustedRunError:
            raise
        except RunFolderError as err:
            if err.exit_status == 1:  # raised here, with its folder named
                raise
            raise _in_folder(self.path, err) from None
        except _BUILD_ERRORS as err:
            raise _in_folder(self.path, err) from None

    def normalizer(self) -> Any:
        """``None``, or ``env -> VecNormalize`` with the run's frozen statistics."""
        path = self.normalizer_path
        if path is None:
            return None
        if path.suffix == ".pkl":
            return lambda env: load_legacy_normalizer(path, env, trust_pickle=self.trust_pickle)
        return lambda env: load_normalizer(path, env)


@dataclass
class ZooRun(SavedRun):
    """An rl-zoo3 run folder, as one of obsgym's own :class:`SavedRun` s.

    ``load_model`` rebuilds the model from weights
    (:func:`train.evaluation.zoo_runs.load_zoo_model`); ``normalizer`` is None unless the entry
    normalises observations, which needs the pickled ``vecnormalize.pkl`` and so ``trust_pickle``.
    """

    @property
    def label(self) -> str:
        """``<algo> (zoo <run folder name>)``."""
        return f"{self.algo} (zoo {self.path.name})"

    @property
    def supervised(self) -> bool:
        return False

    @property
    def legacy(self) -> bool:
        """Never: the zip's weights are read without unpickling its other entries."""
        return False

    @property
    def normalizes_observations(self) -> bool:
        norm = self.config.hyperparams.get("normalize")
        return bool(norm) and (not isinstance(norm, dict) or bool(norm.get("norm_obs", True)))

    def load_model(self) -> Any:
        """The SB3 model (CPU), rebuilt from weights; loaded once."""
        if self._model is None:
            self._model = load_zoo_model(self.model_path, self.config)
        return self._model

    def _check_files(self) -> None:
        """The zip's weights are checked as they are read (:func:`load_zoo_model`)."""

    def normalizer(self) -> Any:
        """None (no observation normalisation), or ``env -> VecNormalize`` (``trust_pickle``)."""
        if not self.normalizes_observations:
            return None  # reward normalisation does not change the policy's actions
        path = self.normalizer_path
        if path is None:
            raise RunFolderError(f"{self.path}: the entry normalises observations but there is "
                                 "no vecnormalize.pkl", failed=True)  # fmt: skip
        if not self.trust_pickle:
            raise UntrustedRunError(
                f"{path} is a pickled VecNormalize the model needs (it normalises observations): "
                "loading it could run code from the folder; pass --trust-pickle if you trust "
                "its source"
            )
        return lambda env: load_legacy_normalizer(path, env, trust_pickle=True)


def _checkpoint(checkpoint: str) -> None:
    if checkpoint not in ("final", "best"):
        raise ConfigError(f"checkpoint must be 'final' or 'best'; got {checkpoint!r}")


def load_zoo_run(
    path: str | Path, checkpoint: str = "final", *, trust_pickle: bool = False, trust: bool = False
) -> ZooRun:
    """An rl-zoo3 run from its folder (``<env>_N``) or a model zip inside it.

    Parameters
    ----------
    path : str or Path
    checkpoint : {"final", "best"}
        ``<env>.zip`` or zoo's ``best_model.zip`` (ignored when ``path`` is a zip).
    trust_pickle : bool
        Allow reading ``vecnormalize.pkl`` (only needed when observations are normalised).
    trust : bool
        Admit wrapper and callback names outside :data:`train.names.ALLOWED_NAMES`.

    Raises
    ------
    RunFolderError
        If the folder is not a zoo run of an obsgym id, or cannot be read safely.
    """
    p = Path(path)
    layout = zoo_layout(p)
    if layout is None:
        raise RunFolderError(f"{p} is not an rl-zoo3 run folder (<algo>/<env>_N with "
                             "<env>/config.yml)", failed=True)  # fmt: skip
    run_dir, env_name = layout
    if p.suffix == ".zip":
        model_path = p
    else:
        _checkpoint(checkpoint)
        model_path = run_dir / (f"{env_name}.zip" if checkpoint == "final" else "best_model.zip")
    if not model_path.is_file():
        raise RunFolderError(f"{model_path} does not exist", failed=True)
    config = zoo_config(run_dir, env_name, trust=trust)
    norm = run_dir / env_name / "vecnormalize.pkl"
    result = {"timesteps": trained_steps(model_path)}
    return ZooRun(run_dir, config, model_path, norm if norm.is_file() else None, result,
                  trust_pickle)  # fmt: skip


def _model_file(run_dir: Path, checkpoint: str) -> Path:
    """``model.pt`` / ``best_model.pt``, else the legacy ``.zip`` (refused later unless trusted)."""
    _checkpoint(checkpoint)
    new, old = (MODEL_FILE, "model.zip") if checkpoint == "final" else (BEST_FILE, "best_model.zip")
    if (run_dir / new).is_file() or not (run_dir / old).is_file():
        return run_dir / new
    return run_dir / old


def load_run(
    path: str | Path, checkpoint: str = "final", *, trust_pickle: bool = False, trust: bool = False
) -> SavedRun:
    """A run from its folder, or from a model file (``.pt``, legacy ``.zip``) inside it.

    rl-zoo3 run folders (``<algo>/<env>_N``, or their ``<env>.zip``) are read too
    (:func:`load_zoo_run`: no unpickling). The folder's ``config.yml``, ``result.json`` and
    ``eval_history.json`` are checked here; the weights with :meth:`SavedRun.check`.

    Parameters
    ----------
    path : str or Path
    checkpoint : {"final", "best"}
        ``model.pt`` or ``best_model.pt`` (ignored when ``path`` is a file).
    trust_pickle : bool
        Allow a pickle-based run (``model.zip``, ``vecnormalize.pkl``) to be
        read by unpickling, with a warning. Off: such a run is refused.
    trust : bool
        Admit wrapper and callback names outside :data:`train.names.ALLOWED_NAMES`
        (``--trust-code``). Off: such a name is refused before anything is imported.

    Raises
    ------
    RunFolderError
        If a file of the folder is missing or outside the schema, or for a pickle-based run
        without ``trust_pickle``.
    """
    p = Path(path)
    if zoo_layout(p) is not None:  # rl-zoo3's layout: <algo>/<env>_N/<env>.zip, <env>/config.yml
        try:
            return load_zoo_run(p, checkpoint, trust_pickle=trust_pickle, trust=trust)
        except UntrustedRunError:
            raise
        except (ConfigError, RunFolderError) as err:
            raise _in_folder(p, err) from None
    file = p.suffix in (".pt", ".zip")
    run_dir, model_path = (p.parent, p) if file else (p, _model_file(p, checkpoint))
    try:
        config = read_run_config(run_dir, trust=trust)
        result = read_result(run_dir)
        read_history(run_dir)
    except (ConfigError, RunFolderError) as err:
        raise _in_folder(run_dir, err) from None
    if not model_path.is_file():
        hint = checkpoint == "final" and (run_dir / BEST_FILE).is_file()
        use = " (it has a best_model.pt: use --checkpoint best)" if hint else ""
        raise RunFolderError(f"{model_path} does not exist{use}", failed=True)
    names = [NORMALIZER_FILE, "vecnormalize.pkl"]
    if model_path.name.startswith("best_model"):
        names.insert(0, BEST_NORMALIZER_FILE)
    found = (run_dir / c for c in names if (run_dir / c).is_file())
    norm = None if config.supervised else next(found, None)
    for legacy in (model_path, norm):
        if legacy is not None and legacy.suffix in (".zip", ".pkl") and not trust_pickle:
            raise RunFolderError(
                f"{legacy} is a pickle-based file: loading it could run code from the folder; "
                "retrain the run, or pass --trust-pickle if you trust its source",
                failed=True,
            )
    return SavedRun(run_dir, config, model_path, norm, result, trust_pickle)


@dataclass(frozen=True)
class SkippedRun:
    """A folder under ``--runs-dir`` that could not be used, and why (one line)."""

    path: Path
    reason: str


def _config_files(root: Path) -> tuple[list[Path], list[SkippedRun]]:
    """Every ``config.yml`` under ``root`` (sorted), and the folders that could not be listed.

    The tree is walked with an explicit stack, so its depth is bounded by the
    file system, not by Python's recursion limit; symlinked folders are not followed.
    """
    found: list[Path] = []
    unlisted: list[SkippedRun] = []
    stack = [root]
    while stack:
        folder = stack.pop()
        try:
            with os.scandir(folder) as entries:
                for entry in entries:
                    if entry.name == "config.yml":
                        found.append(Path(entry.path))
                    if entry.is_dir(follow_symlinks=False):
                        stack.append(Path(entry.path))
        except OSError as err:
            reason = f"the folder must be readable; got {err.strerror or err}"
            unlisted.append(SkippedRun(folder, reason))
    return sorted(found), unlisted


def scan_runs(
    root: str | Path,
    env_ids: list[str] | None = None,
    *,
    checkpoint: str = "final",
    trust_pickle: bool = False,
    trust: bool = False,
    check_models: bool = True,
) -> tuple[list[SavedRun], list[SkippedRun]]:
    """Every usable run under ``root`` (a folder with ``config.yml``), and the ones skipped.

    A run is usable if its files fit the schema (:func:`load_run`), it has the model of
    ``checkpoint`` (``best`` also finds ``best_model.pt`` in runs that never wrote a final model)
    and, with ``check_models``, its weights, env and model check (:meth:`SavedRun.check`). Anything
    else is skipped with its reason; nothing raises.
    """
    root = Path(root)
    runs: list[SavedRun] = []
    if not root.is_dir():
        return runs, []
    configs, skipped = _config_files(root)
    for cfg in configs:
        try:
            run = load_run(cfg.parent, checkpoint, trust_pickle=trust_pickle, trust=trust)
            if env_ids is not None and run.env_id not in env_ids:
                continue
            if check_models:
                run.check()
        except _BUILD_ERRORS as err:
            skipped.append(SkippedRun(cfg.parent, _first_line(err)))
            continue
        runs.append(run)
    return runs, skipped


def find_runs(
    root: str | Path, env_ids: list[str] | None = None, *, checkpoint: str = "final",
    trust_pickle: bool = False, trust: bool = False,
) -> list[SavedRun]:  # fmt: skip
    """The usable runs of :func:`scan_runs` (models not loaded yet; bad folders left out)."""
    return scan_runs(root, env_ids, checkpoint=checkpoint, trust_pickle=trust_pickle, trust=trust,
                     check_models=False)[0]  # fmt: skip
