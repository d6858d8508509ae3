"""``render_mode="rgb_array"``: a frame of the episode so far, drawn in numpy.

A frame is an RGB image, shape ``(FRAME_HEIGHT, FRAME_WIDTH, 3)``, ``uint8``, on a
white background. Time runs left to right over the whole horizon, so the traces grow
as the episode advances; a grey bar along the top shows the share of the horizon
played. Below it, one panel per state (the first :data:`MAX_STATE_PANELS`), then one
per output (the first :data:`MAX_OUTPUT_PANELS`):

- state panels: the true state ``x[k]`` (black), the reference estimate
  ``x_hat_ref[k]`` (orange) and the agent's estimate ``x_hat[k|k]`` (blue);
- output panels: the noise-free output ``C x[k]`` of the nominal model (grey), the
  samples ``y[k]``
  (green squares; unsampled steps have none) and the outliers among them (red).

Each panel's vertical range follows the true state (or the noise-free output, the
samples that are not outliers) and the reference so far; the agent's estimate and
the outliers are clipped to the panel, so a diverging estimate runs along its edge.
The frame needs numpy only, so the light core renders (no matplotlib).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FRAME_HEIGHT",
    "FRAME_WIDTH",
    "MAX_OUTPUT_PANELS",
    "MAX_STATE_PANELS",
    "EpisodeTrace",
    "blank_frame",
    "draw_frame",
]

FloatArray = NDArray[np.float64]
Frame = NDArray[np.uint8]

FRAME_HEIGHT = 400
FRAME_WIDTH = 600
#: Panels drawn at most: the first states, then the first outputs.
MAX_STATE_PANELS = 4
MAX_OUTPUT_PANELS = 2

_MARGIN = 8
_BAR = 6
_GAP = 6

_BACKGROUND = (255, 255, 255)
_FRAME = (190, 190, 190)
_ZERO = (232, 232, 232)
_BAR_COLOR = (120, 120, 120)
_TRUE = (0, 0, 0)
_REFERENCE = (240, 130, 0)
_ESTIMATE = (30, 90, 230)
_CLEAN = (150, 150, 150)
_SAMPLE = (0, 150, 60)
_OUTLIER = (220, 0, 0)


@dataclass(frozen=True)
class EpisodeTrace:
    """What a frame shows of one episode, up to its current step.

    Attributes
    ----------
    horizon : int
        The episode length ``T`` (the width of the time axis).
    x : ndarray, shape (S, n)
        True states of the steps shown (``S >= 1``).
    x_hat_ref : ndarray, shape (S, n)
        The reference estimates of those steps.
    x_hat : ndarray, shape (K, n)
        The agent's estimates of the steps scored so far (``K <= S``).
    y : ndarray, shape (S, p)
        The measurements (0 on unsampled channels).
    mask : ndarray of bool, shape (S, p)
        Sampled channels.
    outliers : ndarray of bool, shape (S, p)
        Samples that are outliers.
    C : ndarray, shape (p, n)
        The nominal output matrix (``C x`` is the line of an output panel).
    x_scale : ndarray, shape (n,)
        The state scale: the least half-range of a state panel.
    y_scale : ndarray, shape (p,)
        The output scale: the least half-range of an output panel.
    """

    horizon: int
    x: FloatArray
    x_hat_ref: FloatArray
    x_hat: FloatArray
    y: FloatArray
    mask: NDArray[np.bool_]
    outliers: NDArray[np.bool_]
    C: FloatArray
    x_scale: FloatArray
    y_scale: FloatArray


def blank_frame() -> Frame:
    """A frame with nothing drawn (before the first reset)."""
    return np.full((FRAME_HEIGHT, FRAME_WIDTH, 3), 255, dtype=np.uint8)


def _panels(count: int) -> list[tuple[int, int]]:
    """(top, height) of ``count`` panels stacked below the progress bar."""
    top = _MARGIN + _BAR + _GAP
    height = (FRAME_HEIGHT - top - _MARGIN - _GAP * (count - 1)) // count
    return [(top + i * (height + _GAP), height) for i in range(count)]


class _Panel:
    """Maps (step, value) to pixel (column, row) inside one panel of a frame."""

    def __init__(
        self, canvas: Frame, top: int, height: int, horizon: int, lo: float, hi: float
    ) -> None:
        self.canvas, self.top, self.height = canvas, top, height
        self.left, self.width = _MARGIN, FRAME_WIDTH - 2 * _MARGIN
        self.horizon = horizon
        self.lo, self.hi = lo, hi
        sub = canvas[top : top + height, self.left : self.left + self.width]
        sub[[0, -1], :] = _FRAME
        sub[:, [0, -1]] = _FRAME
        if lo < 0.0 < hi:
            sub[int(self.rows(np.zeros(1))[0]), 1:-1] = _ZERO

    def columns(self, k: FloatArray) -> FloatArray:
        """Fractional columns (panel coordinates) of steps ``k``."""
        return 1.0 + k * (self.width - 3) / max(self.horizon - 1, 1)

    def rows(self, values: FloatArray) -> NDArray[np.int64]:
        """Rows (panel coordinates) of ``values``, clipped to the panel's inside."""
        frac = (self.hi - np.where(np.isnan(values), self.lo, values)) / (self.hi - self.lo)
        rows = np.rint(1.0 + np.clip(frac, 0.0, 1.0) * (self.height - 3))
        return rows.astype(np.int64)

    def line(self, values: FloatArray, color: tuple[int, int, int]) -> None:
        """The polyline of ``values`` (one per step from step 0), two pixels thick."""
        if len(values) == 0:
            return
        k = np.arange(len(values), dtype=np.float64)
        cols_f = self.columns(k)
        first, last = int(np.floor(cols_f[0])), int(np.ceil(cols_f[-1]))
        cols = np.arange(first, last + 1)
        at_col = np.interp(cols, cols_f, values)
        lo = np.minimum(at_col, np.concatenate([at_col[:1], at_col[:-1]]))
        hi = np.maximum(at_col, np.concatenate([at_col[:1], at_col[:-1]]))
        # Steps sharing a column (horizon wider than the panel): their extremes too.
        owner = np.clip(np.rint(cols_f).astype(np.int64) - first, 0, len(cols) - 1)
        np.minimum.at(lo, owner, values)
        np.maximum.at(hi, owner, values)
        r_top, r_bottom = self.rows(hi), self.rows(lo)
        grid = np.arange(self.height)[:, None]
        paint = (grid >= r_top[None, :] - 1) & (grid <= r_bottom[None, :])
        paint[[0, -1], :] = False
        rr, cc = np.nonzero(paint)
        self.canvas[self.top + rr, self.left + cols[cc]] = color

    def markers(
        self, k: FloatArray, values: FloatArray, color: tuple[int, int, int], half: int
    ) -> None:
        """Filled squares of half-width ``half`` at steps ``k`` and ``values``."""
        if len(k) == 0:
            return
        cols = np.rint(self.columns(k)).astype(np.int64)
        rows = self.rows(values)
        d = np.arange(-half, half + 1)
        rr = np.clip(rows[:, None, None] + d[None, :, None], 1, self.height - 2)
        cc = np.clip(cols[:, None, None] + d[None, None, :], 1, self.width - 2)
        rr, cc = np.broadcast_arrays(rr, cc)
        self.canvas[self.top + rr.ravel(), self.left + cc.ravel()] = color


def _range(values: FloatArray, scale: float) -> tuple[float, float]:
    """A vertical range holding the finite ``values``, at least ``+-scale/2`` wide."""
    finite = values[np.isfinite(values)]
    mid = 0.5 * (float(finite.max()) + float(finite.min())) if finite.size else 0.0
    half = 0.5 * (float(finite.max()) - float(finite.min())) if finite.size else 0.0
    half = max(1.1 * half, 0.5 * scale, 1e-12)
    return mid - half, mid + half


def draw_frame(trace: EpisodeTrace) -> Frame:
    """The frame of ``trace`` (see the module docstring), shape (H, W, 3), uint8."""
    canvas = blank_frame()
    S, n = trace.x.shape
    p = trace.C.shape[0]
    n_states, n_outputs = min(n, MAX_STATE_PANELS), min(p, MAX_OUTPUT_PANELS)
    played = trace.x_hat.shape[0]
    width = FRAME_WIDTH - 2 * _MARGIN
    canvas[_MARGIN : _MARGIN + _BAR, _MARGIN : _MARGIN + width] = _ZERO
    done = round(width * min(played, trace.horizon) / max(trace.horizon, 1))
    canvas[_MARGIN : _MARGIN + _BAR, _MARGIN : _MARGIN + done] = _BAR_COLOR
    layout = _panels(n_states + n_outputs)
    for i in range(n_states):
        top, height = layout[i]
        lo, hi = _range(
            np.concatenate([trace.x[:, i], trace.x_hat_ref[:, i]]), float(trace.x_scale[i])
        )
        panel = _Panel(canvas, top, height, trace.horizon, lo, hi)
        panel.line(trace.x_hat_ref[:, i], _REFERENCE)
        panel.line(trace.x_hat[:, i], _ESTIMATE)
        panel.line(trace.x[:, i], _TRUE)
    clean = trace.x @ trace.C.T
    steps = np.arange(S, dtype=np.float64)
    for j in range(n_outputs):
        top, height = layout[n_states + j]
        sampled, outlier = trace.mask[:, j], trace.mask[:, j] & trace.outliers[:, j]
        good = sampled & ~outlier
        lo, hi = _range(np.concatenate([clean[:, j], trace.y[good, j]]), float(trace.y_scale[j]))
        panel = _Panel(canvas, top, height, trace.horizon, lo, hi)
        panel.line(clean[:, j], _CLEAN)
        panel.markers(steps[good], trace.y[good, j], _SAMPLE, 1)
        panel.markers(steps[outlier], trace.y[outlier, j], _OUTLIER, 2)
    return canvas
