"""What every ego learner has: an actor, the critic that feeds it, their optimisers, for a cohort.

A learner trains a cohort of R runs of one method as one computation: every network is a
stack of R networks (agents/stacked.py), every tensor has a leading run axis, and each run
has its own generator (minibatches, action noise), its own gradient clip and its own method
state. Run r's numbers never depend on the other runs: a run trains the same alone (R = 1,
as ``train-ego`` runs it) as in any cohort.

All methods share one actor update (docs/model.md §2.6, swappable, §2.5) and differ only in
the reward that the actor's critic is fitted to (docs/model.md §2). :meth:`Learner.policy_step`
is that shared end of every method's update, applied to the method's reward:

1. V(s_t), V(s_{t+1}) from the critic *before* its update (detached);
2. advantages by GAE over delta_t = reward_t + gamma (1 - d_t) V(s_{t+1}) - V(s_t),
   truncated at each trajectory's end (agents/gae.py);
3. the critic's masked-TD fit to the same reward (agents/critic.py);
4. the actor update on those advantages (agents/actor.py).

Every method is constructed the same way, ``Method(hp, cfg, seeds, generators, duel_config)``
(its own table of configs/ego.toml as ``cfg``, None for a method without one), so that the
registry in agents/methods.py builds any of them. Run r's networks are initialised exactly as
a run seeded ``seeds[r]`` always was: under ``torch.manual_seed(seeds[r])``, in the order
:meth:`networks` lists them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from agents.actor import ACTOR_UPDATES
from agents.config import TrainConfig
from agents.critic import td_update, values
from agents.gae import explained_variance, gae
from agents.networks import Actor, Critic
from agents.rollout import Rollout
from agents.stacked import StackedActor, StackedCritic, StackedMLP, adam, seeded
from duel2d import ACT_DIM, OBS_DIM
from duel2d.physics import DuelConfig
from tomlconfig import TomlConfig

Stats = dict[str, torch.Tensor]  # statistic -> its value per run, (R,)


def stack(modules: Sequence[nn.Module], precision: str) -> nn.Module:
    """R single-run networks (one of each run) as one stacked network."""
    if isinstance(modules[0], Actor):
        return StackedActor.from_actors(modules, precision)
    if isinstance(modules[0], Critic):
        return StackedCritic.from_critics(modules, precision)
    return StackedMLP.from_modules(modules, precision)


def module_run_state(module: nn.Module, r: int) -> dict[str, torch.Tensor]:
    """Run r's weights in its single-run network's layout (Actor, Critic or mlp state_dict)."""
    return module.export(r).state_dict()


def load_module_run(module: nn.Module, r: int, state: dict[str, torch.Tensor]) -> None:
    if isinstance(module, StackedMLP):
        module.load_run(r, state)
    else:  # Actor and Critic keep their mlp under "net."
        module.net.load_run(r, {k.removeprefix("net."): v for k, v in state.items()})


def optimizer_run_state(optimizer: torch.optim.Optimizer, r: int) -> dict[str, Any]:
    """Run r's Adam state: the step count and its rows of both moments."""
    params = [p for group in optimizer.param_groups for p in group["params"]]
    states = [optimizer.state.get(p, {}) for p in params]
    if not states[0]:
        return {"step": 0.0}
    return {"step": float(states[0]["step"]), "exp_avg": [s["exp_avg"][r].clone() for s in states],
            "exp_avg_sq": [s["exp_avg_sq"][r].clone() for s in states]}


@torch.no_grad()
def load_optimizer_run(optimizer: torch.optim.Optimizer, r: int, state: dict[str, Any]) -> None:
    """Set run r's Adam state. Adam's step count is one per stacked tensor, so the runs of a
    cohort must be at the same step (the trainer groups runs by iteration to make sure)."""
    if not state["step"]:
        return
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for p, m, v in zip(params, state["exp_avg"], state["exp_avg_sq"]):
        s = optimizer.state[p]
        if not s:
            s.update(step=torch.tensor(state["step"]), exp_avg=torch.zeros_like(p), exp_avg_sq=torch.zeros_like(p))
        elif float(s["step"]) != state["step"]:
            raise ValueError(f"runs at optimiser steps {float(s['step']):g} and {state['step']:g} cannot share a cohort")
        s["exp_avg"][r], s["exp_avg_sq"][r] = m, v


class Learner:
    """Base of every method; a method implements :meth:`update` on top of :meth:`policy_step`."""

    def __init__(self, hp: TrainConfig, cfg: TomlConfig | None, seeds: Sequence[int],
                 generators: Sequence[torch.Generator], duel_config: DuelConfig):
        self.hp, self.cfg, self.generators, self.runs = hp, cfg, list(generators), len(seeds)
        self.active = torch.ones(self.runs, dtype=torch.bool)  # runs still training (not finished, not failed)
        per_run = seeded(seeds, self.networks)
        for name in per_run[0]:
            setattr(self, name, stack([nets[name] for nets in per_run], hp.precision))
        self.actor_opt = adam(self.actor, hp.actor_lr)
        self.critic_opt = adam(self.critic, hp.critic_lr)
        self.actor_update = ACTOR_UPDATES[hp.actor]
        self.last: dict[str, torch.Tensor] = {}  # tensors of the last update, for tests and diagnostics

    def networks(self) -> dict[str, nn.Module]:
        """One run's networks, in the order they draw their initial weights; methods add theirs."""
        hp = self.hp
        return {"actor": Actor(OBS_DIM, ACT_DIM, hp.hidden_units, hp.hidden_layers, hp.log_std_min, hp.log_std_max),
                "critic": Critic(OBS_DIM, hp.hidden_units, hp.hidden_layers)}

    def update(self, batch: Rollout) -> Stats:
        raise NotImplementedError

    def policy_step(self, batch: Rollout, reward: torch.Tensor,
                    critic_values: tuple[torch.Tensor, torch.Tensor] | None = None) -> Stats:
        """Steps 1-4 above for ``reward`` [R, T, N]; ``critic_values`` are (V(s), V(s')) if already known."""
        hp, flat = self.hp, batch.flat
        v, v_next = critic_values if critic_values is not None else values(self.critic, batch)
        advantages = gae(reward, v, v_next, batch.terminated, batch.dones, hp.gamma, hp.gae_lambda)
        stats = {"critic_ev": explained_variance(v, advantages + v)}
        stats["critic_loss"] = td_update(self.critic, self.critic_opt, flat(batch.obs), flat(reward),
                                         flat(batch.next_obs), flat(batch.terminated), hp, self.generators,
                                         self.active)
        stats.update(self.actor_update(self.actor, self.actor_opt, flat(batch.obs), flat(batch.actions),
                                       flat(batch.logprobs), flat(advantages), hp, self.generators, self.active))
        self.last = {"reward": reward, "advantages": advantages, "values": v, "next_values": v_next}
        stats["reward_mean"] = reward.flatten(1).mean(dim=1)
        return stats

    # --- one run's state: checkpoints and warm starts --------------------------------------

    def components(self) -> dict[str, Any]:
        """Networks and optimisers by name; subclasses add theirs."""
        return {"actor": self.actor, "critic": self.critic, "actor_opt": self.actor_opt,
                "critic_opt": self.critic_opt}

    def extra_run_state(self, r: int) -> dict[str, Any]:
        """Run r's method state beyond networks and optimisers (VBRS's beta schedule, RND's normalisers)."""
        return {}

    def load_extra_run_state(self, r: int, state: dict[str, Any]) -> None:
        pass

    def run_state(self, r: int) -> dict[str, Any]:
        """Run r's whole learner state, in single-run layouts (what its checkpoint holds)."""
        components = {name: optimizer_run_state(c, r) if isinstance(c, torch.optim.Optimizer)
                      else module_run_state(c, r) for name, c in self.components().items()}
        return {"components": components, "extra": self.extra_run_state(r)}

    def load_run_state(self, r: int, state: dict[str, Any]) -> None:
        for name, component in self.components().items():
            if isinstance(component, torch.optim.Optimizer):
                load_optimizer_run(component, r, state["components"][name])
            else:
                load_module_run(component, r, state["components"][name])
        self.load_extra_run_state(r, state["extra"])
