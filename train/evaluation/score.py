"""Score your own estimator on an id's report episodes, next to every applicable baseline.

:func:`score` takes the estimator in one of four forms:

- an object with ``filter(ys, us, masks)`` (the :mod:`baselines` protocol): called once
  with the batch ``(N, T, p)``, ``(N, T, m)``, ``(N, T, p)``, it returns ``x_hat[k|k]``
  of shape ``(N, T, n)`` (one episode ``(T, ...)`` at a time is accepted too: if the
  batched call raises or returns the wrong shape, each episode is filtered alone);
- a callable ``f(y, u, mask) -> x_hat`` on one episode's arrays ``(T, p)``, ``(T, m)``,
  ``(T, p)``, returning ``(T, n)``;
- a ``torch.nn.Module`` called as ``module(y, u, mask)`` on float32 tensors of shape
  ``(N, T, p)``, ``(N, T, m)``, ``(N, T, p)`` (the mask as 0/1), returning ``(N, T, n)``;
- a Stable-Baselines3 model or policy (anything with SB3's ``predict``): it acts on the
  env of ``env_id`` (an Estimate or a Gain id) through
  :func:`train.sb3.rollout.rollout`, as ``obsgym evaluate`` runs agents.

An array-level estimator may also report its error covariance: it returns the tuple ``(x_hat,
P)`` with ``P[k|k]`` of shape ``(N, T, n, n)`` (``(T, n, n)`` for one episode); a runner of the
:mod:`baselines` protocol with ``has_covariance`` is called with ``return_cov=True``. Its row then
gets the consistency columns (ANEES with its band and verdict, coverage, NLL dB:
:mod:`train.evaluation.consistency`).

Episode ``i`` is the one ``reset(seed=seed + i)`` draws (default seed
:data:`train.config.REPORT_SEED`, the report's episodes); ``y`` is 0 on unsampled
channels; ``u[k]`` is the known input applied at step ``k``. The table is the engine's
(:func:`train.evaluation.engine.score_id`): the baselines and bounds are scored on the
same episodes, at the same seed, exactly as ``obsgym report`` scores them.

Examples
--------
>>> import numpy as np
>>> from train.evaluation.score import score
>>> def hold_last(y, u, mask):  # a poor estimator: the last position sample, velocity 0
...     x_hat = np.zeros((len(y), 2))
...     for k in range(len(y)):
...         x_hat[k, 0] = y[k, 0] if mask[k, 0] else x_hat[k - 1, 0]
...     return x_hat
>>> table = score(hold_last, "obsgym/LTIEstimate-v0", n_episodes=20, name="hold")
>>> [row.name for row in table.rows]
['hold', 'kalman', 'kalman_ss', 'luenberger', 'hinf']
>>> table.row("hold").mse_db > table.row("kalman").mse_db
True
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.errors import DimensionError, ObsGymError
from train.config import REPORT_SEED, resolve_env_id
from train.evaluation.engine import (
    DEFAULT_EPISODES,
    Candidate,
    Episodes,
    Scores,
    baseline_specs,
    check_episodes,
    score_id,
)
from train.evaluation.render import FIELDS, records, score_table, write_csv
from train.io import write_json
from train.sb3.rollout import rollout

__all__ = ["EstimatorFormError", "ScoreTable", "estimator_form", "score"]

FloatArray = NDArray[np.float64]


class EstimatorFormError(ObsGymError, TypeError):
    """An estimator that has none of the four forms :func:`score` takes."""


#: The forms whose classes live in optional packages: ``(module, class name)`` pairs.
_CLASSES = {
    "sb3": (("stable_baselines3.common.base_class", "BaseAlgorithm"),
            ("stable_baselines3.common.policies", "BasePolicy")),
    "torch": (("torch.nn", "Module"),),
}  # fmt: skip


def _instance_of(estimator: Any, where: tuple[tuple[str, str], ...]) -> bool:
    """Whether ``estimator`` is an instance of one of the classes; False without their package."""
    import importlib

    try:  # without the train extra nothing can be an SB3 model
        classes = tuple(getattr(importlib.import_module(module), name) for module, name in where)
    except ImportError:
        return False
    return isinstance(estimator, classes)


def estimator_form(estimator: Any) -> str:
    """Which of the four forms ``estimator`` takes.

    Parameters
    ----------
    estimator : object
        The estimator to classify.

    Returns
    -------
    str
        ``"sb3"`` (an SB3 model or policy), ``"torch"`` (a ``torch.nn.Module``),
        ``"filter"`` (an object with a ``filter`` method) or ``"callable"``.

    Raises
    ------
    EstimatorFormError
        If it is none of them (a ``TypeError``).
    """
    for form, where in _CLASSES.items():
        if _instance_of(estimator, where):
            return form
    if callable(getattr(estimator, "filter", None)):
        return "filter"
    if callable(estimator):
        return "callable"
    raise EstimatorFormError(
        "estimator must be an object with filter(ys, us, masks), a callable on one episode's "
        "(y, u, mask), a torch.nn.Module or a Stable-Baselines3 model or policy; "
        f"got {type(estimator).__name__}"
    )


def _checked(what: str, x_hat: Any, shape: tuple[int, ...]) -> FloatArray:
    """``x_hat`` as float64 of ``shape``; one-line :class:`DimensionError` otherwise."""
    try:
        arr = np.asarray(x_hat, dtype=np.float64)
    except (ValueError, TypeError):  # strings, ragged lists, objects
        raise DimensionError(f"{what} must return x_hat as an array of numbers of shape {shape}; "
                             f"got a {type(x_hat).__name__} that is not one (strings, ragged "
                             "lists or objects)") from None  # fmt: skip
    if arr.shape != shape:
        raise DimensionError(f"{what} must return x_hat of shape {shape}; got shape {arr.shape}")
    return arr


Estimates = FloatArray | tuple[FloatArray, FloatArray]


def _split(what: str, out: Any, shape: tuple[int, ...]) -> Estimates:
    """``x_hat``, or ``(x_hat, P)`` when ``out`` is a tuple, checked against ``shape``."""
    if not isinstance(out, tuple):
        return _checked(what, out, shape)
    if len(out) != 2:
        raise DimensionError(f"{what} must return x_hat or the tuple (x_hat, P); got a tuple of "
                             f"{len(out)} items")  # fmt: skip
    x_hat = _checked(what, out[0], shape)
    cov_shape = (*shape, shape[-1])
    try:
        P = np.asarray(out[1], dtype=np.float64)
    except (ValueError, TypeError):
        raise DimensionError(f"{what} must return P as an array of numbers of shape {cov_shape}; "
                             f"got a {type(out[1]).__name__} that is not one") from None
    if P.shape != cov_shape:
        raise DimensionError(f"{what} must return P of shape {cov_shape}; got shape {P.shape}")
    return x_hat, P


def _torch_estimates(module: Any, data: Any) -> Estimates:
    import torch

    was_training = module.training
    module.eval()
    try:
        with torch.no_grad():
            args = (torch.as_tensor(a, dtype=torch.float32) for a in (data.y, data.u, data.mask))
            out = module(*args)
    finally:
        module.train(was_training)
    parts = out if isinstance(out, tuple) else (out,)
    if len(parts) > 2 or not all(isinstance(a, torch.Tensor) for a in parts):
        raise DimensionError(f"the torch module must return a tensor x_hat of shape "
                             f"{data.x.shape} or the tuple (x_hat, P); got a "
                             f"{type(out).__name__}")  # fmt: skip
    arrays = tuple(a.detach().cpu().double().numpy() for a in parts)
    return _split("the torch module", arrays if len(arrays) == 2 else arrays[0], data.x.shape)


def _stack(items: list[Estimates]) -> Estimates:
    """One episode's estimates (and covariances) after another, as a batch."""
    if all(isinstance(it, tuple) for it in items):
        return np.stack([it[0] for it in items]), np.stack([it[1] for it in items])
    if any(isinstance(it, tuple) for it in items):
        raise DimensionError("the estimator must return (x_hat, P) on every episode or on none")
    return np.stack(items)  # type: ignore[arg-type]


def _array_estimates(estimator: Any, form: str, data: Any) -> Estimates:
    """``x_hat[k|k]`` (N, T, n) of an array-level estimator on ``data`` (and ``P``, if any)."""
    if form == "torch":
        return _torch_estimates(estimator, data)
    fn: Callable[..., Any] = estimator
    if form == "filter":
        kw = {"return_cov": True} if getattr(estimator, "has_covariance", False) else {}
        try:
            batched = estimator.filter(data.y, data.u, data.mask, **kw)
        except (ValueError, TypeError, IndexError):  # one episode at a time only
            batched = None
        x_part = batched[0] if isinstance(batched, tuple) and batched else batched
        if batched is not None and np.shape(x_part) == data.x.shape:  # the batched form
            return _split("the estimator", batched, data.x.shape)
        fn = functools.partial(estimator.filter, **kw)
    one = data.x.shape[1:]
    return _stack([_split("the estimator", fn(data.y[i], data.u[i], data.mask[i]), one)
                   for i in range(data.n_episodes)])  # fmt: skip


def _candidate(estimator: Any, form: str, name: str, env_id: str) -> Candidate:
    if form == "sb3":

        def act(eps: Episodes) -> Any:
            return rollout(estimator, eps.env_id, eps.n_episodes, eps.seed, eps.env_kwargs)

        return Candidate(name, "yours", f"SB3 policy on {env_id}", act, form="policy")
    return Candidate(name, "yours", f"{form} estimator", lambda eps: _array_estimates(
        estimator, form, eps.data), form=form)  # fmt: skip


@dataclass(frozen=True)
class ScoreTable(Scores):
    """The :class:`~train.evaluation.engine.Scores` of :func:`score`, with its own output.

    ``str(table)`` and :meth:`to_markdown` give the table as ``obsgym score`` prints it;
    :meth:`to_csv` and :meth:`to_json` write every number of every row.
    """

    def to_markdown(self) -> str:
        """The table as ``obsgym score`` prints it (:func:`train.evaluation.render.score_table`)."""
        return score_table(self)

    def __str__(self) -> str:
        return self.to_markdown()

    def to_csv(self, path: str | Path) -> Path:
        """Write every number of the table, one line per row; returns ``path``."""
        write_csv(Path(path), records(self), FIELDS)
        return Path(path)

    def to_json(self, path: str | Path) -> Path:
        """Write the id, episodes, seed and every row's numbers as strict JSON; returns ``path``."""
        write_json(Path(path), {"env_id": self.env_id, "n_episodes": self.n_episodes,
                                "seed": self.seed, "rows": records(self)})  # fmt: skip
        return Path(path)


def score(
    estimator: Any | None, env_id: str = "obsgym/LTIEstimate-v0", *,
    n_episodes: int = DEFAULT_EPISODES, seed: int = REPORT_SEED, name: str = "yours",
    env_kwargs: dict[str, Any] | None = None,
) -> ScoreTable:  # fmt: skip
    """Score ``estimator`` and every applicable baseline and bound on the same episodes.

    Parameters
    ----------
    estimator : object, callable, torch.nn.Module, SB3 model or policy, or None
        One of the four forms of :func:`estimator_form`; ``None`` scores the baselines only.
    env_id : str
        A registered id (the ``obsgym/`` namespace may be left out). Array-level
        estimators are scored on its Estimate id (a Gain id's episodes are the
        same); an SB3 policy acts on ``env_id`` itself.
    n_episodes : int
        Number of episodes (at least 2, for the intervals; default
        :data:`~train.evaluation.engine.DEFAULT_EPISODES`).
    seed : int
        Episode ``i`` is ``reset(seed=seed + i)`` for every row; default the report's seed.
    name : str
        The estimator's row name (not a baseline's).
    env_kwargs : dict, optional
        Keyword arguments of ``gym.make`` (``history=4``, ``scenario=...``).

    Returns
    -------
    ScoreTable
        The estimator's row first, then the baselines, then the bounds.

    Raises
    ------
    EstimatorFormError
        If ``estimator`` has none of the four forms (a ``TypeError``).
    DimensionError
        If the estimator returns estimates of the wrong shape or not numbers (a ``ValueError``).
    ValueError
        If ``n_episodes`` is below 2, or ``name`` is a baseline's name (both checked
        before any episode is scored).
    """
    env_id = resolve_env_id(env_id)
    n_episodes = check_episodes(n_episodes, env_id)
    form = None if estimator is None else estimator_form(estimator)
    candidates = []
    if form is not None:
        taken = baseline_specs(env_id, env_kwargs)[1]
        if name in taken:
            raise ValueError(f"name must differ from the baselines' names ({', '.join(taken)}); "
                             f"got {name!r}")  # fmt: skip
        candidates.append(_candidate(estimator, form, name, env_id))
    scores = score_id(env_id, n_episodes, seed, candidates=candidates, env_kwargs=env_kwargs)
    return ScoreTable(**{f.name: getattr(scores, f.name) for f in fields(scores) if f.init})
