"""torch ``Dataset`` / ``DataLoader`` over :class:`obsgym.datasets.EpisodeData`.

An item is one whole episode as a dict of tensors: ``y`` (T, p), ``u`` (T, m), ``mask`` (T, p,
bool), ``x`` (T, n), ``x_hat_ref`` (T, n), ``mse_ref`` (T,) and ``theta`` where the scenario has
one. The default collate stacks them to ``(B, T, ...)``.

Examples
--------
>>> from obsgym import datasets
>>> from train.supervised.data import EpisodeDataset, episode_loader
>>> data = datasets.episodes("LTIEstimate-v0", seed=0, n_episodes=8)
>>> batch = next(iter(episode_loader(data, batch_size=4, seed=0)))
>>> tuple(batch["y"].shape), batch["mask"].dtype
((4, 200, 1), torch.bool)
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from obsgym.datasets import EpisodeData

__all__ = ["EpisodeDataset", "episode_loader"]

FIELDS = ("y", "u", "mask", "x", "x_hat_ref", "mse_ref")


class EpisodeDataset(Dataset[dict[str, torch.Tensor]]):
    """The episodes of an :class:`~obsgym.datasets.EpisodeData` as tensors (one copy, up front).

    Parameters
    ----------
    data : EpisodeData
    dtype : torch.dtype
        Of the float fields (masks stay bool).
    device : str or torch.device
    """

    def __init__(
        self, data: EpisodeData, dtype: torch.dtype = torch.float32, device: Any = "cpu"
    ) -> None:
        self.tensors: dict[str, torch.Tensor] = {}
        for name in FIELDS:
            arr = np.ascontiguousarray(getattr(data, name))
            kind = torch.bool if arr.dtype == bool else dtype
            self.tensors[name] = torch.tensor(arr, dtype=kind, device=device)
        if data.theta is not None:
            self.tensors["theta"] = torch.tensor(np.asarray(data.theta), dtype=dtype, device=device)
        self.n_episodes = len(data)

    def __len__(self) -> int:
        return self.n_episodes

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {name: t[i] for name, t in self.tensors.items()}

    def batch(self, rows: torch.Tensor) -> dict[str, torch.Tensor]:
        """The episodes ``rows`` stacked (B, T, ...) in one gather (what the trainer uses)."""
        return {name: t[rows] for name, t in self.tensors.items()}


def episode_loader(
    data: EpisodeData | EpisodeDataset,
    batch_size: int,
    *,
    shuffle: bool = True,
    seed: int = 0,
    dtype: torch.dtype = torch.float32,
) -> DataLoader[dict[str, torch.Tensor]]:
    """A ``DataLoader`` of whole episodes; ``seed`` fixes the shuffling order."""
    dataset = data if isinstance(data, EpisodeDataset) else EpisodeDataset(data, dtype)
    gen = torch.Generator()
    gen.manual_seed(seed)
    return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, generator=gen)
