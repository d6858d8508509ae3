"""The generated parts of the documentation: one episode per env family, drawn from the env.

``python docs/gen_figures.py --out DIR`` writes one PNG per env family (what the site's
env pages show); ``--readme`` writes the README's picture, ``docs/assets/episode.png``.
The documentation build (``docs/hooks.py``) calls :func:`family_figure` and
:func:`facts_table` itself, so the site never shows a stale figure.

Each figure is one seeded episode of the family's Estimate id, run through
``gym.make``: the env's own ``info`` gives the true state, the reference estimate
``x_hat_ref`` and the masks and outliers of every step; a baseline acts on the env
through :class:`train.sb3.policies.BaselinePolicy` (it decodes each observation
into ``y``, ``u`` and the mask, as any agent sees them) and the env's ``info["x_hat"]``
is the estimate it scored.
"""

from __future__ import annotations

import argparse
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import obsgym
from obsgym.reference import available_estimators
from train.config import REPORT_SEED
from train.sb3.policies import BaselinePolicy

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Family:
    """One env family: its page, its Estimate id and the baseline its figure shows."""

    slug: str
    title: str
    prefix: str
    baseline: str
    steps: int = 200
    #: Further id prefixes documented on the same page.
    more: tuple[str, ...] = ()
    #: The id of the figure (default: the first Estimate id).
    figure_id: str = ""


#: Every env family, in the order of the site's navigation.
FAMILIES = (
    Family("lti", "LTI", "LTI", "luenberger"),
    Family("multirate", "Multirate", "Multirate", "multirate_lmi", 120),
    Family("outlier", "Outlier", "Outlier", "mcv", 400),
    Family("robust", "Robust", "Robust", "kalman"),
    Family("gpswheel", "GPSWheel", "GPSWheel", "kalman_periodic", 200),
    Family("mismatch", "Mismatch", "Mismatch", "kalman"),
    Family("noiseshift", "NoiseShift", "NoiseShift", "kalman"),
    Family("randomplant", "RandomPlant", "RandomPlant", "window_ls"),
    Family(
        "canonical",
        "Canonical",
        "Canonical",
        "kalman",
        more=("CanonicalRotated",),
        figure_id="obsgym/CanonicalRotatedEstimate-v0",
    ),
)


def family_of(env_id: str) -> Family:
    """The family of a registered id (``obsgym/MultirateGain-v0`` -> Multirate)."""
    name = env_id.split("/")[-1].split("-")[0]
    for fam in FAMILIES:
        for prefix in (fam.prefix, *fam.more):
            if name in (f"{prefix}Estimate", f"{prefix}Gain"):
                return fam
    raise KeyError(f"env_id must belong to one of the documented families; got {env_id!r}")


def family_ids(fam: Family) -> list[str]:
    """The registered ids of ``fam`` (Estimate first)."""
    return [i for i in obsgym.env_ids() if family_of(i) is fam]


def estimate_id(fam: Family) -> str:
    """The family's Estimate id (its baselines' scores and its figure)."""
    return next(i for i in family_ids(fam) if "Estimate" in i)


def episode(env_id: str, baseline: str, seed: int = REPORT_SEED) -> dict[str, np.ndarray]:
    """One episode of ``env_id`` with ``baseline`` acting, from the env's observations and info.

    Returns
    -------
    dict
        ``state``, ``x_hat_ref``, ``x_hat`` (the baseline's scored estimate), shape
        ``(T, n)``; ``y`` (as decoded from the observations), ``mask``, ``outlier``,
        shape ``(T, p)``.
    """
    env = gym.make(env_id)
    spec = available_estimators(env.unwrapped.scenario)[baseline]  # type: ignore[attr-defined]
    policy = BaselinePolicy(spec, env)
    obs, info = env.reset(seed=seed)
    keys = ("state", "x_hat_ref", "x_hat", "y", "mask", "outlier")
    out: dict[str, list[Any]] = {k: [] for k in keys}
    done, start = False, True
    while not done:
        y, _, _ = policy.decode(np.asarray(obs, dtype=np.float64)[None])
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        for k in keys:
            out[k].append(y[0] if k == "y" else np.asarray(info[k]))
        done = terminated or truncated
    env.close()
    return {k: np.asarray(v) for k, v in out.items()}


def family_figure(fam: Family, seed: int = REPORT_SEED) -> bytes:
    """The PNG of one episode of the family's Estimate id (first ``fam.steps`` steps)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env_id = fam.figure_id or estimate_id(fam)
    ep = episode(env_id, fam.baseline, seed)
    T = min(fam.steps, len(ep["state"]))
    k = np.arange(T)
    n, p = ep["state"].shape[1], ep["y"].shape[1]
    fig, axes = plt.subplots(n + p, 1, figsize=(8, 1.55 * (n + p) + 0.6), sharex=True)
    for i in range(n):
        ax = axes[i]
        ax.plot(k, ep["state"][:T, i], color="k", lw=1.4, label="true state")
        ax.plot(k, ep["x_hat_ref"][:T, i], color="tab:blue", lw=1.0, label="reference x_hat_ref")
        ax.plot(k, ep["x_hat"][:T, i], color="tab:orange", lw=1.0, ls="--", label=fam.baseline)
        ax.set_ylabel(f"x{i + 1}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    for j in range(p):
        ax = axes[n + j]
        sampled = ep["mask"][:T, j]
        bad = ep["outlier"][:T, j] & sampled
        good = sampled & ~bad
        ax.plot(k[good], ep["y"][:T, j][good], ".", ms=3, color="tab:green", label="sampled")
        if bad.any():
            ax.plot(k[bad], ep["y"][:T, j][bad], "x", ms=5, color="tab:red", label="outlier")
        skipped = ~sampled
        if skipped.any():
            ax.plot(
                k[skipped],
                np.zeros(int(skipped.sum())),
                "|",
                ms=4,
                color="0.6",
                label="not sampled",
            )
        ax.set_ylabel(f"y{j + 1}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("step k")
    fig.suptitle(f"{env_id}, reset(seed={seed}): first {T} steps", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return buf.getvalue()


def facts_table(fam: Family) -> str:
    """Markdown: per id of ``fam``, its spaces, horizon and registered keyword arguments."""
    from obsgym.registration import ENV_SPECS

    lines = [
        "| id | action space | observation space | max_episode_steps | registered kwargs |",
        "| --- | --- | --- | --- | --- |",
    ]
    for spec in ENV_SPECS:
        if spec.id not in family_ids(fam):
            continue
        env = gym.make(spec.id)
        kwargs = ", ".join(f"`{k}={v!r}`" for k, v in gym.spec(spec.id).kwargs.items())
        lines.append(
            f"| `{spec.id}` | `{env.action_space}` | `{env.observation_space}` | "
            f"{env.spec.max_episode_steps} | {kwargs} |"  # type: ignore[union-attr]
        )
        env.close()
    return "\n".join(lines) + "\n"


def model_block(fam: Family) -> str:
    """Markdown: the nominal model of the family's scenario (``A, B, C, G, Q, R``, ``x0``)."""
    env = gym.make(estimate_id(fam))
    scenario = env.unwrapped.scenario  # type: ignore[attr-defined]
    env.close()
    plant = scenario.plant
    lines = ["```text"]
    for name in ("A", "B", "C", "G", "Q", "R"):
        value = np.asarray(getattr(plant, name))
        text = np.array2string(value, precision=4, suppress_small=True, max_line_width=88)
        lines.append(f"{name} = " + text.replace("\n", "\n" + " " * (len(name) + 3)))
    lines.append(f"x0 ~ N({np.array2string(np.asarray(plant.x0_mean), precision=4)}, P0)")
    lines.append(f"horizon = {scenario.horizon}, sensing period M = {scenario.sensing.period}")
    lines.append("```")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write one PNG per env family here")
    parser.add_argument(
        "--readme", action="store_true", help="write the README's picture, docs/assets/episode.png"
    )
    args = parser.parse_args(argv)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        for fam in FAMILIES:
            path = args.out / f"{fam.slug}.png"
            path.write_bytes(family_figure(fam))
            print(f"wrote {path}")
    if args.readme:
        path = HERE / "assets" / "episode.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(family_figure(FAMILIES[2]))  # Outlier: masks and outliers both show
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
