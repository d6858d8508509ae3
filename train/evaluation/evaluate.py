"""``obsgym evaluate``: a saved model or a baseline on an id, over seeded episodes.

Both go through :func:`train.evaluation.rollout.rollout` (SB3's ``evaluate_policy``):
models directly, baselines through :class:`train.evaluation.policies.BaselinePolicy` on
the id itself (Estimate ids) or on its paired Estimate id (Gain ids: same
scenario and seeds, hence the same episodes). Episode ``i`` is seeded
``seed + i``; the default first seed :data:`REPORT_SEED` is disjoint from the
training seeds and the validation seeds of the evaluation callback.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.reference import EstimatorSpec, available_estimators
from train.config import REPORT_SEED, CLIError, paired_estimate_id, resolve_env_id
from train.evaluation.policies import BaselinePolicy
from train.evaluation.rollout import Rollout, rollout

__all__ = [
    "REPORT_SEED",
    "BaselineResult",
    "SavedRun",
    "baseline_specs",
    "evaluate_baseline",
    "evaluate_run",
    "find_runs",
    "load_run",
]


@dataclass
class SavedRun:
    """A run folder written by :func:`train.sb3.train.train_run`."""

    path: Path
    config: dict[str, Any]
    model_path: Path
    normalizer_path: Path | None
    result: dict[str, Any]

    @property
    def algo(self) -> str:
        return str(self.config["algo"])

    @property
    def env_id(self) -> str:
        return str(self.config["env_id"])

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return dict(self.config.get("env_kwargs") or {})

    @property
    def label(self) -> str:
        """``<algo> (<run folder name>)``."""
        return f"{self.algo} ({self.path.name})"

    def load_model(self) -> Any:
        """The SB3 model (CPU), or a supervised run's estimator (runner protocol)."""
        if self.model_path.suffix == ".pt":
            from train.supervised.runner import load_estimator

            best = self.model_path.name.startswith("best")
            return load_estimator(self.path, "best" if best else "final")
        from train.sb3.train import algo_class

        return algo_class(self.algo).load(str(self.model_path), device="cpu")


def load_run(path: str | Path, checkpoint: str = "final") -> SavedRun:
    """A run from its folder or from a ``.zip`` inside it.

    Parameters
    ----------
    path : str or Path
    checkpoint : {"final", "best"}
        ``model.zip`` or ``best_model.zip`` (ignored when ``path`` is a ``.zip``).

    Raises
    ------
    CLIError
        If the folder has no ``config.yml`` or no model.
    """
    import json

    p = Path(path)
    if p.suffix in (".zip", ".pt"):
        run_dir, model_path = p.parent, p
    else:
        run_dir = p
        if checkpoint not in ("final", "best"):
            raise CLIError(f"checkpoint must be 'final' or 'best'; got {checkpoint!r}")
        model_path = p / ("model.zip" if checkpoint == "final" else "best_model.zip")
        if not model_path.is_file() and (p / "model.pt").is_file():  # supervised run
            model_path = p / ("model.pt" if checkpoint == "final" else "best_model.pt")
    cfg_path = run_dir / "config.yml"
    if not cfg_path.is_file():
        raise CLIError(
            f"{run_dir} is not a run folder (no config.yml); runs are written by `obsgym train`"
        )
    if not model_path.is_file():
        raise CLIError(f"{model_path} does not exist")
    with open(cfg_path, encoding="utf-8") as fh:
        config = yaml.safe_load(fh)
    norm = run_dir / "vecnormalize.pkl"
    res_path = run_dir / "result.json"
    result = json.loads(res_path.read_text(encoding="utf-8")) if res_path.is_file() else {}
    return SavedRun(run_dir, config, model_path, norm if norm.is_file() else None, result)


def find_runs(root: str | Path, env_ids: list[str] | None = None) -> list[SavedRun]:
    """Every finished run (folder with ``config.yml`` and ``model.zip``) under ``root``, sorted."""
    root = Path(root)
    if not root.exists():
        return []
    runs = []
    for cfg in sorted(root.rglob("config.yml")):
        if (cfg.parent / "model.zip").is_file() or (cfg.parent / "model.pt").is_file():
            run = load_run(cfg.parent)
            if env_ids is None or run.env_id in env_ids:
                runs.append(run)
    return runs


def evaluate_run(
    run: SavedRun, n_episodes: int, seed: int = REPORT_SEED, env_id: str | None = None
) -> Rollout:
    """Roll a saved model out on its id (or ``env_id``) with its env kwargs."""
    if run.model_path.suffix == ".pt":  # kalmannet / gru: train.supervised.evaluate
        from train.supervised.evaluate import evaluate_supervised

        checkpoint = "best" if run.model_path.name.startswith("best") else "final"
        return evaluate_supervised(run.path, n_episodes, seed, env_id, checkpoint)
    target = resolve_env_id(env_id) if env_id else run.env_id
    if target != run.env_id:
        raise CLIError(
            f"the model was trained on {run.env_id}; it cannot act on {target} (other spaces)"
        )
    model = run.load_model()
    normalizer = str(run.normalizer_path) if run.normalizer_path else None
    return rollout(
        model,
        target,
        n_episodes,
        seed,
        run.env_kwargs,
        normalizer=normalizer,
        policy_io=run.config["hyperparams"],
    )


def baseline_specs(
    env_id: str, env_kwargs: dict[str, Any] | None = None
) -> tuple[str, dict[str, EstimatorSpec]]:
    """The Estimate id baselines of ``env_id`` run on, and the estimators that apply there."""
    import gymnasium as gym

    est_id = paired_estimate_id(env_id)
    scenario_kwargs = {
        k: v for k, v in (env_kwargs or {}).items() if k in ("scenario", *SCENARIO_KWARGS)
    }
    env = gym.make(est_id, **scenario_kwargs)
    try:
        return est_id, available_estimators(env.unwrapped.scenario)  # type: ignore[attr-defined]
    finally:
        env.close()


@dataclass
class BaselineResult:
    """A baseline's rollout and its design time (seconds in ``build``, all phases)."""

    spec: EstimatorSpec
    rollout: Rollout
    design_time: float
    scored_on: str


def evaluate_baseline(
    spec: EstimatorSpec,
    env_id: str,
    n_episodes: int,
    seed: int = REPORT_SEED,
    env_kwargs: dict[str, Any] | None = None,
) -> BaselineResult:
    """Roll a baseline out via :class:`BaselinePolicy` on the paired Estimate id of ``env_id``."""
    est_id = paired_estimate_id(env_id)
    scenario_kwargs = {
        k: v for k, v in (env_kwargs or {}).items() if k in ("scenario", *SCENARIO_KWARGS)
    }
    holder: dict[str, BaselinePolicy] = {}

    def make(env: Any) -> BaselinePolicy:
        holder["policy"] = BaselinePolicy(spec, env)
        return holder["policy"]

    t0 = time.perf_counter()
    r = rollout(make, est_id, n_episodes, seed, scenario_kwargs)
    r.wall_time = time.perf_counter() - t0
    return BaselineResult(spec, r, holder["policy"].design_time, est_id)


def baseline_by_name(env_id: str, name: str) -> EstimatorSpec:
    """The named baseline of ``env_id``; ``CLIError`` listing the available ones otherwise."""
    _, specs = baseline_specs(env_id)
    if name not in specs:
        import difflib

        close = difflib.get_close_matches(name, list(specs), n=3, cutoff=0.0)
        raise CLIError(
            f"unknown baseline {name!r} for {resolve_env_id(env_id)}; available: {', '.join(specs)}"
            + (f" (closest: {', '.join(close)})" if close else "")
        )
    return specs[name]
