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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from baselines.errors import ObsGymError
from obsgym.envs._base import SCENARIO_KWARGS
from obsgym.reference import EstimatorSpec, available_estimators
from obsgym.registration import ENV_SPECS
from train.config import REPORT_SEED, CLIError, closest, paired_estimate_id, resolve_env_id
from train.evaluation.policies import BaselinePolicy
from train.evaluation.rollout import Rollout, rollout, summarize
from train.evaluation.uncertain_report import evaluate_uncertain, is_uncertain
from train.sb3.checkpoint import (
    BEST_FILE,
    BEST_NORMALIZER_FILE,
    MODEL_FILE,
    NORMALIZER_FILE,
    CheckpointError,
    UntrustedRunError,
    load_arrays,
    load_legacy_model,
    load_legacy_normalizer,
    load_model,
    load_normalizer,
)

__all__ = [
    "REPORT_SEED",
    "BaselineResult",
    "BaselineScore",
    "SavedRun",
    "SkippedRun",
    "baseline_specs",
    "evaluate_baseline",
    "evaluate_run",
    "find_runs",
    "load_run",
    "scan_runs",
    "score_baselines",
]


@dataclass
class SavedRun:
    """A run folder written by :func:`train.sb3.train.train_run`.

    Loading never unpickles anything unless ``trust_pickle`` is set: the
    model is rebuilt from ``config.yml`` and receives the tensors of
    ``model.pt`` / ``best_model.pt`` (:mod:`train.sb3.checkpoint`).
    """

    path: Path
    config: dict[str, Any]
    model_path: Path
    normalizer_path: Path | None
    result: dict[str, Any]
    trust_pickle: bool = False
    _model: Any = field(default=None, init=False, repr=False)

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

    @property
    def supervised(self) -> bool:
        """A kalmannet / gru run (:mod:`train.supervised`), not an SB3 agent."""
        from train.supervised.config import SUPERVISED_ALGOS

        return self.algo in SUPERVISED_ALGOS

    @property
    def legacy(self) -> bool:
        """Whether the model is a pickle-based SB3 ``.zip`` (read only with ``trust_pickle``)."""
        return self.model_path.suffix == ".zip"

    @property
    def status(self) -> str:
        """``complete``, ``interrupted`` or ``unknown`` (no ``result.json``)."""
        return str(self.result.get("status", "complete" if self.result else "unknown"))

    def load_model(self) -> Any:
        """The SB3 model (CPU), or a supervised run's estimator (runner protocol), loaded once.

        Raises ``CheckpointError`` (SB3) or ``WeightsError`` (kalmannet, gru)
        naming a bad file; nothing is unpickled unless ``trust_pickle``.
        """
        if self._model is None:
            if self.supervised:
                from train.supervised.runner import load_estimator

                best = self.model_path.name.startswith("best")
                self._model = load_estimator(self.path, "best" if best else "final")
            elif self.legacy:
                self._model = load_legacy_model(
                    self.model_path, self.algo, trust_pickle=self.trust_pickle
                )
            else:
                self._model = load_model(self.model_path, self.config)
        return self._model

    def check(self) -> None:
        """Read the model and the normaliser statistics now (weights and arrays only).

        Raises ``CheckpointError`` naming the bad file; used to skip a bad run
        before any evaluation starts.
        """
        self.load_model()
        if self.normalizer_path is not None and self.normalizer_path.suffix == ".npz":
            load_arrays(self.normalizer_path)

    def normalizer(self) -> Any:
        """``None``, or ``env -> VecNormalize`` with the run's frozen statistics."""
        path = self.normalizer_path
        if path is None:
            return None
        if path.suffix == ".pkl":
            return lambda env: load_legacy_normalizer(path, env, trust_pickle=self.trust_pickle)
        return lambda env: load_normalizer(path, env)


def _read_config(run_dir: Path) -> dict[str, Any]:
    cfg_path = run_dir / "config.yml"
    if not cfg_path.is_file():
        raise CLIError(
            f"{run_dir} is not a run folder (no config.yml); runs are written by `obsgym train`"
        )
    try:
        config = yaml.safe_load(cfg_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError) as err:
        reason = str(err).strip().splitlines()[0]
        raise CheckpointError(f"{cfg_path} is not readable YAML ({reason})") from None
    if not isinstance(config, dict) or not {"algo", "env_id"} <= set(config):
        raise CheckpointError(f"{cfg_path} must be a mapping with algo and env_id")
    from train.supervised.config import SUPERVISED_ALGOS

    hp = config.get("hyperparams")
    if config["algo"] not in SUPERVISED_ALGOS and not (isinstance(hp, dict) and "policy" in hp):
        # An SB3 model is rebuilt from its entry: without it there is nothing to rebuild.
        raise CheckpointError(
            f"{cfg_path} must hold the hyperparameters the model was trained with, a mapping "
            f"`hyperparams` with at least `policy` (as `obsgym train` writes it); got "
            f"{'no hyperparams' if hp is None else repr(hp)[:80]}"
        )
    config.setdefault("hyperparams", {})
    config["hyperparams"] = config["hyperparams"] or {}
    return config


def _model_file(run_dir: Path, checkpoint: str) -> Path:
    """``model.pt`` / ``best_model.pt``, else the legacy ``.zip`` (refused later unless trusted)."""
    if checkpoint not in ("final", "best"):
        raise CLIError(f"checkpoint must be 'final' or 'best'; got {checkpoint!r}")
    new, old = (MODEL_FILE, "model.zip") if checkpoint == "final" else (BEST_FILE, "best_model.zip")
    if (run_dir / new).is_file() or not (run_dir / old).is_file():
        return run_dir / new
    return run_dir / old


def load_run(
    path: str | Path, checkpoint: str = "final", *, trust_pickle: bool = False
) -> SavedRun:
    """A run from its folder, or from a model file (``.pt``, legacy ``.zip``) inside it.

    rl-zoo3 run folders (``<algo>/<env>_N``, or their ``<env>.zip``) are read too
    (:func:`train.evaluation.zoo_runs.load_zoo_run`: no unpickling).

    Parameters
    ----------
    path : str or Path
    checkpoint : {"final", "best"}
        ``model.pt`` or ``best_model.pt`` (ignored when ``path`` is a file).
    trust_pickle : bool
        Allow a pickle-based run (``model.zip``, ``vecnormalize.pkl``) to be
        read by unpickling, with a warning. Off: such a run is refused.

    Raises
    ------
    CLIError
        If the folder has no ``config.yml`` or no model file.
    CheckpointError
        If ``config.yml`` is unreadable; UntrustedRunError for a pickle-based
        run without ``trust_pickle``.
    """
    import json

    from train.evaluation.zoo_runs import is_zoo_run, load_zoo_run

    p = Path(path)
    if is_zoo_run(p):  # rl-zoo3's layout: <algo>/<env>_N/<env>.zip, <env>/config.yml
        return load_zoo_run(p, checkpoint, trust_pickle=trust_pickle)
    if p.suffix in (".pt", ".zip"):
        run_dir, model_path = p.parent, p
    else:
        run_dir = p
        model_path = _model_file(p, checkpoint)
    config = _read_config(run_dir)
    if not model_path.is_file():
        status = ""
        if checkpoint == "final" and (run_dir / BEST_FILE).is_file():
            status = " (it has a best_model.pt: use --checkpoint best)"
        raise CheckpointError(f"{model_path} does not exist{status}")
    best = model_path.name.startswith("best_model")
    candidates = (
        [BEST_NORMALIZER_FILE, NORMALIZER_FILE, "vecnormalize.pkl"]
        if best
        else [NORMALIZER_FILE, "vecnormalize.pkl"]
    )
    norm = next((run_dir / c for c in candidates if (run_dir / c).is_file()), None)
    for legacy in (model_path, norm):
        if legacy is not None and legacy.suffix in (".zip", ".pkl") and not trust_pickle:
            raise UntrustedRunError(
                f"{legacy} is a pickle-based file: loading it could run code from the folder; "
                "retrain the run, or pass --trust-pickle if you trust its source"
            )
    res_path = run_dir / "result.json"
    try:
        result = json.loads(res_path.read_text(encoding="utf-8")) if res_path.is_file() else {}
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{res_path} is not readable JSON ({err})") from None
    return SavedRun(run_dir, config, model_path, norm, result, trust_pickle)


@dataclass(frozen=True)
class SkippedRun:
    """A folder under ``--runs-dir`` that could not be used, and why (one line)."""

    path: Path
    reason: str


def scan_runs(
    root: str | Path,
    env_ids: list[str] | None = None,
    *,
    checkpoint: str = "final",
    trust_pickle: bool = False,
    check_models: bool = True,
) -> tuple[list[SavedRun], list[SkippedRun]]:
    """Every usable run under ``root`` (a folder with ``config.yml``), and the ones skipped.

    A run is usable if its ``config.yml`` reads, it has the model of
    ``checkpoint`` (``best`` also finds ``best_model.pt`` in runs that never
    wrote a final model) and, with ``check_models``, the model loads
    (weights only). Anything else is skipped with its reason; nothing raises.
    """
    root = Path(root)
    runs: list[SavedRun] = []
    skipped: list[SkippedRun] = []
    if not root.exists():
        return runs, skipped
    for cfg in sorted(root.rglob("config.yml")):
        try:
            run = load_run(cfg.parent, checkpoint, trust_pickle=trust_pickle)
            if env_ids is not None and run.env_id not in env_ids:
                continue
            if check_models:
                run.check()
        except (CLIError, ObsGymError, OSError) as err:  # WeightsError is an ObsGymError
            skipped.append(SkippedRun(cfg.parent, str(err).splitlines()[0]))
            continue
        runs.append(run)
    return runs, skipped


def find_runs(
    root: str | Path,
    env_ids: list[str] | None = None,
    *,
    checkpoint: str = "final",
    trust_pickle: bool = False,
) -> list[SavedRun]:
    """The usable runs of :func:`scan_runs` (models not loaded yet; bad folders left out)."""
    return scan_runs(
        root, env_ids, checkpoint=checkpoint, trust_pickle=trust_pickle, check_models=False
    )[0]


def evaluate_run(
    run: SavedRun, n_episodes: int, seed: int = REPORT_SEED, env_id: str | None = None
) -> Rollout:
    """Roll a saved model out on its id (or ``env_id``) with its env kwargs."""
    if run.supervised:  # kalmannet / gru: train.supervised.evaluate
        from train.supervised.evaluate import evaluate_supervised

        checkpoint = "best" if run.model_path.name.startswith("best") else "final"
        return evaluate_supervised(run.path, n_episodes, seed, env_id, checkpoint)
    target = resolve_env_id(env_id) if env_id else run.env_id
    if target != run.env_id:
        raise CLIError(
            f"the model was trained on {run.env_id}; it cannot act on {target} (other spaces)"
        )
    return rollout(
        run.load_model(),
        target,
        n_episodes,
        seed,
        run.env_kwargs,
        normalizer=run.normalizer(),
        policy_io=run.config["hyperparams"],
    )


def baseline_specs(
    env_id: str, env_kwargs: dict[str, Any] | None = None
) -> tuple[str, dict[str, EstimatorSpec]]:
    """The Estimate id baselines of ``env_id`` run on, and the estimators that apply there."""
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
    """The named baseline of ``env_id`` (case-insensitive); ``CLIError`` explaining otherwise.

    The message lists the baselines of ``env_id`` and the close names among
    them; a baseline that exists but does not apply to ``env_id`` (``mcv``
    on an LTI id) is named with the ids it applies to.
    """
    env_id = resolve_env_id(env_id)
    _, specs = baseline_specs(env_id)
    folded = {k.lower(): k for k in specs}
    if name.lower() in folded:
        return specs[folded[name.lower()]]
    where: dict[str, list[str]] = {}
    for spec in ENV_SPECS:
        if spec.kind == "estimate":
            for other in baseline_specs(spec.id)[1]:
                where.setdefault(other.lower(), []).append(spec.id)
    if name.lower() in where:
        ids = where[name.lower()]
        raise CLIError(
            f"baseline {name!r} does not apply to {env_id}; it applies to {', '.join(ids)} "
            f"({'and its Gain id' if len(ids) == 1 else 'and their Gain ids'}); "
            f"the baselines of {env_id} are {', '.join(specs)}"
        )
    close = closest(name, list(specs))
    raise CLIError(
        f"unknown baseline {name!r} for {env_id}; available: {', '.join(specs)}"
        + (f" (closest: {', '.join(close)})" if close else "")
    )


@dataclass(frozen=True)
class BaselineScore:
    """One baseline (or bound) of an id scored on the report episodes, as ``report`` scores it.

    Attributes
    ----------
    name : str
    kind : {"baseline", "bound"}
        ``bound``: not implementable (``kalman_oracle`` knows each episode's unknowns).
    scored_on : str
        The id whose episodes it ran on (a Gain id's paired Estimate id).
    design_time_s : float
        Seconds in ``spec.build()``, all sampling phases.
    summary : dict
        ``n_episodes``, ``mse_db``, ``ci_low_db``, ``ci_high_db``, ``diverged`` (and, on ids
        without unknowns, every metric of :func:`train.evaluation.rollout.summarize`).
    """

    name: str
    kind: str
    scored_on: str
    design_time_s: float
    summary: dict[str, Any]


def score_baselines(
    env_id: str, n_episodes: int, seed: int = REPORT_SEED, names: list[str] | None = None
) -> list[BaselineScore]:
    """Every applicable baseline of ``env_id`` (or those in ``names``) on the report episodes.

    The same numbers as ``obsgym report``: on ids with unknowns theta every
    baseline and bound is scored at array level against the clairvoyant bound
    (:func:`train.evaluation.uncertain_report.evaluate_uncertain`), on the
    others each baseline acts through the rollout code
    (:func:`evaluate_baseline`).
    """
    env_id = resolve_env_id(env_id)
    if is_uncertain(env_id):
        table = evaluate_uncertain(env_id, n_episodes, seed, names=names)
        return [
            BaselineScore(
                r.name,
                r.kind,
                env_id,
                r.design_time,
                {
                    "n_episodes": r.summary.n_episodes,
                    "mse_db": r.summary.mean_db,
                    "ci_low_db": r.summary.ci_low_db,
                    "ci_high_db": r.summary.ci_high_db,
                    "mean_ratio": r.summary.mean_ratio,
                    "diverged": int(np.sum(~np.isfinite(r.ratios))),
                },
            )
            for r in table.rows
            if r.summary is not None
        ]
    _, specs = baseline_specs(env_id)
    out = []
    for name, spec in specs.items():
        if names is not None and name not in names:
            continue
        b = evaluate_baseline(spec, env_id, n_episodes, seed)
        out.append(
            BaselineScore(name, "baseline", b.scored_on, b.design_time, summarize(b.rollout))
        )
    return out
