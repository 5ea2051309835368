"""Minibatching and one clipped optimiser step, shared by every update (docs/model.md §2.6)."""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch import nn


def minibatches(size: int, minibatch: int, epochs: int, generator: torch.Generator) -> Iterator[torch.Tensor]:
    """Index tensors: ``epochs`` random permutations of ``range(size)``, each cut into minibatches."""
    for _ in range(epochs):
        yield from torch.randperm(size, generator=generator).split(minibatch)


def adam(module: nn.Module, lr: float) -> torch.optim.Adam:
    """Adam as every network here uses it: eps 1e-5 (as CleanRL's PPO), the fused CPU kernel (4x faster)."""
    return torch.optim.Adam(module.parameters(), lr=lr, eps=1e-5, fused=True)


def clipped_step(optimizer: torch.optim.Optimizer, module: nn.Module, loss: torch.Tensor,
                 max_grad_norm: float) -> None:
    """Backpropagate ``loss``, clip the module's gradient norm, step."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    nn.utils.clip_grad_norm_(module.parameters(), max_grad_norm)
    optimizer.step()
