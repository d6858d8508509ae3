"""Trained supervised models as baselines' runners, and their weights without pickle.

Weights are a ``state_dict`` saved with ``torch.save`` (written to a temporary file, then
renamed: never half a file) and read back with ``torch.load(weights_only=True)``, whose
unpickler only rebuilds tensors and plain containers: a payload that asks for anything else (a
class, a function call) is refused before anything in it runs. The architecture comes from the
run's ``config.yml``, not from the weights file.

:class:`LearnedEstimator` gives a module the runner protocol of :mod:`baselines.protocol`
(``reset``, ``step(y, u, mask) -> x_hat[k|k]``, batch ``filter``), so it can be used exactly
like a baseline from Python and :class:`train.supervised.policy.LearnedPolicy` puts it behind
SB3's ``predict``.
"""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from baselines.errors import DimensionError
from baselines.protocol import as_episode_batch
from obsgym.datasets import EpisodeSource
from train.errors import RunFolderError
from train.runs.files import save_torch
from train.runs.records import safe_yaml
from train.supervised.models import PlantModel, build_model

__all__ = ["LearnedEstimator", "load_estimator", "load_weights", "save_weights"]

WEIGHTS = {"final": "model.pt", "best": "best_model.pt", "last": "last_model.pt"}


def save_weights(module: torch.nn.Module, path: str | Path) -> None:
    """Write ``module.state_dict()`` (on CPU) to ``path`` atomically (``RunWriteError`` if not)."""
    save_torch({k: v.detach().cpu().clone() for k, v in module.state_dict().items()}, path)


def load_weights(path: str | Path) -> dict[str, torch.Tensor]:
    """A ``state_dict`` from ``path`` through ``torch.load(weights_only=True)``.

    Raises
    ------
    RunFolderError
        Naming the file, if it is missing, corrupted, holds a pickled object other than tensors,
        or is not a mapping of names to tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise RunFolderError(f"weights file {path} must exist; got no such file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RunFolderError(
            f"weights file {path} must be a state_dict readable with torch.load(weights_only=True) "
            f"(nothing is executed from it); got: {first}"
        ) from err
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise RunFolderError(
            f"weights file {path} must hold a mapping of parameter names to tensors; "
            f"got {type(state).__name__}"
        )
    return state


class LearnedEstimator:
    """A trained estimator with the runner protocol (``reset``, ``step``, ``filter``).

    Parameters
    ----------
    module : KalmanNet or GRUFilter
    name : str
        Label for reports.

    Attributes
    ----------
    form : str
        ``"filter"``: the output is ``x_hat[k|k]``.
    n, m, p : int
    """

    form = "filter"

    def __init__(self, module: Any, name: str = "learned") -> None:
        self.module = module.eval()
        self.name = name
        self.n, self.m, self.p = module.n, module.m, module.p
        self._dtype = next(module.buffers()).dtype
        self._device = next(module.buffers()).device
        self._state: tuple[torch.Tensor, ...] | None = None

    def _tensor(self, a: ArrayLike, dtype: torch.dtype | None = None) -> torch.Tensor:
        return torch.tensor(np.array(a), dtype=dtype or self._dtype, device=self._device)

    def _run(
        self, ys: ArrayLike, us: ArrayLike | None, masks: ArrayLike | None, state: Any
    ) -> tuple[NDArray[np.float64], Any, bool]:
        """``x_hat[k|k]`` (N, T, n) of episodes (T, .) or (N, T, .), the state after, batched."""
        y, u, mask, batched = as_episode_batch(ys, us, masks, self.p, self.m)
        with torch.no_grad():
            x_hat, state = self.module(
                self._tensor(y), self._tensor(u), self._tensor(mask, torch.bool), state
            )
        return np.asarray(x_hat.cpu().numpy(), dtype=np.float64), state, batched

    def reset(self) -> None:
        """Back to the initial condition (before the first sample)."""
        self._state = None

    def check_dims(self, n: int, m: int, p: int, what: str) -> None:
        """``DimensionError`` unless ``what`` has this model's ``(n, m, p)``."""
        if (n, m, p) != (self.n, self.m, self.p):
            raise DimensionError(
                f"{what} must have the dimensions the model was trained on "
                f"(n={self.n}, m={self.m}, p={self.p}); got n={n}, m={m}, p={p}"
            )

    def step(
        self, y: ArrayLike, u: ArrayLike | None = None, mask: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Process ``y[k]`` (p,), ``u[k]`` (m,), ``mask[k]`` (p,); return ``x_hat[k|k]`` (n,)."""
        # One step is an episode of length 1: (p,) -> (1, p).
        x_hat, self._state, _ = self._run(
            np.asarray(y, dtype=np.float64)[None],
            None if u is None else np.asarray(u, dtype=np.float64)[None],
            None if mask is None else np.asarray(mask)[None],
            self._state,
        )
        return x_hat[0, 0]

    def filter(
        self, ys: ArrayLike, us: ArrayLike | None = None, masks: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """``x_hat[k|k]`` of one episode (T, n) or a batch (N, T, n); step state untouched."""
        out, _, batched = self._run(ys, us, masks, None)
        return out if batched else out[0]


def read_config(run_dir: str | Path) -> dict[str, Any]:
    """A supervised run folder's ``config.yml`` (read by :func:`train.runs.records.safe_yaml`)."""
    cfg_path = Path(run_dir) / "config.yml"
    if not cfg_path.is_file():
        raise RunFolderError(f"run folder {run_dir} must hold a config.yml; got none")
    config = safe_yaml(cfg_path)
    if not isinstance(config, dict) or config.get("algo") not in ("kalmannet", "gru"):
        raise RunFolderError(f"{cfg_path} must describe a kalmannet or gru run; got {config!r:.80}")
    return config


def load_estimator(
    run_dir: str | Path,
    checkpoint: str = "final",
    env_id: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> LearnedEstimator:
    """The trained estimator of a run folder, built from its config, weights checked.

    Parameters
    ----------
    run_dir : str or Path
    checkpoint : {"final", "best", "last"}
        ``model.pt`` (best validation weights, restored at the end of training),
        ``best_model.pt`` (the same) or ``last_model.pt`` (the last step's).
    env_id : str, optional
        An id to apply the model to (default: the one it was trained on); its dimensions must
        match. KalmanNet keeps the model it was trained with.
    env_kwargs : dict, optional
        Of ``env_id`` (default: the run's, for its own id).

    Raises
    ------
    RunFolderError
        Corrupted or unreadable weights (naming the file), or weights that do not fit the
        architecture of ``config.yml``.
    DimensionError
        If ``env_id`` has other dimensions than the training id.
    """
    run_dir = Path(run_dir)
    if checkpoint not in WEIGHTS:
        raise ValueError(f"checkpoint must be one of {', '.join(WEIGHTS)}; got {checkpoint!r}")
    config = read_config(run_dir)
    path = run_dir / WEIGHTS[checkpoint]
    state = load_weights(path)
    source = EpisodeSource(config["env_id"], **(config.get("env_kwargs") or {}))
    plant_model = PlantModel.from_problem(source.problem)
    module = build_model(config["algo"], plant_model, config["hyperparams"])
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as err:
        first = str(err).strip().splitlines()
        raise RunFolderError(
            f"weights file {path} must fit the {config['algo']} architecture of its config.yml; "
            f"got: {' '.join(s.strip() for s in first[:3])}"
        ) from err
    est = LearnedEstimator(module, name=f"{config['algo']} ({run_dir.name})")
    if env_id is not None and env_id != config["env_id"]:
        target = EpisodeSource(env_id, **(env_kwargs or {}))
        est.check_dims(target.n, target.m, target.p, f"{env_id} (the id to evaluate on)")
    return est
