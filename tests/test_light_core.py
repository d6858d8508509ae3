"""The light core: obsgym and baselines work without the ``train`` extra.

A fresh interpreter refuses to import torch, Stable-Baselines3, sb3-contrib, matplotlib
and the other packages of the extras; in it, ``import obsgym``, ``import baselines``,
``gym.make`` and ``gym.make_vec`` of every id and every applicable baseline's design and
``filter`` must work.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).parents[1]

EXTRAS = (
    "torch", "stable_baselines3", "sb3_contrib", "matplotlib", "tensorboard", "rich",
    "tqdm", "ray", "optuna", "rl_zoo3", "seaborn",
)

BLOCKER = textwrap.dedent(
    f"""
    import importlib.abc, sys

    BLOCKED = {EXTRAS!r}

    class Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{{name}} is blocked: the light core must not import it")
            return None

    sys.meta_path.insert(0, Blocker())
    """
)

SCRIPT = BLOCKER + textwrap.dedent(
    """
    import gymnasium as gym
    import numpy as np

    import baselines
    import obsgym
    from obsgym import datasets, reference
    from obsgym.registration import env_ids

    ran = 0
    for env_id in env_ids():
        env = gym.make(env_id)
        obs, info = env.reset(seed=0)
        env.step(env.action_space.sample())
        venv = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        venv.step(venv.action_space.sample())
        source = datasets.EpisodeSource(env_id)
        data = source.episodes(np.arange(2))
        for name, spec in reference.available_estimators(source.scenario).items():
            if not spec.implementable:
                continue
            x_hat = spec.build().filter(data.y, data.u, data.mask)
            assert np.asarray(x_hat).shape == data.x.shape, (env_id, name)
            ran += 1
    print(f"light core ok: {len(env_ids())} ids, {ran} baselines")
    """
)


def test_envs_and_baselines_work_without_the_extras() -> None:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "light core ok" in done.stdout


def test_the_blocker_blocks() -> None:
    """The check above can fail: the same interpreter set-up refuses ``import torch``."""
    done = subprocess.run(
        [sys.executable, "-c", BLOCKER + "import torch"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode != 0 and "torch is blocked" in done.stderr
