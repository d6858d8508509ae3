"""The cost of an ``rgb_array`` frame: obsgym's numpy raster against matplotlib (run by hand).

Usage, from the repository root (``PYTHONPATH=.`` or the package installed)::

    python benchmarks/render_frames.py [--frames 50] [--repeats 3]

For each id, a single env with ``render_mode="rgb_array"`` plays half an episode of
fixed actions; then its frame (:func:`obsgym.envs.render.draw_frame`) is drawn
``--frames`` times, and the same content (the panels' lines and markers, at the
same size in pixels) is drawn with matplotlib's Agg backend into an RGB array, as
a matplotlib renderer would: a new figure per frame, and one figure built once
whose artists' data each frame replaces. Prints milliseconds per frame of each and
the ratios to numpy, best of ``--repeats``, BLAS limited to one thread.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

import obsgym  # noqa: F401  (registers the ids)
from obsgym.envs import render
from obsgym.envs._base import episode_trace
from obsgym.threads import limit_blas_threads

IDS = (
    "obsgym/LTIEstimate-v0",
    "obsgym/MultirateGain-v0",
    "obsgym/OutlierEstimate-v0",
    "obsgym/GPSWheelGain-v0",
)


def _matplotlib_frame(trace: render.EpisodeTrace, plt: Any) -> np.ndarray:
    """The frame's content drawn by matplotlib (Agg) into an (H, W, 3) uint8 array."""
    n = min(trace.x.shape[1], render.MAX_STATE_PANELS)
    p = min(trace.C.shape[0], render.MAX_OUTPUT_PANELS)
    dpi = 100
    fig, axes = plt.subplots(
        n + p, 1, figsize=(render.FRAME_WIDTH / dpi, render.FRAME_HEIGHT / dpi), dpi=dpi
    )
    k = np.arange(trace.x.shape[0])
    for i in range(n):
        ax = axes[i]
        ax.plot(k, trace.x_hat_ref[:, i], color="tab:orange")
        ax.plot(k[: len(trace.x_hat)], trace.x_hat[:, i], color="tab:blue")
        ax.plot(k, trace.x[:, i], color="black")
        ax.set_xlim(0, trace.horizon - 1)
    clean = trace.x @ trace.C.T
    for j in range(p):
        ax = axes[n + j]
        good = trace.mask[:, j] & ~trace.outliers[:, j]
        bad = trace.mask[:, j] & trace.outliers[:, j]
        ax.plot(k, clean[:, j], color="grey")
        ax.scatter(k[good], trace.y[good, j], s=4, color="green")
        ax.scatter(k[bad], trace.y[bad, j], s=9, color="red")
        ax.set_xlim(0, trace.horizon - 1)
    fig.canvas.draw()
    frame = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return frame


class _ReusedFigure:
    """A matplotlib figure built once, whose artists' data a frame replaces (the cheap way)."""

    def __init__(self, trace: render.EpisodeTrace, plt: Any) -> None:
        self.n = min(trace.x.shape[1], render.MAX_STATE_PANELS)
        self.p = min(trace.C.shape[0], render.MAX_OUTPUT_PANELS)
        dpi = 100
        self.fig, self.axes = plt.subplots(
            self.n + self.p,
            1,
            figsize=(render.FRAME_WIDTH / dpi, render.FRAME_HEIGHT / dpi),
            dpi=dpi,
        )
        self.lines = [
            [ax.plot([], [], color=c)[0] for c in ("tab:orange", "tab:blue", "black")]
            for ax in self.axes[: self.n]
        ]
        self.outputs = [
            (
                ax.plot([], [], color="grey")[0],
                ax.scatter([], [], s=4, color="green"),
                ax.scatter([], [], s=9, color="red"),
            )
            for ax in self.axes[self.n :]
        ]
        for ax in self.axes:
            ax.set_xlim(0, trace.horizon - 1)

    def __call__(self, trace: render.EpisodeTrace) -> np.ndarray:
        k = np.arange(trace.x.shape[0])
        for i, (ref, est, true) in enumerate(self.lines):
            ref.set_data(k, trace.x_hat_ref[:, i])
            est.set_data(k[: len(trace.x_hat)], trace.x_hat[:, i])
            true.set_data(k, trace.x[:, i])
        clean = trace.x @ trace.C.T
        for j, (line, good_pts, bad_pts) in enumerate(self.outputs):
            good = trace.mask[:, j] & ~trace.outliers[:, j]
            bad = trace.mask[:, j] & trace.outliers[:, j]
            line.set_data(k, clean[:, j])
            good_pts.set_offsets(np.column_stack([k[good], trace.y[good, j]]))
            bad_pts.set_offsets(np.column_stack([k[bad], trace.y[bad, j]]))
        for ax in self.axes:
            ax.relim()
            ax.autoscale_view(scalex=False)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()


def _best(fn: Any, frames: int, repeats: int) -> float:
    """Best of ``repeats`` of the mean time of ``frames`` calls, in milliseconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(frames):
            fn()
        times.append((time.perf_counter() - start) / frames * 1e3)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    limit_blas_threads()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for env_id in IDS:
        env = gym.make(env_id, render_mode="rgb_array")
        base: Any = env.unwrapped
        env.reset(seed=0)
        action = np.full(base.action_space.shape, 0.01, dtype=np.float32)
        for _ in range(base.horizon // 2):
            env.step(action)
        trace = episode_trace(base.core, 0, base._scored, base._x_hats)
        numpy_ms = _best(lambda t=trace: render.draw_frame(t), args.frames, args.repeats)
        mpl_ms = _best(lambda t=trace: _matplotlib_frame(t, plt), args.frames, args.repeats)
        reused = _ReusedFigure(trace, plt)
        reused_ms = _best(lambda t=trace, f=reused: f(t), args.frames, args.repeats)
        shapes = {_matplotlib_frame(trace, plt).shape, reused(trace).shape}
        assert shapes == {render.draw_frame(trace).shape}, shapes
        print(
            f"{env_id:28s} numpy {numpy_ms:6.2f} ms/frame | matplotlib: new figure "
            f"{mpl_ms:6.1f} ms ({mpl_ms / numpy_ms:4.0f}x), reused figure {reused_ms:6.1f} ms "
            f"({reused_ms / numpy_ms:4.0f}x)"
        )


if __name__ == "__main__":
    main()
