"""The plots of one id in ``obsgym report``: errors on one episode, error norms, a bar chart.

Every id gets the same three figures, whether its rows come from the rollout code
(:class:`train.evaluation.report.Row`) or, on ids with unknowns, from the
array-level scores of :mod:`train.evaluation.uncertain_report`:

- ``<id>_episode.png``: each shown estimator's error ``x - x_hat`` on the first
  episode, one panel each, against the band ``+-sqrt(mse_ref / n)``;
- ``<id>_error.png``: the error norms ``||x - x_hat||`` on that episode;
- ``<id>_mse_db.png``: every row's MSE dB with its 95 % CI (bounds in grey).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from train.io import slug

__all__ = ["Bar", "Trace", "id_plots"]

FloatArray = NDArray[np.float64]

_COLORS = {"agent": "tab:orange", "baseline": "tab:blue", "bound": "tab:gray"}


@dataclass(frozen=True)
class Trace:
    """One estimator on the first episode of an id.

    Attributes
    ----------
    name, kind : str
        ``kind`` is ``agent``, ``baseline`` or ``bound``.
    x, x_hat : ndarray, shape (T, n)
        True states and estimates (NaN after a diverged episode ended).
    mse_ref : ndarray, shape (T,)
    """

    name: str
    kind: str
    x: FloatArray
    x_hat: FloatArray
    mse_ref: FloatArray

    @property
    def ratio(self) -> float:
        """``sum_k ||x[k] - x_hat[k]||^2 / sum_k mse_ref[k]`` over the steps both are finite."""
        err = np.sum((self.x - self.x_hat) ** 2, axis=1)
        ok = np.isfinite(err) & np.isfinite(self.mse_ref)
        return float(np.sum(err[ok]) / np.sum(self.mse_ref[ok])) if ok.any() else float("inf")


@dataclass(frozen=True)
class Bar:
    """One row of the bar chart: MSE dB vs ``mse_ref`` and its 95 % CI."""

    name: str
    kind: str
    mse_db: float
    ci_low_db: float
    ci_high_db: float


def id_plots(
    env_id: str,
    traces: list[Trace],
    bars: list[Bar],
    episode_seed: int,
    n_episodes: int,
    out_dir: Path,
) -> list[str]:
    """Write the three figures of ``env_id``; returns their file names (in ``out_dir``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    base = slug(env_id)
    files = []
    T = min(traces[0].x.shape[0], 120)  # the first steps: a whole episode is too dense
    n = traces[0].x.shape[1]
    # Small multiples: one panel per estimator, its own error x - x_hat per state,
    # on a shared axis, against the Kalman reference's RMS error (a band).
    band = np.sqrt(traces[0].mse_ref[:T] / n)
    steps = np.arange(T)
    colors = [f"C{i}" for i in range(n)]
    fig, axes = plt.subplots(
        len(traces), 1, figsize=(9, 1.9 * len(traces) + 0.9), sharex=True, sharey=True,
        squeeze=False,
    )  # fmt: skip
    errs = [t.x[:T] - t.x_hat[:T] for t in traces]
    peaks = [float(np.nanmax(np.abs(e))) if np.isfinite(e).any() else 0.0 for e in errs]
    # A shared scale, capped so that one diverging estimator does not flatten the others.
    cap = 10 * max(peaks[0], float(np.nanmax(band)) if np.isfinite(band).any() else 0.0)
    lim = 1.15 * min(max(peaks), cap) if cap > 0 else 1.0
    for ax, t, err, peak in zip(axes[:, 0], traces, errs, peaks):
        ax.fill_between(steps, -band, band, color="0.85", lw=0, label="±sqrt(mse_ref / n)")
        for i in range(n):
            ax.plot(steps, err[:, i], color=colors[i], lw=1.0, label=f"x{i + 1} - x_hat{i + 1}")
        ax.axhline(0.0, color="black", lw=0.6)
        ep_db = 10 * np.log10(t.ratio) if np.isfinite(t.ratio) and t.ratio > 0 else np.inf
        clipped = f" (clipped: peak {peak:.3g})" if peak > lim else ""
        ax.set_title(
            f"{t.name} ({t.kind}): this episode {ep_db:+.2f} dB vs mse_ref{clipped}",
            fontsize=9,
            loc="left",
        )
        ax.set_ylabel("error")
        ax.set_ylim(-lim, lim)
    axes[-1, 0].set_xlabel("step k")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle(
        f"{env_id}: estimation error per estimator, episode seed {episode_seed}, first {T} steps",
        fontsize=10,
    )
    fig.tight_layout()
    top = fig.subplotpars.top
    fig.subplots_adjust(top=top - 0.3 / fig.get_figheight())  # room for the legend
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, top + 0.2 / fig.get_figheight()),
        ncol=n + 1,
        fontsize=8,
        frameon=False,
    )
    files.append(_save(fig, out_dir, f"{base}_episode.png"))

    fig, ax = plt.subplots(figsize=(9, 3.2))
    for t in traces:
        style = {"color": "0.4", "ls": ":"} if t.kind == "bound" else {}
        ax.semilogy(np.linalg.norm(t.x - t.x_hat, axis=1), lw=1.0, label=t.name, **style)
    ax.semilogy(np.sqrt(traces[0].mse_ref), color="black", ls="--", lw=1.0, label="sqrt(mse_ref)")
    ax.set_xlabel("step k")
    ax.set_ylabel("||x - x_hat||")
    ax.set_title(f"{env_id}: error norm, episode seed {episode_seed}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    files.append(_save(fig, out_dir, f"{base}_error.png"))

    finite = [b for b in bars if np.isfinite(b.mse_db)]
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(finite) + 1.5))
    vals = np.array([b.mse_db for b in finite])
    lo = vals - np.array([b.ci_low_db for b in finite])
    hi = np.array([b.ci_high_db for b in finite]) - vals
    lo = np.where(np.isfinite(lo), lo, 0.0)
    hi = np.where(np.isfinite(hi), hi, 0.0)
    ax.barh(
        range(len(finite)),
        vals,
        xerr=[lo, hi],
        color=[_COLORS.get(b.kind, "tab:blue") for b in finite],
        capsize=3,
    )
    ax.set_yticks(range(len(finite)), [b.name for b in finite], fontsize=8)
    ax.axvline(0.0, color="black", lw=0.8)
    ax.invert_yaxis()
    ax.set_xlabel("MSE, dB vs mse_ref; bars: 95% CI; grey: a bound (not implementable)")
    ax.set_title(f"{env_id}: {n_episodes} episodes")
    fig.tight_layout()
    files.append(_save(fig, out_dir, f"{base}_mse_db.png"))
    return files


def _save(fig: object, out_dir: Path, name: str) -> str:
    import matplotlib.pyplot as plt

    fig.savefig(out_dir / name, dpi=110)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[arg-type]
    return name
