"""Minibatches for a cohort of runs (docs/model.md §2.6), each from its own generator.

Every tensor an update reads is stacked on a leading run axis, (R, B, ...). Run r's
minibatch indices come from ``generators[r]`` alone, drawn exactly as one run draws them,
so a run minibatches the same way whatever cohort it trains in. The optimisers and the
per-run gradient clipping are in agents/stacked.py.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import torch


def minibatches(size: int, minibatch: int, epochs: int, generators: Sequence[torch.Generator]
                ) -> Iterator[torch.Tensor]:
    """Index tensors (R, m): per run, ``epochs`` random permutations of ``range(size)`` cut into minibatches."""
    for _ in range(epochs):
        permutations = torch.stack([torch.randperm(size, generator=g) for g in generators])
        yield from permutations.split(minibatch, dim=1)


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows ``idx`` (R, m) of each run's (R, B, ...) data: (R, m, ...)."""
    return x[torch.arange(x.shape[0]).unsqueeze(1), idx]
