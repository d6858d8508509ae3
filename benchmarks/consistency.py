"""How sure is it? Consistency of the nominal Kalman filter where its model holds and where not.

Usage::

    python benchmarks/consistency.py [--episodes 400] [--seed 777000]

On dataset episodes (``obsgym.datasets.episodes``) of ``obsgym/LTIEstimate-v0``
(the model holds), ``obsgym/MismatchEstimate-v0`` (every episode draws its own
plant; the filter keeps the nominal one) and ``obsgym/OutlierEstimate-v0``
(gross outliers on the measurements), prints a Markdown table per row (the
nominal ``kalman`` and, for comparison, the clairvoyant filter on the Mismatch
id and the robust filters on the Outlier id): ANEES with its 95 % band
(``N T n`` dof), verdict and standard error (from the independent episodes),
the share of steps whose ANEES over the episodes is in its band, the coverage
of the 95 % ellipsoids, the ANIS of the Kalman filters, the mean NLL per step
and the NLL in dB against the nominal Kalman filter. Then the mean NLL reward
per step (``gym.make_vec(id, covariance=True, reward="nll")``, ``reset(seed=seed)``)
that the env's reference estimate reporting the env's ``P_ref`` earns on each id,
with its standard error. BLAS threads are limited (``OBSGYM_BLAS_THREADS``,
default 1).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from baselines import consistency
from baselines.kalman_filters import KalmanFilter
from obsgym import datasets, reference
from obsgym.envs.vector import EstimateVectorEnv
from obsgym.threads import blas_threads, limit_blas_threads

CASES = (
    ("obsgym/LTIEstimate-v0", ("kalman",)),
    ("obsgym/MismatchEstimate-v0", ("kalman", "kalman_oracle")),
    ("obsgym/OutlierEstimate-v0", ("kalman", "robust_huber", "robust_chi2")),
)


def _innovation_score(runner: object, data: datasets.EpisodeData) -> str:
    """ANIS with verdict of a :class:`KalmanFilter` (``-`` for other runners)."""
    if type(runner) is not KalmanFilter:
        return "-"
    res = runner.filter(data.y, data.u, data.mask, return_covariances=True)
    nu = np.where(data.mask, np.asarray(data.y) - res.x_prior @ runner.C.T, np.nan)
    S = runner.C @ res.P_prior @ runner.C.T + runner.R
    score = consistency.anis(nu, S, data.mask)
    return f"{score.value:.4g} ({score.verdict})"


def _reference_reward(env_id: str, episodes: int, seed: int) -> tuple[float, float]:
    """Mean NLL reward per step of the reference action, and its standard error."""
    venv = gym.make_vec(
        env_id,
        num_envs=episodes,
        vectorization_mode="vector_entry_point",
        covariance=True,
        reward="nll",
    )
    _, info = venv.reset(seed=seed)
    native = venv.unwrapped
    assert isinstance(native, EstimateVectorEnv)
    total = np.zeros(episodes)
    for _ in range(native.horizon):
        action = native.estimate_to_action(info["x_hat_ref_next"], info["P_ref_next"])
        _, reward, _, _, info = venv.step(action)
        total += reward
    per_episode = total / native.horizon
    return float(per_episode.mean()), float(per_episode.std(ddof=1) / np.sqrt(episodes))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--seed", type=int, default=777_000)
    args = parser.parse_args(argv)
    with limit_blas_threads(blas_threads() or 1):
        _table(args.episodes, args.seed)


def _table(episodes: int, seed: int) -> None:
    print(f"{episodes} episodes per id, seed {seed}\n")
    print(
        "| id | estimator | ANEES | 95 % band | verdict | s.e. | steps in band "
        "| coverage (95 %) | ANIS | NLL / step | NLL dB vs kalman |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    start = time.perf_counter()
    for env_id, names in CASES:
        data = datasets.episodes(env_id, seed=seed, n_episodes=episodes)
        rows = reference.available_estimators(datasets.EpisodeSource(env_id).scenario)
        runs = {}
        for name in names:
            if name == "kalman_oracle":  # one filter per episode, of its own plant
                assert data.theta is not None
                theta = data.theta
                out = [
                    rows[name]
                    .build(theta=theta[i])
                    .filter(data.y[i], data.u[i], data.mask[i], return_cov=True)
                    for i in range(len(data.y))
                ]
                runner, x_hat, P = (
                    None,
                    np.stack([o[0] for o in out]),
                    np.stack([o[1] for o in out]),
                )
            else:
                runner = rows[name].build()
                x_hat, P = runner.filter(data.y, data.u, data.mask, return_cov=True)
            runs[name] = (runner, np.asarray(data.x) - x_hat, P)
        _, e_ref, P_ref = runs["kalman"]
        for name, (runner, e, P) in runs.items():
            score = consistency.anees(e, P)
            cover = consistency.coverage(e, P)
            nll = consistency.gaussian_nll(e, P)
            db = consistency.nll_db(e, P, e_ref, P_ref).db
            print(
                f"| `{env_id}` | `{name}` | {score.value:.4g} | "
                f"[{score.lower:.4f}, {score.upper:.4f}] | {score.verdict} | "
                f"{score.standard_error:.2g} | {score.steps_inside:.0%} | "
                f"{cover.fraction:.2%} ± {cover.standard_error:.2%} | "
                f"{_innovation_score(runner, data)} | {nll.mean:.4g} | {db:+.2f} |"
            )
    print("\n| id | NLL reward of the reference (mean per step) | s.e. |")
    print("| --- | --- | --- |")
    for env_id, _ in CASES:
        mean, se = _reference_reward(env_id, episodes, seed)
        print(f"| `{env_id}` | {mean:.4g} | {se:.2g} |")
    print(f"\n{time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
