"""What every ego learner has: an actor, the critic that feeds it, their optimisers, for a cohort.

A learner trains a cohort of R runs of one method as one computation: every network is a
stack of R networks (agents/stacked.py), every tensor has a leading run axis, and the run
axis (agents/runaxis.py), given once, holds what is each run's own: its initial weights, its
generator (minibatches, action noise) and whether it still trains. Each optimiser
(agents/optim.py) clips each run's gradient alone and steps only the runs that still train.
So run r's numbers never depend on the other runs: a run trains the same alone (R = 1, as
``train-ego`` runs it) as in any cohort.

All methods share one actor update (docs/model.md §2.6, swappable, §2.5) and differ only in
the reward that the actor's critic is fitted to (docs/model.md §2). :meth:`Learner.policy_step`
is that shared end of every method's update, applied to the method's reward:

1. V(s_t), V(s_{t+1}) from the critic *before* its update (detached);
2. advantages by GAE over delta_t = reward_t + gamma (1 - d_t) V(s_{t+1}) - V(s_t),
   truncated at each trajectory's end (agents/gae.py);
3. the critic's masked-TD fit to the same reward (agents/critic.py);
4. the actor update on those advantages (agents/actor.py).

Every method is constructed the same way, ``Method(hp, cfg, axis, duel_config)`` (its own
table of configs/ego.toml as ``cfg``, None for a method without one), so that the registry in
agents/methods.py builds any of them. Its networks are plain attributes, built in the order
in which a single run seeded s always drew them under ``torch.manual_seed(s)``: the actor, the
critic, then the method's own.

What a learner logs: :meth:`Learner.update` returns per-run statistics, one train.csv column
each; :attr:`Learner.losses` names those whose non-finite value fails a run, and
:attr:`Learner.beta` is each run's shaping coefficient (the beta column of eval.csv and
train.csv). One run's state, for its checkpoint or a warm start, is found among the learner's
attributes, as nn.Module finds its parameters: its stacked networks, their optimisers and its
method state (a :class:`agents.runaxis.RunState`), by attribute name, in single-run layouts.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Generic, TypeVar

import torch
from torch import nn

from agents.actor import ACTOR_UPDATES
from agents.config import TrainConfig
from agents.critic import td_update, values
from agents.gae import explained_variance, gae
from agents.networks import Actor, Critic
from agents.optim import StackedAdam
from agents.rollout import Rollout
from agents.runaxis import RunAxis, RunState
from agents.stacked import StackedActor, StackedCritic, StackedNet
from duel2d.physics import DuelConfig
from tomlconfig import TomlConfig

Stats = dict[str, torch.Tensor]  # statistic -> its value per run, (R,)
C = TypeVar("C", bound=TomlConfig | None)  # the method's own table of configs/ego.toml


@dataclass(frozen=True)
class LearnerState:
    """One run's learner state (:meth:`Learner.run_state`): its networks' state_dicts and its optimisers'
    states (``components``), and its method state's rows (``extra``), each by the learner's attribute name."""

    components: dict[str, Any]
    extra: dict[str, Any]

    @property
    def actor(self) -> dict[str, torch.Tensor]:
        """The actor's state_dict (``agents.networks.Actor``)."""
        actor: dict[str, torch.Tensor] = self.components["actor"]
        return actor

    def with_actor(self, actor: nn.Module) -> LearnerState:
        """This state with ``actor``'s weights in place of its actor's (a warm start of the actor alone)."""
        weights = {k: v.detach().clone() for k, v in actor.state_dict().items()}
        return replace(self, components={**self.components, "actor": weights})


class Learner(Generic[C]):
    """Base of every method; a method implements :meth:`update` on top of :meth:`policy_step`."""

    losses: tuple[str, ...] = ("pg_loss", "critic_loss")  # a run whose loss is not finite has failed

    def __init__(self, hp: TrainConfig, cfg: C, axis: RunAxis, duel_config: DuelConfig):
        self.hp, self.cfg, self.axis = hp, cfg, axis
        self.actor = StackedActor.from_actors(axis.each(lambda: Actor.from_config(hp)), hp.precision)
        self.critic = self.new_critic()
        self.actor_opt = StackedAdam(self.actor, hp.actor_lr, hp.max_grad_norm, axis)
        self.critic_opt = StackedAdam(self.critic, hp.critic_lr, hp.max_grad_norm, axis)
        self.actor_update = ACTOR_UPDATES[hp.actor]
        self.last: Stats = {}  # tensors of the last update, for tests and diagnostics

    def new_critic(self) -> StackedCritic:
        """A critic per run, reading what the actor reads (``hp.input_dim``), each drawn next from its run's
        stream of initial weights."""
        hp = self.hp
        return StackedCritic.from_critics(
            self.axis.each(lambda: Critic(hp.input_dim, hp.hidden_units, hp.hidden_layers)), hp.precision)

    @property
    def beta(self) -> torch.Tensor:
        """Each run's shaping coefficient beta, (R,) float64: 0 for a method without one."""
        return torch.zeros(len(self.axis), dtype=torch.float64)

    def update(self, batch: Rollout) -> Stats:
        raise NotImplementedError

    def policy_step(self, batch: Rollout, reward: torch.Tensor,
                    critic_values: tuple[torch.Tensor, torch.Tensor] | None = None) -> Stats:
        """Steps 1-4 above for ``reward`` [R, T, N]; ``critic_values`` are (V(s), V(s')) if already known."""
        hp = self.hp
        v, v_next = critic_values if critic_values is not None else values(self.critic, batch)
        advantages = gae(reward, v, v_next, batch.terminated, batch.dones, hp.gamma, hp.gae_lambda)
        stats = {"critic_ev": explained_variance(v, advantages + v)}
        stats["critic_loss"] = td_update(self.critic, self.critic_opt, batch, reward, hp)
        stats.update(self.actor_update(self.actor, self.actor_opt, batch, advantages, hp))
        self.last = {"reward": reward, "advantages": advantages, "values": v, "next_values": v_next}
        stats["reward_mean"] = reward.flatten(1).mean(dim=1)
        return stats

    # --- one run's state: checkpoints and warm starts --------------------------------------

    def run_state(self, r: int) -> LearnerState:
        """Run r's whole learner state in single-run layouts (what its checkpoint holds): its networks'
        state_dicts and optimisers' states, and its method state's rows."""
        components: dict[str, Any] = {}
        extra: dict[str, Any] = {}
        for name, part in vars(self).items():
            if isinstance(part, StackedAdam):
                components[name] = part.run_state(r)
            elif isinstance(part, StackedNet):
                components[name] = part.export(r).state_dict()
            elif isinstance(part, RunState):
                extra[name] = part.run_rows(r)
        return LearnerState(components, extra)

    def load_run_state(self, r: int, state: LearnerState) -> None:
        """Set run r from :meth:`run_state`'s output; ValueError for the state of another learner."""
        mine = self.run_state(r)
        for key in ("components", "extra"):
            theirs, ours = getattr(state, key), getattr(mine, key)
            if set(theirs) != set(ours):
                raise ValueError(f"a learner state with {key} {sorted(theirs)}, not this learner's {sorted(ours)}")
        for name, part in vars(self).items():
            if isinstance(part, StackedAdam):
                part.load_run_state(r, state.components[name])
            elif isinstance(part, StackedNet):
                part.load_run(r, state.components[name])
            elif isinstance(part, RunState):
                part.load_run_rows(r, state.extra[name])
