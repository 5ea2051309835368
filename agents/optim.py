"""The optimiser of a stacked network (agents/stacked.py): Adam, a gradient clip per run, the run axis's mask.

A :class:`StackedAdam` is R Adams in one: torch's fused Adam (eps 1e-5) over the stacked
parameters, which is R independent Adams because Adam is elementwise. :meth:`StackedAdam.step`
takes one minibatch's per-run losses (R,) and does for each run what a single run's
``zero_grad(); loss.backward(); clip_grad_norm_(...); step()`` does:

- it backpropagates their sum, so that run r's gradient is its own loss's;
- it clips run r's gradient norm over all of run r's parameters (:func:`clip_grad_norm_`,
  torch's ``nn.utils.clip_grad_norm_`` per run, never across runs);
- it steps the runs that its run axis holds active (agents/runaxis.py) and leaves the others'
  weights and Adam moments bitwise unchanged. Adam's step count is one per tensor, so it
  advances for every run: meant for dropping a run, not for pausing one that resumes later.

Run r's Adam state is saved and loaded in a single run's layout (:meth:`StackedAdam.run_state`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from agents.runaxis import RunAxis


@torch.no_grad()
def clip_grad_norm_(parameters: Sequence[torch.Tensor], max_norm: float) -> torch.Tensor:
    """``nn.utils.clip_grad_norm_`` per run: run r's gradients (row r of every stacked tensor) are
    scaled by min(1, max_norm / (||g_r|| + 1e-6)), ||g_r|| over all of run r's parameters.
    Returns the per-run norms before clipping, (R,)."""
    grads = [p.grad for p in parameters if p.grad is not None]
    runs = grads[0].shape[0]
    # Sum the squares parameter by parameter (elementwise over runs): a reduction across a stacked
    # (parameters, runs) tensor would add in an order that depends on R.
    total_sq = torch.zeros(runs)
    for g in grads:
        total_sq = total_sq + torch.linalg.vector_norm(g.reshape(runs, -1), dim=1).square()
    total = total_sq.sqrt()
    coef = (max_norm / (total + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(coef.view(runs, *[1] * (g.dim() - 1)))
    return total


class StackedAdam:
    """Adam with a per-run gradient clip over ``module``'s stacked parameters, stepping ``axis``'s active runs."""

    def __init__(self, module: nn.Module, lr: float, max_grad_norm: float, axis: RunAxis):
        self.params = list(module.parameters())
        self.adam = torch.optim.Adam(self.params, lr=lr, eps=1e-5, fused=True)
        self.max_grad_norm, self.axis = max_grad_norm, axis

    def step(self, loss: torch.Tensor) -> torch.Tensor:
        """One clipped Adam step per run on the per-run losses (R,); the gradient norms before clipping (R,)."""
        self.adam.zero_grad(set_to_none=True)
        loss.sum().backward()  # type: ignore[no-untyped-call]  # torch's Tensor.backward is unannotated
        norms = clip_grad_norm_(self.params, self.max_grad_norm)
        self._step_active()
        return norms

    @torch.no_grad()
    def _step_active(self) -> None:
        active = self.axis.active
        if bool(active.all()):
            self.adam.step()
            return
        frozen = (~active).nonzero().squeeze(1)
        saved = []
        for p in self.params:
            state = self.adam.state.get(p, {})
            moments = {k: v[frozen].clone() for k, v in state.items() if torch.is_tensor(v) and v.shape == p.shape}
            saved.append((p, p[frozen].clone(), moments))
        self.adam.step()
        for p, value, moments in saved:
            p[frozen] = value
            state = self.adam.state[p]
            for k in ("exp_avg", "exp_avg_sq"):
                state[k][frozen] = moments[k] if k in moments else 0.0

    def run_state(self, r: int) -> dict[str, Any]:
        """Run r's Adam state: the step count and its rows of both moments."""
        states = [self.adam.state.get(p, {}) for p in self.params]
        if not states[0]:
            return {"step": 0.0}
        return {"step": float(states[0]["step"]), "exp_avg": [s["exp_avg"][r].clone() for s in states],
                "exp_avg_sq": [s["exp_avg_sq"][r].clone() for s in states]}

    @torch.no_grad()
    def load_run_state(self, r: int, state: dict[str, Any]) -> None:
        """Set run r's Adam state. Adam's step count is one per stacked tensor, so the runs of a
        cohort must be at the same step (the trainer groups runs by iteration to make sure)."""
        if not state["step"]:
            return
        for p, m, v in zip(self.params, state["exp_avg"], state["exp_avg_sq"]):
            s = self.adam.state[p]
            if not s:
                s.update(step=torch.tensor(state["step"]), exp_avg=torch.zeros_like(p), exp_avg_sq=torch.zeros_like(p))
            elif float(s["step"]) != state["step"]:
                raise ValueError(f"runs at optimiser steps {float(s['step']):g} and {state['step']:g} cannot share "
                                 f"a cohort")
            s["exp_avg"][r], s["exp_avg_sq"][r] = m, v
