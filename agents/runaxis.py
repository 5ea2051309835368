"""The run axis of a cohort: R runs as the leading axis of every tensor, each with streams of its own.

A cohort trains R runs of one method as one computation (agents/learner.py). What makes each
run its own is held here once, in a :class:`RunAxis` that the learner, its optimisers
(agents/optim.py) and the rollout collector (agents/rollout.py) are given once:

- run r's initial weights, drawn as a run seeded ``seeds[r]`` alone draws them: under
  ``torch.manual_seed(seeds[r])``, one network after another (:meth:`RunAxis.each`);
- its generator, seeded ``derive_seed(seeds[r], 2)``, from which it draws its action noise
  and its minibatches (:meth:`RunAxis.minibatches`), exactly as a run alone draws them;
- whether it still trains (:attr:`RunAxis.active`). A run that finished or failed is stopped
  (:meth:`RunAxis.stop`) and stays so: the optimisers leave its weights untouched, and its
  method state keeps its rows (:meth:`RunAxis.where_active`).

So a run's numbers never depend on the other runs of its cohort.

A learner's method state (VBRS's beta schedule, RND's normalisers) is a :class:`RunState`:
a dataclass whose fields are (R, ...) tensors, or RunStates of them, so that one run's rows
are saved, loaded and masked the same way for every method.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, Self, TypeVar

import numpy as np
import torch

T = TypeVar("T")
S = TypeVar("S", bound="RunState")


def derive_seed(*key: int) -> int:
    """An independent 32-bit seed for a stream named by integers (numpy's SeedSequence)."""
    return int(np.random.SeedSequence(list(key)).generate_state(1)[0])


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows ``idx`` (R, m) of each run's (R, B, ...) data: (R, m, ...)."""
    return x[torch.arange(x.shape[0]).unsqueeze(1), idx]


class RunAxis:
    """R runs: their seeds, generators and which of them still train (see the module docstring)."""

    def __init__(self, seeds: Sequence[int]):
        self.seeds = list(seeds)
        self.generators = [torch.Generator().manual_seed(derive_seed(seed, 2)) for seed in self.seeds]
        self.active = torch.ones(len(self.seeds), dtype=torch.bool)
        self._weight_streams = []  # per run, the global RNG state its next network draws its weights from
        for seed in self.seeds:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                self._weight_streams.append(torch.get_rng_state())

    def __len__(self) -> int:
        return len(self.seeds)

    def each(self, build: Callable[[], T]) -> list[T]:
        """``build()`` once per run, its random draws continuing run r's stream of initial weights:
        calls in the order a single run builds its networks give each run exactly its networks.
        The global RNG is left as it was."""
        built = []
        for r, stream in enumerate(self._weight_streams):
            with torch.random.fork_rng(devices=[]):
                torch.set_rng_state(stream)
                built.append(build())
                self._weight_streams[r] = torch.get_rng_state()
        return built

    def minibatches(self, size: int, minibatch: int, epochs: int) -> Iterator[torch.Tensor]:
        """Index tensors (R, m): per run, ``epochs`` random permutations of ``range(size)`` cut into
        minibatches, run r's drawn from its own generator alone."""
        for _ in range(epochs):
            permutations = torch.stack([torch.randperm(size, generator=g) for g in self.generators])
            yield from permutations.split(minibatch, dim=1)  # type: ignore[no-untyped-call]  # unannotated in torch

    def stop(self, r: int) -> None:
        """Run r trains no more in this cohort (it finished, or failed)."""
        self.active[r] = False

    def where_active(self, new: S, old: S) -> S:
        """``new``'s rows for the runs that train, ``old``'s for those stopped."""
        return new.where(self.active, old)

    def run_state(self, r: int) -> torch.Tensor:
        """Run r's generator, where it stands (its state tensor)."""
        return self.generators[r].get_state()

    def load_run_state(self, r: int, generator: torch.Tensor) -> None:
        self.generators[r].set_state(generator)


@dataclass
class RunState:
    """Base of a method's state: every field is an (R, ...) tensor or a RunState."""

    def run_rows(self, r: int) -> dict[str, Any]:
        """Run r's rows of every field (copies), by field name."""
        rows = {}
        for f in fields(self):
            value = getattr(self, f.name)
            rows[f.name] = value.run_rows(r) if isinstance(value, RunState) else value[r].clone()
        return rows

    def load_run_rows(self, r: int, rows: dict[str, Any]) -> None:
        """Set run r's rows from :meth:`run_rows`'s output."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, RunState):
                value.load_run_rows(r, rows[f.name])
            else:
                value[r] = torch.as_tensor(rows[f.name], dtype=value.dtype)

    def where(self, mask: torch.Tensor, other: Self) -> Self:
        """This state's rows where ``mask`` (R,) is true, ``other``'s elsewhere."""
        merged: dict[str, Any] = {}
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if isinstance(mine, RunState):
                merged[f.name] = mine.where(mask, theirs)
            else:
                merged[f.name] = torch.where(mask.view(-1, *[1] * (mine.dim() - 1)), mine, theirs)
        return replace(self, **merged)
