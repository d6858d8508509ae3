"""A GRU filter trained by backpropagation on the dataset API, then scored.

    python examples/supervised_gru.py [--epochs N] [--episodes N]

Training data: :func:`obsgym.datasets.episodes` (true states as labels; the loss is the
env's own reward, the squared error over ``mse_ref``). Seeds are disjoint from the
report's (10000 and up), on which :func:`train.evaluation.score.score` scores it.
``obsgym train --algo gru`` is the full version (validation, early stopping, a run folder).
"""

from __future__ import annotations

import argparse

import torch

from obsgym import datasets
from train.evaluation.score import score

ENV = "obsgym/MultirateEstimate-v0"


class GRUFilter(torch.nn.Module):
    """``x_hat[k|k]`` from ``[y, mask, u]`` (batch, time, features), in physical units."""

    def __init__(self, p: int, m: int, n: int, scale: torch.Tensor, hidden: int = 32) -> None:
        super().__init__()
        self.gru = torch.nn.GRU(2 * p + m, hidden, batch_first=True)
        self.head = torch.nn.Linear(hidden, n)
        self.register_buffer("scale", scale)

    def forward(self, y: torch.Tensor, u: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h, _ = self.gru(torch.cat([y / 10.0, mask, u], dim=-1))
        return self.head(h) * self.scale


def main(argv: list[str] | None = None) -> object:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--episodes", type=int, default=1000, help="scored episodes")
    args = parser.parse_args(argv)
    torch.manual_seed(0)
    train = datasets.episodes(ENV, seed=1_000_000, n_episodes=256)
    y, u, mask, x, ref = (
        torch.as_tensor(a, dtype=torch.float32)
        for a in (train.y, train.u, train.mask, train.x, train.mse_ref)
    )
    model = GRUFilter(train.y.shape[-1], train.u.shape[-1], train.x.shape[-1], x.std(dim=(0, 1)))
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    for epoch in range(args.epochs):
        loss = (((model(y, u, mask) - x) ** 2).sum(-1) / ref).mean()  # minus the env's reward
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if epoch % 50 == 0 or epoch == args.epochs - 1:
            print(f"epoch {epoch}: loss {loss.item():.3f} (the Kalman filter: about 1)")
    table = score(model, ENV, n_episodes=args.episodes, name="gru")
    print(table)
    return table


if __name__ == "__main__":
    main()
