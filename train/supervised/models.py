"""The two learned estimators as torch modules: KalmanNet (architecture 2) and a GRU filter.

Both map a batch of episodes to ``x_hat[k|k]`` with the runner protocol's timing
(:mod:`baselines.protocol`): step ``k`` sees ``y[k]``, ``mask[k]`` and ``u[k]``, returns
``x_hat[k|k]``, and ``u[k]`` only enters the prediction of step ``k + 1``. Each module has a
recurrent state, so the same code runs a whole sequence (:meth:`forward` with ``state=None``), a
truncated-BPTT chunk (``state`` carried over, detached) or a single step of many episodes
(sequences of length 1): ``forward(y, u, mask, state) -> (x_hat, state)``.

Physical units in and out; inside, signals are divided by the env's scales
(:class:`obsgym.envs._problem.Scales`), so the networks see O(1) numbers on every id.

:class:`KalmanNet` (Revach et al., IEEE TSP 2022, architecture 2) keeps the Kalman filter's
predict and update with the model ``(A, B, C, x0)``::

    x_prior[k] = A x_post[k-1] + B u[k-1]        (x_prior[0] = x0)
    x_post[k]  = x_prior[k] + K[k] (mask[k] * (y[k] - C x_prior[k]))

and computes ``K[k]`` with three GRUs (tracking what the paper calls Q, Sigma and S) and fully
connected layers fed the four difference features

    F1 = y[k] - y[k-1]                 (observation difference)
    F2 = y[k] - C x_prior[k]           (innovation)
    F3 = x_post[k-1] - x_post[k-2]     (forward evolution difference)
    F4 = x_post[k-1] - x_prior[k-1]    (forward update difference)

wired as in the paper (F4 -> FC5 -> GRU_Q; [GRU_Q, FC6(F3)] -> GRU_Sigma; [FC1(Sigma), FC7([F1,
F2])] -> GRU_S; [Sigma, S] -> FC2 -> K; the backward flow FC3, FC4 replaces Sigma's hidden
state); the hidden states start at zero (the paper starts them at its priors of Q, Sigma and S).
Two changes, both for obsgym's ids:

- **masks**: an unsampled channel gets no update (its innovation is zeroed, so its gain column
  does nothing), its F1 and F2 entries are zero, and ``y[k-1]`` in F1 is the channel's last
  *sampled* value; so nothing the network sees depends on the values of unsampled channels;
- **feature scaling**: the paper L2-normalises each feature vector, which discards its size;
  here F1, F2 are divided by the output scale and F3, F4 by the state scale, so the size of an
  innovation (an outlier) reaches the gain. The gain is output in normalised units: ``K =
  (x_scale / y_scale^T) * G``. With ``squash=True`` the scaled features go through ``asinh``
  (linear near 0, logarithmic beyond): an outlier hundreds of scales away then neither saturates
  the GRUs nor dominates their inputs, and its size still shows.

:class:`GRUFilter` is model-free: a GRU over ``[mask * y / y_scale, mask, u / u_scale]``
(``asinh`` of the scaled measurement with ``squash=True``) and a linear read-out ``x_hat = x0 +
x_scale * W h``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor, nn

__all__ = ["GRUFilter", "KalmanNet", "PlantModel", "build_model"]


@dataclass(frozen=True)
class PlantModel:
    """The model and scales a learned estimator is built for (from an env's problem).

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    C : ndarray, shape (p, n)
    x0 : ndarray, shape (n,)
        Prior mean of the initial state (the estimate before any sample).
    x_scale : ndarray, shape (n,)
    y_scale : ndarray, shape (p,)
    u_scale : ndarray, shape (m,)
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    x0: NDArray[np.float64]
    x_scale: NDArray[np.float64]
    y_scale: NDArray[np.float64]
    u_scale: NDArray[np.float64]

    @classmethod
    def from_problem(cls, problem: Any) -> PlantModel:
        """From an :class:`~obsgym.envs._problem.EstimationProblem` (its nominal plant)."""
        plant, scales = problem.plant, problem.scales
        values = (plant.A, plant.B, plant.C, plant.x0_mean, scales.x, scales.y, scales.u)
        return cls(*(np.asarray(v, dtype=np.float64) for v in values))


class _Base(nn.Module):
    """Buffers of the model and scales (saved in the state dict, so weights carry them)."""

    _BUFFERS = ("A", "B", "C", "x0", "x_scale", "y_scale", "u_scale")
    A: Tensor
    B: Tensor
    C: Tensor
    x0: Tensor
    x_scale: Tensor
    y_scale: Tensor
    u_scale: Tensor
    gain_unit: Tensor

    def __init__(self, model: PlantModel) -> None:
        super().__init__()
        self.plant_model = model
        self.n, self.m, self.p = model.A.shape[0], model.B.shape[1], model.C.shape[0]

    def _finish(self, dtype: torch.dtype) -> None:
        """Cast the layers to ``dtype``, then add the buffers (from float64, rounded once)."""
        self.to(dtype)
        model = self.plant_model
        values = {name: getattr(model, name) for name in self._BUFFERS}
        values["gain_unit"] = np.outer(model.x_scale, 1.0 / model.y_scale)
        for name, value in values.items():
            self.register_buffer(name, torch.tensor(np.array(value), dtype=dtype))

    def initial_state(self, batch: int) -> tuple[Tensor, ...]:
        raise NotImplementedError

    def forward(
        self, y: Tensor, u: Tensor, mask: Tensor, state: tuple[Tensor, ...] | None = None
    ) -> tuple[Tensor, tuple[Tensor, ...]]:
        raise NotImplementedError


def _mlp(d_in: int, d_out: int, hidden: int | None = None, relu_out: bool = True) -> nn.Module:
    if hidden is None:
        layers: list[nn.Module] = [nn.Linear(d_in, d_out)]
    else:
        layers = [nn.Linear(d_in, hidden), nn.ReLU(), nn.Linear(hidden, d_out)]
    if relu_out:
        layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class KalmanNet(_Base):
    """KalmanNet, architecture 2, with masks (see the module docstring).

    Parameters
    ----------
    model : PlantModel
    in_mult : int
        Width of the input layers FC5, FC6, FC7 per feature entry (paper: 5).
    out_mult : int
        Width of FC2's hidden layer per input (paper: 40).
    hidden_mult : int
        GRU widths: ``hidden_mult * n^2`` (Q, Sigma) and ``hidden_mult * p^2`` (S) (paper: 1).
    squash : bool
        ``asinh`` of the scaled features (for ids with outliers).
    dtype : torch.dtype
        Of the parameters and buffers.
    """

    def __init__(
        self,
        model: PlantModel,
        in_mult: int = 5,
        out_mult: int = 40,
        hidden_mult: int = 1,
        squash: bool = False,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__(model)
        self.squash = squash
        n, p = self.n, self.p
        self.d_Q = self.d_Sigma = hidden_mult * n * n
        self.d_S = hidden_mult * p * p
        self.FC5 = _mlp(n, n * in_mult)  # F4
        self.GRU_Q = nn.GRUCell(n * in_mult, self.d_Q)
        self.FC6 = _mlp(n, n * in_mult)  # F3
        self.GRU_Sigma = nn.GRUCell(self.d_Q + n * in_mult, self.d_Sigma)
        self.FC1 = _mlp(self.d_Sigma, p * p)
        self.FC7 = _mlp(2 * p, 2 * p * in_mult)  # [F1, F2]
        self.GRU_S = nn.GRUCell(p * p + 2 * p * in_mult, self.d_S)
        d2 = self.d_S + self.d_Sigma
        self.FC2 = _mlp(d2, n * p, hidden=d2 * out_mult, relu_out=False)
        self.FC3 = _mlp(self.d_S + n * p, n * n)
        self.FC4 = _mlp(self.d_Sigma + n * n, self.d_Sigma)
        self._finish(dtype)

    def initial_state(self, batch: int) -> tuple[Tensor, ...]:
        """``(x_prior, x_post[k-1], x_post[k-2], x_prior[k-1], y_last, h_Q, h_Sigma, h_S)``."""
        x0 = self.x0.expand(batch, self.n)
        y0 = x0 @ self.C.T
        z = self.x0.new_zeros
        return (x0, x0, x0, x0, y0, z(batch, self.d_Q), z(batch, self.d_Sigma), z(batch, self.d_S))

    def gain(
        self, F1: Tensor, F2: Tensor, F3: Tensor, F4: Tensor, h: tuple[Tensor, Tensor, Tensor]
    ) -> tuple[Tensor, tuple[Tensor, Tensor, Tensor]]:
        """Normalised gain ``G`` (B, n, p) and the new hidden states from the features."""
        h_Q, h_Sigma, h_S = h
        h_Q = self.GRU_Q(self.FC5(F4), h_Q)
        h_Sigma = self.GRU_Sigma(torch.cat([h_Q, self.FC6(F3)], dim=-1), h_Sigma)
        in_S = torch.cat([self.FC1(h_Sigma), self.FC7(torch.cat([F1, F2], dim=-1))], dim=-1)
        h_S = self.GRU_S(in_S, h_S)
        G = self.FC2(torch.cat([h_Sigma, h_S], dim=-1))
        back = self.FC3(torch.cat([h_S, G], dim=-1))
        h_Sigma = self.FC4(torch.cat([h_Sigma, back], dim=-1))
        return G.reshape(-1, self.n, self.p), (h_Q, h_Sigma, h_S)

    def update(
        self,
        x_prior: Tensor,
        y: Tensor,
        sampled: Tensor,
        memory: tuple[Tensor, ...],
        gain: Tensor | None = None,
        applied: Callable[[Tensor], Tensor] | None = None,
    ) -> tuple[Tensor, Tensor, tuple[Tensor, ...]]:
        """One update ``x_post = x_prior + K (mask * (y - C x_prior))`` of a batch of rows.

        Parameters
        ----------
        x_prior : Tensor, shape (B, n)
            The prior of this step (from this module's own predict, or an observer's: a Gain
            env's nominal observer).
        y : Tensor, shape (B, p)
            Measurements (values of unsampled channels are never used).
        sampled : Tensor of bool, shape (B, p)
        memory : tuple of Tensor
            ``(x_post[k-1], x_post[k-2], x_prior[k-1], y_last, h_Q, h_Sigma, h_S)``:
            :meth:`initial_state` without its first entry.
        gain : Tensor, shape (B, n, p), optional
            Physical gain replacing the learned one.
        applied : callable, optional
            ``K -> K_applied``: the gain an observer actually applies for the gain this module
            asks for (a Gain env clips its action box); the update and the memory use
            ``K_applied``.

        Returns
        -------
        x_post : Tensor, shape (B, n)
        K : Tensor, shape (B, n, p)
            The gain asked for (physical units, before ``applied``).
        memory : tuple of Tensor
            Of the next step.
        """
        post1, post2, prior1, y_last, h_Q, h_Sigma, h_S = memory
        yk = torch.where(sampled, y, 0.0)
        innov = torch.where(sampled, yk - x_prior @ self.C.T, 0.0)
        if gain is None:
            ys, xs = self.y_scale, self.x_scale
            F1 = torch.where(sampled, yk - y_last, 0.0) / ys
            F2 = innov / ys
            F3 = (post1 - post2) / xs
            F4 = (post1 - prior1) / xs
            if self.squash:
                F1, F2, F3, F4 = (torch.asinh(F) for F in (F1, F2, F3, F4))
            G, (h_Q, h_Sigma, h_S) = self.gain(F1, F2, F3, F4, (h_Q, h_Sigma, h_S))
            K = G * self.gain_unit
        else:
            K = gain
        K_used = K if applied is None else applied(K)
        x_post = x_prior + (K_used @ innov[..., None])[..., 0]
        y_last = torch.where(sampled, yk, y_last)
        return x_post, K, (x_post, post1, x_prior, y_last, h_Q, h_Sigma, h_S)

    def forward(
        self,
        y: Tensor,
        u: Tensor,
        mask: Tensor,
        state: tuple[Tensor, ...] | None = None,
        gains: Tensor | None = None,
    ) -> tuple[Tensor, tuple[Tensor, ...]]:
        """``x_hat[k|k]`` (B, T, n) of a batch (B, T, .) and the state after it.

        ``gains`` (B, T, n, p), physical units, replaces the learned gain (``gains = K_ref``
        makes this the Kalman filter).
        """
        B, T, _ = y.shape
        if state is None:
            state = self.initial_state(B)
        x_prior, memory = state[0], state[1:]
        out = []
        for k in range(T):
            gain = None if gains is None else gains[:, k]
            x_post, _, memory = self.update(x_prior, y[:, k], mask[:, k] > 0, memory, gain)
            out.append(x_post)
            x_prior = x_post @ self.A.T + u[:, k] @ self.B.T
        return torch.stack(out, dim=1), (x_prior, *memory)


class GRUFilter(_Base):
    """A model-free recurrent filter: GRU over ``[mask * y, mask, u]`` (normalised) -> x_hat.

    Parameters
    ----------
    model : PlantModel
        Only its dimensions, scales and ``x0`` are used (no ``A, B, C``).
    hidden_size : int
    num_layers : int
    squash : bool
        ``asinh`` of the scaled measurement (for ids with outliers).
    dtype : torch.dtype
    """

    def __init__(
        self,
        model: PlantModel,
        hidden_size: int = 64,
        num_layers: int = 1,
        squash: bool = False,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__(model)
        self.squash = squash
        self.hidden_size, self.num_layers = hidden_size, num_layers
        self.gru = nn.GRU(2 * self.p + self.m, hidden_size, num_layers, batch_first=True)
        self.head = nn.Linear(hidden_size, self.n)
        self._finish(dtype)

    def initial_state(self, batch: int) -> tuple[Tensor, ...]:
        """``(h,)`` with ``h`` of shape (num_layers, B, hidden_size), zeros."""
        return (self.x0.new_zeros(self.num_layers, batch, self.hidden_size),)

    def forward(
        self, y: Tensor, u: Tensor, mask: Tensor, state: tuple[Tensor, ...] | None = None
    ) -> tuple[Tensor, tuple[Tensor, ...]]:
        """``x_hat[k|k]`` (B, T, n) of a batch (B, T, .) and the state after it."""
        if state is None:
            state = self.initial_state(y.shape[0])
        sampled = mask > 0
        y_in = torch.where(sampled, y, 0.0) / self.y_scale
        if self.squash:
            y_in = torch.asinh(y_in)
        inp = torch.cat([y_in, sampled.to(y.dtype), u / self.u_scale], dim=-1)
        h_seq, h = self.gru(inp, state[0])
        return self.x0 + self.x_scale * self.head(h_seq), (h,)


def build_model(algo: str, model: PlantModel, hyperparams: dict[str, Any]) -> _Base:
    """The module of ``algo`` (``"kalmannet"`` or ``"gru"``) with its architecture keys."""
    hp, squash = hyperparams, bool(hyperparams.get("squash", False))
    if algo == "kalmannet":
        sizes = int(hp["in_mult"]), int(hp["out_mult"]), int(hp["hidden_mult"])
        return KalmanNet(model, *sizes, squash=squash)
    if algo == "gru":
        return GRUFilter(model, int(hp["hidden_size"]), int(hp["num_layers"]), squash=squash)
    raise ValueError(f"algo must be 'kalmannet' or 'gru'; got {algo!r}")
